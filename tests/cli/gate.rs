//! The drift gate through the real binary on a real (small) corpus: golden
//! files, calibrations and recordings copied from the shipped ones into a
//! temporary root, then altered the way users alter them.

use std::fs;

use drivebench::design::calibration::Calibration;

use crate::cli;
use cli::{repo, run_at as drivebench, text, TempDir};

const ENTRIES: &[&str] = &["locked_25pct", "reversal_10nm_pos"];

/// A corpus of two shipped entries (with their goldens) in a temp dir.
struct Corpus {
    /// Removes the corpus when the test ends.
    _dir: TempDir,
    root: std::path::PathBuf,
}

fn corpus(tag: &str) -> Corpus {
    let dir = cli::small_corpus(&format!("gate-{tag}"), ENTRIES, true);
    let root = dir.path().to_path_buf();
    Corpus { _dir: dir, root }
}

/// One LSB more in an entry of kf4's calibration: every kf4 case drifts.
fn one_lsb_in_kf4(c: &Corpus) {
    let file = c.root.join("calibrations/kf4-thesis.toml");
    let mut cal = Calibration::load(&file).unwrap();
    // kf4's row form is [A_d B_d] itself: A_d-co[1][1]
    let m = &mut cal.kf.contact_rows;
    m.raw[1][1] += 1;
    m.value[1][1] = m.format.to_f64(m.raw[1][1]);
    cal.save(&file).unwrap();
}

#[test]
fn the_shipped_golden_passes() {
    let c = corpus("pass");
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        text(&o).contains("8 passed, 0 failed, 0 errors"),
        "{}",
        text(&o)
    );
}

#[test]
fn one_lsb_in_a_calibration_fails_the_gate_and_names_the_first_tick_and_state() {
    let c = corpus("lsb");
    one_lsb_in_kf4(&c);
    let o = drivebench(&c.root, &["check", "--details"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    // only kf4 uses this calibration: the kf5 family still passes
    assert!(
        t.contains("reversal_10nm_pos/kf4") && t.contains("FAIL"),
        "{t}"
    );
    assert!(
        t.contains("reversal_10nm_pos/kf5  ") || t.contains("reversal_10nm_pos/kf5 "),
        "{t}"
    );
    assert!(t.contains("6 passed, 2 failed, 0 errors"), "{t}");
    // the drift table names a state, its first divergent frame and time
    let table = t
        .split("drift in reversal_10nm_pos/kf4:")
        .nth(1)
        .expect("a drift section");
    let first = table.lines().nth(2).expect("a first drifting field");
    let cols: Vec<&str> = first.split_whitespace().collect();
    assert!(
        ["omega_m", "v_v", "theta_diff", "f_load"].contains(&cols[0])
            || cols[0].starts_with("pending_"),
        "{first}"
    );
    let frame: u64 = cols[1].parse().unwrap();
    let time: f64 = cols[2].parse().unwrap();
    // frame k holds the estimate for (k + 1) ms (`replay::frame_time_s`)
    assert!((time - (frame + 1) as f64 * 1e-3).abs() < 1e-9, "{first}");
    assert!(t.contains("likely cause: the calibration changed"), "{t}");
}

/// A failing check reports what the whole-trace comparison reports, byte
/// for byte: the binary judges every case streaming (the golden read a
/// block at a time, the drift accumulated as the replay runs), the
/// library's `check_with_summaries` on the whole traces. Cases drift by a
/// calibration entry (every kf4 frame from the first backlash change on),
/// by one golden value edited in a late block, and by a tolerance that
/// lets some of it through.
#[test]
fn a_failing_checks_report_is_the_whole_trace_comparisons() {
    use drivebench::golden::trace_file;
    let c = corpus("stream-drift");
    one_lsb_in_kf4(&c);
    // one value of one golden, past the first blocks of frames
    let g = c.root.join("golden/locked_25pct/kf5-rls.dbtrace");
    let mut t = trace_file::read(&g).unwrap();
    let width = t.header.fields.len();
    let k = t.header.frames as usize - 3;
    t.values[k * width + 1] += 5;
    t.header.trace_hash = trace_file::trace_hash(&t.values);
    trace_file::write(&g, &t.header, &t.values).unwrap();
    fs::write(
        c.root.join("golden/tolerances.toml"),
        "[fields]\nv_v = { lsb = 2 }\n",
    )
    .unwrap();
    let json = c.root.join("r.json");
    let o = drivebench(&c.root, &["check", "-o", json.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("5 passed, 3 failed, 0 errors"),
        "{}",
        text(&o)
    );
    let corpus = drivebench::corpus::Corpus::open(&c.root).unwrap();
    let gate = drivebench::check::Gate::for_corpus(&corpus, false).unwrap();
    let whole: Vec<_> = drivebench::check::check_with_summaries(&corpus, &corpus.cases(), &gate, 1)
        .into_iter()
        .map(|c| c.report)
        .collect();
    let failed = whole
        .iter()
        .filter(|r| matches!(r.verdict, drivebench::check::Verdict::Fail { .. }))
        .count();
    assert_eq!(failed, 3);
    assert_eq!(
        fs::read_to_string(&json).unwrap(),
        drivebench::report::json::to_string(&whole)
    );
    // judged by trace hash first or every golden streamed: the same report
    let verified = c.root.join("v.json");
    let o = drivebench(
        &c.root,
        &["check", "--verify-golden", "-o", verified.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(fs::read(&json).unwrap(), fs::read(&verified).unwrap());
}

/// A golden whose values no longer hash to its own header's trace hash
/// (one value edited, the header kept, the checksum restated): `check`
/// judges a case by the hash its header states when the replay's is that
/// hash, so it passes on the header's word (the documented trade-off);
/// `check --verify-golden` decompresses every golden and refuses it, as the
/// whole-trace read does. A golden whose header states the edited values'
/// hash is a drift either way (above).
#[test]
fn a_golden_unlike_its_own_header_is_refused_with_verify_golden() {
    use drivebench::golden::trace_file;
    let c = corpus("verify");
    let g = c.root.join("golden/reversal_10nm_pos/kf4.dbtrace");
    let mut t = trace_file::read(&g).unwrap();
    let width = t.header.fields.len();
    t.values[(t.header.frames as usize / 2) * width] += 1;
    trace_file::write(&g, &t.header, &t.values).unwrap();
    assert!(trace_file::read(&g).is_err(), "the whole read refuses it");
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let o = drivebench(&c.root, &["check", "--verify-golden"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let t = text(&o);
    let line = t
        .lines()
        .find(|l| l.starts_with("reversal_10nm_pos/kf4 "))
        .unwrap_or_else(|| panic!("{t}"));
    assert!(
        line.contains("ERROR") && line.contains("do not match the header's trace hash"),
        "{line}"
    );
    assert!(t.contains("7 passed, 0 failed, 1 errors"), "{t}");
}

#[test]
fn jobs_do_not_change_the_report() {
    let c = corpus("jobs");
    let (j1, j2) = (c.root.join("j1.json"), c.root.join("j2.json"));
    let o1 = drivebench(
        &c.root,
        &["check", "--jobs", "1", "-o", j1.to_str().unwrap()],
    );
    let o2 = drivebench(
        &c.root,
        &["check", "--jobs", "2", "-o", j2.to_str().unwrap()],
    );
    assert_eq!(o1.stdout, o2.stdout);
    assert_eq!(fs::read(&j1).unwrap(), fs::read(&j2).unwrap());
    let junit = c.root.join("r.xml");
    let o = drivebench(&c.root, &["check", "--junit", junit.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0));
    let xml = fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("tests=\"8\" failures=\"0\" errors=\"0\"")
            && xml.contains("classname=\"locked_25pct\" name=\"kf5-rls\""),
        "{xml}"
    );
}

#[test]
fn corrupt_and_truncated_golden_are_reported_never_trusted() {
    let c = corpus("corrupt");
    let flipped = c.root.join("golden/locked_25pct/kf5.dbtrace");
    let mut bytes = fs::read(&flipped).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    fs::write(&flipped, bytes).unwrap();
    let cut = c.root.join("golden/reversal_10nm_pos/kf6.dbtrace");
    let bytes = fs::read(&cut).unwrap();
    fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let t = text(&o);
    for case in ["locked_25pct/kf5 ", "reversal_10nm_pos/kf6 "] {
        let line = t
            .lines()
            .find(|l| l.starts_with(case))
            .unwrap_or_else(|| panic!("{case}: {t}"));
        assert!(
            line.contains("ERROR")
                && line.contains("corrupt or truncated")
                && line.contains("drivebench bless"),
            "{line}"
        );
    }
    assert!(t.contains("6 passed, 0 failed, 2 errors"), "{t}");
}

#[test]
fn shards_cover_the_corpus_exactly_once() {
    let c = corpus("shard");
    let mut seen = Vec::new();
    for k in 1..=3 {
        let f = c.root.join(format!("s{k}.json"));
        let o = drivebench(
            &c.root,
            &[
                "check",
                "--shard",
                &format!("{k}/3"),
                "-o",
                f.to_str().unwrap(),
            ],
        );
        assert_eq!(o.status.code(), Some(0), "{}", text(&o));
        let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&f).unwrap()).unwrap();
        seen.extend(
            v["cases"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r["case"].as_str().unwrap().to_string()),
        );
    }
    let mut all = seen.clone();
    all.sort();
    all.dedup();
    assert_eq!(all.len(), seen.len(), "a case ran in two shards: {seen:?}");
    assert_eq!(all.len(), 8, "{seen:?}");
    let o = drivebench(&c.root, &["check", "--shard", "4/3"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn missing_golden_says_how_to_fix_it_and_bless_writes_only_with_accept() {
    let c = corpus("bless");
    let golden = c.root.join("golden/locked_25pct/kf4.dbtrace");
    let original = fs::read(&golden).unwrap();
    fs::remove_file(&golden).unwrap();
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("no golden trace yet")
            && text(&o).contains("drivebench bless locked_25pct --accept"),
        "{}",
        text(&o)
    );
    let o = drivebench(&c.root, &["bless", "locked_25pct"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(
        !golden.exists(),
        "bless without --accept wrote {}",
        golden.display()
    );
    let o = drivebench(&c.root, &["bless", "locked_25pct", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // byte for byte the shipped golden: replay is deterministic, and the
    // header records the same calibration, code version and cost table
    assert!(
        std::fs::read(&golden).unwrap() == original,
        "bless wrote other bytes"
    );
    assert_eq!(drivebench(&c.root, &["check"]).status.code(), Some(0));
    let o = drivebench(&c.root, &["bless", "nonexistent"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn tolerance_naming_an_unknown_state_is_refused() {
    let c = corpus("tol");
    fs::write(
        c.root.join("golden/tolerances.toml"),
        "[fields]\nvelocity = { lsb = 2 }\n",
    )
    .unwrap();
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("fields.velocity") && text(&o).contains("no pipeline has a state"),
        "{}",
        text(&o)
    );
    // a known one is accepted and still passes
    fs::write(
        c.root.join("golden/tolerances.toml"),
        "[fields]\nv_v = { lsb = 2 }\nomega_m = { units = 0.01 }\n",
    )
    .unwrap();
    assert_eq!(drivebench(&c.root, &["check"]).status.code(), Some(0));
}

#[test]
fn a_recording_missing_a_channel_is_an_error_before_the_first_tick() {
    let c = corpus("channel");
    let file = c.root.join("recordings/locked_25pct.mcap");
    let mut rec = drivebench::recording::read_mcap(&file).unwrap();
    rec.channels.retain(|ch| ch.topic != "/sensors/hall");
    drivebench::recording::write_mcap(&rec, &file).unwrap();
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let line = text(&o)
        .lines()
        .find(|l| l.starts_with("locked_25pct/kf5 "))
        .unwrap()
        .to_string();
    assert!(
        line.contains("locked_25pct.mcap") && line.contains("/sensors/hall"),
        "{line}"
    );
}

#[test]
fn add_makes_a_recording_a_golden_test() {
    let c = corpus("add");
    let src = c.root.join("field_log.mcap");
    fs::copy(repo().join("recordings/locked_50pct.mcap"), &src).unwrap();
    let o = drivebench(
        &c.root,
        &[
            "add",
            src.to_str().unwrap(),
            "--name",
            "my_log",
            "--pipelines",
            "kf5,kf4",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(c.root.join("recordings/my_log.mcap").exists());
    let origin = fs::read_to_string(c.root.join("recordings/my_log.origin.toml")).unwrap();
    assert!(
        origin.contains("field_log.mcap") && origin.contains("xxh3_64"),
        "{origin}"
    );
    assert!(
        text(&o).contains("recording my_log  pipeline kf4"),
        "{}",
        text(&o)
    );
    let manifest = fs::read_to_string(c.root.join("golden/manifest.toml")).unwrap();
    assert!(manifest.contains("my_log"), "{manifest}");
    // not blessed yet: the gate says so
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("drivebench bless my_log --accept"),
        "{}",
        text(&o)
    );
    assert_eq!(
        drivebench(&c.root, &["bless", "my_log", "--accept"])
            .status
            .code(),
        Some(0)
    );
    let o = drivebench(&c.root, &["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("10 passed"), "{}", text(&o));
    // adding the same name twice, or a file that is not a recording, is refused
    assert_eq!(
        drivebench(&c.root, &["add", src.to_str().unwrap(), "--name", "my_log"])
            .status
            .code(),
        Some(2)
    );
    let junk = c.root.join("junk.mcap");
    fs::write(&junk, b"not an mcap file").unwrap();
    let o = drivebench(&c.root, &["add", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!c.root.join("recordings/junk.mcap").exists());
}

#[test]
fn check_selects_cases_by_name_case_or_glob() {
    let c = corpus("select");
    for (args, summary) in [
        (&["check", "*/kf4"][..], "2 passed, 0 failed, 0 errors"),
        (
            &["check", "locked_25pct/kf5"][..],
            "1 passed, 0 failed, 0 errors",
        ),
        (
            &["check", "locked_25pct"][..],
            "4 passed, 0 failed, 0 errors",
        ),
        (
            &["check", "reversal_*/kf5*", "locked_25pct/kf6"][..],
            "3 passed, 0 failed, 0 errors",
        ),
    ] {
        let o = drivebench(&c.root, args);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {}", text(&o));
        assert!(text(&o).contains(summary), "{args:?}: {}", text(&o));
    }
    let o = drivebench(&c.root, &["check", "nope*"]);
    cli::assert_says(&o, 2, "`nope*` selects no case");
}

#[test]
fn check_json_is_a_switch_and_o_writes_the_report_file() {
    let c = corpus("json");
    let o = drivebench(&c.root, &["check", "*/kf5", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    assert!(v.to_string().contains("locked_25pct/kf5"), "{v}");
    // the table went to stderr
    assert!(
        cli::stderr(&o).contains("2 passed, 0 failed, 0 errors"),
        "{}",
        text(&o)
    );
    let file = c.root.join("report.json");
    let o = drivebench(&c.root, &["check", "*/kf5", "-o", file.to_str().unwrap()]);
    cli::assert_wrote(&o, &file);
    let written: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(written, v);
    // --quiet: the result only
    let o = drivebench(
        &c.root,
        &["check", "*/kf5", "-o", file.to_str().unwrap(), "-q"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(cli::stderr(&o).is_empty(), "{}", cli::stderr(&o));
    assert!(cli::stdout(&o).contains("2 passed"), "{}", text(&o));
}

#[test]
fn the_root_is_found_upwards_of_the_working_directory() {
    let c = corpus("upwards");
    let sub = c.root.join("recordings");
    let o = cli::run_in(&sub, &["check", "*/kf5"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(text(&o).contains("2 passed"), "{}", text(&o));
    // and outside any corpus, without --root, the error says what to do
    let empty = TempDir::new("gate-noroot");
    let o = cli::run_in(empty.path(), &["check"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o).contains("golden/manifest.toml") && text(&o).contains("--root"),
        "{}",
        text(&o)
    );
}

#[test]
fn bless_accept_does_not_tell_the_user_to_run_bless() {
    let c = corpus("bless-accept");
    for p in ["kf4", "kf6"] {
        fs::remove_file(c.root.join(format!("golden/locked_25pct/{p}.dbtrace"))).unwrap();
    }
    let o = drivebench(&c.root, &["bless", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let t = text(&o);
    assert!(!t.contains("ERROR"), "{t}");
    assert!(!t.contains("drivebench bless"), "{t}");
    assert!(t.contains("no golden trace yet"), "{t}");
    for p in ["kf4", "kf6"] {
        let f = c.root.join(format!("golden/locked_25pct/{p}.dbtrace"));
        assert!(t.contains(&format!("wrote {}", f.display())), "{t}");
    }
    // bless selects like check
    let o = drivebench(&c.root, &["bless", "*/kf9"]);
    cli::assert_says(&o, 2, "selects no case");
}

#[test]
fn add_refuses_a_duplicate_and_remove_undoes_add() {
    let c = corpus("remove");
    let src = c.root.join("incoming/field_log.mcap");
    fs::create_dir_all(src.parent().unwrap()).unwrap();
    fs::copy(repo().join("recordings/locked_50pct.mcap"), &src).unwrap();
    let manifest_now = || drivebench::corpus::Corpus::open(&c.root).unwrap().manifest;
    let before = manifest_now();
    let o = drivebench(
        &c.root,
        &[
            "add",
            src.to_str().unwrap(),
            "--name",
            "my_log",
            "--pipelines",
            "kf5",
            "--accept",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let origin = fs::read_to_string(c.root.join("recordings/my_log.origin.toml")).unwrap();
    // repository-relative, not an absolute path of this machine
    assert!(
        origin.contains("source = \"incoming/field_log.mcap\""),
        "{origin}"
    );
    let manifest = fs::read_to_string(c.root.join("golden/manifest.toml")).unwrap();
    assert!(!manifest.contains("[calibrations]"), "{manifest}");
    assert!(c.root.join("golden/my_log/kf5.dbtrace").exists());
    // the same content under another name, and a copy of a corpus recording
    let o = drivebench(&c.root, &["add", src.to_str().unwrap(), "--name", "again"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("already in the corpus as `my_log`"),
        "{}",
        text(&o)
    );
    let copy = c.root.join("incoming/copy.mcap");
    fs::copy(c.root.join("recordings/locked_25pct.mcap"), &copy).unwrap();
    let o = drivebench(&c.root, &["add", copy.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        text(&o).contains("already in the corpus as `locked_25pct`"),
        "{}",
        text(&o)
    );
    assert!(!c.root.join("recordings/again.mcap").exists());
    assert!(!c.root.join("recordings/copy.mcap").exists());
    // remove undoes add: the manifest as before, the files gone
    let snap = c.root.join("golden/snapshots/my_log.snap");
    fs::create_dir_all(snap.parent().unwrap()).unwrap();
    fs::write(&snap, "summary").unwrap();
    let o = drivebench(&c.root, &["remove", "my_log"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert_eq!(manifest_now(), before);
    for gone in [
        "recordings/my_log.mcap",
        "recordings/my_log.origin.toml",
        "golden/my_log",
        "golden/snapshots/my_log.snap",
    ] {
        assert!(!c.root.join(gone).exists(), "{gone} is still there");
    }
    assert_eq!(drivebench(&c.root, &["check"]).status.code(), Some(0));
    // an unknown name is refused and nothing changes
    let o = drivebench(&c.root, &["remove", "my_log"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o).contains("`my_log` is not in"), "{}", text(&o));
    let o = drivebench(&c.root, &["remove", "../golden"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(c.root.join("golden/manifest.toml").exists());
}

/// An entry synthesised from a scenario at check time: no MCAP stored; the
/// recording made once into the cache, blessed, gated; a changed scenario
/// is a changed recording, not a silent pass.
#[test]
fn an_entry_synthesised_from_its_scenario_is_gated_without_a_stored_recording() {
    let c = cli::small_corpus_of("gate-synth", &[], &["kf5"], false);
    let root = c.path();
    fs::create_dir_all(root.join("scenarios")).unwrap();
    let scenario = fs::read_to_string(repo().join("recordings/locked_25pct.toml"))
        .unwrap()
        .replace("duration_s = ", "duration_s = 0.5 # ");
    fs::write(root.join("scenarios/short_lock.toml"), &scenario).unwrap();
    fs::write(
        root.join("golden/manifest.toml"),
        "[[entry]]\nrecording = \"short_lock\"\nscenario = \"scenarios/short_lock.toml\"\npipelines = [\"kf5\"]\n",
    )
    .unwrap();
    let o = drivebench(root, &["check"]);
    assert!(
        o.status.code() == Some(2) && text(&o).contains("no golden trace yet"),
        "{}",
        text(&o)
    );
    let o = drivebench(root, &["bless", "short_lock", "--accept"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    assert!(root.join("golden/short_lock/kf5.dbtrace").is_file());
    assert!(!root.join("recordings/short_lock.mcap").exists());
    let cached: Vec<_> = fs::read_dir(root.join("target/drivebench-synth"))
        .unwrap()
        .map(|e| e.unwrap().path().join("short_lock.mcap"))
        .collect();
    assert!(cached.len() == 1 && cached[0].is_file(), "{cached:?}");
    // synthesised again from an empty cache: the same bytes, still a pass
    fs::remove_dir_all(root.join("target")).unwrap();
    let o = drivebench(root, &["check"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    // another seed is another recording: the gate says so
    fs::write(
        root.join("scenarios/short_lock.toml"),
        scenario.replacen("seed = ", "seed = 9 # ", 1),
    )
    .unwrap();
    let o = drivebench(root, &["check"]);
    assert!(
        o.status.code() == Some(2) && text(&o).contains("recording short_lock changed"),
        "{}",
        text(&o)
    );
    // a stored recording of the same name beside the scenario is ambiguous
    fs::copy(
        repo().join("recordings/locked_25pct.mcap"),
        root.join("recordings/short_lock.mcap"),
    )
    .unwrap();
    let o = drivebench(root, &["check"]);
    assert!(
        o.status.code() == Some(2) && text(&o).contains("exists too"),
        "{}",
        text(&o)
    );
}
