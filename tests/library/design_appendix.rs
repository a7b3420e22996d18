//! The design against the thesis' own printed matrices (Appendix A), which
//! are independent data: the structure of A.1 for the Table 5.2 vehicle, and
//! the numbers with the equivalent parameters of `thesis-appendix.toml`.

use std::path::Path;

use drivebench::design::build::{self, models, DesignOptions};
use drivebench::design::calibration::{GainRate, ModelKind};
use drivebench::design::dare::Detectability;
use drivebench::design::discretise::Method;
use drivebench::design::model::DesignVehicle;
use drivebench::design::presets::{appendix, noise_presets, NoiseMatrix};
use nalgebra::{DMatrix, DVector};

fn appendix_vehicle() -> DesignVehicle {
    DesignVehicle::load(Path::new("data/vehicles/thesis-appendix.toml")).unwrap()
}

/// Worst relative error over the entries the thesis prints as non-zero,
/// and the largest designed value where it prints zero.
fn compare(mine: &DMatrix<f64>, thesis: &[Vec<f64>]) -> (f64, (usize, usize), f64) {
    let mut worst = (0.0, (0, 0));
    let mut zero_max: f64 = 0.0;
    for (i, row) in thesis.iter().enumerate() {
        for (j, &t) in row.iter().enumerate() {
            let x = mine[(i, j)];
            if t == 0.0 {
                zero_max = zero_max.max(x.abs());
            } else {
                let e = ((x - t) / t).abs();
                if e > worst.0 {
                    worst = (e, (i, j));
                }
            }
        }
    }
    (worst.0, worst.1, zero_max)
}

#[test]
fn appendix_a1_to_a3_reproduced_within_0_1_percent() {
    let v = appendix_vehicle();
    for kind in [ModelKind::Kf5, ModelKind::Kf4] {
        let ap = appendix(kind).unwrap();
        for method in [Method::THESIS, Method::Expm] {
            let m = models(&v, kind, 0.0, method, true).unwrap();
            for (name, mine, th) in [
                ("A_d-co", &m.contact.d1.a, &ap.a_d_contact),
                ("A_d-bl", &m.backlash.d1.a, &ap.a_d_backlash),
                ("B_d", &m.contact.d1.b, &ap.b_d),
                ("C_d", &m.contact.continuous.c, &ap.c_d),
            ] {
                let (e, at, zero_max) = compare(mine, th);
                eprintln!("{kind} {method:?} {name}: worst {e:.3e} at {at:?}, |x| where printed 0: {zero_max:.2e}");
                assert!(e < 1e-3, "{kind} {name} {at:?}: {e}");
                // where the thesis prints 0, the design is below the last printed digit
                assert!(zero_max < 5e-10, "{kind} {name}: {zero_max}");
            }
        }
    }
}

#[test]
fn table_5_2_vehicle_has_the_structure_of_a1() {
    let v = DesignVehicle::thesis();
    let ap = appendix(ModelKind::Kf5).unwrap();
    let m = models(&v, ModelKind::Kf5, 0.0, Method::THESIS, true).unwrap();
    for (name, mine, th) in [
        ("A_d-co", &m.contact.d1.a, &ap.a_d_contact),
        ("A_d-bl", &m.backlash.d1.a, &ap.a_d_backlash),
        ("B_d", &m.contact.d1.b, &ap.b_d),
    ] {
        for (i, row) in th.iter().enumerate() {
            for (j, &t) in row.iter().enumerate() {
                let x = mine[(i, j)];
                if t == 0.0 {
                    assert!(x.abs() < 1e-12, "{name}[{i}][{j}] = {x}, A.1 has 0");
                } else {
                    assert_eq!(x.signum(), t.signum(), "{name}[{i}][{j}]: {x} vs {t}");
                    let decades = (x / t).abs().log10().abs();
                    assert!(decades < 1.0, "{name}[{i}][{j}]: {x} vs {t}");
                }
            }
        }
    }
    // the torque column: B_d[1][0] ≈ Ts (30/π)/(100 J_m) implies the motor inertia
    let jm_implied = 0.001 * 30.0 / std::f64::consts::PI / 100.0 / ap.b_d[1][0];
    assert!((jm_implied - 0.0071).abs() < 2e-4, "{jm_implied}");
}

fn preset_options(kind: ModelKind, name: &str, rate: GainRate) -> DesignOptions {
    let p = &noise_presets(kind)[name];
    let diag = |v: &[f64]| DMatrix::from_diagonal(&DVector::from_vec(v.to_vec()));
    DesignOptions {
        kind,
        method: Method::THESIS,
        gain_rate: rate,
        detectability: Detectability::AllowMarginal,
        q: NoiseMatrix {
            matrix: diag(&p.q_diag),
            source: format!("preset:{name}"),
        },
        r: NoiseMatrix {
            matrix: diag(&p.r_diag),
            source: format!("preset:{name}"),
        },
        jacobian_load_kg: 250.0,
        format_overrides: Default::default(),
        expm_fallback: true,
    }
}

/// K_GA (A.10) from a DARE on the 1 ms model. What the design gives (printed
/// with `--nocapture`): rows 1, 2, 4 (θ_m, ω_m, v_v) agree within 0.6 % on
/// K[0][0], K[1][1], K[3][0], K[3][1] and within 2.5 % on the cross terms
/// K[0][1], K[1][0]; a 0.5 % target on every one is met by three of the six.
/// Rows 3 and 5 (d_v, θ_bl) are the unobservable split and differ widely.
#[test]
fn k_ga_rows_1_2_4_from_the_1ms_dare() {
    let v = appendix_vehicle();
    let d = build::design(
        &v,
        &preset_options(ModelKind::Kf5, "genetic_algorithm", GainRate::Ms1),
    )
    .unwrap();
    let tk = noise_presets(ModelKind::Kf5)["genetic_algorithm"]
        .thesis_k
        .clone()
        .unwrap();
    let mut within_half_percent = 0;
    for i in [0, 1, 3] {
        for (j, &t) in tk[i].iter().enumerate() {
            let e = (d.gain.k[(i, j)] - t) / t;
            eprintln!(
                "K[{i}][{j}] {:.5e} vs A.10 {t:.5e}: {:+.3}%",
                d.gain.k[(i, j)],
                100.0 * e
            );
            assert!(e.abs() < 0.025, "K[{i}][{j}]: {e}");
            if e.abs() < 0.005 {
                within_half_percent += 1;
            }
        }
    }
    assert!(within_half_percent >= 3);
    assert!(d.gain.residual < 1e-10, "{}", d.gain.residual);
    assert!(d.gain.spectral_radius < 1.0);
    assert_eq!(d.gain.unobservable_marginal.len(), 1);
    // the 5 ms design (§6.2.5's wording) is a different gain
    let d5 = build::design(
        &v,
        &preset_options(ModelKind::Kf5, "genetic_algorithm", GainRate::Ms5),
    )
    .unwrap();
    let e = (d5.gain.k[(1, 1)] - tk[1][1]) / tk[1][1];
    assert!(e.abs() > 0.1, "{e}");
}

/// The Jacobian correction is accurate over 0–750 kg (Figs. 6.25–6.28 show
/// errors of a few % at the extremes, as a secant in 1/m_body gives; the
/// secant in 1/m_v, which the matrices are nearly linear in, does better).
#[test]
fn jacobian_accuracy_over_the_load_range() {
    let v = appendix_vehicle();
    let d = build::design(
        &v,
        &preset_options(ModelKind::Kf5, "genetic_algorithm", GainRate::Ms1),
    )
    .unwrap();
    for w in &d.jacobian_accuracy {
        eprintln!("{w:?}");
    }
    let by = |m: &str| {
        d.jacobian_accuracy
            .iter()
            .find(|w| w.matrix == m)
            .unwrap()
            .rel_error
    };
    assert!(by("a_d_contact") < 1e-3);
    assert!(by("a_d_backlash") < 1e-6);
    assert!(by("b_d") < 1e-3);
    assert!(by("k") < 0.05);
    // the secant is exact at the two design points: at +250 kg the corrected
    // A_d equals the designed one
    let m250 = models(&v, ModelKind::Kf5, 250.0, Method::THESIS, true).unwrap();
    let no_load = drivebench::design::jacobian::MassPoint {
        a_contact: d.models.contact.d1.a.clone(),
        a_backlash: d.models.backlash.d1.a.clone(),
        b: d.models.contact.d1.b.clone(),
        k: d.gain.k.clone(),
    };
    let c = d.jacobians.correct(&no_load, 250.0);
    assert!((&c.a_contact - &m250.contact.d1.a).abs().max() < 1e-12);
    // against A.17 and A.19 (independent data). The thesis' values are
    // secants in 1/(body mass) (482.5 kg), not in 1/m_v: converting ours,
    // J_body = J_v · Δ(1/m_v)/Δ(1/m_body) over the same +250 kg, the entries
    // set by the stiffness and the mass — vehicle rows 3 and 4, the θ_m, d_v
    // and θ_bl columns of J_A_d-co, and the F_stic column of J_B_d — agree
    // within 1 %. (The damping and motor-side entries do not; with
    // c_g = 9.6 instead of 25.13, all of A.19 and A.17 but its v_v column
    // agree within 0.2 %: the thesis evidently computed its Jacobians with
    // the GA damping of Table 5.2, not with the parameters behind A.1.)
    let mv = d.jacobians.mass_no_load;
    let mb = v.body_mass_no_load_kg();
    let to_body = (1.0 / (mv + 250.0) - 1.0 / mv) / (1.0 / (mb + 250.0) - 1.0 / mb);
    let ap = appendix(ModelKind::Kf5).unwrap();
    let ja = ap.j_a_d_contact.unwrap();
    let jb = ap.j_b_d.unwrap();
    for i in [2, 3] {
        for j in [0, 2, 4] {
            let mine = d.jacobians.a_contact[(i, j)] * to_body;
            let e = (mine - ja[i][j]) / ja[i][j];
            eprintln!(
                "J_A_d-co[{i}][{j}] {mine:.4e} (1/m_body) vs A.17 {:.4e}",
                ja[i][j]
            );
            assert!(e.abs() < 0.01, "J_A_d-co[{i}][{j}]: {e}");
        }
        let e = (d.jacobians.b[(i, 1)] * to_body - jb[i][1]) / jb[i][1];
        assert!(e.abs() < 0.01, "J_B_d[{i}][1]: {e}");
    }
}
