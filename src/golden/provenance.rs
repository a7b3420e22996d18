//! What a golden trace was made from (golden header schema 3, issue 16 item
//! 4), and the causes `check` names when a case fails: the recording, a
//! calibration entry, the firmware code, or the cost table.
//!
//! A trace records its recording's content hash (since schema 2) and, since
//! schema 3, [`MadeFrom`]: the calibration file's name with every entry's
//! raw integers (so the entry that changed can be named, old raw and new),
//! the firmware code version (`build.rs`: FNV-1a over the sources of
//! `src/firmware`, `src/q` and `src/cpu`) and the cost table's hash. A
//! golden blessed before schema 3 has none of these: its drift is reported
//! as "blessed before drift attribution; re-bless", never as an error.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cpu::CostTable;
use crate::design::calibration::{Calibration, Entry};
use crate::util::fnv::fnv1a;

/// The firmware code version of this build (see `build.rs`).
pub const CODE_VERSION: &str = env!("DRIVEBENCH_CODE_VERSION");

/// The directories whose sources make [`CODE_VERSION`].
pub const CODE_DIRS: &str = "src/firmware, src/q, src/cpu";

/// One calibration entry's raw integers, as the firmware loads them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawEntry {
    Scalar(i32),
    Matrix(Vec<Vec<i32>>),
}

/// What a schema-3 golden trace was made from, besides its recording.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MadeFrom {
    /// The calibration file's name (e.g. `kf5-thesis.toml`).
    pub calibration_file: String,
    /// Every entry of the calibration, by its dotted name, raw integers.
    pub calibration: BTreeMap<String, RawEntry>,
    /// [`CODE_VERSION`] of the drivebench that blessed it.
    pub code_version: String,
    /// [`cost_table_hash`] of the cost table it was replayed with.
    pub cost_table_hash: String,
}

impl MadeFrom {
    /// What a replay with `cal` (read from `file`) and `costs` is made from.
    pub fn of(cal: &Calibration, file: &Path, costs: &CostTable) -> MadeFrom {
        MadeFrom {
            calibration_file: file
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            calibration: raw_entries(cal),
            code_version: CODE_VERSION.to_string(),
            cost_table_hash: cost_table_hash(costs),
        }
    }
}

/// Every calibration entry's raw integers, by name.
pub fn raw_entries(cal: &Calibration) -> BTreeMap<String, RawEntry> {
    cal.entries()
        .into_iter()
        .map(|(name, e)| {
            let raw = match e {
                Entry::Scalar(s) => RawEntry::Scalar(s.raw),
                Entry::Matrix(m) => RawEntry::Matrix(m.raw.clone()),
            };
            (name, raw)
        })
        .collect()
}

/// The identity of a cost table: FNV-1a 64 of every operation's cycles and
/// the pricing rules, hex.
pub fn cost_table_hash(costs: &CostTable) -> String {
    let mut text = String::new();
    for e in costs.entries() {
        text.push_str(&format!("{:?}={};", e.op, e.cycles));
    }
    text.push_str(&format!("{:?}", costs.pricing()));
    format!("{:016x}", fnv1a(text.bytes()))
}

/// One element of a calibration entry whose raw integer changed.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct EntryChange {
    /// `kf.gain.k[1][1]`, or `units.rpm_per_rad_s` for a scalar.
    pub entry: String,
    /// Absent when the entry is new (or gone) or changed shape.
    pub old_raw: Option<i32>,
    pub new_raw: Option<i32>,
}

/// Why a case failed, as far as its golden header can tell.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Cause {
    /// The recording is not the one the golden was made from: an input
    /// change, not estimator drift.
    Recording {
        recording: String,
        old_hash: String,
        new_hash: String,
    },
    /// Calibration entries changed (every changed element, old and new raw).
    Calibration {
        file: String,
        /// The file the golden was blessed with, when it had another name.
        #[serde(skip_serializing_if = "Option::is_none")]
        old_file: Option<String>,
        changes: Vec<EntryChange>,
    },
    /// The firmware code (src/firmware, src/q, src/cpu) changed.
    Code {
        old_version: String,
        new_version: String,
    },
    /// The cost table changed (moves cycle figures, never states).
    CostTable { old_hash: String, new_hash: String },
    /// The golden predates drift attribution: the cause cannot be named.
    BlessedBeforeAttribution {
        schema: u32,
        /// Its calibration hash differs: the calibration changed, entry
        /// unknown.
        calibration_changed: bool,
    },
    /// Nothing the golden records changed: the drift comes from code
    /// outside the firmware directories (replay, loader, inputs).
    Unknown,
}

/// How many changed entries a cause's heading names before "and N more".
const NAMED_ENTRIES: usize = 4;

impl fmt::Display for Cause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cause::Recording {
                recording,
                old_hash,
                new_hash,
            } => write!(
                f,
                "recording {recording} changed: content hash {old_hash} -> {new_hash} (an input change, not estimator drift)"
            ),
            Cause::Calibration {
                file,
                old_file,
                changes,
            } => {
                let raw = |r: Option<i32>| r.map_or("none".to_string(), |r| r.to_string());
                let file = match old_file {
                    Some(old) => format!("{file}, blessed with {old}"),
                    None => file.clone(),
                };
                match changes.as_slice() {
                    [] => write!(
                        f,
                        "calibration changed ({file}): no raw integer moved, entries were renamed"
                    ),
                    [c] => write!(
                        f,
                        "calibration entry {} changed: raw {} -> {} ({file})",
                        c.entry,
                        raw(c.old_raw),
                        raw(c.new_raw)
                    ),
                    _ => {
                        let named: Vec<String> = changes
                            .iter()
                            .take(NAMED_ENTRIES)
                            .map(|c| {
                                format!("{} raw {} -> {}", c.entry, raw(c.old_raw), raw(c.new_raw))
                            })
                            .collect();
                        write!(
                            f,
                            "{} calibration entries changed ({file}): {}",
                            changes.len(),
                            named.join(", ")
                        )?;
                        let more = changes.len().saturating_sub(NAMED_ENTRIES);
                        if more > 0 {
                            write!(f, " and {more} more")?;
                        }
                        Ok(())
                    }
                }
            }
            Cause::Code {
                old_version,
                new_version,
            } => write!(
                f,
                "firmware code changed ({CODE_DIRS}): version {old_version} -> {new_version}"
            ),
            Cause::CostTable { old_hash, new_hash } => write!(
                f,
                "cost table changed: hash {old_hash} -> {new_hash} (moves cycles, not states)"
            ),
            Cause::BlessedBeforeAttribution {
                schema,
                calibration_changed,
            } => {
                write!(
                    f,
                    "cause unknown: blessed before drift attribution (golden header schema {schema}); re-bless"
                )?;
                if *calibration_changed {
                    write!(f, " (its calibration hash differs: a calibration changed)")?;
                }
                Ok(())
            }
            Cause::Unknown => write!(
                f,
                "nothing the golden records changed (recording, calibration, code in {CODE_DIRS}, cost table): look at golden/tolerances.toml and the replay and loader code"
            ),
        }
    }
}

/// Every element whose raw integer differs between two calibrations'
/// entries, in name order. An entry that is new, gone or changed shape is
/// named whole, with no raw value on the side that has none to compare.
pub fn entry_changes(
    old: &BTreeMap<String, RawEntry>,
    new: &BTreeMap<String, RawEntry>,
) -> Vec<EntryChange> {
    let mut out = Vec::new();
    let names: std::collections::BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    for name in names {
        let (a, b) = (old.get(name), new.get(name));
        match (a, b) {
            (Some(RawEntry::Scalar(x)), Some(RawEntry::Scalar(y))) if x != y => {
                out.push(EntryChange {
                    entry: name.clone(),
                    old_raw: Some(*x),
                    new_raw: Some(*y),
                })
            }
            (Some(RawEntry::Matrix(x)), Some(RawEntry::Matrix(y)))
                if x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.len() == q.len()) =>
            {
                for (i, (rx, ry)) in x.iter().zip(y).enumerate() {
                    for (j, (p, q)) in rx.iter().zip(ry).enumerate() {
                        if p != q {
                            out.push(EntryChange {
                                entry: format!("{name}[{i}][{j}]"),
                                old_raw: Some(*p),
                                new_raw: Some(*q),
                            });
                        }
                    }
                }
            }
            _ if a != b => out.push(EntryChange {
                entry: name.clone(),
                old_raw: None,
                new_raw: None,
            }),
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal(k11: i32) -> BTreeMap<String, RawEntry> {
        BTreeMap::from([
            ("units.x".to_string(), RawEntry::Scalar(7)),
            (
                "kf.gain.k".to_string(),
                RawEntry::Matrix(vec![vec![1, 2], vec![3, k11]]),
            ),
        ])
    }

    #[test]
    fn the_changed_element_is_named_with_both_raw_values() {
        let c = entry_changes(&cal(82066), &cal(82067));
        assert_eq!(
            c,
            [EntryChange {
                entry: "kf.gain.k[1][1]".into(),
                old_raw: Some(82066),
                new_raw: Some(82067)
            }]
        );
        let cause = Cause::Calibration {
            file: "kf5-thesis.toml".into(),
            old_file: None,
            changes: c,
        };
        assert_eq!(
            cause.to_string(),
            "calibration entry kf.gain.k[1][1] changed: raw 82066 -> 82067 (kf5-thesis.toml)"
        );
        assert!(entry_changes(&cal(5), &cal(5)).is_empty());
        let mut shape = cal(5);
        shape.insert("units.x".into(), RawEntry::Matrix(vec![vec![7]]));
        assert_eq!(entry_changes(&cal(5), &shape)[0].entry, "units.x");
    }
}
