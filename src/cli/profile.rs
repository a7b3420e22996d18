//! `drivebench profile RECORDING|--corpus`: the modelled C28x cycles of a
//! replay per block, task and frame, against the budget. Exit 1 when the
//! mean frame exceeds `--budget-us` or the worst frame `--wcet-budget-us`.

use std::path::PathBuf;

use serde::Serialize;

use crate::corpus::Corpus;
use crate::costs::model_error::PricedAs;
use crate::cpu::{Budget, Build, BuildTerms, CostTable};
use crate::firmware::pipeline::PipelineKind;
use crate::session;
use crate::summary::profile::Profile;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (MCAP); or --corpus.
    #[arg(required_unless_present = "corpus")]
    recording: Option<PathBuf>,
    /// Profile every recording of the corpus manifest.
    #[arg(long, conflicts_with = "recording")]
    corpus: bool,
    /// The pipeline.
    #[arg(long, value_enum, default_value_t = super::replay::DEFAULT_PIPELINE)]
    pipeline: PipelineKind,
    /// Calibration (default: the corpus manifest's for the pipeline, else
    /// calibrations/<model>-thesis.toml, under the root).
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// CPU clock, MHz.
    #[arg(long, default_value_t = 100.0)]
    clock_mhz: f64,
    /// Mean budget per 1 ms frame, µs.
    #[arg(long, default_value_t = 22.0)]
    budget_us: f64,
    /// Worst-frame budget, µs (not checked unless given).
    #[arg(long)]
    wcet_budget_us: Option<f64>,
    /// A cost table to price with instead of the shipped one.
    #[arg(long, value_name = "FILE")]
    costs: Option<PathBuf>,
    /// How the firmware is built: `firmware` (drivebench's: sparse rows,
    /// inline IQmath, SARAM), `thesis-c` (compiled C, code and constants in
    /// flash; the terms of data/c28x_builds.toml) or `thesis` (thesis-c with
    /// the thesis' own algorithm: direct-form positions, divides). Default:
    /// the `[build]` of --build-terms when it has one (a `costs --fit`
    /// output), else `firmware`.
    #[arg(long)]
    build: Option<String>,
    /// Build terms instead of data/c28x_builds.toml, e.g. those `costs --fit
    /// -o FILE` fitted to on-target measurements.
    #[arg(long, value_name = "FILE")]
    build_terms: Option<PathBuf>,
    /// Print the profile as JSON on stdout (the text then goes to stderr).
    #[arg(long)]
    json: bool,
}

/// µs at MHz to whole cycles, checked.
fn cycles(us: f64, mhz: f64, what: &str) -> Result<u32, BadInput> {
    if !(us.is_finite() && us > 0.0) {
        return Err(BadInput(format!(
            "{what} must be a number of µs above 0, got {us}"
        )));
    }
    let c = (us * mhz).round();
    if !(1.0..=u32::MAX as f64).contains(&c) {
        return Err(BadInput(format!(
            "{what} of {us} µs at {mhz} MHz is {c} cycles"
        )));
    }
    Ok(c as u32)
}

#[derive(Debug, Serialize)]
struct Verdict {
    recording: String,
    priced_as: PricedAs,
    mean_over_budget: bool,
    worst_over_wcet: bool,
    profile: Profile,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let pipeline = args.pipeline;
    if !(args.clock_mhz.is_finite() && args.clock_mhz > 0.0) {
        return Err(BadInput(format!(
            "--clock-mhz must be above 0, got {}",
            args.clock_mhz
        )));
    }
    let clock_hz = (args.clock_mhz * 1e6).round();
    if clock_hz > u32::MAX as f64 {
        return Err(BadInput(format!(
            "--clock-mhz {} is beyond a 32-bit clock",
            args.clock_mhz
        )));
    }
    let budget = Budget::new(
        clock_hz as u32,
        cycles(args.budget_us, args.clock_mhz, "--budget-us")?,
    )?;
    let wcet = args
        .wcet_budget_us
        .map(|us| cycles(us, args.clock_mhz, "--wcet-budget-us"))
        .transpose()?;
    let terms = match &args.build_terms {
        Some(f) => BuildTerms::load(f)?,
        None => BuildTerms::shipped(),
    };
    let build = match (&args.build, terms.build) {
        (Some(name), _) => Build::parse(name).map_err(BadInput)?,
        (None, Some(fitted)) => fitted,
        (None, None) => Build::FIRMWARE,
    };
    let priced_as = PricedAs::of(build, &terms);
    let costs = match &args.costs {
        Some(f) => CostTable::load(f)?,
        None => CostTable::shipped(),
    }
    .priced(&terms, build);
    let (recordings, calibration) = if args.corpus {
        let corpus = Corpus::open(&ctx.root()?)?;
        let recs: Vec<PathBuf> = corpus
            .manifest
            .entries
            .iter()
            .filter(|e| e.pipelines.iter().any(|p| p == pipeline.name()))
            .map(|e| corpus.recording_path(&e.recording))
            .collect::<Result<_, _>>()?;
        if recs.is_empty() {
            return Err(BadInput(format!(
                "{}: no entry lists pipeline {pipeline}: nothing to profile; choose another --pipeline or add it to an entry",
                corpus.root.join(crate::corpus::MANIFEST).display()
            )));
        }
        (
            recs,
            args.calibration
                .clone()
                .unwrap_or_else(|| corpus.calibration_path(pipeline)),
        )
    } else {
        let rec = args.recording.clone().expect("clap requires it");
        let cal = match &args.calibration {
            Some(c) => c.clone(),
            None => super::replay::default_calibration_for(ctx, pipeline, Some(&rec))?,
        };
        (vec![rec], cal)
    };
    let mut verdicts = Vec::new();
    for rec in &recordings {
        let s = session::stream(rec, pipeline, &calibration, &costs, budget, true)?;
        let profile = Profile::of(&s.cpu, budget);
        verdicts.push(Verdict {
            recording: session::recording_name(rec),
            priced_as: priced_as.clone(),
            mean_over_budget: profile.frames.mean > budget.cycles_per_frame as f64,
            worst_over_wcet: wcet.is_some_and(|w| profile.frames.max > w),
            profile,
        });
    }
    if args.json {
        super::print_json(&verdicts)?;
    }
    let h = ctx.human(args.json);
    if verdicts.len() == 1 {
        h.line(format_args!("{priced_as}\n"));
        h.print(&verdicts[0].profile);
    } else {
        h.line(format_args!("{priced_as}\n"));
        h.line(format_args!(
            "{:<32} {:>10} {:>8} {:>8}  worst frame",
            "recording", "mean", "p99", "max"
        ));
        for v in &verdicts {
            let f = &v.profile.frames;
            h.line(format_args!(
                "{:<32} {:>10.1} {:>8} {:>8}  {}",
                v.recording, f.mean, f.p99, f.max, f.worst_frame
            ));
        }
        if let Some(worst) = verdicts.iter().max_by_key(|v| v.profile.frames.max) {
            h.line(format_args!(
                "\nthe dearest recording, {}:\n{}",
                worst.recording, worst.profile
            ));
        }
    }
    let over = verdicts
        .iter()
        .any(|v| v.mean_over_budget || v.worst_over_wcet);
    Ok(if over {
        Outcome::CheckFailed
    } else {
        Outcome::Success
    })
}
