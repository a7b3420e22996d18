//! Gear backlash with axle stiffness and damping: the Nordin physical model
//! (thesis §4.2.4, eqs. 4.9–4.15) and, for comparison only, the dead-zone
//! model (eq. 4.11) that §4.2.5 rejects.
//!
//! Angles are on the gearbox-output (wheel) side: θ_g = θ_m/n (4.7), the
//! backlash gap is α_bl/n when α_bl is given at the motor.

/// The backlash state's rate ω_bl by eq. 4.12/4.13, with
/// ω₁ = ω_ds + (k_g/c_g)(θ_ds − θ_bl). At the negative stop
/// (θ_bl ≤ −α/2) only opening (ω₁ > 0) moves it, at the positive stop only
/// ω₁ < 0; inside the gap it follows ω₁, which makes the transmitted torque
/// (4.14) exactly zero. `half_gap` = α_bl/2 at the wheel side.
///
/// `c_g = 0` is the undamped limit, where the model reduces to the dead zone
/// (§4.2.5.2): callers must use [`dead_zone_theta_bl`] instead.
#[inline]
pub fn nordin_rate(
    theta_ds: f64,
    omega_ds: f64,
    theta_bl: f64,
    half_gap: f64,
    kg_over_cg: f64,
) -> f64 {
    let w1 = omega_ds + kg_over_cg * (theta_ds - theta_bl);
    if theta_bl <= -half_gap {
        w1.max(0.0)
    } else if theta_bl >= half_gap {
        w1.min(0.0)
    } else {
        w1
    }
}

/// Transmitted torque at the gearbox output, eq. 4.14:
/// T_go = k_g(θ_ds − θ_bl) + c_g(ω_ds − ω_bl).
#[inline]
pub fn output_torque(
    kg: f64,
    cg: f64,
    theta_ds: f64,
    omega_ds: f64,
    theta_bl: f64,
    omega_bl: f64,
) -> f64 {
    kg * (theta_ds - theta_bl) + cg * (omega_ds - omega_bl)
}

/// The undamped (c_g = 0) limit of eq. 4.12: the gap position is the
/// shaft twist clamped into the gap, so the output torque is
/// k_g·(θ_ds − clamp(θ_ds)).
#[inline]
pub fn dead_zone_theta_bl(theta_ds: f64, half_gap: f64) -> f64 {
    theta_ds.clamp(-half_gap, half_gap)
}

/// The dead-zone model of eq. 4.11 (Figs. 4.17, 4.18), kept only so the
/// §4.2.5 comparison can be reproduced: the torque is the spring-damper on
/// the shaft twist beyond the gap, with the damping acting on ω_ds whenever
/// in contact. Unlike the physical model it can *pull* across the gap
/// (negative torque at the positive stop), which §4.2.5.4 shows is wrong.
pub fn dead_zone_torque(kg: f64, cg: f64, theta_ds: f64, omega_ds: f64, half_gap: f64) -> f64 {
    if theta_ds.abs() < half_gap {
        0.0
    } else {
        let over = theta_ds - half_gap * theta_ds.signum();
        kg * over + cg * omega_ds
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_gap_torque_is_zero() {
        let (kg, cg) = (9100.0, 9.6);
        let (tds, wds, tbl) = (0.01, 3.0, 0.005);
        let wbl = nordin_rate(tds, wds, tbl, 0.02, kg / cg);
        assert!(output_torque(kg, cg, tds, wds, tbl, wbl).abs() < 1e-9);
    }

    #[test]
    fn stops_never_pull() {
        let (kg, cg, h) = (9100.0, 15.0, 0.014);
        // at the positive stop, any state gives T ≥ 0
        for &(tds, wds) in &[(0.015, -5.0), (0.0141, -50.0), (0.02, 3.0), (0.013, 1.0)] {
            let wbl = nordin_rate(tds, wds, h, h, kg / cg);
            let t = output_torque(kg, cg, tds, wds, h, wbl);
            assert!(t >= -1e-9, "pull {t} at {tds},{wds}");
        }
        // the dead-zone model does pull in the same state
        assert!(dead_zone_torque(kg, 150.0, 0.0141, -50.0, h) < 0.0);
    }
}
