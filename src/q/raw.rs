//! IQmath operations on raw 32-bit integers with the format `q` as a run-time
//! value. [`Iq`](super::Iq) calls these with `q` a constant, so they inline to
//! the same code; host code that handles a format chosen at run time (a
//! calibration entry, `drivebench q`) calls them directly.
//!
//! Every function returns the value the C28x would produce and the [`Event`]
//! it raised, if any. Nothing here panics for any operand.

use super::Event;

/// Result of an operation: the value the DSP produces, and the event, if any.
pub type Raw = (i32, Option<Event>);

#[inline(always)]
fn wrap64(r: i64) -> Raw {
    let v = r as i32;
    (
        v,
        if v as i64 != r {
            Some(Event::Wrap)
        } else {
            None
        },
    )
}

#[inline(always)]
fn sat64(r: i64) -> Raw {
    if r > i32::MAX as i64 {
        (i32::MAX, Some(Event::Saturate))
    } else if r < i32::MIN as i64 {
        (i32::MIN, Some(Event::Saturate))
    } else {
        (r as i32, None)
    }
}

/// `a + b`, wrapping like the 32-bit ACC (`ADDL`).
#[inline(always)]
pub fn add(a: i32, b: i32) -> Raw {
    let (v, o) = a.overflowing_add(b);
    (v, o.then_some(Event::Wrap))
}

/// `a - b`, wrapping like the 32-bit ACC (`SUBL`).
#[inline(always)]
pub fn sub(a: i32, b: i32) -> Raw {
    let (v, o) = a.overflowing_sub(b);
    (v, o.then_some(Event::Wrap))
}

/// `-a`; `-MIN` wraps to `MIN` (`NEG ACC` with OVM = 0).
#[inline(always)]
pub fn neg(a: i32) -> Raw {
    let (v, o) = a.overflowing_neg();
    (v, o.then_some(Event::Wrap))
}

/// `_IQNmpy(a, b)`: the 64-bit product arithmetic-shifted right by `q`
/// (`IMPYL`/`QMPYL`/`LSL64 ACC:P,#(32-q)`), i.e. truncated toward −∞, then
/// the low 32 bits kept: wraps on overflow.
#[inline(always)]
pub fn mpy(a: i32, b: i32, q: u32) -> Raw {
    wrap64((a as i64 * b as i64) >> q)
}

/// `_IQmpyIQX(a, qa, b, qb)` with the result in format `qr`: the 64-bit
/// product of two numbers in different formats, arithmetic-shifted right by
/// `qa + qb − qr` (truncation toward −∞), low 32 bits kept: wraps. Requires
/// `qa + qb >= qr`.
#[inline(always)]
pub fn mpy_iqx(a: i32, qa: u32, b: i32, qb: u32, qr: u32) -> Raw {
    wrap64((a as i64 * b as i64) >> (qa + qb - qr))
}

/// `_IQNrmpy(a, b)`: like [`mpy`] but rounded: half an LSB (`1 << (q-1)`) is
/// added to the 64-bit product before the shift, so ties round toward +∞.
/// Wraps on overflow.
#[inline(always)]
pub fn rmpy(a: i32, b: i32, q: u32) -> Raw {
    wrap64((a as i64 * b as i64 + (1i64 << (q - 1))) >> q)
}

/// `_IQNrmpy(a, b)` on numbers in different formats: `a` in `qa` times `b`
/// in `qb`, rounded to nearest into `qr`, i.e. TI's `_IQNrmpy` with
/// N = `qa + qb − qr` (`_IQ28rmpy(J, δ)` is a Q18 Jacobian times a Q28 δ,
/// the product in Q18). Half an LSB of the result is added to the 64-bit
/// product before the shift (ties toward +∞); wraps on overflow. Requires
/// `qa + qb > qr`.
#[inline(always)]
pub fn rmpy_iqx(a: i32, qa: u32, b: i32, qb: u32, qr: u32) -> Raw {
    rmpy(a, b, qa + qb - qr)
}

/// `_IQNrsmpy(a, b)`: rounded like [`rmpy`], then saturated to
/// `[i32::MIN, i32::MAX]` instead of wrapping.
#[inline(always)]
pub fn rsmpy(a: i32, b: i32, q: u32) -> Raw {
    sat64((a as i64 * b as i64 + (1i64 << (q - 1))) >> q)
}

/// `_IQNdiv(num, den)`: `num / den` in the same format, rounded to nearest
/// (ties toward +∞, as the final `ADDUL`/`ASR64 #1` of TI's `IQNdiv.asm`
/// rounds) and saturated: `0x7FFFFFFF` on positive overflow, `0x80000000` on
/// negative overflow, and `0x7FFFFFFF` when `den == 0` (IQmath v1.4).
///
/// TI computes the quotient by a table look-up and two Newton–Raphson steps
/// that reach 32-bit accuracy; the bench models the correctly rounded
/// quotient, which that procedure is designed to deliver.
#[inline]
pub fn div(num: i32, den: i32, q: u32) -> Raw {
    if den == 0 {
        return (i32::MAX, Some(Event::Saturate));
    }
    // floor((2·num·2^q + den) / (2·den)) for den > 0 is round-half-up of the
    // exact quotient; flip both signs first so the divisor is positive.
    let (n, d) = if den < 0 {
        (-(num as i64), -(den as i64))
    } else {
        (num as i64, den as i64)
    };
    sat64(((n << (q + 1)) + d).div_euclid(2 * d))
}

/// `_IQNsqrt(a)`: √a in the same format, rounded to nearest; 0 for `a <= 0`
/// (a negative input is a [`Event::Domain`] event: the DSP returns 0 without
/// complaint, the bench counts it).
#[inline]
pub fn sqrt(a: i32, q: u32) -> Raw {
    if a <= 0 {
        return (0, if a < 0 { Some(Event::Domain) } else { None });
    }
    // value·2^q = sqrt(a/2^q)·2^q = sqrt(a·2^q); at most sqrt(2^61) < 2^31.
    let n = (a as u64) << q;
    let r = n.isqrt();
    // round to nearest: (r + ½)² = r² + r + ¼ < n  ⇔  n − r² > r
    let r = if n - r * r > r { r + 1 } else { r };
    (r as i32, None)
}

/// `_IQmpyI32(a, n)`: an IQ number times a plain 32-bit integer, result in
/// the same IQ format. IQmathLib.h makes it the C product `(A) * (B)` of two
/// longs, so it wraps.
#[inline(always)]
pub fn mpy_i32(a: i32, n: i32) -> Raw {
    wrap64(a as i64 * n as i64)
}

/// `_IQmpyI32int(a, n)`: the integer part of `a · n` (a plain integer),
/// truncated toward −∞ and saturated to the 32-bit range.
#[inline(always)]
pub fn mpy_i32_int(a: i32, n: i32, q: u32) -> Raw {
    sat64((a as i64 * n as i64) >> q)
}

/// Converts from format `from` to format `to` (`_IQNtoIQ`, `_IQtoIQN`):
/// a left shift when gaining fraction bits (wraps: the bits shifted out are
/// lost), an arithmetic right shift when losing them (truncates toward −∞).
#[inline(always)]
pub fn convert(a: i32, from: u32, to: u32) -> Raw {
    if to >= from {
        wrap64((a as i64) << (to - from))
    } else {
        (a >> (from - to), None)
    }
}

/// `_IQsat(a, pos, neg)`: clamps `a` into `[neg, pos]`.
#[inline(always)]
pub fn sat(a: i32, pos: i32, neg: i32) -> Raw {
    if a > pos {
        (pos, Some(Event::Saturate))
    } else if a < neg {
        (neg, Some(Event::Saturate))
    } else {
        (a, None)
    }
}

/// `_IQabs(a)`: `labs`, the `ABS ACC` instruction; with OVM = 0 (C code)
/// `|MIN|` stays `MIN` and sets V.
#[inline(always)]
pub fn abs(a: i32) -> Raw {
    let (v, o) = a.overflowing_abs();
    (v, o.then_some(Event::Wrap))
}
