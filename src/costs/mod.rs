//! The cycle-cost model against measurements: the thesis' 22 µs per 1 ms
//! iteration (§6.3.6) step by step ([`thesis`]), a fit of the cost table to
//! on-target measurements ([`fit`]), and how far a priced figure is known
//! to be off ([`model_error`]).

pub mod fit;
pub mod model_error;
pub mod thesis;
