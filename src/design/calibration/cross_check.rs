//! The calibration's redundant entries, cross-checked (issue 11).
//!
//! Several entries are derived from others (for readers, or so the firmware
//! need not divide at start-up). A file whose redundant entries disagree is
//! refused with an error naming both sides, never loaded with one of them
//! silently winning. Two entries agree when the derived one's value is within
//! half an LSB of its format of what the others imply; periods, which the
//! firmware holds in the filter's [`KF_FORMAT`], within half an LSB of it;
//! a count of iterations within half an iteration.
//!
//! The redundancies: `meta.gain_rate` and `kf.gain.rate`; the
//! discretisation and its Taylor order; `meta.format_overrides` and the
//! entries' formats; the periods (`kf.step_period_s` and
//! `kf.steps_per_second` as the estimator period, `kf.hall_period_s` and
//! the correction period as steps × 1 ms, the RLS and pre-filter periods as
//! the correction period) and the RLS reset time in iterations;
//! `kf.gain.share_per_step` as 1 / steps; `rls.inv_forgetting` as
//! 1 / `rls.forgetting`; the unloaded masses of the filter, the RLS and the
//! mass correction; the pre-filter coefficients as the Butterworth design
//! of its cut-off.
//!
//! Entries that are *not* cross-checked, because they are design outputs
//! that no other entry pins to half an LSB: the prediction rows, the gain,
//! the Jacobians, the per-unit RLS constants (derived from the design
//! quantities as the firmware formats hold them, see `design::build`), and
//! the informational `error_dynamics_spectral_radius`,
//! `unobservable_marginal_modes` and `mass_correction.worst_relative_error`.

use super::{Calibration, EntryError, QScalar, KF_FORMAT};
use crate::design::butterworth::butterworth2;
use crate::firmware::{kf, mass_correction, rls};
use crate::q::QFormat;

fn contradiction(entry: &str, other: &str, message: String) -> EntryError {
    EntryError::Contradiction {
        entry: entry.to_string(),
        other: other.to_string(),
        message,
    }
}

/// `entry`'s value `found` against `implied`, what `other` makes it, within
/// `tolerance`.
fn agree(
    entry: &str,
    found: f64,
    other: &str,
    implied: f64,
    tolerance: f64,
    tolerance_text: &str,
) -> Result<(), EntryError> {
    // written so that a NaN on either side disagrees
    if (found - implied).abs() <= tolerance {
        return Ok(());
    }
    Err(contradiction(
        entry,
        other,
        format!(
            "it is {found}, from `{other}` it is {implied}, more than {tolerance_text} apart: correct one of them, or regenerate the calibration with `drivebench design`"
        ),
    ))
}

fn agree_in(
    entry: &str,
    found: f64,
    other: &str,
    implied: f64,
    format: QFormat,
) -> Result<(), EntryError> {
    agree(
        entry,
        found,
        other,
        implied,
        format.resolution() / 2.0,
        &format!("half an LSB of {format}"),
    )
}

/// A quantised entry against what `other` implies, within half its LSB.
fn scalar(entry: &str, s: &QScalar, other: &str, implied: f64) -> Result<(), EntryError> {
    agree_in(entry, s.value, other, implied, s.format)
}

/// A period against what `other` implies, within half an LSB of the format
/// the filter holds periods in.
fn period(entry: &str, found: f64, other: &str, implied: f64) -> Result<(), EntryError> {
    agree_in(entry, found, other, implied, KF_FORMAT)
}

/// Every cross-check, in file order; the first contradiction is the error.
/// Runs after the shape checks of `Calibration::validate`.
pub fn cross_check(cal: &Calibration) -> Result<(), EntryError> {
    let (meta, kf) = (&cal.meta, &cal.kf);
    let g = &kf.gain;
    if meta.gain_rate != g.rate {
        return Err(contradiction(
            "meta.gain_rate",
            "kf.gain.rate",
            format!(
                "it is {}, `kf.gain.rate` is {}: the gain was designed on one rate",
                meta.gain_rate, g.rate
            ),
        ));
    }
    match (meta.discretisation.as_str(), meta.taylor_order) {
        ("taylor", 1..) | ("expm", 0) => {}
        (method, order) => {
            return Err(contradiction(
                "meta.taylor_order",
                "meta.discretisation",
                format!("it is {order} with `meta.discretisation` = \"{method}\": taylor needs an order of at least 1, expm has order 0"),
            ))
        }
    }
    for (entry, format) in &meta.format_overrides {
        let declared = cal
            .entries()
            .into_iter()
            .find(|(name, _)| name == entry)
            .map(|(_, e)| e.format());
        match declared {
            Some(f) if f.to_string() == *format => {}
            Some(f) => {
                return Err(contradiction(
                    &format!("meta.format_overrides.\"{entry}\""),
                    entry,
                    format!("it says `{entry}` is {format}, but the entry is {f}"),
                ))
            }
            None => {
                return Err(contradiction(
                    &format!("meta.format_overrides.\"{entry}\""),
                    entry,
                    format!("it names `{entry}`, which is not an entry of the calibration"),
                ))
            }
        }
    }
    period(
        "meta.estimator_period_s",
        meta.estimator_period_s,
        "the 1 ms the prediction rows are discretised on",
        0.001,
    )?;
    period(
        "meta.correction_period_s",
        meta.correction_period_s,
        "kf.gain.correction_steps × meta.estimator_period_s",
        f64::from(g.correction_steps) * meta.estimator_period_s,
    )?;
    scalar(
        kf::STEP_PERIOD.entry,
        &kf.step_period_s,
        "meta.estimator_period_s",
        meta.estimator_period_s,
    )?;
    agree(
        kf::STEPS_PER_SECOND.entry,
        f64::from(kf.steps_per_second),
        "1 / meta.estimator_period_s",
        1.0 / meta.estimator_period_s,
        0.5,
        "half a step",
    )?;
    scalar(
        kf::HALL_PERIOD.entry,
        &kf.hall_period_s,
        "meta.correction_period_s",
        meta.correction_period_s,
    )?;
    scalar(
        kf::SHARE_PER_STEP.entry,
        &g.share_per_step,
        "1 / kf.gain.correction_steps",
        1.0 / f64::from(g.correction_steps),
    )?;
    let body_kg = kf.vehicle_mass_no_load_kg.value;
    if let Some(mc) = &cal.mass_correction {
        scalar(
            mass_correction::ROTATING_EQUIVALENT.entry,
            &mc.rotating_equivalent_kg,
            "mass_correction.model_mass_no_load_kg − kf.vehicle_mass_no_load_kg",
            mc.model_mass_no_load_kg - body_kg,
        )?;
    }
    let Some(r) = &cal.rls else {
        return Ok(());
    };
    // the RLS iterates on the Hall sample, the correction period
    period(
        "rls.period_s",
        r.period_s,
        "meta.correction_period_s",
        meta.correction_period_s,
    )?;
    scalar(
        rls::INV_FORGETTING.entry,
        &r.inv_forgetting,
        "1 / rls.forgetting",
        1.0 / r.forgetting.value,
    )?;
    scalar(
        rls::UNLOADED_MASS.entry,
        &r.unloaded_mass_kg,
        "kf.vehicle_mass_no_load_kg",
        body_kg,
    )?;
    let iterations = r.reset_stationary_s / r.period_s;
    agree(
        rls::RESET_SAMPLES.entry,
        f64::from(r.reset_stationary_iterations),
        "rls.reset_stationary_s / rls.period_s",
        iterations,
        0.5,
        "half an iteration",
    )?;
    let f = &r.prefilter;
    period(
        "rls.prefilter.sample_period_s",
        f.sample_period_s,
        "rls.period_s",
        r.period_s,
    )?;
    let (b0, b1, b2, a1, a2) = butterworth2(f.cutoff_hz, f.sample_period_s);
    let designed =
        "the Butterworth design of rls.prefilter.cutoff_hz at rls.prefilter.sample_period_s";
    for (entry, q, implied) in [
        (rls::PREFILTER[0].entry, &f.b0, b0),
        (rls::PREFILTER[1].entry, &f.b1, b1),
        (rls::PREFILTER[2].entry, &f.b2, b2),
        (rls::PREFILTER[3].entry, &f.neg_a1, -a1),
        (rls::PREFILTER[4].entry, &f.neg_a2, -a2),
    ] {
        scalar(entry, q, designed, implied)?;
    }
    Ok(())
}
