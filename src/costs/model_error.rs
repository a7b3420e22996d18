//! Which build a figure is priced for, and how far the model is known to be
//! off for it: from a fit to on-target measurements (`costs --fit`, the
//! leave-one-out error), or against the thesis' measured 22 µs (§6.3.6,
//! `data/c28x_validation.toml`). `profile` and `check --budget` print it
//! beside their cycles.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cpu::{Build, BuildTerms};
use crate::util::config;

pub const SHIPPED_VALIDATION_TOML: &str = include_str!("../../data/c28x_validation.toml");

/// One on-target measurement and the model's prices for it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Validation {
    pub pipeline: String,
    pub measured_cycles: f64,
    pub source: String,
    /// Corpus mean priced per named build.
    pub priced: BTreeMap<String, f64>,
}

/// The shipped validation: the thesis' 22 µs.
pub fn thesis_22us() -> Validation {
    let mut all: BTreeMap<String, Validation> = config::parse_toml(
        SHIPPED_VALIDATION_TOML,
        Path::new("data/c28x_validation.toml"),
    )
    .expect("the shipped validation file is valid (tested)");
    all.remove("thesis_22us").expect("shipped")
}

/// The build a figure is priced for and the model's known error there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PricedAs {
    /// `firmware`, `thesis-c`, `thesis`, `fitted` or `custom`.
    pub build: String,
    pub description: String,
    /// The model's known error, % (model − measured) / measured, RMS for a
    /// fit; `None` when no measurement of this build is known.
    pub known_error_percent: Option<f64>,
    /// Where the error comes from, or why none is known.
    pub error_basis: String,
}

impl PricedAs {
    /// `build` priced with `terms` (a fitted file's `[fit]` when its
    /// `[build]` is this build).
    pub fn of(build: Build, terms: &BuildTerms) -> PricedAs {
        if let (Some(fit), Some(fitted)) = (&terms.fit, terms.build) {
            if fitted == build {
                return PricedAs {
                    build: "fitted".into(),
                    description: fit.description.clone(),
                    known_error_percent: fit.loo_rms_percent,
                    error_basis: match (fit.loo_rms_percent, fit.loo_rms_cycles) {
                        (Some(p), Some(c)) => format!(
                            "leave-one-out prediction error RMS {p:.1} % ({c:.1} cycles) over the {} measurements of {}",
                            fit.measurements, fit.measurements_file
                        ),
                        _ => format!(
                            "fitted to {} measurements of {}; no leave-one-out error (too few to leave one out)",
                            fit.measurements, fit.measurements_file
                        ),
                    },
                };
            }
        }
        let Some((name, description)) = build.named() else {
            return PricedAs {
                build: "custom".into(),
                description: format!("{build:?}"),
                known_error_percent: None,
                error_basis: "no on-target measurement of this build is known; fit one with `drivebench costs --fit`".into(),
            };
        };
        let v = thesis_22us();
        let compared = name != "firmware";
        let priced = v.priced.get(name).copied().filter(|_| compared);
        PricedAs {
            build: name.into(),
            description: description.into(),
            known_error_percent: priced.map(|p| 100.0 * (p - v.measured_cycles) / v.measured_cycles),
            error_basis: match priced {
                Some(p) => format!(
                    "against the one on-target figure, the thesis' ~22 µs = {:.0} cycles for {} (§6.3.6), this build prices the corpus at {p:.0}: read its cycles as lower bounds until fitted to measurements (`costs --fit`)",
                    v.measured_cycles, v.pipeline
                ),
                None => "unknown: drivebench's own firmware has no on-target measurement (the thesis' 22 µs is of its own C build); fit one with `drivebench costs --fit`".into(),
            },
        }
    }
}

impl fmt::Display for PricedAs {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "priced as build `{}`: {}", self.build, self.description)?;
        match self.known_error_percent {
            Some(e) if self.build == "fitted" => {
                write!(f, "model error ±{e:.1} % (RMS): {}", self.error_basis)
            }
            Some(e) => write!(f, "model error {e:+.0} %: {}", self.error_basis),
            None => write!(f, "model error {}", self.error_basis),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_validation_names_every_named_build() {
        let v = thesis_22us();
        assert_eq!(v.measured_cycles, 2200.0);
        for (name, _, _) in Build::NAMED {
            assert!(v.priced.contains_key(name), "{name}");
        }
        let terms = BuildTerms::shipped();
        assert_eq!(
            PricedAs::of(Build::FIRMWARE, &terms).known_error_percent,
            None
        );
        let e = PricedAs::of(Build::THESIS_C, &terms)
            .known_error_percent
            .unwrap();
        assert!((-60.0..-50.0).contains(&e), "{e}");
    }
}
