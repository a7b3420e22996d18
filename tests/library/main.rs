//! The tests that call the library directly, in one test binary (one link,
//! one pool of threads): `cargo test --test library` runs them, `cargo test
//! --test library recording::` one module. Each module is one part of the
//! library; the helpers they share are in `tests/support/` (as for the
//! binary's tests in `tests/cli/`).

#[path = "../support/cli.rs"]
mod cli;
#[path = "../support/mcap_bytes.rs"]
mod mcap_bytes;

/// No import circles between the top-level modules of `src/`.
mod architecture;
/// `design` against the thesis' appendix matrices.
mod design_appendix;
/// The shipped calibrations are what `design` writes today.
mod design_calibrations;
/// The firmware pipelines on small drives: fixed point, plain, twin.
mod firmware_pipelines;
/// The minimal inputs of past fuzzer crashes, replayed.
mod fuzz_regressions;
/// IQmath semantics against an i128 reference.
mod iq_properties;
/// The vehicle plant (chapter 4): drivetrain, tyre, driver.
mod plant_model;
/// The MCAP recording format and its validating reader.
mod recording;
/// The road-load reading of §5.2.6 (top speed, loss split).
mod road_load;
/// The shipped scenarios synthesise.
mod scenarios;
/// The cycle scheduler and budget.
mod scheduler;
/// The simulated sensors (Hall, quadrature, wheel speed, accelerometer).
mod sensors;
/// The traction-loss detector (§7.4.2).
mod traction;
