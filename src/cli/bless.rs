//! `drivebench bless [CASE…] [--accept] [--recording-changed]`:
//! regenerates golden traces after review. Prints what would change first;
//! writes nothing without `--accept`; every write is atomic. A case that
//! cannot be replayed, or whose recording changed since bless (unless
//! `--recording-changed`), is refused: nothing is written for it, and bless
//! exits 2. A golden whose values are unchanged but whose header is stale
//! gets its header rewritten, and bless says so; so does a passing golden
//! whose header predates schema 3 or records another calibration, code
//! version or cost table than the corpus has now. The human-readable
//! summaries are insta snapshots: `INSTA_UPDATE=always cargo test --test
//! corpus` rewrites them (review the diff), or `cargo insta review`.

use crate::check::bless::{at_most, Blessed, Blessing, Plan};
use crate::check::Gate;
use crate::corpus::{self, Corpus};
use crate::golden::trace_file::TRACE_SCHEMA;

use super::{BadInput, CmdResult, Ctx, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cases to bless: a recording name (each of its pipelines),
    /// NAME/PIPELINE, or a glob such as `*/kf4`; all when none.
    #[arg(value_name = "CASE")]
    cases: Vec<String>,
    /// Write the new golden traces.
    #[arg(long)]
    accept: bool,
    /// Also bless cases whose recording changed since their golden was
    /// made (an input change, not drift: only when the new recording is
    /// meant).
    #[arg(long)]
    recording_changed: bool,
    /// Cases replayed in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let corpus = Corpus::open(&ctx.root()?)?;
    let cases = corpus::select_cases(corpus.require_cases()?, &args.cases).map_err(BadInput)?;
    let gate = Gate::for_corpus(&corpus, false)?;
    let blessing = Blessing::plan(
        &corpus,
        cases,
        &gate,
        args.jobs.max(1),
        args.recording_changed,
    )
    .map_err(BadInput)?;
    println!(
        "what bless {} do:\n",
        if args.accept { "will" } else { "would" }
    );
    print!("{}", blessing.table(&corpus));
    // the drift behind each write, as check's report details it
    let details = crate::report::table(&blessing.drifting());
    if let Some(at) = details.find("\ndrift in ") {
        print!("{}", &details[at..]);
    }
    let refused: Vec<String> = blessing
        .planned(Plan::Refuse)
        .iter()
        .map(|r| r.case.clone())
        .collect();
    let blessable = blessing.planned(Plan::Write).len();
    let upgrades = blessing.upgrades.len();
    let mut wrapping = Vec::new();
    if upgrades > 0 {
        if args.accept {
            blessing
                .rewrite_headers(|file| {
                    println!(
                        "rewrote the header of {} (every value unchanged; schema {TRACE_SCHEMA}, what it was made from)",
                        file.display()
                    )
                })
                .map_err(BadInput)?;
        } else {
            println!(
                "\n{upgrades} passing golden headers would be rewritten to schema {TRACE_SCHEMA} with what they were made from (calibration entries, code version, cost table); every value unchanged"
            );
        }
    }
    if blessable == 0 && upgrades == 0 {
        println!("\nnothing to bless");
    } else if !args.accept {
        println!(
            "\n{blessable} golden traces would be written; review the drift above and rerun with --accept"
        );
    } else {
        wrapping = blessing
            .write(&corpus, &gate, |b| match b {
                Blessed::Refused(m) => println!("refused {m}"),
                Blessed::Wrote {
                    file,
                    header_only: true,
                } => ctx.note(format_args!(
                    "wrote {} (its header only: every value unchanged)",
                    file.display()
                )),
                Blessed::Wrote { file, .. } => ctx.wrote(file),
            })
            .map_err(BadInput)?;
        ctx.note("\nsummaries are insta snapshots: INSTA_UPDATE=always cargo test --test corpus, then review the diff of golden/snapshots/ (or `cargo insta test --review` with cargo-insta)");
    }
    if !refused.is_empty() {
        let names: Vec<&str> = refused.iter().map(String::as_str).collect();
        Err(BadInput(format!(
            "{} case{} cannot be blessed and nothing was written for {}: {} (REFUSE above says why)",
            refused.len(),
            if refused.len() == 1 { "" } else { "s" },
            if refused.len() == 1 { "it" } else { "them" },
            at_most(&names)
        )))
    } else if !wrapping.is_empty() {
        Err(BadInput(format!(
            "{} traces wrap and were not written: {}",
            wrapping.len(),
            wrapping.join("; ")
        )))
    } else {
        Ok(Outcome::Success)
    }
}
