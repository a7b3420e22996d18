//! The supervisor: runs a target's cases in worker processes, restarts a
//! worker killed by a case (memory cap, time limit, abort) after that case,
//! minimises the killing input in fresh processes, and sums the figures.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, ExitStatus};
use std::time::{Duration, Instant};

use crate::casefile::{CaseFile, Reason, Slot};
use crate::engine::{self, Job, Outcome};
use crate::seeds::Seeds;
use crate::{minimise, regressions, Args};

/// Candidates tried when minimising a deadly input (one process each).
const DEATH_MINIMISE_TRIES: usize = 400;
/// Exit code of a worker replay whose input panicked.
const PANICKED: i32 = 3;

/// A target's figures.
#[derive(Debug, Default)]
pub struct Summary {
    target: String,
    execs: u64,
    seconds: f64,
    peak_bytes: u64,
    slowest_ns: u64,
    panics: u64,
    /// Deaths by kind: how many, and the first case's index and message.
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
            "{:<12} {:>9} execs in {:>7.1} s = {:>7.0} exec/s; peak {:.1} MiB per case (worker max RSS {:.1} MiB); slowest case {:.1} ms; crashes {} (panics {}, deaths {}{})",
            self.target,
            self.execs,
            self.seconds,
            rate,
            self.peak_bytes as f64 / (1 << 20) as f64,
            self.max_rss_kib as f64 / 1024.0,
            self.slowest_ns as f64 * 1e-6,
            self.crashes(),
            self.panics,
            self.crashes() - self.panics,
            self.deaths
                .iter()
                .map(|(_, (n, first))| format!(": {n} × {first}"))
                .collect::<String>(),
        )
    }
}

fn case_path(args: &Args, target: &str, what: &str) -> PathBuf {
    args.workdir.join(format!("{target}.{what}"))
}

/// The worker's command line (shared options first).
fn worker_command(args: &Args, target: &str, case_file: &str) -> Command {
    let mut c = Command::new(std::env::current_exe().expect("the fuzzer's own path"));
    c.arg("--worker")
        .args(["--target", target])
        .args(["--seed", &args.seed.to_string()])
        .args(["--timeout-ms", &args.timeout_ms.to_string()])
        .args(["--workdir".as_ref(), args.workdir.as_os_str()])
        .args(["--case-file-suffix", case_file])
        .env("RUST_BACKTRACE", "0");
    if args.no_write {
        c.arg("--no-write");
    }
    c
}

/// Why a worker died, from its status and its case file.
fn death(status: ExitStatus, f: &CaseFile) -> String {
    match f.reason() {
        Reason::MemoryCap => format!(
            "memory cap ({}): a request of {} bytes would pass {} MiB",
            f.signature(),
            f.get(Slot::Refused),
            crate::alloc::CAP_BYTES >> 20
        ),
        Reason::Timeout => "time limit".to_string(),
        Reason::None => signal_of(status),
    }
}

#[cfg(unix)]
fn signal_of(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match status.signal() {
        Some(s) => format!("killed by signal {s}"),
        None => format!("exit status {status}"),
    }
}

#[cfg(not(unix))]
fn signal_of(status: ExitStatus) -> String {
    format!("exit status {status}")
}

/// The largest resident set of any worker so far, KiB.
#[cfg(unix)]
fn max_rss_kib() -> u64 {
    // SAFETY: getrusage fills the struct it is given.
    unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_CHILDREN, &mut u);
        u.ru_maxrss.max(0) as u64
    }
}

#[cfg(not(unix))]
fn max_rss_kib() -> u64 {
    0
}

/// Runs one input in a fresh worker: `None` if it passed, else how it
/// crashed (`panic at …` or the death).
fn replay_in_child(args: &Args, target: &str, file: &Path) -> Option<String> {
    let mut c = worker_command(args, target, "replay");
    c.arg("--replay")
        .arg(file)
        .stderr(std::process::Stdio::piped());
    let out = c.output().expect("the worker starts");
    if out.status.success() {
        return None;
    }
    if out.status.code() == Some(PANICKED) {
        let text = String::from_utf8_lossy(&out.stderr);
        return Some(text.lines().last().unwrap_or("panic").to_string());
    }
    let f = CaseFile::open(&case_path(args, target, "replay")).expect("the case file maps");
    Some(death(out.status, &f))
}

/// Fuzzes `target` for the run's execs or seconds.
pub fn fuzz(args: &Args, target: &str) -> Summary {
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
    let seed_file = case_path(args, target, "seeds");
    if let Err(e) =
        Seeds::load(target, &crate::targets::repo_root()).and_then(|seeds| seeds.write(&seed_file))
    {
        eprintln!("[{target}] cannot load the seeds: {e}");
        s.deaths
            .insert("no seeds".into(), (1, format!("no seeds: {e}")));
        return s;
    }
    let t0 = Instant::now();
    let mut start = 0u64;
    let path = case_path(args, target, "case");
    loop {
        let left_s = seconds - t0.elapsed().as_secs_f64();
        if s.execs >= execs || left_s <= 0.0 {
            break;
        }
        let status = worker_command(args, target, "case")
            .args(["--start", &start.to_string()])
            .args(["--execs", &(execs - s.execs).to_string()])
            .args(["--seconds", &format!("{left_s:.3}")])
            .status()
            .expect("the worker starts");
        let f = CaseFile::open(&path).expect("the case file maps");
        s.execs += f.get(Slot::Execs);
        s.peak_bytes = s.peak_bytes.max(f.get(Slot::PeakBytes));
        s.slowest_ns = s.slowest_ns.max(f.get(Slot::SlowestNs));
        s.panics += f.get(Slot::Panics);
        if status.success() {
            break;
        }
        let case = f.get(Slot::Case);
        let input = f.input();
        let why = death(status, &f);
        s.execs += 1;
        start = case + 1;
        let kind = why.split(": ").next().unwrap_or_default().to_string();
        let seen = s
            .deaths
            .entry(kind.clone())
            .or_insert((0, format!("first case {case}: {why}")));
        seen.0 += 1;
        if seen.0 == 1 {
            eprintln!("[{target}] case {case}: worker died: {why}");
            let tmp = case_path(args, target, "candidate");
            let mut fails = |c: &[u8]| {
                std::fs::write(&tmp, c).is_ok()
                    && replay_in_child(args, target, &tmp)
                        .is_some_and(|w| w.split(": ").next() == Some(kind.as_str()))
            };
            let min = minimise::minimise(target, &input, &mut fails, DEATH_MINIMISE_TRIES);
            regressions::record(target, &min, &why, !args.no_write);
        }
    }
    s.seconds = t0.elapsed().as_secs_f64();
    s.max_rss_kib = max_rss_kib();
    s
}

/// The worker process: `--replay FILE` runs one input (exit 0, or
/// [`PANICKED`]); otherwise the cases of the job.
pub fn worker(args: &Args, timeout: Duration) -> ExitCode {
    let target = args.target.as_str();
    let path = case_path(args, target, &args.case_file_suffix);
    let f = match CaseFile::open(&path) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("drivebench-fuzz: cannot map {}: {e}", path.display());
            return ExitCode::from(2);
        }
    };
    f.reset();
    engine::install(f, timeout);
    if let Some(file) = args.replay.first() {
        let input = std::fs::read(file).unwrap_or_default();
        return match engine::run_case(target, 0, &input) {
            Outcome::Panicked(what) => {
                eprintln!("{what}");
                ExitCode::from(PANICKED as u8)
            }
            _ => ExitCode::SUCCESS,
        };
    }
    let seeds = match Seeds::read(&case_path(args, target, "seeds")) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("drivebench-fuzz: cannot load the seeds of {target}: {e}");
            return ExitCode::from(2);
        }
    };
    engine::work(
        &Job {
            target,
            seed: args.seed,
            start: args.start,
            execs: args.execs.unwrap_or(u64::MAX),
            seconds: args.seconds.unwrap_or(f64::INFINITY),
            write: !args.no_write,
        },
        &seeds,
    );
    ExitCode::SUCCESS
}

/// `--replay FILE...`: each input once, in its own worker.
pub fn replay_files(args: &Args, target: &str, _timeout: Duration) -> ExitCode {
    let mut bad = 0;
    for file in &args.replay {
        match replay_in_child(args, target, file) {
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
