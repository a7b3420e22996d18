//! Mass Jacobians of the discrete matrices (thesis §6.3.5, 6.47–6.50) and
//! their accuracy over a load range (as Figs. 6.25–6.28).
//!
//! The discrete matrices are almost linear in the inverse of the model mass
//! m_v, so each Jacobian is the secant in 1/m_v between the no-load design
//! and a design with `load` kg more (250 kg in the thesis):
//! J_X = (X(m_no + load) − X(m_no)) / (1/(m_no + load) − 1/m_no),
//! and the correction (6.52–6.55) is X(m) ≈ X(m_no) + J_X (1/m − 1/m_no).
//! (The thesis prints the denominator as 1/(m_full − m_no) and the
//! correction as J × 1/m_load; read literally the correction would diverge
//! at zero load, and its Appendix A.17 values have the sign and size of the
//! inverse-mass secant.)

use nalgebra::DMatrix;

/// The four Jacobians (6.47–6.50).
#[derive(Debug, Clone, PartialEq)]
pub struct Jacobians {
    /// J_A_d-co (6.47).
    pub a_contact: DMatrix<f64>,
    /// J_A_d-bl (6.48).
    pub a_backlash: DMatrix<f64>,
    /// J_B_d (6.49), contact-mode B_d (the firmware uses it in both modes,
    /// §6.3.6).
    pub b: DMatrix<f64>,
    /// J_K_d-co (6.50).
    pub k: DMatrix<f64>,
    /// m_v with no load, kg.
    pub mass_no_load: f64,
    /// The load of the second design, kg.
    pub load: f64,
}

/// The matrices the Jacobians are taken of, at one mass.
#[derive(Debug, Clone, PartialEq)]
pub struct MassPoint {
    pub a_contact: DMatrix<f64>,
    pub a_backlash: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub k: DMatrix<f64>,
}

/// The secant in 1/m between two designs (6.47–6.50).
pub fn secant(no_load: &MassPoint, loaded: &MassPoint, m_no: f64, load: f64) -> Jacobians {
    let d_inv = 1.0 / (m_no + load) - 1.0 / m_no;
    Jacobians {
        a_contact: (&loaded.a_contact - &no_load.a_contact) / d_inv,
        a_backlash: (&loaded.a_backlash - &no_load.a_backlash) / d_inv,
        b: (&loaded.b - &no_load.b) / d_inv,
        k: (&loaded.k - &no_load.k) / d_inv,
        mass_no_load: m_no,
        load,
    }
}

impl Jacobians {
    /// The corrected matrices at `load_kg` (6.52–6.55).
    pub fn correct(&self, no_load: &MassPoint, load_kg: f64) -> MassPoint {
        let d = 1.0 / (self.mass_no_load + load_kg) - 1.0 / self.mass_no_load;
        MassPoint {
            a_contact: &no_load.a_contact + &self.a_contact * d,
            a_backlash: &no_load.a_backlash + &self.a_backlash * d,
            b: &no_load.b + &self.b * d,
            k: &no_load.k + &self.k * d,
        }
    }
}

/// The worst relative error of one corrected matrix over the load range.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct WorstError {
    /// `a_d_contact`, `a_d_backlash`, `b_d`, `k`.
    pub matrix: String,
    /// |corrected − designed| / |designed|, worst entry and load.
    pub rel_error: f64,
    pub row: usize,
    pub col: usize,
    pub load_kg: f64,
}

/// Entries smaller than this fraction of their matrix's largest entry are
/// structural zeros (or numerically zero), left out of relative errors.
pub const NEGLIGIBLE: f64 = 1e-12;

/// Worst relative error per matrix of the linear correction against exact
/// designs at `loads` (`design(load)` gives the exact matrices).
pub fn accuracy<E>(
    jac: &Jacobians,
    no_load: &MassPoint,
    loads: &[f64],
    mut design: impl FnMut(f64) -> Result<MassPoint, E>,
) -> Result<Vec<WorstError>, E> {
    let mut worst: Vec<WorstError> = ["a_d_contact", "a_d_backlash", "b_d", "k"]
        .iter()
        .map(|m| WorstError {
            matrix: m.to_string(),
            rel_error: 0.0,
            row: 0,
            col: 0,
            load_kg: 0.0,
        })
        .collect();
    for &load in loads {
        let exact = design(load)?;
        let approx = jac.correct(no_load, load);
        for (w, (x, y)) in worst.iter_mut().zip([
            (&exact.a_contact, &approx.a_contact),
            (&exact.a_backlash, &approx.a_backlash),
            (&exact.b, &approx.b),
            (&exact.k, &approx.k),
        ]) {
            let floor = NEGLIGIBLE * x.abs().max();
            for i in 0..x.nrows() {
                for j in 0..x.ncols() {
                    if x[(i, j)].abs() <= floor {
                        continue;
                    }
                    let e = (y[(i, j)] - x[(i, j)]).abs() / x[(i, j)].abs();
                    if e > w.rel_error {
                        *w = WorstError {
                            matrix: w.matrix.clone(),
                            rel_error: e,
                            row: i,
                            col: j,
                            load_kg: load,
                        };
                    }
                }
            }
        }
    }
    Ok(worst)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(m: f64) -> MassPoint {
        // X = c/m exactly: the correction is exact at every load
        let one = |c: f64| DMatrix::from_element(1, 1, c / m);
        MassPoint {
            a_contact: one(2.0),
            a_backlash: one(-3.0),
            b: one(0.5),
            // and a non-linear one: K = 1/m²
            k: DMatrix::from_element(1, 1, 1.0 / (m * m)),
        }
    }

    #[test]
    fn inverse_mass_secant_is_exact_for_1_over_m() {
        let m0 = 529.0;
        let j = secant(&point(m0), &point(m0 + 250.0), m0, 250.0);
        assert!((j.a_contact[(0, 0)] - 2.0).abs() < 1e-9);
        let loads: Vec<f64> = (0..=75).map(|i| i as f64 * 10.0).collect();
        let worst = accuracy(&j, &point(m0), &loads, |l| Ok::<_, ()>(point(m0 + l))).unwrap();
        assert!(worst[0].rel_error < 1e-9, "{worst:?}");
        assert!(worst[2].rel_error < 1e-9);
        // K ∝ 1/m² is not linear in 1/m: exact at 0 and 250 kg, off beyond
        assert!(worst[3].rel_error > 0.05, "{worst:?}");
        assert_eq!(worst[3].load_kg, 750.0);
    }
}
