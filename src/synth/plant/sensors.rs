//! Sensor models with seeded noise (thesis §5.1.3–5.1.5): Hall UVW encoder
//! (24 edges per motor revolution, speed from edge timing every 5 ms),
//! 64 ppr quadrature encoder (256 edges/rev), wheel-speed sensors on the
//! front-left and rear-right wheels with the once-per-revolution magnet gap,
//! x-axis accelerometer at 100 Hz.
//!
//! Every noise source draws from its own ChaCha8 stream derived from the
//! scenario seed, so the same seed gives the same samples, and enabling one
//! source does not shift another.

use std::f64::consts::TAU;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::util::num::round;

/// Noise levels; `SensorNoise::default()` is the shipped (realistic) set,
/// [`SensorNoise::none`] turns everything off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Standard deviation of each Hall edge's fixed angular placement
    /// error, mechanical degrees.
    pub hall_edge_placement_deg: f64,
    /// Standard deviation of the edge capture timing jitter, µs.
    pub edge_timing_jitter_us: f64,
    /// Accelerometer white noise, m/s² (ADXL345 at 100 Hz).
    pub accel_noise_mps2: f64,
    /// Accelerometer resolution, m/s² (ADXL345 full resolution, 3.9 mg).
    pub accel_lsb_mps2: f64,
    /// Wheel magnet placement error, mm.
    pub wheel_magnet_placement_mm: f64,
}

impl Default for SensorNoise {
    fn default() -> Self {
        SensorNoise {
            hall_edge_placement_deg: 0.3,
            edge_timing_jitter_us: 2.0,
            accel_noise_mps2: 0.05,
            accel_lsb_mps2: 0.0383,
            wheel_magnet_placement_mm: 0.2,
        }
    }
}

impl SensorNoise {
    /// No noise at all (quantisation of edges and counts remains).
    pub fn none() -> SensorNoise {
        SensorNoise {
            hall_edge_placement_deg: 0.0,
            edge_timing_jitter_us: 0.0,
            accel_noise_mps2: 0.0,
            accel_lsb_mps2: 0.0,
            wheel_magnet_placement_mm: 0.0,
        }
    }
}

fn normal(sd: f64) -> Normal<f64> {
    // sd is validated ≥ 0 by the scenario; 0 gives a constant 0
    Normal::new(0.0, sd.max(0.0)).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("sd 0 is valid"))
}

fn stream(seed: u64, id: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(id);
    r
}

/// An incremental edge encoder on a rotating shaft: edges at fixed angles
/// (with optional placement error), edge times interpolated within the
/// integration step, with capture jitter.
#[derive(Debug, Clone)]
pub struct EdgeEncoder {
    edges_per_rev: usize,
    /// Placement offset of each edge, rad.
    offsets: Vec<f64>,
    pitch: f64,
    /// Edges passed (signed): the shaft is between edge `count` and
    /// `count + 1`.
    count: i64,
    /// `count` modulo `edges_per_rev` (kept up to date, no division).
    index: usize,
    last_edge_ns: Option<i64>,
    last_edge_dir: i64,
    /// Angles of edges `count + 1` and `count`, cached.
    up: f64,
    down: f64,
    jitter: Normal<f64>,
    jitter_on: bool,
    rng: ChaCha8Rng,
}

impl EdgeEncoder {
    /// `pitch_weights` lets the wheel sensor have one longer interval per
    /// revolution; `None` spaces edges evenly.
    pub fn new(
        edges_per_rev: usize,
        placement_sd_rad: f64,
        jitter_sd_ns: f64,
        seed: u64,
        id: u64,
        gap_fraction: f64,
    ) -> EdgeEncoder {
        let mut rng = stream(seed, id);
        let pitch = TAU / (edges_per_rev as f64 + gap_fraction);
        let place = normal(placement_sd_rad);
        let offsets = (0..edges_per_rev)
            .map(|k| {
                // the last interval (edge 0 after edge N-1) is the gap
                let nominal = k as f64 * pitch;
                let err = if k == 0 { 0.0 } else { place.sample(&mut rng) };
                nominal - k as f64 * TAU / edges_per_rev as f64
                    + err.clamp(-0.3 * pitch, 0.3 * pitch)
            })
            .collect();
        let mut e = EdgeEncoder {
            edges_per_rev,
            offsets,
            pitch: TAU / edges_per_rev as f64,
            count: 0,
            index: 0,
            last_edge_ns: None,
            last_edge_dir: 0,
            up: 0.0,
            down: 0.0,
            jitter: normal(jitter_sd_ns),
            jitter_on: normal(jitter_sd_ns).std_dev() > 0.0,
            rng,
        };
        e.cache();
        e
    }

    #[inline]
    fn edge_angle(&self, k: i64) -> f64 {
        let i = k.rem_euclid(self.edges_per_rev as i64) as usize;
        k as f64 * self.pitch + self.offsets[i]
    }

    /// Starts at shaft angle `theta` without reporting edges.
    pub fn reset(&mut self, theta: f64) {
        let mut c = (theta / self.pitch).floor() as i64;
        while self.edge_angle(c + 1) <= theta {
            c += 1;
        }
        while self.edge_angle(c) > theta {
            c -= 1;
        }
        self.count = c;
        self.index = c.rem_euclid(self.edges_per_rev as i64) as usize;
        self.cache();
    }

    fn cache(&mut self) {
        self.up = self.edge_angle(self.count + 1);
        self.down = self.edge_angle(self.count);
    }

    /// Moves `count` one edge in direction `dir` (±1) and updates the
    /// cached angles: the edge passed becomes the near one (the same
    /// value), the next one is computed as [`EdgeEncoder::edge_angle`] does.
    #[inline]
    fn step_edge(&mut self, dir: i64) {
        let n = self.edges_per_rev;
        self.count += dir;
        if dir > 0 {
            self.index = if self.index + 1 == n {
                0
            } else {
                self.index + 1
            };
            let next = if self.index + 1 == n {
                0
            } else {
                self.index + 1
            };
            self.down = self.up;
            self.up = (self.count + 1) as f64 * self.pitch + self.offsets[next];
        } else {
            self.index = if self.index == 0 {
                n - 1
            } else {
                self.index - 1
            };
            self.up = self.down;
            self.down = self.count as f64 * self.pitch + self.offsets[self.index];
        }
    }

    /// The shaft moved from `th0` at `t0` to `th1` at `t1` (linear in
    /// between); calls `on_edge(time_ns, direction)` for every edge passed.
    #[inline]
    pub fn advance(
        &mut self,
        t0: i64,
        th0: f64,
        t1: i64,
        th1: f64,
        mut on_edge: impl FnMut(i64, i64),
    ) {
        if th1 < self.up && th1 >= self.down {
            return; // no edge this step (the common case)
        }
        let dt = (t1 - t0) as f64;
        loop {
            let (up, down) = (self.up, self.down);
            let (edge, dir) = if th1 >= up {
                (up, 1)
            } else if th1 < down {
                (down, -1)
            } else {
                break;
            };
            let frac = if th1 != th0 {
                ((edge - th0) / (th1 - th0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            // (no draw without jitter: the stream serves nothing else, and a
            // zero-width normal gives +0.0 every time)
            let jit = if self.jitter_on {
                self.jitter.sample(&mut self.rng)
            } else {
                0.0
            };
            let mut t = t0 + round(frac * dt + jit) as i64;
            if let Some(last) = self.last_edge_ns {
                t = t.max(last + 1);
            }
            self.step_edge(dir);
            self.last_edge_ns = Some(t);
            self.last_edge_dir = dir;
            on_edge(t, dir);
        }
    }

    /// [`EdgeEncoder::advance`] for a caller that only reads the
    /// [`EdgeEncoder::count`]: the edges are counted, their times not
    /// computed (nor a jitter drawn: the stream serves nothing else). The
    /// encoder must then not be used for edge times afterwards.
    #[inline]
    pub fn advance_count(&mut self, th1: f64) {
        while th1 >= self.up {
            self.step_edge(1);
        }
        while th1 < self.down {
            self.step_edge(-1);
        }
    }

    /// Edges counted so far (signed position in edges).
    pub fn count(&self) -> i64 {
        self.count
    }

    /// Nominal edge pitch, rad.
    pub fn pitch(&self) -> f64 {
        self.pitch
    }
}

/// Speed from edge timing, sampled at a fixed period (the production motor
/// speed feedback, every 5 ms, §6.2.5): the angle of the edges seen since
/// the previous sample divided by the time between the last edge before
/// that sample and the latest edge. With no edge in the window the speed
/// can only be bounded: it is reported as the smaller of the last estimate
/// and one edge pitch over the time since the last edge, and as zero once
/// no edge has been seen for `timeout_ns`.
#[derive(Debug, Clone)]
pub struct EdgeTimingSpeed {
    pub pitch: f64,
    ref_edge: Option<(i64, i64)>, // (time, count) of the last edge before the window
    latest: Option<(i64, i64)>,
    edges_in_window: u32,
    speed: f64,
    timeout_ns: i64,
}

/// One speed sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedSample {
    /// rad/s of the shaft.
    pub speed: f64,
    /// Edges seen in the window (0: the speed is only a bound).
    pub edges: u32,
}

impl EdgeTimingSpeed {
    pub fn new(pitch: f64, timeout_ns: i64) -> Self {
        EdgeTimingSpeed {
            pitch,
            ref_edge: None,
            latest: None,
            edges_in_window: 0,
            speed: 0.0,
            timeout_ns,
        }
    }

    /// Records an edge at `t` after which the position count is `count`.
    #[inline]
    pub fn edge(&mut self, t: i64, count: i64) {
        if self.ref_edge.is_none() {
            self.ref_edge = Some((t, count));
        }
        self.latest = Some((t, count));
        self.edges_in_window += 1;
    }

    /// Takes the sample at time `now`.
    pub fn sample(&mut self, now: i64) -> SpeedSample {
        let edges = self.edges_in_window;
        match (self.ref_edge, self.latest) {
            (Some((t0, c0)), Some((t1, c1))) if edges > 0 && t1 > t0 && c1 != c0 => {
                self.speed = (c1 - c0) as f64 * self.pitch / ((t1 - t0) as f64 * 1e-9);
            }
            (_, Some((t1, _))) if edges == 0 || self.speed == 0.0 => {
                let since = now - t1;
                if since >= self.timeout_ns {
                    self.speed = 0.0;
                } else if since > 0 {
                    let bound = self.pitch / (since as f64 * 1e-9);
                    if self.speed.abs() > bound {
                        self.speed = bound * self.speed.signum();
                    }
                }
            }
            _ => {}
        }
        self.ref_edge = self.latest;
        self.edges_in_window = 0;
        SpeedSample {
            speed: self.speed,
            edges,
        }
    }
}

/// The speed a wheel-speed sensor reports: nominal magnet pitch over the
/// latest edge interval (so the once-per-revolution gap of §5.1.4 shows as a
/// single low sample), zero after a timeout.
#[derive(Debug, Clone)]
pub struct WheelSpeedSensor {
    pub encoder: EdgeEncoder,
    last: Option<i64>,
    interval_ns: Option<i64>,
    dir: i64,
    timeout_ns: i64,
}

/// Magnets on each wheel-speed ring (§5.1.4: 5 mm magnets, alternate poles).
pub const WHEEL_EDGES_PER_REV: usize = 48;
/// The gap once per revolution as a fraction of the magnet pitch (a couple
/// of mm of 5 mm, §5.1.4).
pub const WHEEL_GAP_FRACTION: f64 = 0.4;

impl WheelSpeedSensor {
    pub fn new(placement_sd_rad: f64, jitter_sd_ns: f64, seed: u64, id: u64) -> Self {
        WheelSpeedSensor {
            encoder: EdgeEncoder::new(
                WHEEL_EDGES_PER_REV,
                placement_sd_rad,
                jitter_sd_ns,
                seed,
                id,
                WHEEL_GAP_FRACTION,
            ),
            last: None,
            interval_ns: None,
            dir: 1,
            timeout_ns: 200_000_000,
        }
    }

    #[inline]
    pub fn advance(&mut self, t0: i64, th0: f64, t1: i64, th1: f64) {
        let (last, interval, dir) = (&mut self.last, &mut self.interval_ns, &mut self.dir);
        self.encoder.advance(t0, th0, t1, th1, |t, d| {
            if let Some(l) = *last {
                *interval = if d == *dir { Some(t - l) } else { None };
            }
            *dir = d;
            *last = Some(t);
        });
    }

    /// Wheel speed in rad/s at time `now`.
    pub fn speed(&self, now: i64) -> f64 {
        match (self.last, self.interval_ns) {
            (Some(l), Some(i)) if now - l < self.timeout_ns && i > 0 => {
                let nominal = TAU / WHEEL_EDGES_PER_REV as f64;
                self.dir as f64 * nominal / (i as f64 * 1e-9)
            }
            _ => 0.0,
        }
    }
}

/// The x-axis accelerometer (ADXL345, §5.1.5): specific force along the
/// body x axis (vehicle acceleration plus g·sin of pitch and road angle),
/// averaged over each 10 ms sample period (its 50 Hz bandwidth at 100 Hz
/// output rate), plus white noise, quantised.
#[derive(Debug, Clone)]
pub struct Accelerometer {
    sum: f64,
    tilt_sum: f64,
    n: u32,
    noise: Normal<f64>,
    lsb: f64,
    rng: ChaCha8Rng,
}

impl Accelerometer {
    pub fn new(noise_sd: f64, lsb: f64, seed: u64, id: u64) -> Self {
        Accelerometer {
            sum: 0.0,
            tilt_sum: 0.0,
            n: 0,
            noise: normal(noise_sd),
            lsb,
            rng: stream(seed, id),
        }
    }

    #[inline]
    pub fn accumulate(&mut self, specific_force: f64) {
        self.sum += specific_force;
        self.n += 1;
    }

    /// Accumulates acceleration `a` and body angle `tilt` (pitch plus road
    /// angle, rad) separately; [`Accelerometer::sample_tilted`] adds
    /// g·sin(mean tilt) once per sample instead of a sine per step (the tilt
    /// changes by micro-radians within 10 ms).
    #[inline]
    pub fn accumulate_tilted(&mut self, a: f64, tilt: f64) {
        self.sum += a;
        self.tilt_sum += tilt;
        self.n += 1;
    }

    /// The sample of [`Accelerometer::accumulate_tilted`] inputs.
    pub fn sample_tilted(&mut self, g: f64) -> f64 {
        let tilt = if self.n > 0 {
            self.tilt_sum / self.n as f64
        } else {
            0.0
        };
        self.finish(g * libm::sin(tilt))
    }

    pub fn sample(&mut self) -> f64 {
        self.finish(0.0)
    }

    fn finish(&mut self, extra: f64) -> f64 {
        let mean = if self.n > 0 {
            self.sum / self.n as f64
        } else {
            0.0
        };
        self.sum = 0.0;
        self.tilt_sum = 0.0;
        self.n = 0;
        let v = mean + extra + self.noise.sample(&mut self.rng);
        if self.lsb > 0.0 {
            round(v / self.lsb) * self.lsb
        } else {
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hall_counts_24_edges_per_rev_and_measures_speed() {
        let mut enc = EdgeEncoder::new(24, 0.0, 0.0, 1, 1, 0.0);
        let mut spd = EdgeTimingSpeed::new(enc.pitch(), 100_000_000);
        let w = 100.0; // rad/s
        let step = 125_000i64;
        let mut edges = 0;
        let mut c = 0i64;
        let mut last = None;
        for k in 0..8000i64 {
            let (t0, t1) = (k * step, (k + 1) * step);
            let (a0, a1) = (w * t0 as f64 * 1e-9, w * t1 as f64 * 1e-9);
            enc.advance(t0, a0, t1, a1, |t, d| {
                edges += 1;
                c += d;
                spd.edge(t, c);
            });
            if (k + 1) % 40 == 0 {
                last = Some(spd.sample(t1));
            }
        }
        assert_eq!(c, enc.count());
        // 1 s at 100 rad/s = 15.9 rev = 381 edges
        assert_eq!(edges, (100.0 / TAU * 24.0).floor() as i64);
        let s = last.expect("sampled");
        assert!((s.speed - w).abs() < 0.01 * w, "{s:?}");
    }

    #[test]
    fn no_edge_in_window_gives_a_decaying_bound_then_zero() {
        let mut spd = EdgeTimingSpeed::new(TAU / 24.0, 100_000_000);
        spd.edge(0, 0);
        spd.edge(1_000_000, 1);
        let s = spd.sample(5_000_000);
        assert!((s.speed - TAU / 24.0 / 1e-3).abs() < 1e-6);
        let s = spd.sample(10_000_000);
        assert_eq!(s.edges, 0);
        assert!(s.speed <= TAU / 24.0 / 9e-3 + 1e-9);
        assert_eq!(spd.sample(200_000_000).speed, 0.0);
    }

    #[test]
    fn wheel_gap_gives_one_low_sample_per_rev() {
        let mut ws = WheelSpeedSensor::new(0.0, 0.0, 1, 7);
        let w = 10.0;
        let step = 125_000i64;
        let mut lows = 0;
        let mut prev_low = false;
        for k in 0..16000i64 {
            let (t0, t1) = (k * step, (k + 1) * step);
            ws.advance(t0, w * t0 as f64 * 1e-9, t1, w * t1 as f64 * 1e-9);
            if k > 100 {
                let s = ws.speed(t1);
                let low = s < 0.85 * w;
                if low && !prev_low {
                    lows += 1;
                }
                prev_low = low;
            }
        }
        // 2 s at 10 rad/s = 3.18 revolutions
        assert!((3..=4).contains(&lows), "{lows}");
    }

    #[test]
    fn same_seed_same_noise() {
        let mut a = Accelerometer::new(0.05, 0.0383, 42, 3);
        let mut b = Accelerometer::new(0.05, 0.0383, 42, 3);
        let mut c = Accelerometer::new(0.05, 0.0383, 43, 3);
        let (va, vb, vc): (Vec<f64>, Vec<f64>, Vec<f64>) = (
            (0..50).map(|_| a.sample()).collect(),
            (0..50).map(|_| b.sample()).collect(),
            (0..50).map(|_| c.sample()).collect(),
        );
        assert_eq!(va, vb);
        assert_ne!(va, vc);
    }
}
