//! Bless: golden traces regenerated after review. [`Blessing::plan`] says
//! what would change, case by case ([`Plan`]): a passing golden is kept, or
//! its header rewritten when it predates schema 3 or records another
//! calibration, code version or cost table than the corpus has now; a
//! drifting, missing, corrupt or stale golden is written; a case that
//! cannot be replayed, or whose recording changed since bless (unless
//! asked), is refused. [`Blessing::write`] then writes, each recording
//! decoded once for its cases and each trace streamed to its file
//! atomically.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::check::{self, CaseReport, Gate, Verdict, Written};
use crate::corpus::{Case, Corpus};
use crate::design::calibration::Calibration;
use crate::golden::provenance::MadeFrom;
use crate::golden::trace_file::{self, GoldenHead, HashKind, TraceHeader, TRACE_SCHEMA};
use crate::session;
use crate::util::error_text::error_chain;

/// Refused cases named in full; the rest are counted.
const REFUSED_LISTED: usize = 8;

/// What bless would do with one case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Plan {
    /// Passes: nothing to do.
    Keep,
    /// Passes, but its header predates what it was made from (schema 3)
    /// or records another calibration, code version or cost table: the
    /// header is rewritten, every value kept.
    Header,
    /// Write its golden (drift, or a missing, corrupt or stale golden).
    Write,
    /// Cannot be blessed: the recording cannot be replayed, or changed
    /// since bless without `--recording-changed`.
    Refuse,
}

pub fn plan(r: &CaseReport, recording_changed: bool) -> Plan {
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
    case: &Case,
    costs: &crate::cpu::CostTable,
) -> Result<Option<TraceHeader>, String> {
    let file = corpus.trace_path(case);
    let cal_file = corpus.calibration_path(case.pipeline);
    let cal = Calibration::load(&cal_file).map_err(|e| error_chain(&e))?;
    let made_from = Some(MadeFrom::of(&cal, &cal_file, costs));
    // the header alone (the file's checksum verified, its values not held)
    // tells whether there is anything to upgrade
    if let Some(g) = GoldenHead::open(&file) {
        if g.header().schema == TRACE_SCHEMA && g.header().made_from == made_from {
            return Ok(None);
        }
    }
    let (mut header, trace_hash) = match trace_file::rehash(&file) {
        Some(h) => h,
        None => {
            let golden = trace_file::read(&file).map_err(|e| error_chain(&e))?;
            let hash = trace_file::trace_hash(&golden.values);
            (golden.header, hash)
        }
    };
    if header.schema == TRACE_SCHEMA && header.made_from == made_from {
        return Ok(None);
    }
    // it passed, so its recording is the one it was made from: its hash is
    // restated in the kind of the schema written
    let now = HashKind::of_recording_hash(TRACE_SCHEMA);
    if !header.recording_hash.is_empty() && HashKind::of_recording_hash(header.schema) != now {
        let recording = corpus
            .recording_path(&case.recording)
            .map_err(|e| error_chain(&e))?;
        header.recording_hash = session::recording_hash_of_file(&recording)
            .map_err(|e| format!("{}: {e}", recording.display()))?;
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
fn same_values(file: &Path, trace_hash: &str) -> bool {
    let now = HashKind::of_schema(TRACE_SCHEMA);
    match GoldenHead::open(file) {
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
    cases: &[Case],
    gate: &Gate,
    jobs: usize,
) -> (Vec<CaseReport>, HashMap<String, Written>) {
    let missing: Vec<&Case> = cases
        .iter()
        .filter(|c| !corpus.trace_path(c).exists())
        .collect();
    let mut replayed = HashMap::new();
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
    let rest: Vec<Case> = cases
        .iter()
        .filter(|c| !replayed.contains_key(&c.id()))
        .cloned()
        .collect();
    // every golden's values verified against its header's hash: bless
    // rewrites what it finds, so it trusts no header
    let verifying = Gate {
        verify_golden: true,
        ..gate.clone()
    };
    let mut checked = check::check(corpus, &rest, &verifying, jobs).into_iter();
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
pub fn at_most(names: &[&str]) -> String {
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

/// What bless will do, case by case (the drift behind each write is the
/// report's: [`Blessing::drifting`]). A missing or stale golden is what
/// bless is for, so it is shown as a write, not as the ERROR that `check`
/// prints with its hint to bless.
pub fn plan_table(
    reports: &[CaseReport],
    plans: &[Plan],
    corpus: &Corpus,
    cases: &[Case],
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
    out
}

/// What bless would do with the cases selected, before anything is
/// written: each case's report and plan, the passing goldens whose header
/// is rewritten, and the runs of cases without a golden yet (replayed
/// already, not again).
pub struct Blessing {
    pub cases: Vec<Case>,
    pub reports: Vec<CaseReport>,
    pub plans: Vec<Plan>,
    /// Passing goldens with their header brought up to date, by file.
    pub upgrades: Vec<(PathBuf, TraceHeader)>,
    replayed: HashMap<String, Written>,
}

/// A file [`Blessing::write`] wrote, or a trace it refused.
#[derive(Debug)]
pub enum Blessed<'a> {
    /// A golden trace written; `header_only` when its values were the
    /// golden's already.
    Wrote { file: &'a Path, header_only: bool },
    /// A trace that wraps where its recording does not allow it: not written.
    Refused(&'a str),
}

impl Blessing {
    /// Checks `cases` (replaying those without a golden for the golden to
    /// write) and plans each; `recording_changed` lets cases whose
    /// recording changed since bless be written.
    pub fn plan(
        corpus: &Corpus,
        cases: Vec<Case>,
        gate: &Gate,
        jobs: usize,
        recording_changed: bool,
    ) -> Result<Blessing, String> {
        let (reports, replayed) = check_or_replay(corpus, &cases, gate, jobs);
        let case_of = |r: &CaseReport| {
            cases
                .iter()
                .find(|c| c.id() == r.case)
                .expect("report of a case")
        };
        let mut upgrades = Vec::new();
        let mut plans: Vec<Plan> = Vec::with_capacity(reports.len());
        for r in &reports {
            let mut p = plan(r, recording_changed);
            if p == Plan::Keep {
                if let Some(g) = upgraded_header(corpus, case_of(r), &gate.costs)? {
                    upgrades.push((corpus.trace_path(case_of(r)), g));
                    p = Plan::Header;
                }
            }
            plans.push(p);
        }
        Ok(Blessing {
            cases,
            reports,
            plans,
            upgrades,
            replayed,
        })
    }

    /// What bless will do, case by case.
    pub fn table(&self, corpus: &Corpus) -> String {
        plan_table(&self.reports, &self.plans, corpus, &self.cases)
    }

    /// The reports of the cases that drift from their golden.
    pub fn drifting(&self) -> Vec<CaseReport> {
        self.reports
            .iter()
            .filter(|r| matches!(r.verdict, Verdict::Fail { .. }))
            .cloned()
            .collect()
    }

    /// The reports of the cases planned `want`.
    pub fn planned(&self, want: Plan) -> Vec<&CaseReport> {
        self.reports
            .iter()
            .zip(&self.plans)
            .filter(|(_, p)| **p == want)
            .map(|(r, _)| r)
            .collect()
    }

    /// Rewrites the headers of [`Blessing::upgrades`], every value kept;
    /// `wrote` is told each file.
    pub fn rewrite_headers(&self, mut wrote: impl FnMut(&Path)) -> Result<(), String> {
        for (file, header) in &self.upgrades {
            trace_file::rewrite_header(file, header).map_err(|e| error_chain(&e))?;
            wrote(file);
        }
        Ok(())
    }

    /// Writes the golden of every case planned [`Plan::Write`], each
    /// recording decoded once for its cases, streamed: each trace spilled
    /// as it is replayed and written once its header is known; nothing
    /// more after an error. `on` is told each file written and each trace
    /// refused; the refusals (traces that wrap where the manifest does not
    /// allow it) are returned.
    pub fn write(
        mut self,
        corpus: &Corpus,
        gate: &Gate,
        mut on: impl FnMut(Blessed),
    ) -> Result<Vec<String>, String> {
        let blessed: Vec<&Case> = self
            .planned(Plan::Write)
            .into_iter()
            .map(|r| {
                self.cases
                    .iter()
                    .find(|c| c.id() == r.case)
                    .expect("report of a case")
            })
            .collect();
        let mut failed = None::<String>;
        let mut wrapping = Vec::new();
        for group in blessed.chunk_by(|a, b| a.recording == b.recording) {
            // the cases replayed already (no golden yet) are not again
            let again: Vec<&Case> = group
                .iter()
                .copied()
                .filter(|c| !self.replayed.contains_key(&c.id()))
                .collect();
            let mut runs = if again.is_empty() {
                Vec::new()
            } else {
                check::replay_writing(corpus, &group[0].recording, &again, gate)?
            }
            .into_iter();
            let runs: Vec<Result<Written, String>> = group
                .iter()
                .map(|c| match self.replayed.remove(&c.id()) {
                    Some(w) => Ok(w),
                    None => runs.next().expect("a run of each case replayed again"),
                })
                .collect();
            for (case, run) in group.iter().zip(runs) {
                if failed.is_some() {
                    break;
                }
                let result = (|| {
                    let run = run?;
                    let id = case.id();
                    if let Err(m) = corpus.wraps_allowed(&case.recording, &id, run.wraps) {
                        on(Blessed::Refused(&m));
                        wrapping.push(m);
                        return Ok(());
                    }
                    let file = corpus.trace_path(case);
                    let header_only = same_values(&file, &run.header.trace_hash);
                    run.writer
                        .finish(&file, &run.header)
                        .map_err(|e| error_chain(&e))?;
                    on(Blessed::Wrote {
                        file: &file,
                        header_only,
                    });
                    Ok(())
                })();
                if let Err(e) = result {
                    failed = Some(e);
                }
            }
        }
        match failed {
            Some(e) => Err(e),
            None => Ok(wrapping),
        }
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
