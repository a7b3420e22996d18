//! Continuous drivetrain models in SI units (thesis §6.2.3, §6.3.2, §6.5):
//! the 5-state (6.19–6.25), 6-state (6.62–6.68) and 4-state (6.69–6.76)
//! models, each in contact and backlash mode, and the single-mass RLS model
//! (6.41–6.43).
//!
//! SI states: positions in rad (motor side θ_m, axle side θ_bl), m (d_v);
//! speeds in rad/s, m/s; F_load in N at the wheels; θ_diff (kf4) is the
//! shaft twist referred to the motor, rad: θ_diff = θ_m − n d_v/r − n θ_bl
//! (6.69). Inputs u = [T_m (Nm at the motor), F_stic (N at the wheels)].
//!
//! Signs follow the physics and Appendix A, where the printed equations
//! disagree with it: (6.22) prints the θ_bl coefficient of the ω_m row as
//! k_g/(J_m n r) (it is k_g/(J_m n), the same entry as for d_v after
//! rescaling, A.1); (6.73) prints +k_g/(J_m n²) and −k_g/(m_v r²) for θ_diff,
//! A.21 has them negative and positive. The stiction input and the load
//! force enter the vehicle-speed row as −F/m_v (A.3 and A.21: B_d[3][1] < 0),
//! i.e. F_stic and F_load are *resisting* forces.

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::design::calibration::ModelKind;
use crate::util::config::{self, require_non_negative, require_positive, ConfigError};
use crate::vehicle::{Vehicle, G};

/// Contact or backlash (the switch of 6.26).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Contact,
    Backlash,
}

impl Mode {
    /// Both modes, contact first.
    pub const ALL: [Mode; 2] = [Mode::Contact, Mode::Backlash];
    /// `contact` or `backlash`.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Contact => "contact",
            Mode::Backlash => "backlash",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Lumped two-mass parameters of the estimator models (Table 5.2 symbols).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivelineParams {
    /// Motor inertia J_m, kg m².
    pub jm: f64,
    /// Motor viscous friction b_m, Nm s/rad.
    pub bm: f64,
    /// Axle stiffness k_g, Nm/rad (wheel side).
    pub kg: f64,
    /// Axle damping c_g, Nm s/rad.
    pub cg: f64,
    /// Gear ratio n.
    pub n: f64,
    /// Tyre radius r, m.
    pub r: f64,
    /// Model vehicle mass m_v, kg: body plus load plus the rotating inertia
    /// of the rear axle and front axle referred to the wheels.
    pub mv: f64,
    /// Vehicle viscous friction b_v, N s/m (with the axle frictions referred
    /// to the wheels).
    pub bv: f64,
}

/// `[appendix.equivalent_parameters]` of a design vehicle file: lumped
/// values that override those derived from Table 5.2 (see
/// `data/vehicles/thesis-appendix.toml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EquivalentParameters {
    pub axle_stiffness_nm_per_rad: f64,
    pub axle_damping_nm_per_rad_s: f64,
    pub motor_inertia_kgm2: f64,
    pub motor_friction_nm_per_rad_s: f64,
    /// m_v with no load, kg.
    pub vehicle_mass_kg: f64,
    pub vehicle_friction_n_per_mps: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct AppendixTable {
    equivalent_parameters: EquivalentParameters,
}

/// A vehicle as the design reads it: the shared vehicle schema plus an
/// optional `[appendix.equivalent_parameters]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignVehicle {
    pub vehicle: Vehicle,
    pub equivalent: Option<EquivalentParameters>,
    /// The file it came from, as given.
    pub file: PathBuf,
}

impl DesignVehicle {
    /// The thesis vehicle of Table 5.2.
    pub fn thesis() -> DesignVehicle {
        DesignVehicle {
            vehicle: Vehicle::thesis(),
            equivalent: None,
            file: PathBuf::from("data/vehicles/thesis.toml"),
        }
    }

    /// Reads a vehicle file; an `[appendix]` table, if present, is the
    /// design's and is taken out before the shared schema parses the rest.
    pub fn load(file: &Path) -> Result<DesignVehicle, ConfigError> {
        let text = config::read_text(file)?;
        DesignVehicle::from_toml_str(&text, file)
    }

    /// Parses vehicle TOML; `file` labels errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<DesignVehicle, ConfigError> {
        let mut table: toml::Table = config::parse_toml(text, file)?;
        let equivalent = match table.remove("appendix") {
            None => None,
            Some(value) => {
                let t: AppendixTable =
                    value
                        .try_into()
                        .map_err(|e: toml::de::Error| ConfigError::Parse {
                            file: file.to_path_buf(),
                            message: format!("in [appendix]: {}", e.message()),
                        })?;
                let e = t.equivalent_parameters;
                for (key, v) in [
                    (
                        "appendix.equivalent_parameters.axle_stiffness_nm_per_rad",
                        e.axle_stiffness_nm_per_rad,
                    ),
                    (
                        "appendix.equivalent_parameters.motor_inertia_kgm2",
                        e.motor_inertia_kgm2,
                    ),
                    (
                        "appendix.equivalent_parameters.vehicle_mass_kg",
                        e.vehicle_mass_kg,
                    ),
                    (
                        "appendix.equivalent_parameters.axle_damping_nm_per_rad_s",
                        e.axle_damping_nm_per_rad_s,
                    ),
                ] {
                    require_positive(file, key, v)?;
                }
                for (key, v) in [
                    (
                        "appendix.equivalent_parameters.motor_friction_nm_per_rad_s",
                        e.motor_friction_nm_per_rad_s,
                    ),
                    (
                        "appendix.equivalent_parameters.vehicle_friction_n_per_mps",
                        e.vehicle_friction_n_per_mps,
                    ),
                ] {
                    require_non_negative(file, key, v)?;
                }
                Some(e)
            }
        };
        let vehicle = if equivalent.is_none() {
            Vehicle::from_toml_str(text, file)?
        } else {
            let rest = toml::to_string(&table).map_err(|e| ConfigError::Parse {
                file: file.to_path_buf(),
                message: e.to_string(),
            })?;
            Vehicle::from_toml_str(&rest, file)?
        };
        // The design divides by c_g (6.23: k_g/c_g); zero damping is a
        // valid plant but not a valid backlash-mode estimator model.
        if equivalent.is_none() {
            require_positive(
                file,
                "drivetrain.axle_damping_nm_per_rad_s",
                vehicle.drivetrain.axle_damping_nm_per_rad_s,
            )?;
        }
        Ok(DesignVehicle {
            vehicle,
            equivalent,
            file: file.to_path_buf(),
        })
    }

    /// Body mass with no load, kg (Table 5.2 m_total), what the RLS (6.42)
    /// measures.
    pub fn body_mass_no_load_kg(&self) -> f64 {
        self.vehicle.body.unloaded_mass_kg
    }

    /// The two-mass parameters with `load_kg` on board, for the Kalman
    /// filters: the Table 5.2 ones ([`DesignVehicle::table_params`]), except
    /// that `[appendix.equivalent_parameters]`, when present, replaces J_m,
    /// b_m, k_g, c_g, m_v (no load) and b_v.
    pub fn params(&self, load_kg: f64) -> DrivelineParams {
        let mut p = self.table_params(load_kg);
        if let Some(e) = &self.equivalent {
            p.jm = e.motor_inertia_kgm2;
            p.bm = e.motor_friction_nm_per_rad_s;
            p.kg = e.axle_stiffness_nm_per_rad;
            p.cg = e.axle_damping_nm_per_rad_s;
            p.mv = e.vehicle_mass_kg + load_kg;
            p.bv = e.vehicle_friction_n_per_mps;
        }
        p
    }

    /// The two-mass parameters of Table 5.2 with `load_kg` on board:
    /// m_v = m_total + load + (J_s + J_front)/r²,
    /// b_v = b_v,combined + (b_s + b_front)/r². The vehicle as measured,
    /// whatever equivalent parameters the file also gives.
    pub fn table_params(&self, load_kg: f64) -> DrivelineParams {
        let d = &self.vehicle.drivetrain;
        let r = d.tyre_radius_m;
        let mut p = DrivelineParams {
            jm: d.motor_inertia_kgm2,
            bm: d.motor_friction_nm_per_rad_s,
            kg: d.axle_stiffness_nm_per_rad,
            cg: d.axle_damping_nm_per_rad_s,
            n: d.gear_ratio,
            r,
            mv: self.vehicle.body.unloaded_mass_kg
                + (d.shaft_wheel_inertia_kgm2 + d.front_axle_inertia_kgm2) / (r * r),
            bv: d.vehicle_combined_friction_n_per_mps
                + (d.shaft_wheel_friction_nm_per_rad_s + d.front_axle_friction_nm_per_rad_s)
                    / (r * r),
        };
        p.mv += load_kg;
        p
    }
}

/// A continuous linear model ẋ = A x + B u, y = C x (6.3, 6.4).
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
}

/// State names in firmware units, in order.
pub fn state_names(kind: ModelKind) -> Vec<String> {
    let names: &[&str] = match kind {
        ModelKind::Kf5 => &[
            "theta_m_rpm_s",
            "omega_m_rpm",
            "d_v_rpm_s",
            "v_v_rpm",
            "theta_bl_rpm_s",
        ],
        ModelKind::Kf6 => &[
            "theta_m_rpm_s",
            "omega_m_rpm",
            "d_v_rpm_s",
            "v_v_rpm",
            "theta_bl_rpm_s",
            "f_load_fw",
        ],
        ModelKind::Kf4 => &["omega_m_rpm", "v_v_rpm", "theta_diff_rpm_s", "f_load_fw"],
    };
    names.iter().map(|s| s.to_string()).collect()
}

/// Output names.
pub fn output_names(kind: ModelKind) -> Vec<String> {
    match kind {
        ModelKind::Kf5 | ModelKind::Kf6 => vec!["theta_m_rpm_s".into(), "omega_m_rpm".into()],
        ModelKind::Kf4 => vec!["omega_m_rpm".into()],
    }
}

/// Input names (the same for every model, 6.21, 6.64, 6.72).
pub fn input_names() -> Vec<String> {
    vec!["t_m_fw".into(), "f_stic_fw".into()]
}

/// The continuous SI model of `kind` in `mode`: (6.22–6.25), (6.65–6.68) or
/// (6.73–6.76).
pub fn continuous(kind: ModelKind, mode: Mode, p: &DrivelineParams) -> StateSpace {
    match kind {
        ModelKind::Kf5 => five_state(mode, p, false),
        ModelKind::Kf6 => five_state(mode, p, true),
        ModelKind::Kf4 => four_state(mode, p),
    }
}

/// (6.22)–(6.25); with `load_state`, the 6-state (6.65)–(6.68).
fn five_state(mode: Mode, p: &DrivelineParams, load_state: bool) -> StateSpace {
    let nx = if load_state { 6 } else { 5 };
    let DrivelineParams {
        jm,
        bm,
        kg,
        cg,
        n,
        r,
        mv,
        bv,
    } = *p;
    let mut a = DMatrix::zeros(nx, nx);
    a[(0, 1)] = 1.0;
    a[(2, 3)] = 1.0;
    match mode {
        Mode::Contact => {
            // ω_m row: axle torque k_g (θ_m/n − d_v/r − θ_bl) + c_g (ω_m/n − v_v/r) at n.
            a[(1, 0)] = -kg / (jm * n * n);
            a[(1, 1)] = -(bm + cg / (n * n)) / jm;
            a[(1, 2)] = kg / (jm * n * r);
            a[(1, 3)] = cg / (jm * n * r);
            a[(1, 4)] = kg / (jm * n);
            // v_v row: the same axle torque at the wheel radius.
            a[(3, 0)] = kg / (mv * n * r);
            a[(3, 1)] = cg / (mv * n * r);
            a[(3, 2)] = -kg / (mv * r * r);
            a[(3, 3)] = -(bv + cg / (r * r)) / mv;
            a[(3, 4)] = -kg / (mv * r);
            // θ_bl row: zero, the backlash position holds in contact.
        }
        Mode::Backlash => {
            a[(1, 1)] = -bm / jm;
            a[(3, 3)] = -bv / mv;
            // (6.23) row 5: the shaft unwinds through the damper.
            a[(4, 0)] = kg / (cg * n);
            a[(4, 1)] = 1.0 / n;
            a[(4, 2)] = -kg / (cg * r);
            a[(4, 3)] = -1.0 / r;
            a[(4, 4)] = -kg / cg;
        }
    }
    if load_state {
        a[(3, 5)] = -1.0 / mv;
    }
    let mut b = DMatrix::zeros(nx, 2);
    b[(1, 0)] = 1.0 / jm;
    b[(3, 1)] = -1.0 / mv;
    let mut c = DMatrix::zeros(2, nx);
    c[(0, 0)] = 1.0;
    c[(1, 1)] = 1.0;
    StateSpace { a, b, c }
}

/// (6.73)–(6.76): states ω_m, v_v, θ_diff (motor rad), F_load (N).
fn four_state(mode: Mode, p: &DrivelineParams) -> StateSpace {
    let DrivelineParams {
        jm,
        bm,
        kg,
        cg,
        n,
        r,
        mv,
        bv,
    } = *p;
    let mut a = DMatrix::zeros(4, 4);
    match mode {
        Mode::Contact => {
            a[(0, 0)] = -(bm + cg / (n * n)) / jm;
            a[(0, 1)] = cg / (jm * n * r);
            a[(0, 2)] = -kg / (jm * n * n);
            a[(1, 0)] = cg / (mv * n * r);
            a[(1, 1)] = -(bv + cg / (r * r)) / mv;
            a[(1, 2)] = kg / (mv * n * r);
            a[(2, 0)] = 1.0;
            a[(2, 1)] = -n / r;
        }
        Mode::Backlash => {
            a[(0, 0)] = -bm / jm;
            a[(1, 1)] = -bv / mv;
            a[(2, 2)] = -kg / cg;
        }
    }
    a[(1, 3)] = -1.0 / mv;
    let mut b = DMatrix::zeros(4, 2);
    b[(0, 0)] = 1.0 / jm;
    b[(1, 1)] = -1.0 / mv;
    let mut c = DMatrix::zeros(1, 4);
    c[(0, 0)] = 1.0;
    StateSpace { a, b, c }
}

/// The single-mass model of the RLS mass estimator (6.41–6.43), at the
/// motor in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RlsModel {
    /// J_total with no load, kg m² (6.41).
    pub j_total_no_load: f64,
    /// J_axle (6.42): everything but the body mass, referred to the motor.
    pub j_axle: f64,
    /// n²/r² (6.42).
    pub mass_per_inertia: f64,
    /// b_total (6.41), Nm s/rad at the motor.
    pub b_total: f64,
    /// g C_0 r/n (6.43), Nm/kg: stiction torque per kg.
    pub stiction_torque_per_kg: f64,
    /// Body mass with no load, kg.
    pub mass_no_load: f64,
}

impl RlsModel {
    /// From the vehicle: J_total = J_axle + m r²/n², J_axle = J_m +
    /// (m_v − m_body) r²/n² (the rotating inertia the model mass carries).
    ///
    /// The single-mass model (§5.3.3) is the vehicle's inertia and driving
    /// losses, so it takes the Table 5.2 parameters
    /// ([`DesignVehicle::table_params`]) even when the file gives Appendix A
    /// equivalent ones: those are a two-mass fit (b_v = 72.7 N s/m against
    /// the measured 18.8 plus the axles' friction) that reproduces the
    /// appendix matrices, and as losses in (6.41) they would be 3.7 times
    /// too large, underestimating the net torque and so the mass.
    pub fn new(v: &DesignVehicle) -> RlsModel {
        let p = v.table_params(0.0);
        let m_body = v.body_mass_no_load_kg();
        let ratio = p.r * p.r / (p.n * p.n);
        let j_axle = p.jm + (p.mv - m_body) * ratio;
        RlsModel {
            j_total_no_load: j_axle + m_body * ratio,
            j_axle,
            mass_per_inertia: 1.0 / ratio,
            b_total: p.bm + p.bv * ratio,
            stiction_torque_per_kg: G * v.vehicle.rolling.cr0 * p.r / p.n,
            mass_no_load: m_body,
        }
    }

    /// Θ = 1/J_total → body mass, kg (6.42).
    pub fn mass_from_theta(&self, theta: f64) -> f64 {
        (1.0 / theta - self.j_axle) * self.mass_per_inertia
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rls_model_round_trips_mass() {
        let v = DesignVehicle::thesis();
        let m = RlsModel::new(&v);
        assert!((m.mass_from_theta(1.0 / m.j_total_no_load) - 482.5).abs() < 1e-9);
        // the axle-and-motor equivalent mass the thesis quotes (§6.3.8: ~71 kg)
        let eq = m.j_axle * m.mass_per_inertia;
        assert!((60.0..80.0).contains(&eq), "{eq}");
    }

    #[test]
    fn contact_rows_balance_the_axle_torque() {
        // a pure twist-free rigid motion (θ_m/n = d_v/r, θ_bl = 0) exerts no
        // spring force: the spring columns of each row cancel
        let p = DesignVehicle::thesis().params(0.0);
        let m = continuous(ModelKind::Kf5, Mode::Contact, &p);
        let x = [p.n, 0.0, p.r, 0.0, 0.0];
        for row in [1, 3] {
            let s: f64 = (0..5).map(|j| m.a[(row, j)] * x[j]).sum();
            assert!(s.abs() < 1e-9 * m.a[(row, 0)].abs(), "row {row}: {s}");
        }
    }

    /// The 4-state model is the 5-state one seen through
    /// z = (ω_m, v_v, θ_diff = θ_m − n d_v/r − n θ_bl) (6.69): T A₅ = A₄ T
    /// and T B₅ = B₄ in both modes, and F_load enters like F_stic.
    #[test]
    fn four_state_is_the_five_state_model_projected() {
        let p = DesignVehicle::thesis().params(100.0);
        let t = DMatrix::from_row_slice(
            3,
            5,
            &[
                0.0,
                1.0,
                0.0,
                0.0,
                0.0, //
                0.0,
                0.0,
                0.0,
                1.0,
                0.0, //
                1.0,
                0.0,
                -p.n / p.r,
                0.0,
                -p.n,
            ],
        );
        for mode in Mode::ALL {
            let m5 = continuous(ModelKind::Kf5, mode, &p);
            let m4 = continuous(ModelKind::Kf4, mode, &p);
            let a4 = m4.a.view((0, 0), (3, 3)).into_owned();
            let lhs = &t * &m5.a;
            let rhs = &a4 * &t;
            let scale = lhs.abs().max();
            assert!(
                (&lhs - &rhs).abs().max() < 1e-12 * scale,
                "{mode}: {lhs} vs {rhs}"
            );
            let b4 = m4.b.view((0, 0), (3, 2)).into_owned();
            assert!((&t * &m5.b - b4).abs().max() < 1e-12);
            assert_eq!(m4.a[(1, 3)], m4.b[(1, 1)]);
            let m6 = continuous(ModelKind::Kf6, mode, &p);
            assert_eq!(m6.a[(3, 5)], m6.b[(3, 1)]);
            assert_eq!(
                m6.a.view((0, 0), (5, 5)).into_owned(),
                m5.a,
                "kf6 extends kf5"
            );
        }
    }
}
