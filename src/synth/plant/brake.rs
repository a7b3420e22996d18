//! The friction (service) brakes: a brake torque at the wheels, front and
//! rear, set by the brake pressure the driver applies (docs/plant.md,
//! "Brakes").
//!
//! The thesis gives no brake parameters: its vehicle's brakes appear only
//! as the means of holding the wheels in the locked-wheel tests (§5.2.2,
//! Fig. 5.12: "the vehicle's rear brakes are applied whilst stationary";
//! §5.2.3), and as a loss the two-mass model would add to its F_stic input
//! (§5.3.2). The figures here are therefore chosen, not measured:
//!
//! - [`FULL_PEDAL_NM`]: the capacity at full pressure, summed over the four
//!   wheels. 1800 Nm at r = 0.21 m is 8.6 kN, 1.8 g on the unloaded
//!   vehicle (482.5 kg, Table 5.2) and 0.93 g with the heaviest test load
//!   (500 kg, §5.2.5): a brake sized, as service brakes are, to lock the
//!   wheels of the laden vehicle on a dry road (μ = 0.6, Table 4.1).
//! - [`FRONT_SHARE`]: 60 % front, 40 % rear, a usual fixed split. The rear
//!   brakes alone then hold 720 Nm, above the 50 Nm motor torque through
//!   the gear (614 Nm, Table 5.1 × n = 12.28): the locked-wheel tests stay
//!   held by the rear brakes, as in §5.2.2.
//! - [`STOP_HOLD_NM`]: the pressure a driver holds at a stop: 300 Nm, a
//!   deceleration of 3.0 m/s² on the unloaded vehicle (1.5 m/s² at
//!   +500 kg), the order of a comfortable service stop (road design takes
//!   3.4 m/s² as the deceleration most drivers stop at comfortably:
//!   AASHTO, "A Policy on Geometric Design of Highways and Streets",
//!   §3.2.2) and far above what holds the stopped vehicle (the largest
//!   standing load of the envelope, 10 % with 500 kg, needs 202 Nm).
//! - [`APPLY_S`] and [`RELEASE_S`]: the pressure ramps: 0.25 s to build the
//!   stop pressure (a driver's foot and the hydraulic build-up; the legal
//!   limit for the whole response of a car's service brake is 0.6 s, UN
//!   ECE R13-H Annex 3 §2.1.1) and 0.1 s to release it.
//!
//! While the wheels turn the brake torque opposes their motion (Coulomb
//! friction: the full capacity, signed against the speed); once they stop
//! it holds them up to its capacity, the way the plant's body stiction
//! holds the vehicle below C_r0·Fz (eqs. 4.22, 4.23).

/// Brake capacity at full pressure, the four wheels together, Nm.
pub const FULL_PEDAL_NM: f64 = 1800.0;

/// The front wheels' share of the brake torque (the rest is the rear's).
pub const FRONT_SHARE: f64 = 0.6;

/// Brake capacity a driver holds at a stop, Nm (four wheels).
pub const STOP_HOLD_NM: f64 = 300.0;

/// Time to build [`STOP_HOLD_NM`] from no pressure, s.
pub const APPLY_S: f64 = 0.25;

/// Time to release [`STOP_HOLD_NM`] to no pressure, s.
pub const RELEASE_S: f64 = 0.1;

/// A brake capacity (four wheels, Nm) split into (front, rear).
#[inline]
pub fn split(total_nm: f64) -> (f64, f64) {
    let front = total_nm * FRONT_SHARE;
    (front, total_nm - front)
}

/// The torque of a brake of capacity `cap` on a body turning at `omega`
/// with the other torques on it summing to `t_other`: while it turns, the
/// capacity against the motion (Coulomb); at rest, whatever holds it there
/// up to the capacity (the held stage of eq. 4.6 with the brake as the
/// static friction). Returned as the torque to subtract from `t_other`.
#[inline]
pub fn torque(cap: f64, omega: f64, t_other: f64) -> f64 {
    if omega > 0.0 {
        cap
    } else if omega < 0.0 {
        -cap
    } else {
        t_other.clamp(-cap, cap)
    }
}

/// The driver's brake pressure, as the capacity it gives (four wheels, Nm),
/// ramped toward a target at the rates of [`APPLY_S`] and [`RELEASE_S`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PressureRamp {
    nm: f64,
}

impl PressureRamp {
    /// Moves the capacity toward `target_nm` over `dt` seconds and returns it.
    pub fn toward(&mut self, target_nm: f64, dt: f64) -> f64 {
        let rate = if target_nm > self.nm {
            STOP_HOLD_NM / APPLY_S
        } else {
            STOP_HOLD_NM / RELEASE_S
        };
        self.nm = super::driver::rate_limit(self.nm, target_nm, rate, dt);
        self.nm
    }

    /// The capacity now, Nm.
    pub fn nm(&self) -> f64 {
        self.nm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rear_brakes_alone_hold_the_motor_torque_through_the_gear() {
        let (front, rear) = split(FULL_PEDAL_NM);
        assert!((front + rear - FULL_PEDAL_NM).abs() < 1e-12);
        assert!(rear > 50.0 * 12.28, "{rear}");
        assert!(front > rear);
    }

    #[test]
    fn a_brake_opposes_motion_and_holds_up_to_its_capacity() {
        assert_eq!(torque(100.0, 2.0, -500.0), 100.0);
        assert_eq!(torque(100.0, -0.1, 500.0), -100.0);
        // at rest: exactly what is needed to stay at rest, up to 100
        assert_eq!(torque(100.0, 0.0, 40.0), 40.0);
        assert_eq!(torque(100.0, 0.0, -400.0), -100.0);
    }

    #[test]
    fn the_pressure_ramps_up_in_a_quarter_second_and_down_in_a_tenth() {
        let mut p = PressureRamp::default();
        let dt = 125e-6;
        let mut n = 0;
        while p.toward(STOP_HOLD_NM, dt) < STOP_HOLD_NM {
            n += 1;
            assert!(p.nm() > 0.0);
        }
        assert_eq!(n + 1, (APPLY_S / dt).round() as usize);
        let mut n = 0;
        while p.toward(0.0, dt) > 0.0 {
            n += 1;
        }
        assert_eq!(n + 1, (RELEASE_S / dt).round() as usize);
    }
}
