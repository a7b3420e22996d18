//! On-target measurements of a build (`drivebench costs --fit FILE`): what a
//! team reads from a cycle counter or the TI profiler, per block and/or per
//! 1 ms frame, with the recording the target ran and the build's
//! description. Format (`data/measurements/example.toml`):
//!
//! ```toml
//! description = "estimators compiled from C, code and constants in flash"
//! [build]            # every flag of `drivebench::cpu::Build`
//! dense_rows = true
//! ...
//! [[measurement]]
//! recording = "../../recordings/speed_2000rpm_200kg.mcap"  # from this file
//! pipeline = "kf5-rls"
//! block = "frame"    # or a block of `drivebench profile` (per call)
//! mean = 922.5       # cycles
//! max = 1780         # cycles, optional: checked, not fitted
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::cpu::Build;
use crate::firmware::pipeline::PipelineKind;
use crate::util::config::{self, ConfigError};

/// The `block` that means the whole 1 ms frame.
pub const FRAME: &str = "frame";

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    description: String,
    build: Build,
    #[serde(default)]
    measurement: Vec<FileMeasurement>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileMeasurement {
    recording: PathBuf,
    pipeline: String,
    #[serde(default)]
    calibration: Option<PathBuf>,
    block: String,
    mean: f64,
    #[serde(default)]
    max: Option<f64>,
}

/// One measurement: mean (and maybe max) cycles of a block per call, or of
/// the frame, over a replay of `recording`.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// Resolved against the measurement file's directory.
    pub recording: PathBuf,
    pub pipeline: PipelineKind,
    /// Resolved; `None`: the pipeline's shipped calibration.
    pub calibration: Option<PathBuf>,
    /// A block name, or [`FRAME`].
    pub block: String,
    pub mean: f64,
    pub max: Option<f64>,
}

/// A measurement file.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurements {
    pub file: PathBuf,
    pub description: String,
    pub build: Build,
    pub measurements: Vec<Measurement>,
}

impl Measurements {
    pub fn load(file: &Path) -> Result<Measurements, ConfigError> {
        Measurements::from_toml_str(&config::read_text(file)?, file)
    }

    /// Parses and validates; paths are taken from `file`'s directory.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Measurements, ConfigError> {
        let raw: File = config::parse_toml(text, file)?;
        if raw.description.trim().is_empty() {
            return Err(ConfigError::invalid(
                file,
                "description",
                "say which build was measured (compiler, options, memory map)",
            ));
        }
        let dir = file.parent().unwrap_or(Path::new(""));
        let measurements = raw
            .measurement
            .into_iter()
            .enumerate()
            .map(|(i, m)| {
                let key = |field: &str| format!("measurement[{i}].{field}");
                let pipeline = PipelineKind::parse(&m.pipeline)
                    .map_err(|e| ConfigError::invalid(file, key("pipeline"), e))?;
                let cycles = |field: &str, v: f64| {
                    if v.is_finite() && v >= 0.0 {
                        Ok(v)
                    } else {
                        Err(ConfigError::invalid(
                            file,
                            key(field),
                            format!("must be cycles >= 0, got {v}"),
                        ))
                    }
                };
                let mean = cycles("mean", m.mean)?;
                let max = m.max.map(|v| cycles("max", v)).transpose()?;
                if max.is_some_and(|max| max < mean) {
                    return Err(ConfigError::invalid(
                        file,
                        key("max"),
                        format!("{} is below the mean {mean}", max.unwrap_or_default()),
                    ));
                }
                if m.block.trim().is_empty() {
                    return Err(ConfigError::invalid(
                        file,
                        key("block"),
                        format!("name a block of `drivebench profile`, or `{FRAME}`"),
                    ));
                }
                Ok(Measurement {
                    recording: dir.join(&m.recording),
                    pipeline,
                    calibration: m.calibration.map(|c| dir.join(c)),
                    block: m.block,
                    mean,
                    max,
                })
            })
            .collect::<Result<_, ConfigError>>()?;
        Ok(Measurements {
            file: file.to_path_buf(),
            description: raw.description.trim().to_string(),
            build: raw.build,
            measurements,
        })
    }
}

/// Writes a measurement file: `measurements` with the means and maxima of
/// `values` (the model's, to make an example with known terms).
pub fn to_toml(m: &Measurements, values: &[(f64, f64)], header: &str) -> String {
    let mut out = String::new();
    for line in header.lines() {
        out.push_str(&format!("# {line}\n"));
    }
    out.push_str(&format!(
        "description = {}\n\n[build]\n",
        quoted(&m.description)
    ));
    let flags = toml::to_string(&m.build).expect("flags serialise");
    out.push_str(&flags);
    let dir = m.file.parent().unwrap_or(Path::new(""));
    let rel = |p: &Path| pathdiff(p, dir).display().to_string().replace('\\', "/");
    for (x, (mean, max)) in m.measurements.iter().zip(values) {
        out.push_str("\n[[measurement]]\n");
        out.push_str(&format!("recording = {}\n", quoted(&rel(&x.recording))));
        out.push_str(&format!("pipeline = {}\n", quoted(x.pipeline.name())));
        if let Some(c) = &x.calibration {
            out.push_str(&format!("calibration = {}\n", quoted(&rel(c))));
        }
        out.push_str(&format!("block = {}\n", quoted(&x.block)));
        out.push_str(&format!("mean = {mean:.3}\nmax = {max:.0}\n"));
    }
    out
}

/// `s` as a TOML string.
fn quoted(s: &str) -> String {
    toml::Value::from(s).to_string()
}

/// `p` as it was written relative to `dir` (the inverse of `dir.join`).
fn pathdiff(p: &Path, dir: &Path) -> PathBuf {
    p.strip_prefix(dir)
        .map(Path::to_path_buf)
        .unwrap_or_else(|_| p.to_path_buf())
}
