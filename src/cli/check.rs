//! `drivebench check [CASE…]`: the main job. Replays the corpus (or the
//! cases named or globbed) and compares every state of every tick with
//! golden. Exit 0 pass, 1 drift (or budget), 2 error.

use std::path::PathBuf;

use crate::check::{self, exit_code, Gate};
use crate::corpus::{self, Corpus};
use crate::costs::model_error::PricedAs;
use crate::cpu::{Build, BuildTerms};
use crate::report;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cases to check: a recording name (each of its pipelines),
    /// NAME/PIPELINE, or a glob such as `*/kf4`; all when none.
    #[arg(value_name = "CASE")]
    cases: Vec<String>,
    /// Check only shard K of N (1-based), e.g. 2/4.
    #[arg(long)]
    shard: Option<String>,
    /// Cases replayed in parallel (results are identical for any value).
    #[arg(long, default_value_t = default_jobs())]
    jobs: usize,
    /// Print the report as JSON on stdout (the table then goes to stderr).
    #[arg(long)]
    json: bool,
    /// Write the report as JSON to this file.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Write the report as JUnit XML to this file.
    #[arg(long, value_name = "FILE")]
    junit: Option<PathBuf>,
    /// Also fail a case whose mean frame exceeds the cycle budget.
    #[arg(long)]
    budget: bool,
    /// Decompress every golden and verify its values against its header's
    /// trace hash. Without it, a golden whose checksum and layout hold and
    /// whose header's trace hash, fields and frame count are the replay's
    /// passes on the hash alone (its columns not read); only a case whose
    /// hash differs is compared value by value (its recording decoded
    /// again). A golden hand-edited with its checksum restated but its
    /// values no longer its header's hash is refused only with this flag
    /// (or by `bless`).
    #[arg(long)]
    verify_golden: bool,
    /// Also print every case's line and the drift table of each failure
    /// (the JSON and HTML reports always hold them).
    #[arg(long)]
    details: bool,
    /// Write an HTML report into this directory: index.html and a page with
    /// plots per failing case.
    #[arg(long, value_name = "DIR")]
    html: Option<PathBuf>,
}

fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    if args.jobs == 0 {
        return Err(BadInput("--jobs must be at least 1".into()));
    }
    let corpus = Corpus::open(&ctx.root()?)?;
    let mut cases = corpus::select_cases(corpus.require_cases()?, &args.cases).map_err(BadInput)?;
    if let Some(s) = &args.shard {
        let (k, n) = corpus::parse_shard(s).map_err(BadInput)?;
        let all = cases.len();
        cases = corpus::shard(&cases, k, n);
        if cases.is_empty() {
            return Err(BadInput(format!(
                "shard {k}/{n} holds no case: the corpus has {all} case{}; use at most {all} shards",
                if all == 1 { "" } else { "s" }
            )));
        }
    }
    let mut gate = Gate::for_corpus(&corpus, args.budget)?;
    gate.verify_golden = args.verify_golden;
    let reports = check::check(&corpus, &cases, &gate, args.jobs);
    let human = ctx.human(args.json);
    human.print(report::check_text(&reports, args.details));
    if args.budget {
        let priced = PricedAs::of(Build::FIRMWARE, &BuildTerms::shipped());
        human.line(format_args!(
            "budget {} cycles per 1 ms frame; {}; {priced}",
            gate.budget.cycles_per_frame,
            report::budget_line(&reports)
        ));
    }
    let json = report::json::to_string(&reports);
    if args.json {
        print!("{json}");
    }
    if let Some(file) = &args.output {
        ctx.write(file, json.as_bytes())?;
    }
    if let Some(dir) = &args.html {
        let pages = report::html::check_report(&corpus, &cases, &reports, &gate, dir, args.jobs)?;
        ctx.note(format_args!(
            "wrote {} ({pages} case page{})",
            dir.join("index.html").display(),
            if pages == 1 { "" } else { "s" }
        ));
    }
    if let Some(file) = &args.junit {
        ctx.write(file, report::junit(&reports).as_bytes())?;
    }
    match exit_code(&reports) {
        0 => Ok(Outcome::Success),
        1 => Ok(Outcome::CheckFailed),
        _ => Err(BadInput(
            "some cases could not be checked (see ERROR above)".into(),
        )),
    }
}
