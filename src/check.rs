//! The drift gate: replays corpus cases and compares each with its golden
//! trace, in parallel across cases (never inside one), with results in case
//! order whatever the thread count.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use serde::Serialize;

use crate::corpus::{Case, Corpus};
use crate::cpu::{Budget, CostTable};
use crate::golden::compare::{compare, Drift, Tolerances};
use crate::golden::trace_file;
use crate::session::{self, Session};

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
    /// Bit-exact (or within tolerance) and within budget.
    Pass { frames: u64, trace_hash: String },
    /// Outside tolerance, or over budget.
    Fail {
        drift: Option<Drift>,
        budget: Option<BudgetVerdict>,
    },
    /// The case could not be checked (bad input, missing or corrupt golden).
    Error { message: String },
}

/// One case's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseReport {
    pub case: String,
    pub recording: String,
    pub pipeline: String,
    #[serde(flatten)]
    pub verdict: Verdict,
}

/// What the gate checks besides bit-exactness.
#[derive(Debug, Clone)]
pub struct Gate {
    pub tolerances: Tolerances,
    pub costs: CostTable,
    pub budget: Budget,
    /// Also fail a case whose mean frame exceeds the budget.
    pub budget_gate: bool,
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

/// Replays one case (no comparison).
pub fn replay_case(corpus: &Corpus, case: &Case, gate: &Gate) -> Result<Session, String> {
    session::run(
        &corpus.recording_path(&case.recording),
        case.pipeline,
        &corpus.calibration_path(case.pipeline),
        &gate.costs,
        gate.budget,
    )
    .map_err(|e| crate::report::error_chain(&e))
}

fn budget_verdict(s: &Session, gate: &Gate) -> BudgetVerdict {
    let f = s.fixed.cpu.ledger().frames();
    let mean = f.total_cycles as f64 / f.frames.max(1) as f64;
    BudgetVerdict {
        mean_cycles: mean,
        max_cycles: f.worst.map_or(0, |w| w.cycles),
        worst_frame: f.worst.map_or(0, |w| w.index),
        budget_cycles: gate.budget.cycles_per_frame,
        over: mean > gate.budget.cycles_per_frame as f64,
    }
}

/// Checks one case against its golden trace.
pub fn check_case(corpus: &Corpus, case: &Case, gate: &Gate) -> CaseReport {
    let verdict = match replay_case(corpus, case, gate) {
        Err(message) => Verdict::Error { message },
        Ok(s) => judge(&corpus.trace_path(case), &s, gate),
    };
    CaseReport {
        case: case.id(),
        recording: case.recording.clone(),
        pipeline: case.pipeline.name().to_string(),
        verdict,
    }
}

fn judge(golden_file: &Path, s: &Session, gate: &Gate) -> Verdict {
    if !golden_file.exists() {
        return Verdict::Error {
            message: format!(
                "{}: no golden trace yet: review the replay and run `drivebench bless {} --accept`",
                golden_file.display(),
                s.header.recording
            ),
        };
    }
    let golden = match trace_file::read(golden_file) {
        Ok(g) => g,
        Err(e) => {
            return Verdict::Error {
                message: e.to_string(),
            }
        }
    };
    let drift = compare(
        &golden,
        &s.header,
        &s.fixed.trace.values,
        &gate.tolerances,
        1e-3,
    );
    let budget = gate.budget_gate.then(|| budget_verdict(s, gate));
    let over = budget.as_ref().is_some_and(|b| b.over);
    if drift.is_clean() && !over {
        Verdict::Pass {
            frames: s.header.frames,
            trace_hash: s.header.trace_hash.clone(),
        }
    } else {
        Verdict::Fail {
            drift: (!drift.is_clean()).then_some(drift),
            budget,
        }
    }
}

/// Checks cases on `jobs` threads.
pub fn check(corpus: &Corpus, cases: &[Case], gate: &Gate, jobs: usize) -> Vec<CaseReport> {
    parallel_map(cases, jobs, |case| check_case(corpus, case, gate))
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
