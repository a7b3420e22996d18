//! The C28x cost table: cycles of each operation the firmware charges, loaded
//! from a data file (`data/c28x_costs.toml`) in which every entry states its
//! source or, where nothing is published, its reasoning (TI's IQmath v1.4
//! benchmark headers, the C28x workshop and SPRU430 for the instruction
//! cycles).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::pricing::Pricing;
use crate::util::config::{self, ConfigError};

/// The shipped cost table, compiled in.
pub const SHIPPED_COSTS_TOML: &str = include_str!("../../data/c28x_costs.toml");

macro_rules! ops {
    ($($variant:ident => $key:literal: $doc:literal,)*) => {
        /// An operation with a cycle cost. The key is its name in the cost
        /// table file.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum Op {
            $(#[doc = $doc] $variant,)*
        }

        impl Op {
            /// Every operation, in index order.
            pub const ALL: &'static [Op] = &[$(Op::$variant,)*];
            /// Number of operations.
            pub const COUNT: usize = Op::ALL.len();

            /// The key in the cost table file.
            pub const fn key(self) -> &'static str {
                match self {
                    $(Op::$variant => $key,)*
                }
            }
        }
    };
}

ops! {
    IqMpy => "iq_mpy": "`_IQmpy` inlined (IMPYL/QMPYL/LSL64).",
    IqRmpy => "iq_rmpy": "`_IQrmpy`, called.",
    IqRsmpy => "iq_rsmpy": "`_IQrsmpy`, called, Q >= 16.",
    IqRsmpyLowQ => "iq_rsmpy_low_q": "`_IQrsmpy`, called, Q <= 15.",
    IqDiv => "iq_div": "`_IQdiv`, called.",
    IqDivByZero => "iq_div_by_zero": "`_IQdiv` with Den = 0 (early exit).",
    IqSqrt => "iq_sqrt": "`_IQsqrt`, called.",
    IqMpyI32 => "iq_mpy_i32": "`_IQmpyI32` (C long product).",
    IqMpyI32Int => "iq_mpy_i32_int": "`_IQmpyI32int`, called.",
    QConvert => "q_convert": "Conversion between Q formats (one shift).",
    IqSat => "iq_sat": "`_IQsat` (MAXL/MINL).",
    IqAbs => "iq_abs": "`_IQabs` (ABS ACC).",
    Load => "load": "32-bit load from data RAM.",
    Store => "store": "32-bit store to data RAM.",
    Add => "add": "32-bit add or subtract.",
    Negate => "negate": "32-bit negate.",
    Compare => "compare": "32-bit compare.",
    BranchTaken => "branch_taken": "Conditional branch, taken.",
    BranchNotTaken => "branch_not_taken": "Conditional branch, not taken.",
    Call => "call": "Function call (LCR).",
    Return => "return": "Function return (LRETR).",
    TableLookup => "table_lookup": "Indexed table read.",
    LoopIteration => "loop_iteration": "One loop back-edge (counter and branch).",
}

impl Op {
    /// Dense index for cost and counter arrays.
    #[inline(always)]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The operation named `key` in the cost table file.
    pub fn from_key(key: &str) -> Option<Op> {
        Op::ALL.iter().copied().find(|op| op.key() == key)
    }
}

/// Whether a cost is TI's published figure, follows from published figures,
/// or is this project's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Basis {
    Published,
    Derived,
    Estimate,
}

impl Basis {
    pub const fn name(self) -> &'static str {
        match self {
            Basis::Published => "published",
            Basis::Derived => "derived",
            Basis::Estimate => "estimate",
        }
    }
}

/// One entry as written in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileEntry {
    cycles: i64,
    basis: Basis,
    source: String,
}

/// One entry of a loaded cost table.
#[derive(Debug, Clone, PartialEq)]
pub struct CostEntry {
    pub op: Op,
    pub cycles: u32,
    pub basis: Basis,
    pub source: String,
}

/// A validated cost table: one entry for every [`Op`], cycles indexed by op.
#[derive(Debug, Clone, PartialEq)]
pub struct CostTable {
    cycles: [u32; Op::COUNT],
    entries: Vec<CostEntry>,
    pricing: Pricing,
}

impl CostTable {
    /// The shipped table (`data/c28x_costs.toml`).
    pub fn shipped() -> CostTable {
        CostTable::from_toml_str(SHIPPED_COSTS_TOML, Path::new("data/c28x_costs.toml"))
            .expect("the shipped cost table is valid (tested)")
    }

    /// Reads and validates a cost table file.
    pub fn load(file: &Path) -> Result<CostTable, ConfigError> {
        CostTable::from_toml_str(&config::read_text(file)?, file)
    }

    /// Parses and validates; `file` labels errors. Every operation must have
    /// an entry with cycles ≥ 0 and a non-empty source; unknown entries are
    /// errors too (a misspelt key would otherwise leave its op unpriced).
    pub fn from_toml_str(text: &str, file: &Path) -> Result<CostTable, ConfigError> {
        let raw: BTreeMap<String, FileEntry> = config::parse_toml(text, file)?;
        for key in raw.keys() {
            if Op::from_key(key).is_none() {
                let known: Vec<&str> = Op::ALL.iter().map(|op| op.key()).collect();
                return Err(ConfigError::invalid(
                    file,
                    key.clone(),
                    format!("unknown operation (known: {})", known.join(", ")),
                ));
            }
        }
        let mut cycles = [0u32; Op::COUNT];
        let mut entries = Vec::with_capacity(Op::COUNT);
        for &op in Op::ALL {
            let entry = raw.get(op.key()).ok_or_else(|| {
                ConfigError::invalid(
                    file,
                    op.key(),
                    "missing entry: every operation needs a cost",
                )
            })?;
            let c = u32::try_from(entry.cycles).map_err(|_| {
                ConfigError::invalid(
                    file,
                    format!("{}.cycles", op.key()),
                    format!(
                        "must be a whole number of cycles >= 0, got {}",
                        entry.cycles
                    ),
                )
            })?;
            if entry.source.trim().is_empty() {
                return Err(ConfigError::invalid(
                    file,
                    format!("{}.source", op.key()),
                    "every cost needs its source or reasoning",
                ));
            }
            cycles[op.index()] = c;
            entries.push(CostEntry {
                op,
                cycles: c,
                basis: entry.basis,
                source: entry.source.trim().to_string(),
            });
        }
        Ok(CostTable {
            cycles,
            entries,
            pricing: Pricing::default(),
        })
    }

    /// Cycles of one operation.
    #[inline(always)]
    pub fn cycles(&self, op: Op) -> u32 {
        self.cycles[op.index()]
    }

    /// The cycles of every op, indexed by [`Op::index`].
    pub fn as_array(&self) -> &[u32; Op::COUNT] {
        &self.cycles
    }

    /// The entries, in [`Op::ALL`] order.
    /// The entries as the file gives them (before any build's terms).
    pub fn entries(&self) -> &[CostEntry] {
        &self.entries
    }

    /// What the CPU applies beyond per-operation cycles (see
    /// [`CostTable::priced`]).
    pub fn pricing(&self) -> Pricing {
        self.pricing
    }

    pub(crate) fn with_pricing(&self, cycles: [u32; Op::COUNT], pricing: Pricing) -> CostTable {
        CostTable {
            cycles,
            entries: self.entries.clone(),
            pricing,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_table_has_every_op_with_a_source() {
        let t = CostTable::shipped();
        assert_eq!(t.entries().len(), Op::COUNT);
        assert!(t.entries().iter().all(|e| e.source.len() > 20));
        // TI's published figures: the benchmark headers of IQNdiv.asm and
        // IQNsqrt.asm (IQmath v1.4, tables in 0-wait SARAM)
        assert_eq!(t.cycles(Op::IqDiv), 62);
        assert_eq!(t.cycles(Op::IqDivByZero), 22);
        assert_eq!(t.cycles(Op::IqSqrt), 65);
        assert_eq!(t.cycles(Op::IqRsmpy), 20);
        // the inlined multiply-add sequence of the workshop is 7 cycles
        assert_eq!(
            t.cycles(Op::IqMpy) + t.cycles(Op::Add) + t.cycles(Op::Store),
            7
        );
    }

    fn without(key: &str) -> String {
        let mut out = String::new();
        let mut skipping = false;
        for line in SHIPPED_COSTS_TOML.lines() {
            if line.starts_with('[') {
                skipping = line == format!("[{key}]");
            }
            if !skipping {
                out.push_str(line);
                out.push('\n');
            }
        }
        out
    }

    #[test]
    fn a_missing_entry_is_named() {
        let err = CostTable::from_toml_str(&without("iq_sqrt"), Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("c.toml") && err.contains("iq_sqrt") && err.contains("missing"),
            "{err}"
        );
    }

    #[test]
    fn a_negative_entry_is_named() {
        let text = SHIPPED_COSTS_TOML.replace("cycles = 62", "cycles = -62");
        let err = CostTable::from_toml_str(&text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("iq_div.cycles") && err.contains("-62"),
            "{err}"
        );
    }

    #[test]
    fn an_unknown_entry_is_named() {
        let text = format!(
            "{SHIPPED_COSTS_TOML}\n[iq_mpyy]\ncycles = 1\nbasis = \"estimate\"\nsource = \"x\"\n"
        );
        let err = CostTable::from_toml_str(&text, Path::new("c.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("iq_mpyy") && err.contains("unknown"), "{err}");
    }
}
