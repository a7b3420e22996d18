//! Gate reports: for people, the drift grouped by cause (`causes`) and the
//! per-case table; for CI, versioned JSON (`json`), JUnit XML, and HTML pages
//! with plots (`html`).

use std::fmt::Write as _;

use crate::check::{CaseReport, Verdict};

pub mod causes;
pub mod html;
pub mod json;
mod plot;

/// The per-case table and the totals, as `bless` shows what would change.
pub fn table(reports: &[CaseReport]) -> String {
    let mut out = details(reports);
    let (pass, fail, error) = counts(reports);
    let _ = writeln!(out, "\n{pass} passed, {fail} failed, {error} errors");
    out
}

/// What `check` prints: one block per cause (`causes::summary`), then the
/// totals; the per-case table first with `details`.
pub fn check_text(reports: &[CaseReport], details: bool) -> String {
    let mut out = String::new();
    if details {
        out.push_str(&self::details(reports));
        out.push('\n');
    }
    out.push_str(&causes::summary(reports, !details));
    let (pass, fail, error) = counts(reports);
    let _ = writeln!(out, "{pass} passed, {fail} failed, {error} errors");
    if fail > 0 && !details {
        out.push_str("per-case drift tables: --details (and the JSON/HTML reports)\n");
    }
    out
}

/// The per-case table people read: one line per case, then the drift of
/// each failure with its causes.
pub fn details(reports: &[CaseReport]) -> String {
    let mut out = String::new();
    let width = reports
        .iter()
        .map(|r| r.case.len())
        .max()
        .unwrap_or(4)
        .max(4);
    for r in reports {
        let status = match &r.verdict {
            Verdict::Pass {
                frames,
                trace_hash,
                budget,
            } => {
                let cycles = budget.as_ref().map_or(String::new(), |b| {
                    format!(
                        ", mean {:.1} cycles, max {} at frame {}",
                        b.mean_cycles, b.max_cycles, b.worst_frame
                    )
                });
                format!("pass   {frames} frames, trace {trace_hash}{cycles}")
            }
            Verdict::Fail { drift, budget } => {
                let mut parts = Vec::new();
                if let Some(d) = drift {
                    parts.push(format!("{} fields drift", d.fields.len()));
                    if !d.schema.is_empty() {
                        parts.push(format!("{} schema changes", d.schema.len()));
                    }
                    if !d.header.is_empty() {
                        parts.push(format!("{} header changes", d.header.len()));
                    }
                }
                if let Some(b) = budget.as_ref().filter(|b| b.over) {
                    parts.push(format!(
                        "mean {:.1} cycles over the {}-cycle budget",
                        b.mean_cycles, b.budget_cycles
                    ));
                }
                format!("FAIL   {}", parts.join(", "))
            }
            Verdict::Error { message, .. } => format!("ERROR  {message}"),
        };
        let _ = writeln!(out, "{:<width$}  {status}", r.case);
    }
    for r in reports {
        let Verdict::Fail { drift: Some(d), .. } = &r.verdict else {
            continue;
        };
        let _ = writeln!(out, "\ndrift in {}:", r.case);
        for s in &d.schema {
            let _ = writeln!(out, "  schema: {s}");
        }
        if !d.fields.is_empty() {
            let _ = writeln!(
                out,
                "  {:<24} {:>8} {:>10} {:>12} {:>14} {:>10} {:>9}",
                "field", "frame", "time s", "max LSB", "max units", "rms LSB", "frames"
            );
        }
        for f in &d.fields {
            let _ = writeln!(
                out,
                "  {:<24} {:>8} {:>10.3} {:>12} {:>14.6} {:>10.1} {:>9}  {}",
                f.field,
                f.first_frame,
                f.first_time_s,
                f.max_lsb,
                f.max_units,
                f.rms_lsb,
                f.frames_affected,
                f.unit
            );
        }
        // after the states: what moved with them in the header
        for h in &d.header {
            let _ = writeln!(out, "  header: {h}");
        }
        for c in &r.causes {
            let _ = writeln!(out, "  changed since bless: {c}");
        }
        for c in &d.likely_causes {
            let _ = writeln!(out, "  likely cause: {c}");
        }
    }
    out
}

pub use crate::util::error_text::error_chain;

/// Passed, failed and errors.
pub fn counts(reports: &[CaseReport]) -> (usize, usize, usize) {
    let mut c = (0, 0, 0);
    for r in reports {
        match r.verdict {
            Verdict::Pass { .. } => c.0 += 1,
            Verdict::Fail { .. } => c.1 += 1,
            Verdict::Error { .. } => c.2 += 1,
        }
    }
    c
}

pub(crate) fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JUnit XML: one test case per corpus case, with its wall time in
/// seconds (`time`); a failure's message leads with what changed since
/// bless; with the budget gate, every case's cycles in `system-out`.
pub fn junit(reports: &[CaseReport]) -> String {
    let (pass, fail, error) = counts(reports);
    let total: f64 = reports.iter().map(|r| r.seconds).sum();
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        out,
        "<testsuites name=\"drivebench\" tests=\"{}\" failures=\"{fail}\" errors=\"{error}\" time=\"{total:.3}\">",
        pass + fail + error
    );
    let _ = writeln!(
        out,
        "  <testsuite name=\"drivebench check\" tests=\"{}\" failures=\"{fail}\" errors=\"{error}\" time=\"{total:.3}\">",
        pass + fail + error
    );
    for r in reports {
        let _ = writeln!(
            out,
            "    <testcase classname=\"{}\" name=\"{}\" time=\"{:.3}\">",
            xml_escape(&r.recording),
            xml_escape(&r.pipeline),
            r.seconds
        );
        let budget = match &r.verdict {
            Verdict::Pass { budget, .. } | Verdict::Fail { budget, .. } => budget.as_ref(),
            Verdict::Error { .. } => None,
        };
        match &r.verdict {
            Verdict::Pass { .. } => {}
            Verdict::Fail { drift, .. } => {
                let detail = details(std::slice::from_ref(r));
                let first = match drift {
                    Some(d) => d
                        .fields
                        .first()
                        .map(|f| {
                            format!(
                                "{} drifts from frame {} ({:.3} s) by up to {} LSB",
                                f.field, f.first_frame, f.first_time_s, f.max_lsb
                            )
                        })
                        .or_else(|| d.schema.first().cloned())
                        .or_else(|| d.header.first().cloned())
                        .unwrap_or_default(),
                    None => "over budget".into(),
                };
                let cause = r.causes.first().map_or(String::new(), |c| format!("{c}: "));
                let _ = writeln!(
                    out,
                    "      <failure message=\"{}\">{}</failure>",
                    xml_escape(&format!("{cause}{first}")),
                    xml_escape(&detail)
                );
            }
            Verdict::Error { message, .. } => {
                let _ = writeln!(out, "      <error message=\"{}\"/>", xml_escape(message));
            }
        }
        if let Some(b) = budget {
            let _ = writeln!(
                out,
                "      <system-out>mean {:.1} cycles, max {} at frame {}, budget {} cycles per frame</system-out>",
                b.mean_cycles, b.max_cycles, b.worst_frame, b.budget_cycles
            );
        }
        out.push_str("    </testcase>\n");
    }
    out.push_str("  </testsuite>\n</testsuites>\n");
    out
}

/// The cycle figures of every case the budget gate judged, on one line:
/// the range of case means, the worst frame, and how many are over.
pub fn budget_line(reports: &[CaseReport]) -> String {
    let budgets: Vec<(&str, &crate::check::BudgetVerdict)> = reports
        .iter()
        .filter_map(|r| match &r.verdict {
            Verdict::Pass { budget, .. } | Verdict::Fail { budget, .. } => {
                budget.as_ref().map(|b| (r.case.as_str(), b))
            }
            Verdict::Error { .. } => None,
        })
        .collect();
    let Some(worst) = budgets.iter().max_by_key(|(_, b)| b.max_cycles) else {
        return "no case replayed".into();
    };
    let lo = budgets
        .iter()
        .map(|(_, b)| b.mean_cycles)
        .fold(f64::MAX, f64::min);
    let hi = budgets
        .iter()
        .map(|(_, b)| b.mean_cycles)
        .fold(0.0, f64::max);
    let over = budgets.iter().filter(|(_, b)| b.over).count();
    format!(
        "case means {lo:.1}..{hi:.1} cycles, worst frame {} cycles ({} @{}), {over} over",
        worst.1.max_cycles, worst.0, worst.1.worst_frame
    )
}
