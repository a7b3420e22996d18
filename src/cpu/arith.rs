//! The arithmetic an estimator is written against. Each estimator is written
//! once, generic over [`Arith`], and runs three ways:
//!
//! - on [`Cpu`]: IQ numbers with IQmath semantics, every operation charged to
//!   the cycle ledger and every overflow counted — the emulated firmware;
//! - on [`Plain`]: the same IQ integers with no ledger and no event counting —
//!   the baseline for the bench's own overhead;
//! - on the host's f64 twin (`crate::twin::Float`): the same algorithm in
//!   floating point, so quantisation error can be told apart from a change of
//!   algorithm.
//!
//! `Num<Q>` is the number type of a value held in format `Q`; for the twin the
//! format is only a label.

use core::fmt::Debug;

use super::task::Task;
use super::{BlockId, Cpu, Op, RowsShape};
use crate::q::Iq;

/// Arithmetic with the firmware's operations.
pub trait Arith {
    /// A number held in IQ format `Q`.
    type Num<const Q: u32>: Copy + PartialEq + PartialOrd + Debug;
    /// A value as a state frame records it: the raw integer for IQ numbers,
    /// the number itself for the f64 twin.
    type Value: Copy + Debug + Default;

    /// A number as the frame records it.
    fn export<const Q: u32>(n: Self::Num<Q>) -> Self::Value;
    /// A counter or flag as the frame records it.
    fn export_count(n: u32) -> Self::Value;

    /// Zero.
    fn zero<const Q: u32>() -> Self::Num<Q>;
    /// One.
    fn one<const Q: u32>() -> Self::Num<Q>;
    /// `a + b` (wraps on the DSP).
    fn add<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    /// `a - b` (wraps on the DSP).
    fn sub<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    /// `-a`.
    fn neg<const Q: u32>(&mut self, a: Self::Num<Q>) -> Self::Num<Q>;
    /// `|a|`.
    fn abs<const Q: u32>(&mut self, a: Self::Num<Q>) -> Self::Num<Q>;
    /// `_IQmpy(a, b)`.
    fn mpy<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    /// `_IQmpyIQX`: `a` (format Q) times `b` (format B), in format R.
    fn mpy_iqx<const Q: u32, const B: u32, const R: u32>(
        &mut self,
        a: Self::Num<Q>,
        b: Self::Num<B>,
    ) -> Self::Num<R>;
    /// `_IQNrmpy(a, b)` with N = `Q + B − R`: `a` (format Q) times `b`
    /// (format B), rounded to nearest into format R, where `_IQmpyIQX`
    /// truncates toward −∞.
    fn rmpy_iqx<const Q: u32, const B: u32, const R: u32>(
        &mut self,
        a: Self::Num<Q>,
        b: Self::Num<B>,
    ) -> Self::Num<R>;
    /// `_IQsat(a, pos, neg)`.
    fn sat<const Q: u32>(
        &mut self,
        a: Self::Num<Q>,
        pos: Self::Num<Q>,
        neg: Self::Num<Q>,
    ) -> Self::Num<Q>;
    /// `_IQdiv(a, b)`.
    fn div<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    /// `_IQmpyI32(a, n)`.
    fn mpy_i32<const Q: u32>(&mut self, a: Self::Num<Q>, n: i32) -> Self::Num<Q>;
    /// `_IQtoIQN`: the value in format `P`.
    fn convert<const Q: u32, const P: u32>(&mut self, a: Self::Num<Q>) -> Self::Num<P>;
    /// The same bits read in format `P`: the value times 2^(Q−P). Free on
    /// the DSP (a change of interpretation); how `_IQ18div(1024, m)` yields
    /// 1/m in Q28.
    fn reinterpret<const Q: u32, const P: u32>(a: Self::Num<Q>) -> Self::Num<P>;
    /// Modular add for positions that are meant to wrap (no event). The twin
    /// does not wrap: its positions simply grow.
    fn wrapping_add<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    /// Modular difference of two wrapping positions.
    fn wrapping_sub<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> Self::Num<Q>;
    // Cost accounting: the defaults are for arithmetics that keep none (the
    // plain integers, the f64 twin); the emulated CPU overrides them.

    /// A conditional branch: charges it and returns `taken`.
    #[inline(always)]
    fn branch(&mut self, taken: bool) -> bool {
        taken
    }
    /// Charges an operation with no value (load, store, compare, call ...).
    #[inline(always)]
    fn charge(&mut self, _op: Op) {}
    /// Registers a named block (set-up only).
    fn register_block(&mut self, _name: &str) -> BlockId {
        BlockId::UNATTRIBUTED
    }
    /// Runs `f` as block `id`.
    #[inline(always)]
    fn block<R>(&mut self, _id: BlockId, f: impl FnOnce(&mut Self) -> R) -> R {
        f(self)
    }
    /// Runs `f(self, i)` for each `i` of `calls`, each as block `id`
    /// ([`Arith::block`]), calls that each cost the same (straight code, no
    /// branch: the CPU takes the dearest call to be their mean,
    /// [`Cpu::block_each_alike`]).
    #[inline(always)]
    fn block_each_alike(
        &mut self,
        id: BlockId,
        calls: core::ops::Range<u8>,
        mut f: impl FnMut(&mut Self, u8),
    ) {
        for i in calls {
            self.block(id, |ar| f(ar, i));
        }
    }
    /// Runs one task's work (the CPU accounts its cycles to the task).
    #[inline(always)]
    fn task(&mut self, _task: Task, f: impl FnOnce(&mut Self)) {
        f(self)
    }
    /// Closes a 1 ms frame against `budget` cycles (the CPU's ledger keeps
    /// its statistics; other arithmetics have nothing to close).
    #[inline(always)]
    fn end_frame(&mut self, _budget: u32) {}

    /// A row of a matrix product as the C code writes it, `Σ _IQmpy(row[j],
    /// x[j])`: one multiply per non-zero entry, one add per term after the
    /// first, each product truncated on its own. Zero entries are terms the
    /// code does not contain and cost nothing.
    #[inline(always)]
    fn dot<const N: usize, const Q: u32>(
        &mut self,
        row: &[Self::Num<Q>; N],
        x: &[Self::Num<Q>; N],
    ) -> Self::Num<Q> {
        let mut acc: Option<Self::Num<Q>> = None;
        for (&a, &xj) in row.iter().zip(x) {
            if a != Self::zero() {
                let p = self.mpy(a, xj);
                acc = Some(match acc {
                    None => p,
                    Some(s) => self.add(s, p),
                });
            }
        }
        acc.unwrap_or(Self::zero())
    }

    /// `M x` for an `R × C` matrix: [`Arith::dot`] of each row.
    #[inline(always)]
    fn mat_vec<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Self::Num<Q>; C]; R],
        x: &[Self::Num<Q>; C],
    ) -> [Self::Num<Q>; R] {
        // a plain loop, not `array::from_fn`, whose closure stayed a call per
        // row (perf: the largest single symbol of the emulated kf5 replay)
        let mut y = [Self::zero(); R];
        for (yi, row) in y.iter_mut().zip(m) {
            *yi = self.dot(row, x);
        }
        y
    }

    /// What [`Arith::mat_vec_shaped`] may know of a constant matrix `m`,
    /// found once, when its calibration is loaded: nothing, for
    /// arithmetics that keep no cost.
    #[inline(always)]
    fn shape<const R: usize, const C: usize, const Q: u32>(
        _m: &[[Self::Num<Q>; C]; R],
    ) -> RowsShape {
        RowsShape::default()
    }

    /// [`Arith::mat_vec`] of a constant matrix whose [`Arith::shape`] is
    /// `shape`: the same values, cycles and events.
    #[inline(always)]
    fn mat_vec_shaped<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Self::Num<Q>; C]; R],
        x: &[Self::Num<Q>; C],
        _shape: &RowsShape,
    ) -> [Self::Num<Q>; R] {
        self.mat_vec(m, x)
    }

    /// `a × r` where `r` is a reciprocal computed offline and the code
    /// multiplies instead of dividing: the multiply's value, priced as the
    /// multiply, or as the divide when the pricing undoes that
    /// optimisation ([`crate::cpu::Optimisation::Reciprocals`]).
    #[inline(always)]
    fn mpy_reciprocal<const Q: u32>(&mut self, a: Self::Num<Q>, r: Self::Num<Q>) -> Self::Num<Q> {
        self.mpy(a, r)
    }

    /// Prices the direct form of a kf5/kf6 prediction when the pricing undoes
    /// the position-difference form: `rows()` counts the rows with a term on
    /// Δ = θm − dv, each of which the direct form multiplies twice. Nothing
    /// is computed.
    #[inline(always)]
    fn price_direct_positions(&mut self, _rows: impl FnOnce() -> u32) {}

    /// Prices a complete mass correction (6.51–6.55) on a step with none in
    /// progress, when the pricing has the matrices recomputed every step
    /// ([`crate::cpu::Build::mass_correction_every_step`]): `entries()`
    /// gives the matrix entries with a Jacobian term and all entries. Nothing
    /// is computed.
    #[inline(always)]
    fn price_idle_mass_correction(
        &mut self,
        _block: BlockId,
        _entries: impl FnOnce() -> (u32, u32),
    ) {
    }

    /// `a < b`, as compare and branch.
    #[inline(always)]
    fn lt<const Q: u32>(&mut self, a: Self::Num<Q>, b: Self::Num<Q>) -> bool {
        self.charge(Op::Compare);
        self.branch(a < b)
    }
}

impl Arith for Cpu {
    type Num<const Q: u32> = Iq<Q>;
    type Value = i32;

    #[inline(always)]
    fn export<const Q: u32>(n: Iq<Q>) -> i32 {
        n.raw()
    }
    #[inline(always)]
    fn export_count(n: u32) -> i32 {
        n as i32
    }

    #[inline(always)]
    fn zero<const Q: u32>() -> Iq<Q> {
        Iq::ZERO
    }
    #[inline(always)]
    fn one<const Q: u32>() -> Iq<Q> {
        Iq::ONE
    }
    #[inline(always)]
    fn add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::add(self, a, b)
    }
    #[inline(always)]
    fn sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::sub(self, a, b)
    }
    #[inline(always)]
    fn neg<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        Cpu::neg(self, a)
    }
    #[inline(always)]
    fn abs<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        Cpu::abs(self, a)
    }
    #[inline(always)]
    fn mpy<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::mpy(self, a, b)
    }
    #[inline(always)]
    fn mpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: Iq<Q>, b: Iq<B>) -> Iq<R> {
        Cpu::mpy_iqx(self, a, b)
    }
    #[inline(always)]
    fn rmpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: Iq<Q>, b: Iq<B>) -> Iq<R> {
        Cpu::rmpy_iqx(self, a, b)
    }
    #[inline(always)]
    fn div<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::div(self, a, b)
    }
    #[inline(always)]
    fn sat<const Q: u32>(&mut self, a: Iq<Q>, pos: Iq<Q>, neg: Iq<Q>) -> Iq<Q> {
        Cpu::sat(self, a, pos, neg)
    }
    #[inline(always)]
    fn mpy_i32<const Q: u32>(&mut self, a: Iq<Q>, n: i32) -> Iq<Q> {
        Cpu::mpy_i32(self, a, n)
    }
    #[inline(always)]
    fn convert<const Q: u32, const P: u32>(&mut self, a: Iq<Q>) -> Iq<P> {
        Cpu::convert(self, a)
    }
    #[inline(always)]
    fn reinterpret<const Q: u32, const P: u32>(a: Iq<Q>) -> Iq<P> {
        Iq::from_raw(a.raw())
    }
    #[inline(always)]
    fn wrapping_add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::wrapping_add(self, a, b)
    }
    #[inline(always)]
    fn wrapping_sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        Cpu::wrapping_sub(self, a, b)
    }
    #[inline(always)]
    fn branch(&mut self, taken: bool) -> bool {
        Cpu::branch(self, taken)
    }
    #[inline(always)]
    fn charge(&mut self, op: Op) {
        Cpu::charge(self, op)
    }
    fn register_block(&mut self, name: &str) -> BlockId {
        Cpu::register_block(self, name)
    }
    #[inline(always)]
    fn block<R>(&mut self, id: BlockId, f: impl FnOnce(&mut Self) -> R) -> R {
        Cpu::block(self, id, f)
    }
    #[inline(always)]
    fn block_each_alike(
        &mut self,
        id: BlockId,
        calls: core::ops::Range<u8>,
        f: impl FnMut(&mut Self, u8),
    ) {
        Cpu::block_each_alike(self, id, calls, f)
    }
    #[inline(always)]
    fn task(&mut self, task: Task, f: impl FnOnce(&mut Self)) {
        Cpu::task(self, task, f)
    }
    /// The same values, cycles and events as the default, with the cycles of
    /// the row charged once: one add to the ledger per row instead of two
    /// per term keeps the ledger's counter out of the products' critical
    /// path.
    #[inline(always)]
    fn dot<const N: usize, const Q: u32>(&mut self, row: &[Iq<Q>; N], x: &[Iq<Q>; N]) -> Iq<Q> {
        Cpu::dot(self, row, x)
    }
    #[inline(always)]
    fn end_frame(&mut self, budget: u32) {
        self.close_frame(budget);
    }
    /// The same values, cycles and events as the default, the whole matrix
    /// charged once.
    #[inline(always)]
    fn mat_vec<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Iq<Q>; C]; R],
        x: &[Iq<Q>; C],
    ) -> [Iq<Q>; R] {
        Cpu::mat_vec(self, m, x)
    }

    fn shape<const R: usize, const C: usize, const Q: u32>(m: &[[Iq<Q>; C]; R]) -> RowsShape {
        RowsShape::of(m)
    }
    /// The same values, cycles and events as the default, the counts of
    /// terms known beforehand and, when no product or sum can leave 32
    /// bits, no event watched for ([`Cpu::mat_vec_shaped`]).
    #[inline(always)]
    fn mat_vec_shaped<const R: usize, const C: usize, const Q: u32>(
        &mut self,
        m: &[[Iq<Q>; C]; R],
        x: &[Iq<Q>; C],
        shape: &RowsShape,
    ) -> [Iq<Q>; R] {
        Cpu::mat_vec_shaped(self, m, x, shape)
    }

    #[inline(always)]
    fn mpy_reciprocal<const Q: u32>(&mut self, a: Iq<Q>, r: Iq<Q>) -> Iq<Q> {
        // the product, priced as the _IQdiv it stands for when undone
        let op = if self.ledger().pricing.divide_reciprocals {
            Op::IqDiv
        } else {
            Op::IqMpy
        };
        self.take(op, a.mpy(r))
    }
    fn price_idle_mass_correction(&mut self, block: BlockId, entries: impl FnOnce() -> (u32, u32)) {
        let pricing = self.ledger().pricing;
        if pricing.mass_correction_every_step {
            self.block(block, |cpu| cpu.price_mass_correction(pricing, entries));
        }
    }
    fn price_direct_positions(&mut self, rows: impl FnOnce() -> u32) {
        if self.ledger().pricing.direct_positions {
            // per row one more multiply and add; no Δ = θm − dv to form and
            // no wrapping adds on the two position rows
            let n = rows();
            self.charge_n(Op::IqMpy, n);
            self.charge_n(Op::Add, n.saturating_sub(3));
        }
    }
}

/// The firmware's integers with nothing else: no cycle ledger, no event
/// counting. Same values as [`Cpu`], bit for bit.
#[derive(Debug, Clone, Copy, Default)]
pub struct Plain;

impl Arith for Plain {
    type Num<const Q: u32> = Iq<Q>;
    type Value = i32;

    #[inline(always)]
    fn export<const Q: u32>(n: Iq<Q>) -> i32 {
        n.raw()
    }
    #[inline(always)]
    fn export_count(n: u32) -> i32 {
        n as i32
    }

    #[inline(always)]
    fn zero<const Q: u32>() -> Iq<Q> {
        Iq::ZERO
    }
    #[inline(always)]
    fn one<const Q: u32>() -> Iq<Q> {
        Iq::ONE
    }
    #[inline(always)]
    fn add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.wrapping_add(b)
    }
    #[inline(always)]
    fn sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.wrapping_sub(b)
    }
    #[inline(always)]
    fn neg<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        a.neg().ignore_event()
    }
    #[inline(always)]
    fn abs<const Q: u32>(&mut self, a: Iq<Q>) -> Iq<Q> {
        a.abs().ignore_event()
    }
    #[inline(always)]
    fn mpy<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.mpy(b).ignore_event()
    }
    #[inline(always)]
    fn mpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: Iq<Q>, b: Iq<B>) -> Iq<R> {
        a.mpy_iqx::<B, R>(b).ignore_event()
    }
    #[inline(always)]
    fn rmpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: Iq<Q>, b: Iq<B>) -> Iq<R> {
        a.rmpy_iqx::<B, R>(b).ignore_event()
    }
    #[inline(always)]
    fn div<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.div(b).ignore_event()
    }
    #[inline(always)]
    fn sat<const Q: u32>(&mut self, a: Iq<Q>, pos: Iq<Q>, neg: Iq<Q>) -> Iq<Q> {
        a.sat(pos, neg).ignore_event()
    }
    #[inline(always)]
    fn mpy_i32<const Q: u32>(&mut self, a: Iq<Q>, n: i32) -> Iq<Q> {
        a.mpy_i32(n).ignore_event()
    }
    #[inline(always)]
    fn convert<const Q: u32, const P: u32>(&mut self, a: Iq<Q>) -> Iq<P> {
        a.convert::<P>().ignore_event()
    }
    #[inline(always)]
    fn reinterpret<const Q: u32, const P: u32>(a: Iq<Q>) -> Iq<P> {
        Iq::from_raw(a.raw())
    }
    #[inline(always)]
    fn wrapping_add<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.wrapping_add(b)
    }
    #[inline(always)]
    fn wrapping_sub<const Q: u32>(&mut self, a: Iq<Q>, b: Iq<Q>) -> Iq<Q> {
        a.wrapping_sub(b)
    }
}
