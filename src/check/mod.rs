//! The drift gate: replays corpus cases and compares each with its golden
//! trace, in parallel across cases (never inside one), with results in case
//! order whatever the thread count.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use serde::Serialize;

use crate::corpus::{synthesised, Case, Corpus};
use crate::cpu::{Budget, CostTable, Cpu};
use crate::design::calibration::Calibration;
use crate::golden::compare::{compare, compare_same_values, Drift, Tolerances};
use crate::golden::header_check::{self, Class};
use crate::golden::provenance::Cause;
use crate::golden::trace_file::{self, HashKind, TraceHeader};
use crate::session::{self, GateRun};
use crate::summary::Summary;
use crate::util::config::ConfigError;

pub mod bless;
mod streamed;
pub use streamed::{replay_writing, Written};

/// The frame budget verdict of a case, when the budget gate is on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BudgetVerdict {
    pub mean_cycles: f64,
    pub max_cycles: u32,
    pub worst_frame: u64,
    pub budget_cycles: u32,
    pub over: bool,
}

/// How one case ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum Verdict {
    /// Bit-exact (or within tolerance) and within budget; with the budget
    /// gate on, its cycle figures too.
    Pass {
        frames: u64,
        trace_hash: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        budget: Option<BudgetVerdict>,
    },
    /// Outside tolerance, or over budget.
    Fail {
        drift: Option<Drift>,
        budget: Option<BudgetVerdict>,
    },
    /// The case could not be checked: bad input (`golden: false`), or a
    /// golden trace that is missing, corrupt or stale (`golden: true`: what
    /// `bless` is for). `recording_changed`: the input problem is that the
    /// recording is not the one the golden was made from.
    Error {
        message: String,
        golden: bool,
        #[serde(skip_serializing_if = "std::ops::Not::not")]
        recording_changed: bool,
    },
}

impl Verdict {
    /// A golden trace that is missing, corrupt or stale.
    fn golden_error(message: String) -> Verdict {
        Verdict::Error {
            message,
            golden: true,
            recording_changed: false,
        }
    }
}

/// One case's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseReport {
    pub case: String,
    pub recording: String,
    pub pipeline: String,
    #[serde(flatten)]
    pub verdict: Verdict,
    /// What changed since bless, for a failing case or a changed recording
    /// (`header_check::attribute`); empty for a pass or another error.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub causes: Vec<Cause>,
    /// Wall seconds of the case's replay and comparison (the cases of one
    /// recording share its reading, split evenly). Only JUnit shows it: the
    /// other reports stay byte-identical run to run.
    #[serde(skip)]
    pub seconds: f64,
}

/// What the gate checks besides bit-exactness.
#[derive(Debug, Clone)]
pub struct Gate {
    pub tolerances: Tolerances,
    pub costs: CostTable,
    pub budget: Budget,
    /// Also fail a case whose mean frame exceeds the budget.
    pub budget_gate: bool,
    /// Decompress every golden and verify its values against its header's
    /// trace hash, rather than judge a case by the hash alone when the
    /// replay's is the header's (`check --verify-golden`; `bless` always
    /// does).
    pub verify_golden: bool,
}

impl Gate {
    /// The gate's settings for a corpus, the same for `check`, `bless` and
    /// the corpus test: its `golden/tolerances.toml` (bit-exact when it has
    /// none), the shipped cycle costs and the thesis' frame budget (§5.3).
    pub fn for_corpus(corpus: &Corpus, budget_gate: bool) -> Result<Gate, ConfigError> {
        let file = corpus.tolerances_path();
        let tolerances = if file.exists() {
            Tolerances::load(&file)?
        } else {
            Tolerances::default()
        };
        Ok(Gate {
            tolerances,
            costs: CostTable::shipped(),
            budget: Budget::THESIS,
            budget_gate,
            verify_golden: false,
        })
    }
}

/// Runs `f` over `items` on `jobs` threads; results in item order.
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let jobs = jobs.clamp(1, items.len().max(1));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let r = f(item);
                results.lock().expect("no thread panics holding the lock")[i] = Some(r);
            });
        }
    });
    results
        .into_inner()
        .expect("no thread panicked")
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect()
}

/// The calibrations of a set of cases, each file parsed once (a corpus has
/// one per model, its cases hundreds).
struct Calibrations(Vec<(PathBuf, Result<Calibration, String>)>);

impl Calibrations {
    fn load<'a>(corpus: &Corpus, cases: impl IntoIterator<Item = &'a Case>) -> Calibrations {
        let mut all: Vec<(PathBuf, Result<Calibration, String>)> = Vec::new();
        for case in cases {
            let file = corpus.calibration_path(case.pipeline);
            if !all.iter().any(|(f, _)| *f == file) {
                let cal =
                    Calibration::load(&file).map_err(|e| crate::util::error_text::error_chain(&e));
                all.push((file, cal));
            }
        }
        Calibrations(all)
    }

    fn get(&self, file: &Path) -> Result<&Calibration, String> {
        let (_, cal) = self
            .0
            .iter()
            .find(|(f, _)| f == file)
            .expect("loaded for every case");
        cal.as_ref().map_err(Clone::clone)
    }
}

/// Replays the cases of one recording on `jobs` threads, reading it once,
/// and hands each run to `f` as soon as it is made (so no more runs are held
/// than threads run); results in the order of `cases`. The drive is read
/// with the calibration of the first case whose calibration loads (they
/// differ only in the truth's unit conversions, which the gate does not
/// use); a case whose calibration does not load gets that error.
pub fn replay_each<R: Send>(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
    jobs: usize,
    f: impl Fn(&Case, Result<GateRun, String>) -> R + Sync,
) -> Vec<R> {
    let cals = Calibrations::load(corpus, cases.iter().copied());
    replay_group(
        corpus,
        recording,
        cases,
        gate,
        &cals,
        jobs,
        false,
        |case, run| f(case, run.map(|(run, _)| run)),
    )
}

/// [`replay_each`] over calibrations already loaded; with `summaries`, each
/// run is the full replay (the twin too) and comes with its summary.
#[allow(clippy::too_many_arguments)]
fn replay_group<R: Send>(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
    cals: &Calibrations,
    jobs: usize,
    summaries: bool,
    f: impl Fn(&Case, Result<(GateRun, Option<Summary>), String>) -> R + Sync,
) -> Vec<R> {
    let text = |e: &dyn std::error::Error| crate::util::error_text::error_chain(e);
    let file = corpus.recording_path(recording).map_err(|e| text(&e));
    let cal_of = |case: &Case| {
        let cal_file = corpus.calibration_path(case.pipeline);
        cals.get(&cal_file).map(|cal| (cal_file, cal))
    };
    let first = cases
        .iter()
        .find_map(|c| cal_of(c).ok())
        .map(|(_, cal)| cal);
    let drive = first.map(|cal| {
        let file = file.as_ref().map_err(Clone::clone)?;
        session::load_drive(file, cal).map_err(|e| text(&e))
    });
    parallel_map(cases, jobs, |case| {
        let run = cal_of(case).and_then(|(cal_file, cal)| {
            let d = drive
                .as_ref()
                .expect("read when a calibration loads")
                .as_ref()
                .map_err(Clone::clone)?;
            // with summaries, the summary reads the truth, which the
            // calibration's unit conversions scale: a case whose conversions
            // differ from the shared reading's reads the recording again
            let own;
            let file = file.as_ref().expect("a drive was read from it");
            let d = if !summaries
                || first.map(session::conversions) == Some(session::conversions(cal))
            {
                d
            } else {
                own = session::load_drive(file, cal).map_err(|e| text(&e))?;
                &own
            };
            let of = session::ReplayOf {
                drive: d,
                recording: file,
                pipeline: case.pipeline,
                cal,
                calibration: &cal_file,
                costs: &gate.costs,
                budget: gate.budget,
            };
            let replayed = if summaries {
                of.full().map(|r| {
                    let run = GateRun {
                        fixed: r.fixed,
                        header: r.header,
                    };
                    (run, Some(r.summary))
                })
            } else {
                of.gate().map(|run| (run, None))
            };
            replayed.map_err(|e| text(&e))
        });
        f(case, run)
    })
}

fn budget_verdict(cpu: &Cpu, gate: &Gate) -> BudgetVerdict {
    let f = cpu.ledger().frames();
    let mean = f.total_cycles as f64 / f.frames.max(1) as f64;
    BudgetVerdict {
        mean_cycles: mean,
        max_cycles: f.worst.map_or(0, |w| w.cycles),
        worst_frame: f.worst.map_or(0, |w| w.index),
        budget_cycles: gate.budget.cycles_per_frame,
        over: mean > gate.budget.cycles_per_frame as f64,
    }
}

/// A golden trace as `judge` read it.
enum Golden {
    /// Its values are the replay's (only the header was kept).
    Same(trace_file::TraceHeader),
    Read(trace_file::StoredTrace),
}

/// Judges a replay against its golden trace: the header field by field
/// (`header_check`), then every state of every tick (`compare`).
/// `recording_file` is the recording replayed. With the verdict, what
/// changed since bless when the case failed or its recording changed.
fn judge(
    golden_file: &Path,
    recording_file: &Path,
    run: &GateRun,
    gate: &Gate,
) -> (Verdict, Vec<Cause>) {
    let recording = &run.header.recording;
    if !golden_file.exists() {
        return (Verdict::golden_error(format!(
            "{}: no golden trace yet: review the replay and run `drivebench bless {recording} --accept`",
            golden_file.display(),
        )), Vec::new());
    }
    let values = &run.fixed.trace.values;
    // the usual case, a golden the replay reproduces: its columns stream
    // past the replay's values and are never held; anything else is read
    // whole, to compare or to report
    let same = match trace_file::read_if_same(
        golden_file,
        values,
        run.header.fields.len(),
        &run.header.trace_hash,
    ) {
        Ok(h) => h.filter(|h| h.fields == run.header.fields && h.frames == run.header.frames),
        Err(e) => return (Verdict::golden_error(e.to_string()), Vec::new()),
    };
    let golden = match same {
        Some(header) => Golden::Same(header),
        None => {
            let known = trace_file::Known {
                values,
                trace_hash: &run.header.trace_hash,
            };
            match trace_file::read_expecting(golden_file, Some(known)) {
                Ok(g) => Golden::Read(g),
                Err(e) => return (Verdict::golden_error(e.to_string()), Vec::new()),
            }
        }
    };
    let golden_header = match &golden {
        Golden::Same(h) => h,
        Golden::Read(g) => &g.header,
    };
    let drift = || match &golden {
        Golden::Same(h) => {
            compare_same_values(h, &run.header, values, &gate.tolerances, FRAME_PERIOD_S)
        }
        Golden::Read(g) => compare(g, &run.header, values, &gate.tolerances, FRAME_PERIOD_S),
    };
    // the recording hash of the golden's kind (an older schema's is FNV)
    let hash_of = |kind| {
        let hashes = session::recording_hashes_of_file(recording_file, &[kind]).ok()?;
        hashes.into_iter().next()
    };
    let judged = Judged {
        golden_file,
        recording_file,
        golden: golden_header,
        run: &run.header,
        cpu: &run.fixed.cpu,
    };
    judged.verdict(gate, hash_of, drift)
}

/// The replay's frame period, s: a drift's frames as times.
const FRAME_PERIOD_S: f64 = 1e-3;

/// A replay and its golden once the golden is read (whole, or streamed
/// past the replay): what [`Judged::verdict`] decides from.
struct Judged<'a> {
    golden_file: &'a Path,
    /// The recording replayed.
    recording_file: &'a Path,
    /// The golden's header.
    golden: &'a TraceHeader,
    /// The replay's header.
    run: &'a TraceHeader,
    /// The CPU that ran the replay (its ledger: the budget).
    cpu: &'a Cpu,
}

impl Judged<'_> {
    /// The verdict and what changed since bless when the case failed or
    /// its recording changed: the header field by field (`header_check`;
    /// the recording hash of the golden's kind from `hash_of` when the
    /// golden records another), then the values' drift (`drift`: asked only
    /// when the headers leave it to decide) and the budget.
    fn verdict(
        &self,
        gate: &Gate,
        hash_of: impl FnOnce(HashKind) -> Option<String>,
        drift: impl FnOnce() -> Drift,
    ) -> (Verdict, Vec<Cause>) {
        let (golden_file, recording_file) = (self.golden_file, self.recording_file);
        let (golden_header, recording) = (self.golden, &self.run.recording);
        let compared = session::comparable_header(golden_header, self.run, hash_of);
        let mismatches = header_check::mismatches(golden_header, &compared);
        let synthesised = synthesised::is_cached(recording_file);
        let messages = |class: Class| -> Vec<String> {
            mismatches
                .iter()
                .filter(|m| m.class == class)
                .map(|m| m.message(golden_file, recording_file, recording, synthesised))
                .collect()
        };
        // a changed recording explains every other difference: say only that
        let input = messages(Class::Input);
        if !input.is_empty() {
            let verdict = Verdict::Error {
                message: input.join(ERROR_SEPARATOR),
                golden: false,
                recording_changed: true,
            };
            return (verdict, header_check::attribute(golden_header, &compared));
        }
        let stale = messages(Class::Golden);
        if !stale.is_empty() {
            return (
                Verdict::golden_error(stale.join(ERROR_SEPARATOR)),
                Vec::new(),
            );
        }
        let mut drift = drift();
        drift.header = messages(Class::Drift);
        let budget = gate.budget_gate.then(|| budget_verdict(self.cpu, gate));
        let over = budget.as_ref().is_some_and(|b| b.over);
        if drift.is_clean() && !over {
            let verdict = Verdict::Pass {
                frames: self.run.frames,
                trace_hash: self.run.trace_hash.clone(),
                budget,
            };
            (verdict, Vec::new())
        } else {
            let mut causes = header_check::attribute(golden_header, &compared);
            if drift.is_clean() {
                // over budget only: a cause is what changed since bless, if
                // anything did; an unknown one explains nothing here
                causes.retain(|c| {
                    !matches!(c, Cause::Unknown | Cause::BlessedBeforeAttribution { .. })
                });
            }
            let verdict = Verdict::Fail {
                drift: (!drift.is_clean()).then_some(drift),
                budget,
            };
            (verdict, causes)
        }
    }
}

/// Between the messages of one case's error, so each starts a line.
const ERROR_SEPARATOR: &str = "\n       ";

/// The cases grouped by recording, each recording once, in first-seen order.
fn by_recording(cases: &[Case]) -> Vec<(String, Vec<usize>)> {
    let mut groups: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        match groups.iter_mut().find(|g| g.0 == c.recording) {
            Some(g) => g.1.push(i),
            None => groups.push((c.recording.clone(), vec![i])),
        }
    }
    groups
}

/// Checks cases on `jobs` threads (recordings in parallel, each read once);
/// reports in case order whatever `jobs` is.
pub fn check(corpus: &Corpus, cases: &[Case], gate: &Gate, jobs: usize) -> Vec<CaseReport> {
    check_cases(corpus, cases, gate, jobs, false)
        .into_iter()
        .map(|c| c.report)
        .collect()
}

/// One case [`check_with_summaries`] judged, with the summary of the very
/// replay it judged.
#[derive(Debug, Clone)]
pub struct Checked {
    pub report: CaseReport,
    /// `None` when the case could not be replayed (its report says why).
    pub summary: Option<Summary>,
}

/// [`check`], each case replayed in full (its twin too) so that its summary
/// comes from the same replay the gate judged: the corpus test compares
/// both, and replays nothing twice. Slower than `check` by the twin and the
/// summary, which the gate itself does not need.
pub fn check_with_summaries(
    corpus: &Corpus,
    cases: &[Case],
    gate: &Gate,
    jobs: usize,
) -> Vec<Checked> {
    check_cases(corpus, cases, gate, jobs, true)
}

fn check_cases(
    corpus: &Corpus,
    cases: &[Case],
    gate: &Gate,
    jobs: usize,
    summaries: bool,
) -> Vec<Checked> {
    let groups = by_recording(cases);
    let cals = Calibrations::load(corpus, cases);
    // fewer recordings than threads (one long log): its cases share them
    let inner = (jobs / groups.len().max(1)).max(1);
    let done = parallel_map(&groups, jobs, |(recording, idx)| {
        let group: Vec<&Case> = idx.iter().map(|&i| &cases[i]).collect();
        // a case's time: its recording's read and replays, split evenly
        // among its cases (they share the decoding and the threads)
        let start = Instant::now();
        // the gate alone: every case is judged streaming, in memory
        // independent of the recording's length, but for what the stream
        // cannot tell (a replay that fails, a golden that turns out
        // corrupt), judged on the whole traces for their reports
        let streamed = if summaries {
            vec![None; group.len()]
        } else {
            streamed::judged(corpus, recording, &group, gate, &cals)
        };
        let rest: Vec<&Case> = group
            .iter()
            .zip(&streamed)
            .filter(|(_, p)| p.is_none())
            .map(|(&c, _)| c)
            .collect();
        let judged = replay_group(
            corpus,
            recording,
            &rest,
            gate,
            &cals,
            inner,
            summaries,
            |case, run| match run {
                Err(message) => (
                    Verdict::Error {
                        message,
                        golden: false,
                        recording_changed: false,
                    },
                    Vec::new(),
                    None,
                ),
                Ok((run, summary)) => {
                    let (verdict, causes) = judge(
                        &corpus.trace_path(case),
                        // (resolved for the run just made; the stored path
                        // only names it should its scenario vanish since)
                        &corpus
                            .recording_path(&case.recording)
                            .unwrap_or_else(|_| corpus.stored_recording_path(&case.recording)),
                        &run,
                        gate,
                    );
                    (verdict, causes, summary)
                }
            },
        );
        let mut judged = judged.into_iter();
        let verdicts: Vec<_> = streamed
            .into_iter()
            .map(|p| match p {
                Some((verdict, causes)) => (verdict, causes, None),
                None => judged.next().expect("judged in case order"),
            })
            .collect();
        let seconds = start.elapsed().as_secs_f64() / group.len().max(1) as f64;
        idx.iter()
            .zip(group)
            .zip(verdicts)
            .map(|((&i, case), (verdict, causes, summary))| {
                let report = CaseReport {
                    case: case.id(),
                    recording: case.recording.clone(),
                    pipeline: case.pipeline.name().to_string(),
                    verdict,
                    causes,
                    seconds,
                };
                (i, Checked { report, summary })
            })
            .collect::<Vec<_>>()
    });
    let mut all: Vec<(usize, Checked)> = done.into_iter().flatten().collect();
    all.sort_by_key(|(i, _)| *i);
    all.into_iter().map(|(_, r)| r).collect()
}

/// The gate's exit: 0 all pass, 1 a case failed, 2 a case could not be
/// checked.
pub fn exit_code(reports: &[CaseReport]) -> u8 {
    if reports
        .iter()
        .any(|r| matches!(r.verdict, Verdict::Error { .. }))
    {
        2
    } else if reports
        .iter()
        .any(|r| matches!(r.verdict, Verdict::Fail { .. }))
    {
        1
    } else {
        0
    }
}
