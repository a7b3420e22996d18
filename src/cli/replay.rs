//! `drivebench replay RECORDING`: a recording through a pipeline, tick by
//! tick; prints the summary (accuracy, twin, events, cycles). `-o` writes
//! the frames (`.dbtrace`, `.parquet`) or the recording with the estimates
//! beside its channels (`.mcap`, for Foxglove). Formats:
//! `docs/replay-output.md`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::corpus::{default_calibration, Corpus};
use crate::cpu::{Budget, CostTable};
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file;
use crate::recording::{read_mcap, to_mcap_bytes, write_mcap_bytes};
use crate::session::{self, Session};
use crate::summary::Summary;

use super::{BadInput, CmdResult, Ctx, Outcome};

/// The version of `replay --json`'s output (`docs/replay-output.md`).
pub const REPLAY_JSON_SCHEMA: u32 = 1;

/// The pipeline every subcommand defaults to.
pub const DEFAULT_PIPELINE: PipelineKind = PipelineKind::Kf5Rls;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording (MCAP).
    recording: PathBuf,
    /// The pipeline.
    #[arg(long, value_enum, default_value_t = DEFAULT_PIPELINE)]
    pipeline: PipelineKind,
    /// Calibration file (default: the corpus manifest's for the pipeline,
    /// else calibrations/<model>-thesis.toml, under the root).
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Write OUT.mcap (the recording's channels plus /estimate/speed and,
    /// for kf5-rls, /estimate/mass, to open in Foxglove next to the truth),
    /// FRAMES.parquet (every frame, raw integers, units and Q formats in the
    /// Arrow schema; needs the `parquet` feature) or TRACE.dbtrace.
    #[arg(short, long, value_name = "FILE")]
    output: Option<PathBuf>,
    /// Print the summary as JSON on stdout (the text then goes to stderr).
    #[arg(long)]
    json: bool,
    /// Write an HTML page with plots (estimate against truth, frame cycles
    /// against the budget) into this directory.
    #[arg(long, value_name = "DIR")]
    html: Option<PathBuf>,
}

/// `replay --json`: the summary with the version of its layout.
#[derive(Debug, Serialize)]
struct ReplayJson<'a> {
    schema_version: u32,
    tool: String,
    calibration: String,
    #[serde(flatten)]
    summary: &'a Summary,
}

fn write_frames(
    out: &Path,
    s: &Session,
    recording: &Path,
    calibration: &Path,
    ctx: &Ctx,
) -> Result<(), BadInput> {
    let (header, values) = (&s.header, &s.fixed.trace.values);
    match out.extension().and_then(|e| e.to_str()) {
        Some("dbtrace") => trace_file::write(out, header, values)?,
        Some("mcap") => {
            // the replay kept no channel data: the recording is read again
            let rec = session::estimates::with_estimates(read_mcap(recording)?, s, calibration);
            write_mcap_bytes(&to_mcap_bytes(&rec, out)?, out)?;
        }
        #[cfg(feature = "parquet")]
        Some("parquet") => crate::session::frames_parquet::write(out, header, values)?,
        #[cfg(not(feature = "parquet"))]
        Some("parquet") => {
            return Err(BadInput(format!(
                "{}: Parquet output needs the `parquet` feature: cargo build --release --features parquet",
                out.display()
            )))
        }
        _ => {
            return Err(BadInput(format!(
                "{}: write to a .mcap, .parquet or .dbtrace file",
                out.display()
            )))
        }
    }
    ctx.wrote(out);
    Ok(())
}

/// The calibration of `pipeline` when none is given: the corpus manifest's
/// under the root (found from the working directory or the recording),
/// else the shipped default under it.
pub fn default_calibration_for(
    ctx: &Ctx,
    pipeline: PipelineKind,
    recording: Option<&Path>,
) -> Result<PathBuf, BadInput> {
    let root = ctx.root_near(recording)?;
    Ok(match Corpus::open(&root) {
        Ok(corpus) => corpus.calibration_path(pipeline),
        Err(_) => root.join(default_calibration(pipeline)),
    })
}

pub fn run(args: Args, ctx: &Ctx) -> CmdResult {
    let pipeline = args.pipeline;
    let calibration = match args.calibration {
        Some(c) => c,
        None => default_calibration_for(ctx, pipeline, Some(&args.recording))?,
    };
    let (costs, budget) = (CostTable::shipped(), Budget::THESIS);
    let summary = if args.output.is_none() && args.html.is_none() {
        // nothing needs the frames afterwards: streamed, in constant memory
        session::summarise(&args.recording, pipeline, &calibration, &costs, budget)?
    } else {
        let s = session::run(&args.recording, pipeline, &calibration, &costs, budget)?;
        if let Some(out) = &args.output {
            write_frames(out, &s, &args.recording, &calibration, ctx)?;
        }
        if let Some(dir) = &args.html {
            let page = crate::report::html::replay_page(&s, budget.cycles_per_frame, dir)?;
            ctx.wrote(&page);
        }
        s.summary
    };
    if args.json {
        super::print_json(&ReplayJson {
            schema_version: REPLAY_JSON_SCHEMA,
            tool: format!("drivebench {}", env!("CARGO_PKG_VERSION")),
            calibration: calibration.display().to_string(),
            summary: &summary,
        })?;
    }
    ctx.human(args.json).print(&summary);
    Ok(Outcome::Success)
}
