//! A replay streamed across threads: the fixed-point run on one thread, the
//! f64 twin on another, and the summary and the trace hash (and any writer
//! of the trace) on the caller's, joined by bounded channels of frame
//! blocks. Memory holds a few blocks per stage, not the drive's trace.
//!
//! The fixed-point blocks go to the twin's thread, which sums each twin
//! row's differences from the fixed-point row of its frame as the twin
//! makes it ([`TwinSums`]: the twin's rows, 55 f64 a frame for kf5-rls,
//! never leave its core), and from there to the summary's.
//!
//! Each stage sees the frames in order and does exactly what it does over
//! a whole trace (the summary's sums run in frame order, the hash over the
//! same bytes in the same order), so the results are the same bits as a
//! replay that keeps the traces, on any number of cores.

use std::sync::mpsc::{sync_channel, Receiver, Sender, SyncSender};
use std::sync::Arc;

use crate::calibration::loader::LoadError;
use crate::cpu::{Budget, CostTable, Cpu};
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::firmware::pipeline::{PipelineKind, ROW_ROOM};
use crate::golden::trace_file::Xxh3;
use crate::replay::drive::{Drive, Measured};
use crate::replay::drive_stream::{BlockOut, FrameBlock, BLOCK_FRAMES};
use crate::replay::{replay_cpu, stream_fixed, stream_twin, FrameSink, RawFrameInputs};
use crate::summary::{Summary, SummaryBuilder, TwinSums, TWIN_RUN_ROWS};

/// Blocks a stage may run ahead of the next.
pub const DEPTH: usize = 4;

/// What flows from a producing stage: its fields, then its rows in blocks.
enum Msg<V> {
    Fields(Vec<Field>),
    Rows(Vec<V>),
}

/// A [`FrameSink`] that sends full blocks down a channel, each row written
/// in place into the block ([`FrameSink::slot`]). When the
/// receiver has gone (it stopped on an error), rows are dropped. The
/// receiver hands spent blocks back (`spent`), to be filled again: a fresh
/// block each time is fresh pages each time (a twin block was 0.9 MB, its
/// page faults 10 % of a replay's CPU, when the twin's rows were sent). At most [`POOL`] blocks are
/// ever made: with all of them out, the next is waited for, so that the
/// blocks held do not depend on how far the producer happened to run
/// ahead (it was 4 on a 10 min drive, 6 on a 4 h one: 2 MB of the peak's
/// growth with the drive's length).
struct BlockSender<V> {
    tx: SyncSender<Msg<V>>,
    spent: Receiver<Vec<V>>,
    /// The block being filled, at its full length (rows are written into
    /// it); empty until the next row after a flush.
    block: Vec<V>,
    /// What is written into it so far.
    filled: Filled,
    capacity: usize,
    /// Blocks made so far.
    made: usize,
}

/// How much of a block of rows written in place is filled: its values
/// and its rows.
#[derive(Debug, Default, Clone, Copy)]
struct Filled {
    values: usize,
    rows: usize,
}

impl Filled {
    /// Where in `block` the next row's `width` values go: the row's room,
    /// [`ROW_ROOM`] values from there (a block has the room's slack after
    /// its last row, [`room_for_rows`]).
    #[inline(always)]
    fn slot<'a, V>(&mut self, block: &'a mut [V], width: usize) -> &'a mut [V; ROW_ROOM] {
        let at = self.values;
        self.values += width;
        (&mut block[at..at + ROW_ROOM])
            .try_into()
            .expect("a block has a row's room after its rows")
    }

    /// The row written: whether the block now holds `rows` rows.
    #[inline(always)]
    fn commit(&mut self, rows: usize) -> bool {
        self.rows += 1;
        self.rows == rows
    }
}

/// Values a block of `rows` rows of `width` values holds: the rows, and
/// after the last row's start a whole row's room
/// ([`Pipeline::snapshot`](crate::firmware::pipeline::Pipeline::snapshot)
/// writes into it without bounds checks).
fn room_for_rows(width: usize, rows: usize) -> usize {
    let width = width.max(1);
    width * rows + ROW_ROOM.saturating_sub(width)
}

/// The twin's rows compared at a time ([`TWIN_RUN_ROWS`]): 32 rows of
/// kf5-rls are 14 KB, in the first-level cache while the twin writes them
/// and the comparison reads them (a whole block of [`BLOCK_FRAMES`] was
/// 0.9 MB, more than the core's second-level cache: written out, and read
/// back from the third). The sums are the same whatever the count: row
/// after row, in frame order.
const COMPARE_ROWS: usize = TWIN_RUN_ROWS;

/// Blocks of rows a producing stage fills, sends and gets back: one it
/// fills, one the consumer reads, the rest in the channel between them.
const POOL: usize = DEPTH;

impl<V: Copy + Default> BlockSender<V> {
    fn new(tx: SyncSender<Msg<V>>, spent: Receiver<Vec<V>>) -> Self {
        BlockSender {
            tx,
            spent,
            block: Vec::new(),
            filled: Filled::default(),
            capacity: 0,
            made: 0,
        }
    }

    /// The block sent, cut to the rows written (the next is taken when a
    /// row comes).
    fn flush(&mut self) {
        if self.filled.rows > 0 {
            let mut block = std::mem::take(&mut self.block);
            block.truncate(self.filled.values);
            self.filled = Filled::default();
            let _ = self.tx.send(Msg::Rows(block));
        }
    }

    /// An empty block to fill, at its full length: one given back, else a
    /// new one while fewer than [`POOL`] were made, else the next given
    /// back (a receiver gone gives none back: a new one then, its rows
    /// dropped). A block given back full is not written again until its
    /// rows are.
    #[cold]
    fn next_block(&mut self) -> Vec<V> {
        let mut block = match self.spent.try_recv() {
            Ok(b) => b,
            Err(_) if self.made < POOL => {
                self.made += 1;
                Vec::with_capacity(self.capacity)
            }
            Err(_) => self
                .spent
                .recv()
                .unwrap_or_else(|_| Vec::with_capacity(self.capacity)),
        };
        // a block given back holds its rows (each row is written whole
        // before it is sent), less the room's slack after them: only the
        // slack is filled again
        block.resize(self.capacity, V::default());
        block
    }
}

impl<V: Copy + Default> FrameSink<V> for BlockSender<V> {
    fn fields(&mut self, fields: &[Field]) {
        self.capacity = room_for_rows(fields.len(), BLOCK_FRAMES);
        let _ = self.tx.send(Msg::Fields(fields.to_vec()));
    }

    const IN_PLACE: bool = true;

    #[inline]
    fn row(&mut self, row: &[V]) {
        self.slot(row.len())[..row.len()].copy_from_slice(row);
        self.commit();
    }

    #[inline(always)]
    fn slot(&mut self, width: usize) -> &mut [V; ROW_ROOM] {
        if self.block.is_empty() {
            self.block = self.next_block();
        }
        self.filled.slot(&mut self.block, width)
    }

    #[inline(always)]
    fn commit(&mut self) {
        if self.filled.commit(BLOCK_FRAMES) {
            self.flush();
        }
    }
}

/// The twin's [`FrameSink`]: the twin's rows written in place into a block
/// of its own, each block of them then against the fixed-point rows of
/// the same frames, from the fixed-point stage's blocks (`rx`), into the
/// twin sums (plain slices, [`TwinSums::push_rows`]); each fixed-point
/// block, once compared, sent on to the summary (`tx`), the fields first.
/// A fixed-point stage that stopped leaves the rows uncompared (its error
/// comes from its join).
struct TwinCompare {
    rx: Receiver<Msg<i32>>,
    tx: SyncSender<Msg<i32>>,
    /// The fixed-point block being compared, and the values of it compared.
    block: Vec<i32>,
    next: usize,
    /// The twin's rows not compared yet ([`COMPARE_ROWS`] rows' room, from
    /// the first), and what of it they fill.
    twin: Vec<f64>,
    filled: Filled,
    sums: Option<TwinSums>,
}

impl TwinCompare {
    fn new(rx: Receiver<Msg<i32>>, tx: SyncSender<Msg<i32>>) -> Self {
        TwinCompare {
            rx,
            tx,
            block: Vec::new(),
            next: 0,
            twin: Vec::new(),
            filled: Filled::default(),
            sums: None,
        }
    }

    /// The block compared sent on, the next received (the fields on the
    /// way); false when the fixed-point stage has no more.
    #[cold]
    fn refill(&mut self) -> bool {
        self.send_on();
        loop {
            match self.rx.recv() {
                Ok(Msg::Fields(fields)) => {
                    self.sums = Some(TwinSums::new(&fields));
                    let _ = self.tx.send(Msg::Fields(fields));
                }
                Ok(Msg::Rows(block)) => {
                    self.block = block;
                    self.next = 0;
                    return true;
                }
                Err(_) => return false,
            }
        }
    }

    fn send_on(&mut self) {
        if !self.block.is_empty() {
            let block = std::mem::take(&mut self.block);
            let _ = self.tx.send(Msg::Rows(block));
        }
        self.next = 0;
    }

    /// The twin's rows so far against the fixed-point rows of their
    /// frames, in frame order.
    fn compare(&mut self) {
        let mut done = 0;
        let filled = self.filled.values;
        while done < filled {
            if self.next >= self.block.len() && !self.refill() {
                break;
            }
            let n = (filled - done).min(self.block.len() - self.next);
            if let Some(sums) = self.sums.as_mut() {
                sums.push_rows(
                    &self.block[self.next..self.next + n],
                    &self.twin[done..done + n],
                );
            }
            self.next += n;
            done += n;
        }
        self.filled = Filled::default();
    }

    /// After the twin's last row: its rows compared, everything the
    /// fixed-point stage still sends passed on (its fields, when the drive
    /// had no frame); the sums.
    fn finish(mut self) -> Option<TwinSums> {
        self.compare();
        while self.refill() {}
        self.sums
    }
}

impl FrameSink<f64> for TwinCompare {
    const IN_PLACE: bool = true;

    #[inline]
    fn row(&mut self, twin: &[f64]) {
        self.slot(twin.len())[..twin.len()].copy_from_slice(twin);
        self.commit();
    }

    #[inline(always)]
    fn slot(&mut self, width: usize) -> &mut [f64; ROW_ROOM] {
        if self.twin.is_empty() {
            self.twin = vec![0.0; room_for_rows(width, COMPARE_ROWS)];
        }
        self.filled.slot(&mut self.twin, width)
    }

    #[inline(always)]
    fn commit(&mut self) {
        if self.filled.commit(COMPARE_ROWS) {
            self.compare();
        }
    }
}

/// One streamed replay to make: a drive's frames, through `pipeline` with
/// `cal`, priced by `costs` against `budget`; summarised against the
/// truth when `truth`, with the noise ratios when `measured` (the samples
/// given here, with more in the blocks).
#[derive(Debug, Clone)]
pub struct StreamOf<'a> {
    pub pipeline: PipelineKind,
    pub cal: &'a Calibration,
    pub costs: &'a CostTable,
    pub budget: Budget,
    pub truth: bool,
    pub measured: Option<Measured>,
    /// Count the frames by cycles in the ledger (for plots and profiles).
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

/// Frames of a block, by value, for a stage that owns a share of it.
fn frames_of(rx: Receiver<Arc<FrameBlock>>) -> BlockFrames {
    BlockFrames {
        rx,
        block: None,
        next: 0,
    }
}

/// The frames of the blocks a channel brings, in order: within a block
/// an index and a copy, the channel only between blocks.
struct BlockFrames {
    rx: Receiver<Arc<FrameBlock>>,
    block: Option<Arc<FrameBlock>>,
    next: usize,
}

impl Iterator for BlockFrames {
    type Item = RawFrameInputs;

    #[inline]
    fn next(&mut self) -> Option<RawFrameInputs> {
        loop {
            if let Some(f) = self.block.as_ref().and_then(|b| b.inputs.get(self.next)) {
                self.next += 1;
                return Some(*f);
            }
            self.block = Some(self.rx.recv().ok()?);
            self.next = 0;
        }
    }
}

impl StreamOf<'_> {
    /// Replays the frames `source` produces (on its own thread, in blocks
    /// of [`BLOCK_FRAMES`] frames but the last) and summarises them;
    /// `each_block` sees the fixed-point rows, row-major, a block at a
    /// time in frame order (for writers). The source's error, if any,
    /// comes first (its frames then were cut short); then the pipeline's.
    pub fn run<E: Send>(
        &self,
        recording: &str,
        source: impl FnOnce(&mut BlockOut) -> Result<(), E> + Send,
        mut each_block: impl FnMut(&[Field], &[i32]),
    ) -> Result<Result<Streamed, LoadError>, E> {
        std::thread::scope(|s| {
            let (btx_fixed, brx_fixed) = sync_channel::<Arc<FrameBlock>>(DEPTH);
            let (btx_twin, brx_twin) = sync_channel::<Arc<FrameBlock>>(DEPTH);
            let (btx_sum, brx_sum) = sync_channel::<Arc<FrameBlock>>(DEPTH);
            let source = s.spawn(move || {
                let mut out = |block: FrameBlock| {
                    let b = Arc::new(block);
                    let a = btx_fixed.send(b.clone()).is_ok();
                    let t = btx_twin.send(b.clone()).is_ok();
                    let c = btx_sum.send(b).is_ok();
                    a && t && c
                };
                source(&mut out)
            });
            let (ftx, frx) = sync_channel(DEPTH);
            let (ctx, crx) = sync_channel(DEPTH);
            let (fixed_back, fixed_spent) = std::sync::mpsc::channel();
            let fixed = s.spawn(move || {
                let mut cpu = replay_cpu(self.costs, self.history);
                let mut sink = BlockSender::new(ftx, fixed_spent);
                let frames = frames_of(brx_fixed);
                let r = stream_fixed(
                    &mut cpu,
                    self.cal,
                    self.pipeline,
                    frames,
                    self.budget,
                    &mut sink,
                );
                sink.flush();
                r.map(|_| cpu)
            });
            let twin = s.spawn(move || {
                let mut sink = TwinCompare::new(frx, ctx);
                let r = stream_twin(self.cal, self.pipeline, frames_of(brx_twin), &mut sink);
                r.map(|_| sink.finish())
            });
            let consumed = self.consume(crx, brx_sum, fixed_back, &mut each_block);
            let source = source.join().expect("the source does not panic");
            let fixed = fixed.join().expect("the fixed-point replay does not panic");
            let twin = twin.join().expect("the twin does not panic");
            source?;
            Ok((|| {
                let cpu = fixed?;
                let twin = twin?;
                let (fields, mut builder, hash) =
                    consumed.expect("a replay that ran sends its fields first");
                builder.with_twin(twin.expect("a replay that ran sends its fields first"));
                let summary = builder.finish(recording, self.pipeline.name(), &cpu, hash.hex());
                Ok(Streamed {
                    cpu,
                    fields,
                    summary,
                })
            })())
        })
    }

    /// The consuming stage: each fixed-point block (the twin's stage
    /// compared it) with the source's block of the same frames into the
    /// summary and the hash. `None` when a producer stopped before its
    /// fields (its error comes from its join).
    fn consume(
        &self,
        frx: Receiver<Msg<i32>>,
        brx: Receiver<Arc<FrameBlock>>,
        fixed_back: Sender<Vec<i32>>,
        each_block: &mut impl FnMut(&[Field], &[i32]),
    ) -> Option<(Vec<Field>, SummaryBuilder, Xxh3)> {
        let Ok(Msg::Fields(fields)) = frx.recv() else {
            return None;
        };
        let mut builder = SummaryBuilder::new(&fields, self.truth, self.measured.clone());
        let mut hash = Xxh3::new();
        while let Ok(Msg::Rows(block)) = frx.recv() {
            let Ok(frames) = brx.recv() else {
                return None;
            };
            builder.push_block(&block, frames.truth.as_deref());
            for &(motor, vehicle) in &frames.measured {
                builder.push_measured(motor, vehicle);
            }
            hash.write_i32s(&block);
            each_block(&fields, &block);
            // the producer fills it again (or it is dropped once the
            // producer is done)
            let _ = fixed_back.send(block);
        }
        Some((fields, builder, hash))
    }
}

/// The blocks of a drive already in memory.
pub fn blocks_of(drive: &Drive, out: &mut BlockOut) {
    let frames = &drive.inputs.frames;
    for start in (0..frames.len()).step_by(BLOCK_FRAMES) {
        let end = (start + BLOCK_FRAMES).min(frames.len());
        let truth = drive
            .truth
            .as_ref()
            .map(|t| (start..end).filter_map(|k| t.sample(k)).collect());
        let block = FrameBlock {
            inputs: frames[start..end].to_vec(),
            truth,
            measured: Vec::new(),
        };
        if !out(block) {
            return;
        }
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
