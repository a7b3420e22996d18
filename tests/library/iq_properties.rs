//! IQmath semantics against an independent i128 reference, for every
//! operation, over random operands and the edge cases where implementations
//! differ (±max, 0, −1, one LSB, negative products whose shift must floor).
//!
//! The references below use i128 floor division and explicit modular
//! reduction, not shifts or Rust's wrapping ops, so a shift or rounding in
//! `drivebench::q` that differs from IQmath's disagrees with them.

use drivebench::q::{raw, Event, Iq, I14Q18, I16Q16, I9Q23};
use proptest::prelude::*;

const EDGES: [i32; 15] = [
    i32::MIN,
    i32::MIN + 1,
    -(1 << 18) - 1,
    -(1 << 17),
    -3,
    -2,
    -1,
    0,
    1,
    2,
    3,
    1 << 17,
    1 << 18,
    i32::MAX - 1,
    i32::MAX,
];

fn floor_div(n: i128, d: i128) -> i128 {
    let q = n / d;
    if (n % d != 0) && ((n < 0) != (d < 0)) {
        q - 1
    } else {
        q
    }
}

/// Two's-complement reduction to 32 bits, by arithmetic modulo 2^32.
fn wrap32(x: i128) -> i32 {
    let m = 1i128 << 32;
    let r = ((x % m) + m) % m;
    if r >= 1 << 31 {
        (r - m) as i32
    } else {
        r as i32
    }
}

fn fits(x: i128) -> bool {
    x >= i32::MIN as i128 && x <= i32::MAX as i128
}

fn clamp32(x: i128) -> i32 {
    x.clamp(i32::MIN as i128, i32::MAX as i128) as i32
}

fn pow2(q: u32) -> i128 {
    1i128 << q
}

fn ref_mpy(a: i32, b: i32, q: u32) -> (i32, bool) {
    let exact = floor_div(a as i128 * b as i128, pow2(q));
    (wrap32(exact), !fits(exact))
}

fn ref_rmpy_exact(a: i32, b: i32, q: u32) -> i128 {
    // round half toward +inf: floor(p / 2^q + 1/2) = floor((2p + 2^q) / 2^(q+1))
    floor_div(2 * (a as i128 * b as i128) + pow2(q), pow2(q + 1))
}

fn ref_div(n: i32, d: i32, q: u32) -> (i32, bool) {
    if d == 0 {
        return (i32::MAX, true);
    }
    // nearest integer to N/D = n·2^q/d, ties toward +inf: floor, then up
    // when the remainder is at least half the divisor
    let (num, den) = ((n as i128) * pow2(q), d as i128);
    let (num, den) = if den < 0 { (-num, -den) } else { (num, den) };
    let down = floor_div(num, den);
    let rem = num - down * den;
    let exact = if 2 * rem >= den { down + 1 } else { down };
    (clamp32(exact), !fits(exact))
}

fn isqrt_ref(n: u128) -> u128 {
    // bisection: largest r with r*r <= n
    let (mut lo, mut hi) = (0u128, 1u128 << 64);
    while lo + 1 < hi {
        let mid = (lo + hi) / 2;
        if mid * mid <= n {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

fn ref_sqrt(a: i32, q: u32) -> i32 {
    if a <= 0 {
        return 0;
    }
    let n = (a as u128) << q;
    let r = isqrt_ref(n);
    // nearest: compare n with (r + 1/2)^2 = r^2 + r + 1/4, i.e. 4n vs (2r+1)^2
    if 4 * n > (2 * r + 1) * (2 * r + 1) {
        r as i32 + 1
    } else {
        r as i32
    }
}

fn check_all(a: i32, b: i32, q: u32) -> Result<(), TestCaseError> {
    let (v, e) = raw::mpy(a, b, q);
    let (rv, rw) = ref_mpy(a, b, q);
    prop_assert_eq!(v, rv, "mpy {} {} q{}", a, b, q);
    prop_assert_eq!(e == Some(Event::Wrap), rw);

    let exact = ref_rmpy_exact(a, b, q);
    let (v, e) = raw::rmpy(a, b, q);
    prop_assert_eq!(v, wrap32(exact), "rmpy {} {} q{}", a, b, q);
    prop_assert_eq!(e.is_some(), !fits(exact));

    let (v, e) = raw::rsmpy(a, b, q);
    prop_assert_eq!(v, clamp32(exact), "rsmpy {} {} q{}", a, b, q);
    prop_assert_eq!(e == Some(Event::Saturate), !fits(exact));

    let (v, e) = raw::div(a, b, q);
    let (rv, rs) = ref_div(a, b, q);
    prop_assert_eq!(v, rv, "div {} {} q{}", a, b, q);
    prop_assert_eq!(e == Some(Event::Saturate), rs);

    let (v, e) = raw::sqrt(a, q);
    prop_assert_eq!(v, ref_sqrt(a, q), "sqrt {} q{}", a, q);
    prop_assert_eq!(e == Some(Event::Domain), a < 0);

    for (qb, qr) in [(30u32, q), (q, 1), (30, 30.min(q + 30 - 1))] {
        let (v, e) = raw::mpy_iqx(a, q, b, qb, qr);
        let exact = floor_div(a as i128 * b as i128, pow2(q + qb - qr));
        prop_assert_eq!(
            v,
            wrap32(exact),
            "mpy_iqx {} q{} {} q{} -> q{}",
            a,
            q,
            b,
            qb,
            qr
        );
        prop_assert_eq!(e.is_some(), !fits(exact));
    }

    let p = a as i128 * b as i128;
    let (v, e) = raw::mpy_i32(a, b);
    prop_assert_eq!(v, wrap32(p));
    prop_assert_eq!(e.is_some(), !fits(p));

    let (v, e) = raw::mpy_i32_int(a, b, q);
    prop_assert_eq!(v, clamp32(floor_div(p, pow2(q))));
    prop_assert_eq!(e.is_some(), !fits(floor_div(p, pow2(q))));

    let s = a as i128 + b as i128;
    prop_assert_eq!(
        raw::add(a, b),
        (wrap32(s), (!fits(s)).then_some(Event::Wrap))
    );
    let d = a as i128 - b as i128;
    prop_assert_eq!(
        raw::sub(a, b),
        (wrap32(d), (!fits(d)).then_some(Event::Wrap))
    );
    prop_assert_eq!(raw::neg(a).0, wrap32(-(a as i128)));
    prop_assert_eq!(raw::abs(a).0, wrap32((a as i128).abs()));
    prop_assert_eq!(raw::abs(a).1.is_some(), a == i32::MIN);

    let (lo, hi) = (a.min(b), a.max(b));
    for x in [a, b, lo.saturating_sub(1), hi.saturating_add(1)] {
        let (v, e) = raw::sat(x, hi, lo);
        prop_assert_eq!(v, x.clamp(lo, hi));
        prop_assert_eq!(e.is_some(), x < lo || x > hi);
    }

    for to in [1u32, q / 2 + 1, q, 30] {
        let (v, e) = raw::convert(a, q, to);
        let exact = if to >= q {
            a as i128 * pow2(to - q)
        } else {
            floor_div(a as i128, pow2(q - to))
        };
        prop_assert_eq!(v, wrap32(exact), "convert {} q{}->q{}", a, q, to);
        prop_assert_eq!(e.is_some(), !fits(exact));
    }
    Ok(())
}

fn operand() -> impl Strategy<Value = i32> {
    prop_oneof![
        3 => any::<i32>(),
        2 => prop::sample::select(EDGES.to_vec()),
        // small magnitudes, where rounding and the sign of the shift matter most
        2 => -5000i32..5000,
        // near one in the common formats
        1 => (-3i32..3).prop_flat_map(|k| ((k << 18) - 4)..((k << 18) + 4)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn every_operation_matches_the_reference(a in operand(), b in operand(), q in 1u32..=30) {
        check_all(a, b, q)?;
    }
}

#[test]
fn every_edge_pair_in_every_format() {
    for q in 1..=30 {
        for &a in &EDGES {
            for &b in &EDGES {
                check_all(a, b, q).unwrap();
            }
        }
    }
}

/// The edge cases are chosen so that the usual wrong implementations fail:
/// truncation toward zero instead of −∞ in `mpy`, and rounding half away
/// from zero (or no rounding) in `rmpy`.
#[test]
fn edge_cases_tell_iqmath_from_common_mistakes() {
    let q = 18;
    let trunc_toward_zero = |a: i32, b: i32| ((a as i64 * b as i64) / (1 << q)) as i32;
    let round_half_away = |a: i32, b: i32| {
        let p = a as i64 * b as i64;
        (((p.abs() + (1 << (q - 1))) >> q) * p.signum()) as i32
    };
    let (mut zero_differs, mut away_differs) = (false, false);
    for &a in &EDGES {
        for &b in &EDGES {
            zero_differs |= raw::mpy(a, b, q).0 != trunc_toward_zero(a, b);
            away_differs |= raw::rmpy(a, b, q).0 != round_half_away(a, b);
        }
    }
    assert!(zero_differs && away_differs);
    // the textbook case: −1 LSB × 0.5 floors to −1 LSB, truncation gives 0
    let half = 1 << (q - 1);
    assert_eq!(raw::mpy(-1, half, q).0, -1);
    assert_eq!(trunc_toward_zero(-1, half), 0);
    // and −½ LSB rounds up to 0 in rmpy, where away-from-zero gives −1
    assert_eq!(raw::rmpy(-1, half, q).0, 0);
    assert_eq!(round_half_away(-1, half), -1);
}

#[test]
fn ti_documented_special_values() {
    // _IQdiv: Den = 0 gives the most positive value (IQmath v1.4 change log)
    assert_eq!(I16Q16::from_raw(-5).div(I16Q16::ZERO).value, I16Q16::MAX);
    assert_eq!(I16Q16::ZERO.div(I16Q16::ZERO).value, I16Q16::MAX);
    // positive and negative overflow saturate to 0x7FFFFFFF and 0x80000000
    let big = I16Q16::from_f64(30000.0).unwrap();
    let small = I16Q16::from_f64(0.5).unwrap();
    assert_eq!(big.div(small).value, I16Q16::MAX);
    assert_eq!(big.neg().value.div(small).value, I16Q16::MIN);
    // _IQsqrt of a negative number is 0
    assert_eq!(I16Q16::from_f64(-4.0).unwrap().sqrt().value, I16Q16::ZERO);
    assert_eq!(I16Q16::from_f64(4.0).unwrap().sqrt().value.to_f64(), 2.0);
}

/// The `fixed` crate is an independent implementation of the truncating
/// multiply; `_IQmpy` agrees with its wrapping multiply bit for bit.
#[test]
fn mpy_agrees_with_the_fixed_crate() {
    use fixed::types::{I14F18, I16F16, I9F23};
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    runner
        .run(&(operand(), operand()), |(a, b)| {
            let x = I14Q18::from_raw(a).mpy(I14Q18::from_raw(b)).value;
            let f = I14F18::from_bits(a).wrapping_mul(I14F18::from_bits(b));
            prop_assert_eq!(x, Iq::from(f));
            let x = I16Q16::from_raw(a).mpy(I16Q16::from_raw(b)).value;
            prop_assert_eq!(
                I16F16::from(x),
                I16F16::from_bits(a).wrapping_mul(I16F16::from_bits(b))
            );
            let x = I9Q23::from_raw(a).mpy(I9Q23::from_raw(b)).value;
            prop_assert_eq!(
                I9F23::from(x),
                I9F23::from_bits(a).wrapping_mul(I9F23::from_bits(b))
            );
            Ok(())
        })
        .unwrap();
}

/// Offline conversion rounds like `fixed`'s `from_num` (nearest, ties even).
#[test]
fn from_f64_agrees_with_the_fixed_crate() {
    use fixed::types::I14F18;
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    runner
        .run(&(-8191.9f64..8191.9), |x| {
            let ours = I14Q18::from_f64(x).unwrap();
            prop_assert_eq!(ours.raw(), I14F18::from_num(x).to_bits());
            Ok(())
        })
        .unwrap();
    assert!(I14Q18::from_f64(8192.0).is_err());
    assert!(I14Q18::from_f64(f64::INFINITY).is_err());
}
