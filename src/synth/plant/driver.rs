//! Host-side drivers that close the loop around the plant until the
//! firmware controllers of §7 exist: speed mode with demand ramp and the
//! baseline PI on measured motor speed (§2.2, gains §2.3.3), torque mode with
//! a rate-limited pedal and a speed limit, locked wheels (brakes applied),
//! and demand profiles from a time series.
//!
//! Anything implementing [`Driver`] can drive the plant: the firmware
//! controllers only need to turn the same [`Measured`] inputs into a
//! [`Command`] every torque update (125 µs).

use super::brake::{PressureRamp, FULL_PEDAL_NM, STOP_HOLD_NM};
use super::RAD_S_TO_RPM;

/// What a controller sees: only sensor outputs, never ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measured {
    /// Time now, ns.
    pub t_ns: i64,
    /// Latest motor speed from Hall edge timing, rpm (updated every 5 ms).
    pub motor_speed_rpm: f64,
    /// True on the tick a new 5 ms speed sample arrived.
    pub new_speed_sample: bool,
    /// Quadrature position, counts (256 per revolution).
    pub quadrature_counts: i64,
    /// Torque available at the present speed, Nm (Fig. 5.9).
    pub torque_limit_nm: f64,
}

/// What a controller asks of the plant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Command {
    /// Motor torque demand, Nm (before the plant's torque envelope).
    pub torque_nm: f64,
    /// The brake pedal pressed (the brake switch the recording carries):
    /// at a stop, or in the locked-wheel tests (§5.2.2).
    pub brakes: bool,
    /// The brake capacity the pedal's pressure gives now, the four wheels
    /// together, Nm ([`super::brake`]): ramped, not a step.
    pub brake_nm: f64,
    /// The driver's speed demand after its ramp, rpm (NaN in torque mode).
    pub speed_demand_rpm: f64,
    /// The raw pedal / profile value: rpm in speed mode, Nm in torque mode.
    pub pedal: f64,
}

/// A controller closing the loop around the plant.
pub trait Driver {
    /// Called every torque update period with the latest measurements.
    fn command(&mut self, m: &Measured) -> Command;
}

/// A piecewise-linear profile of (time s, value). Equal consecutive times
/// make a step.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    points: Vec<(f64, f64)>,
    cursor: usize,
}

impl Profile {
    /// `points` must be non-empty with non-decreasing, finite times (the
    /// scenario and CSV loaders check this and report the row).
    pub fn new(points: Vec<(f64, f64)>) -> Profile {
        Profile { points, cursor: 0 }
    }

    /// The value at `t` (held before the first and after the last point).
    /// Amortised O(1) for increasing `t`.
    pub fn at(&mut self, t: f64) -> f64 {
        let p = &self.points;
        if p.is_empty() {
            return 0.0;
        }
        if t <= p[0].0 {
            return p[0].1;
        }
        if self.cursor >= p.len() || p[self.cursor].0 > t {
            self.cursor = 0;
        }
        while self.cursor + 1 < p.len() && p[self.cursor + 1].0 <= t {
            self.cursor += 1;
        }
        let i = self.cursor;
        if i + 1 >= p.len() {
            return p[i].1;
        }
        let (t0, v0) = p[i];
        let (t1, v1) = p[i + 1];
        if t1 <= t0 {
            v1
        } else {
            v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        }
    }

    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }
}

/// Moves `current` toward `target` by at most `rate·dt`.
#[inline]
pub fn rate_limit(current: f64, target: f64, rate: f64, dt: f64) -> f64 {
    let step = rate * dt;
    current + (target - current).clamp(-step, step)
}

/// Default scale of the §2.3.3 gains: 1/4096 Nm per rpm (per rpm·s for
/// K_i), i.e. gains read as Q12 numbers. The thesis does not state the
/// controller's units; with this scale K_p = 80, K_i = 1 is sluggish with
/// large speed errors during a 1000 rpm/s ramp (Fig. 2.12) and K_i = 117
/// overshoots by about 10 % (Fig. 2.15), while 4× more proportional gain
/// makes the loop chatter in the backlash, as §2.3.3 describes.
pub const DEFAULT_GAIN_SCALE_NM_PER_RPM: f64 = 1.0 / 4096.0;

/// The baseline speed PI of §2.2 (Fig. 2.1) on measured motor speed, run
/// at each 5 ms speed sample. Gains are in the units of §2.3.3's tuning
/// (K_p = 80, K_i = 1; K_p = 117, K_i = 16/32/117) times
/// `gain_scale_nm_per_rpm` (see [`DEFAULT_GAIN_SCALE_NM_PER_RPM`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedPi {
    pub kp: f64,
    pub ki: f64,
    pub gain_scale_nm_per_rpm: f64,
    integral: f64,
    output: f64,
}

impl SpeedPi {
    pub fn new(kp: f64, ki: f64, gain_scale_nm_per_rpm: f64) -> SpeedPi {
        SpeedPi {
            kp,
            ki,
            gain_scale_nm_per_rpm,
            integral: 0.0,
            output: 0.0,
        }
    }

    /// One update with speed error `e` (rpm) over `dt` s, output limited to
    /// ±`limit` Nm with the integrator clamped (anti-windup).
    pub fn update(&mut self, e: f64, dt: f64, limit: f64) -> f64 {
        let s = self.gain_scale_nm_per_rpm;
        self.integral = (self.integral + self.ki * s * e * dt).clamp(-limit, limit);
        self.output = (self.kp * s * e + self.integral).clamp(-limit, limit);
        self.output
    }

    pub fn output(&self) -> f64 {
        self.output
    }

    /// Integral and output back to zero.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.output = 0.0;
    }
}

/// Torque update period, s (125 µs, §1.4.2).
pub const TORQUE_UPDATE_S: f64 = 125e-6;

/// Speed mode (§2.2, Fig. 2.1): profile → ramp-limited speed demand → PI on
/// measured motor speed → torque demand. After `release_at_s` the torque is
/// removed (coast-down, §5.2.6).
#[derive(Debug, Clone)]
pub struct SpeedDriver {
    pub profile: Profile,
    pub ramp_rpm_per_s: f64,
    pub pi: SpeedPi,
    pub release_at_s: Option<f64>,
    /// Hold the brakes at a stop ([`SpeedDriver::braking_at_stops`]).
    pub brake_at_stop: bool,
    braking: bool,
    pressure: PressureRamp,
    demand: f64,
    last_t: Option<i64>,
}

/// Below this measured motor speed (rpm, about 0.1 m/s) with a zero demand,
/// a driver that brakes at stops puts the brakes on.
pub const STOP_BRAKE_BELOW_RPM: f64 = 60.0;

impl SpeedDriver {
    pub fn new(
        profile: Profile,
        ramp_rpm_per_s: f64,
        pi: SpeedPi,
        release_at_s: Option<f64>,
    ) -> Self {
        SpeedDriver {
            profile,
            ramp_rpm_per_s,
            pi,
            release_at_s,
            brake_at_stop: false,
            braking: false,
            pressure: PressureRamp::default(),
            demand: 0.0,
            last_t: None,
        }
    }

    /// A driver who holds the brake pedal at a stop, as drivers do: once
    /// the demand has ramped to zero and the measured motor speed is below
    /// [`STOP_BRAKE_BELOW_RPM`], the pedal goes down (the pressure building
    /// to [`STOP_HOLD_NM`] over [`super::brake::APPLY_S`]: the vehicle,
    /// still rolling, stops on the brakes' torque) and the PI is reset (its
    /// integral would otherwise keep the torque of the deceleration and push
    /// the stopped vehicle backwards, slowly enough that the Hall sees
    /// little of it); a demand above zero releases them. Without it the PI
    /// alone holds the vehicle, which is what the thesis' speed runs do.
    pub fn braking_at_stops(mut self, on: bool) -> Self {
        self.brake_at_stop = on;
        self
    }
}

impl Driver for SpeedDriver {
    fn command(&mut self, m: &Measured) -> Command {
        let t = m.t_ns as f64 * 1e-9;
        let dt = self.last_t.map_or(0.0, |l| (m.t_ns - l) as f64 * 1e-9);
        self.last_t = Some(m.t_ns);
        let target = self.profile.at(t);
        self.demand = rate_limit(self.demand, target, self.ramp_rpm_per_s, dt);
        if self.release_at_s.is_some_and(|r| t >= r) {
            return Command {
                torque_nm: 0.0,
                brakes: false,
                brake_nm: self.pressure.toward(0.0, dt),
                speed_demand_rpm: self.demand,
                pedal: target,
            };
        }
        if self.brake_at_stop {
            if target > 0.0 || self.demand > 0.0 {
                self.braking = false;
            } else if m.motor_speed_rpm.abs() < STOP_BRAKE_BELOW_RPM && !self.braking {
                self.braking = true;
                self.pi.reset();
            }
        }
        let brake_nm = self
            .pressure
            .toward(if self.braking { STOP_HOLD_NM } else { 0.0 }, dt);
        if self.braking {
            return Command {
                torque_nm: 0.0,
                brakes: true,
                brake_nm,
                speed_demand_rpm: self.demand,
                pedal: target,
            };
        }
        if m.new_speed_sample {
            self.pi
                .update(self.demand - m.motor_speed_rpm, 0.005, m.torque_limit_nm);
        }
        Command {
            torque_nm: self.pi.output(),
            brakes: false,
            brake_nm,
            speed_demand_rpm: self.demand,
            pedal: target,
        }
    }
}

/// Torque mode (§2.2, Fig. 2.2): pedal profile rate-limited (typically
/// 500 Nm/s), with a speed limit, optionally with the brakes applied
/// (locked-wheel tests of §5.2.2/§5.2.3).
#[derive(Debug, Clone)]
pub struct TorqueDriver {
    pub profile: Profile,
    pub rate_nm_per_s: f64,
    /// |motor speed| limit, rpm; the torque is cut back in proportion to the
    /// overspeed (0.1 Nm/rpm).
    pub speed_limit_rpm: Option<f64>,
    pub brakes: bool,
    demand: f64,
    last_t: Option<i64>,
}

impl TorqueDriver {
    pub fn new(
        profile: Profile,
        rate_nm_per_s: f64,
        speed_limit_rpm: Option<f64>,
        brakes: bool,
    ) -> Self {
        TorqueDriver {
            profile,
            rate_nm_per_s,
            speed_limit_rpm,
            brakes,
            demand: 0.0,
            last_t: None,
        }
    }
}

/// Speed limiter gain, Nm per rpm of overspeed.
pub const SPEED_LIMIT_GAIN_NM_PER_RPM: f64 = 0.1;

impl Driver for TorqueDriver {
    fn command(&mut self, m: &Measured) -> Command {
        let t = m.t_ns as f64 * 1e-9;
        let dt = self.last_t.map_or(0.0, |l| (m.t_ns - l) as f64 * 1e-9);
        self.last_t = Some(m.t_ns);
        let pedal = self.profile.at(t);
        self.demand = rate_limit(self.demand, pedal, self.rate_nm_per_s, dt);
        let mut tq = self.demand;
        if let Some(lim) = self.speed_limit_rpm {
            let w = m.motor_speed_rpm;
            tq = tq
                .min(SPEED_LIMIT_GAIN_NM_PER_RPM * (lim - w))
                .max(SPEED_LIMIT_GAIN_NM_PER_RPM * (-lim - w));
        }
        Command {
            torque_nm: tq,
            brakes: self.brakes,
            // the pedal held hard since before the test (locked wheels)
            brake_nm: if self.brakes { FULL_PEDAL_NM } else { 0.0 },
            speed_demand_rpm: f64::NAN,
            pedal,
        }
    }
}

/// rpm of a motor speed in rad/s.
#[inline]
pub fn rpm(rad_s: f64) -> f64 {
    rad_s * RAD_S_TO_RPM
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_driver_braking_at_stops_brakes_only_when_stopped_with_no_demand() {
        let profile = Profile::new(vec![(0.0, 0.0), (1.0, 0.0), (1.0, 500.0)]);
        let pi = SpeedPi::new(117.0, 16.0, DEFAULT_GAIN_SCALE_NM_PER_RPM);
        let mut d = SpeedDriver::new(profile, 1000.0, pi, None).braking_at_stops(true);
        let at = |t_s: f64, rpm: f64| Measured {
            t_ns: (t_s * 1e9) as i64,
            motor_speed_rpm: rpm,
            new_speed_sample: true,
            quadrature_counts: 0,
            torque_limit_nm: 50.0,
        };
        // rolling at 100 rpm with no demand: still no brakes, the PI acts
        let c = d.command(&at(0.0, 100.0));
        assert!(!c.brakes && c.torque_nm < 0.0, "{c:?}");
        // below 60 rpm: brakes on, torque off, the integral gone
        let c = d.command(&at(0.005, 30.0));
        assert!(c.brakes && c.torque_nm == 0.0, "{c:?}");
        assert!(d.command(&at(0.5, 0.0)).brakes);
        // a demand releases them, and the PI starts from zero
        let c = d.command(&at(1.005, 0.0));
        assert!(!c.brakes && c.torque_nm > 0.0, "{c:?}");
        // without the option the same drive never brakes
        let profile = Profile::new(vec![(0.0, 0.0)]);
        let mut plain = SpeedDriver::new(profile, 1000.0, pi, None);
        assert!(!plain.command(&at(0.5, 0.0)).brakes);
    }

    #[test]
    fn profile_interpolates_and_steps() {
        let mut p = Profile::new(vec![(0.0, 0.0), (1.0, 10.0), (1.0, 20.0), (2.0, 20.0)]);
        assert_eq!(p.at(-1.0), 0.0);
        assert_eq!(p.at(0.5), 5.0);
        assert_eq!(p.at(1.0), 20.0);
        assert_eq!(p.at(5.0), 20.0);
        assert_eq!(p.at(0.25), 2.5); // going back in time works too
    }

    #[test]
    fn torque_pedal_is_rate_limited_at_500_nm_s() {
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 50.0)]), 500.0, None, false);
        let mut m = Measured {
            torque_limit_nm: 50.0,
            ..Measured::default()
        };
        let mut last = 0.0;
        for k in 0..=800 {
            m.t_ns = k * 125_000;
            last = d.command(&m).torque_nm;
            if k == 400 {
                assert!((last - 25.0).abs() < 1e-9, "{last}");
            }
        }
        assert_eq!(last, 50.0);
    }

    #[test]
    fn speed_limit_cuts_torque() {
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 50.0)]), 1e9, Some(1000.0), false);
        let m = Measured {
            t_ns: 1,
            motor_speed_rpm: 1100.0,
            torque_limit_nm: 50.0,
            ..Measured::default()
        };
        assert!(d.command(&m).torque_nm < 0.0);
    }

    #[test]
    fn pi_integrates_and_clamps() {
        let mut pi = SpeedPi::new(80.0, 1.0, 0.001);
        let out = pi.update(100.0, 0.005, 50.0);
        assert!((out - (8.0 + 0.0005)).abs() < 1e-12);
        for _ in 0..100000 {
            pi.update(1000.0, 0.005, 50.0);
        }
        assert_eq!(pi.output(), 50.0);
        let out = pi.update(-1000.0, 0.005, 50.0);
        assert!((out - (-80.0 + 49.995)).abs() < 1e-9, "{out}");
    }
}
