//! Second-order IIR section in direct form I, the RLS pre-filter (§6.3.2: a
//! 10 Hz 2nd-order Butterworth low-pass on torque and acceleration).
//!
//! `y[k] = b0 x[k] + b1 x[k-1] + b2 x[k-2] − a1 y[k-1] − a2 y[k-2]`, one
//! `_IQmpy` per term; a large input spike can wrap the sum (Fig. 6.23), which
//! the ledger counts.

use super::linalg::dot;
use crate::cpu::Arith;
use crate::cpu::Op;

/// Coefficients, with the feedback ones stored negated (`−a1`, `−a2`) so the
/// update is a single dot product.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiquadCoefficients<A: Arith, const Q: u32> {
    /// `[b0, b1, b2, −a1, −a2]`.
    pub taps: [A::Num<Q>; 5],
}

/// Filter memory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad<A: Arith, const Q: u32> {
    /// `[x[k-1], x[k-2], y[k-1], y[k-2]]`.
    pub memory: [A::Num<Q>; 4],
}

impl<A: Arith, const Q: u32> Default for Biquad<A, Q> {
    fn default() -> Self {
        Biquad {
            memory: [A::zero(); 4],
        }
    }
}

impl<A: Arith, const Q: u32> Biquad<A, Q> {
    /// Filters one sample.
    pub fn step(&mut self, ar: &mut A, c: &BiquadCoefficients<A, Q>, x: A::Num<Q>) -> A::Num<Q> {
        let [x1, x2, y1, y2] = self.memory;
        let y = dot(ar, &c.taps, &[x, x1, x2, y1, y2]);
        self.memory = [x, x1, y, y1];
        for _ in 0..4 {
            ar.charge(Op::Store);
        }
        y
    }

    /// Sets the memory to the steady state for a constant input `x`, as when
    /// the filter has been fed `x` for ever (needs the DC gain, 1 for a
    /// low-pass).
    pub fn settle(&mut self, x: A::Num<Q>) {
        self.memory = [x; 4];
    }

    /// The last output.
    pub fn output(&self) -> A::Num<Q> {
        self.memory[2]
    }
}
