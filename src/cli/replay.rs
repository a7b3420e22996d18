//! `drivebench replay RECORDING`: a recording through a pipeline, tick by
//! tick; prints the summary (accuracy, twin, events, cycles). `-o` writes
//! the frames (`.dbtrace`, `.parquet`) or the recording with the estimates
//! beside its channels (`.mcap`, for Foxglove). Formats:
//! `docs/replay-output.md`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::corpus::{default_calibration, Corpus};
use crate::cpu::{Budget, CostTable};
use crate::firmware::frame::Format;
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file;
use crate::recording::{read_mcap, schema, to_mcap_bytes, write_mcap_bytes, Channel, Recording};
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
            let rec = with_estimates(read_mcap(recording)?, s, calibration);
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

/// One field of the fixed-point trace over all frames, in its units.
fn column(s: &Session, name: &str) -> Option<Vec<f64>> {
    let t = &s.fixed.trace;
    let j = t.field(name)?;
    let scale = match t.fields[j].format {
        Format::Q(q) => 1.0 / (1u64 << q) as f64,
        Format::Count | Format::Flag => 1.0,
    };
    Some(t.column(j).map(|v| v as f64 * scale).collect())
}

/// The recording's channels (without any estimates an earlier replay
/// wrote) plus this replay's: `/estimate/speed` every frame, at the time
/// the frame's estimate is for (`replay::frame_time_ns`), with the field
/// names of `/truth/drivetrain`; and for a pipeline with a mass estimator
/// `/estimate/mass` every 10 frames with `/truth/vehicle`'s `mass_kg`.
/// A `drivebench.replay` metadata record says what made them.
fn with_estimates(mut rec: Recording, s: &Session, calibration: &Path) -> Recording {
    rec.channels
        .retain(|c| c.topic != schema::ESTIMATE_SPEED && c.topic != schema::ESTIMATE_MASS);
    let frames = s.fixed.trace.frames();
    let t0 = s.drive.inputs.t0_ns;
    let time = |k: usize| crate::replay::frame_time_ns(t0, k);
    let per_mps = s.calibration.units.motor_rpm_per_vehicle_mps;
    let spec = |topic| schema::spec(topic).expect("a drivebench channel");
    if let (Some(omega), Some(v)) = (column(s, "omega_m"), column(s, "v_v")) {
        let mut c = Channel::from_spec(spec(schema::ESTIMATE_SPEED));
        for k in 0..frames {
            c.push(time(k), &[omega[k], v[k] / per_mps]);
        }
        rec.channels.push(c);
    }
    if let (Some(selected), Some(flag), Some(rls)) = (
        column(s, "selected_mass"),
        column(s, "mass_selected"),
        column(s, "rls_mass"),
    ) {
        let mut c = Channel::from_spec(spec(schema::ESTIMATE_MASS));
        for k in (0..frames).step_by(10) {
            c.push(time(k), &[selected[k], flag[k], rls[k]]);
        }
        rec.channels.push(c);
    }
    rec.metadata.insert(
        "drivebench.replay".to_string(),
        BTreeMap::from([
            ("pipeline".to_string(), s.pipeline.name().to_string()),
            ("calibration".to_string(), calibration.display().to_string()),
            (
                "calibration_hash".to_string(),
                s.header.calibration_hash.clone(),
            ),
            ("trace_hash".to_string(), s.header.trace_hash.clone()),
            (
                "recording_hash".to_string(),
                s.header.recording_hash.clone(),
            ),
            (
                "tool".to_string(),
                format!("drivebench {}", env!("CARGO_PKG_VERSION")),
            ),
        ]),
    );
    rec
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
