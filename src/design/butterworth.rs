//! The RLS pre-filters' design (§6.3.2: a 10 Hz 2nd-order Butterworth low-pass),
//! used by the design that writes their coefficients and by the
//! calibration's cross-check of them.

use std::f64::consts::PI;

/// 2nd-order Butterworth low-pass by the bilinear transform with
/// pre-warping: (b0, b1, b2, a1, a2).
pub fn butterworth2(cutoff_hz: f64, ts: f64) -> (f64, f64, f64, f64, f64) {
    let k = (PI * cutoff_hz * ts).tan();
    let s2 = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + s2 * k + k * k);
    let b0 = k * k * norm;
    (
        b0,
        2.0 * b0,
        b0,
        2.0 * (k * k - 1.0) * norm,
        (1.0 - s2 * k + k * k) * norm,
    )
}
