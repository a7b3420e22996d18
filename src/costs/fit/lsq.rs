//! Linear least squares by SVD, with the uncertainty of each coefficient
//! (residual variance × the diagonal of (AᵀA)⁻¹) and the leave-one-out
//! prediction error; refuses a design whose columns cannot be separated.

use nalgebra::{DMatrix, DVector};

/// Singular values below this fraction of the largest (columns scaled to
/// unit norm) count as zero: the design cannot separate those columns.
const RANK_TOLERANCE: f64 = 1e-9;

/// A solved fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub coef: Vec<f64>,
    /// Covariance of the coefficients; `None` with no residual degree of
    /// freedom (as many rows as columns).
    pub cov: Option<DMatrix<f64>>,
    /// Measured − predicted, per row.
    pub residuals: Vec<f64>,
    /// Per row, measured − predicted by the fit without that row; `None`
    /// when some row cannot be left out (the rest no longer separate the
    /// columns).
    pub loo: Option<Vec<f64>>,
}

/// Why a design cannot be solved.
#[derive(Debug, Clone, PartialEq)]
pub enum Unsolvable {
    /// Fewer rows than columns.
    TooFewRows { rows: usize, columns: usize },
    /// The columns named cannot be told apart (a null direction of the
    /// design involves them; a column of zeros is one alone).
    Entangled(Vec<usize>),
}

/// Least squares `a x ≈ y`.
pub fn solve(a: &DMatrix<f64>, y: &DVector<f64>) -> Result<Solution, Unsolvable> {
    let (coef, cov_unit) = fit(a, y)?;
    let residuals: Vec<f64> = (y - a * &coef).iter().copied().collect();
    let (n, p) = a.shape();
    let cov = (n > p).then(|| {
        let rss: f64 = residuals.iter().map(|r| r * r).sum();
        cov_unit * (rss / (n - p) as f64)
    });
    let loo = (0..n)
        .map(|i| {
            let keep: Vec<usize> = (0..n).filter(|&j| j != i).collect();
            let (c, _) = fit(&a.select_rows(&keep), &y.select_rows(&keep)).ok()?;
            Some(y[i] - (a.row(i) * c)[0])
        })
        .collect();
    Ok(Solution {
        coef: coef.iter().copied().collect(),
        cov,
        residuals,
        loo,
    })
}

/// The coefficients and (AᵀA)⁻¹.
fn fit(a: &DMatrix<f64>, y: &DVector<f64>) -> Result<(DVector<f64>, DMatrix<f64>), Unsolvable> {
    let (n, p) = a.shape();
    if n < p {
        return Err(Unsolvable::TooFewRows {
            rows: n,
            columns: p,
        });
    }
    // scale columns to unit norm so the rank test does not depend on units
    let norms: Vec<f64> = a.column_iter().map(|c| c.norm()).collect();
    let zero: Vec<usize> = (0..p).filter(|&j| norms[j] == 0.0).collect();
    if !zero.is_empty() {
        return Err(Unsolvable::Entangled(zero));
    }
    let scale = DMatrix::from_diagonal(&DVector::from_iterator(p, norms.iter().map(|n| 1.0 / n)));
    let svd = (a * &scale).svd(true, true);
    let s = &svd.singular_values;
    let smax = s.max();
    let v_t = svd.v_t.as_ref().expect("computed");
    let null: Vec<usize> = (0..s.len())
        .filter(|&k| s[k] <= RANK_TOLERANCE * smax)
        .collect();
    if !null.is_empty() {
        let mut involved: Vec<usize> = (0..p)
            .filter(|&j| null.iter().any(|&k| v_t[(k, j)].abs() > 0.05))
            .collect();
        involved.dedup();
        return Err(Unsolvable::Entangled(involved));
    }
    let u = svd.u.as_ref().expect("computed");
    let uty = u.transpose() * y;
    let z = DVector::from_iterator(p, (0..p).map(|k| uty[k] / s[k]));
    let v = v_t.transpose();
    let coef = &scale * (&v * z);
    let s_inv2 =
        DMatrix::from_diagonal(&DVector::from_iterator(p, s.iter().map(|x| 1.0 / (x * x))));
    let cov_unit = &scale * (&v * s_inv2 * v.transpose()) * &scale;
    Ok((coef, cov_unit))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_exact_coefficients_and_their_uncertainty() {
        // y = 2 a + 3 b, plus a small known disturbance
        let a = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0]);
        let y = DVector::from_row_slice(&[2.0, 3.0, 5.0, 7.0]);
        let s = solve(&a, &y).unwrap();
        assert!((s.coef[0] - 2.0).abs() < 1e-12 && (s.coef[1] - 3.0).abs() < 1e-12);
        assert!(s.residuals.iter().all(|r| r.abs() < 1e-12));
        assert!(s.loo.unwrap().iter().all(|e| e.abs() < 1e-9));
        let y = DVector::from_row_slice(&[2.1, 3.0, 5.0, 7.0]);
        let s = solve(&a, &y).unwrap();
        let cov = s.cov.unwrap();
        assert!(cov[(0, 0)] > 0.0 && cov[(1, 1)] > 0.0);
    }

    #[test]
    fn refuses_what_it_cannot_separate() {
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 4.0, 1.0, 3.0, 6.0, 5.0]);
        let y = DVector::from_row_slice(&[1.0, 2.0, 3.0]);
        assert_eq!(solve(&a, &y), Err(Unsolvable::Entangled(vec![0, 1])));
        let a = DMatrix::from_row_slice(1, 2, &[1.0, 2.0]);
        assert_eq!(
            solve(&a, &DVector::from_row_slice(&[1.0])),
            Err(Unsolvable::TooFewRows {
                rows: 1,
                columns: 2
            })
        );
    }
}
