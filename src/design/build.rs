//! The whole offline design for one estimator model: continuous models →
//! firmware units → discrete 1 ms and 5 ms models → steady-state gain →
//! mass Jacobians → quantised [`Calibration`].

use std::collections::BTreeMap;

use nalgebra::{Complex, DMatrix, DVector};
use serde::Serialize;

use super::butterworth::butterworth2;
use crate::design::calibration::{
    self as cal, Biquad, Calibration, EntryError, GainRate, ModelKind, QMatrix, QScalar,
    DEFAULT_FORMAT, FINE_FORMAT, RLS_FORMAT,
};
use crate::design::dare::{self, DareError, Detectability, KalmanDesign};
use crate::design::discretise::{self, Discrete, Method};
use crate::design::jacobian::{self, Jacobians, MassPoint, WorstError};
use crate::design::model::{self, DesignVehicle, DrivelineParams, Mode, RlsModel, StateSpace};
use crate::design::presets::{to_rows, NoiseMatrix};
use crate::design::units;
use crate::firmware::block::Constant;
use crate::firmware::entries;
use crate::firmware::{kf, mass_correction, rls, stiction, traction};
use crate::q::QFormat;
use crate::vehicle::G;

/// The prediction period (§6.2.3).
pub const TS_1MS: f64 = 0.001;
/// The measurement/correction period (§6.2.5).
pub const TS_5MS: f64 = 0.005;
/// Loads over which the Jacobian correction is checked (Figs. 6.25–6.28).
pub const ACCURACY_MAX_LOAD_KG: f64 = 750.0;
/// … in this many steps (50 kg).
pub const ACCURACY_STEPS: usize = 15;

/// What to design.
#[derive(Debug, Clone)]
pub struct DesignOptions {
    pub kind: ModelKind,
    pub method: Method,
    pub gain_rate: GainRate,
    pub detectability: Detectability,
    pub q: NoiseMatrix,
    pub r: NoiseMatrix,
    /// The load of the second Jacobian design (250 kg, §6.3.5).
    pub jacobian_load_kg: f64,
    /// Q format per entry name (`kf.gain.k`), overriding the defaults.
    pub format_overrides: BTreeMap<String, QFormat>,
    /// A truncated series further than [`TRUNCATION_TOLERANCE`] from the
    /// exact exponential: replaced by it (recorded in `meta.expm_fallback`)
    /// when true, an error when false.
    pub expm_fallback: bool,
}

/// The largest truncation error accepted of a Taylor discretisation:
/// max |A_d,taylor − A_d,exact| (and B_d alike) over max(1, max |exact|).
/// The 5th-order series of (6.7) converges only while ‖A Tₛ‖ is small; for
/// the backlash model of `data/vehicles/thesis.toml` at 5 ms it gives
/// A_d[4][4] = −9.157 where e^{A Tₛ} has 0.0087, an unstable matrix.
pub const TRUNCATION_TOLERANCE: f64 = 1e-3;

/// A discrete A_d with a spectral radius above this is refused: no
/// calibration carries an unstable model (the drivetrain is passive; a
/// marginal mode, the free position, has radius 1).
pub const MAX_SPECTRAL_RADIUS: f64 = 1.0 + 1e-9;

/// Why a design failed; messages name the model, mode, rate and matrix.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error("{kind} {mode}-mode gain on the {rate} model (Q from {q}, R from {r}): {source}")]
    Gain {
        kind: ModelKind,
        mode: Mode,
        rate: GainRate,
        q: String,
        r: String,
        #[source]
        source: DareError,
    },
    #[error("{kind} {mode}-mode {rate} discretisation: {method} is {error:.3e} from the exact matrix exponential (tolerance {TRUNCATION_TOLERANCE:e}); rerun without --no-expm-fallback to use the exponential")]
    Truncation {
        kind: ModelKind,
        mode: Mode,
        rate: &'static str,
        method: &'static str,
        error: f64,
    },
    #[error("{kind} {mode}-mode A_d at {rate} has spectral radius {radius:.6} > 1: an unstable model is not written")]
    Unstable {
        kind: ModelKind,
        mode: Mode,
        rate: &'static str,
        radius: f64,
    },
    #[error("{0}")]
    Noise(String),
    #[error("calibration: {0}")]
    Entry(#[from] EntryError),
}

/// One mode's model at both rates.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeModel {
    /// Continuous, firmware units.
    pub continuous: StateSpace,
    pub d1: Discrete,
    pub d5: Discrete,
    /// max |Δ| between `method` and the matrix exponential at 1 ms (A, B)
    /// and 5 ms.
    pub vs_expm_1ms: (f64, f64),
    pub vs_expm_5ms: (f64, f64),
    /// The rates (`1ms`, `5ms`) where the exponential replaced the series.
    pub expm_fallback: Vec<&'static str>,
}

/// Both modes of one model at one mass.
#[derive(Debug, Clone, PartialEq)]
pub struct Models {
    pub params: DrivelineParams,
    pub contact: ModeModel,
    pub backlash: ModeModel,
}

/// Builds the contact and backlash models of `kind` at `load_kg`, each
/// discretisation checked against the exact exponential
/// ([`TRUNCATION_TOLERANCE`]) and for stability ([`MAX_SPECTRAL_RADIUS`]).
pub fn models(
    v: &DesignVehicle,
    kind: ModelKind,
    load_kg: f64,
    method: Method,
    expm_fallback: bool,
) -> Result<Models, DesignError> {
    let params = v.params(load_kg);
    let one = |mode: Mode| -> Result<ModeModel, DesignError> {
        let si = model::continuous(kind, mode, &params);
        let fw = units::rescale(kind, &params, &si);
        let mut fallback = Vec::new();
        let mut rate =
            |ts: f64, name: &'static str| -> Result<(Discrete, (f64, f64)), DesignError> {
                let exact = discretise::expm(&fw.a, &fw.b, ts);
                let d = discretise::discretise(&fw.a, &fw.b, ts, method);
                let diff = discretise::max_difference(&d, &exact);
                let scale = exact.a.abs().max().max(exact.b.abs().max()).max(1.0);
                let error = diff.0.max(diff.1) / scale;
                let d = if error <= TRUNCATION_TOLERANCE {
                    d
                } else if expm_fallback {
                    fallback.push(name);
                    exact
                } else {
                    return Err(DesignError::Truncation {
                        kind,
                        mode,
                        rate: name,
                        method: method.name(),
                        error,
                    });
                };
                let radius = spectral_radius(&d.a);
                if radius > MAX_SPECTRAL_RADIUS {
                    return Err(DesignError::Unstable {
                        kind,
                        mode,
                        rate: name,
                        radius,
                    });
                }
                Ok((d, diff))
            };
        let (d1, vs_expm_1ms) = rate(TS_1MS, "1ms")?;
        let (d5, vs_expm_5ms) = rate(TS_5MS, "5ms")?;
        Ok(ModeModel {
            vs_expm_1ms,
            vs_expm_5ms,
            continuous: fw,
            d1,
            d5,
            expm_fallback: fallback,
        })
    };
    Ok(Models {
        params,
        contact: one(Mode::Contact)?,
        backlash: one(Mode::Backlash)?,
    })
}

/// The largest eigenvalue modulus of `a`.
fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    a.complex_eigenvalues()
        .iter()
        .map(|e| e.norm())
        .fold(0.0, f64::max)
}

impl Models {
    /// Where the exponential replaced the series: `contact 5ms`, ….
    pub fn expm_fallback(&self) -> Vec<String> {
        [("contact", &self.contact), ("backlash", &self.backlash)]
            .iter()
            .flat_map(|(mode, m)| m.expm_fallback.iter().map(move |r| format!("{mode} {r}")))
            .collect()
    }
}

/// The complete design.
#[derive(Debug, Clone)]
pub struct Design {
    pub vehicle: DesignVehicle,
    pub options: DesignOptions,
    pub models: Models,
    pub gain: KalmanDesign,
    pub jacobians: Jacobians,
    pub jacobian_accuracy: Vec<WorstError>,
    pub rls: RlsModel,
}

fn gain_at(m: &Models, opts: &DesignOptions) -> Result<KalmanDesign, DesignError> {
    let d = match opts.gain_rate {
        GainRate::Ms1 => &m.contact.d1,
        GainRate::Ms5 => &m.contact.d5,
    };
    dare::steady_state_gain(
        &d.a,
        &m.contact.continuous.c,
        &opts.q.matrix,
        &opts.r.matrix,
        opts.detectability,
    )
    .map_err(|source| DesignError::Gain {
        kind: opts.kind,
        mode: Mode::Contact,
        rate: opts.gain_rate,
        q: opts.q.source.clone(),
        r: opts.r.source.clone(),
        source,
    })
}

fn mass_point(m: &Models, k: &DMatrix<f64>) -> MassPoint {
    MassPoint {
        a_contact: m.contact.d1.a.clone(),
        a_backlash: m.backlash.d1.a.clone(),
        b: m.contact.d1.b.clone(),
        k: k.clone(),
    }
}

/// Runs the design.
pub fn design(vehicle: &DesignVehicle, options: &DesignOptions) -> Result<Design, DesignError> {
    let n = options.kind.states();
    let p = options.kind.outputs();
    if options.q.matrix.shape() != (n, n) {
        return Err(DesignError::Noise(format!(
            "Q from {} is {}x{}, {} has {n} states",
            options.q.source,
            options.q.matrix.nrows(),
            options.q.matrix.ncols(),
            options.kind
        )));
    }
    if options.r.matrix.shape() != (p, p) {
        return Err(DesignError::Noise(format!(
            "R from {} is {}x{}, {} has {p} measurements",
            options.r.source,
            options.r.matrix.nrows(),
            options.r.matrix.ncols(),
            options.kind
        )));
    }
    let fallback = options.expm_fallback;
    let models0 = models(vehicle, options.kind, 0.0, options.method, fallback)?;
    let gain = gain_at(&models0, options)?;
    let no_load = mass_point(&models0, &gain.k);
    let load = options.jacobian_load_kg;
    let models_l = models(vehicle, options.kind, load, options.method, fallback)?;
    let gain_l = gain_at(&models_l, options)?;
    let jacobians = jacobian::secant(
        &no_load,
        &mass_point(&models_l, &gain_l.k),
        models0.params.mv,
        load,
    );
    let loads: Vec<f64> = (0..=ACCURACY_STEPS)
        .map(|i| i as f64 * ACCURACY_MAX_LOAD_KG / ACCURACY_STEPS as f64)
        .collect();
    let jacobian_accuracy = jacobian::accuracy(&jacobians, &no_load, &loads, |l| {
        let m = models(vehicle, options.kind, l, options.method, fallback)?;
        let g = gain_at(&m, options)?;
        Ok::<_, DesignError>(mass_point(&m, &g.k))
    })?;
    Ok(Design {
        vehicle: vehicle.clone(),
        options: options.clone(),
        models: models0,
        gain,
        jacobians,
        jacobian_accuracy,
        rls: RlsModel::new(vehicle),
    })
}

/// The calibration entries of model `kind`, in file order: the quantised
/// constants the blocks of its pipelines declare
/// (`firmware::entries::entries_of`), each with the one format the firmware
/// holds it in (the loader refuses any other). The `mass_correction.*` and
/// `rls.*` entries are there only for a model a pipeline estimates the mass
/// on.
pub fn entries(kind: ModelKind) -> Vec<&'static Constant> {
    entries::entries_of(kind)
        .into_iter()
        .filter(|c| c.is_quantised())
        .collect()
}

/// Every quantised calibration entry of any model, in file order.
pub fn all_entries() -> Vec<&'static Constant> {
    entries::all_entries()
        .into_iter()
        .filter(|c| c.is_quantised())
        .collect()
}

/// The format of inverse masses, Q28 (`firmware::mass_correction::DQ`).
pub const INVERSE_MASS_FORMAT: QFormat = QFormat::new_const(28);

/// The format the firmware holds calibration entry `entry` in, if it is one.
pub fn firmware_format(entry: &str) -> Option<QFormat> {
    entries::declaration(entry)
        .filter(|c| c.is_quantised())
        .map(|c| c.format)
}

/// The firmware constants that are drivebench's choices, not design
/// outputs of the vehicle (documented where the firmware uses them).
pub mod firmware_choices {
    /// The saturation of the RLS speed step (`firmware::rls`), rpm per
    /// sample.
    pub const RLS_MAX_STEP_RPM: f64 = 2400.0;
    /// The Hall sensor's edge pitch, 15° (24 edges per motor revolution,
    /// `docs/recording-format.md`), in motor rpm·s: 1/24 rev × 60 s/min.
    pub const HALL_EDGE_PITCH_RPM_S: f64 = 60.0 / 24.0;
    /// Standstill for F_stic (6.18) and for the RLS reset, motor rpm.
    pub const STANDSTILL_RPM: f64 = 1.0;
    /// Θ below Θ_unloaded / THETA_RANGE re-initialises the RLS.
    pub const THETA_RANGE: f64 = 8.0;
    /// Θ above Θ_unloaded · THETA_ABOVE_UNLOADED re-initialises the RLS.
    pub const THETA_ABOVE_UNLOADED: f64 = 1.5;
    /// The RLS runs only at a Hall speed of at least this, motor rpm.
    pub const RLS_MIN_SPEED_RPM: f64 = 125.0;
    /// The RLS per-unit torque base, Nm (`firmware::rls`): above the thesis
    /// motor's 50 Nm peak, so per-unit torques stay within ±1.3 even at the
    /// I14Q18 firmware torque's limit (81.9 Nm).
    pub const RLS_TORQUE_BASE_NM: f64 = 64.0;
    /// The traction-loss detector's Hall rise beyond the accelerometer's
    /// over 20 ms that means a slip, rpm (`firmware::traction`): a wheel
    /// spinning on ice gains it in about 15 ms; the shaft oscillation after
    /// a 10 Nm reversal (about 150 rpm in 20 ms against the vehicle's) stays
    /// below it. Chosen on the corpus: 150 took those oscillations for
    /// slips, 350 found dry and wet slips 5–20 ms later, with 100–300 rpm
    /// more error.
    pub const SLIP_RISE_RPM: f64 = 250.0;
    /// The band around the accelerometer's vehicle speed that is traction
    /// regained, rpm.
    pub const GRIP_BAND_RPM: f64 = 60.0;
    /// The accelerometer bias' learning rate per 5 ms window (about 1.3 s).
    pub const BIAS_RATE: f64 = 1.0 / 256.0;
    /// The most one window teaches the accelerometer's bias, rpm (0.09
    /// m/s² over 5 ms).
    pub const BIAS_STEP_LIMIT_RPM: f64 = 0.25;
    /// The longest slip believed: 3 s of 5 ms windows.
    pub const MAX_SLIP_WINDOWS: u16 = 600;
}

/// How many periods make a second; an error unless that is a whole number.
fn per_second(period_s: f64, entry: &str) -> Result<u32, EntryError> {
    let n = (1.0 / period_s).round();
    if period_s > 0.0 && n <= f64::from(u32::MAX) && (n * period_s - 1.0).abs() < 1e-9 {
        Ok(n as u32)
    } else {
        Err(EntryError::Shape {
            entry: entry.to_string(),
            message: format!("{period_s} s is not a whole fraction of a second"),
        })
    }
}

/// `value` as the firmware holds it in `format`: what a constant derived
/// from it is computed from, so the derived constant is the one the
/// firmware's own initialisation would compute from the loaded entry.
fn held(entry: &str, value: f64, format: QFormat) -> Result<f64, EntryError> {
    Ok(QScalar::new(entry, value, format)?.represented())
}

/// Checks that A_d carries positions only through θm − dv, within `lsb`
/// LSB of quantisation: the precondition of the position-difference form.
fn check_position_invariance(a: &QMatrix, entry: &str, lsb: i64) -> Result<(), EntryError> {
    let one = 1i64 << a.format.q();
    for i in 0..a.rows {
        let own = if i == 0 || i == 2 { one } else { 0 };
        let off = a.raw[i][0] as i64 + a.raw[i][2] as i64 - own;
        if off.abs() > lsb {
            return Err(EntryError::Shape {
                entry: entry.to_string(),
                message: format!(
                    "row {i}: the θm and dv columns do not cancel (off by {off} LSB); the filter needs positions to enter only through θm − dv"
                ),
            });
        }
    }
    Ok(())
}

/// `[A B]` in the filter's row form (see `firmware::kf`), from the
/// quantised A (n × n) and B (n × 2): for wrapping positions, per row the
/// coefficients on [Δ, the other states, Tm, F_stic], Δ's being −A[0][2]
/// in row 0 (θm carries its own position) and A[i][0] in every other row;
/// otherwise on [x, Tm, F_stic]. Raw integers are copied (a negation is
/// exact), so the form holds exactly the quantised matrices' constants.
fn row_form(wrapping: bool, a: &QMatrix, b: &QMatrix) -> QMatrix {
    let mut raw = Vec::with_capacity(a.rows);
    let mut value = Vec::with_capacity(a.rows);
    for i in 0..a.rows {
        let (mut r, mut v) = (Vec::new(), Vec::new());
        if wrapping {
            let j = if i == 0 { 2 } else { 0 };
            let sign = if i == 0 { -1 } else { 1 };
            r.push(sign * a.raw[i][j]);
            v.push(f64::from(sign) * a.value[i][j]);
        }
        for j in 0..a.cols {
            if !(wrapping && (j == 0 || j == 2)) {
                r.push(a.raw[i][j]);
                v.push(a.value[i][j]);
            }
        }
        for j in 0..2 {
            r.push(b.raw[i][j]);
            v.push(b.value[i][j]);
        }
        raw.push(r);
        value.push(v);
    }
    QMatrix {
        format: a.format,
        rows: a.rows,
        cols: raw.first().map_or(0, Vec::len),
        raw,
        value,
    }
}

/// F_load is stored in 0.1 Nm at the motor, not in the 0.01 Nm of the
/// design (§6.2.3, 6.35): I14Q18 holds ±8192 units, ±82 Nm in 0.01 Nm, and
/// the estimated load force reaches several times the 50 Nm peak torque in a
/// wheel-slip launch or a locked-wheel stop (`docs/ranges.md`), where it
/// wrapped; in 0.1 Nm it holds ±819 Nm. The change is a similarity
/// x_stored = T x_design with T = diag(1, …, 1/10): A → T A T⁻¹, B → T B,
/// K → T K, C → C T⁻¹ and the Jacobians alike, so Q, R and the designed
/// (and the thesis') K are unchanged in design units and the filter's
/// outputs are the same numbers.
pub const F_LOAD_STORAGE_PER_DESIGN_UNIT: f64 = 0.1;

/// The storage transform T of [`F_LOAD_STORAGE_PER_DESIGN_UNIT`].
struct Storage {
    t: DVector<f64>,
}

impl Storage {
    fn new(kind: ModelKind) -> Storage {
        let names = model::state_names(kind);
        let t = names
            .iter()
            .map(|n| {
                if n.starts_with("f_load") {
                    F_LOAD_STORAGE_PER_DESIGN_UNIT
                } else {
                    1.0
                }
            })
            .collect::<Vec<_>>();
        Storage {
            t: DVector::from_vec(t),
        }
    }

    /// T M T⁻¹ (A_d, the A_d Jacobians).
    fn square(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        self.columns(&self.rows(m))
    }

    /// T M (B_d, K and their Jacobians).
    fn rows(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] * self.t[i])
    }

    /// M T⁻¹ (C).
    fn columns(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] / self.t[j])
    }
}

/// RLS constants that are drivebench's choices (the thesis gives no value).
pub mod rls_choices {
    /// Initial covariance P₀, per unit (the estimator runs per unit, see
    /// `firmware::rls`). Large, so the first samples after initialisation
    /// move Θ quickly (a mass is wanted within about a second of moving
    /// off, §6.3.4), and small enough that F P F (|F| ≤ 1.3) stays inside
    /// I9Q23.
    pub const P_INITIAL: f64 = 100.0;
    /// Enable threshold on |filtered torque|, Nm (10 % of peak).
    pub const ENABLE_MIN_TORQUE_NM: f64 = 5.0;
    /// Enable threshold on |filtered acceleration|, rad/s² (~190 rpm/s).
    pub const ENABLE_MIN_ACCEL_RAD_S2: f64 = 20.0;
    /// No mass is selected before P has fallen to this fraction of P₀: a
    /// Θ that is steady only because nothing excites it is not known.
    pub const SELECT_MAX_P_FRACTION: f64 = 0.01;
}

impl Design {
    /// Constant `c` of a firmware block, quantised in its declared format.
    fn scalar(&self, c: &Constant, value: f64) -> Result<QScalar, EntryError> {
        QScalar::new(c.entry, value, c.format)
    }

    fn matrix(&self, c: &Constant, m: &DMatrix<f64>) -> Result<QMatrix, EntryError> {
        QMatrix::new(c.entry, &to_rows(m), c.format)
    }

    /// A (n × n) and B (n × 2), quantised in the format of `c`, in the
    /// filter's row form.
    fn rows(
        &self,
        c: &Constant,
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
    ) -> Result<QMatrix, EntryError> {
        let a = self.matrix(c, a)?;
        let b = self.matrix(c, b)?;
        Ok(row_form(self.options.kind.wrapping_positions(), &a, &b))
    }

    /// Refuses a format override the firmware could not load: every entry
    /// is held in one format by the firmware ([`entries`]).
    fn check_overrides(&self) -> Result<(), EntryError> {
        for (entry, format) in &self.options.format_overrides {
            match firmware_format(entry) {
                Some(f) if f == *format => {}
                Some(f) => {
                    return Err(EntryError::Shape {
                        entry: entry.clone(),
                        message: format!("the firmware holds it in {f}, so a calibration with it in {format} could not be loaded"),
                    })
                }
                None => {
                    return Err(EntryError::Shape {
                        entry: entry.clone(),
                        message: "is not a calibration entry".into(),
                    })
                }
            }
        }
        Ok(())
    }

    /// The quantised calibration; `vehicle_file` is recorded as given.
    pub fn calibration(&self) -> Result<Calibration, EntryError> {
        self.check_overrides()?;
        let o = &self.options;
        let p = &self.models.params;
        let v = &self.vehicle.vehicle;
        let meta = cal::Meta {
            schema_version: cal::SCHEMA_VERSION,
            drivebench_version: env!("CARGO_PKG_VERSION").to_string(),
            vehicle_file: self.vehicle.file.display().to_string(),
            vehicle_name: v.name.clone(),
            model: o.kind,
            q_source: o.q.source.clone(),
            r_source: o.r.source.clone(),
            gain_rate: o.gain_rate,
            discretisation: o.method.name().to_string(),
            taylor_order: o.method.order(),
            estimator_period_s: TS_1MS,
            correction_period_s: TS_5MS,
            format_overrides: o
                .format_overrides
                .iter()
                .map(|(k, f)| (k.clone(), f.to_string()))
                .collect(),
            expm_fallback: self.models.expm_fallback(),
            note: None,
        };
        let units = cal::Units {
            rpm_per_rad_s: units::RPM_PER_RAD_S,
            motor_rpm_per_vehicle_mps: units::motor_rpm_per_vehicle_mps(p),
            motor_rpm_per_axle_rad_s: units::motor_rpm_per_axle_rad_s(p),
            fw_torque_per_wheel_n: units::fw_torque_per_wheel_n(p),
        };
        let backlash_switch = cal::BacklashSwitch {
            half_gap_rpm_s: self.scalar(
                &kf::HALF_GAP,
                self.vehicle.vehicle.backlash_rad_at_motor() / 2.0 * units::RPM_PER_RAD_S,
            )?,
            damping_over_stiffness_s: self.scalar(&kf::DAMPING_TIME, p.cg / p.kg)?,
        };
        let fw_per_n = units::fw_torque_per_wheel_n(p);
        let m_body = self.vehicle.body_mass_no_load_kg();
        let cr0 = v.rolling.cr0;
        let cr0_moving = cr0 * v.rolling.cr0_moving_scaler;
        let stiction = cal::Stiction {
            stationary_per_kg_fw: self.scalar(&stiction::STATIONARY_PER_KG, cr0 * G * fw_per_n)?,
            moving_per_kg_fw: self.scalar(&stiction::MOVING_PER_KG, cr0_moving * G * fw_per_n)?,
            standstill_rpm: self.scalar(&stiction::STANDSTILL, firmware_choices::STANDSTILL_RPM)?,
        };
        let t = Storage::new(o.kind);
        let steps = (TS_5MS / TS_1MS).round() as u32;
        let g = &self.gain;
        let (contact, backlash) = (&self.models.contact, &self.models.backlash);
        if o.kind.wrapping_positions() {
            for (name, m) in [("contact", contact), ("backlash", backlash)] {
                let a = self.matrix(&kf::CONTACT_ROWS, &t.square(&m.d1.a))?;
                check_position_invariance(&a, &format!("kf.{name}_rows (A_d at 1 ms)"), 2)?;
            }
        }
        let contact_b = t.rows(&contact.d1.b);
        let kf = cal::KalmanCalibration {
            states: model::state_names(o.kind),
            inputs: model::input_names(),
            outputs: model::output_names(o.kind),
            steps_per_second: per_second(TS_1MS, "meta.estimator_period_s")?,
            contact_rows: self.rows(&kf::CONTACT_ROWS, &t.square(&contact.d1.a), &contact_b)?,
            // B_d,co in both modes (§6.3.6)
            backlash_rows: self.rows(&kf::BACKLASH_ROWS, &t.square(&backlash.d1.a), &contact_b)?,
            gain: cal::Gain {
                rate: o.gain_rate,
                correction_steps: steps,
                k: self.matrix(&kf::GAIN, &t.rows(&g.k))?,
                share_per_step: self.scalar(&kf::SHARE_PER_STEP, 1.0 / f64::from(steps))?,
                q_diag: o.q.matrix.diagonal().iter().copied().collect(),
                r_diag: o.r.matrix.diagonal().iter().copied().collect(),
                error_dynamics_spectral_radius: g.spectral_radius,
                unobservable_marginal_modes: g.unobservable_marginal.clone(),
            },
            hall_period_s: self.scalar(&kf::HALL_PERIOD, TS_5MS)?,
            step_period_s: self.scalar(&kf::STEP_PERIOD, TS_1MS)?,
            edge_pitch_rpm_s: self
                .scalar(&kf::EDGE_PITCH, firmware_choices::HALL_EDGE_PITCH_RPM_S)?,
            vehicle_mass_no_load_kg: self.scalar(&kf::UNLOADED_MASS, m_body)?,
        };
        let traction = cal::Traction {
            accel_step_rpm: self.scalar(
                &traction::ACCEL_STEP,
                units::motor_rpm_per_vehicle_mps(p) * TS_5MS,
            )?,
            slip_rise_rpm: self.scalar(&traction::SLIP_RISE, firmware_choices::SLIP_RISE_RPM)?,
            grip_band_rpm: self.scalar(&traction::GRIP_BAND, firmware_choices::GRIP_BAND_RPM)?,
            bias_rate: self.scalar(&traction::BIAS_RATE, firmware_choices::BIAS_RATE)?,
            bias_step_limit_rpm: self.scalar(
                &traction::BIAS_STEP_LIMIT,
                firmware_choices::BIAS_STEP_LIMIT_RPM,
            )?,
            max_slip_windows: firmware_choices::MAX_SLIP_WINDOWS,
        };
        let (mass_correction, rls) = if o.kind.estimates_mass() {
            (
                Some(self.mass_correction(m_body)?),
                Some(self.rls_calibration()?),
            )
        } else {
            (None, None)
        };
        let c = Calibration {
            meta,
            units,
            backlash_switch,
            stiction,
            kf,
            traction,
            mass_correction,
            rls,
        };
        c.validate()?;
        Ok(c)
    }

    /// The Jacobian mass correction (§6.3.5) in the filter's row form.
    fn mass_correction(&self, m_body: f64) -> Result<cal::MassCorrection, EntryError> {
        let p = &self.models.params;
        let t = Storage::new(self.options.kind);
        let j = &self.jacobians;
        let j_b = t.rows(&j.b);
        let m_v = held(
            "mass_correction.model_mass_no_load_kg",
            p.mv,
            DEFAULT_FORMAT,
        )?;
        Ok(cal::MassCorrection {
            model_mass_no_load_kg: p.mv,
            jacobian_load_kg: j.load,
            contact_rows: self.rows(
                &mass_correction::CONTACT_ROWS,
                &t.square(&j.a_contact),
                &j_b,
            )?,
            backlash_rows: self.rows(
                &mass_correction::BACKLASH_ROWS,
                &t.square(&j.a_backlash),
                &j_b,
            )?,
            j_k: self.matrix(&mass_correction::GAIN, &t.rows(&j.k))?,
            q28_numerator: self.scalar(&mass_correction::Q28_NUMERATOR, 4096.0)?,
            rotating_equivalent_kg: self
                .scalar(&mass_correction::ROTATING_EQUIVALENT, p.mv - m_body)?,
            inverse_model_mass_no_load: self
                .scalar(&mass_correction::INVERSE_UNLOADED, 1.0 / m_v)?,
            worst_relative_error: self
                .jacobian_accuracy
                .iter()
                .map(|w| (w.matrix.clone(), w.rel_error))
                .collect(),
        })
    }

    /// The RLS constants (§6.3), per unit: derived from the SI quantities
    /// as their I9Q23/I16Q16/I2Q30 entries held them, exactly as a firmware
    /// initialisation from those entries would (`firmware::rls`).
    fn rls_calibration(&self) -> Result<cal::Rls, EntryError> {
        use firmware_choices as fc;
        let r = &self.rls;
        let (b0, b1, b2, a1, a2) = butterworth2(10.0, TS_5MS);
        let samples = per_second(TS_5MS, "rls.period_s")?;
        let theta = held("rls.si.theta_unloaded", 1.0 / r.j_total_no_load, RLS_FORMAT)?;
        let j_unloaded = 1.0 / theta;
        let j_axle = held("rls.si.j_axle_kgm2", r.j_axle, RLS_FORMAT)?;
        let mass_per_inertia = held(
            "rls.si.mass_per_inertia",
            r.mass_per_inertia,
            DEFAULT_FORMAT,
        )?;
        let nm_per_fw = held(
            rls::PU_PER_FW_TORQUE.entry,
            1.0 / units::FW_TORQUE_PER_NM,
            FINE_FORMAT,
        )?;
        let rad_s_per_rpm = held(
            rls::RAD_S_PER_RPM.entry,
            1.0 / units::RPM_PER_RAD_S,
            rls::RAD_S_PER_RPM.format,
        )?;
        let b_total = held("rls.si.b_total_nm_per_rad_s", r.b_total, RLS_FORMAT)?;
        let stiction = held(
            "rls.si.stiction_torque_per_kg",
            r.stiction_torque_per_kg,
            RLS_FORMAT,
        )?;
        let min_torque = held(
            "rls.si.enable_min_torque_nm",
            rls_choices::ENABLE_MIN_TORQUE_NM,
            RLS_FORMAT,
        )?;
        let min_accel = held(
            "rls.si.enable_min_accel_rad_s2",
            rls_choices::ENABLE_MIN_ACCEL_RAD_S2,
            RLS_FORMAT,
        )?;
        if !(j_unloaded > j_axle && j_axle >= 0.0) {
            return Err(EntryError::Shape {
                entry: "rls.si.theta_unloaded".into(),
                message: format!(
                    "J_unloaded {j_unloaded} kg m² must exceed rls.si.j_axle_kgm2 ({j_axle})"
                ),
            });
        }
        // the per-unit bases: torque T_b, acceleration α_b = T_b / J_unloaded
        let torque_base = fc::RLS_TORQUE_BASE_NM;
        let accel_base = torque_base / j_unloaded;
        Ok(cal::Rls {
            period_s: TS_5MS,
            select_samples: 20,
            reset_stationary_s: 2.0,
            reset_stationary_iterations: (2.0 / TS_5MS).round() as u32,
            forgetting: self.scalar(&rls::FORGETTING, 0.98)?,
            inv_forgetting: self.scalar(&rls::INV_FORGETTING, 1.0 / 0.98)?,
            p_initial: self.scalar(&rls::P_INITIAL, rls_choices::P_INITIAL)?,
            pu_per_fw_torque: self.scalar(&rls::PU_PER_FW_TORQUE, nm_per_fw / torque_base)?,
            rad_s_per_rpm: self.scalar(&rls::RAD_S_PER_RPM, 1.0 / units::RPM_PER_RAD_S)?,
            max_step_rpm: self.scalar(&rls::MAX_STEP, fc::RLS_MAX_STEP_RPM)?,
            pu_accel_per_step: self
                .scalar(&rls::PU_ACCEL_PER_STEP, f64::from(samples) / accel_base)?,
            pu_friction_per_rpm: self.scalar(
                &rls::PU_FRICTION_PER_RPM,
                b_total * rad_s_per_rpm / torque_base,
            )?,
            pu_stiction_per_kg: self.scalar(&rls::PU_STICTION_PER_KG, stiction / torque_base)?,
            min_speed_rpm: self.scalar(&rls::MIN_SPEED, fc::RLS_MIN_SPEED_RPM)?,
            torque_threshold: self.scalar(&rls::TORQUE_THRESHOLD, min_torque / torque_base)?,
            accel_threshold: self.scalar(&rls::ACCEL_THRESHOLD, min_accel / accel_base)?,
            theta_min: self.scalar(&rls::THETA_MIN, 1.0 / fc::THETA_RANGE)?,
            theta_max: self.scalar(&rls::THETA_MAX, fc::THETA_ABOVE_UNLOADED)?,
            unloaded_equivalent_kg: self
                .scalar(&rls::UNLOADED_EQUIVALENT, j_unloaded * mass_per_inertia)?,
            axle_equivalent_kg: self.scalar(&rls::AXLE_EQUIVALENT, j_axle * mass_per_inertia)?,
            unloaded_mass_kg: self.scalar(&rls::UNLOADED_MASS, r.mass_no_load)?,
            select_delta_kg: self.scalar(&rls::SELECT_DELTA, 10.0)?,
            select_max_p: self.scalar(
                &rls::SELECT_MAX_P,
                rls_choices::P_INITIAL * rls_choices::SELECT_MAX_P_FRACTION,
            )?,
            stationary_rpm: self.scalar(&rls::STATIONARY, fc::STANDSTILL_RPM)?,
            prefilter: Biquad {
                cutoff_hz: 10.0,
                sample_period_s: TS_5MS,
                b0: self.scalar(&rls::PREFILTER[0], b0)?,
                b1: self.scalar(&rls::PREFILTER[1], b1)?,
                b2: self.scalar(&rls::PREFILTER[2], b2)?,
                neg_a1: self.scalar(&rls::PREFILTER[3], -a1)?,
                neg_a2: self.scalar(&rls::PREFILTER[4], -a2)?,
            },
            si: cal::RlsSi {
                theta_unloaded: 1.0 / r.j_total_no_load,
                j_axle_kgm2: r.j_axle,
                mass_per_inertia: r.mass_per_inertia,
                b_total_nm_per_rad_s: r.b_total,
                stiction_torque_per_kg: r.stiction_torque_per_kg,
                enable_min_torque_nm: rls_choices::ENABLE_MIN_TORQUE_NM,
                enable_min_accel_rad_s2: rls_choices::ENABLE_MIN_ACCEL_RAD_S2,
                torque_base_nm: torque_base,
            },
        })
    }

    /// The design in machine-readable form (`--json`), f64, firmware units.
    pub fn to_json(&self) -> serde_json::Value {
        #[derive(Serialize)]
        struct Mode<'a> {
            a_d_1ms: Vec<Vec<f64>>,
            b_d_1ms: Vec<Vec<f64>>,
            a_d_5ms: Vec<Vec<f64>>,
            b_d_5ms: Vec<Vec<f64>>,
            c: Vec<Vec<f64>>,
            a_continuous: Vec<Vec<f64>>,
            b_continuous: Vec<Vec<f64>>,
            taylor_vs_expm_max_diff: [f64; 4],
            #[serde(skip_serializing_if = "Option::is_none")]
            k: Option<&'a Vec<Vec<f64>>>,
        }
        let k = to_rows(&self.gain.k);
        let mode = |m: &ModeModel, k: Option<&'_ Vec<Vec<f64>>>| {
            serde_json::to_value(Mode {
                a_d_1ms: to_rows(&m.d1.a),
                b_d_1ms: to_rows(&m.d1.b),
                a_d_5ms: to_rows(&m.d5.a),
                b_d_5ms: to_rows(&m.d5.b),
                c: to_rows(&m.continuous.c),
                a_continuous: to_rows(&m.continuous.a),
                b_continuous: to_rows(&m.continuous.b),
                taylor_vs_expm_max_diff: [
                    m.vs_expm_1ms.0,
                    m.vs_expm_1ms.1,
                    m.vs_expm_5ms.0,
                    m.vs_expm_5ms.1,
                ],
                k,
            })
            .unwrap_or(serde_json::Value::Null)
        };
        let zero_k = to_rows(&(&self.gain.k * 0.0));
        let eig =
            |v: &[Complex<f64>]| -> Vec<[f64; 2]> { v.iter().map(|c| [c.re, c.im]).collect() };
        serde_json::json!({
            "model": self.options.kind.name(),
            "vehicle_file": self.vehicle.file.display().to_string(),
            "units": "speeds motor rpm, positions motor rpm·s, torques/forces 0.01 Nm at the motor",
            "gain_rate": self.options.gain_rate.name(),
            "discretisation": { "method": self.options.method.name(), "order": self.options.method.order() },
            "q": to_rows(&self.options.q.matrix),
            "r": to_rows(&self.options.r.matrix),
            "q_source": self.options.q.source,
            "r_source": self.options.r.source,
            "modes": {
                "contact": mode(&self.models.contact, Some(&k)),
                "backlash": mode(&self.models.backlash, Some(&zero_k)),
            },
            "gain": {
                "k": k,
                "dare_residual": self.gain.residual,
                "iterations": self.gain.iterations,
                "error_dynamics": "(I - K C) A",
                "error_eigenvalues": eig(&self.gain.error_eigenvalues),
                "spectral_radius": self.gain.spectral_radius,
                "unobservable_marginal_modes": self.gain.unobservable_marginal,
            },
            "jacobians": {
                "wrt": "1/m_v",
                "model_mass_no_load_kg": self.jacobians.mass_no_load,
                "load_kg": self.jacobians.load,
                "j_a_d_contact": to_rows(&self.jacobians.a_contact),
                "j_a_d_backlash": to_rows(&self.jacobians.a_backlash),
                "j_b_d": to_rows(&self.jacobians.b),
                "j_k": to_rows(&self.jacobians.k),
                "accuracy_0_to_750kg": self.jacobian_accuracy,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// |H(e^{jωT})| of the pre-filter: 1 at DC, 1/√2 at the 10 Hz cut-off,
    /// falling 40 dB/decade above.
    #[test]
    fn butterworth_prefilter_response() {
        let ts = TS_5MS;
        let (b0, b1, b2, a1, a2) = butterworth2(10.0, ts);
        let gain = |f: f64| {
            let w = 2.0 * PI * f * ts;
            let z1 = Complex::new(w.cos(), -w.sin());
            let z2 = z1 * z1;
            ((z1 * b1 + z2 * b2 + b0) / (z1 * a1 + z2 * a2 + 1.0)).norm()
        };
        assert!((gain(0.0) - 1.0).abs() < 1e-12);
        assert!((gain(10.0) - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert!(gain(40.0) < 0.1);
    }

    #[test]
    fn firmware_formats_follow_the_thesis() {
        let f = |e: &str| firmware_format(e).unwrap().to_string();
        assert_eq!(f("kf.contact_rows"), "I14Q18");
        assert_eq!(f("kf.gain.k"), "I14Q18");
        assert_eq!(f("rls.forgetting"), "I9Q23");
        assert_eq!(f("rls.prefilter.neg_a1"), "I9Q23");
        assert_eq!(f("rls.unloaded_mass_kg"), "I16Q16");
        assert_eq!(firmware_format("kf.c"), None);
    }
}
