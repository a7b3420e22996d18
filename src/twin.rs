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
}
