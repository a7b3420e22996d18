//! The calibration entries the pipelines load, derived from their blocks'
//! declarations ([`super::block`]): what a calibration file of each model
//! holds, in file order.

use super::block::{in_calibration_order, Constant};
use super::pipeline::{Filter, PipelineKind};

/// Every constant the pipelines on `filter` load: the calibration of model
/// `filter`, in file order.
pub fn entries_of(filter: Filter) -> Vec<&'static Constant> {
    let all: Vec<&'static Constant> = PipelineKind::ALL
        .iter()
        .filter(|p| p.filter() == filter)
        .flat_map(|p| p.blocks().iter().flat_map(|b| b.all_constants()))
        .collect();
    in_calibration_order(&all)
}

/// Every constant any pipeline loads, in file order.
pub fn all_entries() -> Vec<&'static Constant> {
    let all: Vec<&'static Constant> = Filter::ALL.iter().flat_map(|f| entries_of(*f)).collect();
    in_calibration_order(&all)
}

/// The declaration of calibration entry `entry`, if a block loads it.
pub fn declaration(entry: &str) -> Option<&'static Constant> {
    all_entries().into_iter().find(|c| c.entry == entry)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::block::SECTIONS;

    /// Every section a block declares is one the calibration writes, and
    /// no two blocks declare one entry differently.
    #[test]
    fn declarations_are_consistent() {
        let mut seen: Vec<&Constant> = Vec::new();
        for p in PipelineKind::ALL {
            for b in p.blocks() {
                for c in b.all_constants() {
                    assert!(SECTIONS.contains(&c.section()), "{}", c.entry);
                    assert!(!c.equation.is_empty(), "{}", c.entry);
                    if let Some(o) = seen.iter().find(|o| o.entry == c.entry) {
                        assert_eq!(*o, c, "{}", c.entry);
                    }
                    seen.push(c);
                }
            }
        }
    }
}
