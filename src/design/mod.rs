//! Offline design (host side, f64): the continuous models of thesis §6.2,
//! §6.3 and §6.5, their rescaling to firmware units, discretisation, the
//! steady-state Kalman gains, the mass Jacobians, and the quantised
//! [`calibration::Calibration`] the fixed-point firmware loads.

pub mod calibration;
