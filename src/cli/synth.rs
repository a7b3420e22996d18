//! `drivebench synth`: scenario → closed-loop simulation → MCAP recording.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args as ClapArgs;

use super::{BadInput, CmdResult, Ctx, Outcome};
use crate::recording::{to_mcap_bytes, write_mcap, Compression, Encoding};
use crate::synth::scenario::Scenario;
use crate::synth::{synthesise, synthesise_mcap, synthesise_mcap_as};

/// Synthesise recordings from scenario files.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Scenario file (TOML).
    scenario: Option<PathBuf>,
    /// Output MCAP file.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Seed for the sensor noise (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Regenerate the whole corpus: every DIR/NAME.toml → DIR/NAME.mcap.
    #[arg(long, conflicts_with_all = ["scenario", "output"])]
    all: bool,
    /// Corpus directory for --all (default: recordings/ under the root).
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// Measure synthesis speed against real time (with no scenario: a
    /// built-in 60 s speed-mode run of the two-mass plant with all sensors).
    #[arg(long)]
    bench: bool,
    /// Message encoding of the recording: `json` (JSON Schema, readable as
    /// text; the corpus's) or `cdr` (ROS 2 CDR with ros2msg schemas: a
    /// third of the bytes, several times faster to replay). Foxglove and
    /// the mcap CLI read both; a replay gives the same frames from either.
    #[arg(long, value_enum, default_value_t = Encoding::Json)]
    encoding: Encoding,
    /// How the chunks are stored: `zstd` (level 1), `lz4` (LZ4 frames, as
    /// the mcap CLI and ros2 bag write them: faster to decompress, larger)
    /// or `none` (no decompression to replay, at 2.5x (CDR) to 4.8x (JSON)
    /// the file size).
    #[arg(long, value_enum, default_value_t = Compression::Zstd)]
    compression: Compression,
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

/// CPU time of the whole process so far (every thread, ended ones too), s.
#[cfg(unix)]
fn process_cpu_s() -> Option<f64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the timespec it is given
    let r = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    (r == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

#[cfg(not(unix))]
fn process_cpu_s() -> Option<f64> {
    None
}

/// Best (smallest) wall-clock and CPU time of `runs` runs of `f`, s.
fn best_of<T, E>(
    runs: usize,
    cpu: fn() -> Option<f64>,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<(f64, f64, T), E> {
    let (mut wall, mut cpu_best) = (f64::INFINITY, f64::INFINITY);
    let mut last = None;
    for _ in 0..runs {
        let c0 = cpu();
        let start = Instant::now();
        let r = f()?;
        wall = wall.min(start.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (c0, cpu()) {
            cpu_best = cpu_best.min(b - a);
        }
        last = Some(r);
    }
    Ok((wall, cpu_best, last.expect("at least one run")))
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

fn run_one(
    scenario: &Path,
    output: &Path,
    seed: Option<u64>,
    (tty, format): (bool, (Encoding, Compression)),
    ctx: &Ctx,
) -> Result<(), BadInput> {
    let sc = Scenario::load(scenario)?;
    let seed = seed.unwrap_or(sc.file.seed);
    let pb = bar(tty, &sc.name);
    // the MCAP encoding runs alongside the simulation, straight into the
    // file (a temporary one, renamed when complete): the drive is never
    // held in memory
    let mut failed: Option<BadInput> = None;
    let written = crate::util::atomic_file::write_atomic_with(output, |f| {
        let mut file = std::io::BufWriter::with_capacity(1 << 20, f);
        let progress = |f: f64| {
            if let Some(pb) = &pb {
                pb.set_position((f * 1000.0) as u64);
            }
        };
        let fail = |e: &mut BadInput| std::io::Error::other(e.0.clone());
        match synthesise_mcap_as(&sc, seed, (None, format), progress, output, &mut file) {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(fail(failed.insert(e.into()))),
            Err(e) => Err(fail(failed.insert(e.into()))),
        }
    });
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    if let Some(e) = failed {
        return Err(e);
    }
    written.map_err(|e| crate::recording::RecordingError {
        file: output.to_path_buf(),
        channel: None,
        time_ns: None,
        message: format!("cannot write: {e}"),
    })?;
    ctx.wrote(output);
    Ok(())
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let tty = std::io::stderr().is_terminal() && !ctx.global.quiet;
    if args.bench {
        let sc = match &args.scenario {
            Some(p) => Scenario::load(p)?,
            None => {
                Scenario::from_toml_str(BENCH_SCENARIO, Path::new("<built-in bench scenario>"))?
            }
        };
        let seed = args.seed.unwrap_or(sc.file.seed);
        let label = Path::new("<bench>");
        // each the best of 5 wall-clock runs, with the CPU time actually
        // run (Linux), which a shared machine inflates less
        let (sim, sim_cpu, rec) = best_of(5, thread_cpu_s, || synthesise(&sc, seed, None, |_| {}))?;
        let (enc, enc_cpu, bytes) = best_of(5, thread_cpu_s, || to_mcap_bytes(&rec, label))?;
        // what `drivebench synth` runs: the encoding on a second thread,
        // fed while the simulation proceeds (the same bytes)
        let (full, full_cpu, (_, streamed)) = best_of(5, process_cpu_s, || {
            synthesise_mcap(&sc, seed, None, |_| {}, label)
        })?;
        assert!(
            streamed? == bytes,
            "synth --bench: the encoding alongside the simulation differs from to_mcap_bytes"
        );
        let d = sc.file.duration_s;
        let x = |t: f64| d / t;
        let cpu = |c: f64, what: &str| {
            if c.is_finite() {
                format!(" (CPU time {what} {c:.3} s)")
            } else {
                String::new()
            }
        };
        println!(
            "synthesised {d:.1} s of {} ({} bytes of MCAP), best of 5 runs each:",
            sc.name,
            bytes.len()
        );
        println!(
            "  simulation (plant + sensors + driver): {sim:.3} s wall, {:.0}x real time{}",
            x(sim),
            cpu(sim_cpu, "of the thread")
        );
        println!(
            "  MCAP encoding of the recording: {enc:.3} s wall{}",
            cpu(enc_cpu, "of the thread")
        );
        println!(
            "  simulation then encoding on one thread: {:.3} s, {:.0}x real time",
            sim + enc,
            x(sim + enc)
        );
        println!(
            "  synth (simulation + MCAP encoding on a second thread alongside): {full:.3} s wall, {:.0}x real time{}",
            x(full),
            cpu(full_cpu, "of both threads")
        );
        if let Some(out) = &args.output {
            write_mcap(&rec, out)?;
            ctx.wrote(out);
        }
        return Ok(Outcome::Success);
    }
    if args.all {
        let dir = match &args.dir {
            Some(d) => d.clone(),
            None => ctx.root()?.join("recordings"),
        };
        let entries = std::fs::read_dir(&dir)
            .map_err(|e| BadInput(format!("{}: cannot list: {e}", dir.display())))?;
        let mut scenarios: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
        scenarios.sort();
        if scenarios.is_empty() {
            return Err(BadInput(format!(
                "{}: no scenario files (*.toml)",
                dir.display()
            )));
        }
        // check every scenario before writing anything
        for s in &scenarios {
            Scenario::load(s)?;
        }
        for s in &scenarios {
            let out = s.with_extension("mcap");
            run_one(
                s,
                &out,
                args.seed,
                (tty, (args.encoding, args.compression)),
                ctx,
            )?;
        }
        return Ok(Outcome::Success);
    }
    let scenario = args
        .scenario
        .ok_or_else(|| BadInput("synth: give a SCENARIO file (or --all, --bench)".into()))?;
    let output = args
        .output
        .ok_or_else(|| BadInput("synth: give -o OUT.mcap".into()))?;
    run_one(
        &scenario,
        &output,
        args.seed,
        (tty, (args.encoding, args.compression)),
        ctx,
    )?;
    Ok(Outcome::Success)
}
