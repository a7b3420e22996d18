//! A golden trace's header checked field by field against the replay that
//! should reproduce it (issue 11): every field that disagrees is its own
//! mismatch, classed by what it means and what fixes it.
//!
//! - The recording's content hash: the recording file changed since bless.
//!   That is an input problem, not estimator drift; bless cannot fix it.
//! - Schema, recording name, pipeline, field names, formats and units, frame
//!   count: the golden file is stale or misplaced; `bless` rewrites it.
//! - Calibration hash and event count: the estimator's inputs or behaviour
//!   changed; drift, reviewed like any other.
//!
//! A schema-2 golden (before `made_from`) is trusted: it gates as before,
//! and only the attribution of its drift is unknown (`provenance`).

use std::path::Path;

use super::provenance::{entry_changes, Cause};
use super::trace_file::{TraceHeader, OLDEST_TRUSTED_SCHEMA, TRACE_SCHEMA};

/// What a mismatch means.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// The recording is not the one the golden was made from.
    Input,
    /// The golden file is stale or misplaced: `bless` rewrites it.
    Golden,
    /// The replay changed: drift.
    Drift,
}

/// One header field of a golden that disagrees with the replay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mismatch {
    pub class: Class,
    /// The header field, e.g. `fields.v_v.unit`.
    pub field: String,
    /// What the golden file says.
    pub golden: String,
    /// What the replay has (what the golden should say).
    pub run: String,
}

impl Mismatch {
    /// The message a person acts on: the golden file, the field, found
    /// against expected, and the fix. `recording_file` is the recording
    /// replayed, `synthesised` whether it is a drive synthesised from its
    /// scenario at check time (never committed, so not a file to restore).
    pub fn message(
        &self,
        golden_file: &Path,
        recording_file: &Path,
        recording: &str,
        synthesised: bool,
    ) -> String {
        let (file, field, found, expected) =
            (golden_file.display(), &self.field, &self.golden, &self.run);
        match self.class {
            Class::Input => {
                // a drive synthesised from its scenario at check time is
                // never committed: what changed is its scenario or the
                // synthesis (plant, driver, sensors), not a file to restore
                let restore = if synthesised {
                    "the drive is synthesised from its scenario at check time, so its scenario or the synthesis (plant, driver, sensors) changed: restore those".to_string()
                } else {
                    format!("restore the recording (e.g. `git checkout -- {}`)", recording_file.display())
                };
                format!(
                    "{file}: recording changed since bless: {} hashes to {expected}, the golden was made from {found} (header `{field}`); this is an input problem, not estimator drift: {restore}, or if the new recording is meant, review its replay and run `drivebench bless {recording} --accept --recording-changed`",
                    recording_file.display()
                )
            }
            Class::Golden => format!(
                "{file}: header `{field}` is {found}, the replay expects {expected}: run `drivebench bless {recording} --accept` after review"
            ),
            Class::Drift => format!(
                "{file}: header `{field}` is {found}, the replay has {expected}: review the change and run `drivebench bless {recording} --accept`"
            ),
        }
    }
}

/// Every field of `golden` that disagrees with `run`, in header order.
pub fn mismatches(golden: &TraceHeader, run: &TraceHeader) -> Vec<Mismatch> {
    use Class::{Drift, Golden, Input};
    let mut out = Vec::new();
    let mut differ = |class: Class, field: &str, g: String, r: String| {
        if g != r {
            out.push(Mismatch {
                class,
                field: field.to_string(),
                golden: g,
                run: r,
            });
        }
    };
    let names = |h: &TraceHeader| {
        let names: Vec<&str> = h.fields.iter().map(|f| f.name.as_str()).collect();
        format!("[{}]", names.join(","))
    };
    // a schema-2 golden still gates: it only lacks what attributes drift
    let trusted = (OLDEST_TRUSTED_SCHEMA..=TRACE_SCHEMA).contains(&golden.schema);
    differ(
        Golden,
        "schema",
        golden.schema.to_string(),
        if trusted { golden.schema } else { TRACE_SCHEMA }.to_string(),
    );
    differ(
        Golden,
        "recording",
        golden.recording.clone(),
        run.recording.clone(),
    );
    // schema 1 had no recording hash: nothing to compare, the schema says so
    if !golden.recording_hash.is_empty() {
        differ(
            Input,
            "recording_hash",
            golden.recording_hash.clone(),
            run.recording_hash.clone(),
        );
    }
    differ(
        Golden,
        "pipeline",
        golden.pipeline.clone(),
        run.pipeline.clone(),
    );
    differ(
        Golden,
        "frames",
        golden.frames.to_string(),
        run.frames.to_string(),
    );
    differ(Golden, "fields", names(golden), names(run));
    if names(golden) == names(run) {
        for (g, r) in golden.fields.iter().zip(&run.fields) {
            let key = |what: &str| format!("fields.{}.{what}", g.name);
            differ(Golden, &key("format"), g.format.clone(), r.format.clone());
            differ(
                Golden,
                &key("unit"),
                format!("`{}`", g.unit),
                format!("`{}`", r.unit),
            );
        }
    }
    differ(
        Drift,
        "calibration_hash",
        golden.calibration_hash.clone(),
        run.calibration_hash.clone(),
    );
    differ(
        Drift,
        "events",
        golden.events.to_string(),
        run.events.to_string(),
    );
    out
}

/// The causes a golden header and a replay's header tell apart, in the
/// order a reviewer asks: input, calibration, code, cost table. Empty only
/// when the headers agree on everything recorded.
pub fn attribute(golden: &TraceHeader, run: &TraceHeader) -> Vec<Cause> {
    let mut causes = Vec::new();
    if !golden.recording_hash.is_empty() && golden.recording_hash != run.recording_hash {
        causes.push(Cause::Recording {
            recording: run.recording.clone(),
            old_hash: golden.recording_hash.clone(),
            new_hash: run.recording_hash.clone(),
        });
    }
    let (Some(g), Some(r)) = (&golden.made_from, &run.made_from) else {
        causes.push(Cause::BlessedBeforeAttribution {
            schema: golden.schema,
            calibration_changed: golden.calibration_hash != run.calibration_hash,
        });
        return causes;
    };
    let changes = entry_changes(&g.calibration, &r.calibration);
    let renamed = g.calibration_file != r.calibration_file;
    if !changes.is_empty() || (renamed && golden.calibration_hash != run.calibration_hash) {
        causes.push(Cause::Calibration {
            file: r.calibration_file.clone(),
            old_file: renamed.then(|| g.calibration_file.clone()),
            changes,
        });
    }
    if g.code_version != r.code_version {
        causes.push(Cause::Code {
            old_version: g.code_version.clone(),
            new_version: r.code_version.clone(),
        });
    }
    if g.cost_table_hash != r.cost_table_hash {
        causes.push(Cause::CostTable {
            old_hash: g.cost_table_hash.clone(),
            new_hash: r.cost_table_hash.clone(),
        });
    }
    if causes.is_empty() {
        causes.push(Cause::Unknown);
    }
    causes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::golden::trace_file::FieldHeader;

    fn header() -> TraceHeader {
        TraceHeader {
            schema: TRACE_SCHEMA,
            recording: "r".into(),
            recording_hash: "aa".into(),
            pipeline: "kf5".into(),
            frames: 10,
            fields: vec![FieldHeader {
                name: "v_v".into(),
                format: "I14Q18".into(),
                unit: "rpm".into(),
            }],
            trace_hash: "t".into(),
            calibration_hash: "c".into(),
            events: 0,
            made_from: None,
        }
    }

    #[test]
    fn every_field_is_its_own_mismatch() {
        let run = header();
        assert!(mismatches(&run, &run).is_empty());
        let mut two = header();
        two.schema = 2;
        assert!(mismatches(&two, &run).is_empty(), "schema 2 still gates");
        let mut g = header();
        g.schema = 1;
        g.recording_hash = "bb".into();
        g.fields[0].unit = "m/s".into();
        g.events = 3;
        let m = mismatches(&g, &run);
        let fields: Vec<(&str, Class)> = m.iter().map(|m| (m.field.as_str(), m.class)).collect();
        assert_eq!(
            fields,
            [
                ("schema", Class::Golden),
                ("recording_hash", Class::Input),
                ("fields.v_v.unit", Class::Golden),
                ("events", Class::Drift)
            ]
        );
        let msg = m[1].message(Path::new("g.dbtrace"), Path::new("r.mcap"), "r", false);
        assert!(
            msg.contains("g.dbtrace")
                && msg.contains("recording changed since bless")
                && msg.contains("not estimator drift")
                && msg.contains("git checkout -- r.mcap"),
            "{msg}"
        );
        let cached = Path::new("/corpus/target/drivebench-synth/0123/r.mcap");
        let msg = m[1].message(Path::new("g.dbtrace"), cached, "r", true);
        assert!(
            msg.contains("its scenario or the synthesis") && !msg.contains("git checkout"),
            "{msg}"
        );
    }
}
