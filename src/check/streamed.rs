//! The gate streamed: the cases of one recording judged while it is
//! decoded, in memory independent of its length. The recording is decoded
//! once, chunk by chunk into blocks of frames ([`drive_stream`]), on one
//! thread; each case replays the blocks on its own thread, hashing its
//! trace and comparing it with its golden a block at a time
//! ([`GoldenBlocks`]), the drift of a block that differs accumulated as it
//! comes ([`DriftStream`]: first frame outside tolerance, largest
//! difference, frames affected, per field); the recording's content hash is
//! read on another.
//!
//! A case is judged here when its replay runs and its golden is missing or
//! streams whole (checksum, layout, every column's length and the values'
//! trace hash holding as [`trace_file::read`] verifies them): its verdict
//! and causes are then those the whole-trace path ([`super::judge`]) gives,
//! from the same [`Judged::verdict`]. A golden that exists but does not
//! open is reported with [`trace_file::read`]'s error. Anything else (a
//! replay or a recording that fails, a golden whose columns or hash turn
//! out wrong, a golden `read` accepts but the stream refuses) is left to
//! the whole-trace path, which reports it exactly as before.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;

use super::{Calibrations, Gate, Judged, Verdict, FRAME_PERIOD_S};
use crate::corpus::{Case, Corpus};
use crate::cpu::Cpu;
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::golden::compare::{DriftStream, Tolerances};
use crate::golden::provenance::Cause;
use crate::golden::trace_file::{
    self, FieldHeader, GoldenBlocks, GoldenHead, HashKind, Hasher, TraceHeader, TraceWriter, Xxh3,
    TRACE_SCHEMA,
};
use crate::recording::mapped::Mapped;
use crate::replay::drive::{Conversions, DriveError};
use crate::replay::drive_stream;
use crate::replay::drive_stream::{FrameBlock, BLOCK_FRAMES};
use crate::replay::{replay_cpu, stream_fixed, FrameSink, RawFrameInputs};
use crate::session::stream::DEPTH;
use crate::session::{self, HeaderOf};

/// A case's golden as the streamed gate finds it.
enum GoldenOf {
    /// Opened, to stream past the replay.
    Blocks(Box<GoldenBlocks>),
    /// Its header and checksum, its columns left compressed: judged by its
    /// trace hash (the first pass, but with `--verify-golden`).
    Head(Box<GoldenHead>),
    /// No file: the case's error once its replay runs.
    Missing,
    /// A file that does not open whole: [`trace_file::read`]'s error.
    Unopened,
}

/// A case ready to stream: its calibration (parsed, and its file) and its
/// golden.
struct Ready<'a> {
    cal: &'a Calibration,
    cal_file: PathBuf,
    golden: GoldenOf,
}

/// What one case's replay gave.
struct Replayed {
    cpu: Cpu,
    fields: Vec<Field>,
    frames: usize,
    /// Its trace hash.
    hash: Xxh3,
    /// The golden's header and the drift accumulated, when it streamed
    /// whole.
    golden: Option<(TraceHeader, DriftStream)>,
    cal_file: PathBuf,
}

/// One case's verdict and causes, as [`super::judge`] gives them.
pub(super) type Judgement = (Verdict, Vec<Cause>);

/// The verdict of each case of `recording` judged streaming; `None` for
/// every other (the whole-trace path judges it).
///
/// Unless `gate.verify_golden`, each case is judged first by its trace
/// hash: a golden whose checksum and layout hold, whose fields and frame
/// count are the replay's and whose header's `trace_hash` is the replay's
/// has the replay's values (XXH3-64: a difference that keeps the hash is a
/// collision, 2^-64), and its columns are never decompressed. The cases
/// whose hash differs (a drift), or whose shape does, are replayed again
/// with their goldens streamed past the replay as `--verify-golden` does
/// for every case: the drift table is the same, at the cost of a second
/// decoding of the recording for them. What the first pass does not read
/// is whether a golden's values are its own header's hash (a file
/// hand-edited with its checksum restated): `--verify-golden`, `bless` and
/// the whole-trace path verify that.
pub(super) fn judged(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
    cals: &Calibrations,
) -> Vec<Option<Judgement>> {
    let (mut verdicts, again) =
        judged_pass(corpus, recording, cases, gate, cals, !gate.verify_golden);
    if !again.is_empty() {
        let group: Vec<&Case> = again.iter().map(|&i| cases[i]).collect();
        let (redone, _) = judged_pass(corpus, recording, &group, gate, cals, false);
        for (i, v) in again.into_iter().zip(redone) {
            verdicts[i] = v;
        }
    }
    verdicts
}

/// One pass of [`judged`], by trace hash when `by_hash`; with the verdicts,
/// the indices of the cases the hash could not judge.
fn judged_pass(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
    cals: &Calibrations,
    by_hash: bool,
) -> (Vec<Option<Judgement>>, Vec<usize>) {
    let mut verdicts = vec![None; cases.len()];
    let mut again = Vec::new();
    let Ok(file) = corpus.recording_path(recording) else {
        return (verdicts, again);
    };
    let ready: Vec<Option<Ready>> = cases
        .iter()
        .map(|case| {
            let cal_file = corpus.calibration_path(case.pipeline);
            let cal = cals.get(&cal_file).ok()?;
            let golden_file = corpus.trace_path(case);
            let golden = if !golden_file.exists() {
                GoldenOf::Missing
            } else if by_hash {
                GoldenHead::open(&golden_file)
                    .map_or(GoldenOf::Unopened, |g| GoldenOf::Head(Box::new(g)))
            } else {
                GoldenBlocks::open(&golden_file)
                    .map_or(GoldenOf::Unopened, |g| GoldenOf::Blocks(Box::new(g)))
            };
            Some(Ready {
                cal,
                cal_file,
                golden,
            })
        })
        .collect();
    let Some(conv) = ready
        .iter()
        .flatten()
        .next()
        .map(|r| session::conversions(r.cal))
    else {
        return (verdicts, again);
    };
    let Ok(mapped) = Mapped::open(&file) else {
        return (verdicts, again);
    };
    // the recording hash of this drivebench's kind, and of each kind the
    // goldens record (FNV before schema 5)
    let mut kinds = vec![HashKind::of_recording_hash(TRACE_SCHEMA)];
    for r in ready.iter().flatten() {
        let header = match &r.golden {
            GoldenOf::Blocks(g) => Some(g.header()),
            GoldenOf::Head(g) => Some(g.header()),
            GoldenOf::Missing | GoldenOf::Unopened => None,
        };
        if let Some(header) = header {
            let kind = HashKind::of_recording_hash(header.schema);
            if !kinds.contains(&kind) {
                kinds.push(kind);
            }
        }
    }
    let (hash, replayed) = std::thread::scope(|s| {
        let hash = s.spawn(|| session::recording_hashes_of_file(&file, &kinds));
        let mut senders = Vec::new();
        let runs: Vec<_> = ready
            .into_iter()
            .zip(cases)
            .map(|(ready, case)| {
                let ready = ready?;
                let (tx, rx) = sync_channel::<Arc<FrameBlock>>(DEPTH);
                senders.push(tx);
                Some(s.spawn(move || replay_judging(case, ready, gate, rx)))
            })
            .collect();
        let decoded = send_blocks(&mapped, &file, conv, senders);
        let replayed: Vec<Option<Run>> = runs
            .into_iter()
            .map(|run| Some(run?.join().expect("a streamed case does not panic")))
            .collect();
        let hash = hash.join().expect("hashing does not panic");
        (hash.ok().filter(|_| decoded.is_ok()), replayed)
    });
    let Some(recording_hashes) = hash else {
        return (verdicts, again);
    };
    let hash_of = |kind| {
        let at = kinds.iter().position(|&k| k == kind)?;
        Some(recording_hashes[at].clone())
    };
    for (i, ((verdict, r), case)) in verdicts.iter_mut().zip(replayed).zip(cases).enumerate() {
        let r = match r {
            Some(Run::Judged(r)) => r,
            Some(Run::Again) => {
                again.push(i);
                continue;
            }
            Some(Run::Whole) | None => continue,
        };
        let Ok(cal) = cals.get(&r.cal_file) else {
            continue;
        };
        let header = HeaderOf {
            recording: &file,
            recording_hash: &recording_hashes[0],
            pipeline: case.pipeline,
            cal,
            calibration: &r.cal_file,
            costs: &gate.costs,
        }
        .header(&r.fields, r.frames, r.cpu.events().total(), r.hash.hex());
        let golden_file = corpus.trace_path(case);
        *verdict = match r.golden {
            Some((golden, drift)) => {
                let judged = Judged {
                    golden_file: &golden_file,
                    recording_file: &file,
                    golden: &golden,
                    run: &header,
                    cpu: &r.cpu,
                };
                Some(judged.verdict(gate, hash_of, || drift.finish(&golden, &header)))
            }
            None if !golden_file.exists() => Some((
                Verdict::golden_error(format!(
                    "{}: no golden trace yet: review the replay and run `drivebench bless {} --accept`",
                    golden_file.display(),
                    header.recording,
                )),
                Vec::new(),
            )),
            // a golden that does not open whole: `read`'s error, or the
            // whole-trace path when `read` takes it
            None => trace_file::read(&golden_file)
                .err()
                .map(|e| (Verdict::golden_error(e.to_string()), Vec::new())),
        };
    }
    (verdicts, again)
}

/// Decodes the recording `file` (`mapped`) once, each block of its frames
/// to every case still taking them; on while any is.
fn send_blocks(
    mapped: &Mapped,
    file: &Path,
    conv: Conversions,
    senders: Vec<SyncSender<Arc<FrameBlock>>>,
) -> Result<(), DriveError> {
    let release = |a, b| mapped.release(a, b);
    // the cases compare the firmware's states: no truth, no measurements
    let wants = drive_stream::Wants::INPUTS;
    drive_stream::stream_frames_wanting(mapped.bytes(), &release, file, conv, wants, &mut |block| {
        let block = Arc::new(block);
        let mut any = false;
        for tx in &senders {
            any |= tx.send(block.clone()).is_ok();
        }
        any
    })
    .map(|_| ())
}

/// The frames of the blocks a case's channel brings, one by one; no block
/// more once `stop` is set.
struct BlockFrames<'s> {
    rx: Receiver<Arc<FrameBlock>>,
    block: Option<Arc<FrameBlock>>,
    /// The next frame's index in `block`.
    at: usize,
    stop: Option<&'s Cell<bool>>,
}

impl<'s> BlockFrames<'s> {
    fn new(rx: Receiver<Arc<FrameBlock>>, stop: Option<&'s Cell<bool>>) -> BlockFrames<'s> {
        BlockFrames {
            rx,
            block: None,
            at: 0,
            stop,
        }
    }
}

impl Iterator for BlockFrames<'_> {
    type Item = RawFrameInputs;

    #[inline]
    fn next(&mut self) -> Option<RawFrameInputs> {
        loop {
            if let Some(f) = self.block.as_ref().and_then(|b| b.inputs.get(self.at)) {
                self.at += 1;
                return Some(*f);
            }
            // the block passed is let go before the next is waited for
            self.block = None;
            if self.stop.is_some_and(Cell::get) {
                return None;
            }
            self.block = Some(self.rx.recv().ok()?);
            self.at = 0;
        }
    }
}

/// A case's trace replayed for `bless`, spilled and ready to write
/// ([`TraceWriter::finish`] with its header).
#[derive(Debug)]
pub struct Written {
    pub header: TraceHeader,
    pub wraps: u64,
    pub writer: TraceWriter,
}

/// Replays the cases of `recording`, decoding it once and streaming each
/// case's trace into a [`TraceWriter`] as it is made (nothing of the drive
/// or the traces held); results in the order of `cases`, an error as its
/// text. An error opening the recording is the whole group's.
pub fn replay_writing(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
) -> Result<Vec<Result<Written, String>>, String> {
    let text = |e: &dyn std::error::Error| crate::util::error_text::error_chain(e);
    let file = corpus.recording_path(recording).map_err(|e| text(&e))?;
    let cals = Calibrations::load(corpus, cases.iter().copied());
    let cal_of = |case: &Case| {
        let cal_file = corpus.calibration_path(case.pipeline);
        cals.get(&cal_file).map(|cal| (cal_file, cal))
    };
    let Some(conv) = cases
        .iter()
        .find_map(|c| cal_of(c).ok())
        .map(|(_, cal)| session::conversions(cal))
    else {
        // no calibration loads: each case its own error
        return Ok(cases
            .iter()
            .map(|c| cal_of(c).and_then(|_| Err(String::new())))
            .collect());
    };
    let mapped = Mapped::open(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let dir = corpus.root.clone();
    std::thread::scope(|s| {
        let hash = s.spawn(|| session::recording_hash_of_file(&file));
        let mut senders = Vec::new();
        let runs: Vec<_> = cases
            .iter()
            .map(|case| {
                let (cal_file, cal) = cal_of(case)?;
                let (tx, rx) = sync_channel::<Arc<FrameBlock>>(DEPTH);
                senders.push(tx);
                let dir = &dir;
                Ok::<_, String>(s.spawn(move || {
                    let frames = BlockFrames::new(rx, None);
                    let mut sink = Spill {
                        dir,
                        writer: None,
                        hash: Xxh3::new(),
                        frames: 0,
                    };
                    let mut cpu = replay_cpu(&gate.costs, false);
                    let fields =
                        stream_fixed(&mut cpu, cal, case.pipeline, frames, gate.budget, &mut sink)
                            .map_err(|e| {
                                text(&session::SessionError::Load {
                                    file: cal_file.clone(),
                                    source: e,
                                })
                            })?;
                    let writer = match sink.writer {
                        Some(w) => w.map_err(|e| format!("{}: {e}", dir.display()))?,
                        None => TraceWriter::new(0, dir).map_err(|e| e.to_string())?,
                    };
                    Ok((cal_file, cal, fields, sink.hash, sink.frames, cpu, writer))
                }))
            })
            .collect();
        let decoded = send_blocks(&mapped, &file, conv, senders);
        let runs: Vec<Result<_, String>> = runs
            .into_iter()
            .map(|r| r?.join().expect("a streamed case does not panic"))
            .collect();
        let hash = hash.join().expect("hashing does not panic");
        decoded.map_err(|e| text(&session::SessionError::from(e)))?;
        let recording_hash = hash.map_err(|e| format!("{}: {e}", file.display()))?;
        Ok(runs
            .into_iter()
            .zip(cases)
            .map(|(run, case)| {
                let (cal_file, cal, fields, hash, frames, cpu, writer) = run?;
                let header = HeaderOf {
                    recording: &file,
                    recording_hash: &recording_hash,
                    pipeline: case.pipeline,
                    cal,
                    calibration: &cal_file,
                    costs: &gate.costs,
                }
                .header(&fields, frames, cpu.events().total(), hash.hex());
                Ok(Written {
                    header,
                    wraps: cpu.events().wraps(),
                    writer,
                })
            })
            .collect())
    })
}

/// The fixed-point rows into the trace hash and a [`TraceWriter`] (made
/// once the fields are known; its error kept for the end).
struct Spill<'d> {
    dir: &'d Path,
    writer: Option<std::io::Result<TraceWriter>>,
    hash: Xxh3,
    frames: usize,
}

impl FrameSink<i32> for Spill<'_> {
    fn fields(&mut self, fields: &[Field]) {
        self.writer = Some(TraceWriter::new(fields.len(), self.dir));
    }

    #[inline]
    fn row(&mut self, row: &[i32]) {
        self.frames += 1;
        self.hash.write_i32s(row);
        if let Some(Ok(w)) = &mut self.writer {
            if let Err(e) = w.rows(row) {
                self.writer = Some(Err(e));
            }
        }
    }
}

/// How one case's streamed replay ended.
enum Run {
    Judged(Box<Replayed>),
    /// Its golden's trace hash or shape is not the replay's: replayed again
    /// with the golden's columns streamed past it.
    Again,
    /// The replay failed, or the golden turned out not to hold what its
    /// header says: the whole-trace path reports either.
    Whole,
}

/// Replays one case's blocks as they come, its trace hashed and, when its
/// golden opened, compared with it a block at a time (its columns
/// streamed, or its trace hash alone: [`GoldenOf::Head`]), the drift
/// accumulated.
fn replay_judging(case: &Case, ready: Ready, gate: &Gate, rx: Receiver<Arc<FrameBlock>>) -> Run {
    let by_hash = matches!(ready.golden, GoldenOf::Head(_));
    match replay_streaming(case, ready, gate, rx) {
        Some(r) => Run::Judged(Box::new(r)),
        None if by_hash => Run::Again,
        None => Run::Whole,
    }
}

/// [`replay_judging`]: `None` when the replay fails or the golden turns out
/// not to hold what its header says (or, judged by hash, not to be the
/// replay's).
fn replay_streaming(
    case: &Case,
    ready: Ready,
    gate: &Gate,
    rx: Receiver<Arc<FrameBlock>>,
) -> Option<Replayed> {
    let Ready {
        cal,
        cal_file,
        golden,
    } = ready;
    let broken = Cell::new(false);
    let frames = BlockFrames::new(rx, Some(&broken));
    let against = match golden {
        GoldenOf::Blocks(g) => Some(Against::new(g.header().clone(), Some(*g))),
        GoldenOf::Head(g) => Some(Against::new(g.header().clone(), None)),
        GoldenOf::Missing | GoldenOf::Unopened => None,
    };
    let mut sink = Compare {
        against,
        tolerances: &gate.tolerances,
        width: 0,
        block: Vec::new(),
        bytes: Vec::new(),
        frames: 0,
        hash: Xxh3::new(),
        broken: &broken,
    };
    let mut cpu = replay_cpu(&gate.costs, false);
    let fields = stream_fixed(&mut cpu, cal, case.pipeline, frames, gate.budget, &mut sink).ok()?;
    sink.flush();
    let golden = match sink.against {
        Some(a) => Some(
            a.finish(&sink.hash, sink.frames)
                .filter(|_| !broken.get())?,
        ),
        None => None,
    };
    Some(Replayed {
        cpu,
        fields,
        frames: sink.frames,
        hash: sink.hash,
        golden,
        cal_file,
    })
}

/// A golden streamed past a replay: its rows compared with the replay's,
/// hashed (of its schema's kind, to verify it as [`trace_file::read`]
/// does) and the drift accumulated; or, its columns left compressed, its
/// header's trace hash to hold against the replay's at the end.
struct Against {
    /// Its columns, when streamed.
    golden: Option<GoldenBlocks>,
    header: TraceHeader,
    /// Frames of the golden not yet passed.
    left: u64,
    /// The golden's values' trace hash so far.
    hash: Hasher,
    /// Made once the replay's fields are known.
    drift: Option<DriftStream>,
    /// The replay's fields are the golden's.
    same_fields: bool,
    /// The golden's rows of a block that differs.
    rows: Vec<i32>,
}

impl Against {
    fn new(header: TraceHeader, golden: Option<GoldenBlocks>) -> Against {
        Against {
            hash: HashKind::of_schema(header.schema).hasher(),
            left: header.frames,
            header,
            golden,
            drift: None,
            same_fields: false,
            rows: Vec::new(),
        }
    }

    /// The replay's next rows (row-major, `width` fields) against the
    /// golden's; false when the golden cannot give its rows.
    fn next(&mut self, block: &[i32], width: usize) -> bool {
        let Some(drift) = &mut self.drift else {
            return false;
        };
        // the frames both have: a replay longer than its golden is a
        // difference of shape, its frames past the golden's not compared
        let n = (block.len() as u64 / width.max(1) as u64).min(self.left) as usize;
        self.left -= n as u64;
        let now = &block[..n * width];
        let Some(golden) = &mut self.golden else {
            // by hash: the values are the replay's if the hash says so at
            // the end, and the fields must be the same for that
            if !self.same_fields {
                return false;
            }
            drift.same(now);
            return true;
        };
        if self.same_fields {
            match golden.next_compared(now, Some(&mut self.rows)) {
                Some(true) => {
                    self.hash.write_i32s(now);
                    drift.same(now);
                }
                Some(false) => {
                    self.hash.write_i32s(&self.rows);
                    drift.rows(&self.rows, now);
                }
                None => return false,
            }
        } else {
            if !golden.next_rows(n, &mut self.rows) {
                return false;
            }
            self.hash.write_i32s(&self.rows);
            drift.rows(&self.rows, now);
        }
        true
    }

    /// Once the replay (of `frames` frames, hashing to `replay`) has
    /// ended: the golden's frames past it hashed, the golden verified whole
    /// (nothing more in its columns, its trace hash its header's); by
    /// hash, the replay's frame count and trace hash the header's (of this
    /// drivebench's kind: an older schema's FNV hash is verified
    /// streaming); its header and the drift, or `None`.
    fn finish(mut self, replay: &Xxh3, frames: usize) -> Option<(TraceHeader, DriftStream)> {
        let header = self.header;
        match &mut self.golden {
            Some(golden) => {
                while golden.left() > 0 {
                    let n = golden.left().min(BLOCK_FRAMES as u64) as usize;
                    if !golden.next_rows(n, &mut self.rows) {
                        return None;
                    }
                    self.hash.write_i32s(&self.rows);
                }
                let whole = golden.at_end() && self.hash.hex() == header.trace_hash;
                whole.then_some(())?;
            }
            None => {
                let same = self.left == 0
                    && header.frames == frames as u64
                    && HashKind::of_schema(header.schema) == HashKind::of_schema(TRACE_SCHEMA)
                    && replay.hex() == header.trace_hash;
                same.then_some(())?;
            }
        }
        // a replay that stopped before its first frame made no fields
        let drift = self.drift.unwrap_or_else(|| {
            DriftStream::new(&header.fields, &[], &Tolerances::default(), FRAME_PERIOD_S)
        });
        Some((header, drift))
    }
}

/// The fixed-point rows, a block at a time into the trace hash (on the
/// case's thread: XXH3 costs less than handing the block to another) and
/// against the golden, the block then filled again.
struct Compare<'c> {
    against: Option<Against>,
    tolerances: &'c Tolerances,
    width: usize,
    block: Vec<i32>,
    /// The block's bytes, to hash (its first `4 × block.len()`).
    bytes: Vec<u8>,
    frames: usize,
    hash: Xxh3,
    /// The golden cannot give what its header says: the rest is not
    /// replayed.
    broken: &'c Cell<bool>,
}

impl Compare<'_> {
    fn flush(&mut self) {
        // the block's little-endian bytes hashed at once: XXH3 consumes a
        // long input in place (fed 256 bytes at a time, as `write_i32s`
        // does, it copies each piece into its buffer first)
        let n = self.block.len() * 4;
        if self.bytes.len() < n {
            self.bytes.resize(n, 0);
        }
        for (b, v) in self.bytes.chunks_exact_mut(4).zip(&self.block) {
            b.copy_from_slice(&v.to_le_bytes());
        }
        self.hash.write_bytes(&self.bytes[..n]);
        if let Some(a) = &mut self.against {
            if !self.broken.get() && !a.next(&self.block, self.width) {
                self.broken.set(true);
            }
        }
        self.block.clear();
    }
}

impl FrameSink<i32> for Compare<'_> {
    fn fields(&mut self, fields: &[Field]) {
        self.width = fields.len();
        self.block = Vec::with_capacity(self.width * BLOCK_FRAMES);
        if let Some(a) = &mut self.against {
            let of: Vec<FieldHeader> = fields.iter().map(FieldHeader::of).collect();
            let golden = &a.header.fields;
            a.same_fields = of == *golden;
            a.drift = Some(DriftStream::new(
                golden,
                &of,
                self.tolerances,
                FRAME_PERIOD_S,
            ));
        }
    }

    #[inline]
    fn row(&mut self, row: &[i32]) {
        self.block.extend_from_slice(row);
        self.frames += 1;
        if self.block.len() >= self.width * BLOCK_FRAMES {
            self.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The streamed gate judges every case of a shipped recording as the
    /// whole-trace path does, and a case streamed against a golden of
    /// other fields (another case's) still gives a drift, of shape.
    #[test]
    fn streamed_verdicts_are_the_whole_paths() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let corpus = Corpus::open(root).unwrap();
        let cases: Vec<Case> = corpus
            .cases()
            .into_iter()
            .filter(|c| c.recording == "reversal_10nm_pos")
            .collect();
        assert!(cases.len() >= 2);
        let mut gate = Gate::for_corpus(&corpus, true).unwrap();
        let group: Vec<&Case> = cases.iter().collect();
        let cals = Calibrations::load(&corpus, cases.iter());
        let whole = super::super::check_with_summaries(&corpus, &cases, &gate, 1);
        // judged by trace hash, and every golden streamed
        for verify in [false, true] {
            gate.verify_golden = verify;
            let streamed = judged(&corpus, "reversal_10nm_pos", &group, &gate, &cals);
            for (s, w) in streamed.iter().zip(&whole) {
                let (verdict, causes) = s.as_ref().expect("judged streaming");
                assert_eq!(verdict, &w.report.verdict, "{}", w.report.case);
                assert_eq!(causes, &w.report.causes, "{}", w.report.case);
            }
        }
        // a golden of other fields: streamed whole, its drift of shape
        let (c, other) = (&cases[0], &cases[1]);
        let ready = Ready {
            cal: cals.get(&corpus.calibration_path(c.pipeline)).unwrap(),
            cal_file: corpus.calibration_path(c.pipeline),
            golden: GoldenOf::Blocks(Box::new(
                GoldenBlocks::open(&corpus.trace_path(other)).unwrap(),
            )),
        };
        let drive =
            session::load_drive(&corpus.recording_path(&c.recording).unwrap(), ready.cal).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        crate::session::stream::blocks_of(&drive, &mut |b| tx.send(Arc::new(b)).is_ok());
        drop(tx);
        let Run::Judged(r) = replay_judging(c, ready, &gate, rx) else {
            panic!("replayed")
        };
        let (golden, _) = r.golden.expect("the other golden streamed whole");
        assert_eq!(golden.pipeline, other.pipeline.name());
    }
}
