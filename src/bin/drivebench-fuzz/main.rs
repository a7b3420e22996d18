//! drivebench-fuzz: an in-process, mutation-based, structure-aware fuzzer
//! of drivebench's file readers, on the stable toolchain (issue 11; see
//! `docs/fuzzing.md`).
//!
//!     drivebench-fuzz --target all --seconds 5        # the CI smoke run
//!     drivebench-fuzz --target mcap --execs 1000000   # a long run
//!     drivebench-fuzz --replay mcap FILE...           # run inputs once
//!
//! A supervisor runs each target in a forked worker; the worker catches
//! panics itself, while a case that would allocate past the 512 MiB cap or
//! run past the time limit kills the worker, and the supervisor takes the
//! input from the shared case file, minimises it in forked children and
//! forks a new worker from the next case. Cases are a function of `--seed` and their
//! index, so a run is reproducible.

mod alloc;
mod casefile;
mod child;
mod engine;
mod golden_model;
mod mcap_model;
mod minimise;
mod mutate;
mod regressions;
mod seeds;
mod supervisor;
mod targets;
mod text_model;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;

#[global_allocator]
static ALLOC: alloc::Counting = alloc::Counting;

/// Fuzz drivebench's readers: MCAP recordings, golden traces,
/// calibrations, scenarios, vehicles and profile CSVs.
#[derive(Parser, Debug)]
#[command(name = "drivebench-fuzz")]
pub struct Args {
    /// A target (mcap, golden, calibration, scenario, vehicle, profile) or
    /// `all` (one after the other).
    #[arg(long, default_value = "all")]
    target: String,
    /// The run's seed: cases are a function of it and their index.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Cases per target (default 1000000 unless --seconds is given).
    #[arg(long)]
    execs: Option<u64>,
    /// Seconds per target.
    #[arg(long)]
    seconds: Option<f64>,
    /// Per-case time limit, ms.
    #[arg(long, default_value_t = 2000)]
    timeout_ms: u64,
    /// Do not write regression inputs (only report crashes).
    #[arg(long)]
    no_write: bool,
    /// Working directory for the case files.
    #[arg(long, default_value = "target/fuzz")]
    workdir: PathBuf,
    /// Run these inputs once each through --target and report.
    #[arg(long, num_args = 1.., value_name = "FILE")]
    replay: Vec<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = std::fs::create_dir_all(&args.workdir) {
        eprintln!(
            "drivebench-fuzz: cannot create {}: {e}",
            args.workdir.display()
        );
        return ExitCode::from(2);
    }
    let timeout = Duration::from_millis(args.timeout_ms);
    // a dying worker's abort message without a backtrace
    std::env::set_var("RUST_BACKTRACE", "0");
    engine::install_hooks();
    let names: Vec<&str> = if args.target == "all" {
        targets::TARGETS.to_vec()
    } else if targets::TARGETS.contains(&args.target.as_str()) {
        vec![args.target.as_str()]
    } else {
        eprintln!(
            "drivebench-fuzz: unknown target `{}` (one of {:?} or all)",
            args.target,
            targets::TARGETS
        );
        return ExitCode::from(2);
    };
    if !args.replay.is_empty() {
        return supervisor::replay_files(&args, names[0], timeout);
    }
    let mut crashes = 0;
    for name in names {
        match supervisor::fuzz(&args, name, timeout) {
            Ok(s) => {
                println!("{s}");
                crashes += s.crashes();
            }
            Err(e) => {
                eprintln!("drivebench-fuzz: {name}: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if crashes > 0 {
        eprintln!(
            "drivebench-fuzz: {crashes} crash(es); minimal inputs under tests/fuzz_regressions/"
        );
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
