//! The shipped calibrations (`calibrations/*.toml`) are what the code
//! generates: each is regenerated from its own metadata and compared entry
//! by entry. Also: loading rejects tampered files, naming the entry.

use std::path::Path;

use drivebench::design::calibration::{differing_entries, Calibration};
use drivebench::design::request::regenerate;

const SHIPPED: &[&str] = &[
    "calibrations/kf5-thesis.toml",
    "calibrations/kf4-thesis.toml",
    "calibrations/kf6-thesis.toml",
];

#[test]
fn shipped_calibrations_regenerate_entry_by_entry() {
    for file in SHIPPED {
        let shipped = Calibration::load(Path::new(file)).unwrap();
        let fresh = regenerate(&shipped.meta).unwrap_or_else(|e| panic!("{file}: {e}"));
        let diff = differing_entries(&shipped, &fresh);
        assert!(
            diff.is_empty(),
            "{file}: entries differ: {diff:?} (re-run `drivebench design` with the metadata)"
        );
        let back = differing_entries(&fresh, &shipped);
        assert!(back.is_empty(), "{file}: {back:?}");
        assert_eq!(shipped.meta, fresh.meta, "{file}");
        assert_eq!(shipped.kf.gain.rate, fresh.kf.gain.rate);
    }
}

/// Every shipped calibration holds exactly the entries the blocks of its
/// model's pipelines declare (`firmware::block`), each in its declared
/// format, and every declared count.
#[test]
fn entry_names_are_the_calibration_entries() {
    for file in SHIPPED {
        let cal = Calibration::load(Path::new(file)).unwrap();
        let names: Vec<String> = cal.entries().into_iter().map(|(n, _)| n).collect();
        let declared: Vec<&str> = drivebench::design::build::entries(cal.meta.model)
            .iter()
            .map(|c| c.entry)
            .collect();
        assert_eq!(names, declared, "{file}");
        for (name, e) in cal.entries() {
            assert_eq!(
                Some(e.format()),
                drivebench::design::build::firmware_format(&name),
                "{file}: {name}"
            );
        }
        let table = cal.table();
        for c in drivebench::firmware::entries::entries_of(cal.meta.model) {
            if !c.is_quantised() {
                assert!(table.integer(c.entry).is_some(), "{file}: {}", c.entry);
            }
        }
    }
}

#[test]
fn tampered_calibrations_are_rejected_naming_the_entry() {
    let text = std::fs::read_to_string(SHIPPED[0]).unwrap();
    let cal = Calibration::from_toml_str(&text, Path::new("c.toml")).unwrap();
    // a raw integer that is not the quantisation of its value
    let raw = cal.rls.as_ref().unwrap().forgetting.raw;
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
    let rls = cal.rls.as_ref().unwrap();
    // 1 rpm = 2π/60 rad/s
    let rad = rls.rad_s_per_rpm.represented();
    assert!((rad - std::f64::consts::TAU / 60.0).abs() < 1e-9);
    // selection rule and reset (§6.3.2, §6.3.4)
    assert_eq!(rls.select_samples, 20);
    assert_eq!(rls.select_delta_kg.value, 10.0);
    assert_eq!(rls.reset_stationary_iterations, 400);
    assert_eq!(rls.forgetting.format.to_string(), "I9Q23");
    assert_eq!(cal.kf.gain.correction_steps, 5);
    // the mass the RLS would report for the unloaded Θ is the body mass
    // (6.42): J_unloaded n²/r² − J_axle n²/r²
    let m = rls.unloaded_equivalent_kg.value - rls.axle_equivalent_kg.value;
    assert!((m - 482.5).abs() < 1e-2, "{m}");
    let j = 1.0 / rls.si.theta_unloaded;
    let m = (j - rls.si.j_axle_kgm2) * rls.si.mass_per_inertia;
    assert!((m - 482.5).abs() < 1e-6, "{m}");
    // only the models a mass-estimating pipeline runs on (kf5-rls,
    // kf4-rls) carry the mass sections
    for file in SHIPPED {
        let c = Calibration::load(Path::new(file)).unwrap();
        let mass = c.meta.model.estimates_mass();
        assert_eq!(mass, c.meta.model.name() != "kf6", "{file}");
        assert_eq!(
            c.rls.is_some() && c.mass_correction.is_some(),
            mass,
            "{file}"
        );
    }
}

/// One entry element: its name, the path of its table, its row and column
/// (None for a scalar).
type Element = (String, Vec<String>, Option<(usize, usize)>);

/// Every entry element of a calibration, from the TOML: whatever the schema.
fn entry_elements(doc: &toml::Table) -> Vec<Element> {
    fn walk(t: &toml::Table, path: &mut Vec<String>, out: &mut Vec<Element>) {
        if t.contains_key("format") && t.contains_key("raw") {
            let name = path.join(".");
            match &t["raw"] {
                toml::Value::Array(rows) => {
                    for (i, r) in rows.iter().enumerate() {
                        for j in 0..r.as_array().map_or(0, Vec::len) {
                            out.push((format!("{name}[{i}][{j}]"), path.clone(), Some((i, j))));
                        }
                    }
                }
                _ => out.push((name, path.clone(), None)),
            }
            return;
        }
        for (k, v) in t {
            if let toml::Value::Table(sub) = v {
                path.push(k.clone());
                walk(sub, path, out);
                path.pop();
            }
        }
    }
    let mut out = Vec::new();
    walk(doc, &mut Vec::new(), &mut out);
    out
}

/// `doc` with one entry element one LSB up (its value moved with it, so the
/// entry stays consistent).
fn bumped(doc: &toml::Table, path: &[String], at: Option<(usize, usize)>) -> toml::Table {
    let mut doc = doc.clone();
    let mut t = &mut doc;
    for k in path {
        t = t.get_mut(k).and_then(toml::Value::as_table_mut).unwrap();
    }
    let format = drivebench::q::QFormat::parse(t["format"].as_str().unwrap()).unwrap();
    let bump = |raw: &mut toml::Value, value: &mut toml::Value| {
        let r = raw.as_integer().unwrap() + 1;
        *raw = toml::Value::Integer(r);
        *value = toml::Value::Float(format.to_f64(r as i32));
    };
    let (raw, value) = {
        let mut raw = t["raw"].clone();
        let mut value = t["value"].clone();
        match at {
            None => bump(&mut raw, &mut value),
            Some((i, j)) => bump(
                &mut raw.as_array_mut().unwrap()[i].as_array_mut().unwrap()[j],
                &mut value.as_array_mut().unwrap()[i].as_array_mut().unwrap()[j],
            ),
        }
        (raw, value)
    };
    t.insert("raw".into(), raw);
    t.insert("value".into(), value);
    doc
}

/// Every entry element of every shipped calibration is read: one LSB more
/// changes the constants some pipeline on that model loads (or the load
/// refuses it).
#[test]
fn every_calibration_entry_is_read() {
    use drivebench::calibration::loader::{constants_text, model_of};
    use drivebench::firmware::pipeline::PipelineKind;
    let mut report = Vec::new();
    let mut unread_all = Vec::new();
    for file in SHIPPED {
        let text = std::fs::read_to_string(file).unwrap();
        let doc: toml::Table = text.parse().unwrap();
        let cal = Calibration::from_toml_str(&text, Path::new(file)).unwrap();
        let kinds: Vec<PipelineKind> = PipelineKind::ALL
            .into_iter()
            .filter(|k| model_of(*k).0 == cal.meta.model)
            .collect();
        let loaded = |c: &Calibration| -> Vec<Result<String, String>> {
            kinds
                .iter()
                .map(|k| constants_text(c, *k).map_err(|e| e.to_string()))
                .collect()
        };
        let base = loaded(&cal);
        assert!(base.iter().all(Result::is_ok), "{file}: {base:?}");
        let elements = entry_elements(&doc);
        let mut unread = Vec::new();
        for (name, path, at) in &elements {
            let changed: Calibration =
                toml::from_str(&toml::to_string(&bumped(&doc, path, *at)).unwrap()).unwrap();
            if loaded(&changed) == base {
                unread.push(name.clone());
            }
        }
        report.push(format!(
            "{file}: {} of {} entry elements read",
            elements.len() - unread.len(),
            elements.len()
        ));
        unread_all.extend(unread.into_iter().map(|n| format!("{file}: {n}")));
    }
    eprintln!("{}", report.join("\n"));
    assert!(
        unread_all.is_empty(),
        "{}\nunread:\n{}",
        report.join("\n"),
        unread_all.join("\n")
    );
}
