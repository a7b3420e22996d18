//! The gate streamed: the cases of one recording judged while it is
//! decoded, in memory independent of its length. The recording is decoded
//! once, chunk by chunk into blocks of frames ([`drive_stream`]), on one
//! thread; each case replays the blocks on its own thread, hashing its
//! trace and comparing it with its golden a block at a time
//! ([`GoldenBlocks`]); the recording's content hash is read on another.
//!
//! Only a pass is decided here: a case whose golden is missing, corrupt or
//! of another shape, whose header or values differ at all, or that is over
//! budget (anything with something to report) is left to the whole-trace
//! path ([`super::judge`]), which reports it exactly as before. A case
//! passes here only when the whole-trace path would pass it with the same
//! report: every header field the same (`header_check` finds nothing),
//! every value the same, and within budget.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;

use super::{budget_verdict, Calibrations, Gate, Verdict};
use crate::corpus::{Case, Corpus};
use crate::cpu::Cpu;
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::golden::header_check;
use crate::golden::trace_file::{
    FieldHeader, Fnv1a, GoldenBlocks, HashKind, TraceHeader, TraceWriter, Xxh3,
};
use crate::recording::mapped::Mapped;
use crate::replay::drive::{Conversions, DriveError};
use crate::replay::drive_stream;
use crate::replay::drive_stream::{FrameBlock, BLOCK_FRAMES};
use crate::replay::{replay_cpu, stream_fixed, FrameSink};
use crate::session::stream::DEPTH;
use crate::session::{self, HeaderOf};

/// A case ready to stream: its calibration (parsed, and its file) and its
/// golden, opened.
struct Ready<'a> {
    cal: &'a Calibration,
    cal_file: PathBuf,
    golden: GoldenBlocks,
}

/// What one case's replay gave, while it matched its golden all along.
struct Matched {
    cpu: Cpu,
    fields: Vec<Field>,
    frames: usize,
    /// Its trace hash.
    hash: LaneHash,
    golden: GoldenBlocks,
    cal_file: PathBuf,
}

/// The pass verdict of each case of `recording` that streams to a pass;
/// `None` for every other (the whole-trace path judges it).
pub(super) fn passes(
    corpus: &Corpus,
    recording: &str,
    cases: &[&Case],
    gate: &Gate,
    cals: &Calibrations,
) -> Vec<Option<Verdict>> {
    let mut verdicts = vec![None; cases.len()];
    let Ok(file) = corpus.recording_path(recording) else {
        return verdicts;
    };
    let ready: Vec<Option<Ready>> = cases
        .iter()
        .map(|case| {
            let cal_file = corpus.calibration_path(case.pipeline);
            let cal = cals.get(&cal_file).ok()?;
            let golden = GoldenBlocks::open(&corpus.trace_path(case))?;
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
        return verdicts;
    };
    let Ok(mapped) = Mapped::open(&file) else {
        return verdicts;
    };
    // the recording hash of each kind the goldens record (FNV before schema 5)
    let mut kinds: Vec<HashKind> = Vec::new();
    for r in ready.iter().flatten() {
        let kind = HashKind::of_recording_hash(r.golden.header().schema);
        if !kinds.contains(&kind) {
            kinds.push(kind);
        }
    }
    let (hash, matched) = std::thread::scope(|s| {
        let hash = s.spawn(|| session::recording_hashes_of_file(&file, &kinds));
        let mut senders = Vec::new();
        let runs: Vec<_> = ready
            .into_iter()
            .zip(cases)
            .map(|(ready, case)| {
                let ready = ready?;
                let (tx, rx) = sync_channel::<Arc<FrameBlock>>(DEPTH);
                senders.push(tx);
                Some(s.spawn(move || replay_matching(case, ready, gate, rx)))
            })
            .collect();
        let decoded = send_blocks(&mapped, &file, conv, senders);
        let matched: Vec<Option<Matched>> = runs
            .into_iter()
            .map(|run| run?.join().expect("a streamed case does not panic"))
            .collect();
        let hash = hash.join().expect("hashing does not panic");
        (hash.ok().filter(|_| decoded.is_ok()), matched)
    });
    let Some(recording_hashes) = hash else {
        return verdicts;
    };
    for ((verdict, m), case) in verdicts.iter_mut().zip(matched).zip(cases) {
        let Some(mut m) = m else { continue };
        let Ok(cal) = cals.get(&m.cal_file) else {
            continue;
        };
        // compared with the golden in the hash kind it records
        let kind = HashKind::of_recording_hash(m.golden.header().schema);
        let Some(at) = kinds.iter().position(|&k| k == kind) else {
            continue;
        };
        let header = HeaderOf {
            recording: &file,
            recording_hash: &recording_hashes[at],
            pipeline: case.pipeline,
            cal,
            calibration: &m.cal_file,
            costs: &gate.costs,
        }
        .header(
            &m.fields,
            m.frames,
            m.cpu.events().total(),
            m.hash.run.hex(),
        );
        let g = m.golden.header();
        let same = g.fields == header.fields
            && g.frames == header.frames
            && g.trace_hash == m.hash.golden_kind()
            && header_check::mismatches(g, &header).is_empty()
            && m.golden.at_end();
        let budget = gate.budget_gate.then(|| budget_verdict(&m.cpu, gate));
        if same && !budget.as_ref().is_some_and(|b| b.over) {
            *verdict = Some(Verdict::Pass {
                frames: header.frames,
                trace_hash: header.trace_hash,
                budget,
            });
        }
    }
    verdicts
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
    drive_stream::stream_frames(mapped.bytes(), &release, file, conv, &mut |block| {
        let block = Arc::new(block);
        let mut any = false;
        for tx in &senders {
            any |= tx.send(block.clone()).is_ok();
        }
        any
    })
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
                    let frames = rx
                        .into_iter()
                        .flat_map(|b| (0..b.inputs.len()).map(move |i| b.inputs[i]));
                    let mut sink = Spill {
                        dir,
                        writer: None,
                        hash: Xxh3::new(),
                        frames: 0,
                    };
                    let mut cpu = replay_cpu(&gate.costs, 0, false);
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

/// Replays one case's blocks as they come, its trace hashed and compared
/// with its golden a block at a time; `None` (and its frames refused from
/// then on) at the first difference.
fn replay_matching(
    case: &Case,
    ready: Ready,
    gate: &Gate,
    rx: Receiver<Arc<FrameBlock>>,
) -> Option<Matched> {
    let Ready {
        cal,
        cal_file,
        golden,
    } = ready;
    let differs = Cell::new(false);
    let frames = rx
        .into_iter()
        .take_while(|_| !differs.get())
        .flat_map(|b| (0..b.inputs.len()).map(move |i| b.inputs[i]));
    let hash = LaneHash {
        run: Xxh3::new(),
        old: (HashKind::of_schema(golden.header().schema) == HashKind::Fnv1a).then(Fnv1a::new),
    };
    let mut sink = Compare {
        golden,
        width: 0,
        block: Vec::new(),
        frames: 0,
        hash,
        differs: &differs,
    };
    let mut cpu = replay_cpu(&gate.costs, 0, false);
    let fields = stream_fixed(&mut cpu, cal, case.pipeline, frames, gate.budget, &mut sink).ok()?;
    sink.flush();
    if differs.get() {
        return None;
    }
    Some(Matched {
        cpu,
        fields,
        frames: sink.frames,
        hash: sink.hash,
        golden: sink.golden,
        cal_file,
    })
}

/// The fixed-point rows, a block at a time against the golden and into
/// the trace hash (on the case's thread: XXH3 costs less than handing the
/// block to another), the block then filled again.
struct Compare<'c> {
    golden: GoldenBlocks,
    width: usize,
    block: Vec<i32>,
    frames: usize,
    hash: LaneHash,
    differs: &'c Cell<bool>,
}

impl Compare<'_> {
    fn flush(&mut self) {
        if !self.differs.get() && !self.golden.next_same(&self.block) {
            self.differs.set(true);
        }
        if !self.differs.get() {
            self.hash.write_i32s(&self.block);
        }
        self.block.clear();
    }
}

impl FrameSink<i32> for Compare<'_> {
    fn fields(&mut self, fields: &[Field]) {
        self.width = fields.len();
        self.block = Vec::with_capacity(self.width * BLOCK_FRAMES);
        let of: Vec<FieldHeader> = fields.iter().map(FieldHeader::of).collect();
        if of != self.golden.header().fields {
            self.differs.set(true);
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

/// A streamed case's trace hash: the run's (what this drivebench writes),
/// and the FNV-1a one too when its golden is of schema 1–3, to hold the
/// golden's `trace_hash` against.
#[derive(Debug, Clone)]
struct LaneHash {
    run: Xxh3,
    old: Option<Fnv1a>,
}

impl LaneHash {
    /// The trace hash of the kind the golden stores.
    fn golden_kind(&self) -> String {
        self.old.map_or_else(|| self.run.hex(), |h| h.hex())
    }

    /// The next rows, in order.
    fn write_i32s(&mut self, rows: &[i32]) {
        self.run.write_i32s(rows);
        if let Some(old) = &mut self.old {
            old.write_i32s(rows);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The streamed gate passes every case of a shipped recording with the
    /// verdict the whole-trace path gives, and leaves a case whose golden
    /// differs (another case's golden in its place) to that path.
    #[test]
    fn streamed_passes_are_the_whole_paths_and_a_difference_is_left() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let corpus = Corpus::open(root).unwrap();
        let cases: Vec<Case> = corpus
            .cases()
            .into_iter()
            .filter(|c| c.recording == "reversal_10nm_pos")
            .collect();
        assert!(cases.len() >= 2);
        let gate = Gate::for_corpus(&corpus, true).unwrap();
        let group: Vec<&Case> = cases.iter().collect();
        let cals = Calibrations::load(&corpus, cases.iter());
        let streamed = passes(&corpus, "reversal_10nm_pos", &group, &gate, &cals);
        let whole = super::super::check(&corpus, &cases, &gate, 1);
        for (s, w) in streamed.iter().zip(&whole) {
            assert!(matches!(w.verdict, Verdict::Pass { .. }), "{w:?}");
            assert_eq!(s.as_ref(), Some(&w.verdict), "{}", w.case);
        }
        // a golden that is not the replay's: nothing decided here
        let c = &cases[0];
        let ready = Ready {
            cal: cals.get(&corpus.calibration_path(c.pipeline)).unwrap(),
            cal_file: corpus.calibration_path(c.pipeline),
            golden: GoldenBlocks::open(&corpus.trace_path(&cases[1])).unwrap(),
        };
        let drive =
            session::load_drive(&corpus.recording_path(&c.recording).unwrap(), ready.cal).unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        crate::session::stream::blocks_of(&drive, &mut |b| tx.send(Arc::new(b)).is_ok());
        drop(tx);
        assert!(replay_matching(c, ready, &gate, rx).is_none());
    }
}
