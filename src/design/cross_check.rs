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
//! entries' formats; the periods (the 1 ms of the `*_1ms` matrices, the
//! correction period as steps × 1 ms, the RLS and pre-filter periods as the
//! correction period) and the RLS reset time in iterations; the unit
//! conversions and their inverses; the stiction limits as per-kg slopes times
//! the body mass; `kf.outputs` as the states `kf.c` selects; `k_per_step` as
//! K / steps; the inverse masses and inertias; the pre-filter coefficients as
//! the Butterworth design of its cut-off.
//!
//! Derived entries that are *not* cross-checked, because they are design
//! outputs that no other entry pins to half an LSB: the 5 ms matrices
//! (discretised from the continuous model, not powers of the 1 ms ones), the
//! Jacobians, `kf.gain.k` itself, and the informational
//! `error_dynamics_spectral_radius`, `unobservable_marginal_modes` and
//! `mass_correction.worst_relative_error`.

use super::build::butterworth2;
use super::calibration::{Calibration, EntryError, EntryRef, QScalar, KF_FORMAT};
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

/// `kf.outputs` against `kf.c`: each row of C selects one state (the
/// firmware measures states directly), and that state is the output's name.
fn measured_states(cal: &Calibration) -> Result<(), EntryError> {
    let kf = &cal.kf;
    for (i, row) in kf.c.value.iter().enumerate() {
        let ones: Vec<usize> = (0..row.len()).filter(|&j| row[j] != 0.0).collect();
        let selected = match ones[..] {
            [j] if row[j] == 1.0 => kf.states.get(j),
            _ => None,
        };
        let Some(state) = selected else {
            return Err(contradiction(
                &format!("kf.c[{i}]"),
                &format!("kf.outputs[{i}]"),
                format!(
                    "row {i} of C is not a selection of one state, but `kf.outputs[{i}]` names one"
                ),
            ));
        };
        if kf.outputs.get(i) != Some(state) {
            return Err(contradiction(
                &format!("kf.outputs[{i}]"),
                &format!("kf.c[{i}]"),
                format!(
                    "it is {:?}, but row {i} of C measures state `{state}`",
                    kf.outputs.get(i).map_or("", String::as_str)
                ),
            ));
        }
    }
    Ok(())
}

/// Every cross-check, in file order; the first contradiction is the error.
/// Runs after the shape checks of `Calibration::validate`.
pub fn cross_check(cal: &Calibration) -> Result<(), EntryError> {
    let (meta, u, s, kf, mc, r) = (
        &cal.meta,
        &cal.units,
        &cal.stiction,
        &cal.kf,
        &cal.mass_correction,
        &cal.rls,
    );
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
            .map(|(_, e)| match e {
                EntryRef::Scalar(s) => s.format,
                EntryRef::Matrix(m) => m.format,
            });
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
        "kf.contact.a_d_1ms (the 1 ms the prediction matrices are discretised on)",
        0.001,
    )?;
    period(
        "meta.correction_period_s",
        meta.correction_period_s,
        "kf.gain.correction_steps × meta.estimator_period_s",
        f64::from(g.correction_steps) * meta.estimator_period_s,
    )?;
    scalar(
        "units.rpm_per_rad_s",
        &u.rpm_per_rad_s,
        "its definition 30/π",
        30.0 / std::f64::consts::PI,
    )?;
    scalar(
        "units.rad_s_per_rpm",
        &u.rad_s_per_rpm,
        "1 / units.rpm_per_rad_s",
        1.0 / u.rpm_per_rad_s.value,
    )?;
    scalar(
        "units.vehicle_mps_per_motor_rpm",
        &u.vehicle_mps_per_motor_rpm,
        "1 / units.motor_rpm_per_vehicle_mps",
        1.0 / u.motor_rpm_per_vehicle_mps.value,
    )?;
    scalar(
        "units.fw_torque_per_nm",
        &u.fw_torque_per_nm,
        "its definition 100 (0.01 Nm)",
        100.0,
    )?;
    scalar(
        "units.fw_torque_per_wheel_n",
        &u.fw_torque_per_wheel_n,
        "units.fw_torque_per_nm × units.rpm_per_rad_s / units.motor_rpm_per_vehicle_mps",
        u.fw_torque_per_nm.value * u.rpm_per_rad_s.value / u.motor_rpm_per_vehicle_mps.value,
    )?;
    scalar(
        "units.nm_per_fw_torque",
        &u.nm_per_fw_torque,
        "1 / units.fw_torque_per_nm",
        1.0 / u.fw_torque_per_nm.value,
    )?;
    let body_kg = mc.vehicle_mass_no_load_kg.value;
    scalar(
        "stiction.max_stationary_fw",
        &s.max_stationary_fw,
        "stiction.stationary_per_kg_fw × mass_correction.vehicle_mass_no_load_kg",
        s.stationary_per_kg_fw.value * body_kg,
    )?;
    scalar(
        "stiction.max_moving_fw",
        &s.max_moving_fw,
        "stiction.moving_per_kg_fw × mass_correction.vehicle_mass_no_load_kg",
        s.moving_per_kg_fw.value * body_kg,
    )?;
    measured_states(cal)?;
    let steps = f64::from(g.correction_steps);
    for i in 0..g.k.rows {
        for j in 0..g.k.cols {
            agree_in(
                &format!("kf.gain.k_per_step[{i}][{j}]"),
                g.k_per_step.value[i][j],
                &format!("kf.gain.k[{i}][{j}] / kf.gain.correction_steps"),
                g.k.value[i][j] / steps,
                g.k_per_step.format,
            )?;
        }
    }
    scalar(
        "mass_correction.inv_model_mass_no_load",
        &mc.inv_model_mass_no_load,
        "1 / mass_correction.model_mass_no_load_kg",
        1.0 / mc.model_mass_no_load_kg.value,
    )?;
    // the RLS iterates on the Hall sample, the correction period
    period(
        "rls.period_s",
        r.period_s,
        "meta.correction_period_s",
        meta.correction_period_s,
    )?;
    scalar(
        "rls.inv_forgetting",
        &r.inv_forgetting,
        "1 / rls.forgetting",
        1.0 / r.forgetting.value,
    )?;
    scalar(
        "rls.theta_unloaded",
        &r.theta_unloaded,
        "1 / rls.j_total_unloaded_kgm2",
        1.0 / r.j_total_unloaded_kgm2.value,
    )?;
    scalar(
        "rls.j_total_unloaded_kgm2",
        &r.j_total_unloaded_kgm2,
        "rls.j_axle_kgm2 + rls.mass_unloaded_kg / rls.mass_per_inertia (6.42)",
        r.j_axle_kgm2.value + r.mass_unloaded_kg.value / r.mass_per_inertia.value,
    )?;
    scalar(
        "rls.stiction_torque_per_kg",
        &r.stiction_torque_per_kg,
        "stiction.stationary_per_kg_fw × units.nm_per_fw_torque",
        s.stationary_per_kg_fw.value * u.nm_per_fw_torque.value,
    )?;
    scalar(
        "rls.mass_unloaded_kg",
        &r.mass_unloaded_kg,
        "mass_correction.vehicle_mass_no_load_kg",
        body_kg,
    )?;
    let iterations = r.reset_stationary_s / r.period_s;
    agree(
        "rls.reset_stationary_iterations",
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
        ("rls.prefilter.b0", &f.b0, b0),
        ("rls.prefilter.b1", &f.b1, b1),
        ("rls.prefilter.b2", &f.b2, b2),
        ("rls.prefilter.a1", &f.a1, a1),
        ("rls.prefilter.a2", &f.a2, a2),
    ] {
        scalar(entry, q, designed, implied)?;
    }
    Ok(())
}
