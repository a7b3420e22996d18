//! The emulated C28x: every IQ operation the firmware performs goes through a
//! [`Cpu`], which computes it with IQmath semantics ([`crate::q`]), charges
//! its cycles from the [`CostTable`] to the running block, task and frame
//! ([`Ledger`]), and counts any wrap, saturation or domain event
//! ([`EventTally`]).
//!
//! ```
//! use drivebench::cpu::{Cpu, CostTable, Op};
//! use drivebench::q::I14Q18;
//! let mut cpu = Cpu::new(&CostTable::shipped());
//! let gain = cpu.register_block("gain");
//! let x = I14Q18::from_f64(8000.0).unwrap();
//! let y = cpu.block(gain, |cpu| cpu.rsmpy(x, I14Q18::from_f64(2.0).unwrap()));
//! assert_eq!(y, I14Q18::MAX); // saturated ...
//! assert_eq!(cpu.events().count_by_op(Op::IqRsmpy, drivebench::q::Event::Saturate), 1); // ... and counted
//! ```

pub mod arith;
pub mod build;
pub mod cost;
pub mod events;
pub mod ledger;
pub mod pricing;
pub mod scheduler;
pub mod task;

pub use arith::{Arith, Plain};

pub use build::{additive_weights, Build, BuildTerms, FitNote, Optimisation, Pricing, ADDITIVE};
pub use cost::{Basis, CostEntry, CostTable, Op};
pub use events::{EventRecord, EventTally};
pub use ledger::{BlockId, BlockStats, CycleHistogram, FrameStats, FrameSummary, Ledger};
pub use scheduler::{Budget, BudgetError, Firmware, Scheduler, Task};

use crate::q::{Iq, Outcome};

/// What the products of a constant matrix (a calibration's, §6.2.3) can
/// be known to need before any is computed ([`Cpu::mat_vec_shaped`]): its
/// terms (non-zero entries), the rows with one, and the largest |entry| of
/// each column, in raw LSB.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RowsShape {
    terms: u32,
    rows_with_terms: u32,
    /// Indexed by column; 0 past the matrix's columns.
    column_max: [u32; RowsShape::MAX_COLUMNS],
}

impl RowsShape {
    /// Most columns a shaped matrix has (kf6's prediction rows have 7
    /// terms).
    pub const MAX_COLUMNS: usize = 8;

    /// The shape of `m`.
    pub fn of<const R: usize, const C: usize, const Q: u32>(m: &[[Iq<Q>; C]; R]) -> RowsShape {
        const { assert!(C <= RowsShape::MAX_COLUMNS, "a shaped matrix's columns") };
        let mut shape = RowsShape::default();
        for row in m {
            let t = row.iter().filter(|a| a.raw() != 0).count() as u32;
            shape.terms += t;
            shape.rows_with_terms += (t > 0) as u32;
            for (most, a) in shape.column_max.iter_mut().zip(row) {
                *most = (*most).max(a.raw().unsigned_abs());
            }
        }
        shape
    }

    /// No product and no partial sum of any row leaves 32 bits on the
    /// vector `x` (format `Q`): each `_IQmpy` is ⌊a·x / 2^Q⌋, at most
    /// ⌊|a|·|x| / 2^Q⌋ + 1 in size, and |a| is at most its column's
    /// largest, so every partial sum of every row is at most
    /// Σ_j ⌊max_i |a_ij| · |x_j| / 2^Q⌋ + C. Bounding column by column
    /// keeps a large input on a column of small entries (the torque's, in
    /// 0.01 Nm) from counting as large on every column.
    #[inline(always)]
    fn fits<const C: usize, const Q: u32>(&self, x: &[Iq<Q>; C]) -> bool {
        let mut bound = C as u128;
        for (&most, v) in self.column_max.iter().zip(x) {
            // at most 2^31 · 2^31: no u64 overflow; the sum in u128
            bound += ((most as u64 * v.raw().unsigned_abs() as u64) >> Q) as u128;
        }
        bound <= i32::MAX as u128
    }
}

/// The emulated processor: ledger plus event tally.
#[derive(Debug, Clone)]
pub struct Cpu {
    ledger: Ledger,
    events: EventTally,
}

impl Cpu {
    /// A CPU priced by `costs`.
    pub fn new(costs: &CostTable) -> Cpu {
        let mut events = EventTally::new(EventTally::DEFAULT_LOG_CAPACITY);
        events.add_block(); // (unattributed)
        Cpu {
            ledger: Ledger::new(costs),
            events,
        }
    }

    /// Registers a named block (at set-up, not in the tick path); the same
    /// name gives the same id.
    pub fn register_block(&mut self, name: &str) -> BlockId {
        let id = self.ledger.add_block(name);
        while self.events.block_count() <= id.index() {
            self.events.add_block();
        }
        id
    }

    /// The ledger (cycles by block, task, frame).
    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// Mutable ledger access (e.g. to stop keeping frame history).
    pub fn ledger_mut(&mut self) -> &mut Ledger {
        &mut self.ledger
    }

    /// The events counted so far.
    pub fn events(&self) -> &EventTally {
        &self.events
    }

    /// The frame now running.
    #[inline(always)]
    pub fn frame_index(&self) -> u64 {
        self.ledger.frame_index()
    }

    /// Runs `f` as inline code of block `id`: its cycles are charged to `id`
    /// (exclusive of nested blocks), and the call is counted.
    #[inline(always)]
    pub fn block<R>(&mut self, id: BlockId, f: impl FnOnce(&mut Cpu) -> R) -> R {
        let entered = self.ledger.enter(id);
        let r = f(self);
        self.ledger.leave(entered);
        r
    }

    /// Runs `f(cpu, i)` for each `i` of `calls`, back to back, each as inline
    /// code of block `id`: the block's cycles, calls and dearest call are
    /// those of one [`Cpu::block`] per call, with one entry into the ledger.
    #[inline(always)]
    pub fn block_each(
        &mut self,
        id: BlockId,
        calls: core::ops::Range<u8>,
        mut f: impl FnMut(&mut Cpu, u8),
    ) {
        let entered = self.ledger.enter(id);
        let (mut before, mut dearest, mut n) = (0u32, 0u32, 0u64);
        for i in calls {
            f(self, i);
            let now = self.ledger.exclusive_cycles(&entered);
            dearest = dearest.max(now - before);
            before = now;
            n += 1;
        }
        self.ledger.leave_calls(entered, n, dearest);
    }

    /// [`Cpu::block_each`] for calls that each cost the same (straight
    /// code, no branch, such as the 125 µs torque latch): the same cycles,
    /// calls and dearest call, the dearest being the calls' mean, so no
    /// comparison after each call.
    #[inline(always)]
    pub fn block_each_alike(
        &mut self,
        id: BlockId,
        calls: core::ops::Range<u8>,
        mut f: impl FnMut(&mut Cpu, u8),
    ) {
        let n = calls.len() as u32;
        let entered = self.ledger.enter(id);
        for i in calls {
            f(self, i);
        }
        let spent = self.ledger.exclusive_cycles(&entered);
        debug_assert!(spent.is_multiple_of(n), "calls that cost the same");
        let dearest = spent.checked_div(n).unwrap_or(0);
        self.ledger.leave_calls(entered, n as u64, dearest);
    }

    /// Runs `f` as a called function of block `id`: like [`Cpu::block`], plus
    /// the `LCR`/`LRETR` pair charged to it.
    #[inline(always)]
    pub fn call<R>(&mut self, id: BlockId, f: impl FnOnce(&mut Cpu) -> R) -> R {
        self.block(id, |cpu| {
            cpu.charge(Op::Call);
            let r = f(cpu);
            cpu.charge(Op::Return);
            r
        })
    }

    /// Runs one task's work, adding its cycles to the task's share of the
    /// frame.
    #[inline(always)]
    pub(crate) fn task(&mut self, task: Task, f: impl FnOnce(&mut Cpu)) {
        let outer = self.ledger.task;
        self.ledger.task = task;
        let before = self.ledger.frame_cycles();
        f(self);
        let spent = self.ledger.frame_cycles() - before;
        self.ledger.add_task_cycles(task, spent);
        self.ledger.task = outer;
    }

    #[inline(always)]
    pub(crate) fn close_frame(&mut self, budget: u32) -> FrameSummary {
        self.ledger.close_frame(budget)
    }

    /// Charges one operation with no value (a load, store, compare ...).
    #[inline(always)]
    pub fn charge(&mut self, op: Op) {
        self.ledger.charge(op);
    }

    /// Charges `n` of one operation.
    #[inline(always)]
    pub fn charge_n(&mut self, op: Op, n: u32) {
        self.ledger.charge_n(op, n);
    }

    /// A conditional branch on `taken`: charges the taken or not-taken cost
    /// and returns `taken`, so firmware writes `if cpu.branch(x > y) { .. }`.
    #[inline(always)]
    pub fn branch(&mut self, taken: bool) -> bool {
        self.charge(if taken {
            Op::BranchTaken
        } else {
            Op::BranchNotTaken
        });
        taken
    }

    /// One loop iteration's overhead, charged `n` times.
    #[inline(always)]
    pub fn loop_overhead(&mut self, n: u32) {
        self.charge_n(Op::LoopIteration, n);
    }

    /// The operations of one complete mass correction (6.51–6.55), charged
    /// without computing it: 1/m_v and δ, then per matrix entry with a
    /// Jacobian term (every entry with `pricing.dense_rows`) one
    /// `_IQmpyIQX`, add and store: the thesis' "just one multiplication ...
    /// for each entry" (§6.3.5), which this bound prices, not the firmware's
    /// rounded `_IQ28rmpy` (`firmware::mass_correction`), so the bound is
    /// the thesis' own. `entries()` gives (with a term, all).
    pub(crate) fn price_mass_correction(
        &mut self,
        pricing: Pricing,
        entries: impl FnOnce() -> (u32, u32),
    ) {
        let (sparse, all) = entries();
        let n = if pricing.dense_rows { all } else { sparse };
        self.charge(Op::IqDiv);
        self.charge_n(Op::Add, 2 + n);
        self.charge_n(Op::IqMpy, n);
        self.charge_n(Op::Store, 1 + n);
        if pricing.dense_rows {
            self.loop_overhead(n);
        }
    }

    #[inline(always)]
    fn take<T>(&mut self, op: Op, outcome: Outcome<T>) -> T {
        self.ledger.charge(op);
        if let Some(event) = outcome.event {
            self.record(op, event);
        }
        outcome.value
    }

    /// `Σ _IQmpy(row[j], x[j])` over the non-zero entries, charged once for
    /// the row (see [`Arith::dot`]).
    #[inline(always)]
    pub fn dot<const N: usize, const Q: u32>(&mut self, row: &[Iq<Q>; N], x: &[Iq<Q>; N]) -> Iq<Q> {
        let (acc, terms) = self.dot_uncharged(row, x);
        self.charge_rows::<N>(1, terms, (terms > 0) as u32);
        acc
    }

    /// `M x` row by row as [`Cpu::dot`], the whole matrix charged once:
    /// the same cycles as a charge per row, with one add to the ledger.
    #[inline(always)]
    pub fn mat_vec<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Iq<Q>; C]; R],
        x: &[Iq<Q>; C],
    ) -> [Iq<Q>; R] {
        let mut y = [Iq::<Q>::ZERO; R];
        let (mut terms, mut rows_with_terms) = (0u32, 0u32);
        for (yi, row) in y.iter_mut().zip(m) {
            let (acc, t) = self.dot_uncharged(row, x);
            *yi = acc;
            terms += t;
            rows_with_terms += (t > 0) as u32;
        }
        self.charge_rows::<C>(R as u32, terms, rows_with_terms);
        y
    }

    /// `M x` as [`Cpu::mat_vec`] for a matrix of shape `shape`
    /// ([`RowsShape::of`] `m`): the same values, cycles and events. Its
    /// terms are counted beforehand, and when the bound of the shape says
    /// that no product and no partial sum of any row can leave 32 bits
    /// (the common case: states and inputs far inside their formats), the
    /// rows are summed with no event watched for: every entry multiplied
    /// (a zero one adds an exact 0, what the firmware's code, which has no
    /// such term, leaves out), nothing compared. Otherwise
    /// [`Cpu::mat_vec_sized`].
    #[inline(always)]
    pub fn mat_vec_shaped<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Iq<Q>; C]; R],
        x: &[Iq<Q>; C],
        shape: &RowsShape,
    ) -> [Iq<Q>; R] {
        if !shape.fits(x) {
            return self.mat_vec_sized(m, x, shape);
        }
        let mut y = [Iq::<Q>::ZERO; R];
        for (yi, row) in y.iter_mut().zip(m) {
            let mut sum = 0i64;
            for (a, xj) in row.iter().zip(x) {
                // `_IQmpy` (`crate::q::raw::mpy`), exact: it fits
                sum += (a.raw() as i64 * xj.raw() as i64) >> Q;
            }
            *yi = Iq::from_raw(sum as i32);
        }
        self.charge_rows::<C>(R as u32, shape.terms, shape.rows_with_terms);
        y
    }

    /// [`Cpu::mat_vec_shaped`] where the shape's bound does not hold (the
    /// speeds near the top of their format): each row's products summed
    /// with their sizes, Σ|p|, which bounds every product and partial sum
    /// of the row; when no row's reaches 2^31 nothing left 32 bits, else
    /// [`Cpu::mat_vec`] watches every term.
    #[inline(always)]
    fn mat_vec_sized<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Iq<Q>; C]; R],
        x: &[Iq<Q>; C],
        shape: &RowsShape,
    ) -> [Iq<Q>; R] {
        let mut y = [Iq::<Q>::ZERO; R];
        let mut largest = 0u64;
        for (yi, row) in y.iter_mut().zip(m) {
            let (mut sum, mut size) = (0i64, 0u64);
            for (a, xj) in row.iter().zip(x) {
                let p = (a.raw() as i64 * xj.raw() as i64) >> Q;
                sum += p;
                size += p.unsigned_abs();
            }
            largest = largest.max(size);
            *yi = Iq::from_raw(sum as i32);
        }
        if largest > i32::MAX as u64 {
            return self.mat_vec(m, x);
        }
        self.charge_rows::<C>(R as u32, shape.terms, shape.rows_with_terms);
        y
    }

    /// A row's value and its number of terms (non-zero entries), every
    /// event counted, nothing charged. The row is summed exactly, in 64
    /// bits, with no call and no branch on an event: the `_IQmpy`/`ADDL`
    /// chain raises none exactly when every product and every partial sum
    /// fits 32 bits (then each wrapped value is the exact one), which one
    /// OR of their offset values tells. A row that raised one (rare) is
    /// summed again by [`Cpu::dot_recorded`], which records its events one
    /// by one in term order: the same value, terms and records as
    /// recording each as it comes.
    #[inline(always)]
    fn dot_uncharged<const N: usize, const Q: u32>(
        &mut self,
        row: &[Iq<Q>; N],
        x: &[Iq<Q>; N],
    ) -> (Iq<Q>, u32) {
        /// `v + 2^31`: below 2^32 exactly when `v` fits an `i32`.
        #[inline(always)]
        fn offset(v: i64) -> u64 {
            (v as u64).wrapping_add(1 << 31)
        }
        let mut sum = 0i64;
        let mut offsets = 0u64;
        let mut terms = 0u32;
        for j in 0..N {
            let a = row[j].raw();
            if a != 0 {
                // `_IQmpy` before its wrap (`crate::q::raw::mpy`)
                let p = (a as i64 * x[j].raw() as i64) >> Q;
                sum += p;
                offsets |= offset(p) | offset(sum);
                terms += 1;
            }
        }
        if offsets >> 32 != 0 {
            return self.dot_recorded(row, x);
        }
        (Iq::from_raw(sum as i32), terms)
    }

    /// [`Cpu::dot_uncharged`] of a row that raised an event: each event
    /// recorded as its term is summed.
    #[cold]
    #[inline(never)]
    fn dot_recorded<const N: usize, const Q: u32>(
        &mut self,
        row: &[Iq<Q>; N],
        x: &[Iq<Q>; N],
    ) -> (Iq<Q>, u32) {
        let mut acc = Iq::<Q>::ZERO;
        let mut terms = 0u32;
        for (&a, &xj) in row.iter().zip(x) {
            if a != Iq::ZERO {
                let p = a.mpy(xj);
                if let Some(event) = p.event {
                    self.record(Op::IqMpy, event);
                }
                // the first term is the product itself: 0 + p cannot wrap
                let s = acc.add(p.value);
                if let Some(event) = s.event {
                    self.record(Op::Add, event);
                }
                acc = s.value;
                terms += 1;
            }
        }
        (acc, terms)
    }

    /// Charges `rows` rows of `N` entries holding `terms` non-zero entries
    /// in all, `rows_with_terms` of the rows with at least one: per row one
    /// multiply per term and one add per term after the first, or, with
    /// `pricing.dense_rows`, a generic C loop that multiplies every entry
    /// with one back-edge each.
    #[inline(always)]
    fn charge_rows<const N: usize>(&mut self, rows: u32, terms: u32, rows_with_terms: u32) {
        if self.ledger.pricing.dense_rows {
            let n = N as u32;
            self.charge_n(Op::IqMpy, rows * n);
            self.charge_n(Op::Add, rows * n.saturating_sub(1));
            self.charge_n(Op::LoopIteration, rows * n);
        } else {
            self.charge_n(Op::IqMpy, terms);
            self.charge_n(Op::Add, terms - rows_with_terms);
        }
    }

    #[cold]
    #[inline(never)]
    fn record(&mut self, op: Op, event: crate::q::Event) {
        self.events.record(EventRecord {
            frame: self.ledger.frame_index(),
            task: self.ledger.task,
            block: self.ledger.current,
            op,
            event,
        });
    }

    /// `a + b`, wrapping (`ADDL`).
    #[inline(always)]
    pub fn add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.take(Op::Add, a.add(b))
    }

    /// `a - b`, wrapping (`SUBL`).
    #[inline(always)]
    pub fn sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.take(Op::Add, a.sub(b))
    }

    /// `-a` (`NEG`).
    #[inline(always)]
    pub fn neg<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        self.take(Op::Negate, a.neg())
    }

    /// Modular add where wrapping is intended (position counters): charged as
    /// an add, no event.
    #[inline(always)]
    pub fn wrapping_add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.charge(Op::Add);
        a.wrapping_add(b)
    }

    /// Modular subtract where wrapping is intended: charged as an add, no
    /// event.
    #[inline(always)]
    pub fn wrapping_sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.charge(Op::Add);
        a.wrapping_sub(b)
    }

    /// `_IQmpy(a, b)`.
    #[inline(always)]
    pub fn mpy<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.take(Op::IqMpy, a.mpy(b))
    }

    /// `_IQmpyIQX(a, Q, b, B)` into format `R`: priced like `_IQmpy`, whose
    /// instruction sequence it shares with another final shift.
    #[inline(always)]
    pub fn mpy_iqx<const Q: u32, const B: u32, const R: u32>(
        &mut self,
        a: Iq<Q>,
        b: Iq<B>,
    ) -> Iq<R> {
        self.take(Op::IqMpy, a.mpy_iqx::<B, R>(b))
    }

    /// `_IQrmpy(a, b)`.
    #[inline(always)]
    pub fn rmpy<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        self.take(Op::IqRmpy, a.rmpy(b))
    }

    /// `_IQNrmpy(a, b)` with N = `Q + B − R` (a Q18 value times a Q28 one
    /// into Q18 is `_IQ28rmpy`): the rounded product of two formats, priced
    /// as the called `_IQrmpy` routine it is.
    #[inline(always)]
    pub fn rmpy_iqx<const Q: u32, const B: u32, const R: u32>(
        &mut self,
        a: Iq<Q>,
        b: Iq<B>,
    ) -> Iq<R> {
        self.take(Op::IqRmpy, a.rmpy_iqx::<B, R>(b))
    }

    /// `_IQrsmpy(a, b)`; TI's routine is a cycle dearer for Q ≤ 15.
    #[inline(always)]
    pub fn rsmpy<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        let op = if Q <= 15 {
            Op::IqRsmpyLowQ
        } else {
            Op::IqRsmpy
        };
        self.take(op, a.rsmpy(b))
    }

    /// `_IQdiv(num, den)`; the early exit for `den == 0` is priced apart.
    #[inline(always)]
    pub fn div<const Q: u32>(&mut self, num: Iq<Q>, den: Iq<Q>) -> Iq<Q> {
        let op = if den == Iq::ZERO {
            Op::IqDivByZero
        } else {
            Op::IqDiv
        };
        self.take(op, num.div(den))
    }

    /// `_IQsqrt(a)`.
    #[inline(always)]
    pub fn sqrt<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        self.take(Op::IqSqrt, a.sqrt())
    }

    /// `_IQmpyI32(a, n)`.
    #[inline(always)]
    pub fn mpy_i32<const Q: u32>(&mut self, a: Iq<Q>, n: i32) -> Iq<Q> {
        self.take(Op::IqMpyI32, a.mpy_i32(n))
    }

    /// `_IQmpyI32int(a, n)`.
    #[inline(always)]
    pub fn mpy_i32_int<const Q: u32>(&mut self, a: Iq<Q>, n: i32) -> i32 {
        self.take(Op::IqMpyI32Int, a.mpy_i32_int(n))
    }

    /// `_IQtoIQN` / `_IQNtoIQ`: `a` in format `P`.
    #[inline(always)]
    pub fn convert<const Q: u32, const P: u32>(&mut self, a: Iq<Q>) -> Iq<P> {
        self.take(Op::QConvert, a.convert::<P>())
    }

    /// `_IQsat(a, pos, neg)`.
    #[inline(always)]
    pub fn sat<const Q: u32>(&mut self, a: Iq<Q>, pos: Iq<Q>, neg: Iq<Q>) -> Iq<Q> {
        self.take(Op::IqSat, a.sat(pos, neg))
    }

    /// `_IQabs(a)`.
    #[inline(always)]
    pub fn abs<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        self.take(Op::IqAbs, a.abs())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A row summed without a call per term gives the value, terms and
    /// event records of the row summed recording each event as it comes,
    /// over rows and states of every size of term, wrapping ones included.
    /// A deterministic stream of numbers (a linear congruential
    /// generator's high half).
    fn numbers(mut seed: u64) -> impl FnMut() -> u32 {
        move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (seed >> 32) as u32
        }
    }

    /// An entry of 0 to `most − 1` bits of either sign, with `zeros` a
    /// third of them zero.
    fn entry(next: &mut impl FnMut() -> u32, zeros: bool, most: u32) -> Iq<18> {
        let bits = next() % most;
        let v = (next() >> (31 - bits.min(31))) as i32;
        let v = if next().is_multiple_of(2) {
            v
        } else {
            v.wrapping_neg()
        };
        Iq::<18>::from_raw(if zeros && next().is_multiple_of(3) {
            0
        } else {
            v
        })
    }

    /// `magnitude` with a random sign.
    fn signed(next: &mut impl FnMut() -> u32, magnitude: u32) -> Iq<18> {
        let v = magnitude as i32;
        Iq::<18>::from_raw(if next().is_multiple_of(2) { v } else { -v })
    }

    #[test]
    fn rows_summed_at_once_are_the_rows_recorded_term_by_term() {
        let mut next = numbers(0x9e37_79b9_7f4a_7c15);
        let costs = CostTable::shipped();
        let (mut fast, mut recorded) = (Cpu::new(&costs), Cpu::new(&costs));
        let mut events = 0;
        for _ in 0..20_000 {
            // entries of 0 to 31 bits, a third of them zero
            let row: [Iq<18>; 6] = core::array::from_fn(|_| entry(&mut next, true, 32));
            let x: [Iq<18>; 6] = core::array::from_fn(|_| entry(&mut next, false, 32));
            let a = fast.dot_uncharged(&row, &x);
            let b = recorded.dot_recorded(&row, &x);
            assert_eq!(a, b, "{row:?} · {x:?}");
            events = recorded.events().total();
            assert_eq!(fast.events().total(), events);
        }
        assert!(events > 1000, "wrapping rows are among them ({events})");
        assert_eq!(fast.events().log(), recorded.events().log());
    }

    /// A matrix product with the matrix's shape known beforehand gives the
    /// values, cycles and event records of [`Cpu::mat_vec`], on vectors
    /// that the shape's bound lets through unwatched, on ones whose
    /// products' sizes do, and on ones that are watched.
    #[test]
    fn a_shaped_product_is_the_product() {
        let mut next = numbers(0x2545_f491_4f6c_dd1d);
        let costs = CostTable::shipped();
        let (mut shaped, mut plain) = (Cpu::new(&costs), Cpu::new(&costs));
        let (mut unwatched, mut by_size, mut watched) = (0, 0, 0);
        for _ in 0..40_000 {
            let (m, x): ([[Iq<18>; 6]; 5], [Iq<18>; 6]) = if next().is_multiple_of(4) {
                // diagonal, entries of 1 to 2 and states of 30 bits: each
                // row fits 32 bits, the bound over the columns does not
                let mut m = [[Iq::ZERO; 6]; 5];
                for (i, row) in m.iter_mut().enumerate() {
                    let magnitude = (1 << 18) + (next() >> 14);
                    row[i] = signed(&mut next, magnitude);
                }
                let x = core::array::from_fn(|_| {
                    let magnitude = next() >> 2;
                    signed(&mut next, magnitude)
                });
                (m, x)
            } else {
                let m =
                    core::array::from_fn(|_| core::array::from_fn(|_| entry(&mut next, true, 24)));
                let most = 1 + next() % 32;
                (m, core::array::from_fn(|_| entry(&mut next, false, most)))
            };
            let shape = RowsShape::of(&m);
            let sized = m.iter().all(|row| {
                let size = row
                    .iter()
                    .zip(&x)
                    .map(|(a, xj)| ((a.raw() as i64 * xj.raw() as i64) >> 18).unsigned_abs());
                size.sum::<u64>() <= i32::MAX as u64
            });
            if shape.fits(&x) {
                unwatched += 1;
            } else if sized {
                by_size += 1;
            } else {
                watched += 1;
            }
            let a = shaped.mat_vec_shaped(&m, &x, &shape);
            let b = plain.mat_vec(&m, &x);
            assert_eq!(a, b, "{m:?} {x:?}");
            assert_eq!(
                shaped.ledger().frame_cycles(),
                plain.ledger().frame_cycles()
            );
        }
        let paths = [unwatched, by_size, watched];
        assert!(paths.iter().all(|&n| n > 500), "{paths:?}");
        let events = plain.events().total();
        assert!(
            events > 100,
            "rows that raise events are among them ({events})"
        );
        assert_eq!(shaped.events().log(), plain.events().log());
        assert_eq!(shaped.events().total(), plain.events().total());
    }
}
