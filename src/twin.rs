//! The f64 twin: the firmware's estimators run on floating point, same
//! algorithm, same rates, same order, no quantisation and no wrap. Comparing
//! a fixed-point replay with its twin separates quantisation error from a
//! change of algorithm. Host side only.

use crate::cpu::Arith;

/// f64 arithmetic behind the firmware's [`Arith`] interface: the format of a
/// number is only a label; nothing is charged or counted.
#[derive(Debug, Clone, Copy, Default)]
pub struct Float;

impl Arith for Float {
    type Num<const Q: u32> = f64;
    type Value = f64;

    #[inline(always)]
    fn export<const Q: u32>(n: f64) -> f64 {
        n
    }
    #[inline(always)]
    fn export_count(n: u32) -> f64 {
        n as f64
    }
    #[inline(always)]
    fn zero<const Q: u32>() -> f64 {
        0.0
    }
    #[inline(always)]
    fn one<const Q: u32>() -> f64 {
        1.0
    }
    #[inline(always)]
    fn add<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        a + b
    }
    #[inline(always)]
    fn sub<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        a - b
    }
    #[inline(always)]
    fn neg<const Q: u32>(&mut self, a: f64) -> f64 {
        -a
    }
    #[inline(always)]
    fn abs<const Q: u32>(&mut self, a: f64) -> f64 {
        a.abs()
    }
    #[inline(always)]
    fn mpy<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        a * b
    }
    #[inline(always)]
    fn mpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: f64, b: f64) -> f64 {
        a * b
    }
    #[inline(always)]
    fn rmpy_iqx<const Q: u32, const B: u32, const R: u32>(&mut self, a: f64, b: f64) -> f64 {
        a * b
    }
    /// Division; by zero gives the largest f64, like `_IQdiv`'s saturation.
    #[inline(always)]
    fn div<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        if b == 0.0 {
            f64::MAX
        } else {
            a / b
        }
    }
    #[inline(always)]
    fn sat<const Q: u32>(&mut self, a: f64, pos: f64, neg: f64) -> f64 {
        a.clamp(neg, pos)
    }
    #[inline(always)]
    fn mpy_i32<const Q: u32>(&mut self, a: f64, n: i32) -> f64 {
        a * n as f64
    }
    #[inline(always)]
    fn convert<const Q: u32, const P: u32>(&mut self, a: f64) -> f64 {
        a
    }
    /// The same bits in format P are the value times 2^(Q−P).
    #[inline(always)]
    fn reinterpret<const Q: u32, const P: u32>(a: f64) -> f64 {
        a * ((Q as f64) - (P as f64)).exp2()
    }
    #[inline(always)]
    fn wrapping_add<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        a + b
    }
    #[inline(always)]
    fn wrapping_sub<const Q: u32>(&mut self, a: f64, b: f64) -> f64 {
        a - b
    }
    /// The default's sum, bit for bit, without a branch: the terms of the
    /// non-zero entries added in order to −0, which adds exactly (−0 + p
    /// is p, a signed zero and a NaN included), a zero entry adding −0,
    /// and a row without a term +0 as the default gives.
    #[inline(always)]
    fn dot<const N: usize, const Q: u32>(&mut self, row: &[f64; N], x: &[f64; N]) -> f64 {
        let mut acc = -0.0;
        let mut any = false;
        for (&a, &xj) in row.iter().zip(x) {
            let term = a != 0.0;
            acc += if term { a * xj } else { -0.0 };
            any |= term;
        }
        if any {
            acc
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default's sum: the first term, then each next one added.
    fn by_terms<const N: usize>(row: &[f64; N], x: &[f64; N]) -> f64 {
        let mut acc: Option<f64> = None;
        for (&a, &xj) in row.iter().zip(x) {
            if a != 0.0 {
                let p = a * xj;
                acc = Some(acc.map_or(p, |s| s + p));
            }
        }
        acc.unwrap_or(0.0)
    }

    /// [`Float::dot`] is the default's sum bit for bit, over rows of
    /// signed zeros, infinities and NaN among ordinary values.
    #[test]
    fn the_twins_row_sum_is_the_defaults() {
        let special = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            3.5e-310,
        ];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            seed >> 11
        };
        let mut value = || {
            let r = next();
            if r % 3 == 0 {
                special[(r / 3 % special.len() as u64) as usize]
            } else {
                (r as f64 / (1u64 << 53) as f64 - 0.5) * 1e3
            }
        };
        for _ in 0..100_000 {
            let row: [f64; 6] = core::array::from_fn(|_| value());
            let x: [f64; 6] = core::array::from_fn(|_| value());
            let a = Float.dot::<6, 18>(&row, &x);
            let b = by_terms(&row, &x);
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{row:?} {x:?}"
            );
        }
        assert_eq!(
            Float.dot::<2, 18>(&[0.0, -0.0], &[-1.0, 1.0]).to_bits(),
            0.0f64.to_bits()
        );
    }
}
