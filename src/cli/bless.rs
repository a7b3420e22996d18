//! `drivebench bless [CASE…] [--accept] [--recording-changed]`:
//! regenerates golden traces after review. Prints what would change first;
//! writes nothing without `--accept`; every write is atomic. A case that
//! cannot be replayed, or whose recording changed since bless (unless
//! `--recording-changed`), is refused: nothing is written for it, and bless
//! exits 2. A golden whose values are unchanged but whose header is stale
//! gets its header rewritten, and bless says so; so does a passing golden
//! whose header predates schema 3 or records another calibration, code
//! version or cost table than the corpus has now. The human-readable
//! summaries are insta snapshots: `INSTA_UPDATE=always cargo test --test
//! corpus` rewrites them (review the diff), or `cargo insta review`.

use std::fmt::Write as _;

use crate::check::{self, CaseReport, Verdict};
use crate::corpus::Corpus;
use crate::design::calibration::Calibration;
use crate::golden::provenance::MadeFrom;
use crate::golden::trace_file::{self, GoldenBlocks, HashKind, TraceHeader, TRACE_SCHEMA};
use crate::report;

use super::{BadInput, CmdResult, Ctx, Outcome};

/// Refused cases named in full; the rest are counted.
const REFUSED_LISTED: usize = 8;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cases to bless: a recording name (each of its pipelines),
    /// NAME/PIPELINE, or a glob such as `*/kf4`; all when none.
    #[arg(value_name = "CASE")]
    cases: Vec<String>,
    /// Write the new golden traces.
    #[arg(long)]
    accept: bool,
    /// Also bless cases whose recording changed since their golden was
    /// made (an input change, not drift: only when the new recording is
    /// meant).
    #[arg(long)]
    recording_changed: bool,
    /// Cases replayed in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
}

/// What bless would do with one case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Plan {
    /// Passes: nothing to do.
    Keep,
    /// Passes, but its header predates what it was made from (schema 3)
    /// or its hashes (schema 4), or records another calibration, code version or cost table: the
    /// header is rewritten, every value kept.
    Header,
    /// Write its golden (drift, or a missing, corrupt or stale golden).
    Write,
    /// Cannot be blessed: the recording cannot be replayed, or changed
    /// since bless without `--recording-changed`.
    Refuse,
}

fn plan(r: &CaseReport, recording_changed: bool) -> Plan {
    match &r.verdict {
        Verdict::Pass { .. } => Plan::Keep,
        Verdict::Fail { .. } => Plan::Write,
        Verdict::Error { golden: true, .. } => Plan::Write,
        Verdict::Error {
            recording_changed: true,
            ..
        } if recording_changed => Plan::Write,
        Verdict::Error { .. } => Plan::Refuse,
    }
}

/// A passing golden's header brought up to date (schema, what it was made
/// from, its trace hash of the schema's kind), when it is not: its values
/// are the golden's, untouched, and not held ([`trace_file::rehash`]).
fn upgraded_header(
    corpus: &Corpus,
    case: &crate::corpus::Case,
    costs: &crate::cpu::CostTable,
) -> Result<Option<TraceHeader>, BadInput> {
    let file = corpus.trace_path(case);
    let cal_file = corpus.calibration_path(case.pipeline);
    let cal = Calibration::load(&cal_file)?;
    let made_from = Some(MadeFrom::of(&cal, &cal_file, costs));
    // the header alone (the file's checksum verified, its values not held)
    // tells whether there is anything to upgrade
    if let Some(g) = GoldenBlocks::open(&file) {
        if g.header().schema == TRACE_SCHEMA && g.header().made_from == made_from {
            return Ok(None);
        }
    }
    let (mut header, trace_hash) = match trace_file::rehash(&file) {
        Some(h) => h,
        None => {
            let golden = trace_file::read(&file)?;
            let hash = trace_file::trace_hash(&golden.values);
            (golden.header, hash)
        }
    };
    if header.schema == TRACE_SCHEMA && header.made_from == made_from {
        return Ok(None);
    }
    header.schema = TRACE_SCHEMA;
    header.made_from = made_from;
    header.trace_hash = trace_hash;
    Ok(Some(header))
}

/// Whether the golden at `file` holds exactly `trace_hash`'s values: its
/// header says so and its checksum holds (its values are not held); a
/// golden whose schema hashes with another kind (FNV before schema 4) is
/// hashed again, streaming ([`trace_file::rehash`]).
fn same_values(file: &std::path::Path, trace_hash: &str) -> bool {
    let now = HashKind::of_schema(TRACE_SCHEMA);
    match GoldenBlocks::open(file) {
        Some(g) if HashKind::of_schema(g.header().schema) == now => {
            g.header().trace_hash == trace_hash
        }
        Some(_) => trace_file::rehash(file).is_some_and(|(_, h)| h == trace_hash),
        None => false,
    }
}

/// The check of `cases`, but that a case without a golden yet is not
/// checked (there is nothing to compare with) but replayed streamed for
/// the golden bless will write ([`check::replay_writing`], the recording
/// decoded once for all its cases, nothing of the drive held): its report
/// is check's error for a missing golden, and its run is kept, by case id.
/// A case whose streamed replay fails is checked after all, so that its
/// report is check's.
fn check_or_replay(
    corpus: &Corpus,
    cases: &[crate::corpus::Case],
    gate: &check::Gate,
    jobs: usize,
) -> (
    Vec<CaseReport>,
    std::collections::HashMap<String, check::Written>,
) {
    let missing: Vec<&crate::corpus::Case> = cases
        .iter()
        .filter(|c| !corpus.trace_path(c).exists())
        .collect();
    let mut replayed = std::collections::HashMap::new();
    let mut by_recording = missing.clone();
    by_recording.sort_by(|a, b| a.recording.cmp(&b.recording));
    for group in by_recording.chunk_by(|a, b| a.recording == b.recording) {
        let Ok(runs) = check::replay_writing(corpus, &group[0].recording, group, gate) else {
            continue;
        };
        for (case, run) in group.iter().zip(runs) {
            if let Ok(w) = run {
                replayed.insert(case.id(), w);
            }
        }
    }
    let rest: Vec<crate::corpus::Case> = cases
        .iter()
        .filter(|c| !replayed.contains_key(&c.id()))
        .cloned()
        .collect();
    let mut checked = check::check(corpus, &rest, gate, jobs).into_iter();
    let reports = cases
        .iter()
        .map(|c| match replayed.get(&c.id()) {
            Some(w) => CaseReport {
                case: c.id(),
                recording: c.recording.clone(),
                pipeline: c.pipeline.name().to_string(),
                verdict: Verdict::Error {
                    message: format!(
                        "{}: no golden trace yet: review the replay and run `drivebench bless {} --accept`",
                        corpus.trace_path(c).display(),
                        w.header.recording
                    ),
                    golden: true,
                    recording_changed: false,
                },
                causes: Vec::new(),
                seconds: 0.0,
            },
            None => checked.next().expect("a report of each case checked"),
        })
        .collect();
    (reports, replayed)
}

/// `a, b, c` for at most [`REFUSED_LISTED`] names, then "and N more".
fn at_most(names: &[&str]) -> String {
    let mut out = names
        .iter()
        .take(REFUSED_LISTED)
        .copied()
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > REFUSED_LISTED {
        let _ = write!(out, " and {} more", names.len() - REFUSED_LISTED);
    }
    out
}

/// What bless will do, case by case, and the drift behind each write. A
/// missing or stale golden is what bless is for, so it is shown as a
/// write, not as the ERROR that `check` prints with its hint to bless.
fn plan_table(
    reports: &[CaseReport],
    plans: &[Plan],
    corpus: &Corpus,
    cases: &[crate::corpus::Case],
) -> String {
    let width = reports.iter().map(|r| r.case.len()).fold(4, usize::max);
    let mut out = String::new();
    for (r, p) in reports.iter().zip(plans) {
        let what = match (p, &r.verdict) {
            (Plan::Keep, _) => "keep    passes".to_string(),
            (Plan::Header, _) => {
                "header  passes; header rewritten with what it was made from".to_string()
            }
            (Plan::Write, Verdict::Fail { .. }) => "write   drift (below)".to_string(),
            (Plan::Write, Verdict::Error { message, .. }) => {
                let missing = cases
                    .iter()
                    .find(|c| c.id() == r.case)
                    .is_some_and(|c| !corpus.trace_path(c).exists());
                if missing {
                    "write   no golden trace yet".to_string()
                } else {
                    format!("write   {message}")
                }
            }
            (Plan::Refuse, Verdict::Error { message, .. }) => format!("REFUSE  {message}"),
            (_, v) => format!("{v:?}"),
        };
        let _ = writeln!(out, "{:<width$}  {what}", r.case);
    }
    let drifting: Vec<CaseReport> = reports
        .iter()
        .filter(|r| matches!(r.verdict, Verdict::Fail { .. }))
        .cloned()
        .collect();
    let details = report::table(&drifting);
    if let Some(at) = details.find("\ndrift in ") {
        out.push_str(&details[at..]);
    }
    out
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let corpus = Corpus::open(&ctx.root()?)?;
    let cases = super::select_cases(corpus.require_cases()?, &args.cases)?;
    let gate = crate::check::Gate::for_corpus(&corpus, false)?;
    let (reports, mut replayed) = check_or_replay(&corpus, &cases, &gate, args.jobs.max(1));
    let case_of = |r: &CaseReport| {
        cases
            .iter()
            .find(|c| c.id() == r.case)
            .expect("report of a case")
    };
    let mut upgrades = Vec::new();
    let mut plans: Vec<Plan> = Vec::with_capacity(reports.len());
    for r in &reports {
        let mut p = plan(r, args.recording_changed);
        if p == Plan::Keep {
            if let Some(g) = upgraded_header(&corpus, case_of(r), &gate.costs)? {
                upgrades.push((corpus.trace_path(case_of(r)), g));
                p = Plan::Header;
            }
        }
        plans.push(p);
    }
    println!(
        "what bless {} do:\n",
        if args.accept { "will" } else { "would" }
    );
    print!("{}", plan_table(&reports, &plans, &corpus, &cases));
    let planned = |want: Plan| -> Vec<&CaseReport> {
        reports
            .iter()
            .zip(&plans)
            .filter(|(_, p)| **p == want)
            .map(|(r, _)| r)
            .collect()
    };
    let refused = planned(Plan::Refuse);
    let blessable = planned(Plan::Write);
    let mut wrapping = Vec::new();
    if !upgrades.is_empty() {
        if args.accept {
            for (file, header) in &upgrades {
                trace_file::rewrite_header(file, header)?;
                println!(
                    "rewrote the header of {} (every value unchanged; schema {TRACE_SCHEMA}, what it was made from)",
                    file.display()
                );
            }
        } else {
            println!(
                "\n{} passing golden headers would be rewritten to schema {TRACE_SCHEMA} with what they were made from (calibration entries, code version, cost table); every value unchanged",
                upgrades.len()
            );
        }
    }
    if blessable.is_empty() && upgrades.is_empty() {
        println!("\nnothing to bless");
    } else if !args.accept {
        println!(
            "\n{} golden traces would be written; review the drift above and rerun with --accept",
            blessable.len()
        );
    } else {
        // each recording decoded once for its blessable cases, streamed:
        // each trace spilled as it is replayed and written once its header
        // is known; nothing more after an error
        let blessed: Vec<&crate::corpus::Case> = blessable
            .iter()
            .map(|r| {
                cases
                    .iter()
                    .find(|c| c.id() == r.case)
                    .expect("report of a case")
            })
            .collect();
        let failed = std::sync::Mutex::new(None::<BadInput>);
        let wrapping_found = std::sync::Mutex::new(Vec::new());
        for group in blessed.chunk_by(|a, b| a.recording == b.recording) {
            // the cases replayed already (no golden yet) are not again
            let again: Vec<&crate::corpus::Case> = group
                .iter()
                .copied()
                .filter(|c| !replayed.contains_key(&c.id()))
                .collect();
            let mut runs = if again.is_empty() {
                Vec::new()
            } else {
                check::replay_writing(&corpus, &group[0].recording, &again, &gate)
                    .map_err(BadInput)?
            }
            .into_iter();
            let runs: Vec<Result<check::Written, String>> = group
                .iter()
                .map(|c| match replayed.remove(&c.id()) {
                    Some(w) => Ok(w),
                    None => runs.next().expect("a run of each case replayed again"),
                })
                .collect();
            for (case, run) in group.iter().zip(runs) {
                let mut failed = failed.lock().expect("one thread");
                if failed.is_some() {
                    break;
                }
                let result = (|| {
                    let run = run.map_err(BadInput)?;
                    let id = case.id();
                    if let Err(m) = corpus.wraps_allowed(&case.recording, &id, run.wraps) {
                        println!("refused {m}");
                        wrapping_found.lock().expect("one thread").push(m);
                        return Ok(());
                    }
                    let file = corpus.trace_path(case);
                    let header_only = same_values(&file, &run.header.trace_hash);
                    run.writer.finish(&file, &run.header)?;
                    if header_only {
                        ctx.note(format_args!(
                            "wrote {} (its header only: every value unchanged)",
                            file.display()
                        ));
                    } else {
                        ctx.wrote(&file);
                    }
                    Ok(())
                })();
                if let Err(e) = result {
                    *failed = Some(e);
                }
            }
        }
        if let Some(e) = failed.into_inner().expect("one thread") {
            return Err(e);
        }
        wrapping = wrapping_found.into_inner().expect("one thread");
        ctx.note("\nsummaries are insta snapshots: INSTA_UPDATE=always cargo test --test corpus, then review the diff of golden/snapshots/ (or `cargo insta test --review` with cargo-insta)");
    }
    if !refused.is_empty() {
        let names: Vec<&str> = refused.iter().map(|r| r.case.as_str()).collect();
        Err(BadInput(format!(
            "{} case{} cannot be blessed and nothing was written for {}: {} (REFUSE above says why)",
            refused.len(),
            if refused.len() == 1 { "" } else { "s" },
            if refused.len() == 1 { "it" } else { "them" },
            at_most(&names)
        )))
    } else if !wrapping.is_empty() {
        Err(BadInput(format!(
            "{} traces wrap and were not written: {}",
            wrapping.len(),
            wrapping.join("; ")
        )))
    } else {
        Ok(Outcome::Success)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_eight_refused_cases_are_named() {
        let names: Vec<String> = (0..11).map(|i| format!("c{i}")).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        assert_eq!(at_most(&refs[..2]), "c0, c1");
        assert_eq!(at_most(&refs[..8]), "c0, c1, c2, c3, c4, c5, c6, c7");
        assert_eq!(at_most(&refs), "c0, c1, c2, c3, c4, c5, c6, c7 and 3 more");
    }
}
