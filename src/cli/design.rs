//! `drivebench design VEHICLE.toml --model kf5|kf4|kf6 [--q PRESET|FILE]
//! [--r FILE] [--gain-rate 1ms|5ms] -o CALIBRATION`: the offline design of
//! thesis §6.2–6.3 and Appendix A; prints a summary and writes the quantised
//! calibration atomically. `--json` prints the design (f64, firmware units)
//! on stdout, the summary then goes to stderr.

use std::path::PathBuf;

use crate::design::build;
use crate::design::calibration::{GainRate, ModelKind};
use crate::design::dare::Detectability;
use crate::design::discretise::Method;
use crate::design::model::DesignVehicle;
use crate::design::report::{quantisation_warnings, summary};
use crate::design::request::options;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModelArg {
    Kf5,
    Kf4,
    Kf6,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RateArg {
    #[value(name = "1ms")]
    Ms1,
    #[value(name = "5ms")]
    Ms5,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// Taylor series to the 5th order (6.7, 6.8), as the thesis.
    Taylor5,
    /// Exact matrix exponential.
    Expm,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The vehicle file (e.g. data/vehicles/thesis.toml, or
    /// data/vehicles/thesis-appendix.toml to reproduce Appendix A).
    vehicle: PathBuf,
    /// The estimator model.
    #[arg(long, value_enum)]
    model: ModelArg,
    /// Q: a preset name (kf5: trial_and_error, genetic_algorithm,
    /// least_squares, minimisation_search; kf4: trial_and_error; kf6:
    /// genetic_algorithm) or a TOML file with `q_diag = [..]` or `q = [[..]]`
    /// (and optionally R). Default: genetic_algorithm (kf4: trial_and_error).
    #[arg(long = "q", value_name = "PRESET|FILE")]
    q: Option<String>,
    /// R: a TOML file with `r_diag = [..]` or `r = [[..]]`. Default: the R of
    /// the Q preset or Q file, else of the model's default preset.
    #[arg(long = "r", value_name = "FILE")]
    r: Option<PathBuf>,
    /// Which discrete model the steady-state gain is designed on.
    #[arg(long, value_enum, default_value = "1ms")]
    gain_rate: RateArg,
    /// Discretisation method.
    #[arg(long, value_enum, default_value = "taylor5")]
    discretisation: MethodArg,
    /// Reject (A, C) pairs with unobservable modes on the unit circle too
    /// (the 5- and 6-state contact models have one).
    #[arg(long)]
    strict_detectability: bool,
    /// A Taylor series further than the tolerance from the exact matrix
    /// exponential is an error (exit 2) instead of replaced by it.
    #[arg(long)]
    no_expm_fallback: bool,
    /// A quantisation warning (an entry losing more than 1 %, or a non-zero
    /// value rounding to 0) is an error (exit 2); nothing is written.
    #[arg(long)]
    strict: bool,
    /// The Q format of an entry, ENTRY=FORMAT (`kf.gain.k=I14Q18`): the
    /// firmware holds every entry in one format, so any other is refused
    /// (exit 2) rather than written into a calibration no pipeline could
    /// load. Repeatable.
    #[arg(long = "format", value_name = "ENTRY=FORMAT")]
    formats: Vec<String>,
    /// Where to write the calibration.
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    output: PathBuf,
    /// Why this design was made (which vehicle file, and why that one),
    /// recorded in the calibration as `meta.note`; `regenerate` keeps it.
    #[arg(long, value_name = "TEXT")]
    note: Option<String>,
    /// Print the design as JSON on stdout (summary on stderr).
    #[arg(long)]
    json: bool,
}

fn kind_of(m: ModelArg) -> ModelKind {
    match m {
        ModelArg::Kf5 => ModelKind::Kf5,
        ModelArg::Kf4 => ModelKind::Kf4,
        ModelArg::Kf6 => ModelKind::Kf6,
    }
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let kind = kind_of(args.model);
    let vehicle = DesignVehicle::load(&args.vehicle)?;
    let gain_rate = match args.gain_rate {
        RateArg::Ms1 => GainRate::Ms1,
        RateArg::Ms5 => GainRate::Ms5,
    };
    let method = match args.discretisation {
        MethodArg::Taylor5 => Method::THESIS,
        MethodArg::Expm => Method::Expm,
    };
    let detectability = if args.strict_detectability {
        Detectability::Strict
    } else {
        Detectability::AllowMarginal
    };
    let mut opts = options(
        kind,
        args.q.as_deref(),
        args.r.as_deref(),
        gain_rate,
        method,
        detectability,
        &args.formats,
    )?;
    opts.expm_fallback = !args.no_expm_fallback;
    let design = build::design(&vehicle, &opts)?;
    let mut cal = design.calibration().map_err(|e| {
        BadInput(format!(
            "{}: {kind} calibration (the design's constants in their Q formats): {e}",
            args.vehicle.display()
        ))
    })?;
    cal.meta.note = args.note.filter(|n| !n.trim().is_empty());
    let mut text = summary(&design, &cal);
    let warnings = quantisation_warnings(&cal);
    text.push_str(&warnings.text);
    if args.json {
        let mut json = design.to_json();
        if let Some(obj) = json.as_object_mut() {
            let report = cal.quantisation_report();
            obj.insert(
                "quantisation_worst".into(),
                serde_json::to_value(report.iter().take(10).collect::<Vec<_>>())
                    .unwrap_or(serde_json::Value::Null),
            );
        }
        let out = serde_json::to_string_pretty(&json)
            .map_err(|e| BadInput(format!("cannot print the design as JSON: {e}")))?;
        println!("{out}");
    }
    ctx.human(args.json).print(&text);
    if args.strict && warnings.count > 0 {
        return Err(BadInput(format!(
            "{}: {} quantisation warnings with --strict; {} not written (choose other formats with --format ENTRY=FORMAT)",
            args.vehicle.display(),
            warnings.count,
            args.output.display()
        )));
    }
    cal.save(&args.output)?;
    ctx.wrote(&args.output);
    Ok(Outcome::Success)
}
