//! Builds the firmware's constants from a calibration (host side): the one
//! place where calibration entries become the numbers the estimators hold.
//!
//! The calibration holds exactly the firmware's constants (the design,
//! `design::build`, computes every derived one), so loading is a copy: for
//! the fixed-point pipelines ([`Cpu`], [`Plain`]) a constant is the raw
//! integer of its calibration entry, which must be declared in the format
//! the firmware holds it in (an entry in another format is an error naming
//! it, never a silent re-quantisation); no float arithmetic. The f64 twin
//! ([`Float`]) takes the real values the entries were quantised from.

use crate::cpu::{Arith, Cpu, Plain};
use crate::design::calibration::{Calibration, ModelKind, QMatrix, QScalar};
use crate::firmware::biquad::BiquadCoefficients;
use crate::firmware::kf::{KfConstants, Layout, Rows, SwitchedKf, Q};
use crate::firmware::mass_correction::{Jacobians, MassCorrection};
use crate::firmware::pipeline::{Pipeline, PipelineKind};
use crate::firmware::rls::{Rls, RlsConstants};
use crate::firmware::stiction::StictionConstants;
use crate::firmware::traction::{Traction, TractionConstants};
use crate::q::QFormat;
use crate::twin::Float;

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
    /// A constant in the firmware's format `Q` (the calibration's raw
    /// integer, or for the twin its real value).
    fn constant<const Q: u32>(raw: i32, value: f64) -> Self::Num<Q>;

    /// A scalar entry; its declared format must be the firmware's.
    fn scalar<const Q: u32>(s: &QScalar, entry: &str) -> Result<Self::Num<Q>, LoadError> {
        require_format::<Q>(s.format, entry)?;
        Ok(Self::constant::<Q>(s.raw, s.value))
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
        Ok(Self::constant::<Q>(raw, m.value[i][j]))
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

macro_rules! iq_from_calibration {
    ($t:ty) => {
        impl FromCalibration for $t {
            fn constant<const Q: u32>(raw: i32, _value: f64) -> crate::q::Iq<Q> {
                crate::q::Iq::from_raw(raw)
            }
        }
    };
}
iq_from_calibration!(Cpu);
iq_from_calibration!(Plain);

impl FromCalibration for Float {
    fn constant<const Q: u32>(_raw: i32, value: f64) -> f64 {
        value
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

/// A prediction in the filter's row form (see `firmware::kf`), as the
/// calibration holds it.
fn rows<A: FromCalibration, const N: usize, const T: usize>(
    m: &QMatrix,
    name: &str,
) -> Result<Rows<A, N, T>, LoadError> {
    matrix::<A, N, T>(m, name)
}

fn matrix<A: FromCalibration, const N: usize, const M: usize>(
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
    let filter = kind.filter();
    (filter, filter.layout())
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
    let s = &cal.stiction;
    let b = &cal.backlash_switch;
    Ok(KfConstants {
        layout,
        contact: rows::<A, N, T>(&kf.contact_rows, "kf.contact_rows")?,
        backlash: rows::<A, N, T>(&kf.backlash_rows, "kf.backlash_rows")?,
        gain: matrix::<A, N, M>(&kf.gain.k, "kf.gain.k")?,
        half_backlash: A::scalar(&b.half_gap_rpm_s, "backlash_switch.half_gap_rpm_s")?,
        damping_time: A::scalar(
            &b.damping_over_stiffness_s,
            "backlash_switch.damping_over_stiffness_s",
        )?,
        hall_period: A::scalar(&kf.hall_period_s, "kf.hall_period_s")?,
        step_period: A::scalar(&kf.step_period_s, "kf.step_period_s")?,
        one_fifth: A::scalar(&kf.gain.share_per_step, "kf.gain.share_per_step")?,
        steps_per_second: i32::try_from(kf.steps_per_second)
            .map_err(|_| entry_error("kf.steps_per_second", "must be below 2^31"))?,
        edge_pitch: A::scalar(&kf.edge_pitch_rpm_s, "kf.edge_pitch_rpm_s")?,
        stiction: StictionConstants {
            stationary_per_kg: A::scalar(&s.stationary_per_kg_fw, "stiction.stationary_per_kg_fw")?,
            moving_per_kg: A::scalar(&s.moving_per_kg_fw, "stiction.moving_per_kg_fw")?,
            standstill_rpm: A::scalar(&s.standstill_rpm, "stiction.standstill_rpm")?,
        },
        unloaded_mass_kg: A::scalar(&kf.vehicle_mass_no_load_kg, "kf.vehicle_mass_no_load_kg")?,
    })
}

fn missing(section: &str, model: ModelKind) -> LoadError {
    entry_error(
        section,
        format!("is missing: a calibration for model {model} without the mass estimator's sections; regenerate it with `drivebench design`"),
    )
}

/// The RLS constants of a calibration (§6.3, per unit, `firmware::rls`).
pub fn rls_constants<A: FromCalibration>(cal: &Calibration) -> Result<RlsConstants<A>, LoadError> {
    let r = cal
        .rls
        .as_ref()
        .ok_or_else(|| missing("rls", cal.meta.model))?;
    let f = &r.prefilter;
    let count = |n: u32, entry: &str| {
        u16::try_from(n).map_err(|_| entry_error(entry, "must be below 65536"))
    };
    Ok(RlsConstants {
        forgetting: A::scalar(&r.forgetting, "rls.forgetting")?,
        inv_forgetting: A::scalar(&r.inv_forgetting, "rls.inv_forgetting")?,
        p_initial: A::scalar(&r.p_initial, "rls.p_initial")?,
        prefilter: BiquadCoefficients {
            taps: [
                A::scalar(&f.b0, "rls.prefilter.b0")?,
                A::scalar(&f.b1, "rls.prefilter.b1")?,
                A::scalar(&f.b2, "rls.prefilter.b2")?,
                A::scalar(&f.neg_a1, "rls.prefilter.neg_a1")?,
                A::scalar(&f.neg_a2, "rls.prefilter.neg_a2")?,
            ],
        },
        pu_per_fw_torque: A::scalar(&r.pu_per_fw_torque, "rls.pu_per_fw_torque")?,
        rad_s_per_rpm: A::scalar(&r.rad_s_per_rpm, "rls.rad_s_per_rpm")?,
        pu_accel_per_step: A::scalar(&r.pu_accel_per_step, "rls.pu_accel_per_step")?,
        pu_friction_per_rpm: A::scalar(&r.pu_friction_per_rpm, "rls.pu_friction_per_rpm")?,
        pu_stiction_per_kg: A::scalar(&r.pu_stiction_per_kg, "rls.pu_stiction_per_kg")?,
        min_speed_rpm: A::scalar(&r.min_speed_rpm, "rls.min_speed_rpm")?,
        torque_threshold: A::scalar(&r.torque_threshold, "rls.torque_threshold")?,
        accel_threshold: A::scalar(&r.accel_threshold, "rls.accel_threshold")?,
        theta_min: A::scalar(&r.theta_min, "rls.theta_min")?,
        theta_max: A::scalar(&r.theta_max, "rls.theta_max")?,
        unloaded_equivalent_kg: A::scalar(&r.unloaded_equivalent_kg, "rls.unloaded_equivalent_kg")?,
        axle_equivalent_kg: A::scalar(&r.axle_equivalent_kg, "rls.axle_equivalent_kg")?,
        unloaded_mass_kg: A::scalar(&r.unloaded_mass_kg, "rls.unloaded_mass_kg")?,
        select_delta_kg: A::scalar(&r.select_delta_kg, "rls.select_delta_kg")?,
        select_samples: count(r.select_samples, "rls.select_samples")?,
        select_max_p: A::scalar(&r.select_max_p, "rls.select_max_p")?,
        max_step_rpm: A::scalar(&r.max_step_rpm, "rls.max_step_rpm")?,
        stationary_rpm: A::scalar(&r.stationary_rpm, "rls.stationary_rpm")?,
        reset_samples: count(
            r.reset_stationary_iterations,
            "rls.reset_stationary_iterations",
        )?,
    })
}

/// The Jacobians of a calibration in the filter's row form.
pub fn jacobians<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    cal: &Calibration,
) -> Result<Jacobians<A, N, T, M>, LoadError> {
    let m = cal
        .mass_correction
        .as_ref()
        .ok_or_else(|| missing("mass_correction", cal.meta.model))?;
    Ok(Jacobians {
        contact: rows::<A, N, T>(&m.contact_rows, "mass_correction.contact_rows")?,
        backlash: rows::<A, N, T>(&m.backlash_rows, "mass_correction.backlash_rows")?,
        gain: matrix::<A, N, M>(&m.j_k, "mass_correction.j_k")?,
        q28_numerator: A::scalar(&m.q28_numerator, "mass_correction.q28_numerator")?,
        rotating_equivalent_kg: A::scalar(
            &m.rotating_equivalent_kg,
            "mass_correction.rotating_equivalent_kg",
        )?,
        inverse_unloaded: A::scalar(
            &m.inverse_model_mass_no_load,
            "mass_correction.inverse_model_mass_no_load",
        )?,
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
    let mass = if estimates_mass(kind) {
        let rls = Rls::new(ar, rls_constants::<A>(cal)?);
        let correction = MassCorrection::new(
            ar,
            &kf,
            jacobians::<A, N, T, M>(cal)?,
            DEFAULT_CORRECTION_ROWS_PER_STEP,
        );
        Some((rls, correction))
    } else {
        None
    };
    let traction = Traction::new(ar, traction_constants::<A>(cal)?);
    Ok(Pipeline::new(ar, kf, mass, traction))
}

/// The traction-loss detector's constants (`crate::firmware::traction`).
pub fn traction_constants<A: FromCalibration>(
    cal: &Calibration,
) -> Result<TractionConstants<A>, LoadError> {
    let t = &cal.traction;
    Ok(TractionConstants {
        accel_step: A::scalar(&t.accel_step_rpm, "traction.accel_step_rpm")?,
        slip_rise: A::scalar(&t.slip_rise_rpm, "traction.slip_rise_rpm")?,
        grip_band: A::scalar(&t.grip_band_rpm, "traction.grip_band_rpm")?,
        bias_rate: A::scalar(&t.bias_rate, "traction.bias_rate")?,
        bias_step_limit: A::scalar(&t.bias_step_limit_rpm, "traction.bias_step_limit_rpm")?,
        max_slip_windows: t.max_slip_windows,
    })
}

/// Whether pipeline `kind` runs the RLS mass estimate and the Jacobian mass
/// correction (§6.3) after its filter.
pub fn estimates_mass(kind: PipelineKind) -> bool {
    kind.estimates_mass()
}

fn constants_on<
    A: FromCalibration + std::fmt::Debug,
    const N: usize,
    const T: usize,
    const M: usize,
>(
    cal: &Calibration,
    kind: PipelineKind,
) -> Result<String, LoadError> {
    let layout = require_model(cal, kind)?;
    let mut text = format!("{:?}", kf_constants::<A, N, T, M>(cal, layout)?);
    text.push_str(&format!("\n{:?}", traction_constants::<A>(cal)?));
    if estimates_mass(kind) {
        text.push_str(&format!("\n{:?}", rls_constants::<A>(cal)?));
        text.push_str(&format!("\n{:?}", jacobians::<A, N, T, M>(cal)?));
    }
    Ok(text)
}

fn constants_of<const N: usize, const T: usize, const M: usize>(
    cal: &Calibration,
    kind: PipelineKind,
) -> Result<String, LoadError> {
    Ok(format!(
        "{}\n{}",
        constants_on::<Cpu, N, T, M>(cal, kind)?,
        constants_on::<Float, N, T, M>(cal, kind)?
    ))
}

/// Every constant pipeline `kind` loads from `cal`, fixed point and the f64
/// twin's, as text: two calibrations load the same firmware exactly when
/// their texts are equal (the test that every entry is read compares them).
pub fn constants_text(cal: &Calibration, kind: PipelineKind) -> Result<String, LoadError> {
    crate::on_filter!(kind.filter(), constants_of(cal, kind))
}
