//! The firmware world: the thesis' estimators as they run on the DSP. Only IQ
//! numbers, every operation through an [`Arith`](crate::cpu::Arith) (the
//! emulated CPU charges and counts it), no allocation in the tick path.
//! Constants arrive from a calibration as raw Q integers; state frames leave
//! as raw Q integers.

pub mod biquad;
pub mod block;
pub mod entries;
pub mod frame;
pub mod kf;
pub mod linalg;
pub mod mass_correction;
pub mod pipeline;
pub mod rls;
pub mod stiction;
pub mod traction;
