//! `drivebench synth` through the real binary: output, determinism, the
//! shipped corpus, and bad input (exit 2, message naming file/key/row, no
//! .mcap left behind).

use std::path::Path;

use crate::cli;
use cli::TempDir;

const SCENARIO: &str = r#"
description = "cli test"
duration_s = 0.4
seed = 5
[driver]
kind = "torque"
profile = [[0.0, 15.0]]
"#;

fn run(args: &[&str]) -> (i32, String) {
    let out = cli::run(args);
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    v.sort();
    v
}

#[test]
fn synth_writes_a_readable_deterministic_recording() {
    let dir = TempDir::new("synth-ok");
    let d = dir.path();
    let sc = d.join("s.toml");
    std::fs::write(&sc, SCENARIO).expect("write");
    let (a, b, c) = (d.join("a.mcap"), d.join("b.mcap"), d.join("c.mcap"));
    for (out, seed) in [(&a, None), (&b, None), (&c, Some("6"))] {
        let mut args = vec![
            "synth",
            sc.to_str().expect("utf8"),
            "-o",
            out.to_str().expect("utf8"),
        ];
        if let Some(s) = seed {
            args.extend(["--seed", s]);
        }
        let (code, err) = run(&args);
        assert_eq!(code, 0, "{err}");
        // no progress bar when not on a terminal: only what was written
        assert_eq!(err, format!("wrote {}\n", out.display()));
    }
    let (ba, bb, bc) = (
        std::fs::read(&a).expect("a"),
        std::fs::read(&b).expect("b"),
        std::fs::read(&c).expect("c"),
    );
    assert_eq!(ba, bb, "same scenario and seed, same bytes");
    assert_ne!(ba, bc, "--seed changes the noise");
    let rec = drivebench::recording::read_mcap(&a).expect("valid recording");
    assert_eq!(rec.metadata["drivebench.run"]["seed"], "5");
    assert_eq!(
        drivebench::recording::read_mcap(&c)
            .expect("valid")
            .metadata["drivebench.run"]["seed"],
        "6"
    );
    assert_eq!(rec.torque_demand().expect("torque").values.len(), 401);
    assert_eq!(entries(d), ["a.mcap", "b.mcap", "c.mcap", "s.toml"]);
}

/// Runs synth on a scenario (and optional extra files) expected to be
/// rejected; checks exit 2, the message and that no .mcap appeared.
fn rejected(name: &str, scenario: &str, extra: &[(&str, &str)], expect: &[&str]) {
    let dir = TempDir::new(&format!("synth-{name}"));
    let d = dir.path();
    let sc = d.join("bad.toml");
    std::fs::write(&sc, scenario).expect("write");
    for (f, text) in extra {
        std::fs::write(d.join(f), text).expect("write");
    }
    let before = entries(d);
    let out = d.join("out.mcap");
    let (code, err) = run(&[
        "synth",
        sc.to_str().expect("utf8"),
        "-o",
        out.to_str().expect("utf8"),
    ]);
    assert_eq!(code, 2, "{name}: {err}");
    for e in expect {
        assert!(err.contains(e), "{name}: `{e}` not in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(entries(d), before, "{name}: nothing written");
}

#[test]
fn bad_scenarios_exit_2_naming_the_key() {
    rejected(
        "unknown-key",
        &SCENARIO.replace("seed = 5", "seed = 5\nload_kgs = 3.0"),
        &[],
        &["bad.toml", "load_kgs"],
    );
    rejected(
        "negative-mass",
        &SCENARIO.replace("seed = 5", "seed = 5\nload_kg = -10.0"),
        &[],
        &["bad.toml", "load_kg", "-10"],
    );
    rejected(
        "driver-key",
        &SCENARIO.replace("kind = \"torque\"", "kind = \"torque\"\nramp = 3.0"),
        &[],
        &["bad.toml", "ramp"],
    );
    rejected(
        "duration",
        &SCENARIO.replace("duration_s = 0.4", "duration_s = 0.0"),
        &[],
        &["bad.toml", "duration_s"],
    );
    rejected(
        "gradient-order",
        &SCENARIO.replace(
            "seed = 5",
            "seed = 5\n[[gradient]]\nstart_m = 10.0\nangle_deg = 3.0\n\
             [[gradient]]\nstart_m = 4.0\nangle_deg = 0.0",
        ),
        &[],
        &["bad.toml", "gradient[1].start_m", "increasing"],
    );
}

#[test]
fn impossible_vehicles_exit_2_naming_the_key() {
    let thesis = drivebench::vehicle::THESIS_VEHICLE_TOML;
    let with_vehicle = SCENARIO.replace("seed = 5", "seed = 5\nvehicle = \"v.toml\"");
    let zero_inertia = thesis.replace("motor_inertia_kgm2 = 0.0065", "motor_inertia_kgm2 = 0.0");
    rejected(
        "zero-inertia",
        &with_vehicle,
        &[("v.toml", &zero_inertia)],
        &["v.toml", "drivetrain.motor_inertia_kgm2"],
    );
    for gap in ["0.0", "-2.0"] {
        let bl = thesis.replace(
            "backlash_deg_at_motor = 20.0",
            &format!("backlash_deg_at_motor = {gap}"),
        );
        rejected(
            "backlash",
            &with_vehicle,
            &[("v.toml", &bl)],
            &["v.toml", "drivetrain.backlash_deg_at_motor"],
        );
    }
    // the road load must say which reading of C_r2 it means (docs/plant.md)
    let both = thesis.replace(
        "cr2_n_s2_per_m2 = 0.0042",
        "cr2_n_s2_per_m2 = 0.0042\ncr2_s2_per_m2 = 0.0042",
    );
    rejected(
        "cr2-both",
        &with_vehicle,
        &[("v.toml", &both)],
        &["v.toml", "rolling.cr2_s2_per_m2", "exactly one"],
    );
    let neg_mass = thesis.replace("mass_kg = 186.0", "mass_kg = -186.0");
    rejected(
        "neg-mass",
        &with_vehicle,
        &[("v.toml", &neg_mass)],
        &["v.toml", "body.components[1].mass_kg"],
    );
}

#[test]
fn bad_profile_csv_exits_2_naming_the_row() {
    let sc = SCENARIO.replace("profile = [[0.0, 15.0]]", "profile_csv = \"p.csv\"");
    let cases = [
        ("csv-nan", "time_s,torque_nm\n0.0,1.0\n0.1,NaN\n", "row 3"),
        ("csv-inf", "time_s,torque_nm\n0.0,1.0\n0.1,inf\n", "row 3"),
        (
            "csv-backwards",
            "time_s,torque_nm\n0.0,1.0\n0.2,2.0\n0.1,3.0\n",
            "row 4",
        ),
        (
            "csv-duplicate",
            "time_s,torque_nm\n0.0,1.0\n0.1,2.0\n0.1,3.0\n",
            "row 4",
        ),
        (
            "csv-gap",
            "time_s,torque_nm\n0.0,1.0\n0.1,2.0\n5.0,3.0\n",
            "row 4",
        ),
        ("csv-missing", "time_s,torque_nm\n0.0,1.0\n0.1,\n", "row 3"),
        ("csv-columns", "time_s,torque_nm\n0.0,1.0,2.0\n", "row 2"),
        ("csv-header", "t,torque_nm\n0.0,1.0\n", "row 1"),
    ];
    for (name, csv, row) in cases {
        rejected(name, &sc, &[("p.csv", csv)], &["p.csv", row]);
    }
    // and a good one runs
    let dir = TempDir::new("synth-csv-ok");
    let d = dir.path();
    std::fs::write(d.join("s.toml"), &sc).expect("write");
    std::fs::write(d.join("p.csv"), "time_s,torque_nm\n0.0,0.0\n0.2,10.0\n").expect("write");
    let (code, err) = run(&[
        "synth",
        d.join("s.toml").to_str().expect("utf8"),
        "-o",
        d.join("o.mcap").to_str().expect("utf8"),
    ]);
    assert_eq!(code, 0, "{err}");
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(run(&["synth"]).0, 2);
    let (code, err) = run(&["synth", "/nonexistent/x.toml", "-o", "/tmp/never.mcap"]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/x.toml"), "{err}");
    assert!(!Path::new("/tmp/never.mcap").exists());
}

#[test]
fn synth_all_regenerates_a_directory() {
    let dir = TempDir::new("synth-all");
    let d = dir.path();
    std::fs::write(d.join("one.toml"), SCENARIO).expect("write");
    std::fs::write(d.join("two.toml"), SCENARIO.replace("seed = 5", "seed = 7")).expect("write");
    let (code, err) = run(&["synth", "--all", "--dir", d.to_str().expect("utf8")]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(entries(d), ["one.mcap", "one.toml", "two.mcap", "two.toml"]);
    // one bad scenario: nothing is written at all
    std::fs::write(d.join("three.toml"), "duration_s = 1.0\n").expect("write");
    for f in ["one.mcap", "two.mcap"] {
        std::fs::remove_file(d.join(f)).expect("rm");
    }
    let (code, err) = run(&["synth", "--all", "--dir", d.to_str().expect("utf8")]);
    assert_eq!(code, 2);
    assert!(err.contains("three.toml"), "{err}");
    assert_eq!(entries(d), ["one.toml", "three.toml", "two.toml"]);
}

/// A sample of the shipped corpus, regenerated byte for byte.
#[test]
fn shipped_corpus_regenerates_byte_for_byte() {
    let root = cli::repo().join("recordings");
    let dir = TempDir::new("synth-corpus");
    let d = dir.path();
    for name in [
        "locked_50pct",
        "reversal_25nm_neg",
        "traction_accel_fwd_icy",
        "csv_speed_wave",
        "gradient_5deg_5m",
    ] {
        let sc = root.join(format!("{name}.toml"));
        let out = d.join(format!("{name}.mcap"));
        let (code, err) = run(&[
            "synth",
            sc.to_str().expect("utf8"),
            "-o",
            out.to_str().expect("utf8"),
        ]);
        assert_eq!(code, 0, "{name}: {err}");
        let fresh = std::fs::read(&out).expect("fresh");
        let shipped = std::fs::read(root.join(format!("{name}.mcap"))).expect("shipped recording");
        assert!(
            fresh == shipped,
            "{name}: regenerated recording differs from recordings/{name}.mcap"
        );
    }
}

#[test]
fn every_shipped_recording_is_valid_and_has_its_scenario() {
    let root = cli::repo().join("recordings");
    let mut n = 0;
    for e in std::fs::read_dir(&root).expect("recordings/") {
        let p = e.expect("entry").path();
        if p.extension().is_some_and(|x| x == "mcap") {
            let rec = drivebench::recording::read_mcap(&p).expect("valid");
            assert!(
                p.with_extension("toml").exists(),
                "{} has no scenario",
                p.display()
            );
            assert_eq!(rec.channels.len(), 8);
            n += 1;
        }
    }
    assert!(n >= 45, "{n} recordings");
}

/// `synth --encoding cdr` writes the same drive as the JSON default in
/// ROS 2 CDR: on five corpus scenarios and every pipeline, the replay of
/// the CDR recording prints the same summary (trace hash included) and
/// writes the same trace as the replay of its JSON twin.
#[test]
fn a_cdr_recording_replays_as_its_json_twin() {
    let dir = TempDir::new("synth-cdr");
    let repo = cli::repo();
    let scenarios = [
        "traction_brake_rev_icy",
        "reversal_25nm_three_mass",
        "gradient_5deg_5m",
        "speed_3000rpm_200kg",
        "csv_speed_wave",
    ];
    for enc in ["json", "cdr"] {
        std::fs::create_dir_all(dir.join(enc)).expect("mkdir");
    }
    for name in scenarios {
        let sc = repo.join(format!("recordings/{name}.toml"));
        let mut recs = Vec::new();
        for enc in ["json", "cdr"] {
            let out = dir.join(&format!("{enc}/{name}.mcap"));
            let (code, err) = run(&[
                "synth",
                sc.to_str().expect("utf8"),
                "-o",
                out.to_str().expect("utf8"),
                "--encoding",
                enc,
            ]);
            assert_eq!(code, 0, "{err}");
            recs.push(out);
        }
        let (json, cdr) = (
            std::fs::read(&recs[0]).expect("json"),
            std::fs::read(&recs[1]).expect("cdr"),
        );
        assert_ne!(json, cdr);
        let a = drivebench::recording::from_mcap_bytes(&json, &recs[0]).expect("json reads");
        let b = drivebench::recording::from_mcap_bytes(&cdr, &recs[1]).expect("cdr reads");
        assert!(a == b, "{name}: the same channels, values and metadata");
        for pipeline in ["kf5", "kf5-rls", "kf4", "kf6", "kf4-rls"] {
            let mut outs = Vec::new();
            for r in &recs {
                let trace = r.with_extension(format!("{pipeline}.dbtrace"));
                let o = cli::run(&[
                    "-q",
                    "replay",
                    r.to_str().expect("utf8"),
                    "--pipeline",
                    pipeline,
                    "--json",
                    "-o",
                    trace.to_str().expect("utf8"),
                ]);
                assert!(o.status.success(), "{}", cli::stderr(&o));
                let text = cli::stdout(&o);
                assert!(text.contains("\"trace_hash\""), "{text}");
                let mut stored = drivebench::golden::trace_file::read(&trace).expect("trace");
                // (the one difference: the hash of the recording's bytes)
                assert!(!stored.header.recording_hash.is_empty());
                stored.header.recording_hash.clear();
                outs.push((text, stored));
            }
            assert_eq!(outs[0].0, outs[1].0, "{name} {pipeline}: summaries differ");
            assert!(outs[0].1 == outs[1].1, "{name} {pipeline}: traces differ");
        }
    }
}
