//! The fuzz targets: each takes an input's bytes to the real library entry
//! point a file of its kind goes through. `Err` is a rejected input (fine);
//! a panic, an abort, more than the memory cap or the time limit is a
//! crash. `tests/library/fuzz_regressions.rs` includes this module to replay the
//! regression inputs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use drivebench::calibration::loader::model_of;
use drivebench::design::calibration::Calibration;
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::replay::{run_plain, DriveInputs};
use drivebench::synth::scenario::{profile_from_csv_str, Scenario};
use drivebench::vehicle::Vehicle;

/// Every target, by name.
pub const TARGETS: [&str; 9] = [
    "mcap",
    "golden",
    "calibration",
    "scenario",
    "vehicle",
    "profile",
    "csv-log",
    "candump",
    "import-mapping",
];

/// The mappings and DBC the log targets import with (the shipped fixtures).
const CSV_MAPPING: &str = include_str!("../../../tests/fixtures/import/csv_1ms.toml");
const CANDUMP_MAPPING: &str = include_str!("../../../tests/fixtures/import/candump_500us.toml");
const THESIS_DBC: &str = include_str!("../../../tests/fixtures/import/thesis.dbc");

/// Imports a log; an import that succeeds must give a recording that the
/// strict reader reads back as it was (a panic otherwise: a bug, not a
/// rejected input).
fn import_log(log: &[u8], name: &str, mapping: &str, dbc: Option<&str>) -> Result<(), String> {
    let imported = drivebench::import::import(&drivebench::import::Inputs {
        log_name: name,
        log,
        mapping_name: "fuzz-mapping.toml",
        mapping_text: mapping,
        dbc: dbc.map(|d| ("thesis.dbc", d)),
    })
    .map_err(|e| e.to_string())?;
    let _ = imported.report.to_string();
    let path = Path::new("fuzz-import.mcap");
    let bytes = drivebench::recording::to_mcap_bytes(&imported.recording, path)
        .unwrap_or_else(|e| panic!("an imported recording does not encode: {e}"));
    let back = drivebench::recording::from_mcap_bytes(&bytes, path)
        .unwrap_or_else(|e| panic!("the reader refuses an imported recording: {e}"));
    assert!(
        back == imported.recording,
        "an imported recording reads back different"
    );
    Ok(())
}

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
            // the loader (src/calibration/loader.rs) builds every pipeline of its model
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
            let _ = (s.driver(), s.road(), s.noise(), s.mode_code());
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
        "csv-log" => import_log(bytes, "fuzz.csv", CSV_MAPPING, None),
        "candump" => import_log(bytes, "fuzz.candump", CANDUMP_MAPPING, Some(THESIS_DBC)),
        // a mapping, on a short log of its format
        "import-mapping" => {
            let mapping = text(bytes)?;
            if mapping.contains("candump") {
                static LOG: OnceLock<Vec<u8>> = OnceLock::new();
                let log = LOG.get_or_init(|| candump_seed(30, 0));
                import_log(log, "fuzz.candump", mapping, Some(THESIS_DBC))
            } else {
                static LOG: OnceLock<Vec<u8>> = OnceLock::new();
                let log = LOG.get_or_init(|| csv_log_seed(30, 0));
                import_log(log, "fuzz.csv", mapping, None)
            }
        }
        other => Err(format!("unknown target `{other}`")),
    }
}

/// The controller's variables at sample `k` of a made-up drive: torque,
/// Hall speed and Hall edge position (a ramp, then a reversal).
fn log_sample(k: usize, per_ms: usize) -> (f64, f64, i64) {
    let t = k as f64 / per_ms as f64;
    let torque = if t < 40.0 { 25.0 } else { -25.0 };
    let speed = 30.0 * t.min(40.0) - 20.0 * (t - 40.0).max(0.0);
    let edges = (speed * t * 24.0 / 60_000.0) as i64;
    (torque, speed, edges)
}

/// A CSV log as `tests/fixtures/import/csv_1ms.toml` reads it: `n` rows of
/// 1 ms, jitter, a dropped row, the 16-bit Hall counter wrapping.
pub fn csv_log_seed(n: usize, variant: u64) -> Vec<u8> {
    let mut s = String::from("# seed log\ntime_s,torque_nm,hall_rpm,hall_pos\n");
    for k in 0..n {
        if variant == 0 && k == n / 2 {
            continue;
        }
        let (torque, speed, edges) = log_sample(k, 1);
        let us = 1_703_059_200_000_000u64 + k as u64 * 1000 + (k as u64 * 37) % 200;
        s.push_str(&format!(
            "{}.{:06},{torque:.2},{speed:.3},{}\n",
            us / 1_000_000,
            us % 1_000_000,
            (edges + 65_530).rem_euclid(65_536)
        ));
    }
    s.into_bytes()
}

/// A candump log as `tests/fixtures/import/candump_500us.toml` and
/// `thesis.dbc` read it: `n` LOG_500US samples of 500 µs sent 40 at a time,
/// the 16-bit CPU timer and the 8-bit Hall counter wrapping, a heartbeat
/// frame of another id.
pub fn candump_seed(n: usize, variant: u64) -> Vec<u8> {
    let mut s = String::new();
    for k in 0..n {
        if variant == 0 && k == n / 3 {
            continue;
        }
        let burst = k / 40;
        let sent = 1_703_059_200_000_000u64 + (burst as u64 + 1) * 20_000 + (k % 40) as u64 * 130;
        if k % 40 == 0 {
            s.push_str(&format!(
                "({}.{:06}) can0 100#0100\n",
                sent / 1_000_000,
                sent % 1_000_000
            ));
        }
        let (torque, speed, edges) = log_sample(k, 2);
        let cpu = (65_000 + k as i64 * 50).rem_euclid(65_536) as u16;
        let mut d = Vec::new();
        d.extend_from_slice(&cpu.to_le_bytes());
        d.extend_from_slice(&((torque * 100.0) as i16).to_le_bytes());
        d.extend_from_slice(&((speed * 8.0) as i16).to_le_bytes());
        d.push((edges + 250).rem_euclid(256) as u8);
        d.push((k % 40) as u8);
        let hex: String = d.iter().map(|b| format!("{b:02X}")).collect();
        s.push_str(&format!(
            "({}.{:06}) can0 501#{hex}\n",
            sent / 1_000_000,
            sent % 1_000_000
        ));
    }
    s.into_bytes()
}
