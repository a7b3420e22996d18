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
use crate::design::calibration::{Calibration, EntryTable, ModelKind, QMatrix, QScalar};
use crate::firmware::biquad::BiquadCoefficients;
use crate::firmware::block::Constant;
use crate::firmware::kf::{self, KfConstants, Layout, SwitchedKf, Q};
use crate::firmware::mass_correction::{self, Jacobians, MassCorrection};
use crate::firmware::pipeline::{Pipeline, PipelineKind};
use crate::firmware::rls::{self, Rls, RlsConstants};
use crate::firmware::stiction::{self, StictionConstants};
use crate::firmware::traction::{self, Traction, TractionConstants};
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

/// A calibration's constants, looked up through the firmware blocks'
/// declarations ([`Constant`]): the loader names no entry itself.
pub struct Source {
    model: ModelKind,
    table: EntryTable,
}

impl Source {
    pub fn new(cal: &Calibration) -> Source {
        Source {
            model: cal.meta.model,
            table: cal.table(),
        }
    }

    fn missing(&self, c: &Constant) -> LoadError {
        entry_error(
            c.entry,
            format!("is missing from the calibration for model {}: regenerate it with `drivebench design`", self.model),
        )
    }

    fn scalar(&self, c: &Constant) -> Result<QScalar, LoadError> {
        self.table.scalar(c.entry).ok_or_else(|| self.missing(c))
    }

    fn matrix(&self, c: &Constant) -> Result<QMatrix, LoadError> {
        self.table.matrix(c.entry).ok_or_else(|| self.missing(c))
    }

    /// A count entry, as the firmware's integer type.
    fn count<T: TryFrom<i64>>(&self, c: &Constant) -> Result<T, LoadError> {
        let n = self.table.integer(c.entry).ok_or_else(|| self.missing(c))?;
        T::try_from(n).map_err(|_| {
            entry_error(
                c.entry,
                format!(
                    "{n} does not fit the firmware's {}",
                    std::any::type_name::<T>()
                ),
            )
        })
    }
}

/// How an arithmetic takes its constants from a calibration.
pub trait FromCalibration: Arith + Sized {
    /// A constant in the firmware's format `Q` (the calibration's raw
    /// integer, or for the twin its real value).
    fn constant<const Q: u32>(raw: i32, value: f64) -> Self::Num<Q>;

    /// The scalar constant `c`; the firmware's format `Q` must be the one
    /// it is declared in, and the calibration's.
    fn scalar<const Q: u32>(src: &Source, c: &Constant) -> Result<Self::Num<Q>, LoadError> {
        require_declared::<Q>(c)?;
        let s = src.scalar(c)?;
        require_format::<Q>(s.format, c.entry)?;
        Ok(Self::constant::<Q>(s.raw, s.value))
    }
}

/// The firmware holds a constant in the format its block declares.
fn require_declared<const Q: u32>(c: &Constant) -> Result<(), LoadError> {
    if c.format.q() == Q {
        return Ok(());
    }
    Err(entry_error(
        c.entry,
        format!("is declared {} but the firmware holds it in Q{Q}", c.format),
    ))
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

/// The R × C matrix constant `c` (a prediction in the filter's row form,
/// see `firmware::kf`, or a gain).
fn matrix<A: FromCalibration, const R: usize, const C: usize>(
    src: &Source,
    c: &Constant,
) -> Result<[[A::Num<Q>; C]; R], LoadError> {
    require_declared::<Q>(c)?;
    let m = src.matrix(c)?;
    if m.rows != R || m.cols != C || m.raw.len() != R || m.raw.iter().any(|r| r.len() != C) {
        return Err(entry_error(
            c.entry,
            format!("is {}x{}, the filter needs {R}x{C}", m.rows, m.cols),
        ));
    }
    require_format::<Q>(m.format, c.entry)?;
    let mut g = [[A::zero::<Q>(); C]; R];
    for (i, row) in g.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = A::constant::<Q>(m.raw[i][j], m.value[i][j]);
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

/// A filter's constants (`firmware::kf::BLOCK`, with its stiction input).
pub fn kf_constants<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    src: &Source,
    layout: Layout,
) -> Result<KfConstants<A, N, T, M>, LoadError> {
    Ok(KfConstants {
        layout,
        contact: matrix::<A, N, T>(src, &kf::CONTACT_ROWS)?,
        backlash: matrix::<A, N, T>(src, &kf::BACKLASH_ROWS)?,
        gain: matrix::<A, N, M>(src, &kf::GAIN)?,
        half_backlash: A::scalar(src, &kf::HALF_GAP)?,
        damping_time: A::scalar(src, &kf::DAMPING_TIME)?,
        hall_period: A::scalar(src, &kf::HALL_PERIOD)?,
        step_period: A::scalar(src, &kf::STEP_PERIOD)?,
        one_fifth: A::scalar(src, &kf::SHARE_PER_STEP)?,
        steps_per_second: src.count(&kf::STEPS_PER_SECOND)?,
        edge_pitch: A::scalar(src, &kf::EDGE_PITCH)?,
        stiction: StictionConstants {
            stationary_per_kg: A::scalar(src, &stiction::STATIONARY_PER_KG)?,
            moving_per_kg: A::scalar(src, &stiction::MOVING_PER_KG)?,
            standstill_rpm: A::scalar(src, &stiction::STANDSTILL)?,
        },
        unloaded_mass_kg: A::scalar(src, &kf::UNLOADED_MASS)?,
    })
}

/// The RLS constants (`firmware::rls::BLOCK`, §6.3, per unit).
pub fn rls_constants<A: FromCalibration>(src: &Source) -> Result<RlsConstants<A>, LoadError> {
    let [b0, b1, b2, neg_a1, neg_a2] = &rls::PREFILTER;
    Ok(RlsConstants {
        forgetting: A::scalar(src, &rls::FORGETTING)?,
        inv_forgetting: A::scalar(src, &rls::INV_FORGETTING)?,
        p_initial: A::scalar(src, &rls::P_INITIAL)?,
        prefilter: BiquadCoefficients {
            taps: [
                A::scalar(src, b0)?,
                A::scalar(src, b1)?,
                A::scalar(src, b2)?,
                A::scalar(src, neg_a1)?,
                A::scalar(src, neg_a2)?,
            ],
        },
        pu_per_fw_torque: A::scalar(src, &rls::PU_PER_FW_TORQUE)?,
        rad_s_per_rpm: A::scalar(src, &rls::RAD_S_PER_RPM)?,
        pu_accel_per_step: A::scalar(src, &rls::PU_ACCEL_PER_STEP)?,
        pu_friction_per_rpm: A::scalar(src, &rls::PU_FRICTION_PER_RPM)?,
        pu_stiction_per_kg: A::scalar(src, &rls::PU_STICTION_PER_KG)?,
        min_speed_rpm: A::scalar(src, &rls::MIN_SPEED)?,
        torque_threshold: A::scalar(src, &rls::TORQUE_THRESHOLD)?,
        accel_threshold: A::scalar(src, &rls::ACCEL_THRESHOLD)?,
        theta_min: A::scalar(src, &rls::THETA_MIN)?,
        theta_max: A::scalar(src, &rls::THETA_MAX)?,
        unloaded_equivalent_kg: A::scalar(src, &rls::UNLOADED_EQUIVALENT)?,
        axle_equivalent_kg: A::scalar(src, &rls::AXLE_EQUIVALENT)?,
        unloaded_mass_kg: A::scalar(src, &rls::UNLOADED_MASS)?,
        select_delta_kg: A::scalar(src, &rls::SELECT_DELTA)?,
        select_samples: src.count(&rls::SELECT_SAMPLES)?,
        select_max_p: A::scalar(src, &rls::SELECT_MAX_P)?,
        max_step_rpm: A::scalar(src, &rls::MAX_STEP)?,
        stationary_rpm: A::scalar(src, &rls::STATIONARY)?,
        reset_samples: src.count(&rls::RESET_SAMPLES)?,
    })
}

/// The Jacobians of the mass correction (`firmware::mass_correction::BLOCK`)
/// in the filter's row form.
pub fn jacobians<A: FromCalibration, const N: usize, const T: usize, const M: usize>(
    src: &Source,
) -> Result<Jacobians<A, N, T, M>, LoadError> {
    use mass_correction as mc;
    Ok(Jacobians {
        contact: matrix::<A, N, T>(src, &mc::CONTACT_ROWS)?,
        backlash: matrix::<A, N, T>(src, &mc::BACKLASH_ROWS)?,
        gain: matrix::<A, N, M>(src, &mc::GAIN)?,
        q28_numerator: A::scalar(src, &mc::Q28_NUMERATOR)?,
        rotating_equivalent_kg: A::scalar(src, &mc::ROTATING_EQUIVALENT)?,
        inverse_unloaded: A::scalar(src, &mc::INVERSE_UNLOADED)?,
    })
}

/// The traction-loss detector's constants (`firmware::traction::BLOCK`).
pub fn traction_constants<A: FromCalibration>(
    src: &Source,
) -> Result<TractionConstants<A>, LoadError> {
    use traction as t;
    Ok(TractionConstants {
        accel_step: A::scalar(src, &t::ACCEL_STEP)?,
        slip_rise: A::scalar(src, &t::SLIP_RISE)?,
        grip_band: A::scalar(src, &t::GRIP_BAND)?,
        bias_rate: A::scalar(src, &t::BIAS_RATE)?,
        bias_step_limit: A::scalar(src, &t::BIAS_STEP_LIMIT)?,
        max_slip_windows: src.count(&t::MAX_SLIP_WINDOWS)?,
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
    let src = Source::new(cal);
    let kf = SwitchedKf::new(ar, kf_constants::<A, N, T, M>(&src, layout)?);
    let mass = if kind.estimates_mass() {
        let rls = Rls::new(ar, rls_constants::<A>(&src)?);
        let correction = MassCorrection::new(
            ar,
            &kf,
            jacobians::<A, N, T, M>(&src)?,
            DEFAULT_CORRECTION_ROWS_PER_STEP,
        );
        Some((rls, correction))
    } else {
        None
    };
    let traction = Traction::new(ar, traction_constants::<A>(&src)?);
    Ok(Pipeline::new(ar, kind, kf, mass, traction))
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
    let src = Source::new(cal);
    let mut text = format!("{:?}", kf_constants::<A, N, T, M>(&src, layout)?);
    text.push_str(&format!("\n{:?}", traction_constants::<A>(&src)?));
    if kind.estimates_mass() {
        text.push_str(&format!("\n{:?}", rls_constants::<A>(&src)?));
        text.push_str(&format!("\n{:?}", jacobians::<A, N, T, M>(&src)?));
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
