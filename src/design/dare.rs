//! The steady-state Kalman gain (thesis §6.2.2, §6.2.4): the limit of the
//! Kalman covariance recursion (6.12–6.16) with fixed A_d, C_d, Q, R, i.e.
//! the stabilising solution of the discrete algebraic Riccati equation
//!
//! P = A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q,   K = P Cᵀ (C P Cᵀ + R)⁻¹,
//!
//! with P the a-priori covariance. K is the gain of the thesis' correction
//! (6.37), x̂⁺ = (I − K C)(A x̂⁺ₖ₋₁ + B u) + K y, whose estimation error obeys
//! e⁺ₖ = (I − K C) A e⁺ₖ₋₁: the *error dynamics* validated here are the
//! eigenvalues of (I − K C) A (the same spectrum as A − A K C).
//!
//! The solver iterates the recursion (Joseph form) until K settles, which
//! also covers the thesis' 5- and 6-state contact models: there the split of
//! the vehicle position between d_v and θ_bl is an unobservable integrator
//! (eigenvalue exactly 1): (A, C) is only *marginally* detectable, P grows
//! without bound along that mode, yet K converges (the cross-covariance
//! obeys a stable Stein equation). Such modes are reported
//! ([`KalmanDesign::unobservable_marginal`]), and rejected when
//! [`Detectability::Strict`] is asked for; an unobservable mode outside the
//! unit circle is always an error.

use nalgebra::{Complex, DMatrix};

/// How unobservable modes on the unit circle are treated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detectability {
    /// Unobservable modes with |λ| = 1 are left uncorrected (reported).
    AllowMarginal,
    /// Every unobservable mode must be strictly inside the unit circle.
    Strict,
}

/// Why no gain could be designed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DareError {
    #[error("matrix shapes do not agree: {0}")]
    Shape(String),
    #[error("R is not positive definite ({0})")]
    RNotPositiveDefinite(String),
    #[error("Q[{index}][{index}] = {value} is negative: a noise covariance diagonal must be >= 0")]
    QNegativeDiagonal { index: usize, value: f64 },
    #[error("Q is not positive semi-definite: its smallest eigenvalue is {0:e}")]
    QNotPositiveSemiDefinite(f64),
    #[error("Q or R is not finite: {0}")]
    NotFinite(String),
    #[error(
        "(A, C) is not detectable: an unobservable mode with eigenvalue {re:+.9}{im:+.9}i \
         (|λ| = {modulus:.12}) is {where_} the unit circle, so its estimation error \
         {consequence}"
    )]
    NotDetectable {
        re: f64,
        im: f64,
        modulus: f64,
        where_: &'static str,
        consequence: &'static str,
    },
    #[error(
        "after {iterations} steps the error dynamics still have an observable mode on the \
         unit circle: the Riccati recursion has not converged (is the model marginally \
         unstable, e.g. rounded from printed values?)"
    )]
    ObservableMarginal { iterations: usize },
    #[error(
        "the Riccati recursion did not settle in {iterations} steps (last relative gain \
         change {change:e}); (A, C) may not be detectable"
    )]
    NotConverged { iterations: usize, change: f64 },
}

/// A validated steady-state gain.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanDesign {
    /// K (n × p).
    pub k: DMatrix<f64>,
    /// The a-priori covariance at convergence.
    pub p: DMatrix<f64>,
    /// ‖Π (P − Ric(P))‖_F / ‖Π P Π‖_F, Π projecting out the unobservable
    /// marginal modes (Π = I when there are none).
    pub residual: f64,
    /// Eigenvalues of the error dynamics (I − K C) A.
    pub error_eigenvalues: Vec<Complex<f64>>,
    /// The largest modulus among them, excluding unobservable marginal
    /// modes: < 1.
    pub spectral_radius: f64,
    /// Moduli of the unobservable error modes on the unit circle.
    pub unobservable_marginal: Vec<f64>,
    /// Steps of the recursion.
    pub iterations: usize,
}

/// Plain recursion steps after the doubling, at most.
const MAX_ITERATIONS: usize = 20_000;
/// Relative change of K per step below which it has settled.
const GAIN_TOL: f64 = 1e-12;
/// Consecutive settled steps required.
const SETTLED_STEPS: usize = 5;
/// At most 2^MAX_DOUBLINGS recursion steps are doubled over.
const MAX_DOUBLINGS: u32 = 40;
const UNIT_CIRCLE_TOL: f64 = 1e-9;

/// Checks R symmetric positive definite; names the failure.
pub fn check_r(r: &DMatrix<f64>) -> Result<(), DareError> {
    if r.iter().any(|x| !x.is_finite()) {
        return Err(DareError::NotFinite("R".into()));
    }
    if (r - r.transpose()).abs().max() > 1e-12 * r.abs().max() {
        return Err(DareError::RNotPositiveDefinite(
            "it is not symmetric".into(),
        ));
    }
    let eig = r.clone().symmetric_eigenvalues();
    let min = eig.iter().cloned().fold(f64::INFINITY, f64::min);
    if min <= 0.0 || r.clone().cholesky().is_none() {
        let which = (0..r.nrows())
            .find(|&i| r[(i, i)] <= 0.0)
            .map(|i| format!("R[{i}][{i}] = {}", r[(i, i)]))
            .unwrap_or_else(|| format!("its smallest eigenvalue is {min:e}"));
        return Err(DareError::RNotPositiveDefinite(which));
    }
    Ok(())
}

/// Checks Q: finite, symmetric, non-negative diagonal, PSD.
pub fn check_q(q: &DMatrix<f64>) -> Result<(), DareError> {
    if q.iter().any(|x| !x.is_finite()) {
        return Err(DareError::NotFinite("Q".into()));
    }
    for i in 0..q.nrows() {
        if q[(i, i)] < 0.0 {
            return Err(DareError::QNegativeDiagonal {
                index: i,
                value: q[(i, i)],
            });
        }
    }
    let scale = q.abs().max().max(f64::MIN_POSITIVE);
    let sym = (q + q.transpose()) * 0.5;
    let min = sym
        .symmetric_eigenvalues()
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    if min < -1e-12 * scale {
        return Err(DareError::QNotPositiveSemiDefinite(min));
    }
    Ok(())
}

/// The structured doubling algorithm on the recursion
/// P ← A P (I + G P)⁻¹ Aᵀ + Q, G = Cᵀ R⁻¹ C: after k doublings H is the
/// covariance after 2ᵏ steps from P = 0, so it reaches long horizons in a
/// few dozen products. It stops when the gain from H settles (marginal
/// unobservable modes make H grow linearly, harmlessly, with the horizon).
/// Returns H and the number of doublings.
fn doubling(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, u32), DareError> {
    let n = a.nrows();
    let r_inv = r
        .clone()
        .cholesky()
        .ok_or_else(|| DareError::RNotPositiveDefinite("no Cholesky factor".into()))?
        .inverse();
    let id = DMatrix::<f64>::identity(n, n);
    let mut f = a.transpose();
    let mut g = c.transpose() * r_inv * c;
    let mut h = q.clone();
    let gain = |h: &DMatrix<f64>| -> Option<DMatrix<f64>> {
        let s = c * h * c.transpose() + r;
        Some(h * c.transpose() * s.cholesky()?.inverse())
    };
    let mut k_prev = gain(&h);
    let mut settled = 0;
    for d in 1..=MAX_DOUBLINGS {
        let Some(w) = (&id + &g * &h).try_inverse() else {
            return Err(DareError::NotConverged {
                iterations: 1 << d,
                change: f64::INFINITY,
            });
        };
        let f_next = &f * &w * &f;
        let g_next = &g + &f * &w * &g * f.transpose();
        let h_next = &h + f.transpose() * &h * &w * &f;
        f = f_next;
        g = (&g_next + g_next.transpose()) * 0.5;
        h = (&h_next + h_next.transpose()) * 0.5;
        if h.iter().chain(f.iter()).any(|x| !x.is_finite()) {
            return Err(DareError::NotConverged {
                iterations: 1 << d,
                change: f64::INFINITY,
            });
        }
        let k = gain(&h);
        if let (Some(k), Some(kp)) = (&k, &k_prev) {
            let scale = k.abs().max().max(f64::MIN_POSITIVE);
            if (k - kp).abs().max() / scale <= GAIN_TOL {
                settled += 1;
                if settled >= 2 {
                    return Ok((h, d));
                }
            } else {
                settled = 0;
            }
        }
        k_prev = k;
    }
    Ok((h, MAX_DOUBLINGS))
}

/// One step: P⁻ → (K, next P⁻).
fn step(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
    let n = a.nrows();
    let s = c * p * c.transpose() + r;
    let s_inv = s.cholesky()?.inverse();
    let k = p * c.transpose() * s_inv;
    let ikc = DMatrix::identity(n, n) - &k * c;
    let post = &ikc * p * ikc.transpose() + &k * r * k.transpose();
    let next = a * post * a.transpose() + q;
    let next = (&next + next.transpose()) * 0.5;
    Some((k, next))
}

/// The steady-state Kalman gain for (A, C, Q, R), validated.
pub fn steady_state_gain(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    detectability: Detectability,
) -> Result<KalmanDesign, DareError> {
    let n = a.nrows();
    let p_out = c.nrows();
    if a.ncols() != n || c.ncols() != n || q.shape() != (n, n) || r.shape() != (p_out, p_out) {
        return Err(DareError::Shape(format!(
            "A {:?}, C {:?}, Q {:?}, R {:?}",
            a.shape(),
            c.shape(),
            q.shape(),
            r.shape()
        )));
    }
    check_r(r)?;
    check_q(q)?;
    let (mut p, doublings) = doubling(a, c, q, r)?;
    // polish with the plain recursion until the gain settles
    let mut k_prev: Option<DMatrix<f64>> = None;
    let mut iterations = 0;
    let mut change = f64::INFINITY;
    let mut settled = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let (k, next) = step(a, c, q, r, &p).ok_or_else(|| {
            DareError::RNotPositiveDefinite("C P Cᵀ + R lost positive definiteness".into())
        })?;
        if next.iter().any(|x| !x.is_finite()) {
            return Err(DareError::NotConverged { iterations, change });
        }
        if let Some(kp) = &k_prev {
            let scale = k.abs().max().max(f64::MIN_POSITIVE);
            change = (&k - kp).abs().max() / scale;
            if change <= GAIN_TOL {
                settled += 1;
            } else {
                settled = 0;
            }
        }
        p = next;
        k_prev = Some(k);
        if settled >= SETTLED_STEPS {
            break;
        }
    }
    let iterations = (1usize << doublings.min(40)) + iterations;
    let Some(k) = k_prev else {
        return Err(DareError::NotConverged { iterations, change });
    };
    let f = (DMatrix::identity(n, n) - &k * c) * a;
    let eig: Vec<Complex<f64>> = f.complex_eigenvalues().iter().cloned().collect();
    let mut marginal_vectors: Vec<nalgebra::DVector<f64>> = Vec::new();
    let mut unobservable_marginal = Vec::new();
    let mut spectral_radius: f64 = 0.0;
    for (idx, l) in eig.iter().enumerate() {
        let modulus = l.norm();
        if modulus > 1.0 + UNIT_CIRCLE_TOL {
            return Err(DareError::NotDetectable {
                re: l.re,
                im: l.im,
                modulus,
                where_: "outside",
                consequence: "grows without bound",
            });
        }
        if (modulus - 1.0).abs() <= UNIT_CIRCLE_TOL {
            if detectability == Detectability::Strict || l.im.abs() > UNIT_CIRCLE_TOL {
                return Err(DareError::NotDetectable {
                    re: l.re,
                    im: l.im,
                    modulus,
                    where_: "on",
                    consequence: "is never corrected (use the default, non-strict \
                                  detectability to accept marginal unobservable modes)",
                });
            }
            // count repeated eigenvalues once: the null space has them all
            let repeated = eig[..idx]
                .iter()
                .any(|m| (m - l).norm() <= UNIT_CIRCLE_TOL * 10.0);
            if !repeated {
                let shifted = &f - DMatrix::identity(n, n) * l.re;
                let svd = shifted.svd(false, true);
                if let Some(vt) = svd.v_t {
                    let tol = 1e-8 * f.abs().max().max(1.0);
                    for (i, s) in svd.singular_values.iter().enumerate() {
                        if *s <= tol {
                            marginal_vectors.push(vt.row(i).transpose());
                        }
                    }
                }
            }
            unobservable_marginal.push(modulus);
        } else {
            spectral_radius = spectral_radius.max(modulus);
        }
    }
    if settled < SETTLED_STEPS {
        return Err(DareError::NotConverged { iterations, change });
    }
    // the marginal modes must be unobservable: C v = 0
    for v in &marginal_vectors {
        let cv = (c * v).abs().max();
        if cv > 1e-8 * c.abs().max() {
            return Err(DareError::ObservableMarginal { iterations });
        }
    }
    let proj = if marginal_vectors.is_empty() {
        DMatrix::identity(n, n)
    } else {
        let cols: Vec<_> = marginal_vectors.clone();
        let nm = DMatrix::from_columns(&cols);
        let gram = nm.transpose() * &nm;
        let gi = gram.try_inverse().unwrap_or_else(|| DMatrix::zeros(0, 0));
        if gi.nrows() == 0 {
            DMatrix::identity(n, n)
        } else {
            DMatrix::identity(n, n) - &nm * gi * nm.transpose()
        }
    };
    let res = riccati_residual(a, c, q, r, &p);
    let denom = (&proj * &p * &proj).norm().max(f64::MIN_POSITIVE);
    let residual = (&proj * res).norm() / denom;
    Ok(KalmanDesign {
        k,
        p,
        residual,
        error_eigenvalues: eig,
        spectral_radius,
        unobservable_marginal,
        iterations,
    })
}

/// P − (A P Aᵀ − A P Cᵀ (C P Cᵀ + R)⁻¹ C P Aᵀ + Q).
pub fn riccati_residual(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> DMatrix<f64> {
    let s = c * p * c.transpose() + r;
    let s_inv = s
        .try_inverse()
        .unwrap_or_else(|| DMatrix::from_element(c.nrows(), c.nrows(), f64::NAN));
    let apct = a * p * c.transpose();
    let ric = a * p * a.transpose() - &apct * s_inv * apct.transpose() + q;
    p - ric
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(r, c, v)
    }

    /// Scalar: p = a² p r/(p + r) + q, i.e. p² − (a² r − r + q) p − q r = 0
    /// (c = 1), with the positive root; k = p/(p + r).
    #[test]
    fn scalar_closed_form() {
        for (a, q, r) in [(0.9f64, 0.1f64, 1.0f64), (1.0, 0.01, 5.0), (1.2, 2.0, 0.5)] {
            let bq = a * a * r - r + q;
            let p = (bq + (bq * bq + 4.0 * q * r).sqrt()) / 2.0;
            let k = p / (p + r);
            let d = steady_state_gain(
                &m(1, 1, &[a]),
                &m(1, 1, &[1.0]),
                &m(1, 1, &[q]),
                &m(1, 1, &[r]),
                Detectability::Strict,
            )
            .unwrap();
            assert!(
                (d.k[(0, 0)] - k).abs() < 1e-12,
                "{a} {q} {r}: {} vs {k}",
                d.k
            );
            assert!((d.p[(0, 0)] - p).abs() < 1e-10 * p);
            assert!(d.residual < 1e-12);
            assert!(((1.0 - k) * a - d.spectral_radius).abs() < 1e-12);
        }
    }

    /// Position/velocity with a position measurement, q only on velocity:
    /// A = [[1, 1], [0, 1]], C = [1, 0], Q = diag(0, 1), R = 1. By hand,
    /// with P = [[p1, p2], [p2, p3]] and s = p1 + 1, the DARE gives
    /// p2² = s, p3 = p2 (p1 + p2)/s, 2 p2 + p3 = (p1 + p2)²/s; eliminating
    /// p1 = p2² − 1 and p3 leaves p2⁴ − p2³ − 2 p2² − p2 + 1 = 0 (root > 1),
    /// and K = [p1, p2]ᵀ / s.
    #[test]
    fn two_state_by_hand() {
        let a = m(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let c = m(1, 2, &[1.0, 0.0]);
        let q = m(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let r = m(1, 1, &[1.0]);
        let d = steady_state_gain(&a, &c, &q, &r, Detectability::Strict).unwrap();
        let (p1, p2, p3) = (d.p[(0, 0)], d.p[(0, 1)], d.p[(1, 1)]);
        let s = p1 + 1.0;
        assert!((p2 * p2 - s).abs() < 1e-9);
        assert!((p3 - p2 * (p1 + p2) / s).abs() < 1e-9);
        assert!((2.0 * p2 + p3 - (p1 + p2).powi(2) / s).abs() < 1e-9);
        // the root of the hand-derived quartic, by bisection
        let f = |x: f64| x.powi(4) - x.powi(3) - 2.0 * x * x - x + 1.0;
        let (mut lo, mut hi) = (1.0, 4.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if f(lo) * f(mid) <= 0.0 {
                hi = mid
            } else {
                lo = mid
            }
        }
        assert!((p2 - lo).abs() < 1e-9, "{p2} vs {lo}");
        assert!((d.k[(0, 0)] - p1 / s).abs() < 1e-12);
        assert!((d.k[(1, 0)] - p2 / s).abs() < 1e-12);
        assert!(d.spectral_radius < 1.0);
    }

    #[test]
    fn unobservable_modes() {
        // x2 is an unobservable integrator: marginal, allowed by default
        let a = m(2, 2, &[0.9, 0.0, 0.0, 1.0]);
        let c = m(1, 2, &[1.0, 0.0]);
        let q = m(2, 2, &[1.0, 0.0, 0.0, 1.0]);
        let r = m(1, 1, &[1.0]);
        let d = steady_state_gain(&a, &c, &q, &r, Detectability::AllowMarginal).unwrap();
        assert_eq!(d.unobservable_marginal.len(), 1);
        assert!(d.k[(1, 0)].abs() < 1e-12);
        assert!(d.residual < 1e-9, "{}", d.residual);
        let e = steady_state_gain(&a, &c, &q, &r, Detectability::Strict).unwrap_err();
        assert!(e.to_string().contains("not detectable"), "{e}");
        // unstable and unobservable: never
        let a = m(2, 2, &[0.9, 0.0, 0.0, 1.01]);
        let e = steady_state_gain(&a, &c, &q, &r, Detectability::AllowMarginal).unwrap_err();
        match e {
            DareError::NotDetectable { modulus, .. } => assert!((modulus - 1.01).abs() < 1e-9),
            other => panic!("{other}"),
        }
    }

    #[test]
    fn bad_noise_matrices() {
        let a = m(1, 1, &[0.5]);
        let c = m(1, 1, &[1.0]);
        let e = steady_state_gain(
            &a,
            &c,
            &m(1, 1, &[-1.0]),
            &m(1, 1, &[1.0]),
            Detectability::Strict,
        )
        .unwrap_err();
        assert!(e.to_string().contains("Q[0][0] = -1"), "{e}");
        let e = steady_state_gain(
            &a,
            &c,
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            Detectability::Strict,
        )
        .unwrap_err();
        assert!(e.to_string().contains("R is not positive definite"), "{e}");
    }
}
