//! drivebench: a deterministic replay and regression bench for the
//! vehicle-speed and mass estimators of an EV motor controller, emulating the
//! fixed-point firmware of a 100 MHz TMS320F2811 (IQmath, no FPU) bit for bit,
//! with a modelled cycle cost for every operation.
//!
//! The crate has two worlds, and the boundary between them is its main
//! design decision (only calibrations cross it inwards, only state frames
//! outwards):
//! - the **firmware world** — [`q`], [`cpu`] and `firmware`: IQ integers
//!   only, every operation charged to the cycle ledger, no allocation in the
//!   tick path;
//! - the **host world** — everything else: vehicle plant, offline design,
//!   recordings, golden files, reports, the CLI; f64 and files.
//!
//! The algorithms, parameters and scenarios are those of D. Hodgson's thesis
//! on EV drivability (Newcastle University / Sevcon); doc comments cite its
//! sections and equations.

pub mod calibration;
pub mod check;
pub mod cli;
pub mod corpus;
pub mod costs;
pub mod cpu;
pub mod design;
pub mod firmware;
pub mod golden;
pub mod import;
pub mod q;
pub mod recording;
pub mod replay;
pub mod report;
pub mod session;
pub mod summary;
pub mod synth;
pub mod twin;
pub mod util;
pub mod vehicle;
