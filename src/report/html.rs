//! HTML reports (issue 16 item 5): `check --html DIR` writes `index.html`
//! (totals, the causes with their cases linked, errors) and one
//! self-contained page per failing case; `replay --html DIR` writes one
//! page. Pages hold inline SVG (`plot`), no script and no external file, so
//! they open from a CI artifact as they are.
//!
//! A case page shows what changed since bless, the drift table, each
//! drifting state (at most [`STATE_PLOTS`]) against golden around its first
//! divergence with the difference in LSB below it, the estimate against the
//! recording's truth where it has one (§6.2.7's comparison), and the
//! frame-cycle histogram against the 2,200-cycle budget (§5.4).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::causes;
use super::plot::{self, Series};
use crate::check::{self, CaseReport, Gate, Verdict};
use crate::corpus::{Case, Corpus};
use crate::cpu::Cpu;
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::firmware::{kf, rls};
use crate::golden::trace_file::{self, FieldHeader};
use crate::replay::drive::TruthSample;
use crate::replay::drive_stream::FrameBlock;
use crate::replay::frame_time_s;
use crate::session::{self, StreamedReplay};

/// Drifting states plotted per page (the table lists them all).
pub const STATE_PLOTS: usize = 6;
/// Frames shown before and after the first divergence.
const BEFORE: usize = 100;
const AFTER: usize = 900;
/// Points per plotted series at most.
const WINDOW_POINTS: usize = 600;
const DRIVE_POINTS: usize = 900;
/// The frame period, s.
const FRAME_S: f64 = 1e-3;

/// An HTML report that could not be made; nothing of it is written.
#[derive(Debug, thiserror::Error)]
pub enum HtmlError {
    #[error("{file}: cannot write the HTML report: {source}")]
    Write {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("HTML report of {case}: {message}")]
    Case { case: String, message: String },
}

fn esc(s: &str) -> String {
    super::xml_escape(s)
}

/// A case's page name: `RECORDING--PIPELINE.html`.
pub fn page_name(r: &CaseReport) -> String {
    format!("{}--{}.html", r.recording, r.pipeline)
}

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;max-width:960px;color:#222}\
h1{font-size:1.4em}h2{font-size:1.1em;margin-top:1.6em}\
.cause{color:#b01010;font-weight:bold}table{border-collapse:collapse;font-size:.85em}\
td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}td:first-child,th:first-child{text-align:left}\
.pass{color:#070}.fail{color:#b01010}.error{color:#a60}pre{background:#f6f6f6;padding:.6em;overflow-x:auto}\
figure{margin:.6em 0}";

fn open_page(out: &mut String, title: &str) {
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>\n",
        esc(title)
    );
}

fn close_page(out: &mut String) {
    out.push_str("</body></html>\n");
}

fn scale(f: &FieldHeader) -> f64 {
    f.q().map_or(1.0, |q| 1.0 / (1u64 << q) as f64)
}

fn figure(out: &mut String, svg: Result<String, String>, case: &str) -> Result<(), HtmlError> {
    let svg = svg.map_err(|message| HtmlError::Case {
        case: case.to_string(),
        message,
    })?;
    let _ = writeln!(out, "<figure>{svg}</figure>");
    Ok(())
}

/// The states plotted against the recording's truth, with what each is
/// and the truth it is plotted against: speeds in rpm, and the selected
/// mass when the pipeline has one.
const AGAINST_TRUTH: [(&str, &str); 3] = [
    (kf::V_V, "vehicle speed at the motor"),
    (kf::OMEGA_M, "motor speed"),
    (rls::SELECTED_MASS.name, "selected mass"),
];

/// Frame `k`'s truth of the `i`th of [`AGAINST_TRUTH`].
fn truth_of(i: usize, t: &TruthSample) -> f64 {
    [t.vehicle_rpm, t.motor_rpm, t.mass_kg][i]
}

/// One plot of a state against truth, its series already decimated.
struct TruthPlot {
    field: &'static str,
    what: &'static str,
    unit: String,
    truth: Vec<(f64, f64)>,
    estimate: Vec<(f64, f64)>,
}

/// The plots of each state against truth.
fn truth_plots(out: &mut String, plots: Vec<TruthPlot>, case: &str) -> Result<(), HtmlError> {
    for p in plots {
        let series = [
            Series {
                name: "truth".into(),
                points: p.truth,
                color: plot::TRUTH,
                width: 3,
            },
            Series {
                name: format!("{} (fixed point)", p.field),
                points: p.estimate,
                color: plot::ESTIMATE,
                width: 1,
            },
        ];
        let title = format!("{}: {} against truth", p.what, p.field);
        figure(
            out,
            plot::lines(&title, "time, s", &p.unit, &series, None),
            case,
        )?;
    }
    Ok(())
}

/// Each state of [`AGAINST_TRUTH`] the trace has against its truth; none
/// when the recording has no truth channels.
fn against_truth(est: &EstimateSeries, truth: &TruthSeries) -> Option<Vec<TruthPlot>> {
    truth.any.then(|| {
        let columns = est.columns.clone().unwrap_or_default();
        let series = est.series.iter().zip(truth.series.iter());
        AGAINST_TRUTH
            .iter()
            .zip(columns)
            .zip(series)
            .filter_map(|((&(field, what), c), (e, t))| {
                let (_, h) = c?;
                (!e.is_empty()).then(|| TruthPlot {
                    field,
                    what,
                    unit: h.unit,
                    truth: t.points(),
                    estimate: e.points(),
                })
            })
            .collect()
    })
}

/// The recording's truth decimated, read a chunk at a time
/// ([`crate::replay::drive_stream`]: the errors of reading it whole), for
/// the case pages of its failing cases.
fn truth_of_recording(file: &Path, cal: &Calibration) -> Result<TruthSeries, String> {
    let text = |e: &dyn std::error::Error| crate::report::error_chain(e);
    let read = |source| crate::replay::drive::DriveError::Read {
        file: file.display().to_string(),
        source,
    };
    let mapped = crate::recording::mapped::Mapped::open(file).map_err(|e| text(&read(e)))?;
    let release = |a, b| mapped.release(a, b);
    let mut truth = ReplayPlots::new().truth();
    crate::replay::drive_stream::stream_frames(
        mapped.bytes(),
        &release,
        file,
        session::conversions(cal),
        &mut |block| {
            truth.block(&block);
            true
        },
    )
    .map_err(|e| text(&e))?;
    Ok(truth)
}

/// The plots of `replay --html`, made as the replay streams: the truth
/// decimated on the decoding thread ([`TruthSeries`]), the estimates on
/// the consuming one ([`EstimateSeries`]), each into
/// [`plot::Decimator`]s, up to the frames both have; the frame cycles from
/// the ledger's count of frames by cycles. Memory: a few thousand points, whatever the
/// drive's length.
#[derive(Debug, Default)]
pub struct ReplayPlots {
    /// Frames with a truth sample so far (the decoding thread is ahead of
    /// the estimates: its count is final for any frame they reach).
    truth_frames: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

/// The truth's series of [`AGAINST_TRUTH`], fed the recording's blocks.
#[derive(Debug)]
pub struct TruthSeries {
    frames: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    /// Whether the recording has truth channels.
    any: bool,
    series: Vec<plot::Decimator>,
}

/// The estimates' series of [`AGAINST_TRUTH`], fed the trace's rows.
#[derive(Debug)]
pub struct EstimateSeries {
    truth_frames: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    /// Each plotted state's column and header, once the fields are known.
    columns: Option<Vec<Option<(usize, FieldHeader)>>>,
    series: Vec<plot::Decimator>,
    frames: usize,
}

impl TruthSeries {
    pub fn block(&mut self, block: &FrameBlock) {
        let Some(truth) = &block.truth else { return };
        self.any = true;
        let k0 = self.frames.load(std::sync::atomic::Ordering::Acquire);
        for (dk, sample) in truth.iter().enumerate() {
            let t = frame_time_s(k0 + dk, FRAME_S);
            for (i, s) in self.series.iter_mut().enumerate() {
                s.push((t, truth_of(i, sample)));
            }
        }
        self.frames
            .store(k0 + truth.len(), std::sync::atomic::Ordering::Release);
    }
}

impl EstimateSeries {
    /// Series up to the frames `truth_frames` counts.
    fn new(truth_frames: std::sync::Arc<std::sync::atomic::AtomicUsize>) -> EstimateSeries {
        EstimateSeries {
            truth_frames,
            columns: None,
            series: vec![plot::Decimator::new(DRIVE_POINTS); AGAINST_TRUTH.len()],
            frames: 0,
        }
    }

    pub fn rows(&mut self, fields: &[Field], rows: &[i32]) {
        let columns = self.columns.get_or_insert_with(|| {
            AGAINST_TRUTH
                .iter()
                .map(|(name, _)| {
                    let j = fields.iter().position(|f| f.name == *name)?;
                    Some((j, FieldHeader::of(&fields[j])))
                })
                .collect()
        });
        let width = fields.len().max(1);
        let truth = self.truth_frames.load(std::sync::atomic::Ordering::Acquire);
        for row in rows.chunks_exact(width) {
            let k = self.frames;
            self.frames += 1;
            if k >= truth {
                continue;
            }
            let t = frame_time_s(k, FRAME_S);
            for (c, s) in columns.iter().zip(&mut self.series) {
                if let Some((j, h)) = c {
                    s.push((t, row[*j] as f64 * scale(h)));
                }
            }
        }
    }
}

impl ReplayPlots {
    pub fn new() -> ReplayPlots {
        ReplayPlots::default()
    }

    /// The truth's side, for the decoding thread.
    pub fn truth(&self) -> TruthSeries {
        TruthSeries {
            frames: self.truth_frames.clone(),
            any: false,
            series: vec![plot::Decimator::new(DRIVE_POINTS); AGAINST_TRUTH.len()],
        }
    }

    /// The estimates' side, for the trace's rows.
    pub fn estimates(&self) -> EstimateSeries {
        EstimateSeries::new(self.truth_frames.clone())
    }

    /// Writes the page of the streamed replay `s` into `dir`
    /// (`RECORDING--PIPELINE.html`): its summary, the estimate against
    /// truth, and the frame-cycle histogram. Returns the page's path.
    pub fn page(
        self,
        s: &StreamedReplay,
        est: EstimateSeries,
        truth: TruthSeries,
        budget: u32,
        dir: &Path,
    ) -> Result<PathBuf, HtmlError> {
        let plots = against_truth(&est, &truth);
        page_of_replay(&s.header, &s.summary, plots, &s.cpu, budget, dir)
    }
}

fn histogram(out: &mut String, cpu: &Cpu, budget: u32, case: &str) -> Result<(), HtmlError> {
    let Some(cycles) = cpu.ledger().cycle_histogram().filter(|h| !h.is_empty()) else {
        out.push_str("<p>no frame cycles were kept for this run</p>\n");
        return Ok(());
    };
    let (lo, hi) = (
        cycles.min().unwrap_or(0),
        cycles.max().unwrap_or(0).max(budget),
    );
    let bin = ((hi - lo) / 80).max(1);
    let f = cpu.ledger().frames();
    let title = format!(
        "cycles per frame: mean {:.1}, max {}, budget {budget}",
        f.total_cycles as f64 / f.frames.max(1) as f64,
        f.worst.map_or(0, |w| w.cycles)
    );
    figure(
        out,
        plot::cycle_histogram(&title, cycles, bin, budget),
        case,
    )
}

fn drift_table(out: &mut String, r: &CaseReport) {
    let Verdict::Fail { drift: Some(d), .. } = &r.verdict else {
        return;
    };
    for s in &d.schema {
        let _ = writeln!(out, "<p>schema: {}</p>", esc(s));
    }
    if !d.fields.is_empty() {
        out.push_str("<table><tr><th>state</th><th>first frame</th><th>time s</th><th>golden raw</th><th>now raw</th><th>max LSB</th><th>max units</th><th>rms LSB</th><th>frames</th><th>unit</th></tr>\n");
        for f in &d.fields {
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td>{}</td><td>{:.3}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.6}</td><td>{:.1}</td><td>{}</td><td>{}</td></tr>",
                esc(&f.field),
                f.first_frame,
                f.first_time_s,
                f.golden_at_first,
                f.now_at_first,
                f.max_lsb,
                f.max_units,
                f.rms_lsb,
                f.frames_affected,
                esc(&f.unit)
            );
        }
        out.push_str("</table>\n");
    }
    for h in d.header.iter().chain(&d.likely_causes) {
        let _ = writeln!(out, "<p>{}</p>", esc(h));
    }
}

/// One drifting state plotted against golden: its values around its first
/// divergence, golden's and now's, gathered as each streams.
#[derive(Debug)]
struct StateWindow {
    field: String,
    max_lsb: u64,
    first_time_s: f64,
    /// Its column in the golden and in the replay.
    golden_column: usize,
    /// `None` until the replay's fields are known.
    now_column: Option<Option<usize>>,
    /// Frames `first - BEFORE .. first + AFTER`, not yet clipped to the
    /// frames both traces have.
    frames: std::ops::Range<usize>,
    golden: Vec<i32>,
    now: Vec<i32>,
}

/// The drifting states a case page plots (at most [`STATE_PLOTS`]), their
/// windows filled from a block of rows at a time of the golden
/// ([`StatePlots::golden_rows`]) and of the replay
/// ([`StatePlots::now_rows`]): a few thousand values, whatever the
/// drive's length.
#[derive(Debug)]
struct StatePlots {
    golden_header: FieldsOf,
    drifting: usize,
    windows: Vec<StateWindow>,
    /// Frames of the golden and of the replay passed so far.
    golden_frames: usize,
    now_frames: usize,
}

/// The golden's header fields the plots need.
#[derive(Debug)]
struct FieldsOf {
    fields: Vec<FieldHeader>,
    frames: usize,
}

/// The values of column `j` of the rows (`width` wide) whose first is
/// frame `k0` that fall in `frames`, appended to `out`.
fn take_window(
    rows: &[i32],
    width: usize,
    k0: usize,
    j: usize,
    frames: &std::ops::Range<usize>,
    out: &mut Vec<i32>,
) {
    let n = rows.len() / width.max(1);
    let (lo, hi) = (frames.start.max(k0), frames.end.min(k0 + n));
    for k in lo..hi {
        out.push(rows[(k - k0) * width + j]);
    }
}

impl StatePlots {
    /// The windows of `r`'s drifting states that `golden` has (none when
    /// the case has no drift table).
    fn of(r: &CaseReport, golden: &trace_file::TraceHeader) -> StatePlots {
        let drifting = match &r.verdict {
            Verdict::Fail { drift: Some(d), .. } => &d.fields[..],
            _ => &[],
        };
        let windows = drifting
            .iter()
            .take(STATE_PLOTS)
            .filter_map(|f| {
                let gj = golden.fields.iter().position(|g| g.name == f.field)?;
                let first = f.first_frame as usize;
                Some(StateWindow {
                    field: f.field.clone(),
                    max_lsb: f.max_lsb,
                    first_time_s: f.first_time_s,
                    golden_column: gj,
                    now_column: None,
                    frames: first.saturating_sub(BEFORE)..first + AFTER,
                    golden: Vec::new(),
                    now: Vec::new(),
                })
            })
            .collect();
        StatePlots {
            golden_header: FieldsOf {
                fields: golden.fields.clone(),
                frames: golden.frames as usize,
            },
            drifting: drifting.len(),
            windows,
            golden_frames: 0,
            now_frames: 0,
        }
    }

    /// The golden's next rows (row-major, its fields).
    fn golden_rows(&mut self, rows: &[i32]) {
        let width = self.golden_header.fields.len();
        for w in &mut self.windows {
            take_window(
                rows,
                width,
                self.golden_frames,
                w.golden_column,
                &w.frames,
                &mut w.golden,
            );
        }
        self.golden_frames += rows.len() / width.max(1);
    }

    /// The frame after the last any window needs.
    fn golden_needed(&self) -> usize {
        self.windows.iter().map(|w| w.frames.end).max().unwrap_or(0)
    }

    /// The replay's next rows (row-major, `fields`).
    fn now_rows(&mut self, fields: &[Field], rows: &[i32]) {
        let width = fields.len();
        for w in &mut self.windows {
            let nj = *w
                .now_column
                .get_or_insert_with(|| fields.iter().position(|f| f.name == w.field));
            if let Some(nj) = nj {
                take_window(rows, width, self.now_frames, nj, &w.frames, &mut w.now);
            }
        }
        self.now_frames += rows.len() / width.max(1);
    }

    /// The replay ended with `fields` (the columns of states it never
    /// gave a row of).
    fn now_ended(&mut self, fields: &[FieldHeader]) {
        for w in &mut self.windows {
            w.now_column
                .get_or_insert_with(|| fields.iter().position(|f| f.name == w.field));
        }
    }

    /// The golden's windows read from `file`, a block of rows at a time
    /// ([`trace_file::GoldenBlocks`]); false when its columns do not
    /// stream.
    fn read_golden(&mut self, mut golden: trace_file::GoldenBlocks) -> bool {
        const BLOCK: usize = 4096;
        let mut rows = Vec::new();
        let needed = self.golden_needed() as u64;
        while golden.left() > 0 && (self.golden_frames as u64) < needed {
            let n = golden.left().min(BLOCK as u64) as usize;
            if !golden.next_rows(n, &mut rows) {
                return false;
            }
            self.golden_rows(&rows);
        }
        true
    }
}

/// Each drifting state against golden around its first divergence, and
/// the difference in LSB, from the windows gathered as the golden and the
/// replay streamed.
fn state_plots(out: &mut String, r: &CaseReport, plots: &StatePlots) -> Result<(), HtmlError> {
    let frames = plots.golden_header.frames.min(plots.now_frames);
    if plots.drifting > STATE_PLOTS {
        let _ = writeln!(
            out,
            "<p>plots of the first {STATE_PLOTS} drifting states; the table lists all {}</p>",
            plots.drifting
        );
    }
    for w in &plots.windows {
        if w.now_column.flatten().is_none() {
            continue;
        }
        let h = &plots.golden_header.fields[w.golden_column];
        let window = w.frames.start..w.frames.end.min(frames);
        let s = scale(h);
        let at = |values: &[i32], k: usize| values[k - w.frames.start];
        let series_of = |values: &[i32]| -> Vec<(f64, f64)> {
            window
                .clone()
                .map(|k| (frame_time_s(k, FRAME_S), at(values, k) as f64 * s))
                .collect()
        };
        let (g, n) = (series_of(&w.golden), series_of(&w.now));
        let diff: Vec<(f64, f64)> = window
            .clone()
            .map(|k| {
                let lsb = at(&w.now, k) as i64 - at(&w.golden, k) as i64;
                (frame_time_s(k, FRAME_S), lsb as f64)
            })
            .collect();
        let marker = Some(w.first_time_s);
        let _ = writeln!(out, "<h2 id=\"{0}\">{0}</h2>", esc(&w.field));
        let series = [
            Series {
                name: "golden".into(),
                points: plot::decimate(&g, WINDOW_POINTS),
                color: plot::GOLDEN,
                width: 4,
            },
            Series {
                name: "now".into(),
                points: plot::decimate(&n, WINDOW_POINTS),
                color: plot::NOW,
                width: 1,
            },
        ];
        let title = format!("{} against golden", w.field);
        figure(
            out,
            plot::lines(&title, "time, s", &h.unit, &series, marker),
            &r.case,
        )?;
        let series = [Series {
            name: "now - golden".into(),
            points: plot::decimate(&diff, WINDOW_POINTS),
            color: plot::NOW,
            width: 1,
        }];
        let title = format!(
            "{}: now - golden, LSB (max {} over the drive)",
            w.field, w.max_lsb
        );
        figure(
            out,
            plot::lines(&title, "time, s", "LSB", &series, marker),
            &r.case,
        )?;
    }
    Ok(())
}

/// The page of one failing case: `golden` its golden's header and the
/// states plotted against it, `est` the replay's estimates against `truth`,
/// `cpu` the replay's CPU.
fn case_page(
    r: &CaseReport,
    golden: Option<(&trace_file::TraceHeader, &StatePlots)>,
    est: Option<&EstimateSeries>,
    cpu: &Cpu,
    truth: Option<&TruthSeries>,
    budget: u32,
) -> Result<String, HtmlError> {
    let mut out = String::new();
    open_page(&mut out, &r.case);
    out.push_str("<p><a href=\"index.html\">index</a></p>\n");
    let _ = writeln!(out, "<h1>{}</h1>", esc(&r.case));
    for c in &r.causes {
        let _ = writeln!(out, "<p class=\"cause\">{}</p>", esc(&c.to_string()));
    }
    if let Verdict::Fail {
        budget: Some(b), ..
    } = &r.verdict
    {
        let _ = writeln!(
            out,
            "<p>mean {:.1} cycles per frame, max {} at frame {}, budget {}{}</p>",
            b.mean_cycles,
            b.max_cycles,
            b.worst_frame,
            b.budget_cycles,
            if b.over { ": over" } else { "" }
        );
    }
    drift_table(&mut out, r);
    if let Some((header, plots)) = golden {
        let _ = writeln!(
            out,
            "<p>golden header schema {}, calibration_hash {}</p>",
            header.schema,
            esc(&header.calibration_hash)
        );
        state_plots(&mut out, r, plots)?;
    }
    let plots = truth.zip(est).and_then(|(t, e)| against_truth(e, t));
    if let Some(p) = plots {
        out.push_str("<h2 id=\"truth\">estimate against truth</h2>\n");
        truth_plots(&mut out, p, &r.case)?;
    }
    out.push_str("<h2 id=\"cycles\">frame cycles</h2>\n");
    histogram(&mut out, cpu, budget, &r.case)?;
    close_page(&mut out);
    Ok(out)
}

/// The index: totals, causes with their cases linked, errors.
fn index(reports: &[CaseReport]) -> String {
    let (pass, fail, error) = super::counts(reports);
    let mut out = String::new();
    open_page(&mut out, "drivebench check");
    out.push_str("<h1>drivebench check</h1>\n");
    let _ = writeln!(
        out,
        "<p><span class=\"pass\">{pass} passed</span>, <span class=\"fail\">{fail} failed</span>, <span class=\"error\">{error} errors</span></p>"
    );
    let link = |r: &CaseReport| match r.verdict {
        Verdict::Fail { .. } => format!("<a href=\"{}\">{}</a>", esc(&page_name(r)), esc(&r.case)),
        _ => esc(&r.case),
    };
    for g in causes::group(reports) {
        out.push_str("<h2>");
        for (k, s) in g.summary.iter().enumerate() {
            let _ = write!(
                out,
                "{}<span class=\"cause\">{}</span>",
                if k > 0 { "<br>" } else { "" },
                esc(s)
            );
        }
        out.push_str("</h2>\n");
        let per: Vec<String> = g
            .per_pipeline
            .iter()
            .map(|(p, n)| format!("{p} {n}"))
            .collect();
        let _ = writeln!(
            out,
            "<p>{} cases ({})</p>",
            g.cases.len(),
            esc(&per.join(", "))
        );
        out.push_str("<table><tr><th>case</th><th>first divergence</th><th>frame</th></tr>\n");
        for &i in &g.cases {
            let r = &reports[i];
            let (state, frame) = causes::first_state(r).unwrap_or(("-".into(), 0));
            let _ = writeln!(
                out,
                "<tr><td>{}</td><td>{}</td><td>{frame}</td></tr>",
                link(r),
                esc(&state)
            );
        }
        out.push_str("</table>\n");
    }
    let errors: Vec<&CaseReport> = reports
        .iter()
        .filter(|r| matches!(r.verdict, Verdict::Error { .. }))
        .collect();
    if !errors.is_empty() {
        out.push_str("<h2>errors</h2>\n<table><tr><th>case</th><th>message</th></tr>\n");
        for r in errors {
            if let Verdict::Error { message, .. } = &r.verdict {
                let _ = writeln!(
                    out,
                    "<tr><td>{}</td><td style=\"text-align:left\">{}</td></tr>",
                    esc(&r.case),
                    esc(message)
                );
            }
        }
        out.push_str("</table>\n");
    }
    close_page(&mut out);
    out
}

fn write_all(dir: &Path, pages: &[(String, String)]) -> Result<(), HtmlError> {
    for (name, text) in pages {
        let file = dir.join(name);
        crate::util::atomic_file::write_atomic(&file, text.as_bytes())
            .map_err(|source| HtmlError::Write { file, source })?;
    }
    Ok(())
}

/// Writes the HTML report of a check into `dir`: a page per failing case
/// (each replayed again, streamed, its recording's truth read once, on
/// `jobs` threads across recordings), then `index.html`. Every page is
/// made before any is written. Returns the number of case pages. Memory:
/// the pages and a streamed replay per thread, whatever the drives'
/// lengths (the golden read a block at a time for its plotted windows).
pub fn check_report(
    corpus: &Corpus,
    cases: &[Case],
    reports: &[CaseReport],
    gate: &Gate,
    dir: &Path,
    jobs: usize,
) -> Result<usize, HtmlError> {
    let failing: Vec<(&CaseReport, &Case)> = reports
        .iter()
        .filter(|r| matches!(r.verdict, Verdict::Fail { .. }))
        .filter_map(|r| cases.iter().find(|c| c.id() == r.case).map(|c| (r, c)))
        .collect();
    let mut recordings: Vec<&str> = Vec::new();
    for (_, c) in &failing {
        if !recordings.contains(&c.recording.as_str()) {
            recordings.push(&c.recording);
        }
    }
    let made = check::parallel_map(&recordings, jobs, |rec| {
        let mut truth: Option<TruthSeries> = None;
        let mut pages = Vec::new();
        for (r, case) in failing.iter().filter(|(_, c)| c.recording == *rec) {
            let text = |e: &dyn std::error::Error| crate::report::error_chain(e);
            let fail = |message: String| HtmlError::Case {
                case: r.case.clone(),
                message,
            };
            let file = corpus.recording_path(rec).map_err(|e| fail(text(&e)))?;
            if truth.is_none() {
                // the truth is in the recording: read it once more for it
                let cal = Calibration::load(&corpus.calibration_path(case.pipeline))
                    .map_err(|e| fail(text(&e)))?;
                truth = Some(truth_of_recording(&file, &cal).map_err(fail)?);
            }
            let page = streamed_case_page(corpus, r, case, &file, truth.as_ref(), gate)?;
            pages.push((page_name(r), page));
        }
        Ok::<_, HtmlError>(pages)
    });
    let mut pages = Vec::new();
    for m in made {
        pages.extend(m?);
    }
    let n = pages.len();
    pages.push(("index.html".into(), index(reports)));
    write_all(dir, &pages)?;
    Ok(n)
}

/// A failing case's page, its replay streamed from `recording`
/// ([`session::stream_with`]) into the plotted windows and the estimates'
/// series, its golden read a block at a time up to the last window (read
/// whole only when its columns do not stream, [`trace_file::read`]).
fn streamed_case_page(
    corpus: &Corpus,
    r: &CaseReport,
    case: &Case,
    recording: &Path,
    truth: Option<&TruthSeries>,
    gate: &Gate,
) -> Result<String, HtmlError> {
    let text = |e: &dyn std::error::Error| crate::report::error_chain(e);
    let fail = |message: String| HtmlError::Case {
        case: r.case.clone(),
        message,
    };
    let golden_file = corpus.trace_path(case);
    let mut golden = match trace_file::GoldenBlocks::open(&golden_file) {
        Some(blocks) => {
            let header = blocks.header().clone();
            let mut p = StatePlots::of(r, &header);
            p.read_golden(blocks).then_some((header, p))
        }
        None => None,
    };
    if golden.is_none() {
        // what the stream does not take (an older layout), read whole
        golden = trace_file::read(&golden_file).ok().map(|g| {
            let mut p = StatePlots::of(r, &g.header);
            p.golden_rows(&g.values);
            (g.header, p)
        });
    }
    let mut est = truth.map(|t| EstimateSeries::new(t.frames.clone()));
    let sinks = session::Sinks {
        rows: |fields: &[Field], rows: &[i32]| {
            if let Some((_, p)) = &mut golden {
                p.now_rows(fields, rows);
            }
            if let Some(e) = &mut est {
                e.rows(fields, rows);
            }
        },
        frames: |_: &FrameBlock| {},
    };
    let s = session::stream_with(
        recording,
        case.pipeline,
        &corpus.calibration_path(case.pipeline),
        &gate.costs,
        gate.budget,
        true,
        sinks,
    )
    .map_err(|e| fail(text(&e)))?;
    if let Some((_, p)) = &mut golden {
        p.now_ended(&s.header.fields);
    }
    case_page(
        r,
        golden.as_ref().map(|(h, p)| (h, p)),
        est.as_ref(),
        &s.cpu,
        truth,
        gate.budget.cycles_per_frame,
    )
}

/// The page of a replay: `plots` against truth (none: the recording has
/// no truth channels) and the frame cycles `cpu` kept.
fn page_of_replay(
    header: &trace_file::TraceHeader,
    summary: &crate::summary::Summary,
    plots: Option<Vec<TruthPlot>>,
    cpu: &Cpu,
    budget: u32,
    dir: &Path,
) -> Result<PathBuf, HtmlError> {
    let case = format!("{}/{}", header.recording, header.pipeline);
    let mut out = String::new();
    open_page(&mut out, &case);
    let _ = writeln!(out, "<h1>replay {}</h1>", esc(&case));
    let _ = writeln!(out, "<pre>{}</pre>", esc(&summary.to_string()));
    match plots {
        Some(p) => {
            out.push_str("<h2 id=\"truth\">estimate against truth</h2>\n");
            truth_plots(&mut out, p, &case)?;
        }
        None => out.push_str("<p>the recording has no truth channels</p>\n"),
    }
    out.push_str("<h2 id=\"cycles\">frame cycles</h2>\n");
    histogram(&mut out, cpu, budget, &case)?;
    close_page(&mut out);
    let name = format!("{}--{}.html", header.recording, header.pipeline);
    write_all(dir, &[(name.clone(), out)])?;
    Ok(dir.join(name))
}
