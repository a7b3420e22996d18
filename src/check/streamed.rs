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
use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;

use super::{budget_verdict, Calibrations, Gate, Verdict};
use crate::corpus::{Case, Corpus};
use crate::cpu::Cpu;
use crate::design::calibration::Calibration;
use crate::drive_stream;
use crate::firmware::frame::Field;
use crate::golden::header_check;
use crate::golden::trace_file::{FieldHeader, Fnv1a, GoldenBlocks};
use crate::recording::mapped::Mapped;
use crate::replay::{replay_cpu, stream_fixed, FrameSink};
use crate::session::{self, HeaderOf};
use crate::stream::{FrameBlock, BLOCK_FRAMES, DEPTH};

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
    /// Its trace hash's index among the cases streamed.
    lane: usize,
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
    let bytes = mapped.bytes();
    let (hash, matched, hashes) = std::thread::scope(|s| {
        let hash = s.spawn(|| session::recording_hash_of_file(&file));
        let mut senders = Vec::new();
        let mut traces = Vec::new();
        let runs: Vec<_> = ready
            .into_iter()
            .zip(cases)
            .map(|(ready, case)| {
                let ready = ready?;
                let lane = traces.len();
                let (tx, rx) = sync_channel::<Arc<FrameBlock>>(DEPTH);
                let (trace_tx, trace_rx) = sync_channel::<Vec<i32>>(DEPTH);
                senders.push(tx);
                traces.push(trace_rx);
                Some(s.spawn(move || replay_matching(case, ready, gate, rx, (lane, trace_tx))))
            })
            .collect();
        let hashes = s.spawn(move || trace_hashes(traces));
        let release = |a, b| mapped.release(a, b);
        let decoded = drive_stream::stream_frames(bytes, &release, &file, conv, &mut |block| {
            let block = Arc::new(block);
            // on while any case still matches
            let mut any = false;
            for tx in &senders {
                any |= tx.send(block.clone()).is_ok();
            }
            any
        });
        drop(senders);
        let matched: Vec<Option<Matched>> = runs
            .into_iter()
            .map(|run| run?.join().expect("a streamed case does not panic"))
            .collect();
        let hash = hash.join().expect("hashing does not panic");
        let hashes = hashes.join().expect("hashing does not panic");
        (hash.ok().filter(|_| decoded.is_ok()), matched, hashes)
    });
    let Some(recording_hash) = hash else {
        return verdicts;
    };
    for ((verdict, m), case) in verdicts.iter_mut().zip(matched).zip(cases) {
        let Some(mut m) = m else { continue };
        let Ok(cal) = cals.get(&m.cal_file) else {
            continue;
        };
        let header = HeaderOf {
            recording: &file,
            recording_hash: &recording_hash,
            pipeline: case.pipeline,
            cal,
            calibration: &m.cal_file,
            costs: &gate.costs,
        }
        .header(
            &m.fields,
            m.frames,
            m.cpu.events().total(),
            hashes[m.lane].hex(),
        );
        let g = m.golden.header();
        let same = g.fields == header.fields
            && g.frames == header.frames
            && g.trace_hash == header.trace_hash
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

/// Replays one case's blocks as they come, its trace hashed and compared
/// with its golden a block at a time; `None` (and its frames refused from
/// then on) at the first difference.
fn replay_matching(
    case: &Case,
    ready: Ready,
    gate: &Gate,
    rx: Receiver<Arc<FrameBlock>>,
    (lane, trace): (usize, SyncSender<Vec<i32>>),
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
    let mut sink = Compare {
        golden,
        width: 0,
        block: Vec::new(),
        frames: 0,
        trace,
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
        lane,
        golden: sink.golden,
        cal_file,
    })
}

/// The fixed-point rows, a block at a time into the hash and against the
/// golden.
struct Compare<'c> {
    golden: GoldenBlocks,
    width: usize,
    block: Vec<i32>,
    frames: usize,
    /// To the trace hashes ([`trace_hashes`]).
    trace: SyncSender<Vec<i32>>,
    differs: &'c Cell<bool>,
}

impl Compare<'_> {
    fn flush(&mut self) {
        if !self.differs.get() && !self.golden.next_same(&self.block) {
            self.differs.set(true);
        }
        let next = Vec::with_capacity(self.block.capacity());
        let block = std::mem::replace(&mut self.block, next);
        if !self.differs.get() {
            let _ = self.trace.send(block);
        }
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

/// The trace hash of each case streamed, its blocks as they come (one
/// from each case still running, in turn), four cases hashed at once
/// ([`Fnv1a::write_i32s_each`]). A case that stopped sends no more: its
/// hash is then partial, and unused.
fn trace_hashes(traces: Vec<Receiver<Vec<i32>>>) -> Vec<Fnv1a> {
    let mut hashes = vec![Fnv1a::new(); traces.len()];
    let mut running = vec![true; traces.len()];
    loop {
        let mut lanes = Vec::new();
        let mut blocks = Vec::new();
        for (i, rx) in traces.iter().enumerate() {
            if !running[i] {
                continue;
            }
            match rx.recv() {
                Ok(b) => {
                    lanes.push(i);
                    blocks.push(b);
                }
                Err(_) => running[i] = false,
            }
        }
        if lanes.is_empty() {
            return hashes;
        }
        let mut each: Vec<Fnv1a> = lanes.iter().map(|&i| hashes[i]).collect();
        let views: Vec<&[i32]> = blocks.iter().map(Vec::as_slice).collect();
        Fnv1a::write_i32s_each(&mut each, &views);
        for (&i, h) in lanes.iter().zip(each) {
            hashes[i] = h;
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
        crate::stream::blocks_of(&drive, &mut |b| tx.send(Arc::new(b)).is_ok());
        drop(tx);
        let (trace_tx, _trace_rx) = sync_channel(1 << 10);
        assert!(replay_matching(c, ready, &gate, rx, (0, trace_tx)).is_none());
    }
}
