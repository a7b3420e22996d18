//! Discretisation of ẋ = A x + B u with a zero-order hold (thesis §6.2.1):
//! the truncated Taylor series of (6.7), (6.8) that the thesis uses (5th
//! order), and the matrix exponential (nalgebra's Padé scaling-and-squaring
//! on Van Loan's augmented matrix) to measure the truncation.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// How A_d, B_d are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Method {
    /// (6.7), (6.8) truncated: powers of A up to `order`.
    Taylor { order: u32 },
    /// The exact zero-order-hold discretisation.
    Expm,
}

impl Method {
    /// The thesis' choice: Taylor to the 5th order (§6.2.3).
    pub const THESIS: Method = Method::Taylor { order: 5 };

    /// `taylor` or `expm`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Taylor { .. } => "taylor",
            Method::Expm => "expm",
        }
    }

    /// The Taylor order, 0 for `expm`.
    pub fn order(self) -> u32 {
        match self {
            Method::Taylor { order } => order,
            Method::Expm => 0,
        }
    }
}

/// A discrete model x(k+1) = A_d x(k) + B_d u(k), y = C_d x (6.5, 6.6, 6.9).
#[derive(Debug, Clone, PartialEq)]
pub struct Discrete {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub ts: f64,
}

/// (6.7), (6.8): A_d = Σₖ₌₀ᴺ (A Tₛ)ᵏ/k!, B_d = Σₖ₌₀ᴺ Aᵏ Tₛᵏ⁺¹/(k+1)! · B.
pub fn taylor(a: &DMatrix<f64>, b: &DMatrix<f64>, ts: f64, order: u32) -> Discrete {
    let n = a.nrows();
    let mut ad = DMatrix::identity(n, n);
    let mut gamma = DMatrix::identity(n, n) * ts; // Σ Aᵏ Tₛᵏ⁺¹/(k+1)!
    let mut term = DMatrix::identity(n, n); // (A Tₛ)ᵏ / k!
    for k in 1..=order as usize {
        term = &term * a * (ts / k as f64);
        ad += &term;
        gamma += &term * (ts / (k + 1) as f64);
    }
    Discrete {
        a: ad,
        b: gamma * b,
        ts,
    }
}

/// Exact: exp([[A, B], [0, 0]] Tₛ) = [[A_d, B_d], [0, I]] (Van Loan).
pub fn expm(a: &DMatrix<f64>, b: &DMatrix<f64>, ts: f64) -> Discrete {
    let n = a.nrows();
    let m = b.ncols();
    let mut big = DMatrix::zeros(n + m, n + m);
    big.view_mut((0, 0), (n, n)).copy_from(&(a * ts));
    big.view_mut((0, n), (n, m)).copy_from(&(b * ts));
    let e = big.exp();
    Discrete {
        a: e.view((0, 0), (n, n)).into_owned(),
        b: e.view((0, n), (n, m)).into_owned(),
        ts,
    }
}

/// Discretises with `method`.
pub fn discretise(a: &DMatrix<f64>, b: &DMatrix<f64>, ts: f64, method: Method) -> Discrete {
    match method {
        Method::Taylor { order } => taylor(a, b, ts, order),
        Method::Expm => expm(a, b, ts),
    }
}

/// The largest difference between two discretisations, entry by entry:
/// (max |ΔA_d|, max |ΔB_d|).
pub fn max_difference(x: &Discrete, y: &Discrete) -> (f64, f64) {
    let da = (&x.a - &y.a).abs().max();
    let db = (&x.b - &y.b).abs().max();
    (da, db)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Undamped oscillator ẍ = −ω² x + u: exact
    /// A_d = [[cos, sin/ω], [−ω sin, cos]], B_d = [(1 − cos)/ω², sin/ω].
    #[test]
    fn oscillator_matches_the_analytic_solution() {
        let w: f64 = 90.0; // about the drivetrain's 14 Hz
        let ts = 0.001;
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let (s, c) = (w * ts).sin_cos();
        let ad = DMatrix::from_row_slice(2, 2, &[c, s / w, -w * s, c]);
        let bd = DMatrix::from_row_slice(2, 1, &[(1.0 - c) / (w * w), s / w]);
        let exact = Discrete { a: ad, b: bd, ts };
        let e = expm(&a, &b, ts);
        let (da, db) = max_difference(&e, &exact);
        assert!(da < 1e-14 && db < 1e-17, "expm {da} {db}");
        // the 5th-order series: the first neglected term is (ωTₛ)⁶/6!
        let t5 = taylor(&a, &b, ts, 5);
        let (da, db) = max_difference(&t5, &exact);
        let bound = (w * ts).powi(6) / 720.0 * w;
        assert!(da <= bound && da > 0.0, "taylor5 {da} vs {bound}");
        assert!(db < 1e-12, "{db}");
        // first order is much worse than fifth
        let t1 = taylor(&a, &b, ts, 1);
        assert!(max_difference(&t1, &exact).0 > 1e3 * da);
    }

    #[test]
    fn first_order_lag() {
        let lam = 345.0;
        let ts = 0.005;
        let a = DMatrix::from_element(1, 1, -lam);
        let b = DMatrix::from_element(1, 1, 2.0);
        let e = expm(&a, &b, ts);
        let want_a = (-lam * ts).exp();
        let want_b = 2.0 * (1.0 - want_a) / lam;
        assert!((e.a[(0, 0)] - want_a).abs() < 1e-15);
        assert!((e.b[(0, 0)] - want_b).abs() < 1e-16);
        let t = taylor(&a, &b, ts, 20);
        assert!((t.a[(0, 0)] - want_a).abs() < 1e-12);
    }
}
