//! `drivebench import` and `add LOG` through the real binary, on logs a
//! user would bring: generated here (seeded, deterministic) from the
//! shipped `recordings/reversal_25nm_pos.mcap` as the thesis' logging would
//! have logged that drive (§5.1) — a 1 ms CSV, the 500 µs samples buffered
//! with CPU timestamps over CAN, and the 20 ms CAN frame — with 1 % of
//! frames dropped, timestamp jitter, and counters that wrap. Each imported
//! recording must replay (kf5) within stated bounds of the original.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;

use drivebench::corpus::Corpus;
use drivebench::cpu::{Budget, CostTable};
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::recording::{read_mcap, Series};
use drivebench::session;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SOURCE: &str = "recordings/reversal_25nm_pos.mcap";

use crate::cli;
use cli::{copy_dir, repo, run as drivebench, run_at as at_root, text, TempDir};

fn fixture(name: &str) -> PathBuf {
    repo().join("tests/fixtures/import").join(name)
}

/// The drive as the controller's variables: torque demand (1 ms) and the
/// Hall speed and edge position (5 ms), in effect at any time.
struct Drive {
    torque: Series,
    speed: Series,
    position: Series,
    end_ns: i64,
}

fn at(s: &Series, t: i64) -> f64 {
    let i = s.times_ns.partition_point(|&x| x <= t);
    s.values[i.max(1) - 1]
}

fn drive() -> Drive {
    let rec = read_mcap(&repo().join(SOURCE)).unwrap();
    let torque = rec.torque_demand().unwrap();
    let end_ns = *torque.times_ns.last().unwrap();
    Drive {
        speed: rec.hall_speed().unwrap(),
        position: rec.series("/sensors/hall", "position_edges").unwrap(),
        torque,
        end_ns,
    }
}

/// Which of `n` samples the logger drops: 1 %, never the first or last.
fn dropped(rng: &mut ChaCha8Rng, n: usize) -> Vec<bool> {
    let mut d: Vec<bool> = (0..n)
        .map(|i| i != 0 && i + 1 != n && rng.random_bool(0.01))
        .collect();
    // a short log drops at least one
    if !d.contains(&true) {
        d[n / 2] = true;
    }
    d
}

/// A 1 ms CSV log, unix time in seconds with ±150 µs jitter, the Hall
/// position as a 16-bit counter (it wraps).
fn csv_log(d: &Drive, seed: u64) -> (String, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (d.end_ns / 1_000_000 + 1) as usize;
    let drop = dropped(&mut rng, n);
    let mut s = String::from("# controller log, 1 ms\ntime_s,torque_nm,hall_rpm,hall_pos\n");
    for (k, &dr) in drop.iter().enumerate() {
        let t = k as i64 * 1_000_000;
        let jitter_us: i64 = rng.random_range(-150..=150);
        if dr {
            continue;
        }
        let ts = 1_703_059_200_000_000i64 + t / 1000 + jitter_us;
        let pos = (at(&d.position, t) as i64 + 65_500).rem_euclid(65_536);
        s.push_str(&format!(
            "{}.{:06},{:.2},{:.3},{}\n",
            ts / 1_000_000,
            ts % 1_000_000,
            at(&d.torque, t),
            at(&d.speed, t),
            pos
        ));
    }
    (s, drop.iter().filter(|&&x| x).count())
}

fn le16(v: i64) -> [u8; 2] {
    (v as u16).to_le_bytes()
}
fn be16(v: i64) -> [u8; 2] {
    (v as u16).to_be_bytes()
}
fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02X}")).collect()
}
fn candump_line(t_us: i64, id: u32, data: &[u8]) -> String {
    format!(
        "({}.{:06}) can0 {:03X}#{}\n",
        t_us / 1_000_000,
        t_us % 1_000_000,
        id,
        hex(data)
    )
}

const UNIX_US: i64 = 1_703_059_200_000_000;

/// The thesis' buffered logging: a LOG_500US frame per 500 µs sample with
/// its CPU timer (10 µs ticks, 16 bits, starting near the wrap, ±20 µs of
/// capture jitter), sent 40 at a time every 20 ms; a heartbeat frame of
/// another id every 100 ms.
fn candump_500us(d: &Drive, seed: u64) -> (String, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (d.end_ns / 500_000 + 1) as usize;
    let drop = dropped(&mut rng, n);
    let mut s = String::new();
    for burst in 0..n.div_ceil(40) {
        let sent = UNIX_US + (burst as i64 + 1) * 20_000 + 300;
        if burst % 5 == 0 {
            s.push_str(&candump_line(sent - 200, 0x100, &[1, 0]));
        }
        for i in 0..40 {
            let k = burst * 40 + i;
            if k >= n {
                break;
            }
            let jitter: i64 = rng.random_range(-2..=2);
            if drop[k] {
                continue;
            }
            let t = k as i64 * 500_000;
            let cpu = (60_000 + k as i64 * 50 + jitter).rem_euclid(65_536);
            let torque = (at(&d.torque, t) * 100.0).round() as i64;
            let speed = (at(&d.speed, t) * 8.0).round() as i64;
            let pos = (at(&d.position, t) as i64 + 200).rem_euclid(256);
            let mut data = Vec::new();
            data.extend_from_slice(&le16(cpu));
            data.extend_from_slice(&le16(torque));
            data.extend_from_slice(&le16(speed));
            data.push(pos as u8);
            data.push(i as u8);
            s.push_str(&candump_line(sent + i as i64 * 130, 0x501, &data));
        }
    }
    (s, drop.iter().filter(|&&x| x).count())
}

/// The 20 ms LOG_20MS frame, timed by its receive time (±1.5 ms jitter).
fn candump_20ms(d: &Drive, seed: u64) -> (String, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (d.end_ns / 20_000_000 + 1) as usize;
    let drop = dropped(&mut rng, n);
    let mut s = String::new();
    for (k, &dr) in drop.iter().enumerate() {
        let jitter: i64 = rng.random_range(-1500..=1500);
        if dr {
            continue;
        }
        let t = k as i64 * 20_000_000;
        let mut data = Vec::new();
        data.extend_from_slice(&be16((at(&d.torque, t) * 100.0).round() as i64));
        data.extend_from_slice(&be16((at(&d.speed, t) * 8.0).round() as i64));
        data.extend_from_slice(&be16(
            (at(&d.position, t) as i64 + 65_500).rem_euclid(65_536),
        ));
        data.push(k as u8);
        data.push(0);
        s.push_str(&candump_line(UNIX_US + t / 1000 + jitter, 0x500, &data));
    }
    (s, drop.iter().filter(|&&x| x).count())
}

/// kf5 replay of a recording: ω_m and v_v per frame, rpm.
fn kf5(recording: &Path) -> (Vec<f64>, Vec<f64>) {
    let corpus = Corpus::open(repo()).unwrap();
    let s = session::run(
        recording,
        PipelineKind::Kf5,
        &corpus.calibration_path(PipelineKind::Kf5),
        &CostTable::shipped(),
        Budget::THESIS,
    )
    .unwrap();
    let col = |name: &str| {
        let t = &s.fixed.trace;
        let j = t.field(name).unwrap();
        let q = match t.fields[j].format {
            drivebench::firmware::frame::Format::Q(q) => q,
            _ => 0,
        };
        t.column(j)
            .map(|v| v as f64 / (1u64 << q) as f64)
            .collect::<Vec<_>>()
    };
    (col("omega_m"), col("v_v"))
}

/// Max and RMS of a − b over the common frames.
fn diff(a: &[f64], b: &[f64]) -> (f64, f64, usize) {
    let n = a.len().min(b.len());
    let (mut max, mut ss) = (0.0f64, 0.0);
    for k in 0..n {
        let d = (a[k] - b[k]).abs();
        max = max.max(d);
        ss += d * d;
    }
    (max, (ss / n as f64).sqrt(), n)
}

struct Case {
    name: &'static str,
    log: String,
    drops: usize,
    mapping: &'static str,
    /// The mapping's policy line replaced (a variant of the fixture).
    variant: Option<(&'static str, &'static str)>,
    dbc: bool,
    /// (ω_m max, ω_m RMS, v_v max, v_v RMS) bounds, rpm.
    bounds: (f64, f64, f64, f64),
}

fn cases() -> Vec<Case> {
    let d = drive();
    let (csv, csv_drops) = csv_log(&d, 16);
    let (c500, c500_drops) = candump_500us(&d, 17);
    let (c20, c20_drops) = candump_20ms(&d, 18);
    vec![
        Case {
            name: "drive.csv",
            log: csv.clone(),
            drops: csv_drops,
            mapping: "csv_1ms.toml",
            variant: None,
            dbc: false,
            bounds: (285.0, 34.0, 100.0, 17.0),
        },
        Case {
            name: "drive_hold.csv",
            log: csv.clone(),
            drops: csv_drops,
            mapping: "csv_1ms.toml",
            variant: Some(("missing_hall = \"stale\"", "missing_hall = \"hold\"")),
            dbc: false,
            bounds: (215.0, 25.0, 100.0, 16.0),
        },
        Case {
            name: "drive500.candump",
            log: c500.clone(),
            drops: c500_drops,
            mapping: "candump_500us.toml",
            variant: None,
            dbc: true,
            bounds: (400.0, 45.0, 145.0, 19.0),
        },
        Case {
            name: "drive500_hold.candump",
            log: c500.clone(),
            drops: c500_drops,
            mapping: "candump_500us.toml",
            variant: Some(("missing_hall = \"stale\"", "missing_hall = \"hold\"")),
            dbc: true,
            bounds: (215.0, 26.0, 100.0, 16.0),
        },
        Case {
            name: "drive20.candump",
            log: c20,
            drops: c20_drops,
            mapping: "candump_20ms.toml",
            variant: None,
            dbc: true,
            // the logs carry no accelerometer, the original does, and kf5
            // carries vv on it in backlash above 500 rpm and through the
            // reversal's ring-out (v_v max 55 -> 83 rpm with the ring-out)
            bounds: (320.0, 60.0, 90.0, 21.0),
        },
    ]
}

fn import(dir: &Path, c: &Case) -> (Output, PathBuf) {
    let log = dir.join(c.name);
    fs::write(&log, &c.log).unwrap();
    let out = dir.join(format!("{}.mcap", c.name.replace('.', "_")));
    let mut mapping = fixture(c.mapping);
    if let Some((from, to)) = c.variant {
        let t = fs::read_to_string(&mapping).unwrap();
        assert!(t.contains(from));
        mapping = dir.join(format!("{}.toml", c.name));
        fs::write(&mapping, t.replace(from, to)).unwrap();
    }
    let dbc = fixture("thesis.dbc");
    let mut args = vec![
        "import",
        log.to_str().unwrap(),
        "--mapping",
        mapping.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--json",
    ];
    if c.dbc {
        args.extend(["--dbc", dbc.to_str().unwrap()]);
    }
    (drivebench(&args), out)
}

#[test]
fn imported_logs_replay_within_stated_bounds_of_the_original() {
    let dir = TempDir::new("import-bounds");
    let (om, ov) = kf5(&repo().join(SOURCE));
    for c in cases() {
        let (o, out) = import(dir.path(), &c);
        assert_eq!(o.status.code(), Some(0), "{}: {}", c.name, text(&o));
        assert!(String::from_utf8_lossy(&o.stderr).contains(&format!("wrote {}", out.display())));
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        // the report counts what the generator did
        assert_eq!(report["dropped"], c.drops as u64, "{}: {report}", c.name);
        assert!(c.drops > 0, "{}: the log drops frames", c.name);
        assert!(report["snapped"].as_u64().unwrap() > 0, "{}", c.name);
        let wraps: u64 = report["counter_wraps"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert!(wraps > 0, "{}: the Hall counter wraps: {report}", c.name);
        if c.name.starts_with("drive500") {
            assert!(report["time_wraps"].as_u64().unwrap() >= 3, "{report}");
        }
        // provenance
        let rec = read_mcap(&out).unwrap();
        let meta = &rec.metadata["drivebench.import"];
        assert_eq!(meta["source_file"], c.name);
        assert_eq!(meta["source_bytes"], c.log.len().to_string());
        if c.variant.is_none() {
            assert_eq!(
                meta["mapping_toml"],
                fs::read_to_string(fixture(c.mapping)).unwrap()
            );
        }
        assert_eq!(meta.contains_key("dbc_fnv1a64"), c.dbc);
        assert!(meta["report"].contains("dropped"), "{meta:?}");
        // the replay
        let (m, v) = kf5(&out);
        let (mmax, mrms, n) = diff(&m, &om);
        let (vmax, vrms, _) = diff(&v, &ov);
        println!(
            "{}: {} dropped; omega_m max {mmax:.1} rms {mrms:.2} rpm; v_v max {vmax:.1} rms {vrms:.2} rpm over {n} frames (original {} frames)",
            c.name,
            c.drops,
            om.len()
        );
        assert!(n + 20 >= om.len(), "{}: {n} of {} frames", c.name, om.len());
        let (a, b, cc, dd) = c.bounds;
        if std::env::var_os("IMPORT_FIGURES").is_some() {
            continue;
        }
        assert!(
            mmax <= a && mrms <= b && vmax <= cc && vrms <= dd,
            "{}: omega_m {mmax:.1}/{mrms:.2}, v_v {vmax:.1}/{vrms:.2} beyond {:?}",
            c.name,
            c.bounds
        );
    }
}

#[test]
fn the_same_log_imports_to_the_same_bytes() {
    let dir = TempDir::new("import-determinism");
    let c = &cases()[1];
    let (o1, out) = import(dir.path(), c);
    assert_eq!(o1.status.code(), Some(0), "{}", text(&o1));
    let a = fs::read(&out).unwrap();
    fs::remove_file(&out).unwrap();
    let (o2, _) = import(dir.path(), c);
    assert_eq!(o2.status.code(), Some(0));
    assert_eq!(a, fs::read(&out).unwrap());
}

#[test]
fn csv_and_candump_logs_add_bless_and_gate() {
    let dir = TempDir::new("import-gate");
    let root = dir.path().join("corpus");
    fs::create_dir_all(root.join("recordings")).unwrap();
    fs::create_dir_all(root.join("golden")).unwrap();
    copy_dir(&repo().join("calibrations"), &root.join("calibrations"));
    fs::write(root.join("golden/manifest.toml"), "").unwrap();
    let all = cases();
    let dbc = fixture("thesis.dbc");
    for (c, name) in [(&all[0], "field_csv"), (&all[2], "field_can500")] {
        let log = dir.path().join(c.name);
        fs::write(&log, &c.log).unwrap();
        let mapping = fixture(c.mapping);
        let mut args = vec![
            "add",
            log.to_str().unwrap(),
            "--mapping",
            mapping.to_str().unwrap(),
            "--name",
            name,
            "--pipelines",
            "kf5,kf5-rls",
        ];
        if c.dbc {
            args.extend(["--dbc", dbc.to_str().unwrap()]);
        }
        let o = at_root(&root, &args);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        assert!(
            text(&o).contains("dropped:"),
            "the import report: {}",
            text(&o)
        );
        let origin =
            fs::read_to_string(root.join(format!("recordings/{name}.origin.toml"))).unwrap();
        assert!(
            origin.contains(c.name) && origin.contains("imported"),
            "{origin}"
        );
        let rec = read_mcap(&root.join(format!("recordings/{name}.mcap"))).unwrap();
        assert!(rec.metadata.contains_key("drivebench.import"));
    }
    let o = at_root(&root, &["bless", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let o = at_root(&root, &["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("4 passed, 0 failed"), "{}", text(&o));
}

/// A malformed input: import exits 2, names the file and the place, and
/// writes nothing.
fn refused(
    dir: &Path,
    log_name: &str,
    log: &str,
    mapping: &str,
    dbc: Option<&str>,
    expect: &[&str],
) {
    let log_path = dir.join(log_name);
    fs::write(&log_path, log).unwrap();
    let map_path = dir.join(format!("{log_name}.map.toml"));
    fs::write(&map_path, mapping).unwrap();
    let dbc_path = dir.join(format!("{log_name}.dbc"));
    let out = dir.join(format!("{log_name}.mcap"));
    let mut args = vec![
        "import".to_string(),
        log_path.display().to_string(),
        "--mapping".into(),
        map_path.display().to_string(),
        "-o".into(),
        out.display().to_string(),
    ];
    if let Some(d) = dbc {
        fs::write(&dbc_path, d).unwrap();
        args.extend(["--dbc".into(), dbc_path.display().to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = drivebench(&args);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{log_name}: {t}");
    for e in expect {
        assert!(t.contains(e), "{log_name}: `{e}` not in: {t}");
    }
    assert!(!out.exists(), "{log_name}: {} was written", out.display());
    let leftovers: Vec<_> = fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{log_name}: {leftovers:?}");
}

#[test]
fn malformed_logs_exit_2_naming_file_and_place_with_nothing_written() {
    let dir = TempDir::new("import-malformed");
    let d = dir.path();
    let csv_map = fs::read_to_string(fixture("csv_1ms.toml")).unwrap();
    let can_map = fs::read_to_string(fixture("candump_500us.toml")).unwrap();
    let dbc = fs::read_to_string(fixture("thesis.dbc")).unwrap();
    let head = "time_s,torque_nm,hall_rpm,hall_pos\n";
    let rows = |ts: &[&str]| -> String {
        let mut s = head.to_string();
        for t in ts {
            s.push_str(&format!("{t},1.00,100.000,5\n"));
        }
        s
    };
    let steady: Vec<String> = (0..20).map(|k| format!("0.{:03}", k)).collect();
    let steady: Vec<&str> = steady.iter().map(String::as_str).collect();
    // wrong header
    refused(
        d,
        "header.csv",
        "t,torque\n0.000,1\n0.001,1\n",
        &csv_map,
        None,
        &[
            "header.csv",
            "column `time_s`",
            "no such column",
            "it has: t, torque",
        ],
    );
    // time going backwards
    let mut back = steady.clone();
    back[10] = "0.008";
    refused(
        d,
        "backwards.csv",
        &rows(&back),
        &csv_map,
        None,
        &[
            "backwards.csv",
            "line 12",
            "at t = 0.008000 s",
            "time goes backwards",
        ],
    );
    // a gap beyond the limit
    let mut gap = steady.clone();
    for t in gap.iter_mut().skip(10) {
        let v: f64 = t.parse().unwrap();
        *t = Box::leak(format!("{:.3}", v + 0.060).into_boxed_str());
    }
    refused(
        d,
        "gap.csv",
        &rows(&gap),
        &csv_map,
        None,
        &[
            "gap.csv",
            "line 12",
            "at t = 0.070000 s",
            "gap of 61.000 ms",
            "max_gap_ms = 50",
        ],
    );
    // jitter beyond the tolerance
    let mut jit = steady.clone();
    jit[5] = "0.0054";
    refused(
        d,
        "jitter.csv",
        &rows(&jit),
        &csv_map,
        None,
        &[
            "jitter.csv",
            "line 7",
            "380.0 µs off the 1000 µs logging grid",
            "jitter_tolerance_us = 250",
        ],
    );
    // garbage in a cell, and a garbage row
    let mut cells = rows(&steady);
    cells = cells.replacen("0.003,1.00", "0.003,abc", 1);
    refused(
        d,
        "cell.csv",
        &cells,
        &csv_map,
        None,
        &[
            "cell.csv",
            "line 5, column `torque_nm`",
            "`abc` is not a finite number",
        ],
    );
    let mut short = rows(&steady);
    short.push_str("garbage\n");
    refused(
        d,
        "short.csv",
        &short,
        &csv_map,
        None,
        &["short.csv", "line 22", "1 fields where the header has 4"],
    );
    // candump: garbage lines, bad DBC, unknown signal, wrong frame length
    let good = "(1.000000) can0 501#0000000000000000\n(1.000500) can0 501#3200000000000100\n";
    refused(
        d,
        "garbage.candump",
        &format!("{good}this is not candump\n"),
        &can_map,
        Some(&dbc),
        &["garbage.candump", "line 3", "not a candump -l line"],
    );
    refused(
        d,
        "baddbc.candump",
        good,
        &can_map,
        Some("VERSION \"\"\n\nBO_ 1281 LOG_500US: 8 MC\n SG_ cpu_time : 0|16@1+ (10,0) [0|1] \"us\" X\n SG_ broken 7|\n"),
        &["baddbc.candump.dbc", "line 5", "not a DBC file"],
    );
    refused(
        d,
        "unknown.candump",
        good,
        &can_map.replace("signal = \"torque_demand\"", "signal = \"torque_cmd\""),
        Some(&dbc),
        &[
            "unknown.candump.dbc",
            "signal `torque_cmd`",
            "no such signal in message LOG_500US",
        ],
    );
    refused(
        d,
        "dlc.candump",
        "(1.000000) can0 501#0000000000000000\n(1.000500) can0 501#32000000\n",
        &can_map,
        Some(&dbc),
        &[
            "dlc.candump",
            "line 2",
            "has 4 data bytes; the DBC",
            "says 8",
        ],
    );
    refused(
        d,
        "nodbc.candump",
        good,
        &can_map,
        None,
        &["nodbc.candump.map.toml", "needs a DBC file"],
    );
    // a mapping that names a column of the wrong kind of log
    refused(
        d,
        "kind.csv",
        &rows(&steady),
        &csv_map.replace("column = \"torque_nm\"", "signal = \"torque_nm\""),
        None,
        &["kind.csv.map.toml", "torque: a CSV log needs `column"],
    );
}

#[test]
fn the_thesis_dbc_parses_and_names_both_logging_messages() {
    let text = fs::read_to_string(fixture("thesis.dbc")).unwrap();
    let dbc = can_dbc::Dbc::try_from(text.as_str()).unwrap();
    let names: Vec<_> = dbc.messages.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["LOG_20MS", "LOG_500US", "HEARTBEAT"]);
}
