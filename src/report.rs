//! Gate reports: a table for people, JSON and JUnit XML for CI.

use std::fmt::Write as _;

use crate::check::{CaseReport, Verdict};

/// The table people read: one line per case, then the drift of each failure.
pub fn table(reports: &[CaseReport]) -> String {
    let mut out = String::new();
    let width = reports
        .iter()
        .map(|r| r.case.len())
        .max()
        .unwrap_or(4)
        .max(4);
    for r in reports {
        let status = match &r.verdict {
            Verdict::Pass { frames, trace_hash } => {
                format!("pass   {frames} frames, trace {trace_hash}")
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
        for c in &d.likely_causes {
            let _ = writeln!(out, "  likely cause: {c}");
        }
    }
    let (pass, fail, error) = counts(reports);
    let _ = writeln!(out, "\n{pass} passed, {fail} failed, {error} errors");
    out
}

/// An error and its causes on one line, as reports and the CLI print it.
pub fn error_chain(e: &dyn std::error::Error) -> String {
    let mut msg = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        let text = s.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
        source = s.source();
    }
    msg
}

fn counts(reports: &[CaseReport]) -> (usize, usize, usize) {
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

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JUnit XML: one test case per corpus case.
pub fn junit(reports: &[CaseReport]) -> String {
    let (pass, fail, error) = counts(reports);
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        out,
        "<testsuites name=\"drivebench\" tests=\"{}\" failures=\"{fail}\" errors=\"{error}\">",
        pass + fail + error
    );
    let _ = writeln!(
        out,
        "  <testsuite name=\"drivebench check\" tests=\"{}\" failures=\"{fail}\" errors=\"{error}\">",
        pass + fail + error
    );
    for r in reports {
        let _ = write!(
            out,
            "    <testcase classname=\"{}\" name=\"{}\"",
            xml_escape(&r.recording),
            xml_escape(&r.pipeline)
        );
        match &r.verdict {
            Verdict::Pass { .. } => out.push_str("/>\n"),
            Verdict::Fail { .. } => {
                let detail = table(std::slice::from_ref(r));
                let first = match &r.verdict {
                    Verdict::Fail { drift: Some(d), .. } => d
                        .fields
                        .first()
                        .map(|f| {
                            format!(
                                "{} drifts from frame {} by up to {} LSB",
                                f.field, f.first_frame, f.max_lsb
                            )
                        })
                        .or_else(|| d.schema.first().cloned())
                        .unwrap_or_default(),
                    _ => "over budget".into(),
                };
                let _ = write!(
                    out,
                    ">\n      <failure message=\"{}\">{}</failure>\n    </testcase>\n",
                    xml_escape(&first),
                    xml_escape(&detail)
                );
            }
            Verdict::Error { message, .. } => {
                let _ = write!(
                    out,
                    ">\n      <error message=\"{}\"/>\n    </testcase>\n",
                    xml_escape(message)
                );
            }
        }
    }
    out.push_str("  </testsuite>\n</testsuites>\n");
    out
}
