//! Small numeric helpers for the host-side hot paths.

/// `x.round()` (half away from zero) without the libm call: on the baseline
/// x86-64 target `f64::round` is a function call (no SSE4.1 `roundsd`),
/// which the synthesis loop and the recording writer make millions of
/// times. Exactly the same result for every input, signed zeros, NaN and
/// infinities included.
#[inline]
pub fn round(x: f64) -> f64 {
    // 2^52: from here on every double is an integer
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = (x as i64) as f64; // truncated toward zero
        let d = x - t; // exact: the fractional part
                       // without branches: the fractional parts of noisy values would
                       // defeat the branch predictor
        let r = t + f64::from(u8::from(d >= 0.5)) - f64::from(u8::from(d <= -0.5));
        // round(-0.3) is -0.0, as f64::round gives
        r.copysign(x)
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    #[test]
    fn round_matches_std_on_edge_cases() {
        let specials = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            0.5000000000000001,
            4503599627370495.5,
            -4503599627370495.5,
            4503599627370496.0,
            9007199254740993.0,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            5e-324,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN,
            -0.3,
            0.3,
            -1e-300,
        ];
        for x in specials {
            assert!(
                same(round(x), x.round()),
                "{x:e}: {} vs {}",
                round(x),
                x.round()
            );
        }
    }

    proptest! {
        #[test]
        fn round_matches_std(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert!(same(round(x), x.round()), "{:e}", x);
        }

        #[test]
        fn round_matches_std_near_halves(n in -1_000_000_000i64..1_000_000_000, k in -3i64..=3, e in 0i32..40) {
            // just around n + 1/2 at several scales
            let s = 2f64.powi(e);
            let x = ((n as f64 + 0.5) / s) + k as f64 * f64::EPSILON;
            prop_assert!(same(round(x), x.round()), "{:e}", x);
        }
    }
}
