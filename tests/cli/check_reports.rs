//! Drift attribution and the reports of `check`, through the real binary on
//! a temporary corpus of a few shipped recordings. The goldens are blessed
//! into it first with this build, so they carry schema-3 headers (what they
//! were made from); the schema-2 goldens of earlier releases are made from
//! them (`as_schema_2`) where a test is about them.

use std::fs;
use std::path::PathBuf;
use std::process::Output;

use drivebench::design::calibration::Calibration;
use drivebench::golden::trace_file::{self, HashKind, TRACE_SCHEMA};

use crate::cli;
use cli::{text, TempDir};

const RECORDINGS: &[&str] = &["locked_25pct", "reversal_10nm_pos", "coastdown"];
const PIPELINES: &[&str] = &["kf5", "kf5-rls", "kf4"];

/// A temporary corpus, removed on drop.
struct Root(TempDir);

impl Root {
    fn path(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }

    /// `drivebench ARGS --root ROOT`.
    fn run(&self, args: &[&str]) -> Output {
        cli::run_at(self.0.path(), args)
    }
}

/// A corpus of [`RECORDINGS`] through kf5, kf5-rls and kf4; with
/// `shipped_goldens` the shipped golden files are copied, otherwise every
/// golden is blessed here with this build.
fn corpus(tag: &str, shipped_goldens: bool) -> Root {
    let dir = cli::small_corpus_of(
        &format!("reports-{tag}"),
        RECORDINGS,
        PIPELINES,
        shipped_goldens,
    );
    let root = Root(dir);
    if !shipped_goldens {
        let o = root.run(&["bless", "--accept"]);
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    }
    root
}

/// FNV-1a 64 of a file's bytes, hex: the recording hash of schemas 2-4.
fn fnv_of_file(file: &std::path::Path) -> String {
    let bytes = fs::read(file).unwrap();
    format!("{:016x}", trace_file::fnv1a(bytes.iter().copied()))
}

/// Rewrites every golden of the corpus as a schema-2 golden (no record of
/// what it was made from, an FNV recording hash), as goldens blessed
/// before drift attribution are.
fn as_schema_2(root: &Root) {
    for dir in fs::read_dir(root.path("golden")).unwrap() {
        let dir = dir.unwrap().path();
        if !dir.is_dir() {
            continue;
        }
        for file in fs::read_dir(&dir).unwrap() {
            let file = file.unwrap().path();
            if file.extension().is_some_and(|e| e == "dbtrace") {
                let mut g = trace_file::read(&file).unwrap();
                (g.header.schema, g.header.made_from) = (2, None);
                g.header.trace_hash = HashKind::Fnv1a.trace_hash(&g.values);
                // schemas 2-4 record the recording's FNV-1a hash
                let recording = root.path(&format!("recordings/{}.mcap", g.header.recording));
                g.header.recording_hash = fnv_of_file(&recording);
                trace_file::write(&file, &g.header, &g.values).unwrap();
            }
        }
    }
}

/// One LSB more on `kf.gain.k[1][1]` of kf5-thesis.toml, raw and value
/// consistent (the judged change). Returns (old raw, new raw).
fn one_lsb_on_k11(root: &Root) -> (i32, i32) {
    let file = root.path("calibrations/kf5-thesis.toml");
    let mut cal = Calibration::load(&file).unwrap();
    let m = &mut cal.kf.gain.k;
    let old = m.raw[1][1];
    m.raw[1][1] += 1;
    m.value[1][1] = m.format.to_f64(m.raw[1][1]);
    cal.save(&file).unwrap();
    (old, old + 1)
}

#[test]
fn a_one_lsb_calibration_change_is_one_block_naming_the_entry_and_both_raw_values() {
    let root = corpus("lsb", false);
    let (old, new) = one_lsb_on_k11(&root);
    let json = root.path("report.json");
    let o = root.run(&["check", "-o", json.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    let lines = t.lines().count();
    assert!(lines <= 20, "{lines} lines:\n{t}");
    let heading =
        format!("calibration entry kf.gain.k[1][1] changed: raw {old} -> {new} (kf5-thesis.toml)");
    assert_eq!(t.matches(&heading).count(), 1, "{t}");
    // kf5 and kf5-rls use the calibration, kf4 does not
    assert!(t.contains("moved 6 cases (kf5 3, kf5-rls 3)"), "{t}");
    assert!(t.contains("3 passed, 6 failed, 0 errors"), "{t}");
    assert!(
        !t.contains("drift in"),
        "per-case tables only with --details: {t}"
    );
    // the JSON report: versioned, totals, the cause with both raw values,
    // and each failing case with the time of its first divergence
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["tool"], "drivebench");
    assert_eq!(v["schema_version"], 1);
    assert_eq!(v["totals"]["failed"], 6);
    assert_eq!(v["totals"]["cases"], 9);
    let cause = &v["causes"][0]["causes"][0];
    assert_eq!(cause["kind"], "calibration", "{cause}");
    assert_eq!(cause["file"], "kf5-thesis.toml");
    let change = &cause["changes"][0];
    assert_eq!(change["entry"], "kf.gain.k[1][1]");
    assert_eq!(change["old_raw"], old);
    assert_eq!(change["new_raw"], new);
    let cases = v["cases"].as_array().unwrap();
    for c in cases {
        let failing = c["status"] == "fail";
        assert_eq!(failing, c["pipeline"] != "kf4", "{c}");
        if failing {
            let frame = c["first_frame"].as_u64().unwrap();
            let time = c["time_s"].as_f64().unwrap();
            // frame k holds the estimate for (k + 1) ms
            assert!((time - (frame + 1) as f64 * 1e-3).abs() < 1e-9, "{c}");
            assert_eq!(c["causes"][0]["kind"], "calibration");
        }
    }
    // --details adds the per-case table, with what changed since bless
    let o = root.run(&["check", "--details"]);
    let t = text(&o);
    assert!(
        t.contains("drift in coastdown/kf5:")
            && t.contains(&format!("changed since bless: {heading}")),
        "{t}"
    );
}

#[test]
fn a_changed_recording_is_named_as_the_input_with_both_hashes() {
    let root = corpus("recording", false);
    let file = root.path("recordings/locked_25pct.mcap");
    let old = drivebench::session::recording_hash(&fs::read(&file).unwrap());
    fs::copy(root.path("recordings/reversal_10nm_pos.mcap"), &file).unwrap();
    let new = drivebench::session::recording_hash(&fs::read(&file).unwrap());
    let o = root.run(&["check"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    let heading = format!(
        "recording locked_25pct changed: content hash {old} -> {new} (an input change, not estimator drift)"
    );
    assert_eq!(t.matches(&heading).count(), 1, "{t}");
    assert!(
        t.contains("3 cases not checked (kf4 1, kf5 1, kf5-rls 1)")
            && t.contains("drivebench bless locked_25pct --accept --recording-changed"),
        "{t}"
    );
    assert!(t.lines().count() <= 20, "{t}");
}

#[test]
fn a_firmware_code_change_is_named_with_both_versions() {
    // Simulated: a test cannot rebuild its own binary with other firmware
    // sources, so the golden is edited into what an older firmware would
    // have left: another `code_version` in its header and one state one
    // LSB off at one frame. From the header comparison's side that is
    // exactly a firmware change that moved one value.
    let root = corpus("code", false);
    let file = root.path("golden/reversal_10nm_pos/kf4.dbtrace");
    let mut g = trace_file::read(&file).unwrap();
    let now = g.header.made_from.as_ref().unwrap().code_version.clone();
    assert_eq!(now, drivebench::golden::provenance::CODE_VERSION);
    g.header.made_from.as_mut().unwrap().code_version = "00000000000000aa".into();
    let width = g.header.fields.len();
    let v_v = g
        .header
        .fields
        .iter()
        .position(|f| f.name == "v_v")
        .unwrap();
    g.values[500 * width + v_v] += 1;
    g.header.trace_hash = HashKind::of_schema(g.header.schema).trace_hash(&g.values);
    trace_file::write(&file, &g.header, &g.values).unwrap();
    let o = root.run(&["check"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    let heading = format!(
        "firmware code changed (src/firmware, src/q, src/cpu): version 00000000000000aa -> {now}"
    );
    assert_eq!(t.matches(&heading).count(), 1, "{t}");
    assert!(
        t.contains("moved 1 case (kf4 1)")
            && t.contains("v_v  1 case at frame 500: reversal_10nm_pos/kf4 @500"),
        "{t}"
    );
    assert!(!t.contains("calibration entry"), "{t}");
}

#[test]
fn a_schema_2_golden_passes_and_its_drift_says_re_bless() {
    let root = corpus("schema2", false);
    as_schema_2(&root);
    let o = root.run(&["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    one_lsb_on_k11(&root);
    let o = root.run(&["check"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains(
            "cause unknown: blessed before drift attribution (golden header schema 2); re-bless"
        ) && !t.contains("calibration entry"),
        "{t}"
    );
}

#[test]
fn bless_upgrades_a_passing_schema_2_header_and_keeps_every_value() {
    let root = corpus("upgrade", false);
    as_schema_2(&root);
    let file = root.path("golden/locked_25pct/kf5.dbtrace");
    let before = trace_file::read(&file).unwrap();
    assert_eq!(before.header.schema, 2);
    let o = root.run(&["bless"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains(&format!(
            "9 passing golden headers would be rewritten to schema {TRACE_SCHEMA}"
        )),
        "{}",
        text(&o)
    );
    assert_eq!(
        trace_file::read(&file).unwrap(),
        before,
        "bless without --accept wrote"
    );
    let o = root.run(&["bless", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("rewrote the header of {}", file.display())),
        "{}",
        text(&o)
    );
    let after = trace_file::read(&file).unwrap();
    assert_eq!(after.values, before.values);
    // the same values' hash, of the new schema's kind (XXH3 since schema 4)
    assert_eq!(
        after.header.trace_hash,
        trace_file::trace_hash(&before.values)
    );
    assert_eq!(after.header.schema, TRACE_SCHEMA);
    // the recording hash restated in XXH3 (schema 5), from the FNV one
    let recording = fs::read(root.path("recordings/locked_25pct.mcap")).unwrap();
    assert_ne!(before.header.recording_hash, after.header.recording_hash);
    assert_eq!(
        after.header.recording_hash,
        drivebench::session::recording_hash(&recording)
    );
    let made = after
        .header
        .made_from
        .expect("schema 3 on records what it was made from");
    assert_eq!(made.calibration_file, "kf5-thesis.toml");
    assert!(made.calibration.contains_key("kf.gain.k"));
    // nothing left to rewrite: the second bless is a no-op
    let o = root.run(&["bless"]);
    assert!(text(&o).contains("nothing to bless"), "{}", text(&o));
}

#[test]
fn junit_has_times_and_budget_cycles_of_passing_cases() {
    let root = corpus("junit", false);
    let (xml, json) = (root.path("r.xml"), root.path("r.json"));
    let o = root.run(&[
        "check",
        "--budget",
        "--junit",
        xml.to_str().unwrap(),
        "-o",
        json.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains("case means") && t.contains("0 over"), "{t}");
    let x = fs::read_to_string(&xml).unwrap();
    let cases: Vec<&str> = x.lines().filter(|l| l.contains("<testcase ")).collect();
    assert_eq!(cases.len(), 9, "{x}");
    for c in cases {
        let time: f64 = c
            .split("time=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(time > 0.0, "{c}");
    }
    assert_eq!(x.matches("<system-out>mean ").count(), 9, "{x}");
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    for c in v["cases"].as_array().unwrap() {
        assert_eq!(c["status"], "pass");
        let mean = c["budget"]["mean_cycles"].as_f64().unwrap();
        assert!(mean > 100.0 && mean < 2200.0, "{c}");
    }
}

#[test]
fn html_reports_have_a_page_per_failing_case_with_plots_and_an_index() {
    let root = corpus("html", false);
    one_lsb_on_k11(&root);
    let dir = root.path("html");
    let o = root.run(&["check", "--html", dir.to_str().unwrap()]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("(6 case pages)"), "{t}");
    let index = fs::read_to_string(dir.join("index.html")).unwrap();
    assert!(
        index.contains("<a href=\"coastdown--kf5.html\">coastdown/kf5</a>")
            && index.contains("calibration entry kf.gain.k[1][1] changed"),
        "{index}"
    );
    let page = fs::read_to_string(dir.join("coastdown--kf5.html")).unwrap();
    // each drifting state twice (against golden, and the LSB difference),
    // estimate against truth (v_v, omega_m), the cycle histogram
    let svgs = page.matches("<svg").count();
    assert!(svgs >= 5, "{svgs} svgs");
    assert!(page.matches("<polyline").count() > 20 && page.contains("<rect"));
    assert!(page.contains("href=\"index.html\"") && page.contains("class=\"cause\""));
    assert!(page.contains("budget 2200 cycles") && page.contains("against truth"));
    assert!(page.len() < 400_000, "{} bytes", page.len());
    assert!(
        !dir.join("coastdown--kf4.html").exists(),
        "a page for a passing case"
    );
    // replay --html: one page
    let out = root.path("replay-html");
    let o = cli::run(&[
        "replay",
        root.0.arg("recordings/coastdown.mcap").as_str(),
        "--pipeline",
        "kf5",
        "--calibration",
        root.0.arg("calibrations/kf5-thesis.toml").as_str(),
        "--html",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let page = fs::read_to_string(out.join("coastdown--kf5.html")).unwrap();
    assert!(
        page.matches("<svg").count() >= 3 && page.contains("against truth"),
        "{}",
        &page[..500]
    );
}
