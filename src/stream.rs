//! A replay streamed across threads: the fixed-point run on one thread, the
//! f64 twin on another, and the summary and the trace hash (and any writer
//! of the trace) on the caller's, joined by bounded channels of frame
//! blocks. Memory holds a few blocks per stage, not the drive's trace.
//!
//! Each stage sees the frames in order and does exactly what it does over
//! a whole trace (the summary's sums run in frame order, the hash over the
//! same bytes in the same order), so the results are the same bits as a
//! replay that keeps the traces, on any number of cores.

use std::sync::mpsc::{sync_channel, Receiver, SyncSender};

use crate::cpu::{Budget, CostTable, Cpu};
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::firmware::pipeline::PipelineKind;
use crate::golden::trace_file::Fnv1a;
use crate::loader::LoadError;
use crate::replay::{replay_cpu, stream_fixed, stream_twin, FrameSink, RawFrameInputs};
use crate::summary::{Measured, Summary, SummaryBuilder, Truth};

/// Frames per block passed between the stages.
pub const BLOCK_FRAMES: usize = 2048;
/// Blocks a stage may run ahead of the next.
const DEPTH: usize = 4;

/// What flows from a producing stage: its fields, then its rows in blocks.
enum Msg<V> {
    Fields(Vec<Field>),
    Rows(Vec<V>),
}

/// A [`FrameSink`] that sends full blocks down a channel. When the
/// receiver has gone (it stopped on an error), rows are dropped.
struct BlockSender<V> {
    tx: SyncSender<Msg<V>>,
    block: Vec<V>,
    capacity: usize,
}

impl<V> BlockSender<V> {
    fn new(tx: SyncSender<Msg<V>>) -> Self {
        BlockSender {
            tx,
            block: Vec::new(),
            capacity: 0,
        }
    }

    fn flush(&mut self) {
        if !self.block.is_empty() {
            let block = std::mem::replace(&mut self.block, Vec::with_capacity(self.capacity));
            let _ = self.tx.send(Msg::Rows(block));
        }
    }
}

impl<V: Copy> FrameSink<V> for BlockSender<V> {
    fn fields(&mut self, fields: &[Field]) {
        self.capacity = fields.len().max(1) * BLOCK_FRAMES;
        self.block = Vec::with_capacity(self.capacity);
        let _ = self.tx.send(Msg::Fields(fields.to_vec()));
    }

    #[inline]
    fn row(&mut self, row: &[V]) {
        self.block.extend_from_slice(row);
        if self.block.len() >= self.capacity {
            self.flush();
        }
    }
}

/// One streamed replay to make: the frames, through `pipeline` with `cal`,
/// priced by `costs` against `budget`; summarised against `truth` and
/// `measured`.
#[derive(Debug, Clone, Copy)]
pub struct StreamOf<'a> {
    pub frames: &'a [RawFrameInputs],
    pub pipeline: PipelineKind,
    pub cal: &'a Calibration,
    pub costs: &'a CostTable,
    pub budget: Budget,
    pub truth: Option<&'a Truth>,
    pub measured: Option<&'a Measured>,
    /// Keep every frame's cycles in the ledger (for plots and profiles).
    pub history: bool,
}

/// A streamed replay's results: the CPU that ran it, the trace's fields
/// and the summary; the trace hash is the summary's.
#[derive(Debug)]
pub struct Streamed {
    pub cpu: Cpu,
    pub fields: Vec<Field>,
    pub summary: Summary,
}

impl StreamOf<'_> {
    /// Replays and summarises; `each_block` sees the fixed-point rows,
    /// row-major, a block at a time in frame order (for writers).
    pub fn run(
        &self,
        recording: &str,
        mut each_block: impl FnMut(&[Field], &[i32]),
    ) -> Result<Streamed, LoadError> {
        std::thread::scope(|s| {
            let (ftx, frx) = sync_channel(DEPTH);
            let (ttx, trx) = sync_channel(DEPTH);
            let fixed = s.spawn(move || {
                let mut cpu = replay_cpu(self.costs, self.frames.len(), self.history);
                let mut sink = BlockSender::new(ftx);
                let r = stream_fixed(
                    &mut cpu,
                    self.cal,
                    self.pipeline,
                    self.frames,
                    self.budget,
                    &mut sink,
                );
                sink.flush();
                r.map(|_| cpu)
            });
            let twin = s.spawn(move || {
                let mut sink = BlockSender::new(ttx);
                let r = stream_twin(self.cal, self.pipeline, self.frames, &mut sink);
                sink.flush();
                r
            });
            let consumed = self.consume(frx, trx, &mut each_block);
            let cpu = fixed
                .join()
                .expect("the fixed-point replay does not panic")?;
            twin.join().expect("the twin does not panic")?;
            let (fields, builder, hash) =
                consumed.expect("a replay that ran sends its fields first");
            let hash = hash.hex();
            let summary = builder.finish(recording, self.pipeline.name(), &cpu, hash);
            Ok(Streamed {
                cpu,
                fields,
                summary,
            })
        })
    }

    /// The consuming stage: each fixed-point block with the twin's block
    /// of the same frames into the summary and the hash. `None` when a
    /// producer stopped before its fields (its error comes from its join).
    fn consume(
        &self,
        frx: Receiver<Msg<i32>>,
        trx: Receiver<Msg<f64>>,
        each_block: &mut impl FnMut(&[Field], &[i32]),
    ) -> Option<(Vec<Field>, SummaryBuilder<'_>, Fnv1a)> {
        let Ok(Msg::Fields(fields)) = frx.recv() else {
            return None;
        };
        let Ok(Msg::Fields(twin_fields)) = trx.recv() else {
            return None;
        };
        let width = fields.len().max(1);
        let twin_width = twin_fields.len().max(1);
        let mut builder = SummaryBuilder::new(&fields, self.truth, self.measured);
        let mut hash = Fnv1a::new();
        while let Ok(Msg::Rows(block)) = frx.recv() {
            let Ok(Msg::Rows(twin)) = trx.recv() else {
                return None;
            };
            let rows = block.chunks_exact(width);
            for (row, trow) in rows.zip(twin.chunks_exact(twin_width)) {
                builder.push(row, trow);
            }
            hash.write_i32s(&block);
            each_block(&fields, &block);
        }
        Some((fields, builder, hash))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::{load_drive, recording_name, ReplayOf};
    use std::path::Path;

    /// The streamed replay gives the summary and header of the one that
    /// keeps the traces, on a drive longer than several blocks, for every
    /// pipeline.
    #[test]
    fn streamed_replay_is_the_full_one() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let recording = root.join("recordings/gradient_5deg_10m.mcap");
        for (kind, file) in [
            (PipelineKind::Kf5Rls, "calibrations/kf5-thesis.toml"),
            (PipelineKind::Kf4, "calibrations/kf4-thesis.toml"),
        ] {
            let calibration = root.join(file);
            let cal = Calibration::load(&calibration).unwrap();
            let drive = load_drive(&recording, &cal).unwrap();
            assert!(drive.inputs.frames.len() > 2 * BLOCK_FRAMES);
            let of = ReplayOf {
                drive: &drive,
                recording: &recording,
                pipeline: kind,
                cal: &cal,
                calibration: &calibration,
                costs: &CostTable::shipped(),
                budget: Budget::THESIS,
            };
            let full = of.full().unwrap();
            let mut rows = Vec::new();
            let streamed = of
                .streamed(false, |_, block| rows.extend_from_slice(block))
                .unwrap();
            assert_eq!(
                streamed.summary,
                full.summary,
                "{}",
                recording_name(&recording)
            );
            assert_eq!(streamed.header, full.header);
            assert!(rows == full.fixed.trace.values);
        }
    }
}
