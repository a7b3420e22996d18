//! Builds the firmware's constants from a calibration (host side): the one
//! place where calibration entries become the numbers the estimators hold.
//!
//! For the fixed-point pipelines ([`Cpu`], [`Plain`]) a constant is the raw
//! integer of its calibration entry, which must be declared in the format the
//! firmware holds it in (an entry in another format is an error naming it,
//! never a silent re-quantisation). The f64 twin ([`Float`]) takes the real
//! values.
//! A few firmware constants that are not design outputs (the 1 rpm standstill
//! threshold, the plausible Θ range) are set here, documented at their
//! definition.

use crate::cpu::{Arith, Cpu, Plain};
use crate::design::calibration::{Calibration, ModelKind, QMatrix, QScalar};
use crate::firmware::biquad::BiquadCoefficients;
use crate::firmware::kf::{KfConstants, Layout, Rows, SwitchedKf, KF4, KF5, KF6, Q};
use crate::firmware::mass_correction::{Jacobians, MassCorrection, DQ};
use crate::firmware::pipeline::{Pipeline, PipelineKind};
use crate::firmware::rls::{Rls, RlsConstants};
use crate::firmware::stiction::StictionConstants;
use crate::firmware::traction::{Traction, TractionConstants};
use crate::q::QFormat;
use crate::twin::Float;

/// The saturation of the RLS speed step (`firmware::rls`), rpm per sample.
pub const RLS_MAX_STEP_RPM: f64 = 2400.0;

/// The Hall sensor's edge pitch, 15° (24 edges per motor revolution,
/// `docs/recording-format.md`), in motor rpm·s: 1/24 rev × 60 s/min.
/// Over a window without an edge the motor turned less than this.
pub const HALL_EDGE_PITCH_RPM_S: f64 = 60.0 / 24.0;

/// A vehicle speed below this counts as standstill for F_stic (6.18), and a
/// Hall speed below it as stationary for the RLS reset, motor rpm. The Hall
/// speed is exactly 0 when no edge arrives in a 5 ms window, so 1 rpm is
/// "no motion the sensor can see".
pub const STANDSTILL_RPM: f64 = 1.0;
/// Θ outside [Θ_unloaded / THETA_RANGE, Θ_unloaded · THETA_ABOVE_UNLOADED]
/// is taken as corrupted by a wrap, a saturation or a sensor glitch, and the
/// RLS re-initialises. Below: a total inertia 8 times the unloaded one.
pub const THETA_RANGE: f64 = 8.0;
/// Above: a load cannot be negative, so a Θ half as large again as the
/// unloaded one (the thesis vehicle estimated at under 300 kg) is not a mass.
pub const THETA_ABOVE_UNLOADED: f64 = 1.5;
/// The RLS is enabled only when the Hall speed is at least this, motor rpm:
/// below it (0.5 Hall edges per 5 ms sample at 24 edges/rev) the speed
/// from edge timing is mostly stale windows, and while the backlash is being
/// taken up at moving off the motor speed says nothing about the vehicle's
/// inertia.
pub const RLS_MIN_SPEED_RPM: f64 = 125.0;
/// The RLS per-unit torque base, Nm (`firmware::rls`): above the thesis
/// motor's 50 Nm peak, so per-unit torques stay within ±1.3 even at the
/// I14Q18 firmware torque's limit (81.9 Nm).
pub const RLS_TORQUE_BASE_NM: f64 = 64.0;
/// Jacobian rows applied per 1 ms step (15 = the whole correction at once).
pub const DEFAULT_CORRECTION_ROWS_PER_STEP: u8 = 15;

/// A calibration the firmware cannot use.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LoadError {
    #[error("calibration entry `{entry}`: {message}")]
    Entry { entry: String, message: String },
    #[error("the calibration is for model {found}, pipeline `{pipeline}` needs {needed}")]
    Model {
        pipeline: &'static str,
        needed: &'static str,
        found: &'static str,
    },
}

fn entry_error(entry: &str, message: impl Into<String>) -> LoadError {
    LoadError::Entry {
        entry: entry.to_string(),
        message: message.into(),
    }
}

/// How an arithmetic takes its constants from a calibration.
pub trait FromCalibration: Arith + Sized {
    /// A constant in the firmware's format `Q`.
    fn constant<const Q: u32>(
        raw: i32,
        format: QFormat,
        value: f64,
        entry: &str,
    ) -> Result<Self::Num<Q>, LoadError>;
    /// 1/m in Q28 exactly as the firmware computes it, `_IQ16div(4096, m)`.
    fn inverse_q28(mass_kg: Self::Num<16>) -> Self::Num<DQ>;
    /// `-a`, exactly.
    fn negated<const Q: u32>(a: Self::Num<Q>) -> Self::Num<Q>;

    /// A scalar entry; its declared format must be the firmware's.
    fn scalar<const Q: u32>(s: &QScalar, entry: &str) -> Result<Self::Num<Q>, LoadError> {
        require_format::<Q>(s.format, entry)?;
        Self::constant::<Q>(s.raw, s.format, s.value, entry)
    }

    /// A firmware constant that is not a calibration entry.
    fn fixed<const Q: u32>(value: f64, entry: &str) -> Result<Self::Num<Q>, LoadError> {
        let format = QFormat::new(Q).map_err(|e| entry_error(entry, e.to_string()))?;
        let raw = format
            .quantize(value)
            .map_err(|e| entry_error(entry, e.to_string()))?;
        Self::constant::<Q>(raw, format, value, entry)
    }

    /// Entry (i, j) of a matrix.
    fn element<const Q: u32>(
        m: &QMatrix,
        i: usize,
        j: usize,
        entry: &str,
    ) -> Result<Self::Num<Q>, LoadError> {
        let raw = *m
            .raw
            .get(i)
            .and_then(|r| r.get(j))
            .ok_or_else(|| entry_error(entry, format!("has no entry [{i}][{j}]")))?;
        require_format::<Q>(m.format, entry)?;
        Self::constant::<Q>(raw, m.format, m.value[i][j], &format!("{entry}[{i}][{j}]"))
    }
}

/// The firmware holds every constant in one format; a calibration that
/// declares another is refused rather than silently re-quantised.
fn require_format<const Q: u32>(format: QFormat, entry: &str) -> Result<(), LoadError> {
    if format.q() == Q {
        return Ok(());
    }
    let wanted = QFormat::new(Q).map_err(|e| entry_error(entry, e.to_string()))?;
    Err(entry_error(
        entry,
        format!("is {format} in the calibration, but the firmware holds it in {wanted}: regenerate the calibration with `drivebench design` without a --format override for it"),
    ))
}

fn iq_constant<const Q: u32>(
    raw: i32,
    format: QFormat,
    value: f64,
    entry: &str,
) -> Result<i32, LoadError> {
    if format.q() == Q {
        return Ok(raw);
    }
    let target = QFormat::new(Q).map_err(|e| entry_error(entry, e.to_string()))?;
    target
        .quantize(value)
        .map_err(|e| entry_error(entry, format!("the firmware holds it in {target}: {e}")))
}

macro_rules! iq_from_calibration {
    ($t:ty) => {
        impl FromCalibration for $t {
            fn constant<const Q: u32>(
                raw: i32,
                format: QFormat,
                value: f64,
                entry: &str,
            ) -> Result<crate::q::Iq<Q>, LoadError> {
                iq_constant::<Q>(raw, format, value, entry).map(crate::q::Iq::from_raw)
            }
            fn inverse_q28(mass_kg: crate::q::Iq<16>) -> crate::q::Iq<DQ> {
                let numerator = crate::q::Iq::<16>::from_raw(4096 << 16);
                crate::q::Iq::from_raw(numerator.div(mass_kg).ignore_event().raw())
            }
            fn negated<const Q: u32>(a: crate::q::Iq<Q>) -> crate::q::Iq<Q> {
                a.neg().ignore_event()
            }
        }
    };
}
iq_from_calibration!(Cpu);
iq_from_calibration!(Plain);

impl FromCalibration for Float {
    fn constant<const Q: u32>(
        _raw: i32,
        _format: QFormat,
        value: f64,
        _entry: &str,
    ) -> Result<f64, LoadError> {
        Ok(value)
    }
    fn inverse_q28(mass_kg: f64) -> f64 {
        1.0 / mass_kg
    }
    fn negated<const Q: u32>(a: f64) -> f64 {
        -a
    }
}

/// Checks that A_d carries positions only through θm − dv, within `lsb`
/// LSB of quantisation: the precondition of the position-difference form.
pub fn check_position_invariance(a: &QMatrix, entry: &str, lsb: i64) -> Result<(), LoadError> {
    let one = 1i64 << a.format.q();
    for i in 0..a.rows {
        let own = if i == 0 || i == 2 { one } else { 0 };
        let off = a.raw[i][0] as i64 + a.raw[i][2] as i64 - own;
        if off.abs() > lsb {
            return Err(entry_error(
                entry,
                format!(
                    "row {i}: the θm and dv columns do not cancel (off by {off} LSB); the filter needs positions to enter only through θm − dv"
                ),
            ));
        }
    }
    Ok(())
}

/// How many periods make a second; an error unless that is a whole number.
fn per_second(period_s: f64, entry: &str) -> Result<i32, LoadError> {
    let n = (1.0 / period_s).round();
    if period_s > 0.0 && n <= i32::MAX as f64 && (n * period_s - 1.0).abs() < 1e-9 {
        Ok(n as i32)
    } else {
        Err(entry_error(
            entry,
            format!("{period_s} s is not a whole fraction of a second"),
        ))
    }
}

fn require_shape(m: &QMatrix, name: &str, rows: usize, cols: usize) -> Result<(), LoadError> {
    if m.rows != rows
        || m.cols != cols
        || m.raw.len() != rows
        || m.raw.iter().any(|r| r.len() != cols)
    {
        return Err(entry_error(
            name,
            format!("is {}x{}, the filter needs {rows}x{cols}", m.rows, m.cols),
        ));
    }
    Ok(())
}

/// `[A_d B_d]` in the filter's row form (see `firmware::kf`): for wrapping
/// positions, per row the coefficients on [Δ, the other states, Tm, F_stic];
/// otherwise on [x, Tm, F_stic].
fn rows<A: FromCalibration, const N: usize, const T: usize>(
    layout: &Layout,
    a: &QMatrix,
    b: &QMatrix,
    a_name: &str,
    b_name: &str,
) -> Result<Rows<A, N, T>, LoadError> {
    require_shape(a, a_name, N, N)?;
    require_shape(b, b_name, N, 2)?;
    let mut form = [[A::zero::<Q>(); T]; N];
    for (i, row) in form.iter_mut().enumerate() {
        let mut t = 0;
        if layout.wrapping_positions {
            // row 0 (θm) carries its own position: its Δ coefficient is
            // −A[0][2]; every other row's is A[i][0]
            row[0] = if i == 0 {
                A::negated(A::element::<Q>(a, 0, 2, a_name)?)
            } else {
                A::element::<Q>(a, i, 0, a_name)?
            };
            t = 1;
        }
        for j in 0..N {
            if !(layout.wrapping_positions && (j == 0 || j == 2)) {
                row[t] = A::element::<Q>(a, i, j, a_name)?;
                t += 1;
            }
        }
        row[t] = A::element::<Q>(b, i, 0, b_name)?;
        row[t + 1] = A::element::<Q>(b, i, 1, b_name)?;
    }
    Ok(form)
}

fn gain<A: FromCalibration, const N: usize, const M: usize>(
    k: &QMatrix,
    name: &str,
) -> Result<[[A::Num<Q>; M]; N], LoadError> {
    require_shape(k, name, N, M)?;
    let mut g = [[A::zero::<Q>(); M]; N];
    for (i, row) in g.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = A::element::<Q>(k, i, j, name)?;
        }
    }
    Ok(g)
}

/// The calibration model and filter layout a pipeline needs.
pub fn model_of(kind: PipelineKind) -> (ModelKind, Layout) {
    match kind {
        PipelineKind::Kf5 | PipelineKind::Kf5Rls => (ModelKind::Kf5, KF5),
        PipelineKind::Kf6 => (ModelKind::Kf6, KF6),
        PipelineKind::Kf4 => (ModelKind::Kf4, KF4),
    }
}

fn require_model(cal: &Calibration, pipeline: PipelineKind) -> Result<Layout, LoadError> {
    let (needed, layout) = model_of(pipeline);
    if cal.meta.model != needed {
        return Err(LoadError::Model {
            pipeline: pipeline.name(),
            needed: needed.name(),
            found: cal.meta.model.name(),
        });
    }
    Ok(layout)
}

/// A filter's constants from a calibration.
pub fn kf_constants<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    cal: &Calibration,
    layout: Layout,
) -> Result<KfConstants<A, N, T, M>, LoadError> {
    let kf = &cal.kf;
    if layout.wrapping_positions {
        check_position_invariance(&kf.contact.a_d_1ms, "kf.contact.a_d_1ms", 2)?;
        check_position_invariance(&kf.backlash.a_d_1ms, "kf.backlash.a_d_1ms", 2)?;
    }
    let period = cal.meta.estimator_period_s;
    let steps = per_second(period, "meta.estimator_period_s")?;
    Ok(KfConstants {
        layout,
        contact: rows::<A, N, T>(
            &layout,
            &kf.contact.a_d_1ms,
            &kf.contact.b_d_1ms,
            "kf.contact.a_d_1ms",
            "kf.contact.b_d_1ms",
        )?,
        // B_d,co in both modes (§6.3.6)
        backlash: rows::<A, N, T>(
            &layout,
            &kf.backlash.a_d_1ms,
            &kf.contact.b_d_1ms,
            "kf.backlash.a_d_1ms",
            "kf.contact.b_d_1ms",
        )?,
        gain: gain::<A, N, M>(&kf.gain.k, "kf.gain.k")?,
        half_backlash: A::scalar(
            &cal.backlash_switch.half_gap_rpm_s,
            "backlash_switch.half_gap_rpm_s",
        )?,
        damping_time: A::scalar(
            &cal.backlash_switch.damping_over_stiffness_s,
            "backlash_switch.damping_over_stiffness_s",
        )?,
        hall_period: A::fixed(cal.meta.correction_period_s, "meta.correction_period_s")?,
        step_period: A::fixed(period, "meta.estimator_period_s")?,
        one_fifth: A::fixed(
            1.0 / kf.gain.correction_steps.max(1) as f64,
            "kf.gain.correction_steps",
        )?,
        steps_per_second: steps,
        edge_pitch: A::fixed(HALL_EDGE_PITCH_RPM_S, "loader::HALL_EDGE_PITCH_RPM_S")?,
        stiction: StictionConstants {
            stationary_per_kg: A::scalar(
                &cal.stiction.stationary_per_kg_fw,
                "stiction.stationary_per_kg_fw",
            )?,
            moving_per_kg: A::scalar(&cal.stiction.moving_per_kg_fw, "stiction.moving_per_kg_fw")?,
            standstill_rpm: A::fixed(STANDSTILL_RPM, "loader::STANDSTILL_RPM")?,
        },
        unloaded_mass_kg: A::scalar(
            &cal.mass_correction.vehicle_mass_no_load_kg,
            "mass_correction.vehicle_mass_no_load_kg",
        )?,
    })
}

/// An SI entry as the firmware loads it (its raw value in its declared
/// format, which must be the firmware's `Q`), for constants derived from it.
fn loaded<const Q: u32>(s: &QScalar, entry: &str) -> Result<f64, LoadError> {
    require_format::<Q>(s.format, entry)?;
    Ok(s.format.to_f64(s.raw))
}

/// The RLS constants of a calibration. The calibration holds the thesis'
/// quantities in SI units; the estimator runs per unit (see
/// `firmware::rls`), and its per-unit constants are derived here from the
/// loaded SI entries, the way firmware initialisation would.
pub fn rls_constants<A: FromCalibration>(cal: &Calibration) -> Result<RlsConstants<A>, LoadError> {
    use crate::firmware::rls::{FQ, MQ, RQ};
    let r = &cal.rls;
    let f = &r.prefilter;
    let samples = per_second(r.period_s, "rls.period_s")?;
    let j_unloaded = 1.0 / loaded::<RQ>(&r.theta_unloaded, "rls.theta_unloaded")?;
    let j_axle = loaded::<RQ>(&r.j_axle_kgm2, "rls.j_axle_kgm2")?;
    let mass_per_inertia = loaded::<MQ>(&r.mass_per_inertia, "rls.mass_per_inertia")?;
    let nm_per_fw = loaded::<FQ>(&cal.units.nm_per_fw_torque, "units.nm_per_fw_torque")?;
    let rad_s_per_rpm = loaded::<FQ>(&cal.units.rad_s_per_rpm, "units.rad_s_per_rpm")?;
    let b_total = loaded::<RQ>(&r.b_total_nm_per_rad_s, "rls.b_total_nm_per_rad_s")?;
    let stiction = loaded::<RQ>(&r.stiction_torque_per_kg, "rls.stiction_torque_per_kg")?;
    let min_torque = loaded::<RQ>(&r.enable_min_torque_nm, "rls.enable_min_torque_nm")?;
    let min_accel = loaded::<RQ>(&r.enable_min_accel_rad_s2, "rls.enable_min_accel_rad_s2")?;
    if !(j_unloaded > j_axle && j_axle >= 0.0) {
        return Err(entry_error(
            "rls.theta_unloaded",
            format!("J_unloaded {j_unloaded} kg m² must exceed rls.j_axle_kgm2 ({j_axle})"),
        ));
    }
    // the per-unit bases: torque T_b, acceleration α_b = T_b / J_unloaded
    let torque_base = RLS_TORQUE_BASE_NM;
    let accel_base = torque_base / j_unloaded;
    Ok(RlsConstants {
        forgetting: A::scalar(&r.forgetting, "rls.forgetting")?,
        inv_forgetting: A::scalar(&r.inv_forgetting, "rls.inv_forgetting")?,
        p_initial: A::scalar(&r.p_initial, "rls.p_initial")?,
        prefilter: BiquadCoefficients {
            taps: [
                A::scalar(&f.b0, "rls.prefilter.b0")?,
                A::scalar(&f.b1, "rls.prefilter.b1")?,
                A::scalar(&f.b2, "rls.prefilter.b2")?,
                A::fixed(-f.a1.value, "rls.prefilter.a1 (negated)")?,
                A::fixed(-f.a2.value, "rls.prefilter.a2 (negated)")?,
            ],
        },
        pu_per_fw_torque: A::fixed(nm_per_fw / torque_base, "units.nm_per_fw_torque (per unit)")?,
        rad_s_per_rpm: A::scalar(&cal.units.rad_s_per_rpm, "units.rad_s_per_rpm")?,
        pu_accel_per_step: A::fixed(
            f64::from(samples) / accel_base,
            "rls.period_s and rls.theta_unloaded (per-unit acceleration)",
        )?,
        pu_friction_per_rpm: A::fixed(
            b_total * rad_s_per_rpm / torque_base,
            "rls.b_total_nm_per_rad_s (per unit)",
        )?,
        pu_stiction_per_kg: A::fixed(
            stiction / torque_base,
            "rls.stiction_torque_per_kg (per unit)",
        )?,
        min_speed_rpm: A::fixed(RLS_MIN_SPEED_RPM, "loader::RLS_MIN_SPEED_RPM")?,
        torque_threshold: A::fixed(
            min_torque / torque_base,
            "rls.enable_min_torque_nm (per unit)",
        )?,
        accel_threshold: A::fixed(
            min_accel / accel_base,
            "rls.enable_min_accel_rad_s2 (per unit)",
        )?,
        theta_min: A::fixed(1.0 / THETA_RANGE, "loader::THETA_RANGE")?,
        theta_max: A::fixed(THETA_ABOVE_UNLOADED, "loader::THETA_ABOVE_UNLOADED")?,
        unloaded_equivalent_kg: A::fixed(
            j_unloaded * mass_per_inertia,
            "rls.theta_unloaded × rls.mass_per_inertia",
        )?,
        axle_equivalent_kg: A::fixed(
            j_axle * mass_per_inertia,
            "rls.j_axle_kgm2 × rls.mass_per_inertia",
        )?,
        unloaded_mass_kg: A::scalar(&r.mass_unloaded_kg, "rls.mass_unloaded_kg")?,
        select_delta_kg: A::scalar(&r.select_delta_kg, "rls.select_delta_kg")?,
        select_samples: u16::try_from(r.select_samples)
            .map_err(|_| entry_error("rls.select_samples", "must be below 65536"))?,
        select_max_p: A::scalar(&r.select_max_p, "rls.select_max_p")?,
        max_step_rpm: A::fixed(RLS_MAX_STEP_RPM, "loader::RLS_MAX_STEP_RPM")?,
        stationary_rpm: A::fixed(STANDSTILL_RPM, "loader::STANDSTILL_RPM")?,
        reset_samples: u16::try_from(r.reset_stationary_iterations)
            .map_err(|_| entry_error("rls.reset_stationary_iterations", "must be below 65536"))?,
    })
}

/// The Jacobians of a calibration in the filter's row form.
pub fn jacobians<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    cal: &Calibration,
    layout: Layout,
) -> Result<Jacobians<A, N, T, M>, LoadError> {
    let m = &cal.mass_correction;
    let model_mass: A::Num<16> = A::scalar(
        &m.model_mass_no_load_kg,
        "mass_correction.model_mass_no_load_kg",
    )?;
    Ok(Jacobians {
        contact: rows::<A, N, T>(
            &layout,
            &m.j_a_d_contact,
            &m.j_b_d,
            "mass_correction.j_a_d_contact",
            "mass_correction.j_b_d",
        )?,
        backlash: rows::<A, N, T>(
            &layout,
            &m.j_a_d_backlash,
            &m.j_b_d,
            "mass_correction.j_a_d_backlash",
            "mass_correction.j_b_d",
        )?,
        gain: gain::<A, N, M>(&m.j_k, "mass_correction.j_k")?,
        q28_numerator: A::fixed(4096.0, "4096 (Q28 numerator)")?,
        rotating_equivalent_kg: A::fixed(
            m.model_mass_no_load_kg.value - m.vehicle_mass_no_load_kg.value,
            "mass_correction.model_mass_no_load_kg - vehicle_mass_no_load_kg",
        )?,
        inverse_unloaded: A::inverse_q28(model_mass),
    })
}

/// A ready pipeline of kind `kind` on arithmetic `ar`; `N`, `T`, `M` must
/// be the filter's (see [`model_of`]; `replay` dispatches).
pub fn pipeline<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    ar: &mut A,
    cal: &Calibration,
    kind: PipelineKind,
) -> Result<Pipeline<A, N, T, M>, LoadError> {
    let layout = require_model(cal, kind)?;
    let kf = SwitchedKf::new(ar, kf_constants::<A, N, T, M>(cal, layout)?);
    let mass = match kind {
        PipelineKind::Kf5Rls => {
            let rls = Rls::new(ar, rls_constants::<A>(cal)?);
            let correction = MassCorrection::new(
                ar,
                &kf,
                jacobians::<A, N, T, M>(cal, layout)?,
                DEFAULT_CORRECTION_ROWS_PER_STEP,
            );
            Some((rls, correction))
        }
        PipelineKind::Kf5 | PipelineKind::Kf4 | PipelineKind::Kf6 => None,
    };
    let traction = Traction::new(ar, traction_constants::<A>(cal)?);
    Ok(Pipeline::new(ar, kf, mass, traction))
}

/// The traction-loss detector's speed rise beyond the accelerometer's over
/// 20 ms that means a slip, rpm (`crate::firmware::traction`): a wheel
/// spinning on ice gains it in about 15 ms; the shaft oscillation after a
/// 10 Nm reversal (about 150 rpm in 20 ms against the vehicle's) stays
/// below it. Chosen on the corpus: 150 caught those oscillations, 350
/// caught dry and wet slips 5–20 ms later, with 100–300 rpm more error.
pub const SLIP_RISE_RPM: f64 = 250.0;
/// The band around the accelerometer's vehicle speed that is traction
/// regained, rpm.
pub const GRIP_BAND_RPM: f64 = 60.0;
/// The most one window teaches the accelerometer's bias, rpm (0.09 m/s²
/// over 5 ms).
pub const BIAS_STEP_LIMIT_RPM: f64 = 0.25;
/// The longest slip believed: 3 s of windows.
pub const MAX_SLIP_WINDOWS: u16 = 600;

/// The traction-loss detector's constants (`crate::firmware::traction`).
pub fn traction_constants<A: FromCalibration>(
    cal: &Calibration,
) -> Result<TractionConstants<A>, LoadError> {
    let per_window = cal.units.motor_rpm_per_vehicle_mps.value * cal.meta.correction_period_s;
    Ok(TractionConstants {
        accel_step: A::fixed(
            per_window,
            "units.motor_rpm_per_vehicle_mps × meta.correction_period_s",
        )?,
        slip_rise: A::fixed(SLIP_RISE_RPM, "loader::SLIP_RISE_RPM")?,
        grip_band: A::fixed(GRIP_BAND_RPM, "loader::GRIP_BAND_RPM")?,
        bias_rate: A::fixed(1.0 / 256.0, "traction bias rate")?,
        bias_step_limit: A::fixed(BIAS_STEP_LIMIT_RPM, "loader::BIAS_STEP_LIMIT_RPM")?,
        max_slip_windows: MAX_SLIP_WINDOWS,
    })
}
