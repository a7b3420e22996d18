//! `drivebench replay` through the real binary: summaries, frames written as
//! Parquet and as a trace, and the bad inputs refused before the first tick.

use std::fs;

use drivebench::design::calibration::Calibration;

use crate::cli;
use cli::{run as drivebench, text, TempDir};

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
fn frames_as_parquet_match_the_trace_and_carry_units_and_q_formats() {
    use polars::prelude::*;
    let dir = TempDir::new("replay-parquet");
    let (pq, tr) = (dir.join("frames.parquet"), dir.join("frames.dbtrace"));
    for out in [&pq, &tr] {
        let o = drivebench(&[
            "replay",
            "recordings/locked_50pct.mcap",
            "--pipeline",
            "kf5",
            "-o",
            out.to_str().unwrap(),
        ]);
        cli::assert_wrote(&o, out);
    }
    let trace = drivebench::golden::trace_file::read(&tr).unwrap();
    let mut reader = ParquetReader::new(fs::File::open(&pq).unwrap());
    // the Arrow schema: every state says its unit, format and Q
    let schema = reader.schema().unwrap();
    for f in &trace.header.fields {
        let field = schema.get(f.name.as_str()).expect("a column per state");
        let meta = field.metadata.as_ref().expect("field metadata");
        assert_eq!(meta.get("unit").map(|s| s.as_str()), Some(f.unit.as_str()));
        assert_eq!(
            meta.get("format").map(|s| s.as_str()),
            Some(f.format.as_str())
        );
        let q = f.q().map(|q| q.to_string());
        assert_eq!(meta.get("q").map(|s| s.to_string()), q, "{}", f.name);
    }
    let df = reader.finish().unwrap();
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
    // and what pyarrow users see, when pyarrow is importable here
    let script = "import sys, pyarrow.parquet as pq\n\
        s = pq.read_schema(sys.argv[1])\n\
        f = s.field('omega_m')\n\
        m = {k.decode(): v.decode() for k, v in f.metadata.items()}\n\
        print(m['unit'], m['format'], m['q'])\n";
    match std::process::Command::new("python3")
        .args(["-c", script, pq.to_str().unwrap()])
        .output()
    {
        Ok(o) if o.status.success() => {
            let omega = trace
                .header
                .fields
                .iter()
                .find(|f| f.name == "omega_m")
                .unwrap();
            assert_eq!(
                String::from_utf8_lossy(&o.stdout).trim(),
                format!("{} {} {}", omega.unit, omega.format, omega.q().unwrap())
            );
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'pyarrow'") => {
            eprintln!("pyarrow is not importable: its reading of the schema is not checked")
        }
        Ok(o) => panic!("pyarrow failed: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => eprintln!("no python3 ({e}): pyarrow's reading of the schema is not checked"),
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
    let dir = TempDir::new("replay-format");
    let file = dir.join("wrong-format.toml");
    let mut cal = Calibration::load(&cli::repo().join("calibrations/kf5-thesis.toml")).unwrap();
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
    let dir = TempDir::new("replay-bad");
    let junk = dir.join("junk.mcap");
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
    // the pipelines are a value enum: the error lists them
    let t = text(&o);
    assert!(t.contains("'kf7'") && t.contains("kf5-rls"), "{t}");
    let o = drivebench(&[
        "replay",
        "recordings/locked_50pct.mcap",
        "-o",
        &dir.arg("x.csv"),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// `replay -o OUT.mcap`: the recording's channels plus the estimates, read
/// back by our reader, by the `mcap` crate and (when importable) by
/// Python's `mcap`; the speed estimate follows the truth.
#[test]
fn replay_to_mcap_writes_the_estimates_beside_the_truth() {
    let dir = TempDir::new("replay-mcap");
    let out = dir.join("est.mcap");
    let input = cli::repo().join("recordings/speed_3000rpm_200kg.mcap");
    // from outside the repository: the default calibration is found from
    // the recording's location
    let o = cli::run_in(
        dir.path(),
        &[
            "replay",
            input.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ],
    );
    cli::assert_wrote(&o, &out);
    assert!(cli::stdout(&o).contains("pipeline kf5-rls"), "{}", text(&o));

    // our reader: every channel of the input, and the two estimates
    let original = drivebench::recording::read_mcap(&input).unwrap();
    let rec = drivebench::recording::read_mcap(&out).unwrap();
    for c in &original.channels {
        let copy = rec.channel(&c.topic).expect("the recording's channels");
        assert_eq!(copy, c, "{}", c.topic);
    }
    let speed = rec.channel("/estimate/speed").expect("/estimate/speed");
    let mass = rec.channel("/estimate/mass").expect("/estimate/mass");
    let truth = rec.channel("/truth/drivetrain").unwrap();
    let truth_fields: Vec<&str> = truth.fields.iter().map(|f| f.name.as_str()).collect();
    for f in &speed.fields {
        assert!(truth_fields.contains(&f.name.as_str()), "{}", f.name);
    }
    assert!(rec
        .channel("/truth/vehicle")
        .unwrap()
        .field_index("mass_kg")
        .is_some());
    assert!(mass.field_index("mass_kg").is_some());
    assert_eq!(rec.metadata["drivebench.replay"]["pipeline"], "kf5-rls");

    // the estimate follows the truth after the first second
    let at = |c: &drivebench::recording::Channel, field: &str, t: i64| {
        let i = c.times_ns.partition_point(|&x| x <= t) - 1;
        c.row(i)[c.field_index(field).unwrap()]
    };
    let (mut worst_motor, mut worst_vehicle) = (0.0f64, 0.0f64);
    for &t in speed.times_ns.iter().filter(|&&t| t >= 1_000_000_000) {
        worst_motor = worst_motor
            .max((at(speed, "motor_speed_rpm", t) - at(truth, "motor_speed_rpm", t)).abs());
        worst_vehicle = worst_vehicle
            .max((at(speed, "vehicle_speed_mps", t) - at(truth, "vehicle_speed_mps", t)).abs());
    }
    assert!(worst_motor < 150.0, "motor speed off by {worst_motor} rpm");
    assert!(
        worst_vehicle < 1.0,
        "vehicle speed off by {worst_vehicle} m/s"
    );

    // the stock mcap crate reads it, with the same message counts
    let bytes = fs::read(&out).unwrap();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP stream") {
        let m = m.expect("a message");
        if m.channel.topic.starts_with("/estimate/") {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert!(v.is_object(), "{v}");
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for c in &rec.channels {
        assert_eq!(counts.get(&c.topic), Some(&c.len()), "{}", c.topic);
    }

    // Python's mcap reader, when it is importable here
    let script = "import sys, json\n\
        from mcap.reader import make_reader\n\
        counts = {}\n\
        with open(sys.argv[1], 'rb') as f:\n\
        \x20   for schema, channel, message in make_reader(f).iter_messages():\n\
        \x20       json.loads(message.data)\n\
        \x20       counts[channel.topic] = counts.get(channel.topic, 0) + 1\n\
        print(json.dumps(counts, sort_keys=True))\n";
    match std::process::Command::new("python3")
        .args(["-c", script, out.to_str().unwrap()])
        .output()
    {
        Ok(o) if o.status.success() => {
            let py: std::collections::BTreeMap<String, usize> =
                serde_json::from_slice(&o.stdout).unwrap();
            assert_eq!(py, counts);
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'mcap'") => {
            eprintln!("Python's mcap is not importable: its reading is not checked")
        }
        Ok(o) => panic!(
            "Python's mcap failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => eprintln!("no python3 ({e}): Python's mcap reading is not checked"),
    }
}
