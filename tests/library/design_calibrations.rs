//! The shipped calibrations (`calibrations/*.toml`) are what the code
//! generates: each is regenerated from its own metadata and compared entry
//! by entry. Also: loading rejects tampered files, naming the entry.

use std::path::Path;

use drivebench::cli::design::regenerate;
use drivebench::design::build::ENTRY_NAMES;
use drivebench::design::calibration::{differing_entries, Calibration};

const SHIPPED: &[&str] = &[
    "calibrations/kf5-thesis.toml",
    "calibrations/kf4-thesis.toml",
    "calibrations/kf6-thesis.toml",
];

#[test]
fn shipped_calibrations_regenerate_entry_by_entry() {
    for file in SHIPPED {
        let shipped = Calibration::load(Path::new(file)).unwrap();
        let fresh = regenerate(&shipped.meta).unwrap_or_else(|e| panic!("{file}: {}", e.0));
        let diff = differing_entries(&shipped, &fresh);
        assert!(
            diff.is_empty(),
            "{file}: entries differ: {diff:?} (re-run `drivebench design` with the metadata)"
        );
        let back = differing_entries(&fresh, &shipped);
        assert!(back.is_empty(), "{file}: {back:?}");
        assert_eq!(shipped.meta, fresh.meta, "{file}");
        assert_eq!(shipped.kf.gain.rate, fresh.kf.gain.rate);
        assert_eq!(shipped.rls.select_samples, 20);
    }
}

#[test]
fn entry_names_are_the_calibration_entries() {
    let cal = Calibration::load(Path::new(SHIPPED[0])).unwrap();
    let names: Vec<String> = cal.entries().into_iter().map(|(n, _)| n).collect();
    assert_eq!(names, ENTRY_NAMES);
}

#[test]
fn tampered_calibrations_are_rejected_naming_the_entry() {
    let text = std::fs::read_to_string(SHIPPED[0]).unwrap();
    let cal = Calibration::from_toml_str(&text, Path::new("c.toml")).unwrap();
    // a raw integer that is not the quantisation of its value
    let raw = cal.rls.forgetting.raw;
    let bad = text.replacen(
        &format!("raw = {raw}\n"),
        &format!("raw = {}\n", raw + 1),
        1,
    );
    assert_ne!(bad, text);
    let err = Calibration::from_toml_str(&bad, Path::new("c.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("c.toml") && err.contains("does not match"),
        "{err}"
    );
    // a missing entry
    let start = text.find("[rls.p_initial]").unwrap();
    let end = start + text[start..].find("\n\n").unwrap();
    let missing = format!("{}{}", &text[..start], &text[end..]);
    let err = Calibration::from_toml_str(&missing, Path::new("c.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("p_initial"), "{err}");
    // a constant that does not fit its declared format
    let i = text.find("[kf.gain.k]\nformat = \"I14Q18\"").unwrap();
    let narrow = format!(
        "{}[kf.gain.k]\nformat = \"I1Q31\"{}",
        &text[..i],
        &text[i + "[kf.gain.k]\nformat = \"I14Q18\"".len()..]
    );
    let err = Calibration::from_toml_str(&narrow, Path::new("c.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("I1Q31"), "{err}");
    let fits = narrow.replace("format = \"I1Q31\"", "format = \"I2Q30\"");
    let err = Calibration::from_toml_str(&fits, Path::new("c.toml"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("kf.gain.k[0][0]") && err.contains("does not match"),
        "{err}"
    );
}

#[test]
fn calibration_round_trips_through_its_text() {
    for file in SHIPPED {
        let cal = Calibration::load(Path::new(file)).unwrap();
        let text = cal.to_toml_string().unwrap();
        let back = Calibration::from_toml_str(&text, Path::new(file)).unwrap();
        assert_eq!(back, cal, "{file}");
    }
}

#[test]
fn firmware_constants_in_firmware_units() {
    let cal = Calibration::load(Path::new(SHIPPED[0])).unwrap();
    // 20° of backlash at the motor: half of it is 10° = 10/6 rpm·s
    // (1 rpm·s = 6°)
    assert!((cal.backlash_switch.half_gap_rpm_s.value - 10.0 / 6.0).abs() < 1e-12);
    // 1 rpm = 2π/60 rad/s
    let rad = cal.units.rad_s_per_rpm.represented();
    assert!((rad - std::f64::consts::TAU / 60.0).abs() < 1e-9);
    // selection rule and reset (§6.3.2, §6.3.4)
    assert_eq!(cal.rls.select_samples, 20);
    assert_eq!(cal.rls.select_delta_kg.value, 10.0);
    assert_eq!(cal.rls.reset_stationary_iterations, 400);
    assert_eq!(cal.rls.forgetting.format.to_string(), "I9Q23");
    assert_eq!(cal.kf.gain.correction_steps, 5);
    // the mass the RLS would report for the unloaded Θ is the body mass
    let j = 1.0 / cal.rls.theta_unloaded.value;
    let m = (j - cal.rls.j_axle_kgm2.value) * cal.rls.mass_per_inertia.value;
    assert!((m - 482.5).abs() < 1e-6, "{m}");
}
