//! The fixed-step integrator: classical 4th-order Runge–Kutta on a
//! fixed-size state. The plant holds its hybrid modes (stick/slip, brakes)
//! constant over a step and re-evaluates them between steps; the backlash
//! stops of eq. 4.12 are handled inside the derivative and by clamping.

/// One RK4 step of size `h` for ẋ = f(x). `f` writes the derivative into
/// its second argument. No allocation.
#[inline]
pub fn rk4_step<const N: usize>(x: &mut [f64; N], h: f64, f: impl FnMut(&[f64; N], &mut [f64; N])) {
    rk4_step_k1(x, h, None, N, f)
}

/// [`rk4_step`] with the first stage ẋ(x) supplied when the caller already
/// has it (the derivative at the end of the previous step with unchanged
/// inputs: the same numbers, one evaluation fewer). Only the first `active`
/// states are advanced (the rest stay as they are: a plant without
/// suspension does not carry its states through the stages).
#[inline]
pub fn rk4_step_k1<const N: usize>(
    x: &mut [f64; N],
    h: f64,
    k1_known: Option<&[f64; N]>,
    active: usize,
    mut f: impl FnMut(&[f64; N], &mut [f64; N]),
) {
    let n = active.min(N);
    let mut k1_own = [0.0; N];
    let mut k2 = [0.0; N];
    let mut k3 = [0.0; N];
    let mut k4 = [0.0; N];
    let mut tmp = *x;
    let k1 = match k1_known {
        Some(k) => k,
        None => {
            f(x, &mut k1_own);
            &k1_own
        }
    };
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k1[i];
    }
    f(&tmp, &mut k2);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * h * k2[i];
    }
    f(&tmp, &mut k3);
    for i in 0..n {
        tmp[i] = x[i] + h * k3[i];
    }
    f(&tmp, &mut k4);
    for i in 0..n {
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

/// A derivative ẋ = f(x) returned by value, for [`rk4_step_staged`].
pub trait Derivative<const N: usize> {
    fn derivative(&self, x: &[f64; N]) -> [f64; N];
}

/// [`rk4_step_k1`] with the number of advanced states `ACTIVE` fixed at
/// compile time and the derivative returned by value, for a derivative
/// inlined into the step: every stage's ẋ, the stage state and the running
/// sum k₁ + 2k₂ + 2k₃ + k₄ (accumulated in that order, so the same numbers)
/// can then live in registers instead of going through memory between the
/// stages.
#[inline(always)]
pub fn rk4_step_staged<const N: usize, const ACTIVE: usize>(
    x: &mut [f64; N],
    h: f64,
    k1_known: Option<&[f64; N]>,
    f: &impl Derivative<N>,
) {
    let k1 = match k1_known {
        Some(k) => *k,
        None => f.derivative(x),
    };
    let mut tmp = *x;
    let mut sum = [0.0; N];
    for i in 0..ACTIVE {
        tmp[i] = x[i] + 0.5 * h * k1[i];
        sum[i] = k1[i];
    }
    let k2 = f.derivative(&tmp);
    for i in 0..ACTIVE {
        tmp[i] = x[i] + 0.5 * h * k2[i];
        sum[i] += 2.0 * k2[i];
    }
    let k3 = f.derivative(&tmp);
    for i in 0..ACTIVE {
        tmp[i] = x[i] + h * k3[i];
        sum[i] += 2.0 * k3[i];
    }
    let k4 = f.derivative(&tmp);
    for i in 0..ACTIVE {
        x[i] += h / 6.0 * (sum[i] + k4[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_is_fourth_order_on_an_oscillator() {
        // ẍ = −x from (1, 0): x(t) = cos t
        let run = |h: f64| {
            let mut x = [1.0, 0.0];
            let n = (1.0 / h).round() as usize;
            for _ in 0..n {
                rk4_step(&mut x, h, |s, d| {
                    d[0] = s[1];
                    d[1] = -s[0];
                });
            }
            (x[0] - 1f64.cos()).abs()
        };
        let (e1, e2) = (run(0.1), run(0.05));
        let order = (e1 / e2).log2();
        assert!(order > 3.8 && order < 4.2, "order {order}");
    }

    struct Damped;
    impl Derivative<3> for Damped {
        fn derivative(&self, s: &[f64; 3]) -> [f64; 3] {
            [s[1], -s[0] - 0.3 * s[1], 0.0]
        }
    }

    #[test]
    fn staged_step_gives_the_same_numbers() {
        let mut a = [1.0, 0.2, 7.0];
        let mut b = a;
        for k in 0..200 {
            let known = [a[1], -a[0] - 0.3 * a[1], 0.0];
            let k1 = (k % 3 == 0).then_some(&known);
            rk4_step_k1(&mut a, 0.01, k1, 2, |s, d| *d = Damped.derivative(s));
            rk4_step_staged::<3, 2>(&mut b, 0.01, k1, &Damped);
            assert_eq!(a, b);
        }
        assert_eq!(b[2], 7.0);
    }
}
