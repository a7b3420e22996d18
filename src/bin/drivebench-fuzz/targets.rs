//! The fuzz targets: each takes an input's bytes to the real library entry
//! point a file of its kind goes through. `Err` is a rejected input (fine);
//! a panic, an abort, more than the memory cap or the time limit is a
//! crash. `tests/fuzz_regressions.rs` includes this module to replay the
//! regression inputs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use drivebench::design::calibration::Calibration;
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::loader::model_of;
use drivebench::replay::{run_plain, DriveInputs};
use drivebench::scenario::{profile_from_csv_str, Scenario};
use drivebench::vehicle::Vehicle;

/// Every target, by name.
pub const TARGETS: [&str; 6] = [
    "mcap",
    "golden",
    "calibration",
    "scenario",
    "vehicle",
    "profile",
];

/// The repository root (seeds, regression inputs, the scenario anchor).
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A file name for errors; for scenarios also the directory their relative
/// paths (vehicle, profile CSV) resolve against: the shipped `recordings/`.
fn anchor(name: &str) -> PathBuf {
    repo_root().join("recordings").join(name)
}

fn text(bytes: &[u8]) -> Result<&str, String> {
    std::str::from_utf8(bytes).map_err(|e| e.to_string())
}

/// 20 ms of drive, to run a loaded calibration through its pipelines.
fn short_drive() -> &'static DriveInputs {
    static INPUTS: OnceLock<DriveInputs> = OnceLock::new();
    INPUTS.get_or_init(|| DriveInputs::one_mass_drive(0.02, 500.0))
}

/// Runs `target` on `bytes`: `Ok` if accepted, `Err` with the reason if
/// rejected. Panics are the caller's to catch.
pub fn run(target: &str, bytes: &[u8]) -> Result<(), String> {
    match target {
        "mcap" => drivebench::recording::from_mcap_bytes(bytes, Path::new("fuzz.mcap"))
            .map(drop)
            .map_err(|e| e.to_string()),
        "golden" => drivebench::golden::trace_file::decode(bytes, Path::new("fuzz.dbtrace"))
            .map(drop)
            .map_err(|e| e.to_string()),
        "calibration" => {
            let cal = Calibration::from_toml_str(text(bytes)?, Path::new("fuzz.toml"))
                .map_err(|e| e.to_string())?;
            // the loader (src/loader.rs) builds every pipeline of its model
            // and runs a few ticks
            for kind in PipelineKind::ALL {
                if model_of(kind).0 == cal.meta.model {
                    run_plain(&cal, kind, short_drive()).map_err(|e| e.to_string())?;
                }
            }
            Ok(())
        }
        "scenario" => {
            let s = Scenario::from_toml_str(text(bytes)?, &anchor("fuzz-scenario.toml"))
                .map_err(|e| e.to_string())?;
            let _ = (s.driver(), s.ramp(), s.noise(), s.mode_code());
            Ok(())
        }
        "vehicle" => Vehicle::from_toml_str(text(bytes)?, Path::new("fuzz-vehicle.toml"))
            .map(drop)
            .map_err(|e| e.to_string()),
        "profile" => {
            let mut p = profile_from_csv_str(text(bytes)?, Path::new("fuzz-profile.csv"))
                .map_err(|e| e.to_string())?;
            for t in [-1.0, 0.0, 0.5, 1e9] {
                p.at(t);
            }
            Ok(())
        }
        other => Err(format!("unknown target `{other}`")),
    }
}
