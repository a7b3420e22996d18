//! The supervisor: runs a target's cases in forked workers, starts a new
//! worker after a case that killed one (memory cap, time limit, abort),
//! minimises the killing input in forked children, and sums the figures.

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use crate::casefile::{CaseFile, Reason, Slot};
use crate::child::{max_rss_kib, run_in_child, Exit};
use crate::engine::{self, Job, Outcome};
use crate::seeds::Seeds;
use crate::{minimise, regressions, Args};

/// Candidates tried when minimising a crashing input (a fork each).
const MINIMISE_TRIES: usize = 2_000;
/// Exit code of a replay whose input panicked.
const PANICKED: i32 = 3;

/// A target's figures.
#[derive(Debug, Default)]
pub struct Summary {
    target: String,
    execs: u64,
    /// Cases the target accepted.
    accepted: u64,
    seconds: f64,
    peak_bytes: u64,
    slowest_ns: u64,
    panics: u64,
    /// Deaths by kind: how many, and the first one's case and message.
    deaths: BTreeMap<String, (u64, String)>,
    max_rss_kib: u64,
}

impl Summary {
    pub fn crashes(&self) -> u64 {
        self.panics + self.deaths.values().map(|d| d.0).sum::<u64>()
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let rate = self.execs as f64 / self.seconds.max(1e-9);
        write!(
            f,
            "{:<12} {:>9} execs in {:>7.1} s = {:>7.0} exec/s ({:.1} % accepted); peak {:.1} MiB per case (max RSS {:.1} MiB); slowest case {:.1} ms; crashes {} (panics {}, deaths {}{})",
            self.target,
            self.execs,
            self.seconds,
            rate,
            100.0 * self.accepted as f64 / self.execs.max(1) as f64,
            self.peak_bytes as f64 / (1 << 20) as f64,
            self.max_rss_kib as f64 / 1024.0,
            self.slowest_ns as f64 * 1e-6,
            self.crashes(),
            self.panics,
            self.crashes() - self.panics,
            self.deaths
                .values()
                .map(|(n, first)| format!(": {n} × {first}"))
                .collect::<String>(),
        )
    }
}

fn case_file(args: &Args, target: &str, what: &str) -> std::io::Result<CaseFile> {
    let path: PathBuf = args.workdir.join(format!("{target}.{what}"));
    CaseFile::open(&path)
}

/// Why a worker died, from its exit and its case file: the kind (what
/// tells one bug from another; for the memory cap, the allocation site's
/// stack hash, or its frames when classified), then `: ` and details.
fn death(exit: Exit, f: &CaseFile) -> String {
    match (f.reason(), exit) {
        (Reason::MemoryCap, _) => format!(
            "memory cap ({}): a request of {} bytes would pass {} MiB",
            if f.get(Slot::Classify) != 0 {
                f.signature()
            } else {
                format!("stack {:016x}", f.get(Slot::StackHash))
            },
            f.get(Slot::Refused),
            crate::alloc::CAP_BYTES >> 20
        ),
        (Reason::Timeout, _) => "time limit".to_string(),
        (Reason::None, Exit::Signal(s)) => format!("killed by signal {s}"),
        (Reason::None, Exit::Code(101)) => {
            "the fuzzer itself panicked outside the target (a mutator bug)".to_string()
        }
        (Reason::None, Exit::Code(c)) => format!("exit code {c}"),
    }
}

/// Runs one input in a forked child: `None` if it was accepted or
/// rejected, else how it crashed (`panic at …` or the death).
fn replay_forked(
    target: &str,
    input: &[u8],
    f: CaseFile,
    timeout: Duration,
    classify: bool,
) -> Option<String> {
    let exit = run_in_child(|| {
        engine::enter(f, timeout, classify);
        match engine::run_case(target, 0, input) {
            Outcome::Panicked(what) => {
                f.set_signature(&what);
                PANICKED
            }
            _ => 0,
        }
    });
    match exit {
        Exit::Code(0) => None,
        Exit::Code(PANICKED) => Some(f.signature()),
        other => Some(death(other, &f)),
    }
}

/// The part of a crash message that tells one bug from another.
fn kind(why: &str) -> &str {
    why.split(": ").next().unwrap_or_default()
}

/// Minimises a crashing input in forked replays (a candidate crashes the
/// same way when its message has the same [`kind`]) and records it.
fn minimise_and_record(
    args: &Args,
    target: &str,
    input: &[u8],
    why: &str,
    f: CaseFile,
    timeout: Duration,
) {
    let k = kind(why);
    let mut fails =
        |c: &[u8]| replay_forked(target, c, f, timeout, true).is_some_and(|w| kind(&w) == k);
    let min = minimise::minimise(target, input, &mut fails, MINIMISE_TRIES);
    regressions::record(target, &min, why, !args.no_write);
}

/// Fuzzes `target` for the run's execs or seconds.
pub fn fuzz(args: &Args, target: &str, timeout: Duration) -> std::io::Result<Summary> {
    let execs = args.execs.unwrap_or(if args.seconds.is_some() {
        u64::MAX
    } else {
        1_000_000
    });
    let seconds = args.seconds.unwrap_or(f64::INFINITY);
    let mut s = Summary {
        target: target.to_string(),
        ..Summary::default()
    };
    let seeds = Seeds::load(target, &crate::targets::repo_root())?;
    let (worker_file, replay_file) = (
        case_file(args, target, "case")?,
        case_file(args, target, "replay")?,
    );
    let seen = args.workdir.join(format!("{target}.panics"));
    let _ = std::fs::remove_file(&seen);
    let t0 = Instant::now();
    let mut start = 0u64;
    loop {
        let left_s = seconds - t0.elapsed().as_secs_f64();
        if s.execs >= execs || left_s <= 0.0 {
            break;
        }
        let job = Job {
            target,
            seed: args.seed,
            start,
            execs: execs - s.execs,
            seconds: left_s,
            seen: &seen,
        };
        let exit = run_in_child(|| {
            engine::enter(worker_file, timeout, true);
            engine::work(&job, &seeds)
        });
        let f = worker_file;
        s.execs += f.get(Slot::Execs);
        s.accepted += f.get(Slot::Accepted);
        s.peak_bytes = s.peak_bytes.max(f.get(Slot::PeakBytes));
        s.slowest_ns = s.slowest_ns.max(f.get(Slot::SlowestNs));
        s.panics += f.get(Slot::Panics);
        if exit == Exit::Code(0) {
            break;
        }
        let case = f.get(Slot::Case);
        let input = f.input();
        let hashed = if exit == Exit::Code(engine::NEW_PANIC) {
            f.signature()
        } else {
            death(exit, &f)
        };
        s.execs += 1;
        start = case + 1;
        let k = kind(&hashed).to_string();
        if exit == Exit::Code(engine::NEW_PANIC) {
            eprintln!("[{target}] case {case}: {hashed}");
            minimise_and_record(args, target, &input, &hashed, replay_file, timeout);
        } else if let Some(seen) = s.deaths.get_mut(&k) {
            seen.0 += 1;
        } else {
            // named: the same input again, with the frames resolved
            let why = replay_forked(target, &input, replay_file, timeout, true).unwrap_or(hashed);
            eprintln!("[{target}] case {case}: worker died: {why}");
            s.deaths
                .insert(k.clone(), (1, format!("first case {case}: {why}")));
            minimise_and_record(args, target, &input, &why, replay_file, timeout);
        }
    }
    s.seconds = t0.elapsed().as_secs_f64();
    s.max_rss_kib = max_rss_kib();
    Ok(s)
}

/// `--replay FILE...`: each input once, in its own forked child.
pub fn replay_files(args: &Args, target: &str, timeout: Duration) -> ExitCode {
    let f = match case_file(args, target, "replay") {
        Ok(f) => f,
        Err(e) => {
            eprintln!("drivebench-fuzz: cannot map the case file: {e}");
            return ExitCode::from(2);
        }
    };
    let mut bad = 0;
    for file in &args.replay {
        let input = match std::fs::read(file) {
            Ok(b) => b,
            Err(e) => {
                eprintln!("drivebench-fuzz: {}: {e}", file.display());
                return ExitCode::from(2);
            }
        };
        match replay_forked(target, &input, f, timeout, true) {
            None => println!("{}: ok (no crash)", file.display()),
            Some(why) => {
                bad += 1;
                println!("{}: CRASH: {why}", file.display());
            }
        }
    }
    if bad > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
