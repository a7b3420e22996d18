//! `drivebench replay RECORDING`: a recording through a pipeline, tick by
//! tick; prints the summary (accuracy, twin, events, cycles). `-o` writes
//! the frames (`.dbtrace`, `.parquet`) or the recording with the estimates
//! beside its channels (`.mcap`, for Foxglove). Formats:
//! `docs/replay-output.md`.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::corpus::{default_calibration, Corpus};
use crate::cpu::{Budget, CostTable};
use crate::firmware::frame::Field;
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file::{self, TraceHeader};
use crate::session;
use crate::session::estimates::EstimateSpill;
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

/// Where `replay -o` writes, known from the file's extension before the
/// replay starts.
#[derive(Debug, Clone, Copy, PartialEq)]
enum OutKind {
    Trace,
    Mcap,
    #[cfg(feature = "parquet")]
    Parquet,
}

fn out_kind(out: &Path) -> Result<OutKind, BadInput> {
    match out.extension().and_then(|e| e.to_str()) {
        Some("dbtrace") => Ok(OutKind::Trace),
        Some("mcap") => Ok(OutKind::Mcap),
        #[cfg(feature = "parquet")]
        Some("parquet") => Ok(OutKind::Parquet),
        #[cfg(not(feature = "parquet"))]
        Some("parquet") => Err(BadInput(format!(
            "{}: Parquet output needs the `parquet` feature: cargo build --release --features parquet",
            out.display()
        ))),
        _ => Err(BadInput(format!(
            "{}: write to a .mcap, .parquet or .dbtrace file",
            out.display()
        ))),
    }
}

/// A writer of the frames as the replay streams them, opened at its first
/// block (the trace's fields known); its first error is kept and given at
/// the end. Nothing is in place before [`FramesOut::finish`]: each writes
/// a temporary file, renamed over the target once complete.
enum FramesOut {
    Trace(Option<std::io::Result<trace_file::TraceWriter>>),
    #[cfg(feature = "parquet")]
    Parquet(Option<Result<Box<crate::session::frames_parquet::FramesWriter>, BadInput>>),
}

impl FramesOut {
    fn rows(&mut self, out: &Path, fields: &[Field], rows: &[i32]) {
        match self {
            FramesOut::Trace(w) => {
                let dir = out.parent().unwrap_or(Path::new("."));
                let w = w.get_or_insert_with(|| trace_file::TraceWriter::new(fields.len(), dir));
                if let Ok(t) = w {
                    if let Err(e) = t.rows(rows) {
                        *w = Err(e);
                    }
                }
            }
            #[cfg(feature = "parquet")]
            FramesOut::Parquet(w) => {
                let w = w.get_or_insert_with(|| {
                    let headers: Vec<_> = fields.iter().map(trace_file::FieldHeader::of).collect();
                    Ok(Box::new(crate::session::frames_parquet::FramesWriter::new(
                        out, &headers,
                    )?))
                });
                if let Ok(p) = w {
                    if let Err(e) = p.rows(rows) {
                        *w = Err(e.into());
                    }
                }
            }
        }
    }

    /// The file written, with the replay's `header`.
    fn finish(self, out: &Path, header: &TraceHeader) -> Result<(), BadInput> {
        let dir = out.parent().unwrap_or(Path::new("."));
        let io = |e: std::io::Error| BadInput(format!("{}: {e}", out.display()));
        match self {
            FramesOut::Trace(w) => {
                let w = match w {
                    Some(w) => w.map_err(io)?,
                    None => trace_file::TraceWriter::new(header.fields.len(), dir).map_err(io)?,
                };
                w.finish(out, header)?;
            }
            #[cfg(feature = "parquet")]
            FramesOut::Parquet(w) => {
                let w = match w {
                    Some(w) => w?,
                    None => Box::new(crate::session::frames_parquet::FramesWriter::new(
                        out,
                        &header.fields,
                    )?),
                };
                w.finish(header)?;
            }
        }
        Ok(())
    }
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
    let calibration = match &args.calibration {
        Some(c) => c.clone(),
        None => default_calibration_for(ctx, pipeline, Some(&args.recording))?,
    };
    let (costs, budget) = (CostTable::shipped(), Budget::THESIS);
    let kind = args.output.as_deref().map(out_kind).transpose()?;
    let summary = if args.output.is_none() && args.html.is_none() {
        // nothing needs the frames afterwards: the summary alone
        session::summarise(&args.recording, pipeline, &calibration, &costs, budget)?
    } else {
        streamed(&args, kind, &calibration, &costs, budget, ctx)?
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

/// `replay -o X.dbtrace|X.parquet|X.mcap` and `--html`, streamed: the
/// frames written (for an MCAP, the estimates spilled, then merged into
/// the recording read again) and the plots decimated as the replay makes them (memory does
/// not grow with the drive); the files put in place only once complete.
fn streamed(
    args: &Args,
    kind: Option<OutKind>,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
    ctx: &Ctx,
) -> Result<Summary, BadInput> {
    use crate::report::html::ReplayPlots;
    let mut frames_out = match kind {
        Some(OutKind::Trace) => Some(FramesOut::Trace(None)),
        #[cfg(feature = "parquet")]
        Some(OutKind::Parquet) => Some(FramesOut::Parquet(None)),
        Some(OutKind::Mcap) | None => None,
    };
    let mut estimates = match kind {
        Some(OutKind::Mcap) => {
            let cal = crate::design::calibration::Calibration::load(calibration)?;
            Some(EstimateSpill::new(cal.units.motor_rpm_per_vehicle_mps))
        }
        _ => None,
    };
    let out = args.output.as_deref().unwrap_or(Path::new(""));
    let plots = args.html.as_ref().map(|_| ReplayPlots::new());
    let (mut est, mut truth) = match &plots {
        Some(p) => (Some(p.estimates()), Some(p.truth())),
        None => (None, None),
    };
    let sinks = session::Sinks {
        rows: |fields: &[Field], rows: &[i32]| {
            if let Some(w) = &mut frames_out {
                w.rows(out, fields, rows);
            }
            if let Some(e) = &mut est {
                e.rows(fields, rows);
            }
            if let Some(e) = &mut estimates {
                e.rows(fields, rows);
            }
        },
        frames: |block: &crate::replay::drive_stream::FrameBlock| {
            if let Some(t) = &mut truth {
                t.block(block);
            }
        },
    };
    let s = session::stream_with(
        &args.recording,
        args.pipeline,
        calibration,
        costs,
        budget,
        plots.is_some(),
        sinks,
    )?;
    if let Some(w) = frames_out {
        w.finish(out, &s.header)?;
        ctx.wrote(out);
    }
    if let Some(e) = estimates {
        // the replay kept no channel data: the recording is read again
        e.write(out, &args.recording, &s.header, calibration)?;
        ctx.wrote(out);
    }
    if let (Some(dir), Some(p)) = (&args.html, plots) {
        let (est, truth) = (est.expect("with the plots"), truth.expect("with the plots"));
        let page = p.page(&s, est, truth, budget.cycles_per_frame, dir)?;
        ctx.wrote(&page);
    }
    Ok(s.summary)
}
