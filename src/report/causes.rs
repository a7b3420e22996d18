//! Drift grouped by cause (issue 15 item 2): one block per set of causes
//! the golden headers tell (`golden::provenance`), with how many cases it
//! moved per pipeline and their first divergence grouped by state; a
//! one-LSB calibration change over the whole corpus reads in a few lines.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use crate::check::{CaseReport, Verdict};
use crate::golden::provenance::Cause;

/// Case names shown per line before "and N more".
const NAMED_CASES: usize = 3;
/// First-divergence lines per block before "and N more states".
const STATE_LINES: usize = 6;
/// Error lines `check` prints before "and N more errors".
const ERROR_LINES: usize = 10;

/// The heading of cases that failed with nothing changed since bless: over
/// the cycle budget as they were blessed.
const NO_CHANGE: &str =
    "over the cycle budget, with nothing changed since bless (the budget gate is stricter than bless)";

/// Cases whose first divergence is in one state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FirstDivergence {
    /// The state (field) that diverged first, or `(schema)` / `(header)`
    /// when no state value moved.
    pub state: String,
    /// Indices into the reports, in report order.
    #[serde(skip)]
    pub cases: Vec<usize>,
    /// The case names.
    pub case_names: Vec<String>,
    pub first_frame: u64,
    pub last_frame: u64,
}

/// The cases that share one set of causes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CauseGroup {
    /// What changed since bless, in the order of [`crate::golden::header_check::attribute`].
    pub causes: Vec<Cause>,
    /// The heading lines, one per cause.
    pub summary: Vec<String>,
    /// Indices into the reports, in report order.
    #[serde(skip)]
    pub cases: Vec<usize>,
    pub case_names: Vec<String>,
    /// Cases per pipeline.
    pub per_pipeline: BTreeMap<String, usize>,
    /// States first diverging, most cases first.
    pub first_divergence: Vec<FirstDivergence>,
    /// The cases over the cycle budget.
    pub over_budget: Vec<String>,
}

/// The state a failing case diverged in first, and at which frame.
pub fn first_state(r: &CaseReport) -> Option<(String, u64)> {
    let Verdict::Fail { drift: Some(d), .. } = &r.verdict else {
        return None;
    };
    match d.fields.first() {
        Some(f) => Some((f.field.clone(), f.first_frame)),
        None if !d.schema.is_empty() => Some(("(schema)".into(), 0)),
        None => Some(("(header)".into(), 0)),
    }
}

/// Failing cases and changed recordings grouped by their causes, in order
/// of each group's first case.
pub fn group(reports: &[CaseReport]) -> Vec<CauseGroup> {
    let mut groups: Vec<CauseGroup> = Vec::new();
    for (i, r) in reports.iter().enumerate() {
        let failed = matches!(r.verdict, Verdict::Fail { .. });
        if r.causes.is_empty() && !failed || matches!(r.verdict, Verdict::Pass { .. }) {
            continue;
        }
        let g = match groups.iter_mut().position(|g| g.causes == r.causes) {
            Some(k) => &mut groups[k],
            None => {
                groups.push(CauseGroup {
                    causes: r.causes.clone(),
                    summary: if r.causes.is_empty() {
                        vec![NO_CHANGE.to_string()]
                    } else {
                        r.causes.iter().map(|c| c.to_string()).collect()
                    },
                    cases: Vec::new(),
                    case_names: Vec::new(),
                    per_pipeline: BTreeMap::new(),
                    first_divergence: Vec::new(),
                    over_budget: Vec::new(),
                });
                groups.last_mut().expect("just pushed")
            }
        };
        g.cases.push(i);
        g.case_names.push(r.case.clone());
        *g.per_pipeline.entry(r.pipeline.clone()).or_default() += 1;
        if let Verdict::Fail {
            budget: Some(b), ..
        } = &r.verdict
        {
            if b.over {
                g.over_budget.push(r.case.clone());
            }
        }
        if let Some((state, frame)) = first_state(r) {
            match g.first_divergence.iter_mut().find(|d| d.state == state) {
                Some(d) => {
                    d.cases.push(i);
                    d.case_names.push(r.case.clone());
                    d.first_frame = d.first_frame.min(frame);
                    d.last_frame = d.last_frame.max(frame);
                }
                None => g.first_divergence.push(FirstDivergence {
                    state,
                    cases: vec![i],
                    case_names: vec![r.case.clone()],
                    first_frame: frame,
                    last_frame: frame,
                }),
            }
        }
    }
    for g in &mut groups {
        // most cases first; ties by the state's first appearance (stable)
        g.first_divergence
            .sort_by_key(|d| std::cmp::Reverse(d.cases.len()));
    }
    groups
}

/// `a/kf5 @25, b/kf5 @31 and 9 more`.
fn some_cases(names: &[String], frame_of: impl Fn(usize) -> Option<u64>) -> String {
    let shown: Vec<String> = names
        .iter()
        .take(NAMED_CASES)
        .enumerate()
        .map(|(k, n)| match frame_of(k) {
            Some(f) => format!("{n} @{f}"),
            None => n.clone(),
        })
        .collect();
    let mut s = shown.join(", ");
    if names.len() > NAMED_CASES {
        let _ = write!(s, " and {} more", names.len() - NAMED_CASES);
    }
    s
}

fn plural(n: usize, one: &str) -> String {
    if n == 1 {
        format!("{n} {one}")
    } else {
        format!("{n} {one}s")
    }
}

/// The cause blocks, then (with `errors`) the cases that could not be
/// checked, at most [`ERROR_LINES`] of them; each part ends with a blank
/// line.
pub fn summary(reports: &[CaseReport], errors: bool) -> String {
    let mut out = String::new();
    for g in group(reports) {
        for line in &g.summary {
            let _ = writeln!(out, "{line}");
        }
        let pipelines: Vec<String> = g
            .per_pipeline
            .iter()
            .map(|(p, n)| format!("{p} {n}"))
            .collect();
        let changed = g.causes.iter().find_map(|c| match c {
            Cause::Recording { recording, .. } => Some(recording.as_str()),
            _ => None,
        });
        if let Some(rec) = changed {
            let _ = writeln!(
                out,
                "  {} not checked ({}): restore recordings/{rec}.mcap (or the scenario an entry synthesised at check time is made from), or if the new one is meant: drivebench bless {rec} --accept --recording-changed\n",
                plural(g.cases.len(), "case"),
                pipelines.join(", "),
            );
            continue;
        }
        let _ = write!(
            out,
            "  moved {} ({})",
            plural(g.cases.len(), "case"),
            pipelines.join(", ")
        );
        if g.first_divergence.is_empty() {
            out.push('\n');
        } else {
            out.push_str("; first divergence:\n");
        }
        let width = g
            .first_divergence
            .iter()
            .take(STATE_LINES)
            .map(|d| d.state.len())
            .max()
            .unwrap_or(0);
        for d in g.first_divergence.iter().take(STATE_LINES) {
            let frames = if d.first_frame == d.last_frame {
                format!("frame {}", d.first_frame)
            } else {
                format!("frames {}..{}", d.first_frame, d.last_frame)
            };
            let names = some_cases(&d.case_names, |k| {
                first_state(&reports[d.cases[k]]).map(|(_, f)| f)
            });
            let _ = writeln!(
                out,
                "    {:<width$}  {} at {frames}: {names}",
                d.state,
                plural(d.cases.len(), "case"),
            );
        }
        if g.first_divergence.len() > STATE_LINES {
            let rest: usize = g.first_divergence[STATE_LINES..]
                .iter()
                .map(|d| d.cases.len())
                .sum();
            let _ = writeln!(
                out,
                "    and {} more states ({})",
                g.first_divergence.len() - STATE_LINES,
                plural(rest, "case")
            );
        }
        if !g.over_budget.is_empty() {
            let _ = writeln!(
                out,
                "    over the cycle budget  {}: {}",
                plural(g.over_budget.len(), "case"),
                some_cases(&g.over_budget, |_| None)
            );
        }
        out.push('\n');
    }
    if errors {
        let failed: Vec<&CaseReport> = reports
            .iter()
            .filter(|r| matches!(r.verdict, Verdict::Error { .. }) && r.causes.is_empty())
            .collect();
        let width = failed.iter().map(|r| r.case.len()).max().unwrap_or(0);
        for r in failed.iter().take(ERROR_LINES) {
            if let Verdict::Error { message, .. } = &r.verdict {
                let _ = writeln!(out, "{:<width$}  ERROR  {message}", r.case);
            }
        }
        if failed.len() > ERROR_LINES {
            let _ = writeln!(
                out,
                "and {} more errors: --details, or the JSON report",
                failed.len() - ERROR_LINES
            );
        }
        if !failed.is_empty() {
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::check::BudgetVerdict;
    use crate::golden::compare::{Drift, FieldDrift};
    use crate::golden::provenance::EntryChange;

    fn report(case: &str, verdict: Verdict, causes: Vec<Cause>) -> CaseReport {
        let (recording, pipeline) = case.split_once('/').unwrap();
        CaseReport {
            case: case.into(),
            recording: recording.into(),
            pipeline: pipeline.into(),
            verdict,
            causes,
            seconds: 0.0,
        }
    }

    fn drifted(state: &str, frame: u64) -> Verdict {
        let field = FieldDrift {
            field: state.into(),
            format: "I14Q18".into(),
            unit: "rpm".into(),
            first_frame: frame,
            first_time_s: (frame + 1) as f64 * 1e-3,
            golden_at_first: 0,
            now_at_first: 1,
            max_lsb: 1,
            max_units: 0.0,
            rms_lsb: 1.0,
            rms_units: 0.0,
            frames_affected: 1,
        };
        let drift = Drift {
            recording: String::new(),
            pipeline: String::new(),
            schema: Vec::new(),
            header: Vec::new(),
            fields: vec![field],
            likely_causes: Vec::new(),
        };
        Verdict::Fail {
            drift: Some(drift),
            budget: None,
        }
    }

    #[test]
    fn cases_group_by_their_causes_and_first_state() {
        let cal = vec![Cause::Calibration {
            file: "kf5-thesis.toml".into(),
            old_file: None,
            changes: vec![EntryChange {
                entry: "kf.gain.k[1][1]".into(),
                old_raw: Some(1),
                new_raw: Some(2),
            }],
        }];
        let over = Verdict::Fail {
            drift: None,
            budget: Some(BudgetVerdict {
                mean_cycles: 2300.0,
                max_cycles: 2600,
                worst_frame: 7,
                budget_cycles: 2200,
                over: true,
            }),
        };
        let pass = Verdict::Pass {
            frames: 1,
            trace_hash: "h".into(),
            budget: None,
        };
        let reports = [
            report("a/kf5", drifted("omega_m", 30), cal.clone()),
            report("a/kf4", pass, Vec::new()),
            report("b/kf5", drifted("omega_m", 12), cal.clone()),
            report("b/kf5-rls", drifted("v_v", 40), cal.clone()),
            report("c/kf6", over, Vec::new()),
        ];
        let g = group(&reports);
        assert_eq!(g.len(), 2, "{g:?}");
        assert_eq!(g[0].cases, [0, 2, 3]);
        assert_eq!(g[0].first_divergence[0].state, "omega_m");
        assert_eq!(
            (
                g[0].first_divergence[0].first_frame,
                g[0].first_divergence[0].last_frame
            ),
            (12, 30)
        );
        assert_eq!(g[1].summary, [NO_CHANGE]);
        assert_eq!(g[1].over_budget, ["c/kf6"]);
        let text = summary(&reports, true);
        assert!(
            text.contains("moved 3 cases (kf5 2, kf5-rls 1); first divergence:\n")
                && text.contains("omega_m  2 cases at frames 12..30: a/kf5 @30, b/kf5 @12\n")
                && text.contains("v_v      1 case at frame 40: b/kf5-rls @40\n")
                && text.contains("over the cycle budget  1 case: c/kf6\n"),
            "{text}"
        );
    }
}
