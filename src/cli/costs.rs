//! `drivebench costs [--costs FILE] [--calibrate]`: the C28x cost table and
//! the build terms with each entry's source; with `--calibrate`, the cost
//! model against the thesis' 22 µs (`crate::costs::thesis`); with `--fit`, the
//! build terms fitted to on-target measurements (`super::costs_fit`).

use std::path::PathBuf;

use crate::corpus::Corpus;
use crate::costs::thesis::{self, Drives, THESIS_MEAN_CYCLES};
use crate::cpu::{BuildTerms, CostTable};
use crate::design::calibration::Calibration;
use crate::firmware::pipeline::PipelineKind;

use super::{costs_fit, BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A cost table file to check and print instead of the shipped one.
    #[arg(long, value_name = "FILE")]
    costs: Option<PathBuf>,
    /// A build-terms file instead of the shipped data/c28x_builds.toml.
    #[arg(long, value_name = "FILE")]
    build_terms: Option<PathBuf>,
    /// Price the thesis pipeline over the corpus build term by build term
    /// against the thesis' 22 µs, and what each optimisation saves.
    #[arg(long)]
    calibrate: bool,
    /// Threads for --calibrate.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Fit the build terms to on-target measurements (a TOML file of mean
    /// and max cycles per block and/or frame with the build's description;
    /// see data/measurements/example.toml).
    #[arg(long, value_name = "MEASURED.toml", conflicts_with_all = ["calibrate", "model_measurements"])]
    fit: Option<PathBuf>,
    /// Rewrite a measurement file with the cycles the model prices for it
    /// with --build-terms (a measurement set with known terms).
    #[arg(long, value_name = "MEASURED.toml", conflicts_with = "calibrate")]
    model_measurements: Option<PathBuf>,
    /// Where --fit writes the fitted build terms (for `profile
    /// --build-terms`) and --model-measurements its file.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Print --calibrate or --fit as JSON on stdout (the text then goes to
    /// stderr).
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let table = match &args.costs {
        Some(file) => CostTable::load(file)?,
        None => CostTable::shipped(),
    };
    let terms = match &args.build_terms {
        Some(file) => BuildTerms::load(file)?,
        None => BuildTerms::shipped(),
    };
    if args.calibrate {
        return calibrate(&args, &table, &terms, ctx);
    }
    if let Some(file) = &args.fit {
        return costs_fit::fit(
            file,
            args.output.as_deref(),
            &table,
            &terms,
            &ctx.root_near(Some(file))?,
            args.json,
            ctx,
        );
    }
    if let Some(file) = &args.model_measurements {
        let origin = args
            .build_terms
            .as_ref()
            .map_or("data/c28x_builds.toml".into(), |f| f.display().to_string());
        return costs_fit::model_measurements(
            file,
            args.output.as_deref(),
            &table,
            &terms,
            &origin,
            &ctx.root_near(Some(file))?,
            ctx,
        );
    }
    if args.json || args.output.is_some() {
        return Err(BadInput(
            "--json and --output go with --calibrate, --fit or --model-measurements".into(),
        ));
    }
    let origin = |f: &Option<PathBuf>, shipped: &str| {
        f.as_ref()
            .map(|f| f.display().to_string())
            .unwrap_or_else(|| format!("{shipped} (shipped)"))
    };
    println!(
        "C28x cycle costs from {}; 100 MHz: 1 cycle = 10 ns\n",
        origin(&args.costs, "data/c28x_costs.toml")
    );
    println!(
        "{:<18} {:>6}  {:<9}  source",
        "operation", "cycles", "basis"
    );
    for e in table.entries() {
        row(e.op.key(), &e.cycles.to_string(), e.basis.name(), &e.source);
    }
    println!(
        "\nbuild terms from {} (the thesis' compiled-C build; `--build thesis-c`, `costs --calibrate`)\n",
        origin(&args.build_terms, "data/c28x_builds.toml")
    );
    for t in terms.all() {
        let amount = if t.key == "flash_fetch" {
            format!("{}%", t.amount)
        } else {
            t.amount.to_string()
        };
        row(t.key, &amount, t.basis.name(), &t.source);
    }
    Ok(Outcome::Success)
}

fn row(key: &str, amount: &str, basis: &str, source: &str) {
    let mut lines = wrap(source, 90).into_iter();
    println!(
        "{key:<18} {amount:>6}  {basis:<9}  {}",
        lines.next().unwrap_or_default()
    );
    for line in lines {
        println!("{:<38}{line}", "");
    }
}

fn calibrate(args: &Args, costs: &CostTable, terms: &BuildTerms, ctx: &Ctx) -> CmdResult {
    let corpus = Corpus::open(&ctx.root()?)?;
    let load = |kind: PipelineKind| {
        let file = corpus.calibration_path(kind);
        Calibration::load(&file).map_err(|e| crate::report::error_chain(&e))
    };
    let cal = load(PipelineKind::Kf5Rls).map_err(BadInput)?;
    let recordings: Vec<PathBuf> = corpus
        .manifest
        .entries
        .iter()
        .filter(|e| e.pipelines.iter().any(|p| p == PipelineKind::Kf5Rls.name()))
        .map(|e| corpus.recording_path(&e.recording))
        .collect::<Result<_, _>>()
        .map_err(|e| BadInput(crate::report::error_chain(&e)))?;
    if recordings.is_empty() {
        return Err(BadInput(format!(
            "{}: no recording with a kf5-rls case to price",
            corpus.root.display()
        )));
    }
    let jobs = args.jobs.max(1);
    let drives = Drives::load(&recordings, &cal, jobs)
        .map_err(|e| BadInput(crate::report::error_chain(&e)))?;
    let gap =
        thesis::gap(&drives, &cal, costs, terms, jobs).map_err(|e| BadInput(e.to_string()))?;
    let readings =
        thesis::readings(&drives, &cal, costs, terms, jobs).map_err(|e| BadInput(e.to_string()))?;
    let savings = thesis::savings(&drives, load, costs, jobs).map_err(BadInput)?;
    if args.json {
        let out = serde_json::json!({
            "recordings": drives.len(),
            "frames": drives.frames(),
            "thesis_mean_cycles": THESIS_MEAN_CYCLES,
            "gap": gap,
            "readings": readings,
            "savings": savings,
        });
        super::print_json(&out)?;
    }
    let h = ctx.human(args.json);
    say!(
        h,
        "kf5-rls (5-state KF + RLS + mass correction) priced over {} recordings, {} frames,\n\
         against the thesis' ~22 µs = {THESIS_MEAN_CYCLES:.0} cycles mean per 1 ms frame (§6.3.6)\n",
        drives.len(),
        drives.frames()
    );
    steps_table(h, &gap);
    let total = gap.last().expect("six steps").cycles.mean;
    say!(
        h,
        "\nthe thesis build is priced at {total:.0} cycles, {:.0} % of the measured {THESIS_MEAN_CYCLES:.0}; \
         {:.0} cycles ({:.0} %) are not explained by these terms",
        100.0 * total / THESIS_MEAN_CYCLES,
        THESIS_MEAN_CYCLES - total,
        100.0 * (THESIS_MEAN_CYCLES - total) / THESIS_MEAN_CYCLES
    );
    say!(
        h,
        "\nthe thesis' algorithm where it differs from drivebench's firmware (thesis-faithful variant, `--build thesis`)\n"
    );
    steps_table(h, &readings);
    let faithful = readings[2].cycles.mean;
    let bound = readings[3].cycles.mean;
    let (lo, hi) = (0.75 * THESIS_MEAN_CYCLES, 1.25 * THESIS_MEAN_CYCLES);
    let place = |c: f64| {
        if (lo..=hi).contains(&c) {
            "within ±25 %".to_string()
        } else if c < lo {
            format!(
                "{:.0} cycles short of the ±25 % band ({lo:.0}..{hi:.0})",
                lo - c
            )
        } else {
            format!(
                "{:.0} cycles above the ±25 % band ({lo:.0}..{hi:.0})",
                c - hi
            )
        }
    };
    say!(
        h,
        "\nthe thesis-faithful variant (sourced readings) is priced at {faithful:.0} cycles, {:.0} % of the measured {THESIS_MEAN_CYCLES:.0}: {}",
        100.0 * faithful / THESIS_MEAN_CYCLES,
        place(faithful)
    );
    say!(
        h,
        "with the matrices recomputed every 1 ms, which §6.3.5 and §8.1 rule out, it would be {bound:.0} cycles ({:.0} %): {}",
        100.0 * bound / THESIS_MEAN_CYCLES,
        place(bound)
    );
    say!(
        h,
        "\ncycles each optimisation saves (drivebench firmware build, same recordings)\n"
    );
    say!(
        h,
        "{:<44} {:<8} {:>9} {:>9} {:>8} {:>8}",
        "optimisation",
        "pipeline",
        "mean",
        "without",
        "saved",
        "worst"
    );
    for s in &savings {
        say!(
            h,
            "{:<44} {:<8} {:>9.1} {:>9.1} {:>8.1} {:>8}",
            s.optimisation,
            s.pipeline,
            s.with.mean,
            s.without.mean,
            s.without.mean - s.with.mean,
            format!("{}/{}", s.with.worst, s.without.worst)
        );
    }
    Ok(Outcome::Success)
}

/// The build steps of `costs --calibrate`, one row each.
fn steps_table(h: super::Human, steps: &[thesis::GapStep]) {
    say!(
        h,
        "{:<58} {:>8} {:>8} {:>9}",
        "build",
        "mean",
        "worst",
        "adds"
    );
    for s in steps {
        say!(
            h,
            "{:<58} {:>8.1} {:>8} {:>+9.1}",
            s.step,
            s.cycles.mean,
            s.cycles.worst,
            s.added
        );
    }
}

/// Greedy word wrap for the source column.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let line = lines.last_mut().expect("never empty");
        if !line.is_empty() && line.len() + 1 + word.len() > width {
            lines.push(word.to_string());
        } else {
            if !line.is_empty() {
                line.push(' ');
            }
            line.push_str(word);
        }
    }
    lines
}
