//! `drivebench synth`: scenario → closed-loop simulation → MCAP recording.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args as ClapArgs;

use super::{BadInput, CmdResult, Outcome};
use crate::recording::{to_mcap_bytes, write_mcap};
use crate::scenario::Scenario;
use crate::synth::synthesise;

/// Synthesise recordings from scenario files.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Scenario file (TOML).
    scenario: Option<PathBuf>,
    /// Output MCAP file.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Seed for the sensor noise (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Regenerate the whole corpus: every DIR/NAME.toml → DIR/NAME.mcap.
    #[arg(long, conflicts_with_all = ["scenario", "output"])]
    all: bool,
    /// Corpus directory for --all.
    #[arg(long, default_value = "recordings")]
    dir: PathBuf,
    /// Measure synthesis speed against real time (with no scenario: a
    /// built-in 60 s speed-mode run of the two-mass plant with all sensors).
    #[arg(long)]
    bench: bool,
}

/// The built-in benchmark: two-mass drivetrain (no tyre flex), all sensors,
/// full vehicle model, speed mode up and down with reversals.
pub const BENCH_SCENARIO: &str = r#"
description = "synth --bench: two-mass plant, all sensors, 60 s speed mode"
duration_s = 60.0
seed = 1
load_kg = 100.0
[driver]
kind = "speed"
profile = [[0.0, 0.0], [1.0, 3000.0], [15.0, 3000.0], [15.0, -2000.0], [30.0, -2000.0], [30.0, 1500.0], [45.0, 1500.0], [45.0, 0.0]]
kp = 117.0
ki = 32.0
"#;

/// CPU time this thread has run, s (Linux `/proc/thread-self/schedstat`).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn bar(enabled: bool, label: &str) -> Option<indicatif::ProgressBar> {
    if !enabled {
        return None;
    }
    let pb = indicatif::ProgressBar::new(1000);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {percent:>3}% {elapsed}")
    {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_prefix(label.to_string());
    Some(pb)
}

fn run_one(scenario: &Path, output: &Path, seed: Option<u64>, tty: bool) -> Result<(), BadInput> {
    let sc = Scenario::load(scenario)?;
    let seed = seed.unwrap_or(sc.file.seed);
    let pb = bar(tty, &sc.name);
    let rec = synthesise(&sc, seed, None, |f| {
        if let Some(pb) = &pb {
            pb.set_position((f * 1000.0) as u64);
        }
    })?;
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    write_mcap(&rec, output)?;
    Ok(())
}

pub fn run(args: Args) -> CmdResult {
    let tty = std::io::stderr().is_terminal();
    if args.bench {
        let sc = match &args.scenario {
            Some(p) => Scenario::load(p)?,
            None => {
                Scenario::from_toml_str(BENCH_SCENARIO, Path::new("<built-in bench scenario>"))?
            }
        };
        let seed = args.seed.unwrap_or(sc.file.seed);
        // best of 5 wall-clock runs, and the CPU time this thread actually
        // ran (Linux schedstat), which a shared machine does not inflate
        let mut sim = f64::INFINITY;
        let mut cpu = f64::INFINITY;
        let mut rec = None;
        for _ in 0..5 {
            let c0 = thread_cpu_s();
            let start = Instant::now();
            let r = synthesise(&sc, seed, None, |_| {})?;
            sim = sim.min(start.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (c0, thread_cpu_s()) {
                cpu = cpu.min(b - a);
            }
            rec = Some(r);
        }
        let rec = rec.expect("ran");
        let start = Instant::now();
        let bytes = to_mcap_bytes(&rec, Path::new("<bench>"))?;
        let total = sim + start.elapsed().as_secs_f64();
        let d = sc.file.duration_s;
        println!(
            "synthesised {d:.1} s of {} in {sim:.3} s wall (best of 5): {:.0}x real time (plant + sensors + driver); \
             with MCAP encoding {total:.3} s: {:.0}x ({} bytes)",
            sc.name,
            d / sim,
            d / total,
            bytes.len()
        );
        if cpu.is_finite() {
            println!(
                "  CPU time of the synthesis thread {cpu:.3} s: {:.0}x real time",
                d / cpu
            );
        }
        if let Some(out) = &args.output {
            write_mcap(&rec, out)?;
        }
        return Ok(Outcome::Success);
    }
    if args.all {
        let entries = std::fs::read_dir(&args.dir)
            .map_err(|e| BadInput(format!("{}: cannot list: {e}", args.dir.display())))?;
        let mut scenarios: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        scenarios.sort();
        if scenarios.is_empty() {
            return Err(BadInput(format!(
                "{}: no scenario files (*.toml)",
                args.dir.display()
            )));
        }
        // check every scenario before writing anything
        for s in &scenarios {
            Scenario::load(s)?;
        }
        for s in &scenarios {
            let out = s.with_extension("mcap");
            run_one(s, &out, args.seed, tty)?;
            eprintln!("{}", out.display());
        }
        return Ok(Outcome::Success);
    }
    let scenario = args
        .scenario
        .ok_or_else(|| BadInput("synth: give a SCENARIO file (or --all, --bench)".into()))?;
    let output = args
        .output
        .ok_or_else(|| BadInput("synth: give -o OUT.mcap".into()))?;
    run_one(&scenario, &output, args.seed, tty)?;
    Ok(Outcome::Success)
}
