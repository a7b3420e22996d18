//! One replay session, host side: a recording, a pipeline and a calibration
//! in; the fixed-point run, its twin and the summary out. `replay`, `check`,
//! `bless`, `add` and `profile` all start here.

pub mod estimates;
#[cfg(feature = "parquet")]
pub mod frames_parquet;
pub mod stream;

use std::path::{Path, PathBuf};

use crate::calibration::loader::LoadError;
use crate::cpu::{Budget, CostTable, Cpu};
use crate::design::calibration::{Calibration, CalibrationError};
use crate::firmware::frame::Field;
use crate::firmware::pipeline::PipelineKind;
use crate::golden::provenance::MadeFrom;
use crate::golden::trace_file::{
    fnv1a, trace_hash, FieldHeader, HashKind, TraceHeader, OLDEST_TRUSTED_SCHEMA, TRACE_SCHEMA,
};
use crate::recording::mapped::Mapped;
use crate::replay::drive::{self, Conversions, Drive, DriveError, Measured};
use crate::replay::drive_stream::{self, FrameBlock, Shape};
use crate::replay::{run_fixed, run_twin, FixedRun, Trace};
use crate::session::stream::{blocks_of, StreamOf};
use crate::summary::Summary;

/// Why a session could not run.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    Drive(#[from] DriveError),
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    #[error("{file}: {source}")]
    Load {
        file: PathBuf,
        #[source]
        source: LoadError,
    },
}

/// A full session: the run, its twin and its summary.
#[derive(Debug, Clone)]
pub struct Session {
    pub pipeline: PipelineKind,
    pub drive: Drive,
    pub calibration: Calibration,
    pub fixed: FixedRun,
    pub twin: Trace<f64>,
    pub header: TraceHeader,
    pub summary: Summary,
}

/// What the gate needs of a replay: the fixed-point run and its header.
#[derive(Debug, Clone)]
pub struct GateRun {
    pub fixed: FixedRun,
    pub header: TraceHeader,
}

/// The identity of a calibration: a hash of its raw integers.
pub fn calibration_hash(cal: &Calibration) -> String {
    let mut bytes = Vec::new();
    for (name, entry) in cal.entries() {
        bytes.extend_from_slice(name.as_bytes());
        match entry {
            crate::design::calibration::Entry::Scalar(s) => {
                bytes.extend_from_slice(&s.raw.to_le_bytes())
            }
            crate::design::calibration::Entry::Matrix(m) => {
                for v in m.raw.iter().flatten() {
                    bytes.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
    }
    format!("{:016x}", fnv1a(bytes))
}

pub use crate::recording::content_hash as recording_hash;

/// [`recording_hash`] of a file's bytes, read a chunk at a time (the
/// page cache holds them, not the process).
pub fn recording_hash_of_file(file: &Path) -> std::io::Result<String> {
    let now = HashKind::of_recording_hash(TRACE_SCHEMA);
    let mut hashes = recording_hashes_of_file(file, &[now])?;
    Ok(hashes.remove(0))
}

/// A file's recording hashes of each kind in `kinds` (a golden of an older
/// schema records another kind: [`HashKind::of_recording_hash`]), in one
/// pass over its bytes, read a chunk at a time.
pub fn recording_hashes_of_file(file: &Path, kinds: &[HashKind]) -> std::io::Result<Vec<String>> {
    use std::io::Read;
    let mut f = std::fs::File::open(file)?;
    let mut hashers: Vec<_> = kinds.iter().map(|k| k.hasher()).collect();
    let mut chunk = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut chunk)?;
        if n == 0 {
            return Ok(hashers.iter().map(|h| h.hex()).collect());
        }
        for h in &mut hashers {
            h.write_bytes(&chunk[..n]);
        }
    }
}

/// The run's header as a golden of another schema records its recording
/// hash ([`HashKind::of_recording_hash`]), for comparing the two: the
/// run's own header when the kinds agree or the golden's schema is not one
/// `check` trusts (that is the error then), else a copy with the hash of
/// the golden's kind (`hash_of` computes it; `None` when the recording
/// cannot be read, which leaves the run's hash, and so a difference).
pub fn comparable_header<'h>(
    golden: &TraceHeader,
    run: &'h TraceHeader,
    hash_of: impl FnOnce(HashKind) -> Option<String>,
) -> std::borrow::Cow<'h, TraceHeader> {
    let want = HashKind::of_recording_hash(golden.schema);
    let trusted = (OLDEST_TRUSTED_SCHEMA..=TRACE_SCHEMA).contains(&golden.schema);
    if !trusted || want == HashKind::of_recording_hash(run.schema) {
        return std::borrow::Cow::Borrowed(run);
    }
    match hash_of(want) {
        Some(h) => {
            let mut same_kind = run.clone();
            same_kind.recording_hash = h;
            std::borrow::Cow::Owned(same_kind)
        }
        None => std::borrow::Cow::Borrowed(run),
    }
}

/// The name a recording goes by: its file stem.
pub fn recording_name(file: &Path) -> String {
    file.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Replays `recording` through `pipeline` with `calibration`, in full.
pub fn run(
    recording: &Path,
    pipeline: PipelineKind,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
) -> Result<Session, SessionError> {
    let cal = Calibration::load(calibration)?;
    let drive = load_drive(recording, &cal)?;
    let r = ReplayOf {
        drive: &drive,
        recording,
        pipeline,
        cal: &cal,
        calibration,
        costs,
        budget,
    }
    .full()?;
    Ok(Session {
        pipeline,
        drive,
        calibration: cal,
        fixed: r.fixed,
        twin: r.twin,
        header: r.header,
        summary: r.summary,
    })
}

/// Replays `recording` as [`run`] does and gives its summary, streamed
/// from end to end: the recording decoded chunk by chunk into blocks of
/// frames ([`drive_stream`]), the frames through the fixed point and the
/// twin into the summary ([`StreamOf`]), each stage on its own thread. The
/// errors are [`run`]'s, in the same order. The file is mapped, its pages
/// given back as the reader passes them ([`Mapped`]): memory holds a few
/// chunks and blocks, not the drive.
pub fn summarise(
    recording: &Path,
    pipeline: PipelineKind,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
) -> Result<Summary, SessionError> {
    Ok(stream(recording, pipeline, calibration, costs, budget, false)?.summary)
}

/// [`summarise`], giving the CPU that ran the replay too (its ledger and
/// events: what `profile` reports); `history`: the ledger counts the
/// frames by cycles (a few KB whatever the drive's length, for the
/// percentiles).
pub fn stream(
    recording: &Path,
    pipeline: PipelineKind,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
    history: bool,
) -> Result<crate::session::stream::Streamed, SessionError> {
    let sinks = Sinks {
        rows: |_: &[Field], _: &[i32]| {},
        frames: |_: &FrameBlock| {},
    };
    Ok(stream_of(
        recording,
        pipeline,
        calibration,
        costs,
        budget,
        history,
        sinks,
    )?
    .0)
}

/// What a streamed replay hands on as it runs: `rows`, the fixed-point
/// rows a block at a time in frame order (row-major, with the trace's
/// fields); `frames`, each block of the recording's frames (inputs, truth,
/// measurements) before the stages see it, on the decoding thread.
#[derive(Debug, Clone, Copy)]
pub struct Sinks<R, F> {
    pub rows: R,
    pub frames: F,
}

/// [`stream`] with `sinks` fed as the replay runs, giving its trace header
/// too (the recording hashed in a second pass over the file, a chunk at a
/// time): what the writers of `replay -o` and `replay --html` need, in
/// memory independent of the drive's length. The errors are [`run`]'s
/// (the recording's error text is the whole reading's, mid-file included:
/// [`drive_stream`]); on one the sinks have seen the frames before it only.
pub fn stream_with(
    recording: &Path,
    pipeline: PipelineKind,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
    history: bool,
    sinks: Sinks<impl FnMut(&[Field], &[i32]), impl FnMut(&FrameBlock) + Send>,
) -> Result<StreamedReplay, SessionError> {
    let (s, cal) = stream_of(
        recording,
        pipeline,
        calibration,
        costs,
        budget,
        history,
        sinks,
    )?;
    let hash = recording_hash_of_file(recording).map_err(|source| DriveError::Read {
        file: recording.display().to_string(),
        source,
    })?;
    Ok(HeaderOf {
        recording,
        recording_hash: &hash,
        pipeline,
        cal: &cal,
        calibration,
        costs,
    }
    .replayed(s))
}

/// [`stream_with`] without the header, giving the calibration it loaded.
fn stream_of(
    recording: &Path,
    pipeline: PipelineKind,
    calibration: &Path,
    costs: &CostTable,
    budget: Budget,
    history: bool,
    sinks: Sinks<impl FnMut(&[Field], &[i32]), impl FnMut(&FrameBlock) + Send>,
) -> Result<(crate::session::stream::Streamed, Calibration), SessionError> {
    let Sinks {
        rows,
        frames: mut tap,
    } = sinks;
    let cal = Calibration::load(calibration)?;
    let mapped = Mapped::open(recording).map_err(|source| DriveError::Read {
        file: recording.display().to_string(),
        source,
    })?;
    let bytes = mapped.bytes();
    let shape = Shape::of(bytes);
    let conv = conversions(&cal);
    let streamed = StreamOf {
        pipeline,
        cal: &cal,
        costs,
        budget,
        truth: shape.truth,
        measured: Some(Measured {
            motor_rpm: Vec::new(),
            vehicle_rpm: shape.wheel.then(Vec::new),
        }),
        history,
    }
    .run(
        &recording_name(recording),
        |out| {
            let release = |a, b| mapped.release(a, b);
            let mut tapped = |block: FrameBlock| {
                tap(&block);
                out(block)
            };
            drive_stream::stream_frames(bytes, &release, recording, conv, &mut tapped)
        },
        rows,
    )?;
    let streamed = streamed.map_err(|source| SessionError::Load {
        file: calibration.to_path_buf(),
        source,
    })?;
    Ok((streamed, cal))
}

/// What [`ReplayOf::full`] gives: a [`Session`] without the drive and the
/// calibration it was given.
#[derive(Debug, Clone)]
pub struct Replayed {
    pub fixed: FixedRun,
    pub twin: Trace<f64>,
    pub header: TraceHeader,
    pub summary: Summary,
}

/// One replay to make: a drive already read, through `pipeline` with `cal`
/// (read from the file `calibration`), priced by `costs` against `budget`.
/// `cal` must be the calibration the drive was read with, or one with the
/// same `units` (the truth's conversions), so that several pipelines can
/// share one decoding (`check`, `bless`, `add`).
#[derive(Debug, Clone, Copy)]
pub struct ReplayOf<'a> {
    pub drive: &'a Drive,
    pub recording: &'a Path,
    pub pipeline: PipelineKind,
    pub cal: &'a Calibration,
    pub calibration: &'a Path,
    pub costs: &'a CostTable,
    pub budget: Budget,
}

impl ReplayOf<'_> {
    /// The fixed-point replay and its trace header: what the gate judges.
    pub fn gate(&self) -> Result<GateRun, SessionError> {
        let fixed = self.fixed()?;
        let hash = trace_hash(&fixed.trace.values);
        Ok(GateRun {
            header: self.header_of(&fixed, hash),
            fixed,
        })
    }

    /// The full replay: fixed point, twin, header and summary.
    pub fn full(&self) -> Result<Replayed, SessionError> {
        let Self {
            drive,
            recording,
            pipeline,
            cal,
            ..
        } = *self;
        // the fixed-point run and the twin are independent: one on each
        // core; then the trace hash (byte-serial FNV) beside the summary
        let (fixed, twin) = std::thread::scope(|s| {
            let twin = s.spawn(|| run_twin(cal, pipeline, &drive.inputs));
            let fixed = self.fixed();
            (fixed, twin.join().expect("the twin does not panic"))
        });
        let (fixed, twin) = (fixed?, twin.map_err(|e| self.load_error(e))?);
        let (hash, mut summary) = std::thread::scope(|s| {
            let hash = s.spawn(|| trace_hash(&fixed.trace.values));
            let summary = Summary::new(
                &recording_name(recording),
                pipeline.name(),
                &fixed,
                &twin,
                drive.truth.as_ref(),
                Some(&drive.measured),
                String::new(),
            );
            (hash.join().expect("hashing does not panic"), summary)
        });
        summary.trace_hash = hash.clone();
        Ok(Replayed {
            header: self.header_of(&fixed, hash),
            fixed,
            twin,
            summary,
        })
    }

    /// The replay streamed ([`crate::session::stream`]): the summary and the header
    /// without keeping a trace; `each_block` sees the fixed-point rows a
    /// block at a time (`history`: count the frames by cycles).
    pub fn streamed(
        &self,
        history: bool,
        each_block: impl FnMut(&[Field], &[i32]),
    ) -> Result<StreamedReplay, SessionError> {
        let drive = self.drive;
        let s = StreamOf {
            pipeline: self.pipeline,
            cal: self.cal,
            costs: self.costs,
            budget: self.budget,
            truth: drive.truth.is_some(),
            measured: Some(drive.measured.clone()),
            history,
        }
        .run(
            &recording_name(self.recording),
            |out| {
                blocks_of(drive, out);
                Ok::<(), std::convert::Infallible>(())
            },
            each_block,
        )
        .unwrap_or_else(|e| match e {})
        .map_err(|e| self.load_error(e))?;
        Ok(self.header_of_run().replayed(s))
    }

    fn fixed(&self) -> Result<FixedRun, SessionError> {
        run_fixed(
            self.cal,
            self.pipeline,
            &self.drive.inputs,
            self.costs,
            self.budget,
        )
        .map_err(|e| self.load_error(e))
    }

    fn load_error(&self, source: LoadError) -> SessionError {
        SessionError::Load {
            file: self.calibration.to_path_buf(),
            source,
        }
    }

    /// The trace header of a run whose values hash to `trace_hash`.
    fn header_of(&self, fixed: &FixedRun, trace_hash: String) -> TraceHeader {
        let t = &fixed.trace;
        self.header(
            &t.fields,
            t.frames(),
            fixed.cpu.events().total(),
            trace_hash,
        )
    }

    /// The trace header of `frames` frames of `fields` whose values hash to
    /// `trace_hash`, with `events` events, and what it was made from.
    fn header(
        &self,
        fields: &[Field],
        frames: usize,
        events: u64,
        trace_hash: String,
    ) -> TraceHeader {
        self.header_of_run()
            .header(fields, frames, events, trace_hash)
    }

    /// What the trace header says of this replay besides its trace.
    fn header_of_run(&self) -> HeaderOf<'_> {
        HeaderOf {
            recording: self.recording,
            recording_hash: &self.drive.recording_hash,
            pipeline: self.pipeline,
            cal: self.cal,
            calibration: self.calibration,
            costs: self.costs,
        }
    }
}

/// What a trace header says of a replay besides its trace: the recording
/// (its file and content hash), the pipeline, the calibration (parsed, and
/// its file) and the cost table. For a replay that holds no [`Drive`]
/// (`check` streamed).
#[derive(Debug, Clone, Copy)]
pub struct HeaderOf<'a> {
    pub recording: &'a Path,
    pub recording_hash: &'a str,
    pub pipeline: PipelineKind,
    pub cal: &'a Calibration,
    pub calibration: &'a Path,
    pub costs: &'a CostTable,
}

impl HeaderOf<'_> {
    /// The trace header of `frames` frames of `fields` whose values hash to
    /// `trace_hash`, with `events` events.
    pub fn header(
        &self,
        fields: &[Field],
        frames: usize,
        events: u64,
        trace_hash: String,
    ) -> TraceHeader {
        TraceHeader {
            schema: TRACE_SCHEMA,
            recording: recording_name(self.recording),
            recording_hash: self.recording_hash.to_string(),
            pipeline: self.pipeline.name().to_string(),
            frames: frames as u64,
            fields: fields.iter().map(FieldHeader::of).collect(),
            trace_hash,
            calibration_hash: calibration_hash(self.cal),
            events,
            made_from: Some(MadeFrom::of(self.cal, self.calibration, self.costs)),
        }
    }

    /// A streamed replay's results with their trace header.
    pub fn replayed(&self, s: crate::session::stream::Streamed) -> StreamedReplay {
        let header = self.header(
            &s.fields,
            s.summary.frames,
            s.cpu.events().total(),
            s.summary.trace_hash.clone(),
        );
        StreamedReplay {
            cpu: s.cpu,
            header,
            summary: s.summary,
        }
    }
}

/// What [`ReplayOf::streamed`] gives: the CPU that ran the replay (ledger
/// and events), the trace header and the summary.
#[derive(Debug)]
pub struct StreamedReplay {
    pub cpu: Cpu,
    pub header: TraceHeader,
    pub summary: Summary,
}

/// The conversions a calibration gives a drive's truth: two calibrations
/// with the same can share one reading of a recording.
pub fn conversions(cal: &Calibration) -> Conversions {
    Conversions {
        motor_rpm_per_vehicle_mps: cal.units.motor_rpm_per_vehicle_mps,
    }
}

/// Reads a recording, with the unit conversions of `cal` for its truth.
pub fn load_drive(recording: &Path, cal: &Calibration) -> Result<Drive, SessionError> {
    Ok(drive::load(recording, conversions(cal))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A replay streamed with sinks hands them the whole replay's rows and
    /// the drive's frames, and gives its header, summary and frame cycles.
    #[test]
    fn stream_with_gives_the_whole_replay() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let recording = root.join("recordings/gradient_5deg_10m.mcap");
        let calibration = root.join("calibrations/kf5-thesis.toml");
        let (costs, budget) = (CostTable::shipped(), Budget::THESIS);
        let pipeline = PipelineKind::Kf5Rls;
        let whole = run(&recording, pipeline, &calibration, &costs, budget).unwrap();
        let (mut rows, mut frames, mut truth) = (Vec::new(), 0, 0);
        let sinks = Sinks {
            rows: |_: &[Field], r: &[i32]| rows.extend_from_slice(r),
            frames: |b: &FrameBlock| {
                frames += b.inputs.len();
                truth += b.truth.as_ref().map_or(0, Vec::len);
            },
        };
        let s = stream_with(
            &recording,
            pipeline,
            &calibration,
            &costs,
            budget,
            true,
            sinks,
        )
        .unwrap();
        assert_eq!(s.header, whole.header);
        assert_eq!(s.summary, whole.summary);
        assert!(rows == whole.fixed.trace.values);
        assert_eq!(frames, whole.drive.inputs.frames.len());
        assert_eq!(truth, whole.drive.truth.as_ref().unwrap().motor_rpm.len());
        assert_eq!(
            s.cpu.ledger().cycle_histogram(),
            whole.fixed.cpu.ledger().cycle_histogram()
        );
    }
}
