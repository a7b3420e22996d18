//! Fixed-point matrix–vector products as the firmware's C code writes them:
//! one `_IQmpy` per entry, summed with wrapping adds, each product truncated
//! on its own. Entries that are exactly zero in the calibration are terms the
//! C code does not contain, so they cost nothing.

use crate::cpu::Arith;

/// `row · x` ([`Arith::dot`]): one multiply per non-zero entry and one
/// add per term after the first.
#[inline(always)]
pub fn dot<A: Arith, const N: usize, const Q: u32>(
    ar: &mut A,
    row: &[A::Num<Q>; N],
    x: &[A::Num<Q>; N],
) -> A::Num<Q> {
    ar.dot(row, x)
}

/// `M x` for an `R × C` matrix ([`Arith::mat_vec`]): [`dot`] of each row.
#[inline(always)]
pub fn mat_vec<A: Arith, const R: usize, const C: usize, const Q: u32>(
    ar: &mut A,
    m: &[[A::Num<Q>; C]; R],
    x: &[A::Num<Q>; C],
) -> [A::Num<Q>; R] {
    ar.mat_vec(m, x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::{CostTable, Cpu, Op};
    use crate::q::I14Q18;

    /// A real value in I14Q18 (host-side test helper).
    macro_rules! q {
        ($x:expr) => {
            I14Q18::from_f64($x).unwrap()
        };
    }

    #[test]
    fn products_truncate_one_by_one_and_zeros_cost_nothing() {
        let costs = CostTable::shipped();
        let mut cpu = Cpu::new(&costs);
        let m = [[q!(0.5), I14Q18::ZERO, q!(-2.0)], [I14Q18::ZERO; 3]];
        let x = [q!(3.0), q!(100.0), I14Q18::from_raw(-1)];
        let y = mat_vec(&mut cpu, &m, &x);
        // 0.5·3 = 1.5 exactly; −2 × (−1 LSB) = +2 LSB
        assert_eq!(y[0].raw(), q!(1.5).raw() + 2);
        assert_eq!(y[1], I14Q18::ZERO);
        // two multiplies and one add, nothing for the zero row
        let expected = 2 * costs.cycles(Op::IqMpy) + costs.cycles(Op::Add);
        assert_eq!(cpu.ledger().frame_cycles(), expected);
    }
}
