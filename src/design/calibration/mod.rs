//! The calibration file: the contract between the offline design (host, f64)
//! and the fixed-point firmware estimators that load it.
//!
//! A calibration holds exactly the constants the firmware loads, no more:
//! each an [`QScalar`] or a [`QMatrix`], the raw 32-bit integers in the IQ
//! format the firmware holds the constant in, and, for readers, the real
//! values they were quantised from; plus provenance ([`Meta`]) and, as
//! plain reals, the design quantities the constants were derived from. The
//! design (`design::build`) computes every derived constant; the loader
//! (`loader`) copies raw integers and checks formats, nothing else. Loading
//! ([`Calibration::load`]) checks every entry: the format parses, the real
//! value fits the format, the raw integer is exactly the quantisation of the
//! real value (round to nearest, [`QFormat::quantize`]), the matrix
//! dimensions agree with the model. An error names the file and the entry
//! (`kf.contact_rows[1][0]`).
//!
//! # Units (thesis §6.2.3, eqs. 6.27–6.36)
//! The Kalman filter state is in the firmware units of the thesis: every
//! speed in motor rpm, every position in motor rpm·s, torques and forces in
//! 0.01 Nm referred to the motor. The RLS (§6.3) runs per unit of a base
//! torque and acceleration; [`RlsSi`] records the SI quantities (torque Nm,
//! acceleration rad/s², Θ = 1/J in 1/(kg m²)) its constants come from.
//!
//! # How the firmware reads it
//! - `kf.contact_rows`, `kf.backlash_rows`: the 1 ms prediction
//!   x⁻ = A_d x + B_d u (6.5) of each mode in the filter's row form,
//!   u = [T_m, F_stic] in 0.01 Nm at the motor, the contact B_d in both
//!   modes (§6.3.6).
//! - `kf.gain.k`: the steady-state gain K_d-co (contact; in backlash the
//!   vehicle side runs open loop, 6.38, and kf5 corrects its motor side
//!   with the θm and ωm rows), designed on the rate `kf.gain.rate`; the measurement
//!   arrives every 5 ms and its correction K(y − C x⁻) times
//!   `kf.gain.share_per_step` (1/5) is applied over the next five 1 ms
//!   steps (§6.2.5).
//! - `mass_correction`: the Jacobians J_A_d-co, J_A_d-bl, J_B_d, J_K
//!   (6.47–6.50) with respect to the inverse model mass, in the same row
//!   form; the firmware applies X = X_no-load + J · (1/m_v − 1/m_v,no-load)
//!   (6.52–6.55, see [`MassCorrection`]) once a mass is selected.
//! - `stiction`: the per-kg F_stic limits (6.17, 6.43).
//! - `rls`: the mass estimator constants (6.41–6.46), per unit.
//! - `backlash_switch`: the mode condition (6.26) in firmware units.

pub mod cross_check;

use std::collections::BTreeSet;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::firmware::block::Shape;
use crate::firmware::entries;
use crate::q::{QError, QFormat};
use crate::util::config::{self, ConfigError};

/// Version of the calibration schema; bumped on incompatible changes.
pub const SCHEMA_VERSION: u32 = 2;

/// The IQ format of the Kalman filter constants (§6.2.3).
pub const KF_FORMAT: QFormat = QFormat::new_const(18);
/// The IQ format of the RLS constants (§6.3.2).
pub const RLS_FORMAT: QFormat = QFormat::new_const(23);
/// The default IQmath format (§6.2.3), used for masses and large gains.
pub const DEFAULT_FORMAT: QFormat = QFormat::new_const(16);
/// A format for small positive constants (inverse masses, time ratios).
pub const FINE_FORMAT: QFormat = QFormat::new_const(30);

mod format_name {
    use super::QFormat;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(f: &QFormat, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&f.to_string())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<QFormat, D::Error> {
        let name = String::deserialize(d)?;
        QFormat::parse(&name).map_err(serde::de::Error::custom)
    }
}

/// Why a constant could not be quantised, or a loaded entry is inconsistent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EntryError {
    /// The real value does not fit the declared format (or is not finite).
    #[error("entry `{entry}`: {source}")]
    DoesNotFit {
        entry: String,
        #[source]
        source: QError,
    },
    /// The raw integer is not the quantisation of the declared real value.
    #[error(
        "entry `{entry}`: raw {raw} does not match its value {value} in {format} \
         (which quantises to {expected})"
    )]
    RawMismatch {
        entry: String,
        raw: i32,
        value: f64,
        format: QFormat,
        expected: i32,
    },
    /// Rows of unequal length, or raw and value of different shapes, or a
    /// shape that does not match the model.
    #[error("entry `{entry}`: {message}")]
    Shape { entry: String, message: String },
    /// Two redundant entries that disagree (`cross_check`).
    #[error("entry `{entry}` contradicts `{other}`: {message}")]
    Contradiction {
        entry: String,
        other: String,
        message: String,
    },
}

/// One quantised constant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QScalar {
    #[serde(with = "format_name")]
    pub format: QFormat,
    /// The integer the firmware loads.
    pub raw: i32,
    /// The real value it was quantised from (for readers and checking).
    pub value: f64,
}

impl QScalar {
    /// Quantises `value` in `format`; the error names `entry`.
    pub fn new(entry: &str, value: f64, format: QFormat) -> Result<QScalar, EntryError> {
        let raw = format
            .quantize(value)
            .map_err(|source| EntryError::DoesNotFit {
                entry: entry.to_string(),
                source,
            })?;
        Ok(QScalar { format, raw, value })
    }

    /// The value the raw integer represents.
    pub fn represented(&self) -> f64 {
        self.format.to_f64(self.raw)
    }

    /// Checks raw against value.
    pub fn validate(&self, entry: &str) -> Result<(), EntryError> {
        check_entry(entry, self.format, self.raw, self.value)
    }
}

fn check_entry(entry: &str, format: QFormat, raw: i32, value: f64) -> Result<(), EntryError> {
    let expected = format
        .quantize(value)
        .map_err(|source| EntryError::DoesNotFit {
            entry: entry.to_string(),
            source,
        })?;
    if expected != raw {
        return Err(EntryError::RawMismatch {
            entry: entry.to_string(),
            raw,
            value,
            format,
            expected,
        });
    }
    Ok(())
}

/// A quantised matrix, row-major: `raw[i][j]` is entry (i, j).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QMatrix {
    #[serde(with = "format_name")]
    pub format: QFormat,
    pub rows: usize,
    pub cols: usize,
    pub raw: Vec<Vec<i32>>,
    pub value: Vec<Vec<f64>>,
}

impl QMatrix {
    /// Quantises a row-major matrix; the error names `entry[i][j]`.
    pub fn new(entry: &str, value: &[Vec<f64>], format: QFormat) -> Result<QMatrix, EntryError> {
        let rows = value.len();
        let cols = value.first().map_or(0, Vec::len);
        let mut raw = Vec::with_capacity(rows);
        for (i, row) in value.iter().enumerate() {
            if row.len() != cols {
                return Err(EntryError::Shape {
                    entry: entry.to_string(),
                    message: format!("row {i} has {} entries, row 0 has {cols}", row.len()),
                });
            }
            let mut r = Vec::with_capacity(cols);
            for (j, &x) in row.iter().enumerate() {
                r.push(
                    format
                        .quantize(x)
                        .map_err(|source| EntryError::DoesNotFit {
                            entry: format!("{entry}[{i}][{j}]"),
                            source,
                        })?,
                );
            }
            raw.push(r);
        }
        Ok(QMatrix {
            format,
            rows,
            cols,
            raw,
            value: value.to_vec(),
        })
    }

    /// The values the raw integers represent.
    pub fn represented(&self) -> Vec<Vec<f64>> {
        self.raw
            .iter()
            .map(|r| r.iter().map(|&x| self.format.to_f64(x)).collect())
            .collect()
    }

    /// Checks shape and every raw integer against its value.
    pub fn validate(&self, entry: &str) -> Result<(), EntryError> {
        let shape_err = |message: String| EntryError::Shape {
            entry: entry.to_string(),
            message,
        };
        if self.raw.len() != self.rows || self.value.len() != self.rows {
            return Err(shape_err(format!(
                "declares {} rows but raw has {} and value has {}",
                self.rows,
                self.raw.len(),
                self.value.len()
            )));
        }
        for i in 0..self.rows {
            if self.raw[i].len() != self.cols || self.value[i].len() != self.cols {
                return Err(shape_err(format!(
                    "declares {} columns but row {i} of raw has {} and of value has {}",
                    self.cols,
                    self.raw[i].len(),
                    self.value[i].len()
                )));
            }
            for j in 0..self.cols {
                check_entry(
                    &format!("{entry}[{i}][{j}]"),
                    self.format,
                    self.raw[i][j],
                    self.value[i][j],
                )?;
            }
        }
        Ok(())
    }

    fn require_shape(&self, entry: &str, rows: usize, cols: usize) -> Result<(), EntryError> {
        if self.rows != rows || self.cols != cols {
            return Err(EntryError::Shape {
                entry: entry.to_string(),
                message: format!(
                    "is {}x{}, the model needs {rows}x{cols}",
                    self.rows, self.cols
                ),
            });
        }
        Ok(())
    }
}

/// Which estimator model a calibration is for: the filter a pipeline runs
/// (`firmware::pipeline::Filter`, declared there once with its layout,
/// sizes and whether a pipeline estimates the mass on it).
pub use crate::firmware::pipeline::Filter as ModelKind;

/// The sample period the steady-state gain was designed on (§6.2.5). The
/// thesis is ambiguous here: its K_GA rows 1, 2, 4 are reproduced by a DARE
/// on the 1 ms model, while §6.2.5 describes the gain as applied per 5 ms
/// correction, so both are offered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum GainRate {
    /// DARE on the 1 ms A_d (reproduces the printed K_GA rows 1, 2, 4).
    #[serde(rename = "1ms")]
    Ms1,
    /// DARE on the 5 ms A_d, as §6.2.5 says.
    #[serde(rename = "5ms")]
    Ms5,
}

impl GainRate {
    /// `1ms` or `5ms`.
    pub fn name(self) -> &'static str {
        match self {
            GainRate::Ms1 => "1ms",
            GainRate::Ms5 => "5ms",
        }
    }
    /// The period, s.
    pub fn period_s(self) -> f64 {
        match self {
            GainRate::Ms1 => 0.001,
            GainRate::Ms5 => 0.005,
        }
    }
}

impl fmt::Display for GainRate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a calibration came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Meta {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// `CARGO_PKG_VERSION` of the drivebench that wrote it.
    pub drivebench_version: String,
    /// The vehicle file the design read, as given on the command line.
    pub vehicle_file: String,
    /// The vehicle's `name`.
    pub vehicle_name: String,
    pub model: ModelKind,
    /// Name of the Q preset, or the path of the Q file.
    pub q_source: String,
    /// Name of the R preset, or the path of the R file.
    pub r_source: String,
    pub gain_rate: GainRate,
    /// How A_d and B_d were computed: `taylor` (6.7, 6.8) or `expm`.
    pub discretisation: String,
    /// Taylor order (the thesis uses 5); 0 for `expm`.
    pub taylor_order: u32,
    /// Prediction period, s (1 ms).
    pub estimator_period_s: f64,
    /// Measurement/correction period, s (5 ms).
    pub correction_period_s: f64,
    /// Entries whose Q format was chosen on the command line, not the
    /// default (`kf.gain.k = "I20Q12"`).
    /// Omitted when empty, so files stay loadable by the first schema.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub format_overrides: std::collections::BTreeMap<String, String>,
    /// The models (`backlash 5ms`) whose truncated series was further than
    /// `design::build::TRUNCATION_TOLERANCE` from the exact exponential and
    /// was replaced by it. Omitted when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub expm_fallback: Vec<String>,
    /// Why the design was made as it was (`design --note`): e.g. which
    /// vehicle file and why that one. Free text for readers; no constant
    /// depends on it. Omitted when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// Conversions between SI and firmware units (6.29–6.36), for readers and
/// the host (summaries convert the vehicle speed with
/// `motor_rpm_per_vehicle_mps`). No firmware constant: plain reals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Units {
    /// 30/π: motor rad/s → motor rpm (6.32).
    pub rpm_per_rad_s: f64,
    /// (30/π)(n/r): vehicle m/s → motor rpm (6.33).
    pub motor_rpm_per_vehicle_mps: f64,
    /// (30/π)·n: axle (wheel-side) rad/s → motor rpm (6.34).
    pub motor_rpm_per_axle_rad_s: f64,
    /// 100·r/n: wheel force N → firmware torque at the motor (6.36 inverted).
    pub fw_torque_per_wheel_n: f64,
}

/// The steady-state Kalman gain for the contact mode (6.37).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gain {
    /// The rate whose A_d the DARE was solved on.
    pub rate: GainRate,
    /// Number of 1 ms steps one 5 ms correction is spread over (§6.2.5).
    pub correction_steps: u32,
    /// K_d-co (n × p), a-posteriori form of (6.37).
    pub k: QMatrix,
    /// 1 / correction_steps: the share of a correction applied per 1 ms
    /// step (§6.2.5).
    pub share_per_step: QScalar,
    /// Diagonal of Q the gain was designed with (firmware units).
    pub q_diag: Vec<f64>,
    /// Diagonal of R.
    pub r_diag: Vec<f64>,
    /// Spectral radius of the error dynamics (I − K C) A (< 1 on the
    /// observable subspace).
    pub error_dynamics_spectral_radius: f64,
    /// Moduli of error-dynamics eigenvalues on the unit circle that belong
    /// to unobservable modes, left uncorrected (kf5/kf6: the split of the
    /// vehicle position between d_v and θ_bl in contact mode).
    pub unobservable_marginal_modes: Vec<f64>,
}

/// The Kalman filter part.
///
/// The prediction x⁻ = A_d x + B_d u (6.5) is held in the filter's row form
/// (`firmware::kf`): per state, the coefficients on [x, T_m, F_stic]; for
/// the models whose positions wrap (kf5, kf6: θm at state 0, dv at state 2)
/// on [Δ = θm − dv, the other states, T_m, F_stic], Δ's coefficient being
/// −A[0][2] in row 0 and A[i][0] elsewhere. The design checks that A_d
/// carries the positions only through θm − dv before writing it so.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanCalibration {
    /// State names with units, in order (`omega_m_rpm`, ...).
    pub states: Vec<String>,
    /// Input names (`t_m_fw`, `f_stic_fw`).
    pub inputs: Vec<String>,
    /// Output names (the states the Hall sensor measures, 6.25, 6.68, 6.76).
    pub outputs: Vec<String>,
    /// Steps per second (1000): ω_bl = Δθ_bl × 1000 (6.26).
    pub steps_per_second: u32,
    /// `[A_d,co B_d,co]` at 1 ms in row form (6.7, 6.8).
    pub contact_rows: QMatrix,
    /// `[A_d,bl B_d,co]` at 1 ms in row form: the contact B_d in both
    /// modes (§6.3.6).
    pub backlash_rows: QMatrix,
    pub gain: Gain,
    /// The 5 ms Hall period, s: speed × period = position step.
    pub hall_period_s: QScalar,
    /// The 1 ms estimator period, s (kf4's external θbl).
    pub step_period_s: QScalar,
    /// The Hall edge pitch, 15° (24 edges per motor revolution), in motor
    /// rpm·s (1/24 rev × 60 s/min = 2.5): a window without an edge bounds
    /// the speed by it over the time since the last edge.
    pub edge_pitch_rpm_s: QScalar,
    /// Body mass with no load, kg: the mass the stiction limits (6.17) are
    /// taken at before a mass is selected.
    pub vehicle_mass_no_load_kg: QScalar,
}

/// Mass correction of the discrete matrices (§6.3.5, 6.47–6.55).
///
/// The thesis prints 6.47 with `1/(m_full − m_no)` and 6.52 with
/// `× 1/m_load`; a Jacobian with respect to the *inverse mass* (which the
/// matrices are almost linear in) is what its appendix values are, so
/// drivebench defines, with m_v the model mass (vehicle plus wheel-referred
/// rotating inertia):
/// J = (X(m_v,no + Δm) − X(m_v,no)) / (1/(m_v,no + Δm) − 1/m_v,no),
/// X(m_load) ≈ X_no-load + J · (1/(m_v,no + m_load) − 1/m_v,no).
/// (The thesis' A.17/A.19 values are the same secant taken in 1/m_body:
/// J_thesis ≈ J · Δ(1/m_v)/Δ(1/m_body); drivebench keeps 1/m_v, in which the
/// matrices are nearly linear: 2.5e-4 worst error at 750 kg instead of 3.5 %.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassCorrection {
    /// Model mass m_v with no load, kg (body + (J_s + J_front)/r²), for
    /// readers.
    pub model_mass_no_load_kg: f64,
    /// The load of the second design point, kg (250), for readers.
    pub jacobian_load_kg: f64,
    /// `[J_A_d-co J_B_d]` (6.47, 6.49) in the filter's row form.
    pub contact_rows: QMatrix,
    /// `[J_A_d-bl J_B_d]` (6.48, 6.49) in the filter's row form.
    pub backlash_rows: QMatrix,
    /// J_K_d-co (6.50), for the gain in `kf.gain.k`.
    pub j_k: QMatrix,
    /// 4096 in I16Q16: `_IQ16div(4096, m)` has the raw bits of 1/m in Q28.
    pub q28_numerator: QScalar,
    /// m_v − m_body: the wheel-referred rotating inertia as mass, kg (6.51).
    pub rotating_equivalent_kg: QScalar,
    /// 1 / m_v,no-load in Q28 (of m_v,no-load as I16Q16 holds it, which is
    /// what `_IQ16div(4096, m)` gives).
    pub inverse_model_mass_no_load: QScalar,
    /// Worst relative error of the linear correction over 0..=750 kg load,
    /// per matrix (as Figs. 6.25–6.28), for readers.
    pub worst_relative_error: std::collections::BTreeMap<String, f64>,
}

/// Stiction input F_stic (6.17, 6.18) in firmware units.
///
/// Sign convention (Appendix A.3): the second input enters the vehicle-speed
/// row as −F_stic/m_v, so F_stic is the *resisting* force:
/// F_stic = min(|F_w|, max_stationary)·sgn(F_w) when v_v = 0,
/// F_stic = max_moving·sgn(v_v) when moving (6.18 with its sign folded into
/// B_d). The limits are the per-kg slopes times the mass (6.43).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stiction {
    /// C_r0 g (r/n) 100: stationary limit per kg (0.01 Nm per kg).
    pub stationary_per_kg_fw: QScalar,
    /// C_r0 C_r0-scaler g (r/n) 100: moving limit per kg.
    pub moving_per_kg_fw: QScalar,
    /// A vehicle speed below this (motor rpm) counts as |v_v| = 0 in (6.18),
    /// and a Hall speed below it as stationary for the RLS reset: the Hall
    /// speed is exactly 0 when no edge arrives in a 5 ms window, so 1 rpm
    /// is "no motion the sensor can see".
    pub standstill_rpm: QScalar,
}

/// The traction-loss detector (`firmware::traction`, §7.4.2): the
/// accelerometer's speed step and the detector's thresholds, motor rpm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Traction {
    /// Motor rpm per 5 ms window per m/s² of vehicle acceleration: the
    /// gearing and tyre radius (`units.motor_rpm_per_vehicle_mps`) × 5 ms.
    pub accel_step_rpm: QScalar,
    /// The Hall rise over 4 windows beyond the accelerometer's that is a
    /// slip.
    pub slip_rise_rpm: QScalar,
    /// The Hall speed within this of the accelerometer's vehicle speed is
    /// traction regained.
    pub grip_band_rpm: QScalar,
    /// The accelerometer bias' learning rate per window.
    pub bias_rate: QScalar,
    /// The most one window's disagreement teaches the bias, rpm.
    pub bias_step_limit_rpm: QScalar,
    /// The longest slip believed, 5 ms windows.
    pub max_slip_windows: u16,
}

/// 2nd-order IIR section y = b0 x + b1 x₋₁ + b2 x₋₂ − a1 y₋₁ − a2 y₋₂, its
/// feedback coefficients stored negated, as the firmware holds them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Biquad {
    pub cutoff_hz: f64,
    pub sample_period_s: f64,
    pub b0: QScalar,
    pub b1: QScalar,
    pub b2: QScalar,
    /// −a1.
    pub neg_a1: QScalar,
    /// −a2.
    pub neg_a2: QScalar,
}

/// The SI quantities at the motor the per-unit RLS constants are derived
/// from (§6.3, 6.41–6.43), for readers: torque Nm, acceleration rad/s²,
/// Θ = 1/J_total in 1/(kg m²).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlsSi {
    /// Θ for the unloaded vehicle, 1/J_total (6.41), as I9Q23 holds it.
    pub theta_unloaded: f64,
    /// J_axle (6.42): motor and drivetrain inertia at the motor, kg m².
    pub j_axle_kgm2: f64,
    /// n²/r² (6.42), kg per kg m² at the motor.
    pub mass_per_inertia: f64,
    /// b_total (6.41) at the motor, Nm per rad/s.
    pub b_total_nm_per_rad_s: f64,
    /// g C_0 r/n (6.43): stiction torque per kg of mass, Nm/kg.
    pub stiction_torque_per_kg: f64,
    /// RLS enabled only when |filtered torque| ≥ this, Nm …
    pub enable_min_torque_nm: f64,
    /// … and |filtered acceleration| ≥ this, rad/s².
    pub enable_min_accel_rad_s2: f64,
    /// The per-unit torque base T_b, Nm; α_b = T_b Θ_unloaded.
    pub torque_base_nm: f64,
}

/// RLS mass estimator (§6.3, 6.41–6.46), per unit (`firmware::rls`): T_b
/// the base torque, α_b = T_b / J_unloaded the base acceleration. Every
/// entry is a constant the firmware loads; `si` records what they were
/// derived from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rls {
    pub period_s: f64,
    /// A mass is selected when it changes by less than `select_delta_kg`
    /// per iteration for this many consecutive enabled iterations …
    pub select_samples: u32,
    /// Reset to unloaded after this long stationary, s.
    pub reset_stationary_s: f64,
    /// The same in RLS iterations.
    pub reset_stationary_iterations: u32,
    /// Forgetting factor λ (0.98; "R" in 6.44–6.46).
    pub forgetting: QScalar,
    /// 1/λ, for (6.46).
    pub inv_forgetting: QScalar,
    /// Initial covariance P₀ (not given in the thesis; drivebench's choice).
    pub p_initial: QScalar,
    /// Firmware torque (0.01 Nm) → per-unit torque: 0.01 / T_b.
    pub pu_per_fw_torque: QScalar,
    /// π/30: motor rpm → motor rad/s (6.29).
    pub rad_s_per_rpm: QScalar,
    /// The saturation of the speed step, rpm per sample.
    pub max_step_rpm: QScalar,
    /// Speed step (rpm) → per-unit acceleration: (π/30)/(T_s α_b) (the
    /// samples per second over α_b; `firmware::rls`).
    pub pu_accel_per_step: QScalar,
    /// b_total (π/30) / T_b: per-unit friction torque per rpm (6.41).
    pub pu_friction_per_rpm: QScalar,
    /// g C_0 r/n / T_b: per-unit stiction torque per kg (6.43).
    pub pu_stiction_per_kg: QScalar,
    /// Enabled only at a Hall speed of at least this, rpm: below it (0.5
    /// Hall edges per 5 ms) the speed from edge timing is mostly stale
    /// windows, and while the backlash is taken up at moving off the motor
    /// speed says nothing about the vehicle's inertia.
    pub min_speed_rpm: QScalar,
    /// |filtered torque| threshold, per unit.
    pub torque_threshold: QScalar,
    /// |filtered acceleration| threshold, per unit.
    pub accel_threshold: QScalar,
    /// Θ/Θ_unloaded below this (a total inertia 8 times the unloaded one)
    /// is taken as corrupted, and the RLS re-initialises …
    pub theta_min: QScalar,
    /// … and above this: a load cannot be negative, so a Θ half as large
    /// again as the unloaded one is not a mass.
    pub theta_max: QScalar,
    /// J_unloaded n²/r², kg (6.42).
    pub unloaded_equivalent_kg: QScalar,
    /// J_axle n²/r², kg (6.42).
    pub axle_equivalent_kg: QScalar,
    /// Unloaded body mass, kg (initialisation and reset).
    pub unloaded_mass_kg: QScalar,
    /// A mass is selected when it changes by less than this per iteration …
    pub select_delta_kg: QScalar,
    /// … and only once P is at most this (per unit, like P₀): the minimum
    /// excitation before a selection (drivebench's choice, 1 % of P₀).
    pub select_max_p: QScalar,
    /// A Hall speed below this (rpm) counts as stationary for the reset.
    pub stationary_rpm: QScalar,
    /// Pre-filter of torque and acceleration (10 Hz Butterworth at 5 ms).
    pub prefilter: Biquad,
    pub si: RlsSi,
}

/// The contact/backlash condition (6.26) in firmware units:
/// in backlash ⇔ |(ω_m − v_v − ω_bl)·c_g/k_g + (θ_m − d_v)| < α_bl/2, all
/// speeds in motor rpm and positions in motor rpm·s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacklashSwitch {
    /// α_bl / 2 at the motor, rpm·s.
    pub half_gap_rpm_s: QScalar,
    /// c_g / k_g, s.
    pub damping_over_stiffness_s: QScalar,
}

/// A complete calibration: exactly the constants the firmware of its
/// model's pipelines loads. `mass_correction` and `rls` are present only
/// for a model a mass-estimating pipeline runs on
/// ([`ModelKind::estimates_mass`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    pub meta: Meta,
    pub units: Units,
    pub backlash_switch: BacklashSwitch,
    pub stiction: Stiction,
    pub kf: KalmanCalibration,
    pub traction: Traction,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_correction: Option<MassCorrection>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rls: Option<Rls>,
}

/// A calibration that could not be loaded or saved.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{file}: {source}")]
    Entry {
        file: PathBuf,
        #[source]
        source: EntryError,
    },
    #[error("{file}: cannot write: {source}")]
    Write {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot serialise the calibration: {0}")]
    Serialise(String),
}

/// Refuses a calibration whose `meta.schema_version` is not
/// [`SCHEMA_VERSION`]. Text that does not parse as TOML is left to the full
/// parse to report.
fn require_schema(text: &str, file: &Path) -> Result<(), ConfigError> {
    let Ok(doc) = text.parse::<toml::Table>() else {
        return Ok(());
    };
    let version = doc.get("meta").and_then(|m| m.get("schema_version"));
    match version.and_then(toml::Value::as_integer) {
        Some(v) if v == i64::from(SCHEMA_VERSION) => Ok(()),
        Some(v) => Err(ConfigError::invalid(
            file,
            "meta.schema_version",
            format!("calibration schema {v} is not one this drivebench reads (it reads schema {SCHEMA_VERSION}): regenerate the calibration with `drivebench design`"),
        )),
        // missing or not an integer: the full parse names it
        None => Ok(()),
    }
}

/// A quantised entry, for reports and checks.
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    Scalar(QScalar),
    Matrix(QMatrix),
}

impl Entry {
    /// The format it is declared in.
    pub fn format(&self) -> QFormat {
        match self {
            Entry::Scalar(s) => s.format,
            Entry::Matrix(m) => m.format,
        }
    }
}

/// A calibration's constants looked up by their dotted entry names
/// (`kf.gain.k`), as the firmware blocks declare them
/// (`firmware::block::Constant`): the calibration's TOML tree, so no list
/// of names is kept beside the blocks' declarations.
#[derive(Debug, Clone)]
pub struct EntryTable {
    tree: toml::Value,
}

impl EntryTable {
    fn value(&self, entry: &str) -> Option<&toml::Value> {
        entry.split('.').try_fold(&self.tree, |v, key| v.get(key))
    }

    /// Entry `entry` as a scalar (`None` if absent or not a scalar).
    pub fn scalar(&self, entry: &str) -> Option<QScalar> {
        self.value(entry)?.clone().try_into().ok()
    }

    /// Entry `entry` as a matrix.
    pub fn matrix(&self, entry: &str) -> Option<QMatrix> {
        self.value(entry)?.clone().try_into().ok()
    }

    /// Entry `entry` as a quantised entry of `shape`.
    pub fn entry(&self, entry: &str, shape: Shape) -> Option<Entry> {
        match shape {
            Shape::Scalar => self.scalar(entry).map(Entry::Scalar),
            Shape::Rows | Shape::Gain => self.matrix(entry).map(Entry::Matrix),
            Shape::Count => None,
        }
    }

    /// A whole-number entry (a count).
    pub fn integer(&self, entry: &str) -> Option<i64> {
        self.value(entry)?.as_integer()
    }
}

impl Calibration {
    /// Reads, parses and validates a calibration file.
    pub fn load(file: &Path) -> Result<Calibration, CalibrationError> {
        let text = config::read_text(file)?;
        Calibration::from_toml_str(&text, file)
    }

    /// Parses and validates calibration TOML; `file` labels errors. A
    /// schema other than [`SCHEMA_VERSION`] is refused before anything else
    /// is read, so its error says that rather than naming a field.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Calibration, CalibrationError> {
        require_schema(text, file)?;
        let cal: Calibration = config::parse_toml(text, file)?;
        // the entries are read out of the calibration's TOML tree
        // ([`Calibration::table`]): a number that parsed into a field but has
        // no TOML form (a u64 beyond i64) is refused here
        toml::Value::try_from(&cal).map_err(|e| {
            ConfigError::invalid(
                file,
                "calibration",
                format!("a value has no TOML form: {e}"),
            )
        })?;
        cal.validate().map_err(|source| CalibrationError::Entry {
            file: file.to_path_buf(),
            source,
        })?;
        Ok(cal)
    }

    /// The TOML text of this calibration.
    pub fn to_toml_string(&self) -> Result<String, CalibrationError> {
        let body = toml::to_string(self).map_err(|e| CalibrationError::Serialise(e.to_string()))?;
        Ok(format!(
            "# drivebench calibration (schema {SCHEMA_VERSION}), written by `drivebench design`.\n\
             # Every constant: `raw` is what the firmware loads, in `format`; `value` is the\n\
             # real value it was quantised from. See src/design/calibration.rs for units.\n\
             {body}"
        ))
    }

    /// Writes the calibration atomically: a temporary file beside `file`,
    /// then a rename, so nothing half-written is ever left at `file`.
    pub fn save(&self, file: &Path) -> Result<(), CalibrationError> {
        let text = self.to_toml_string()?;
        write_atomic(file, text.as_bytes()).map_err(|source| CalibrationError::Write {
            file: file.to_path_buf(),
            source,
        })
    }

    /// Its constants by entry name.
    pub fn table(&self) -> EntryTable {
        EntryTable {
            // plain data that `to_toml_string` writes (and `load` read) as
            // TOML: it always has a tree, and an empty one would hide entries
            tree: toml::Value::try_from(self).expect("a calibration is a TOML tree"),
        }
    }

    /// Every quantised entry with its dotted name, in file order: those the
    /// blocks of its model's pipelines declare (`firmware::entries::entries_of`)
    /// that it holds.
    pub fn entries(&self) -> Vec<(String, Entry)> {
        let table = self.table();
        entries::entries_of(self.meta.model)
            .into_iter()
            .filter(|c| c.is_quantised())
            .filter_map(|c| {
                let e = table.entry(c.entry, c.shape)?;
                Some((c.entry.to_string(), e))
            })
            .collect()
    }

    /// Checks every entry (raw against value, fit, shape), the dimensions
    /// against the model, that the mass sections are there exactly when
    /// the model estimates its mass, and the redundant entries against each
    /// other ([`cross_check`]).
    pub fn validate(&self) -> Result<(), EntryError> {
        for (name, e) in self.entries() {
            match e {
                Entry::Scalar(s) => s.validate(&name)?,
                Entry::Matrix(m) => m.validate(&name)?,
            }
        }
        let model = self.meta.model;
        let n = model.states();
        let p = model.outputs();
        let k = &self.kf;
        for (name, len) in [
            ("kf.states", k.states.len()),
            ("kf.gain.q_diag", k.gain.q_diag.len()),
        ] {
            if len != n {
                return Err(EntryError::Shape {
                    entry: name.into(),
                    message: format!("has {len} entries, {model} has {n} states"),
                });
            }
        }
        for (name, len) in [
            ("kf.outputs", k.outputs.len()),
            ("kf.gain.r_diag", k.gain.r_diag.len()),
        ] {
            if len != p {
                return Err(EntryError::Shape {
                    entry: name.into(),
                    message: format!("has {len} entries, {model} has {p} outputs"),
                });
            }
        }
        if k.inputs.len() != 2 {
            return Err(EntryError::Shape {
                entry: "kf.inputs".into(),
                message: format!("has {} entries, the models have 2 inputs", k.inputs.len()),
            });
        }
        let table = self.table();
        for c in entries::entries_of(model) {
            if let (Some((rows, cols)), Some(m)) =
                (c.shape.dims(model.sizes()), table.matrix(c.entry))
            {
                m.require_shape(c.entry, rows, cols)?;
            }
        }
        if k.gain.correction_steps == 0 {
            return Err(EntryError::Shape {
                entry: "kf.gain.correction_steps".into(),
                message: "must be at least 1".into(),
            });
        }
        let sections = [
            ("mass_correction", self.mass_correction.is_some()),
            ("rls", self.rls.is_some()),
        ];
        for (section, present) in sections {
            if present != model.estimates_mass() {
                let message = if present {
                    format!("no pipeline on model {model} estimates the mass, so nothing reads it: regenerate the calibration with `drivebench design`")
                } else {
                    format!("is missing: the mass-estimating pipeline on model {model} needs it")
                };
                return Err(EntryError::Shape {
                    entry: section.into(),
                    message,
                });
            }
        }
        cross_check::cross_check(self)
    }

    /// Per-entry quantisation error |represented − value|, largest first.
    pub fn quantisation_report(&self) -> Vec<QuantisationError> {
        let mut out = Vec::new();
        for (name, e) in self.entries() {
            match e {
                Entry::Scalar(s) => out.push(QuantisationError::of(
                    name,
                    s.format,
                    s.value,
                    s.represented(),
                )),
                Entry::Matrix(m) => {
                    for i in 0..m.rows {
                        for j in 0..m.cols {
                            out.push(QuantisationError::of(
                                format!("{name}[{i}][{j}]"),
                                m.format,
                                m.value[i][j],
                                m.format.to_f64(m.raw[i][j]),
                            ));
                        }
                    }
                }
            }
        }
        out.sort_by(|a, b| b.abs_error.total_cmp(&a.abs_error));
        out
    }
}

/// The quantisation error of one entry.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QuantisationError {
    pub entry: String,
    pub format: String,
    pub value: f64,
    pub represented: f64,
    pub abs_error: f64,
    /// abs_error / |value| (infinite when a non-zero value quantises to 0
    /// is impossible: it is abs_error/|value| = 1 then).
    pub rel_error: f64,
    /// abs_error in LSB (≤ 0.5).
    pub lsb: f64,
}

impl QuantisationError {
    fn of(entry: String, format: QFormat, value: f64, represented: f64) -> QuantisationError {
        let abs_error = (represented - value).abs();
        QuantisationError {
            entry,
            format: format.to_string(),
            value,
            represented,
            abs_error,
            rel_error: if value == 0.0 {
                0.0
            } else {
                abs_error / value.abs()
            },
            lsb: abs_error / format.resolution(),
        }
    }
}

use crate::util::atomic_file::write_atomic;

/// Names of the entries present in `a` but not `b`, or whose raw integers
/// differ: the comparison the shipped-calibration test makes.
pub fn differing_entries(a: &Calibration, b: &Calibration) -> Vec<String> {
    let eb: std::collections::BTreeMap<String, Entry> = b.entries().into_iter().collect();
    let mut out = BTreeSet::new();
    for (name, ea) in a.entries() {
        let same = match (ea, eb.get(&name)) {
            (Entry::Scalar(x), Some(Entry::Scalar(y))) => x.format == y.format && x.raw == y.raw,
            (Entry::Matrix(x), Some(Entry::Matrix(y))) => x.format == y.format && x.raw == y.raw,
            _ => false,
        };
        if !same {
            out.insert(name);
        }
    }
    out.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Any value in range quantises to within half an LSB, survives a
        /// trip through TOML bit for bit, and validates.
        #[test]
        fn quantisation_round_trips(x in -8192.0f64..8191.9999, q in 1u32..=30) {
            let f = QFormat::new(q).unwrap();
            let x = x.clamp(f.min_value(), f.max_value());
            let s = QScalar::new("x", x, f).unwrap();
            prop_assert!((s.represented() - x).abs() <= f.resolution() / 2.0);
            let back: QScalar = toml::from_str(&toml::to_string(&s).unwrap()).unwrap();
            prop_assert_eq!(&back, &s);
            back.validate("x").unwrap();
        }
    }

    #[test]
    fn scalar_round_trips_and_checks_raw() {
        let s = QScalar::new("x", 0.9959, KF_FORMAT).unwrap();
        assert_eq!(s.raw, KF_FORMAT.quantize(0.9959).unwrap());
        assert!((s.represented() - 0.9959).abs() <= KF_FORMAT.resolution() / 2.0);
        s.validate("x").unwrap();
        let mut bad = s.clone();
        bad.raw += 1;
        let err = bad.validate("kf.contact_rows[0][0]").unwrap_err();
        assert!(err.to_string().contains("kf.contact_rows[0][0]"), "{err}");
    }

    #[test]
    fn overflow_names_the_entry() {
        let err = QMatrix::new(
            "kf.contact_rows",
            &[vec![1.0, 2.0], vec![9000.0, 0.0]],
            KF_FORMAT,
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("kf.contact_rows[1][0]"), "{msg}");
        assert!(msg.contains("I14Q18"), "{msg}");
    }

    #[test]
    fn matrix_round_trip_through_toml() {
        let m = QMatrix::new("m", &[vec![-8.094, 1.315e-5], vec![0.1, 8191.9]], KF_FORMAT).unwrap();
        let text = toml::to_string(&m).unwrap();
        let back: QMatrix = toml::from_str(&text).unwrap();
        assert_eq!(back, m);
        back.validate("m").unwrap();
        let mut ragged = m.clone();
        ragged.raw[1].pop();
        assert!(ragged
            .validate("m")
            .unwrap_err()
            .to_string()
            .contains("row 1"));
    }
}
