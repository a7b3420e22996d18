//! The worker: generates each case from (seed, case index) alone, runs it
//! under `catch_unwind` with the memory cap armed and the watchdog timing
//! it, keeps the counters in the case file, and minimises and records the
//! panics it catches.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering::SeqCst};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use crate::casefile::{CaseFile, Reason, Slot};
use crate::mutate::{havoc, FuzzRng};
use crate::seeds::Seeds;
use crate::{alloc, golden_model, mcap_model, minimise, regressions, targets, text_model};

/// Candidates tried when minimising a panic in process.
const PANIC_MINIMISE_TRIES: usize = 20_000;

static CASE_FILE: OnceLock<CaseFile> = OnceLock::new();
/// When the running case started (ns since [`epoch`]); 0 when none runs.
static CASE_START_NS: AtomicU64 = AtomicU64::new(0);
/// Where the last panic happened and what it said.
static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn epoch() -> Instant {
    static E: OnceLock<Instant> = OnceLock::new();
    *E.get_or_init(Instant::now)
}

fn now_ns() -> u64 {
    epoch().elapsed().as_nanos() as u64 + 1
}

/// The case file, once [`install`] has run.
pub fn case_file() -> &'static CaseFile {
    CASE_FILE.get().expect("install() maps the case file first")
}

/// Maps the case file, silences the panic hook (recording each panic's
/// location and message instead), hooks the allocator's refusal and starts
/// the watchdog with `timeout`.
pub fn install(file: CaseFile, timeout: Duration) {
    let _ = CASE_FILE.set(file);
    std::panic::set_hook(Box::new(|info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        let at = info
            .location()
            .map(|l| format!("{}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut p) = LAST_PANIC.lock() {
            *p = Some(format!("panic at {at}: {msg}"));
        }
    }));
    alloc::on_refuse(|size| {
        let f = case_file();
        f.set(Slot::Refused, size as u64);
        f.set(Slot::Reason, Reason::MemoryCap as u64);
        f.set_signature(&allocation_site());
    });
    let limit = timeout.as_nanos() as u64;
    std::thread::spawn(move || loop {
        std::thread::sleep(Duration::from_millis(20));
        let start = CASE_START_NS.load(SeqCst);
        if start != 0 && now_ns().saturating_sub(start) > limit {
            case_file().set(Slot::Reason, Reason::Timeout as u64);
            std::process::abort();
        }
    });
}

/// Where the refused allocation was asked for: the first frame outside
/// the standard library and the allocator, and the first in drivebench or
/// the mcap crate (`binrw::helpers::count in mcap::records::parse_string_map`).
/// Taken when the cap refuses a request (the cap is disarmed by then).
fn allocation_site() -> String {
    let bt = std::backtrace::Backtrace::force_capture().to_string();
    let frames: Vec<&str> = bt
        .lines()
        .filter_map(|l| l.trim().split_once(": ").map(|(_, f)| f))
        .filter(|f| {
            let f = f.trim_start_matches('<');
            let f = f.strip_prefix("T as ").unwrap_or(f);
            ![
                "std::",
                "core::",
                "alloc::",
                "__rust",
                "rust_",
                "drivebench_fuzz::",
            ]
            .iter()
            .any(|p| f.starts_with(p))
        })
        .collect();
    let first = frames.first().copied().unwrap_or("?");
    let ours = frames
        .iter()
        .find(|f| {
            f.trim_start_matches('<').starts_with("drivebench::")
                || f.trim_start_matches('<').starts_with("mcap::")
        })
        .copied()
        .unwrap_or("?");
    // without the symbol hash (`::h0123456789abcdef`)
    let strip = |f: &str| match f.rsplit_once("::h") {
        Some((a, h)) if h.len() == 16 && h.bytes().all(|b| b.is_ascii_hexdigit()) => a.to_string(),
        _ => f.to_string(),
    };
    format!("{} in {}", strip(first), strip(ours))
}

/// How one run of an input ended (deaths never return).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Accepted,
    Rejected,
    Panicked(String),
}

/// Runs one input: timed, memory-capped, panics caught. Records the input
/// as case `case` first, so a death can be traced to it.
pub fn run_case(target: &str, case: u64, input: &[u8]) -> Outcome {
    let f = case_file();
    f.begin(case, input);
    let t0 = now_ns();
    CASE_START_NS.store(t0, SeqCst);
    alloc::arm();
    let r = catch_unwind(AssertUnwindSafe(|| targets::run(target, input)));
    let peak = alloc::disarm();
    CASE_START_NS.store(0, SeqCst);
    let took = now_ns() - t0;
    f.set(Slot::PeakBytes, f.get(Slot::PeakBytes).max(peak as u64));
    f.set(Slot::SlowestNs, f.get(Slot::SlowestNs).max(took));
    match r {
        Ok(Ok(())) => Outcome::Accepted,
        Ok(Err(_)) => Outcome::Rejected,
        Err(_) => Outcome::Panicked(
            LAST_PANIC
                .lock()
                .ok()
                .and_then(|mut p| p.take())
                .unwrap_or_default(),
        ),
    }
}

/// A structure-aware mutation for `target`, if the input has the structure.
fn structured(target: &str, data: &[u8], other: &[u8], rng: &mut FuzzRng) -> Option<Vec<u8>> {
    match target {
        "mcap" => mcap_model::mutate(data, other, rng),
        "golden" => golden_model::mutate(data, other, rng),
        "profile" => text_model::mutate_csv(data, rng),
        _ => text_model::mutate_toml(data, rng),
    }
}

/// Case `case` of run `seed`: a seed and one to three rounds of
/// structure-aware or byte-level mutations, determined by (seed, case).
pub fn make_case(target: &str, seeds: &Seeds, seed: u64, case: u64) -> Vec<u8> {
    let mut rng = FuzzRng::seed_from_u64(seed);
    rng.set_stream(case);
    let mut data = seeds.pick(&mut rng).to_vec();
    let other = seeds.small[rng.random_range(0..seeds.small.len())].clone();
    for _ in 0..rng.random_range(1..=3) {
        if rng.random_bool(0.6) {
            if let Some(m) = structured(target, &data, &other, &mut rng) {
                data = m;
                continue;
            }
        }
        havoc(&mut data, &other, &mut rng);
    }
    data
}

/// What a worker is asked to do.
pub struct Job<'a> {
    pub target: &'a str,
    pub seed: u64,
    pub start: u64,
    pub execs: u64,
    pub seconds: f64,
    pub write: bool,
}

/// Runs cases `start..` until `execs` cases or `seconds` have passed.
/// Panics are minimised and written as regression inputs (once per
/// distinct location).
pub fn work(job: &Job, seeds: &Seeds) {
    let f = case_file();
    let t0 = Instant::now();
    let mut seen: Vec<String> = Vec::new();
    let mut case = job.start;
    while case - job.start < job.execs && t0.elapsed().as_secs_f64() < job.seconds {
        let input = make_case(job.target, seeds, job.seed, case);
        if let Outcome::Panicked(what) = run_case(job.target, case, &input) {
            f.set(Slot::Panics, f.get(Slot::Panics) + 1);
            let place = what.split(": ").next().unwrap_or_default().to_string();
            if !seen.contains(&place) {
                eprintln!("[{}] case {case}: {what}", job.target);
                seen.push(place.clone());
                let mut fails = |c: &[u8]| match run_case(job.target, case, c) {
                    Outcome::Panicked(w) => w.split(": ").next() == Some(place.as_str()),
                    _ => false,
                };
                let min = minimise::minimise(job.target, &input, &mut fails, PANIC_MINIMISE_TRIES);
                regressions::record(job.target, &min, &what, job.write);
            }
        }
        case += 1;
        f.set(Slot::Execs, case - job.start);
    }
}
