//! The calibration crossing into the firmware world: a calibration file
//! (its schema is `design::calibration`, written by `design`) copied into a
//! pipeline's constants by the [`loader`], raw integers only.

pub mod loader;
