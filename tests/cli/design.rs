//! `drivebench design` through the real binary: success, and bad input
//! (exit 2, an error naming the matrix, entry or key, nothing written).

use std::path::Path;
use std::process::Output;

use drivebench::design::calibration::Calibration;

use crate::cli;
use cli::{stderr, TempDir};

fn tmp_dir(name: &str) -> TempDir {
    TempDir::new(&format!("design-{name}"))
}

/// `drivebench design ARGS -o OUT` from the repository.
fn design(args: &[&str], out: &Path) -> Output {
    let out = out.to_str().unwrap();
    let all: Vec<&str> = ["design"]
        .iter()
        .chain(args)
        .chain(&["-o", out])
        .copied()
        .collect();
    cli::run(&all)
}

/// `drivebench design VEHICLE --model kf5 EXTRA -o OUT`.
fn kf5(vehicle: &str, extra: &[&str], out: &Path) -> Output {
    let args: Vec<&str> = [vehicle, "--model", "kf5"]
        .iter()
        .chain(extra)
        .copied()
        .collect();
    design(&args, out)
}

/// exit 2, an error on stderr containing every `needle`, no output file.
fn assert_bad_input(o: &Output, out: &Path, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {err}");
    assert!(err.starts_with("drivebench: error:"), "{err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "{} was written", out.display());
}

#[test]
fn writes_a_loadable_calibration_and_json() {
    let d = tmp_dir("ok");
    let out = d.join("kf5.toml");
    let o = kf5("data/vehicles/thesis-appendix.toml", &["--json"], &out);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cal = Calibration::load(&out).unwrap();
    assert_eq!(cal.meta.model.name(), "kf5");
    assert_eq!(cal.meta.gain_rate.name(), "1ms");
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let a = &json["modes"]["contact"]["a_d_1ms"];
    assert_eq!(a.as_array().unwrap().len(), 5);
    // the JSON and the calibration carry the same design
    let a00 = a[0][0].as_f64().unwrap();
    // kf5's row 0 holds θm's position through Δ = θm − dv: its second
    // term is A[0][1]
    assert_eq!(a[0][1].as_f64().unwrap(), cal.kf.contact_rows.value[0][1]);
    let _ = a00;
    for key in ["a_d_5ms", "b_d_1ms", "b_d_5ms", "c", "k"] {
        assert!(json["modes"]["backlash"][key].is_array(), "{key}");
    }
    for key in ["j_a_d_contact", "j_a_d_backlash", "j_b_d", "j_k"] {
        assert!(json["jacobians"][key].is_array(), "{key}");
    }
    assert!(json["q"].is_array() && json["r"].is_array());
    let summary = stderr(&o);
    assert!(
        summary.contains("eigenvalues") && summary.contains("quantisation"),
        "{summary}"
    );

    // 5 ms gain, expm, kf4 and kf6 also design; the rate is recorded
    let out5 = d.join("kf4.toml");
    let o = design(
        &[
            "data/vehicles/thesis.toml",
            "--model",
            "kf4",
            "--gain-rate",
            "5ms",
            "--discretisation",
            "expm",
        ],
        &out5,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cal = Calibration::load(&out5).unwrap();
    assert_eq!(cal.meta.gain_rate.name(), "5ms");
    assert_eq!(cal.meta.discretisation, "expm");
    assert_eq!(cal.meta.note, None, "no --note, no note");
    // --note is recorded as meta.note and survives `regenerate`
    let noted = d.join("noted.toml");
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--note", "why: Table 5.2 losses"],
        &noted,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cal = Calibration::load(&noted).unwrap();
    assert_eq!(cal.meta.note.as_deref(), Some("why: Table 5.2 losses"));
    let again = drivebench::design::request::regenerate(&cal.meta).unwrap();
    assert_eq!(again.meta, cal.meta);
    let o = design(
        &["data/vehicles/thesis.toml", "--model", "kf6"],
        &d.join("kf6.toml"),
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn not_detectable_is_an_error() {
    let d = tmp_dir("detect");
    let out = d.join("c.toml");
    let o = kf5(
        "data/vehicles/thesis-appendix.toml",
        &["--strict-detectability"],
        &out,
    );
    assert_bad_input(
        &o,
        &out,
        &[
            "kf5 contact-mode gain",
            "(A, C) is not detectable",
            "on the unit circle",
        ],
    );
}

#[test]
fn r_not_positive_definite() {
    let d = tmp_dir("r");
    let r = d.join("r.toml");
    std::fs::write(&r, "r_diag = [0.5, 0.0]\n").unwrap();
    let out = d.join("c.toml");
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--r", r.to_str().unwrap()],
        &out,
    );
    assert_bad_input(&o, &out, &["R is not positive definite", "R[1][1] = 0"]);
    // wrong size names the key
    std::fs::write(&r, "r_diag = [0.5]\n").unwrap();
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--r", r.to_str().unwrap()],
        &out,
    );
    assert_bad_input(&o, &out, &["r_diag", "has 1 entries, the model needs 2"]);
}

#[test]
fn q_negative_diagonal() {
    let d = tmp_dir("q");
    let q = d.join("q.toml");
    std::fs::write(
        &q,
        "q_diag = [8.698e-5, 0.0881, -2.758e-4, 0.177, 8.995e-6]\n",
    )
    .unwrap();
    let out = d.join("c.toml");
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--q", q.to_str().unwrap()],
        &out,
    );
    assert_bad_input(&o, &out, &["Q[2][2] = -0.0002758 is negative", "q.toml"]);
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--q", "genetic_algorthm"],
        &out,
    );
    assert_bad_input(&o, &out, &["neither a kf5 preset", "genetic_algorithm"]);
}

#[test]
fn constant_overflowing_its_format() {
    let d = tmp_dir("overflow");
    let out = d.join("c.toml");
    // a format other than the firmware's: refused, not written into a
    // calibration no pipeline could load (nor silently ignored)
    for spec in ["kf.contact_rows=I2Q30", "rls.prefilter.neg_a1=I20Q12"] {
        let o = kf5("data/vehicles/thesis.toml", &["--format", spec], &out);
        let entry = spec.split('=').next().unwrap();
        assert_bad_input(&o, &out, &[entry, "the firmware holds"]);
    }
    // a 30 t hauler: the RLS's per-unit acceleration step, samples per
    // second over α_b = T_b / J_unloaded, is 27.5 and overflows the ±2 of
    // I2Q30
    let text = std::fs::read_to_string("data/vehicles/thesis.toml")
        .unwrap()
        .replace("unloaded_mass_kg = 482.5", "unloaded_mass_kg = 30000.0");
    let v = d.join("hauler.toml");
    std::fs::write(&v, text).unwrap();
    let o = design(&[v.to_str().unwrap(), "--model", "kf5"], &out);
    assert_bad_input(&o, &out, &["rls.pu_accel_per_step", "does not fit I2Q30"]);
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--format", "kf.gain.kk=I20Q12"],
        &out,
    );
    assert_bad_input(&o, &out, &["`kf.gain.kk` is not a calibration entry"]);
}

#[test]
fn vehicle_missing_a_parameter() {
    let d = tmp_dir("vehicle");
    let text = std::fs::read_to_string("data/vehicles/thesis-appendix.toml").unwrap();
    let out = d.join("c.toml");
    let v = d.join("v.toml");
    std::fs::write(&v, text.replace("gear_ratio = 12.28", "")).unwrap();
    let o = design(&[v.to_str().unwrap(), "--model", "kf5"], &out);
    assert_bad_input(&o, &out, &["v.toml", "gear_ratio"]);
    std::fs::write(&v, text.replace("vehicle_mass_kg = 529.0", "")).unwrap();
    let o = design(&[v.to_str().unwrap(), "--model", "kf5"], &out);
    assert_bad_input(&o, &out, &["v.toml", "vehicle_mass_kg"]);
    let o = design(&["no/such/vehicle.toml", "--model", "kf5"], &out);
    assert_bad_input(&o, &out, &["no/such/vehicle.toml", "cannot read"]);
}

#[test]
fn failed_design_leaves_the_old_file() {
    let d = tmp_dir("keep");
    let out = d.join("c.toml");
    std::fs::write(&out, "old").unwrap();
    let o = kf5(
        "data/vehicles/thesis.toml",
        &["--strict-detectability"],
        &out,
    );
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "old");
}

#[test]
fn diverging_taylor_series_falls_back_to_the_exponential_or_fails() {
    // the 5th-order series diverges for the backlash model of thesis.toml at
    // 5 ms (A_d[4][4] −9.157, the exponential 0.0087)
    let d = tmp_dir("expm");
    let out = d.join("kf5.toml");
    let args = ["data/vehicles/thesis.toml", "--model", "kf5"];
    let o = design(&args, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("warning: backlash 5ms"), "{stdout}");
    let cal = Calibration::load(&out).unwrap();
    assert_eq!(cal.meta.expm_fallback, vec!["backlash 5ms".to_string()]);
    let json = design(&[args[0], args[1], args[2], "--json"], &out);
    let json: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let a = json["modes"]["backlash"]["a_d_5ms"][4][4].as_f64().unwrap();
    assert!((a - 0.0087).abs() < 1e-3, "{a}");
    let strict_out = d.join("strict.toml");
    let mut strict = args.to_vec();
    strict.push("--no-expm-fallback");
    let o = design(&strict, &strict_out);
    assert_bad_input(&o, &strict_out, &["backlash-mode 5ms", "exponential"]);
}

#[test]
fn strict_refuses_an_entry_that_loses_more_than_one_percent() {
    let d = tmp_dir("strict");
    let out = d.join("kf5.toml");
    let o = kf5("data/vehicles/thesis-appendix.toml", &["--strict"], &out);
    assert_bad_input(&o, &out, &["quantisation warnings with --strict"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("warning: kf.gain.k[4][0]"));
}
