//! The corpus manifest (`golden/manifest.toml`): which recordings are golden
//! tests, through which pipelines, with which calibrations; and where each
//! entry's files live.
//!
//! ```toml
//! [calibrations]            # per pipeline; these are the defaults
//! kf5 = "calibrations/kf5-thesis.toml"
//!
//! [[entry]]
//! recording = "speed-1000rpm-0kg"      # recordings/speed-1000rpm-0kg.mcap
//! pipelines = ["kf5", "kf5-rls", "kf4", "kf6"]
//!
//! [[entry]]
//! recording = "ece15_urban"            # no stored MCAP: synthesised from
//! scenario = "scenarios/ece15_urban.toml"  # this at check time
//! pipelines = ["kf5", "kf5-rls", "kf4", "kf6"]
//! ```

pub mod add;
pub mod remove;
pub mod synthesised;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::firmware::pipeline::{Filter, PipelineKind};
use crate::util::config::{self, ConfigError};

/// The manifest's path under the repository root.
pub const MANIFEST: &str = "golden/manifest.toml";

/// One recording and the pipelines it gates.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Entry {
    pub recording: String,
    /// A scenario file (relative to the root) the recording is synthesised
    /// from at check time instead of being stored ([`synthesised`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scenario: Option<String>,
    pub pipelines: Vec<String>,
    /// Why this recording's traces may wrap (`allow_wraps = "reason"`):
    /// without it, `bless` and `add --accept` refuse a trace with a wrap
    /// event, which a range analysis says cannot happen (`docs/ranges.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub allow_wraps: Option<String>,
}

/// The manifest file.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Per pipeline; absent (not an empty table) when all are the defaults.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub calibrations: BTreeMap<String, String>,
    #[serde(default, rename = "entry")]
    pub entries: Vec<Entry>,
}

/// One unit of gating work: a recording through one pipeline.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Case {
    pub recording: String,
    pub pipeline: PipelineKind,
}

impl Case {
    /// `NAME/PIPELINE`, as reports name it.
    pub fn id(&self) -> String {
        format!("{}/{}", self.recording, self.pipeline)
    }
}

/// The default calibration of a pipeline.
pub fn default_calibration(kind: PipelineKind) -> &'static str {
    match kind.filter() {
        Filter::Kf5 => "calibrations/kf5-thesis.toml",
        Filter::Kf4 => "calibrations/kf4-thesis.toml",
        Filter::Kf6 => "calibrations/kf6-thesis.toml",
    }
}

/// A checked-out corpus: its root directory and manifest.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Corpus {
    pub root: PathBuf,
    pub manifest: Manifest,
}

impl Corpus {
    /// Refuses a trace with `wraps` wrap events unless `recording`'s entry
    /// allows them, with a reason.
    pub fn wraps_allowed(&self, recording: &str, case: &str, wraps: u64) -> Result<(), String> {
        let reason = self
            .manifest
            .entries
            .iter()
            .find(|e| e.recording == recording)
            .and_then(|e| e.allow_wraps.as_deref());
        match (wraps, reason) {
            (0, _) | (_, Some(_)) => Ok(()),
            (n, None) => Err(format!(
                "{case}: {n} wrap events; a golden trace must not bless a wrap (see docs/ranges.md) unless {MANIFEST} gives its entry `allow_wraps = \"reason\"`"
            )),
        }
    }

    /// Reads `root/golden/manifest.toml`; a pipeline name that does not
    /// exist, an entry with no pipeline or a recording listed twice is an
    /// error naming it.
    pub fn open(root: &Path) -> Result<Corpus, ConfigError> {
        let file = root.join(MANIFEST);
        let manifest: Manifest = config::parse_toml(&config::read_text(&file)?, &file)?;
        let mut seen = std::collections::BTreeSet::new();
        for (i, e) in manifest.entries.iter().enumerate() {
            if !seen.insert(&e.recording) {
                return Err(ConfigError::invalid(
                    &file,
                    format!("entry[{i}].recording"),
                    format!("`{}` is listed twice", e.recording),
                ));
            }
            if e.pipelines.is_empty() {
                return Err(ConfigError::invalid(
                    &file,
                    format!("entry[{i}].pipelines"),
                    format!(
                        "`{}` lists no pipeline: nothing to check; list at least one of {}",
                        e.recording,
                        PipelineKind::ALL.map(PipelineKind::name).join(", ")
                    ),
                ));
            }
            if e.allow_wraps
                .as_deref()
                .is_some_and(|r| r.trim().is_empty())
            {
                return Err(ConfigError::invalid(
                    &file,
                    format!("entry[{i}].allow_wraps"),
                    "an allowance needs its reason: `allow_wraps = \"why\"`".to_string(),
                ));
            }
            if let Some(sc) = &e.scenario {
                let stored = root
                    .join("recordings")
                    .join(format!("{}.mcap", e.recording));
                if !root.join(sc).is_file() {
                    return Err(ConfigError::invalid(
                        &file,
                        format!("entry[{i}].scenario"),
                        format!("`{sc}`: no such scenario file under {}", root.display()),
                    ));
                }
                if stored.exists() {
                    return Err(ConfigError::invalid(
                        &file,
                        format!("entry[{i}].scenario"),
                        format!(
                            "`{}` is synthesised from `{sc}` but {} exists too: which one is gated? Remove one",
                            e.recording,
                            stored.display()
                        ),
                    ));
                }
            }
            for p in &e.pipelines {
                PipelineKind::parse(p)
                    .map_err(|m| ConfigError::invalid(&file, format!("entry[{i}].pipelines"), m))?;
            }
        }
        for p in manifest.calibrations.keys() {
            PipelineKind::parse(p).map_err(|m| ConfigError::invalid(&file, "calibrations", m))?;
        }
        Ok(Corpus {
            root: root.to_path_buf(),
            manifest,
        })
    }

    /// Every case, in manifest order.
    pub fn cases(&self) -> Vec<Case> {
        self.manifest
            .entries
            .iter()
            .flat_map(|e| {
                e.pipelines.iter().map(move |p| Case {
                    recording: e.recording.clone(),
                    pipeline: PipelineKind::parse(p).expect("checked on open"),
                })
            })
            .collect()
    }

    /// Every case, in manifest order; a manifest without one is an error
    /// (nothing to check is not a pass).
    pub fn require_cases(&self) -> Result<Vec<Case>, ConfigError> {
        let cases = self.cases();
        if cases.is_empty() {
            return Err(ConfigError::invalid(
                &self.root.join(MANIFEST),
                "entry",
                "the manifest lists no entry: nothing to check; add a recording with `drivebench add`",
            ));
        }
        Ok(cases)
    }

    /// The stored recording file of entry `name`: `recordings/NAME.mcap`
    /// (which an entry synthesised from a scenario does not have).
    pub fn stored_recording_path(&self, name: &str) -> PathBuf {
        self.root.join("recordings").join(format!("{name}.mcap"))
    }

    /// The recording file of entry `name`: the stored one, or for an entry
    /// with a `scenario`, the one synthesised from it (made now unless
    /// cached, [`synthesised::recording`]).
    pub fn recording_path(&self, name: &str) -> Result<PathBuf, ConfigError> {
        let scenario = self
            .manifest
            .entries
            .iter()
            .find(|e| e.recording == name)
            .and_then(|e| e.scenario.as_deref());
        match scenario {
            None => Ok(self.stored_recording_path(name)),
            Some(sc) => synthesised::recording(&self.root, name, &self.root.join(sc)),
        }
    }

    /// The calibration a pipeline uses here.
    pub fn calibration_path(&self, kind: PipelineKind) -> PathBuf {
        let rel = self
            .manifest
            .calibrations
            .get(kind.name())
            .map(String::as_str)
            .unwrap_or(default_calibration(kind));
        self.root.join(rel)
    }

    /// The golden trace of a case.
    pub fn trace_path(&self, case: &Case) -> PathBuf {
        self.root
            .join("golden")
            .join(&case.recording)
            .join(format!("{}.dbtrace", case.pipeline))
    }

    /// The tolerance file, if any.
    pub fn tolerances_path(&self) -> PathBuf {
        self.root.join("golden/tolerances.toml")
    }

    /// Writes the manifest back, atomically.
    pub fn save(&self) -> std::io::Result<()> {
        let text = toml::to_string(&self.manifest).map_err(std::io::Error::other)?;
        let header = "# The golden corpus: each entry replays recordings/RECORDING.mcap through\n# each pipeline and gates it against golden/RECORDING/PIPELINE.dbtrace.\n\n";
        crate::util::atomic_file::write_atomic(
            &self.root.join(MANIFEST),
            format!("{header}{text}").as_bytes(),
        )
    }
}

/// Shard `k` of `n` (1-based): every `n`-th case from the `k`-th. Shards
/// partition the cases: each is in exactly one.
pub fn shard<T: Clone>(items: &[T], k: usize, n: usize) -> Vec<T> {
    items.iter().skip(k - 1).step_by(n).cloned().collect()
}

/// Parses `K/N` with 1 ≤ K ≤ N.
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("`{s}` is not a shard: write K/N with 1 <= K <= N, e.g. 2/4");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

/// Whether `name` matches the glob `pattern` (`*` any run of characters,
/// `?` one character).
pub fn glob_match(pattern: &str, name: &str) -> bool {
    fn go(p: &[char], n: &[char]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some('*'), _) => go(&p[1..], n) || (!n.is_empty() && go(p, &n[1..])),
            (Some('?'), Some(_)) => go(&p[1..], &n[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &n[1..]),
            _ => false,
        }
    }
    let p: Vec<char> = pattern.chars().collect();
    let n: Vec<char> = name.chars().collect();
    go(&p, &n)
}

/// The cases `patterns` select, in manifest order; all when none. A pattern
/// is a recording name (`NAME`: each of its pipelines) or a case
/// (`NAME/PIPELINE`), either with `*` and `?` globs (`*/kf4`,
/// `speed_*`). A pattern matching no case is an error naming it.
pub fn select_cases(cases: Vec<Case>, patterns: &[String]) -> Result<Vec<Case>, String> {
    if patterns.is_empty() {
        return Ok(cases);
    }
    let hit = |p: &str, c: &Case| {
        if p.contains('/') {
            glob_match(p, &c.id())
        } else {
            glob_match(p, &c.recording)
        }
    };
    for p in patterns {
        if !cases.iter().any(|c| hit(p, c)) {
            return Err(format!(
                "`{p}` selects no case of {}: give a recording name, NAME/PIPELINE or a glob such as `*/kf4` (add a recording with `drivebench add`)",
                MANIFEST
            ));
        }
    }
    Ok(cases
        .into_iter()
        .filter(|c| patterns.iter().any(|p| hit(p, c)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn globs_match_runs_and_single_characters() {
        assert!(glob_match("*/kf4", "coastdown/kf4"));
        assert!(!glob_match("*/kf4", "coastdown/kf5"));
        assert!(glob_match("speed_*", "speed_1000rpm_0kg"));
        assert!(glob_match("kf?", "kf6"));
        assert!(!glob_match("kf?", "kf5-rls"));
        assert!(glob_match("coastdown", "coastdown"));
        assert!(!glob_match("coast", "coastdown"));
    }

    #[test]
    fn cases_are_selected_by_name_case_or_glob_and_a_miss_is_an_error() {
        let case = |r: &str, p| Case {
            recording: r.into(),
            pipeline: p,
        };
        let all = vec![
            case("a", PipelineKind::Kf5),
            case("a", PipelineKind::Kf4),
            case("b", PipelineKind::Kf4),
        ];
        let ids = |pats: &[&str]| -> Vec<String> {
            let pats: Vec<String> = pats.iter().map(|s| s.to_string()).collect();
            select_cases(all.clone(), &pats)
                .unwrap()
                .iter()
                .map(Case::id)
                .collect()
        };
        assert_eq!(ids(&[]), ["a/kf5", "a/kf4", "b/kf4"]);
        assert_eq!(ids(&["a"]), ["a/kf5", "a/kf4"]);
        assert_eq!(ids(&["*/kf4"]), ["a/kf4", "b/kf4"]);
        assert_eq!(ids(&["b", "a/kf5"]), ["a/kf5", "b/kf4"]);
        let e = select_cases(all.clone(), &["c*".to_string()]).unwrap_err();
        assert!(e.contains("`c*` selects no case"), "{e}");
    }

    #[test]
    fn a_wrapping_trace_needs_an_allowance_with_a_reason() {
        let entry = |allow: Option<&str>| Entry {
            recording: "r".into(),
            scenario: None,
            pipelines: vec!["kf4".into()],
            allow_wraps: allow.map(str::to_string),
        };
        let corpus = |e: Entry| Corpus {
            root: PathBuf::from("."),
            manifest: Manifest {
                entries: vec![e],
                ..Manifest::default()
            },
        };
        let strict = corpus(entry(None));
        assert_eq!(strict.wraps_allowed("r", "r/kf4", 0), Ok(()));
        let err = strict.wraps_allowed("r", "r/kf4", 3).unwrap_err();
        assert!(
            err.contains("r/kf4: 3 wrap events") && err.contains("allow_wraps"),
            "{err}"
        );
        let allowed = corpus(entry(Some("a field log of the old firmware")));
        assert_eq!(allowed.wraps_allowed("r", "r/kf4", 3), Ok(()));
    }

    #[test]
    fn shards_partition_exactly() {
        let items: Vec<usize> = (0..23).collect();
        for n in 1..=6 {
            let mut all: Vec<usize> = (1..=n).flat_map(|k| shard(&items, k, n)).collect();
            all.sort();
            assert_eq!(all, items, "n = {n}");
        }
        assert_eq!(parse_shard("2/4"), Ok((2, 4)));
        assert!(
            parse_shard("0/4").is_err() && parse_shard("5/4").is_err() && parse_shard("x").is_err()
        );
    }
}
