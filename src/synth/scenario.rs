//! Scenario files: which vehicle, load, surface, gradient, driver and
//! profile, duration, sensor noise and seed make a synthetic recording.
//! `recordings/NAME.toml` produces `recordings/NAME.mcap`
//! (`drivebench synth --all`).
//!
//! ```toml
//! description = "speed mode, 1000 rpm/s ramp to 3000 rpm, hold, ramp down"
//! duration_s = 8.0
//! seed = 1
//! load_kg = 200.0          # placed as §5.2.5
//! surface = "dry"          # dry | wet | icy (Table 4.1)
//! # vehicle = "my_vehicle.toml"   # relative to this file; default: the thesis vehicle
//! # initial_speed_mps = 0.0
//! # sensor_noise = true
//! [gradient]               # optional: a fixed ramp (§4.3.3)
//! start_m = 5.0
//! angle_deg = 5.0
//! # or segments, each until the next one's start (the road height stays
//! # continuous): [[gradient]] start_m = 5.0 angle_deg = 5.0,
//! # [[gradient]] start_m = 20.0 angle_deg = -3.0, ...
//! [model]                  # optional, see plant::ModelOptions
//! three_mass = false
//! [driver]
//! kind = "speed"           # speed | torque | locked
//! profile = [[0.0, 0.0], [0.5, 3000.0], [5.0, 3000.0], [5.0, 0.0]]  # (s, rpm)
//! # profile_csv = "profile.csv"  # instead of profile: time_s,<value> rows
//! kp = 117.0
//! ki = 32.0
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::synth::plant::driver::{Driver, Profile, SpeedDriver, SpeedPi, TorqueDriver};
use crate::synth::plant::resistance::Road;
use crate::synth::plant::sensors::SensorNoise;
use crate::synth::plant::ModelOptions;
use crate::util::config::{self, require_non_negative, require_positive, ConfigError};
use crate::vehicle::{Surface, Vehicle, THESIS_VEHICLE_TOML};

/// A scenario file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    #[serde(default)]
    pub description: String,
    pub duration_s: f64,
    pub seed: u64,
    /// Vehicle file, relative to the scenario file; default: the thesis vehicle.
    #[serde(default)]
    pub vehicle: Option<PathBuf>,
    #[serde(default)]
    pub load_kg: f64,
    #[serde(default = "default_surface")]
    pub surface: Surface,
    #[serde(default)]
    pub initial_speed_mps: f64,
    #[serde(default = "yes")]
    pub sensor_noise: bool,
    #[serde(default)]
    pub noise: SensorNoise,
    #[serde(default)]
    pub gradient: Option<GradientSpec>,
    #[serde(default)]
    pub model: ModelOptions,
    pub driver: DriverSpec,
}

fn default_surface() -> Surface {
    Surface::Dry
}
fn yes() -> bool {
    true
}

/// A fixed-angle ramp (§4.3.3, Fig. 4.33), or one segment of a road
/// profile: this angle from `start_m` to the next segment's start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gradient {
    /// Distance travelled when the front axle reaches the ramp (segment), m.
    pub start_m: f64,
    /// Ramp angle, degrees (positive uphill, 0 level).
    pub angle_deg: f64,
}

/// The `gradient` key: one table (`[gradient]`, the single ramp) or an
/// array of segments (`[[gradient]]`), starts strictly increasing.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum GradientSpec {
    Ramp(Gradient),
    Segments(Vec<Gradient>),
}

impl GradientSpec {
    /// The segments with the key each is reported under.
    pub fn segments(&self) -> Vec<(String, Gradient)> {
        match self {
            GradientSpec::Ramp(g) => vec![("gradient".into(), *g)],
            GradientSpec::Segments(v) => v
                .iter()
                .enumerate()
                .map(|(i, g)| (format!("gradient[{i}]"), *g))
                .collect(),
        }
    }
}

impl<'de> Deserialize<'de> for GradientSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(d)? {
            v @ toml::Value::Table(_) => Gradient::deserialize(v)
                .map(GradientSpec::Ramp)
                .map_err(|e| D::Error::custom(format!("gradient: {}", e.message()))),
            toml::Value::Array(a) => a
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    Gradient::deserialize(v)
                        .map_err(|e| D::Error::custom(format!("gradient[{i}]: {}", e.message())))
                })
                .collect::<Result<Vec<_>, _>>()
                .map(GradientSpec::Segments),
            _ => Err(D::Error::custom(
                "gradient: must be a table ([gradient]) or an array of tables ([[gradient]])",
            )),
        }
    }
}

/// The driver of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DriverSpec {
    /// Speed mode: ramp-limited demand, PI on the measured (Hall) motor speed.
    Speed {
        #[serde(default)]
        profile: Option<Vec<[f64; 2]>>,
        #[serde(default)]
        profile_csv: Option<PathBuf>,
        #[serde(default = "default_ramp")]
        ramp_rpm_per_s: f64,
        #[serde(default = "default_kp")]
        kp: f64,
        #[serde(default = "default_ki")]
        ki: f64,
        #[serde(default = "default_gain_scale")]
        gain_scale_nm_per_rpm: f64,
        /// Remove the torque from this time on (coast-down).
        #[serde(default)]
        release_at_s: Option<f64>,
        /// Hold the brakes at a stop (`SpeedDriver::braking_at_stops`).
        #[serde(default)]
        brake_at_stop: bool,
    },
    /// Torque mode: rate-limited pedal torque, optional speed limit.
    Torque {
        #[serde(default)]
        profile: Option<Vec<[f64; 2]>>,
        #[serde(default)]
        profile_csv: Option<PathBuf>,
        #[serde(default = "default_rate")]
        rate_nm_per_s: f64,
        #[serde(default)]
        speed_limit_rpm: Option<f64>,
    },
    /// Torque mode with the rear brakes applied (locked wheels, §5.2.2).
    Locked {
        #[serde(default)]
        profile: Option<Vec<[f64; 2]>>,
        #[serde(default)]
        profile_csv: Option<PathBuf>,
        #[serde(default = "default_locked_rate")]
        rate_nm_per_s: f64,
    },
}

fn default_ramp() -> f64 {
    1000.0
}
fn default_kp() -> f64 {
    80.0
}
fn default_ki() -> f64 {
    1.0
}
fn default_gain_scale() -> f64 {
    crate::synth::plant::driver::DEFAULT_GAIN_SCALE_NM_PER_RPM
}
fn default_rate() -> f64 {
    500.0
}
fn default_locked_rate() -> f64 {
    1.0e6
}

/// Largest time step allowed in a profile CSV, s: a longer interval is a gap.
pub const CSV_MAX_GAP_S: f64 = 1.0;

/// A scenario ready to run: parsed, validated, vehicle and profile loaded.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub file: ScenarioFile,
    /// The scenario file's text (recorded as metadata).
    pub text: String,
    /// The scenario file name (no directory, so recordings do not depend on
    /// where they were made).
    pub name: String,
    pub vehicle: Vehicle,
    pub vehicle_text: String,
    pub profile: Profile,
}

impl Scenario {
    /// Reads, parses and validates a scenario file, its vehicle and profile.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        let text = config::read_text(path)?;
        Scenario::from_toml_str(&text, path)
    }

    /// Parses scenario text; `path` labels errors and anchors relative paths.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Scenario, ConfigError> {
        let file: ScenarioFile = config::parse_toml(text, path)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let (vehicle, vehicle_text) = match &file.vehicle {
            Some(v) => {
                let vp = dir.join(v);
                let t = config::read_text(&vp)?;
                (Vehicle::from_toml_str(&t, &vp)?, t)
            }
            None => (Vehicle::thesis(), THESIS_VEHICLE_TOML.to_string()),
        };
        validate(&file, path)?;
        let (profile, csv) = match &file.driver {
            DriverSpec::Speed {
                profile,
                profile_csv,
                ..
            }
            | DriverSpec::Torque {
                profile,
                profile_csv,
                ..
            }
            | DriverSpec::Locked {
                profile,
                profile_csv,
                ..
            } => (profile, profile_csv),
        };
        let profile = match (profile, csv) {
            (Some(p), None) => {
                for (i, row) in p.iter().enumerate() {
                    let key = format!("driver.profile[{i}]");
                    if !row[0].is_finite() || !row[1].is_finite() {
                        return Err(ConfigError::invalid(
                            path,
                            key,
                            "time and value must be finite numbers",
                        ));
                    }
                    if i > 0 && row[0] < p[i - 1][0] {
                        return Err(ConfigError::invalid(path, key, "time goes backwards"));
                    }
                }
                if p.is_empty() {
                    return Err(ConfigError::invalid(
                        path,
                        "driver.profile",
                        "needs at least one point",
                    ));
                }
                Profile::new(p.iter().map(|r| (r[0], r[1])).collect())
            }
            (None, Some(c)) => read_profile_csv(&dir.join(c))?,
            _ => {
                return Err(ConfigError::invalid(
                    path,
                    "driver",
                    "give exactly one of `profile` and `profile_csv`",
                ));
            }
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Scenario {
            file,
            text: text.to_string(),
            name,
            vehicle,
            vehicle_text,
            profile,
        })
    }

    /// The gradient as the plant's road (`None`: level).
    pub fn road(&self) -> Option<Road> {
        let segs: Vec<(f64, f64)> = self
            .file
            .gradient
            .as_ref()?
            .segments()
            .iter()
            .map(|(_, g)| (g.start_m, g.angle_deg.to_radians()))
            .collect();
        Road::new(&segs)
    }

    /// Sensor noise in effect.
    pub fn noise(&self) -> SensorNoise {
        if self.file.sensor_noise {
            self.file.noise
        } else {
            SensorNoise::none()
        }
    }

    /// The scenario's driver.
    pub fn driver(&self) -> Box<dyn Driver> {
        let p = self.profile.clone();
        match &self.file.driver {
            DriverSpec::Speed {
                ramp_rpm_per_s,
                kp,
                ki,
                gain_scale_nm_per_rpm,
                release_at_s,
                brake_at_stop,
                ..
            } => Box::new(
                SpeedDriver::new(
                    p,
                    *ramp_rpm_per_s,
                    SpeedPi::new(*kp, *ki, *gain_scale_nm_per_rpm),
                    *release_at_s,
                )
                .braking_at_stops(*brake_at_stop),
            ),
            DriverSpec::Torque {
                rate_nm_per_s,
                speed_limit_rpm,
                ..
            } => Box::new(TorqueDriver::new(
                p,
                *rate_nm_per_s,
                *speed_limit_rpm,
                false,
            )),
            DriverSpec::Locked { rate_nm_per_s, .. } => {
                Box::new(TorqueDriver::new(p, *rate_nm_per_s, None, true))
            }
        }
    }

    /// 0 for speed mode, 1 for torque modes.
    pub fn mode_code(&self) -> i64 {
        match self.file.driver {
            DriverSpec::Speed { .. } => 0,
            _ => 1,
        }
    }
}

fn validate(f: &ScenarioFile, path: &Path) -> Result<(), ConfigError> {
    require_positive(path, "duration_s", f.duration_s)?;
    require_non_negative(path, "load_kg", f.load_kg)?;
    if !f.initial_speed_mps.is_finite() {
        return Err(ConfigError::invalid(
            path,
            "initial_speed_mps",
            "must be finite",
        ));
    }
    if let Some(spec) = &f.gradient {
        let segs = spec.segments();
        if segs.is_empty() {
            return Err(ConfigError::invalid(
                path,
                "gradient",
                "needs at least one segment",
            ));
        }
        for (i, (key, g)) in segs.iter().enumerate() {
            require_non_negative(path, &format!("{key}.start_m"), g.start_m)?;
            if i > 0 && g.start_m <= segs[i - 1].1.start_m {
                return Err(ConfigError::invalid(
                    path,
                    format!("{key}.start_m"),
                    format!(
                        "segments must start in increasing order: {} m after {} m",
                        g.start_m,
                        segs[i - 1].1.start_m
                    ),
                ));
            }
            if !(g.angle_deg.is_finite() && g.angle_deg.abs() < 45.0) {
                return Err(ConfigError::invalid(
                    path,
                    format!("{key}.angle_deg"),
                    "must be finite, |angle| < 45 degrees",
                ));
            }
        }
    }
    let m = &f.model;
    require_positive(path, "model.step_us", m.step_us)?;
    if m.step_us > 1000.0 {
        return Err(ConfigError::invalid(
            path,
            "model.step_us",
            "at most 1000 µs",
        ));
    }
    // the recorder samples every 1 ms: steps must divide it
    if (1_000_000.0 / (m.step_us * 1000.0).round()).fract() != 0.0 {
        return Err(ConfigError::invalid(
            path,
            "model.step_us",
            "must divide 1000 µs exactly",
        ));
    }
    require_non_negative(path, "model.current_loop_tau_ms", m.current_loop_tau_ms)?;
    let n = &f.noise;
    for (k, v) in [
        ("noise.hall_edge_placement_deg", n.hall_edge_placement_deg),
        ("noise.edge_timing_jitter_us", n.edge_timing_jitter_us),
        ("noise.accel_noise_mps2", n.accel_noise_mps2),
        ("noise.accel_lsb_mps2", n.accel_lsb_mps2),
        (
            "noise.wheel_magnet_placement_mm",
            n.wheel_magnet_placement_mm,
        ),
    ] {
        require_non_negative(path, k, v)?;
    }
    match &f.driver {
        DriverSpec::Speed {
            ramp_rpm_per_s,
            kp,
            ki,
            gain_scale_nm_per_rpm,
            release_at_s,
            ..
        } => {
            require_positive(path, "driver.ramp_rpm_per_s", *ramp_rpm_per_s)?;
            require_non_negative(path, "driver.kp", *kp)?;
            require_non_negative(path, "driver.ki", *ki)?;
            require_positive(path, "driver.gain_scale_nm_per_rpm", *gain_scale_nm_per_rpm)?;
            if let Some(r) = release_at_s {
                require_non_negative(path, "driver.release_at_s", *r)?;
            }
        }
        DriverSpec::Torque {
            rate_nm_per_s,
            speed_limit_rpm,
            ..
        } => {
            require_positive(path, "driver.rate_nm_per_s", *rate_nm_per_s)?;
            if let Some(l) = speed_limit_rpm {
                require_positive(path, "driver.speed_limit_rpm", *l)?;
            }
        }
        DriverSpec::Locked { rate_nm_per_s, .. } => {
            require_positive(path, "driver.rate_nm_per_s", *rate_nm_per_s)?;
        }
    }
    Ok(())
}

/// Reads a profile time series: a header `time_s,<name>` then rows of two
/// numbers. Rejects, naming the row: wrong column count, non-numbers,
/// NaN/Inf, duplicate or backwards time, gaps over [`CSV_MAX_GAP_S`].
pub fn read_profile_csv(path: &Path) -> Result<Profile, ConfigError> {
    profile_from_csv_str(&config::read_text(path)?, path)
}

/// Parses profile CSV text as [`read_profile_csv`] does; `path` labels
/// errors.
pub fn profile_from_csv_str(text: &str, path: &Path) -> Result<Profile, ConfigError> {
    let mut points: Vec<(f64, f64)> = Vec::new();
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let header = lines
        .next()
        .ok_or_else(|| ConfigError::invalid(path, "row 1", "empty file"))?;
    let cols: Vec<&str> = header.1.split(',').map(str::trim).collect();
    if cols.len() != 2 || cols[0] != "time_s" {
        return Err(ConfigError::invalid(
            path,
            "row 1",
            format!("header must be `time_s,<value>`, got `{}`", header.1.trim()),
        ));
    }
    for (i, line) in lines {
        let row = format!("row {}", i + 1);
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != 2 {
            return Err(ConfigError::invalid(
                path,
                row,
                format!("expected 2 columns, got {}", cells.len()),
            ));
        }
        let mut nums = [0.0; 2];
        for (k, c) in cells.iter().enumerate() {
            let v: f64 = c.parse().map_err(|_| {
                ConfigError::invalid(
                    path,
                    row.clone(),
                    format!("column {}: `{c}` is not a number", cols[k]),
                )
            })?;
            if !v.is_finite() {
                return Err(ConfigError::invalid(
                    path,
                    row,
                    format!("column {}: {c} is not finite", cols[k]),
                ));
            }
            nums[k] = v;
        }
        if let Some(&(t0, _)) = points.last() {
            if nums[0] == t0 {
                return Err(ConfigError::invalid(
                    path,
                    row,
                    format!("duplicate time {t0} s"),
                ));
            }
            if nums[0] < t0 {
                return Err(ConfigError::invalid(
                    path,
                    row,
                    format!("time goes backwards ({} s after {t0} s)", nums[0]),
                ));
            }
            if nums[0] - t0 > CSV_MAX_GAP_S {
                return Err(ConfigError::invalid(
                    path,
                    row,
                    format!(
                        "gap of {:.3} s after {t0} s (at most {CSV_MAX_GAP_S} s)",
                        nums[0] - t0
                    ),
                ));
            }
        }
        points.push((nums[0], nums[1]));
    }
    if points.is_empty() {
        return Err(ConfigError::invalid(path, "row 2", "no data rows"));
    }
    Ok(Profile::new(points))
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
duration_s = 2.0
seed = 3
[driver]
kind = "torque"
profile = [[0.0, 10.0]]
"#;

    #[test]
    fn parses_and_defaults() {
        let s = Scenario::from_toml_str(OK, Path::new("s.toml")).expect("valid");
        assert_eq!(s.file.surface, Surface::Dry);
        assert!(s.file.sensor_noise);
        assert_eq!(s.file.model, ModelOptions::default());
        assert_eq!(s.mode_code(), 1);
    }

    #[test]
    fn unknown_keys_are_rejected_everywhere() {
        for bad in [
            OK.replace("seed = 3", "seed = 3\nsead = 4"),
            OK.replace("kind = \"torque\"", "kind = \"torque\"\nrate = 5.0"),
            OK.replace("[driver]", "[model]\nthree_mas = true\n[driver]"),
        ] {
            let e = Scenario::from_toml_str(&bad, Path::new("s.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("s.toml") && e.contains("unknown field"), "{e}");
        }
    }

    #[test]
    fn gradient_as_one_table_or_segments() {
        let one = OK.replace(
            "[driver]",
            "[gradient]\nstart_m = 5.0\nangle_deg = 5.0\n[driver]",
        );
        let s = Scenario::from_toml_str(&one, Path::new("s.toml")).expect("valid");
        let road = s.road().expect("a road");
        assert_eq!(
            road.segments().collect::<Vec<_>>(),
            vec![(5.0, 5f64.to_radians())]
        );
        // the same ramp as a one-element array: the same road
        let arr = OK.replace(
            "[driver]",
            "[[gradient]]\nstart_m = 5.0\nangle_deg = 5.0\n[driver]",
        );
        let a = Scenario::from_toml_str(&arr, Path::new("s.toml")).expect("valid");
        assert_eq!(a.road(), s.road());
        let up_down = OK.replace(
            "[driver]",
            "[[gradient]]\nstart_m = 5.0\nangle_deg = 4.0\n\
             [[gradient]]\nstart_m = 15.0\nangle_deg = 0.0\n\
             [[gradient]]\nstart_m = 25.0\nangle_deg = -4.0\n[driver]",
        );
        let u = Scenario::from_toml_str(&up_down, Path::new("s.toml")).expect("valid");
        let road = u.road().unwrap();
        assert_eq!(road.segments().count(), 3);
        assert!((road.height(35.0)).abs() < 1e-12, "back down to 0");
        assert!(Scenario::from_toml_str(OK, Path::new("s.toml"))
            .unwrap()
            .road()
            .is_none());
    }

    #[test]
    fn bad_gradient_segments_name_file_and_key() {
        let cases = [
            (
                "[[gradient]]\nstart_m = 5.0\nangle_deg = 4.0\n[[gradient]]\nstart_m = 5.0\nangle_deg = 0.0\n",
                "gradient[1].start_m",
            ),
            (
                "[[gradient]]\nstart_m = 5.0\nangle_deg = 4.0\n[[gradient]]\nstart_m = 9.0\nangle_deg = 50.0\n",
                "gradient[1].angle_deg",
            ),
            ("[gradient]\nstart_m = -1.0\nangle_deg = 4.0\n", "gradient.start_m"),
            (
                "[[gradient]]\nstart_m = 5.0\nangle_deg = 4.0\n[[gradient]]\nstart_m = 9.0\nangle = 1.0\n",
                "gradient[1]",
            ),
            ("[gradient]\nstart_m = 5.0\nangle = 4.0\n", "gradient"),
            ("gradient = 3.0\n", "gradient"),
            ("gradient = []\n", "gradient"),
        ];
        for (g, key) in cases {
            let text = OK.replace("[driver]", &format!("{g}[driver]"));
            let e = Scenario::from_toml_str(&text, Path::new("s.toml"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("s.toml") && e.contains(key), "{key}: {e}");
        }
    }

    #[test]
    fn bad_values_name_their_key() {
        let e = Scenario::from_toml_str(
            &OK.replace("seed = 3", "seed = 3\nload_kg = -5.0"),
            Path::new("s.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("load_kg"), "{e}");
        let e = Scenario::from_toml_str(
            &OK.replace(
                "profile = [[0.0, 10.0]]",
                "profile = [[1.0, 10.0], [0.5, 0.0]]",
            ),
            Path::new("s.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("driver.profile[1]") && e.contains("backwards"),
            "{e}"
        );
    }
}
