//! `drivebench replay` through the real binary: summaries, frames written as
//! Parquet and as a trace, and the bad inputs refused before the first tick.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use drivebench::design::calibration::Calibration;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn drivebench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_drivebench"))
        .current_dir(repo())
        .args(args)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("drivebench-replay-{}", std::process::id()));
    fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn replay_prints_the_summary_and_json() {
    let o = drivebench(&[
        "replay",
        "recordings/speed_2000rpm_0kg.mcap",
        "--pipeline",
        "kf4",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let t = text(&o);
    for needle in [
        "pipeline kf4",
        "IAE motor",
        "NVR vehicle",
        "fixed point against the f64 twin",
        "cycles per frame",
    ] {
        assert!(t.contains(needle), "{needle}: {t}");
    }
    let o = drivebench(&[
        "replay",
        "recordings/speed_2000rpm_0kg.mcap",
        "--pipeline",
        "kf5-rls",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["pipeline"], "kf5-rls");
    assert!(
        v["accuracy"]["iae_vehicle_pu"].as_f64().unwrap() < 0.2,
        "{v}"
    );
    assert!(v["mass"].is_object());
}

#[cfg(feature = "parquet")]
#[test]
fn frames_as_parquet_match_the_trace() {
    use polars::prelude::*;
    let pq = tmp("frames.parquet");
    let tr = tmp("frames.dbtrace");
    for out in [&pq, &tr] {
        let o = drivebench(&[
            "replay",
            "recordings/locked_50pct.mcap",
            "--pipeline",
            "kf5",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    }
    let trace = drivebench::golden::trace_file::read(&tr).unwrap();
    let df = ParquetReader::new(fs::File::open(&pq).unwrap())
        .finish()
        .unwrap();
    assert_eq!(df.height() as u64, trace.header.frames);
    let width = trace.header.fields.len();
    for (j, f) in trace.header.fields.iter().enumerate() {
        let col: Vec<i32> = df
            .column(&f.name)
            .unwrap()
            .i32()
            .unwrap()
            .into_no_null_iter()
            .collect();
        let expected: Vec<i32> = trace
            .values
            .iter()
            .skip(j)
            .step_by(width)
            .copied()
            .collect();
        assert_eq!(col, expected, "{}", f.name);
    }
}

#[test]
fn a_calibration_for_another_model_is_refused_before_the_first_tick() {
    let o = drivebench(&[
        "replay",
        "recordings/locked_50pct.mcap",
        "--pipeline",
        "kf5",
        "--calibration",
        "calibrations/kf4-thesis.toml",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let t = text(&o);
    assert!(
        t.contains("kf4") && t.contains("kf5") && t.contains("calibration"),
        "{t}"
    );
    assert!(!t.contains("frames"), "{t}");
}

#[test]
fn a_constant_in_the_wrong_q_format_is_refused() {
    let file = tmp("wrong-format.toml");
    let mut cal = Calibration::load(&repo().join("calibrations/kf5-thesis.toml")).unwrap();
    let e = &mut cal.backlash_switch.half_gap_rpm_s;
    e.format = drivebench::q::QFormat::new(16).unwrap();
    e.raw = e.format.quantize(e.value).unwrap();
    cal.save(&file).unwrap();
    let o = drivebench(&[
        "replay",
        "recordings/locked_50pct.mcap",
        "--calibration",
        file.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let t = text(&o);
    assert!(
        t.contains("backlash_switch.half_gap_rpm_s")
            && t.contains("I16Q16")
            && t.contains("I14Q18"),
        "{t}"
    );
}

#[test]
fn bad_recordings_and_pipelines_exit_2() {
    let o = drivebench(&["replay", "recordings/nope.mcap"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("nope.mcap"), "{}", text(&o));
    let junk = tmp("junk.mcap");
    fs::write(&junk, b"\x89MCAP0\r\ntruncated").unwrap();
    let o = drivebench(&["replay", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!text(&o).contains("panicked"), "{}", text(&o));
    let o = drivebench(&[
        "replay",
        "recordings/locked_50pct.mcap",
        "--pipeline",
        "kf7",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("unknown pipeline `kf7`"), "{}", text(&o));
    let o = drivebench(&[
        "replay",
        "recordings/locked_50pct.mcap",
        "-o",
        tmp("x.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}
