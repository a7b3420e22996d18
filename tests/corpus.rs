//! One test per entry of `golden/manifest.toml`, found when the test runs
//! (so a new entry needs no edit here): the recording replayed through each
//! of its pipelines must match its golden trace bit for bit, and the
//! human-readable summaries of those same replays must match its insta
//! snapshot (`golden/snapshots/NAME.snap`). `cargo test --test corpus NAME`
//! runs the entries whose name contains NAME, as libtest filters. After a
//! reviewed change: `drivebench bless NAME --accept` for the traces,
//! `INSTA_UPDATE=always cargo test --test corpus` (then the diff of
//! `golden/snapshots/`) or `cargo insta review` for the summaries.
//!
//! `harness = false` (Cargo.toml): `main` builds the trials with
//! `libtest-mimic`, which reports, filters and runs them in parallel as
//! libtest does.

use std::path::Path;
use std::sync::Arc;

use drivebench::check::{check, check_with_summaries, Gate, Verdict};
use drivebench::corpus::{Case, Corpus};
use drivebench::session;
use libtest_mimic::{Arguments, Failed, Trial};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped corpus and the gate `check` applies to it.
struct Shared {
    corpus: Corpus,
    gate: Gate,
}

/// The cases of the manifest entry `name`.
fn cases_of(corpus: &Corpus, name: &str) -> Result<Vec<Case>, Failed> {
    let cases: Vec<Case> = corpus
        .cases()
        .into_iter()
        .filter(|c| c.recording == name)
        .collect();
    if cases.is_empty() {
        return Err(format!("{name}: no case of that name in golden/manifest.toml").into());
    }
    Ok(cases)
}

/// Checks one manifest entry: every case passes the gate, and the summaries
/// of the replays it judged match the snapshot.
fn corpus_entry(shared: &Shared, name: &str) -> Result<(), Failed> {
    let corpus = &shared.corpus;
    let cases = cases_of(corpus, name)?;
    let mut summaries = String::new();
    let mut failed = Vec::new();
    for checked in check_with_summaries(corpus, &cases, &shared.gate, 1) {
        let report = &checked.report;
        if !matches!(report.verdict, Verdict::Pass { .. }) {
            failed.push(format!(
                "{}:\n{}",
                report.case,
                drivebench::report::table(std::slice::from_ref(report))
            ));
        }
        if let Some(s) = &checked.summary {
            summaries.push_str(&format!("{s}\n"));
        }
    }
    if !failed.is_empty() {
        return Err(failed.join("\n").into());
    }
    // a mismatch panics (insta's report); the harness catches it and
    // reports the trial failed
    insta::with_settings!({
        snapshot_path => root().join("golden/snapshots"),
        prepend_module_to_snapshot => false,
        omit_expression => true,
    }, {
        insta::assert_snapshot!(name.to_string(), summaries);
    });
    Ok(())
}

/// Every snapshot belongs to a manifest entry (`drivebench remove` deletes
/// an entry's snapshot with it; a left-over one gates nothing).
fn no_stray_snapshots(corpus: &Corpus) -> Result<(), Failed> {
    let dir = root().join("golden/snapshots");
    let mut stray = Vec::new();
    for e in std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}", dir.display()))? {
        let path = e.map_err(|e| e.to_string())?.path();
        if path.extension().is_some_and(|x| x == "snap") {
            let stem = path.file_stem().unwrap_or_default().to_string_lossy();
            if !corpus.manifest.entries.iter().any(|e| e.recording == stem) {
                stray.push(path.display().to_string());
            }
        }
    }
    if stray.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "snapshots of no manifest entry (delete them): {}",
            stray.join(", ")
        )
        .into())
    }
}

/// The recording [`summaries_are_those_of_a_replay_of_their_own`] checks.
const SAME_AS_CHECK: &str = "locked_25pct";

/// What the entries rest on: `check_with_summaries` judges as `check` does,
/// and its summaries are those `session::run` (what `replay` prints) makes.
fn summaries_are_those_of_a_replay_of_their_own(shared: &Shared) -> Result<(), Failed> {
    let (corpus, gate) = (&shared.corpus, &shared.gate);
    let cases = cases_of(corpus, SAME_AS_CHECK)?;
    let with = check_with_summaries(corpus, &cases, gate, 2);
    let without = check(corpus, &cases, gate, 1);
    for ((w, mut plain), case) in with.iter().zip(without).zip(&cases) {
        // the only field a run may change: its wall time
        plain.seconds = w.report.seconds;
        assert_eq!(w.report, plain, "{}", case.id());
        let own = session::run(
            &corpus.recording_path(&case.recording).expect("recording"),
            case.pipeline,
            &corpus.calibration_path(case.pipeline),
            &gate.costs,
            gate.budget,
        )
        .map_err(|e| format!("{}: {e}", case.id()))?;
        let summary = w
            .summary
            .as_ref()
            .ok_or(format!("{}: no summary", case.id()))?;
        assert_eq!(
            summary.to_string(),
            own.summary.to_string(),
            "{}",
            case.id()
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Arguments::from_args();
    let corpus = Corpus::open(root()).expect("golden/manifest.toml reads");
    let gate = Gate::for_corpus(&corpus, false).expect("golden/tolerances.toml reads");
    let shared = Arc::new(Shared { corpus, gate });
    let mut trials: Vec<Trial> = shared
        .corpus
        .manifest
        .entries
        .iter()
        .map(|e| {
            let shared = Arc::clone(&shared);
            let name = e.recording.clone();
            Trial::test(e.recording.clone(), move || corpus_entry(&shared, &name))
        })
        .collect();
    let stray = Arc::clone(&shared);
    trials.push(Trial::test("no_stray_snapshots", move || {
        no_stray_snapshots(&stray.corpus)
    }));
    trials.push(Trial::test(
        "summaries_are_those_of_a_replay_of_their_own",
        move || summaries_are_those_of_a_replay_of_their_own(&shared),
    ));
    libtest_mimic::run(&args, trials).exit_code()
}
