//! The cycle ledger: what each firmware block, task and 1 ms frame cost.
//!
//! Blocks are registered once, at set-up, and named by a dense [`BlockId`].
//! Charging an operation is an array read and one add to the frame's total —
//! no allocation, no string hashing. A block's cycles are attributed when it
//! is left: the frame's cycles since it was entered, less those of the
//! blocks nested in it. Entering costs no more than saving three numbers;
//! the cycles outside any block are what the frame's blocks leave over.

use super::cost::{CostTable, Op};
use super::pricing::Pricing;
use super::task::Task;

/// Most blocks a ledger holds (the pipelines register 12 at most; a
/// frame's close zeroes this many counts).
pub const MAX_BLOCKS: usize = 32;
const BLOCK_MASK: usize = MAX_BLOCKS - 1;

/// A registered firmware block (`kf5.predict`, `rls.update`, ...). Block 0 is
/// `(unattributed)`: cycles charged outside any block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BlockId(u32);

impl BlockId {
    /// Cycles charged outside any block.
    pub const UNATTRIBUTED: BlockId = BlockId(0);

    #[inline(always)]
    pub const fn index(self) -> usize {
        self.0 as usize
    }
}

/// What [`Ledger::enter`] saves for the matching [`Ledger::leave`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entered {
    outer: BlockId,
    start: u32,
    outer_nested: u32,
}

/// One task's cycles in the frame, alone in its 16 bytes (see
/// `Ledger::frame_by_task`).
#[derive(Debug, Clone, Copy)]
#[repr(align(16))]
struct TaskCycles(u32);

/// Totals of one block over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BlockStats {
    /// Cycles charged while this block was the innermost running block
    /// (added when the block is left; outside any block, when the frame
    /// closes).
    pub cycles: u64,
    /// Completed calls (entries into the block).
    pub calls: u64,
    /// The dearest single call.
    pub max_call: u32,
}

/// What one 1 ms frame cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSummary {
    /// Frame number from the start of the run (frame k covers k ms .. k+1 ms).
    pub index: u64,
    /// Total cycles of the frame: the sum of its blocks' cycles.
    pub cycles: u32,
    /// Cycles by task, indexed by [`Task::index`].
    pub by_task: [u32; Task::COUNT],
    /// The budget the frame was measured against.
    pub budget: u32,
}

impl FrameSummary {
    /// More cycles than the budget.
    pub fn over_budget(&self) -> bool {
        self.cycles > self.budget
    }
}

/// Frame statistics over a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameStats {
    pub frames: u64,
    pub total_cycles: u64,
    pub over_budget: u64,
    /// Cycles of each task over the run, indexed by [`Task::index`].
    pub by_task: [u64; Task::COUNT],
    /// The dearest frame and its composition by block.
    pub worst: Option<FrameSummary>,
    pub worst_by_block: Vec<u32>,
}

impl FrameStats {
    /// Mean cycles per frame, as a ratio (numerator, denominator) so the
    /// firmware side stays integer.
    pub fn mean_ratio(&self) -> (u64, u64) {
        (self.total_cycles, self.frames.max(1))
    }
}

/// How many frames cost each number of cycles: the distribution of the
/// frames' totals, exact, in memory that grows with the dearest frame
/// (8 bytes a cycle value up to it, a few KB) and not with the run's length.
/// The same minimum, maximum, ranks and bin counts as the sorted list of
/// every frame's total.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CycleHistogram {
    /// Frames by total cycles: `counts[c]` frames cost `c` cycles.
    counts: Vec<u64>,
    frames: u64,
}

impl CycleHistogram {
    /// Counts one frame of `cycles` cycles.
    #[inline]
    pub fn record(&mut self, cycles: u32) {
        let c = cycles as usize;
        if c >= self.counts.len() {
            self.counts.resize(c + 1, 0);
        }
        self.counts[c] += 1;
        self.frames += 1;
    }

    /// Frames counted.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// No frame counted.
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// Every cycle value some frame cost, ascending, with its frames.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = (u32, u64)> + '_ {
        self.counts
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(c, &n)| (c as u32, n))
    }

    /// The cheapest frame's cycles.
    pub fn min(&self) -> Option<u32> {
        self.iter().next().map(|(c, _)| c)
    }

    /// The dearest frame's cycles.
    pub fn max(&self) -> Option<u32> {
        self.iter().next_back().map(|(c, _)| c)
    }

    /// The cycles of the frame of rank `rank` (1-based, cheapest first), as
    /// `sorted[rank - 1]` of the sorted totals; `None` outside `1..=frames`.
    pub fn nth(&self, rank: u64) -> Option<u32> {
        if rank == 0 {
            return None;
        }
        let mut seen = 0u64;
        self.iter().find_map(|(c, n)| {
            seen += n;
            (seen >= rank).then_some(c)
        })
    }
}

/// Cycles per block, per task and per frame.
#[derive(Debug, Clone)]
pub struct Ledger {
    costs: [u32; Op::COUNT],
    pub(crate) pricing: Pricing,
    names: Vec<String>,
    pub(crate) current: BlockId,
    pub(crate) task: Task,
    frame_cycles: u32,
    /// Cycles of the blocks completed inside the running block (or, outside
    /// any block, in the frame): its own cycles are the rest.
    nested: u32,
    /// Cycles by task in the frame, each in a 16-byte slot of its own: the
    /// frame's summary reads them one by one, so the read just after the
    /// last task's add is forwarded from its store (read as one wide word
    /// with its neighbours, it waited for the store to retire).
    frame_by_task: [TaskCycles; Task::COUNT],
    /// Indexed by `BlockId & BLOCK_MASK`: fixed arrays keep bounds checks
    /// out of the charge path, held in the ledger itself (not boxed) so a
    /// block's leave reaches them with no pointer to load first.
    frame_by_block: [u32; MAX_BLOCKS],
    blocks: [BlockStats; MAX_BLOCKS],
    frames: FrameStats,
    cycles: Option<CycleHistogram>,
    frame_index: u64,
}

impl Ledger {
    pub(crate) fn new(costs: &CostTable) -> Ledger {
        let mut ledger = Ledger {
            costs: *costs.as_array(),
            pricing: costs.pricing(),
            names: Vec::new(),
            current: BlockId::UNATTRIBUTED,
            task: Task::Fast,
            frame_cycles: 0,
            nested: 0,
            frame_by_task: [TaskCycles(0); Task::COUNT],
            frame_by_block: [0; MAX_BLOCKS],
            blocks: [BlockStats::default(); MAX_BLOCKS],
            frames: FrameStats::default(),
            cycles: Some(CycleHistogram::default()),
            frame_index: 0,
        };
        ledger.add_block("(unattributed)");
        ledger
    }

    pub(crate) fn add_block(&mut self, name: &str) -> BlockId {
        if let Some(i) = self.names.iter().position(|n| n == name) {
            return BlockId(i as u32);
        }
        assert!(self.names.len() < MAX_BLOCKS, "at most {MAX_BLOCKS} blocks");
        let id = BlockId(self.names.len() as u32);
        self.names.push(name.to_string());
        self.frames.worst_by_block.push(0);
        id
    }

    /// Charges one operation to the running block (and so to its task and
    /// frame).
    #[inline(always)]
    pub fn charge(&mut self, op: Op) {
        self.charge_cycles(self.costs[op.index()]);
    }

    /// Charges `n` of one operation.
    #[inline(always)]
    pub fn charge_n(&mut self, op: Op, n: u32) {
        self.charge_cycles(self.costs[op.index()] * n);
    }

    #[inline(always)]
    fn charge_cycles(&mut self, c: u32) {
        self.frame_cycles += c;
    }

    /// Enters block `id`: returns what to hand to [`Ledger::leave`].
    #[inline(always)]
    pub(crate) fn enter(&mut self, id: BlockId) -> Entered {
        let entered = Entered {
            outer: self.current,
            start: self.frame_cycles,
            outer_nested: self.nested,
        };
        self.current = id;
        self.nested = 0;
        entered
    }

    /// Leaves the block entered by the matching [`Ledger::enter`].
    #[inline(always)]
    pub(crate) fn leave(&mut self, entered: Entered) {
        let (id, spent) = self.close_span(entered);
        self.end_calls(id, 1, spent, spent);
    }

    /// Leaves a block entered once for `calls` calls run back to back, the
    /// dearest of which cost `dearest` ([`Ledger::exclusive_cycles`] between
    /// calls): the same totals as entering and leaving it for each call.
    #[inline(always)]
    pub(crate) fn leave_calls(&mut self, entered: Entered, calls: u64, dearest: u32) {
        let (id, spent) = self.close_span(entered);
        self.end_calls(id, calls, dearest, spent);
    }

    /// Cycles of the running block since `entered`, exclusive of the blocks
    /// nested in it.
    #[inline(always)]
    pub(crate) fn exclusive_cycles(&self, entered: &Entered) -> u32 {
        self.frame_cycles - entered.start - self.nested
    }

    /// Attributes the running block's cycles since `entered` to it and
    /// returns to the block outside: the block and its cycles.
    #[inline(always)]
    fn close_span(&mut self, entered: Entered) -> (BlockId, u32) {
        let id = self.current;
        let inclusive = self.frame_cycles - entered.start;
        let spent = inclusive - self.nested;
        self.frame_by_block[id.index() & BLOCK_MASK] += spent;
        self.current = entered.outer;
        self.nested = entered.outer_nested + inclusive;
        (id, spent)
    }

    /// Adds `calls` calls of block `id` costing `spent` in all to its run
    /// totals, straight away: the frame's close then has no per-block pass.
    #[inline(always)]
    fn end_calls(&mut self, id: BlockId, calls: u64, dearest: u32, spent: u32) {
        let s = &mut self.blocks[id.index() & BLOCK_MASK];
        s.cycles += spent as u64;
        s.calls += calls;
        s.max_call = s.max_call.max(dearest);
    }

    /// Cycles charged so far in the frame now running.
    #[inline(always)]
    pub fn frame_cycles(&self) -> u32 {
        self.frame_cycles
    }

    #[inline(always)]
    pub(crate) fn add_task_cycles(&mut self, task: Task, c: u32) {
        self.frame_by_task[task.index()].0 += c;
    }

    /// Frames closed so far (the index of the frame now running).
    pub fn frame_index(&self) -> u64 {
        self.frame_index
    }

    /// Closes the frame now running against `budget`: its statistics
    /// added, its counts zeroed. Inline, so a caller that drops the summary
    /// (the scheduler's frame step) does not build it.
    #[inline(always)]
    pub(crate) fn close_frame(&mut self, budget: u32) -> FrameSummary {
        // frames close outside any block: what the blocks left is unattributed
        debug_assert_eq!(self.current, BlockId::UNATTRIBUTED);
        let unattributed = self.frame_cycles - self.nested;
        self.frame_by_block[BlockId::UNATTRIBUTED.index()] += unattributed;
        self.blocks[BlockId::UNATTRIBUTED.index()].cycles += unattributed as u64;
        let summary = FrameSummary {
            index: self.frame_index,
            cycles: self.frame_cycles,
            by_task: self.frame_by_task.map(|c| c.0),
            budget,
        };
        let n = self.names.len();
        let f = &mut self.frames;
        f.frames += 1;
        f.total_cycles += summary.cycles as u64;
        f.over_budget += summary.over_budget() as u64;
        for (total, &c) in f.by_task.iter_mut().zip(&summary.by_task) {
            *total += c as u64;
        }
        if f.worst.is_none_or(|w| summary.cycles > w.cycles) {
            f.worst = Some(summary);
            f.worst_by_block.copy_from_slice(&self.frame_by_block[..n]);
        }
        if let Some(h) = &mut self.cycles {
            h.record(summary.cycles);
        }
        // the whole fixed-size array: inline stores, no call to memset
        self.frame_by_block = [0; MAX_BLOCKS];
        self.frame_by_task = [TaskCycles(0); Task::COUNT];
        self.frame_cycles = 0;
        self.nested = 0;
        self.frame_index += 1;
        summary
    }

    /// Stops counting the frames' totals by cycles (for runs that need only
    /// the statistics).
    pub fn forget_history(&mut self) {
        self.cycles = None;
    }

    /// How many closed frames cost each number of cycles, unless forgotten.
    pub fn cycle_histogram(&self) -> Option<&CycleHistogram> {
        self.cycles.as_ref()
    }

    /// Name of a block.
    pub fn block_name(&self, id: BlockId) -> &str {
        &self.names[id.index()]
    }

    /// Every block with its totals, in registration order.
    pub fn blocks(&self) -> impl Iterator<Item = (BlockId, &str, &BlockStats)> {
        self.names
            .iter()
            .zip(self.blocks.iter())
            .enumerate()
            .map(|(i, (n, s))| (BlockId(i as u32), n.as_str(), s))
    }

    /// Frame statistics of the run so far.
    pub fn frames(&self) -> &FrameStats {
        &self.frames
    }
}
