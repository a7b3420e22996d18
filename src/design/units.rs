//! Rescaling to the firmware's units (thesis §6.2.3, eqs. 6.27–6.36): every
//! speed in motor rpm, every position in motor rpm·s, torques and forces in
//! 0.01 Nm referred to the motor.
//!
//! With x_fw = S x_SI and u_fw = U u_SI, the rescaled model is
//! A_fw = S A S⁻¹ (6.27: rows multiplied by the 6.32–6.34 factors, columns
//! by the 6.29–6.31 factors), B_fw = S B U⁻¹ (6.28: columns by 6.35, 6.36)
//! and C unchanged (the measured states are already in output units).

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use crate::design::calibration::ModelKind;
use crate::design::model::{DrivelineParams, StateSpace};

/// 30/π: rad/s → rpm (6.32).
pub const RPM_PER_RAD_S: f64 = 30.0 / PI;

/// Motor rpm per vehicle m/s, (30/π)(n/r) (6.33).
pub fn motor_rpm_per_vehicle_mps(p: &DrivelineParams) -> f64 {
    RPM_PER_RAD_S * p.n / p.r
}

/// Motor rpm per axle rad/s, (30/π)·n (6.34).
pub fn motor_rpm_per_axle_rad_s(p: &DrivelineParams) -> f64 {
    RPM_PER_RAD_S * p.n
}

/// Firmware torque units (0.01 Nm) per motor Nm: 100 (6.35 inverted).
pub const FW_TORQUE_PER_NM: f64 = 100.0;

/// Firmware torque units at the motor per N at the wheels: 100 r/n (6.36
/// inverted).
pub fn fw_torque_per_wheel_n(p: &DrivelineParams) -> f64 {
    FW_TORQUE_PER_NM * p.r / p.n
}

/// S: firmware units per SI unit, per state.
pub fn state_scale(kind: ModelKind, p: &DrivelineParams) -> DVector<f64> {
    let m = RPM_PER_RAD_S;
    let v = motor_rpm_per_vehicle_mps(p);
    let s = motor_rpm_per_axle_rad_s(p);
    let f = fw_torque_per_wheel_n(p);
    match kind {
        ModelKind::Kf5 => DVector::from_vec(vec![m, m, v, v, s]),
        ModelKind::Kf6 => DVector::from_vec(vec![m, m, v, v, s, f]),
        ModelKind::Kf4 => DVector::from_vec(vec![m, v, m, f]),
    }
}

/// U: firmware units per SI unit, per input [T_m, F_stic].
pub fn input_scale(p: &DrivelineParams) -> DVector<f64> {
    DVector::from_vec(vec![FW_TORQUE_PER_NM, fw_torque_per_wheel_n(p)])
}

/// The model in firmware units (6.27, 6.28).
pub fn rescale(kind: ModelKind, p: &DrivelineParams, m: &StateSpace) -> StateSpace {
    let s = state_scale(kind, p);
    let u = input_scale(p);
    let mut a = m.a.clone();
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            a[(i, j)] *= s[i] / s[j];
        }
    }
    let mut b = m.b.clone();
    for i in 0..b.nrows() {
        for j in 0..b.ncols() {
            b[(i, j)] *= s[i] / u[j];
        }
    }
    // C selects states whose firmware units are the output units.
    let c: DMatrix<f64> = m.c.clone();
    StateSpace { a, b, c }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::model::{continuous, DesignVehicle, Mode};

    #[test]
    fn rescaling_is_a_similarity() {
        // ẋ_fw = S ẋ = S A S⁻¹ x_fw + S B U⁻¹ u_fw for any x, u
        let p = DesignVehicle::thesis().params(0.0);
        let m = continuous(ModelKind::Kf5, Mode::Contact, &p);
        let f = rescale(ModelKind::Kf5, &p, &m);
        let s = state_scale(ModelKind::Kf5, &p);
        let u = input_scale(&p);
        let x = DVector::from_vec(vec![0.3, 12.0, 0.02, 1.1, -0.004]);
        let uu = DVector::from_vec(vec![20.0, 80.0]);
        let xdot = &m.a * &x + &m.b * &uu;
        let x_fw = x.component_mul(&s);
        let u_fw = uu.component_mul(&u);
        let xdot_fw = &f.a * &x_fw + &f.b * &u_fw;
        for i in 0..5 {
            let want = xdot[i] * s[i];
            assert!(
                (xdot_fw[i] - want).abs() <= 1e-9 * want.abs().max(1.0),
                "{i}"
            );
        }
        // one motor rpm in rad/s, the vehicle speed at 1000 motor rpm
        assert!((RPM_PER_RAD_S * PI / 30.0 - 1.0).abs() < 1e-15);
        let v = 1000.0 / motor_rpm_per_vehicle_mps(&p);
        assert!((v - 1000.0 * PI / 30.0 * 0.21 / 12.28).abs() < 1e-12);
    }
}
