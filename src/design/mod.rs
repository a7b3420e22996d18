//! Offline design (host side, f64): the continuous models of thesis §6.2,
//! §6.3 and §6.5 ([`model`]), their rescaling to firmware units ([`units`]),
//! discretisation ([`discretise`]), the steady-state Kalman gains
//! ([`dare`]), the mass Jacobians ([`jacobian`]), the thesis' presets
//! ([`presets`]), and the quantised [`calibration::Calibration`] the
//! fixed-point firmware loads, assembled by [`build`], its redundant entries
//! cross-checked by [`calibration::cross_check`]; a design as asked for (presets, files,
//! format overrides) and re-run from a calibration's metadata
//! ([`request`]), and what `design` prints about it ([`report`]).

pub mod build;
pub mod butterworth;
pub mod calibration;
pub mod dare;
pub mod discretise;
pub mod jacobian;
pub mod model;
pub mod presets;
pub mod report;
pub mod request;
pub mod units;
