//! Comparing a replay with its golden trace: bit-exact by default, with
//! per-field tolerances in LSB or physical units, and a drift account a
//! person can act on — which field, first divergent tick and time, how far
//! in LSB and in units, how many ticks, and the likely cause.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::trace_file::{FieldHeader, StoredTrace, TraceHeader};
use crate::util::config::{self, ConfigError};

/// How far a field may move before it counts as drift.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tolerance {
    /// Raw integer difference.
    Lsb(u64),
    /// Difference of the represented value, in the field's unit.
    Units(f64),
}

/// Per-field tolerances (`golden/tolerances.toml`); fields not listed are
/// bit-exact.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    #[serde(default)]
    pub fields: BTreeMap<String, Tolerance>,
}

impl Tolerances {
    /// Reads a tolerance file.
    pub fn load(file: &Path) -> Result<Tolerances, ConfigError> {
        let t: Tolerances = config::parse_toml(&config::read_text(file)?, file)?;
        let known = crate::firmware::pipeline::all_field_names();
        for name in t.fields.keys() {
            if !known.contains(&name.as_str()) {
                return Err(ConfigError::invalid(
                    file,
                    format!("fields.{name}"),
                    format!(
                        "no pipeline has a state `{name}`; known states: {}",
                        known.join(", ")
                    ),
                ));
            }
        }
        for (name, tol) in &t.fields {
            if let Tolerance::Units(u) = tol {
                config::require_non_negative(file, &format!("fields.{name}.units"), *u)?;
            }
        }
        Ok(t)
    }
}

/// Whether a difference is within a field's tolerance (None: bit-exact).
#[inline]
fn allows(tolerance: Option<&Tolerance>, field: &FieldHeader, diff_lsb: u64) -> bool {
    match tolerance {
        None => diff_lsb == 0,
        Some(Tolerance::Lsb(n)) => diff_lsb <= *n,
        Some(Tolerance::Units(u)) => lsb_to_units(field, diff_lsb) <= *u,
    }
}

fn lsb_to_units(field: &FieldHeader, lsb: u64) -> f64 {
    match field.q() {
        Some(q) => lsb as f64 / (1u64 << q) as f64,
        None => lsb as f64,
    }
}

/// The drift of one field.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FieldDrift {
    pub field: String,
    pub format: String,
    pub unit: String,
    /// First frame outside tolerance, and its time from the start, s.
    pub first_frame: u64,
    pub first_time_s: f64,
    pub golden_at_first: i32,
    pub now_at_first: i32,
    pub max_lsb: u64,
    pub max_units: f64,
    pub rms_lsb: f64,
    pub rms_units: f64,
    /// Frames outside tolerance.
    pub frames_affected: u64,
}

/// Everything that differs between a replay and its golden trace.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Drift {
    pub recording: String,
    pub pipeline: String,
    /// Differences of shape: fields added or removed, formats changed,
    /// frame counts.
    pub schema: Vec<String>,
    /// Header fields that moved with the replay (calibration hash, event
    /// count), one message each (`header_check`).
    pub header: Vec<String>,
    /// Fields outside tolerance, in frame order of their first divergence.
    pub fields: Vec<FieldDrift>,
    /// What probably caused it, when the bench can tell.
    pub likely_causes: Vec<String>,
}

impl Drift {
    /// No drift at all.
    pub fn is_clean(&self) -> bool {
        self.schema.is_empty() && self.header.is_empty() && self.fields.is_empty()
    }
}

/// Compares a fresh replay (`now`, row-major values) with the golden trace.
/// `frame_period_s` converts frames to time.
pub fn compare(
    golden: &StoredTrace,
    now: &TraceHeader,
    now_values: &[i32],
    tolerances: &Tolerances,
    frame_period_s: f64,
) -> Drift {
    compare_values(
        &golden.header,
        Some(&golden.values),
        now,
        now_values,
        tolerances,
        frame_period_s,
    )
}

/// [`compare`] for a golden trace whose fields are the replay's and whose
/// values are too (`trace_file::read_if_same` found them equal without
/// holding them): the same drift, from the headers alone.
pub fn compare_same_values(
    golden: &TraceHeader,
    now: &TraceHeader,
    now_values: &[i32],
    tolerances: &Tolerances,
    frame_period_s: f64,
) -> Drift {
    assert!(
        golden.fields == now.fields && golden.frames == now.frames,
        "compare_same_values: the golden's shape is the replay's"
    );
    compare_values(golden, None, now, now_values, tolerances, frame_period_s)
}

/// `golden_values` None: they are `now_values` (and the fields the same).
fn compare_values(
    g: &TraceHeader,
    golden_values: Option<&[i32]>,
    now: &TraceHeader,
    now_values: &[i32],
    tolerances: &Tolerances,
    frame_period_s: f64,
) -> Drift {
    let mut stream = DriftStream::new(&g.fields, &now.fields, tolerances, frame_period_s);
    let frames = g.frames.min(now.frames) as usize;
    let now_values = &now_values[..frames * now.fields.len()];
    match golden_values {
        Some(gv) => stream.rows(&gv[..frames * g.fields.len()], now_values),
        None => stream.same(now_values),
    }
    stream.finish(g, now)
}

/// One field both traces hold in the same format, compared frame by frame.
#[derive(Debug, Clone)]
struct Compared {
    /// Its column in the golden's rows and in the replay's.
    gj: usize,
    nj: usize,
    field: FieldHeader,
    tolerance: Option<Tolerance>,
    /// A position that wraps by design ([`crate::firmware::kf::WRAPPING_FIELDS`]):
    /// its difference is modular.
    wraps: bool,
    drift: Option<FieldDrift>,
    /// Σ (difference in LSB)² over the frames outside tolerance, in frame
    /// order (the RMS of the report).
    sum_sq: f64,
}

/// The drift of a replay from its golden trace built a block of rows at a
/// time, as the two are read (`check` streaming a long drive): each field's
/// first frame outside tolerance, its largest difference and the frames
/// affected, accumulated in frame order, so that [`DriftStream::finish`]
/// gives the [`Drift`] that [`compare`] gives of the whole traces, bit for
/// bit, holding a few numbers per field whatever the drive's length. The
/// rows passed are those of the frames both traces have (the shorter's).
#[derive(Debug, Clone)]
pub struct DriftStream {
    gw: usize,
    nw: usize,
    fields: Vec<Compared>,
    /// Frames compared so far.
    frames: u64,
    frame_period_s: f64,
}

impl DriftStream {
    /// A comparison of a replay of `now` fields with a golden of `golden`
    /// fields (matched by name; a field of another format is a schema
    /// difference, not compared).
    pub fn new(
        golden: &[FieldHeader],
        now: &[FieldHeader],
        tolerances: &Tolerances,
        frame_period_s: f64,
    ) -> DriftStream {
        let fields = now
            .iter()
            .enumerate()
            .filter_map(|(nj, nf)| {
                let gj = golden.iter().position(|f| f.name == nf.name)?;
                (golden[gj].format == nf.format).then(|| Compared {
                    gj,
                    nj,
                    field: nf.clone(),
                    tolerance: tolerances.fields.get(&nf.name).copied(),
                    wraps: crate::firmware::kf::WRAPPING_FIELDS.contains(&nf.name.as_str()),
                    drift: None,
                    sum_sq: 0.0,
                })
            })
            .collect();
        DriftStream {
            gw: golden.len(),
            nw: now.len(),
            fields,
            frames: 0,
            frame_period_s,
        }
    }

    /// Frames compared so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The next frames: the golden's rows and the replay's (row-major,
    /// each of its own fields), as many of each.
    pub fn rows(&mut self, golden: &[i32], now: &[i32]) {
        let n = now.len() / self.nw.max(1);
        assert_eq!(
            golden.len(),
            n * self.gw,
            "DriftStream::rows: as many golden rows as the replay's"
        );
        self.compare(Some(golden), now, n);
    }

    /// The next frames, the golden's the same as the replay's `now` (the
    /// fields the same): a drift only where a tolerance refuses even 0 LSB.
    pub fn same(&mut self, now: &[i32]) {
        assert_eq!(self.gw, self.nw, "DriftStream::same: the same fields");
        let n = now.len() / self.nw.max(1);
        self.compare(None, now, n);
    }

    fn compare(&mut self, golden: Option<&[i32]>, now: &[i32], n: usize) {
        let (gw, nw, k0) = (self.gw, self.nw, self.frames);
        for c in &mut self.fields {
            // identical values: within any tolerance that allows 0 (every
            // one a tolerance file can give)
            if golden.is_none() && allows(c.tolerance.as_ref(), &c.field, 0) {
                continue;
            }
            let golden = golden.unwrap_or(now);
            for i in 0..n {
                let (a, b) = (golden[i * gw + c.gj], now[i * nw + c.nj]);
                let lsb = if c.wraps {
                    u64::from(a.wrapping_sub(b).unsigned_abs())
                } else {
                    (a as i64 - b as i64).unsigned_abs()
                };
                if allows(c.tolerance.as_ref(), &c.field, lsb) {
                    continue;
                }
                let k = k0 + i as u64;
                let e = c.drift.get_or_insert_with(|| FieldDrift {
                    field: c.field.name.clone(),
                    format: c.field.format.clone(),
                    unit: c.field.unit.clone(),
                    first_frame: k,
                    first_time_s: crate::replay::frame_time_s(k as usize, self.frame_period_s),
                    golden_at_first: a,
                    now_at_first: b,
                    max_lsb: 0,
                    max_units: 0.0,
                    rms_lsb: 0.0,
                    rms_units: 0.0,
                    frames_affected: 0,
                });
                e.max_lsb = e.max_lsb.max(lsb);
                e.frames_affected += 1;
                c.sum_sq += (lsb as f64).powi(2);
            }
        }
        self.frames += n as u64;
    }

    /// The drift of the golden `g` and the replay `now` (their headers:
    /// shape, calibration, events) over the frames passed.
    pub fn finish(self, g: &TraceHeader, now: &TraceHeader) -> Drift {
        let mut drift = Drift {
            recording: now.recording.clone(),
            pipeline: now.pipeline.clone(),
            schema: Vec::new(),
            header: Vec::new(),
            fields: Vec::new(),
            likely_causes: Vec::new(),
        };
        if g.frames != now.frames {
            drift.schema.push(format!(
                "golden has {} frames, the replay {}",
                g.frames, now.frames
            ));
        }
        for f in &g.fields {
            if !now.fields.iter().any(|n| n.name == f.name) {
                drift.schema.push(format!(
                    "field `{}` is in golden but no longer replayed",
                    f.name
                ));
            }
        }
        for nf in &now.fields {
            match g.fields.iter().find(|f| f.name == nf.name) {
                None => drift
                    .schema
                    .push(format!("field `{}` is new: not in golden", nf.name)),
                Some(gf) if gf.format != nf.format => drift.schema.push(format!(
                    "field `{}` changed format: {} in golden, {} now",
                    nf.name, gf.format, nf.format
                )),
                Some(_) => {}
            }
        }
        for c in self.fields {
            if let Some(mut e) = c.drift {
                e.max_units = lsb_to_units(&c.field, e.max_lsb);
                e.rms_lsb = (c.sum_sq / e.frames_affected as f64).sqrt();
                e.rms_units = lsb_to_units(&c.field, 1) * e.rms_lsb;
                drift.fields.push(e);
            }
        }
        drift.fields.sort_by_key(|f| f.first_frame);
        drift.likely_causes = likely_causes(g, now, &drift);
        drift
    }
}

fn likely_causes(g: &TraceHeader, now: &TraceHeader, drift: &Drift) -> Vec<String> {
    let mut causes = Vec::new();
    if g.calibration_hash != now.calibration_hash {
        causes.push("the calibration changed (its raw integers hash differently)".into());
    }
    if g.events != now.events {
        causes.push(format!(
            "overflow/saturation events changed: {} in golden, {} now",
            g.events, now.events
        ));
    }
    let first = drift.fields.first().map(|f| f.first_frame);
    if let Some(first) = first {
        for (flag, what) in [
            (
                "backlash",
                "a contact/backlash mode switch (6.26) happened at a different tick",
            ),
            (
                "mass_selected",
                "the RLS selected its mass at a different tick",
            ),
        ] {
            if let Some(f) = drift.fields.iter().find(|f| f.field == flag) {
                if f.first_frame <= first + 1 {
                    causes.push(format!(
                        "{what}: frame {} (golden {}, now {})",
                        f.first_frame, f.golden_at_first, f.now_at_first
                    ));
                }
            }
        }
        if first == 0 && causes.is_empty() {
            causes.push(
                "it differs from the first tick: initial state, constants or input quantisation"
                    .into(),
            );
        }
    }
    causes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::golden::trace_file::trace_hash;

    fn header(values: &[i32], fields: &[(&str, &str)]) -> TraceHeader {
        TraceHeader {
            schema: crate::golden::trace_file::TRACE_SCHEMA,
            recording: "r".into(),
            recording_hash: "h".into(),
            pipeline: "kf5".into(),
            frames: (values.len() / fields.len()) as u64,
            fields: fields
                .iter()
                .map(|(n, f)| FieldHeader {
                    name: n.to_string(),
                    format: f.to_string(),
                    unit: "rpm".into(),
                })
                .collect(),
            trace_hash: trace_hash(values),
            calibration_hash: "c".into(),
            events: 0,
            made_from: None,
        }
    }

    const FIELDS: &[(&str, &str)] = &[("v_v", "I14Q18"), ("backlash", "flag")];

    #[test]
    fn one_lsb_is_drift_with_its_first_tick() {
        let golden: Vec<i32> = (0..20).collect();
        let mut now = golden.clone();
        now[14] += 1; // frame 7, v_v
        now[16] -= 3; // frame 8, v_v
        let g = StoredTrace {
            header: header(&golden, FIELDS),
            values: golden.clone(),
        };
        let d = compare(
            &g,
            &header(&now, FIELDS),
            &now,
            &Tolerances::default(),
            0.001,
        );
        assert!(!d.is_clean());
        assert_eq!(d.fields.len(), 1);
        let f = &d.fields[0];
        assert_eq!(
            (
                f.field.as_str(),
                f.first_frame,
                f.max_lsb,
                f.frames_affected
            ),
            ("v_v", 7, 3, 2)
        );
        // frame 7 holds the estimate for 8 ms (`replay::frame_time_s`)
        assert!((f.first_time_s - 0.008).abs() < 1e-12);
        assert!((f.max_units - 3.0 / 262144.0).abs() < 1e-15);
        // identical traces are clean
        let same = compare(&g, &g.header, &golden, &Tolerances::default(), 0.001);
        assert!(same.is_clean(), "{same:?}");
        // and the drift from the headers alone is the same drift
        let mut moved = g.header.clone();
        moved.calibration_hash = "other".into();
        moved.events = 3;
        for (now, t) in [
            (&g.header, Tolerances::default()),
            (&moved, Tolerances::default()),
            (&moved, {
                // a tolerance no file can give: even 0 LSB is outside it
                let mut t = Tolerances::default();
                t.fields.insert("v_v".into(), Tolerance::Units(-1.0));
                t
            }),
        ] {
            assert_eq!(
                compare_same_values(&g.header, now, &golden, &t, 0.001),
                compare(&g, now, &golden, &t, 0.001)
            );
        }
    }

    /// A position that wraps by design differs by its modular difference:
    /// 3 LSB across the wrap are 3 LSB, not 2³² − 3; a field that does
    /// not wrap keeps its whole difference.
    #[test]
    fn a_wrapping_position_differs_the_shorter_way_round() {
        let fields = &[("d_v", "I14Q18"), ("v_v", "I14Q18")];
        let golden = vec![0, 0, i32::MAX - 1, i32::MAX - 1];
        let now = vec![0, 0, i32::MIN + 1, i32::MIN + 1];
        let g = StoredTrace {
            header: header(&golden, fields),
            values: golden.clone(),
        };
        let d = compare(
            &g,
            &header(&now, fields),
            &now,
            &Tolerances::default(),
            0.001,
        );
        let lsb = |name: &str| {
            d.fields
                .iter()
                .find(|f| f.field == name)
                .map(|f| (f.first_frame, f.max_lsb))
        };
        assert_eq!(lsb("d_v"), Some((1, 3)));
        assert_eq!(lsb("v_v"), Some((1, (1u64 << 32) - 3)));
    }

    /// The drift built block by block is the whole traces' drift, whatever
    /// the blocks' length, with each field's first frame, largest
    /// difference and frames affected those a plain walk over every frame
    /// finds, differences placed at, around and across block boundaries.
    #[test]
    fn the_drift_streamed_in_blocks_is_the_whole_traces() {
        let fields: &[(&str, &str)] = &[
            ("v_v", "I14Q18"),
            ("backlash", "flag"),
            ("f_load", "I14Q18"),
        ];
        let (w, frames) = (fields.len(), 5000usize);
        let golden: Vec<i32> = (0..frames * w)
            .map(|i| (i as i32 * 7919) % 4001 - 2000)
            .collect();
        let mut now = golden.clone();
        // v_v: first at 1023, worst at 2048 (a block's first frame)
        for (k, d) in [
            (1023usize, 2),
            (1024, -1),
            (2047, 5),
            (2048, -40),
            (4999, 3),
        ] {
            now[k * w] += d;
        }
        // f_load: only across the end of one block and the start of the next
        for k in 4094..4099 {
            now[k * w + 2] -= k as i32 - 4090;
        }
        let mut t = Tolerances::default();
        t.fields.insert("v_v".into(), Tolerance::Lsb(1));
        let (g, n) = (header(&golden, fields), header(&now, fields));
        let whole = compare(
            &StoredTrace {
                header: g.clone(),
                values: golden.clone(),
            },
            &n,
            &now,
            &t,
            0.001,
        );
        for block in [1usize, 7, 1024, 2048, 4096, frames] {
            let mut s = DriftStream::new(&g.fields, &n.fields, &t, 0.001);
            for (a, b) in golden.chunks(block * w).zip(now.chunks(block * w)) {
                if a == b {
                    s.same(b);
                } else {
                    s.rows(a, b);
                }
            }
            assert_eq!(s.frames(), frames as u64);
            assert_eq!(s.finish(&g, &n), whole, "blocks of {block}");
        }
        // a plain walk: first frame, largest difference, frames outside
        let walk = |j: usize, allowed: u64| {
            let d: Vec<(usize, u64)> = (0..frames)
                .map(|k| {
                    (
                        k,
                        (golden[k * w + j] as i64 - now[k * w + j] as i64).unsigned_abs(),
                    )
                })
                .filter(|&(_, d)| d > allowed)
                .collect();
            (
                d[0].0 as u64,
                d.iter().map(|x| x.1).max().unwrap(),
                d.len() as u64,
            )
        };
        let got = |name: &str| {
            let f = whole.fields.iter().find(|f| f.field == name).unwrap();
            (f.first_frame, f.max_lsb, f.frames_affected)
        };
        assert_eq!(got("v_v"), walk(0, 1));
        assert_eq!(got("v_v"), (1023, 40, 4));
        assert_eq!(got("f_load"), walk(2, 0));
        assert_eq!(got("f_load"), (4094, 8, 5));
        assert_eq!(whole.fields.len(), 2);
    }

    #[test]
    fn tolerances_in_lsb_and_units() {
        let golden: Vec<i32> = vec![0; 20];
        let mut now = golden.clone();
        now[0] = 2;
        let g = StoredTrace {
            header: header(&golden, FIELDS),
            values: golden.clone(),
        };
        let mut t = Tolerances::default();
        t.fields.insert("v_v".into(), Tolerance::Lsb(2));
        assert!(compare(&g, &header(&now, FIELDS), &now, &t, 0.001).is_clean());
        t.fields.insert("v_v".into(), Tolerance::Units(1e-6));
        assert!(!compare(&g, &header(&now, FIELDS), &now, &t, 0.001).is_clean());
    }

    #[test]
    fn mode_switch_is_named_as_the_likely_cause() {
        let golden: Vec<i32> = vec![0; 20];
        let mut now = golden.clone();
        now[11] = 1; // backlash flag at frame 5
        now[12] = 9; // v_v at frame 6
        let g = StoredTrace {
            header: header(&golden, FIELDS),
            values: golden.clone(),
        };
        let d = compare(
            &g,
            &header(&now, FIELDS),
            &now,
            &Tolerances::default(),
            0.001,
        );
        assert!(
            d.likely_causes
                .iter()
                .any(|c| c.contains("mode switch") && c.contains("frame 5")),
            "{d:?}"
        );
    }

    #[test]
    fn schema_changes_are_reported() {
        let golden: Vec<i32> = vec![0; 20];
        let g = StoredTrace {
            header: header(&golden, FIELDS),
            values: golden.clone(),
        };
        let other: Vec<i32> = vec![0; 10];
        let d = compare(
            &g,
            &header(&other, &[("v_v", "I14Q18")]),
            &other,
            &Tolerances::default(),
            0.001,
        );
        assert!(d.schema.iter().any(|s| s.contains("backlash")), "{d:?}");
    }
}
