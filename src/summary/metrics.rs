//! The thesis' accuracy metrics (§6.4.2) and error statistics, host side:
//! per-unit IAE of motor and vehicle speed (6.56, 6.57), noise-variance
//! ratios (6.58, 6.59) and the cost J (6.60).

use serde::Serialize;

/// Per-unit integrated absolute error (6.56, 6.57):
/// Σ | |estimate| − |truth| | / Σ |truth|, in 0..1 for a usable estimate.
/// `None` when the truth is zero throughout.
pub fn iae_pu(estimate: &[f64], truth: &[f64]) -> Option<f64> {
    let mut s = IaeSum::default();
    for (&e, &t) in estimate.iter().zip(truth) {
        s.push(e, t);
    }
    s.value()
}

/// The two sums of [`iae_pu`], sample by sample (in sample order, so the
/// result is the same bits as over the whole series).
#[derive(Debug, Clone, Copy, Default)]
pub struct IaeSum {
    num: f64,
    den: f64,
}

impl IaeSum {
    #[inline]
    pub fn push(&mut self, estimate: f64, truth: f64) {
        self.num += (estimate.abs() - truth.abs()).abs();
        self.den += truth.abs();
    }

    pub fn value(&self) -> Option<f64> {
        (self.den > 0.0).then(|| self.num / self.den)
    }
}

/// The variance of a signal's noise: the signal through a first-order
/// high-pass at `cutoff_hz` (which removes the slow drive profile, as the
/// thesis extracts noise for R, Fig. 6.6), then its variance.
pub fn noise_variance(signal: &[f64], sample_period_s: f64, cutoff_hz: f64) -> f64 {
    noise_variance_of(|| signal.iter().copied(), sample_period_s, cutoff_hz)
}

/// [`noise_variance`] of a signal `signal` gives afresh for each of its two
/// passes (the mean of the high-passed signal, then the variance about
/// it), so that a long series need not be held: the same operations in
/// the same order, the same bits as over a slice.
pub fn noise_variance_of<I: Iterator<Item = f64>>(
    signal: impl Fn() -> I,
    sample_period_s: f64,
    cutoff_hz: f64,
) -> f64 {
    let rc = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz);
    let alpha = rc / (rc + sample_period_s);
    let high_passed = || {
        let mut prev: Option<f64> = None;
        let mut y = 0.0;
        signal().filter_map(move |x| {
            let out = prev.map(|p| {
                y = alpha * (y + x - p);
                y
            });
            prev = Some(x);
            out
        })
    };
    let n = high_passed().count();
    if n == 0 {
        return 0.0;
    }
    let mean = high_passed().sum::<f64>() / n as f64;
    high_passed().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64
}

/// Noise-variance ratio (6.58, 6.59): the estimate's noise variance over the
/// measurement's, both sampled at `sample_period_s`. `None` when the
/// measurement has no noise to reduce.
pub fn nvr(
    estimate: &[f64],
    measured: &[f64],
    sample_period_s: f64,
    cutoff_hz: f64,
) -> Option<f64> {
    nvr_of(
        || estimate.iter().copied(),
        || measured.iter().copied(),
        sample_period_s,
        cutoff_hz,
    )
}

/// [`nvr`] of series given afresh for each pass ([`noise_variance_of`]).
pub fn nvr_of<I: Iterator<Item = f64>, J: Iterator<Item = f64>>(
    estimate: impl Fn() -> I,
    measured: impl Fn() -> J,
    sample_period_s: f64,
    cutoff_hz: f64,
) -> Option<f64> {
    let m = noise_variance_of(measured, sample_period_s, cutoff_hz);
    (m > 0.0).then(|| noise_variance_of(estimate, sample_period_s, cutoff_hz) / m)
}

/// Statistics of a difference signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    pub max_abs: f64,
    /// Index of the sample with the largest difference.
    pub max_at: usize,
    pub mean_abs: f64,
    pub rms: f64,
    pub samples: usize,
}

impl ErrorStats {
    /// Statistics of `a − b` over the samples where `mask` holds.
    pub fn of(a: &[f64], b: &[f64], mask: impl Fn(usize) -> bool) -> Option<ErrorStats> {
        let mut s = ErrorSum::default();
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            if mask(i) {
                s.push(i, x - y);
            }
        }
        s.stats()
    }
}

/// [`ErrorStats`] built sample by sample, in sample order (the same bits
/// as [`ErrorStats::of`] over the whole series).
#[derive(Debug, Clone, Copy)]
pub struct ErrorSum(ErrorStats);

impl Default for ErrorSum {
    fn default() -> Self {
        ErrorSum(ErrorStats {
            max_abs: 0.0,
            max_at: 0,
            mean_abs: 0.0,
            rms: 0.0,
            samples: 0,
        })
    }
}

impl ErrorSum {
    /// Sample `i`, whose difference is `d`.
    #[inline]
    pub fn push(&mut self, i: usize, d: f64) {
        let s = &mut self.0;
        let d = d.abs();
        if d > s.max_abs || s.samples == 0 {
            s.max_abs = d;
            s.max_at = i;
        }
        s.mean_abs += d;
        s.rms += d * d;
        s.samples += 1;
    }

    /// The statistics, or `None` without samples.
    pub fn stats(&self) -> Option<ErrorStats> {
        let mut s = self.0;
        (s.samples > 0).then(|| {
            s.mean_abs /= s.samples as f64;
            s.rms = (s.rms / s.samples as f64).sqrt();
            s
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iae_is_per_unit_and_sign_blind() {
        assert_eq!(iae_pu(&[1.0, 2.0], &[1.0, 2.0]), Some(0.0));
        // 10 % high everywhere gives 0.1
        let t = [100.0, -200.0, 300.0];
        let e: Vec<f64> = t.iter().map(|x| x * 1.1).collect();
        assert!((iae_pu(&e, &t).unwrap() - 0.1).abs() < 1e-12);
        // a sign flip alone is not an error in (6.56)
        assert_eq!(iae_pu(&[-5.0], &[5.0]), Some(0.0));
        assert_eq!(iae_pu(&[1.0], &[0.0]), None);
    }

    #[test]
    fn noise_variance_ignores_the_slow_profile_and_sees_the_noise() {
        let n = 4000;
        let ramp: Vec<f64> = (0..n).map(|k| k as f64 * 0.5).collect();
        // alternating ±1 noise: variance near 1 after a 5 Hz high-pass at 200 Hz
        let noisy: Vec<f64> = ramp
            .iter()
            .enumerate()
            .map(|(k, r)| r + if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let v_ramp = noise_variance(&ramp, 0.005, 5.0);
        let v_noisy = noise_variance(&noisy, 0.005, 5.0);
        assert!(v_ramp < 0.05, "{v_ramp}");
        assert!(v_noisy > 0.8 && v_noisy < 1.2, "{v_noisy}");
        let r = nvr(&ramp, &noisy, 0.005, 5.0).unwrap();
        assert!(r < 0.05, "{r}");
    }

    #[test]
    fn error_stats_find_the_worst_sample() {
        let s = ErrorStats::of(&[1.0, 5.0, 2.0], &[1.0, 1.0, 1.0], |_| true).unwrap();
        assert_eq!((s.max_abs, s.max_at, s.samples), (4.0, 1, 3));
        assert!((s.mean_abs - 5.0 / 3.0).abs() < 1e-12);
        assert!((s.rms - (17.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!(ErrorStats::of(&[1.0], &[1.0], |_| false).is_none());
    }
}
