//! `drivebench bless [RECORDING…] [--accept]`: regenerates golden traces
//! after review. Prints what would change first; writes nothing without
//! `--accept`; every write is atomic. The human-readable summaries are insta
//! snapshots: review them with `cargo insta review`.

use std::path::PathBuf;

use crate::check::{self, CaseReport, Verdict};
use crate::corpus::Corpus;
use crate::golden::trace_file;
use crate::report;

use super::{BadInput, CmdResult, Outcome};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Recordings to bless (names in the manifest); all when none.
    recordings: Vec<String>,
    /// Write the new golden traces.
    #[arg(long)]
    accept: bool,
    /// The corpus root.
    #[arg(long, default_value = ".")]
    root: PathBuf,
    /// Cases replayed in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
}

pub fn run(args: Args) -> CmdResult {
    let corpus = Corpus::open(&args.root)?;
    let known: Vec<&str> = corpus
        .manifest
        .entries
        .iter()
        .map(|e| e.recording.as_str())
        .collect();
    for r in &args.recordings {
        if !known.contains(&r.as_str()) {
            return Err(BadInput(format!(
                "`{r}` is not in {}: add it with `drivebench add`",
                crate::corpus::MANIFEST
            )));
        }
    }
    let cases: Vec<_> = corpus
        .cases()
        .into_iter()
        .filter(|c| args.recordings.is_empty() || args.recordings.contains(&c.recording))
        .collect();
    let gate = super::check::gate(&corpus, false)?;
    let reports = check::check(&corpus, &cases, &gate, args.jobs.max(1));
    println!("what would change:\n");
    print!("{}", report::table(&reports));
    let blessable: Vec<&CaseReport> = reports
        .iter()
        .filter(|r| match &r.verdict {
            Verdict::Pass { .. } => false,
            Verdict::Fail { .. } => true,
            // a missing, corrupt or outdated golden is what bless is for; a
            // recording that cannot be replayed is not
            Verdict::Error { golden, .. } => *golden,
        })
        .collect();
    if blessable.is_empty() {
        println!("\nnothing to bless");
        return Ok(Outcome::Success);
    }
    if !args.accept {
        println!(
            "\n{} golden traces would be written; review the drift above and rerun with --accept",
            blessable.len()
        );
        return Ok(Outcome::Success);
    }
    for r in blessable {
        let case = cases
            .iter()
            .find(|c| c.id() == r.case)
            .expect("report of a case");
        let run = check::replay_recording(&corpus, &case.recording, &[case], &gate)
            .pop()
            .expect("one case, one run")
            .map_err(BadInput)?;
        let file = corpus.trace_path(case);
        trace_file::write(&file, &run.header, &run.fixed.trace.values)?;
        println!("wrote {}", file.display());
    }
    println!("\nsummaries are insta snapshots: `cargo insta test --review` (or INSTA_UPDATE=always cargo test --test corpus) to review them");
    Ok(Outcome::Success)
}
