//! The summary of a replay, for people (`Display`, the golden snapshot) and
//! for CI (`Serialize`, JSON): accuracy against ground truth with the thesis'
//! metrics, mass selection, fixed point against the f64 twin, events,
//! cycles, per-state ranges and decimated checkpoints.

pub mod metrics;
pub mod profile;

use std::fmt;

use serde::Serialize;

use crate::cpu::Cpu;
use crate::firmware::frame::{Field, Format};
use crate::firmware::{kf, mass_correction, rls};
use crate::replay::drive::{Measured, Truth, TruthSample};
use crate::replay::{FixedRun, Trace};
use crate::summary::metrics::{nvr_of, ErrorStats, ErrorSum, IaeSum};
use crate::util::avx2;
use crate::util::spill::{OrderStatistic, Spilled};

/// Accuracy against ground truth (§6.2.7, §6.4.2).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Accuracy {
    pub iae_motor_pu: Option<f64>,
    pub iae_vehicle_pu: Option<f64>,
    pub nvr_motor: Option<f64>,
    pub nvr_vehicle: Option<f64>,
    /// J (6.60) when all four terms exist.
    pub j: Option<f64>,
    /// |estimated − true| vehicle speed, motor rpm, over all frames.
    pub vehicle_error_rpm: Option<ErrorStats>,
    /// Median of |error| / |speed| where the vehicle moves above 200 rpm, %.
    pub vehicle_error_median_pct: Option<f64>,
    /// The vehicle speed error over the frames on a gradient only (Fig. 6.10
    /// against Fig. 6.51): absent when the drive stays on the flat.
    pub vehicle_error_on_gradient_rpm: Option<ErrorStats>,
    pub motor_error_rpm: Option<ErrorStats>,
}

/// When and what mass the RLS selected.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MassSelection {
    pub selected_kg: Option<f64>,
    pub selected_at_s: Option<f64>,
    /// Time from moving off (true motor speed above 10 rpm) to selection.
    pub after_moving_off_s: Option<f64>,
    pub true_mass_kg: Option<f64>,
    pub corrections: u64,
    pub recoveries: u64,
}

/// Fixed point against the twin for one field, in the field's unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinDifference {
    pub field: String,
    pub unit: String,
    pub worst: f64,
    pub rms: f64,
}

/// One state's range over the run (raw integers).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StateRange {
    pub field: String,
    pub format: String,
    pub min: i32,
    pub max: i32,
    pub last: i32,
    /// max |raw| / the format's largest raw value (2³¹), for IQ fields: how
    /// much of its format the field used (`docs/ranges.md`); None for
    /// counts and flags. θm, dv and the measured position wrap by design
    /// (position-difference form, `firmware::kf`), so theirs reaches 1.
    pub headroom: Option<f64>,
}

/// Cycles per frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Cycles {
    pub mean: f64,
    pub max: u32,
    pub worst_frame: u64,
    pub over_budget: u64,
    pub budget: u32,
}

/// Events, by block and operation, with the first frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventLine {
    pub block: String,
    pub op: String,
    pub event: String,
    pub count: u64,
    pub first_frame: u64,
}

/// A replay's summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub recording: String,
    pub pipeline: String,
    pub frames: usize,
    pub trace_hash: String,
    pub accuracy: Option<Accuracy>,
    pub mass: Option<MassSelection>,
    pub twin: Vec<TwinDifference>,
    pub events_total: u64,
    pub events: Vec<EventLine>,
    pub cycles: Cycles,
    pub states: Vec<StateRange>,
    /// Every `checkpoint_every` frames: frame, and the raw value of each
    /// checkpoint field.
    pub checkpoint_fields: Vec<String>,
    pub checkpoints: Checkpoints,
}

/// The checkpoints of a replay: each one's frame and the raw values of the
/// checkpoint fields, held flat (a checkpoint a second of drive: 4 h hold
/// 14 400, 0.5 MB this way, twice that as a vector per checkpoint).
/// Serialised as a sequence of `[frame, [value, …]]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Checkpoints {
    /// Values per checkpoint.
    width: usize,
    frames: Vec<usize>,
    values: Vec<i32>,
}

impl Checkpoints {
    fn new(width: usize) -> Checkpoints {
        Checkpoints {
            width,
            ..Checkpoints::default()
        }
    }

    fn push(&mut self, frame: usize, values: impl IntoIterator<Item = i32>) {
        self.frames.push(frame);
        self.values.extend(values);
    }

    /// Checkpoints held.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Each checkpoint's frame and values, in frame order.
    pub fn iter(&self) -> impl Iterator<Item = (usize, &[i32])> {
        let w = self.width;
        self.frames
            .iter()
            .enumerate()
            .map(move |(i, &k)| (k, &self.values[i * w..(i + 1) * w]))
    }
}

impl Serialize for Checkpoints {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.iter())
    }
}

const CHECKPOINT_FIELDS: &[&str] = &[
    kf::OMEGA_M,
    kf::V_V,
    kf::BACKLASH_FLAG.name,
    kf::F_LOAD,
    rls::RLS_MASS.name,
    rls::SELECTED_MASS.name,
];
const CHECKPOINT_EVERY: usize = 1000;

fn scale(f: &Field) -> f64 {
    match f.format {
        Format::Q(q) => 1.0 / (1u64 << q) as f64,
        Format::Count | Format::Flag => 1.0,
    }
}

/// The span of a Q`q` field's 32-bit range, in its units.
fn q_span(q: u32) -> f64 {
    (1u64 << (32 - q)) as f64
}

/// The difference a − b of a wrapping IQ field of range `span`
/// ([`q_span`]; `half` is 0.5 × `span`): into the format's range. The
/// reference [`wrapped_abs`] is held to.
#[cfg(test)]
fn wrapped_in(d: f64, span: f64, half: f64) -> f64 {
    // within half a span the rounding is 0 (d / span is exact: the span is
    // a power of two) and the formula gives d
    if d.abs() < half {
        d
    } else {
        d - span * (d / span).round()
    }
}

/// A summary built frame by frame, as the replay produces the frames: the
/// fixed-point row and the twin's row of each frame in order, then the CPU
/// that ran them ([`SummaryBuilder::finish`]). Nothing per frame is held
/// but a checkpoint every 1000 frames; what the metrics need after the
/// last frame (the 5 ms decimated estimates and measurements of the
/// noise-variance ratios, and the relative errors whose median is taken)
/// is spilled to a temporary file past a buffer's worth and read back.
/// Every sum runs in frame order, as a pass over whole columns would: the
/// same bits as over whole traces ([`Summary::new`]).
#[derive(Debug)]
pub struct SummaryBuilder {
    fields: Vec<Field>,
    frames: usize,
    /// The Q fields' twin differences so far, in field order.
    twin: TwinSums,
    min: Vec<i32>,
    max: Vec<i32>,
    last: Vec<i32>,
    checkpoint_fields: Vec<String>,
    checkpoint_idx: Vec<usize>,
    checkpoints: Checkpoints,
    accuracy: Option<AccuracySums>,
    mass: Option<MassSums>,
    /// The first frame whose true motor speed is above 10 rpm, and the
    /// first frame's true mass.
    moving_off: Option<usize>,
    true_mass_kg: Option<f64>,
}

/// The Q fields' differences from the f64 twin so far (§6.3: the fixed
/// point against its floating-point reference), frame by frame in order:
/// a [`SummaryBuilder`]'s own, or summed on the twin's thread while the
/// twin runs (its rows then go no further) and given to the builder at the
/// end ([`SummaryBuilder::with_twin`]). The same sums in the same order
/// either way: the same bits.
///
/// Held by quantity (one array each of scale, span, worst, sum of squares,
/// one lane per field of the row), summed column by column over a run of
/// rows in groups of 8, 4 or 1 lanes that cover the Q fields
/// ([`lane_groups`]), each group's sums in registers over the run: one
/// straight loop without a branch, the wrap into the format's range
/// computed for every lane ([`wrapped_abs`], the |value| of the branching
/// `if |d| < span / 2 { d } else { d - span * round(d / span) }` it
/// replaces, tested bit for bit), which the compiler vectorises (AVX2
/// where the host has it, [`TwinSums::push_rows`], its rounding one
/// instruction). Row by row across the whole row, the sums went to memory
/// and back each row, the worst by a masked store (`vmaskmovpd`, slow on
/// the AMD hosts): 11 % of a replay's CPU.
#[derive(Debug, Clone)]
pub struct TwinSums {
    /// The Q fields' indices in the row, in row order.
    idx: Vec<usize>,
    /// The lanes summed, in groups ([`lane_groups`]).
    groups: Vec<Lanes>,
    scale: Vec<f64>,
    /// The field's span ([`q_span`]) and its inverse (a power of two:
    /// `d * inv` is `d / span`, bit for bit).
    span: Vec<f64>,
    inv: Vec<f64>,
    worst: Vec<f64>,
    sq: Vec<f64>,
}

/// 2^52: from here up every f64 is an integer.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// The nearest integer to `x`, ties to even, without a call or a branch
/// where the host has no rounding instruction: by adding and taking away
/// 2^52 (exact below 2^52); |x| ≥ 2^52, an infinity and NaN are already
/// their own rounding. [`f64::round_ties_even`], bit for bit.
#[inline(always)]
fn round_even_by_addition(x: f64) -> f64 {
    let y = x.abs();
    let even = (y + TWO_52) - TWO_52;
    let r = if y < TWO_52 { even } else { y };
    r.copysign(x)
}

/// The nearest integer, ties to even: one `vroundpd` for four lanes in
/// the loops compiled for AVX2 (`ROUND` true), and wherever the host is
/// not x86-64 (one instruction there too); by addition elsewhere
/// ([`round_even_by_addition`]: plain x86-64 has no rounding instruction
/// and would call `rint`).
#[inline(always)]
fn round_even<const ROUND: bool>(x: f64) -> f64 {
    if ROUND || cfg!(not(target_arch = "x86_64")) {
        x.round_ties_even()
    } else {
        round_even_by_addition(x)
    }
}

/// |`d`| of a wrapping IQ field, the difference into the format's range,
/// without a branch: within half a span `d / span` rounds to ±0 and
/// `d - span * ±0` is d (up to the sign of a zero, which `abs` drops),
/// else `d - span * round(d / span)`. `inv` is 1 / `span`, a power of two,
/// so `d * inv` is exact, `span * r` too, and `d - span * r` is `span`
/// times `d / span - r`, exact as well: the result is `span` × |the
/// fraction's distance to its nearest integer|. Rounding ties to even
/// instead of away from zero (the reference, [`wrapped_in`]) moves a tie
/// to the other neighbour, half a span on the other side: the same
/// |value|, bit for bit (tested), for one instruction instead of eleven.
#[inline(always)]
fn wrapped_abs<const ROUND: bool>(d: f64, span: f64, inv: f64) -> f64 {
    (d - span * round_even::<ROUND>(d * inv)).abs()
}

/// `L` lanes from lane `at` over rows of `w` values (the fixed-point rows
/// and the twin's, as many of each), row after row: each lane's
/// |difference| into its worst and its sum of squares, held in registers
/// over the rows (`worst.max(d)` as `d > worst`, one `vmaxpd`: worst is
/// never NaN, and a NaN d leaves it). Each lane's sums run in frame order:
/// the same bits as row by row across the lanes.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn push_columns<const L: usize, const ROUND: bool>(
    rows: &[i32],
    twin: &[f64],
    w: usize,
    at: usize,
    scale: &[f64],
    span: &[f64],
    inv: &[f64],
    worst: &mut [f64],
    sq: &mut [f64],
) {
    let lanes = |x: &[f64]| -> [f64; L] { x[at..at + L].try_into().expect("L lanes") };
    let (scale, span, inv) = (lanes(scale), lanes(span), lanes(inv));
    let (mut wo, mut sqs) = (lanes(worst), lanes(sq));
    for (row, twin) in rows.chunks_exact(w).zip(twin.chunks_exact(w)) {
        let (row, twin) = (&row[at..at + L], &twin[at..at + L]);
        for l in 0..L {
            let d = wrapped_abs::<ROUND>(row[l] as f64 * scale[l] - twin[l], span[l], inv[l]);
            wo[l] = if d > wo[l] { d } else { wo[l] };
            sqs[l] += d * d;
        }
    }
    worst[at..at + L].copy_from_slice(&wo);
    sq[at..at + L].copy_from_slice(&sqs);
}

/// The rows [`TwinSums::push_rows`] sums a group of lanes over before the
/// next group: 32 rows of kf5-rls, fixed point and twin, are 21 KB, in the
/// first-level cache for the groups after the first.
pub const TWIN_RUN_ROWS: usize = 32;

/// A group of lanes [`TwinSums`] sums together, column by column over a
/// run of rows: from `at`, 8, 4 or 1 lanes.
#[derive(Debug, Clone, Copy)]
struct Lanes {
    at: usize,
    width: u8,
}

/// The groups of lanes that cover the Q fields of a row of `w` values
/// (`q[j]`: field `j` is one), each started at the first Q field not yet
/// covered, as wide as the row leaves room for: 8 lanes (two AVX2
/// registers), else 4, else 1. A group's lanes of counts and flags are
/// computed too, on a scale of 0, and never read; lanes of counts and
/// flags beyond any group are not computed.
fn lane_groups(q: &[bool]) -> Vec<Lanes> {
    let w = q.len();
    let mut groups = Vec::new();
    let mut j = 0;
    while j < w {
        if !q[j] {
            j += 1;
            continue;
        }
        let width = if j + 8 <= w {
            8
        } else if j + 4 <= w {
            4
        } else {
            1
        };
        groups.push(Lanes { at: j, width });
        j += width as usize;
    }
    groups
}

impl TwinSums {
    /// No frame yet, for a trace with these fields.
    pub fn new(fields: &[Field]) -> TwinSums {
        let w = fields.len();
        let mut sums = TwinSums {
            idx: Vec::new(),
            groups: Vec::new(),
            scale: vec![0.0; w],
            span: vec![1.0; w],
            inv: vec![1.0; w],
            worst: vec![0.0; w],
            sq: vec![0.0; w],
        };
        for (j, f) in fields.iter().enumerate() {
            let Format::Q(q) = f.format else { continue };
            sums.idx.push(j);
            sums.scale[j] = scale(f);
            sums.span[j] = q_span(q);
            sums.inv[j] = 1.0 / q_span(q);
        }
        let q: Vec<bool> = fields
            .iter()
            .map(|f| matches!(f.format, Format::Q(_)))
            .collect();
        sums.groups = lane_groups(&q);
        sums
    }

    /// The next frame's fixed-point row and the twin's.
    #[inline]
    pub fn push(&mut self, row: &[i32], twin: &[f64]) {
        self.push_rows(row, twin);
    }

    /// The next frames' fixed-point rows and the twin's, row-major, as
    /// many of each (whole rows): frame by frame, in order, as
    /// [`TwinSums::push`] one at a time.
    pub fn push_rows(&mut self, rows: &[i32], twin: &[f64]) {
        if avx2() {
            // SAFETY: the host has AVX2
            unsafe { self.push_rows_avx2(rows, twin) }
        } else {
            self.push_rows_any::<false>(rows, twin)
        }
    }

    /// [`TwinSums::push_rows`] compiled for AVX2: the same operations on
    /// wider registers (no fused multiply-add: the same bits).
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    unsafe fn push_rows_avx2(&mut self, rows: &[i32], twin: &[f64]) {
        self.push_rows_any::<true>(rows, twin);
    }

    #[inline(always)]
    fn push_rows_any<const ROUND: bool>(&mut self, rows: &[i32], twin: &[f64]) {
        let w = self.scale.len();
        if w == 0 {
            return;
        }
        let (scale, span, inv) = (&self.scale[..], &self.span[..], &self.inv[..]);
        let (worst, sq) = (&mut self.worst[..], &mut self.sq[..]);
        // a run of rows at a time, each group of lanes over the run: the
        // run is read once from memory, then from the first-level cache
        let run = TWIN_RUN_ROWS * w;
        for (rows, twin) in rows.chunks(run).zip(twin.chunks(run)) {
            // each width called by name, not through a pointer: inlined
            // here, compiled for this function's target features
            for g in &self.groups {
                let at = g.at;
                match g.width {
                    8 => push_columns::<8, ROUND>(rows, twin, w, at, scale, span, inv, worst, sq),
                    4 => push_columns::<4, ROUND>(rows, twin, w, at, scale, span, inv, worst, sq),
                    _ => push_columns::<1, ROUND>(rows, twin, w, at, scale, span, inv, worst, sq),
                }
            }
        }
    }

    /// Each Q field's index in the row, worst |difference| and sum of
    /// squares so far, in field order.
    fn iter(&self) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        self.idx.iter().map(|&j| (j, self.worst[j], self.sq[j]))
    }
}

/// The measurements pushed so far, spilled as they come (f64 bits).
#[derive(Debug)]
struct MeasuredSeries {
    motor_rpm: Spilled,
    vehicle_rpm: Option<Spilled>,
}

/// The running sums of [`Accuracy`]. What the metrics need after the last
/// frame (the series of the noise-variance ratios, the relative errors
/// whose median is taken) is spilled ([`crate::util::spill`]): memory does not
/// grow with the drive, and each figure is the same bits as over series
/// held whole.
#[derive(Debug)]
struct AccuracySums {
    /// The measurements pushed so far.
    measured: Option<MeasuredSeries>,
    v_v: Option<(usize, f64)>,
    omega_m: Option<(usize, f64)>,
    iae_vehicle: IaeSum,
    iae_motor: IaeSum,
    vehicle_error: ErrorSum,
    motor_error: ErrorSum,
    on_gradient: ErrorSum,
    /// |error| / |speed| where the vehicle moves above 200 rpm, %: its
    /// median exactly, by radix select over the values spilled.
    pct: OrderStatistic,
    /// The estimates at each 5 ms sample, raw (`raw as f64 * scale` is the
    /// estimate again, bit for bit).
    v_v_5ms: Spilled,
    omega_m_5ms: Spilled,
}

/// The mass selection so far: the `mass_selected` flag, `selected_mass`
/// (index and scale), and the first frame the flag was set, with the
/// selected mass then.
#[derive(Debug)]
struct MassSums {
    flag: usize,
    selected: Option<(usize, f64)>,
    first: Option<(usize, Option<f64>)>,
}

/// Index and scale of a field.
fn scaled(fields: &[Field], name: &str) -> Option<(usize, f64)> {
    let j = fields.iter().position(|f| f.name == name)?;
    Some((j, scale(&fields[j])))
}

impl SummaryBuilder {
    /// A summary of a replay with these fields; against ground truth when
    /// `truth` (each frame's then comes with its row), with the noise ratios
    /// when `measured` (its samples pushed as they come, or all given here).
    pub fn new(fields: &[Field], truth: bool, measured: Option<Measured>) -> SummaryBuilder {
        let width = fields.len();
        let field = |n: &str| fields.iter().position(|f| f.name == n);
        let twin = TwinSums::new(fields);
        let checkpoint_fields: Vec<String> = CHECKPOINT_FIELDS
            .iter()
            .filter(|n| field(n).is_some())
            .map(|n| n.to_string())
            .collect();
        let checkpoint_idx: Vec<usize> =
            checkpoint_fields.iter().filter_map(|n| field(n)).collect();
        let accuracy = truth.then(|| AccuracySums {
            measured: measured.map(|m| {
                let spilled = |xs: &[f64]| {
                    let mut s = Spilled::new();
                    xs.iter().for_each(|x| s.push(x.to_bits()));
                    s
                };
                MeasuredSeries {
                    motor_rpm: spilled(&m.motor_rpm),
                    vehicle_rpm: m.vehicle_rpm.as_deref().map(spilled),
                }
            }),
            v_v: scaled(fields, kf::V_V),
            omega_m: scaled(fields, kf::OMEGA_M),
            iae_vehicle: IaeSum::default(),
            iae_motor: IaeSum::default(),
            vehicle_error: ErrorSum::default(),
            motor_error: ErrorSum::default(),
            on_gradient: ErrorSum::default(),
            pct: OrderStatistic::new(),
            v_v_5ms: Spilled::new(),
            omega_m_5ms: Spilled::new(),
        });
        let mass = field(rls::MASS_SELECTED.name).map(|flag| MassSums {
            flag,
            selected: scaled(fields, rls::SELECTED_MASS.name),
            first: None,
        });
        SummaryBuilder {
            fields: fields.to_vec(),
            frames: 0,
            twin,
            min: vec![i32::MAX; width],
            max: vec![i32::MIN; width],
            last: vec![0; width],
            checkpoint_fields,
            checkpoints: Checkpoints::new(checkpoint_idx.len()),
            checkpoint_idx,
            accuracy,
            mass,
            moving_off: None,
            true_mass_kg: None,
        }
    }

    /// One 5 ms measurement, in order.
    pub fn push_measured(&mut self, motor_rpm: f64, vehicle_rpm: Option<f64>) {
        if let Some(m) = self.accuracy.as_mut().and_then(|a| a.measured.as_mut()) {
            m.motor_rpm.push(motor_rpm.to_bits());
            if let (Some(v), Some(x)) = (m.vehicle_rpm.as_mut(), vehicle_rpm) {
                v.push(x.to_bits());
            }
        }
    }

    /// The next frame: its fixed-point row, the twin's and its truth (none
    /// beyond the truth's end).
    #[inline]
    pub fn push(&mut self, row: &[i32], twin: &[f64], truth: Option<&TruthSample>) {
        self.twin.push(row, twin);
        self.push_fixed(row, truth);
    }

    /// The twin's differences, summed elsewhere over the frames pushed
    /// with [`SummaryBuilder::push_fixed`].
    pub fn with_twin(&mut self, twin: TwinSums) {
        self.twin = twin;
    }

    /// [`SummaryBuilder::push`] without the twin's row: its differences
    /// are summed elsewhere ([`TwinSums`]) and given at the end
    /// ([`SummaryBuilder::with_twin`]).
    #[inline]
    pub fn push_fixed(&mut self, row: &[i32], truth: Option<&TruthSample>) {
        self.push_row(row, truth);
        self.last.copy_from_slice(row);
    }

    /// [`SummaryBuilder::push_fixed`] for a block of rows, row-major, with
    /// the truth of each frame of it (none beyond the truth's end): the
    /// last row kept once, not each.
    pub fn push_block(&mut self, rows: &[i32], truth: Option<&[TruthSample]>) {
        if avx2() {
            // SAFETY: the host has AVX2
            unsafe { self.push_block_avx2(rows, truth) }
        } else {
            self.push_block_any(rows, truth)
        }
    }

    /// [`SummaryBuilder::push_block`] compiled for AVX2: the per-field
    /// minimum and maximum eight lanes at a time (`vpminsd`, which SSE2
    /// lacks), the same operations otherwise (no fused multiply-add: the
    /// same bits).
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    unsafe fn push_block_avx2(&mut self, rows: &[i32], truth: Option<&[TruthSample]>) {
        self.push_block_any(rows, truth);
    }

    #[inline(always)]
    fn push_block_any(&mut self, rows: &[i32], truth: Option<&[TruthSample]>) {
        let width = self.fields.len().max(1);
        // row by row: the block's rows come from the fixed-point stage's
        // core, and read in order they stream in (column by column over
        // runs of rows, as the twin sums go, the minima and maxima took
        // twice as long here)
        for (k, row) in rows.chunks_exact(width).enumerate() {
            self.push_row(row, truth.and_then(|t| t.get(k)));
        }
        if let Some(row) = rows.chunks_exact(width).next_back() {
            self.last.copy_from_slice(row);
        }
    }

    /// A frame into every sum but the last row's.
    #[inline(always)]
    fn push_row(&mut self, row: &[i32], truth: Option<&TruthSample>) {
        let k = self.frames;
        self.frames += 1;
        for ((m, x), &v) in self.min.iter_mut().zip(self.max.iter_mut()).zip(row) {
            *m = (*m).min(v);
            *x = (*x).max(v);
        }
        if k.is_multiple_of(CHECKPOINT_EVERY) {
            self.checkpoint(k, row);
        }
        if let Some(t) = truth {
            if k == 0 {
                self.true_mass_kg = Some(t.mass_kg);
            }
            if self.moving_off.is_none() && t.motor_rpm.abs() > 10.0 {
                self.moving_off = Some(k);
            }
            if let Some(a) = &mut self.accuracy {
                a.push(k, row, t);
            }
        }
        if let Some(m) = &mut self.mass {
            if m.first.is_none() && row[m.flag] != 0 {
                m.first = Some((k, m.selected.map(|(j, s)| row[j] as f64 * s)));
            }
        }
    }

    fn checkpoint(&mut self, k: usize, row: &[i32]) {
        let values = self.checkpoint_idx.iter().map(|&j| row[j]);
        self.checkpoints.push(k, values);
    }

    /// The summary, with the events and cycles of the CPU that ran the
    /// frames.
    pub fn finish(
        mut self,
        recording: &str,
        pipeline: &str,
        cpu: &Cpu,
        trace_hash: String,
    ) -> Summary {
        let frames = self.frames;
        // the last frame is a checkpoint too, unless it already is one
        if let Some(k) = frames.checked_sub(1).filter(|k| k % CHECKPOINT_EVERY != 0) {
            let last = std::mem::take(&mut self.last);
            self.checkpoint(k, &last);
            self.last = last;
        }
        let twin = self
            .twin
            .iter()
            .map(|(j, worst, sq)| TwinDifference {
                field: self.fields[j].name.to_string(),
                unit: self.fields[j].unit.to_string(),
                worst,
                rms: (sq / frames.max(1) as f64).sqrt(),
            })
            .collect();
        let states = self
            .fields
            .iter()
            .enumerate()
            .map(|(j, f)| {
                let (min, max, last) = if frames == 0 {
                    (0, 0, 0)
                } else {
                    (self.min[j], self.max[j], self.last[j])
                };
                let format = f.format_name();
                let largest = (min as i64).abs().max((max as i64).abs());
                StateRange {
                    field: f.name.to_string(),
                    headroom: format
                        .starts_with('I')
                        .then(|| largest as f64 / 2f64.powi(31)),
                    format,
                    min,
                    max,
                    last,
                }
            })
            .collect();
        let last = |name: &str| {
            self.fields
                .iter()
                .position(|f| f.name == name)
                .filter(|_| frames > 0)
                .map_or(0, |j| self.last[j]) as u64
        };
        let (moving_off, true_mass_kg) = (self.moving_off, self.true_mass_kg);
        let mass = self.mass.as_ref().map(|m| {
            let first = m.first.map(|(k, _)| k);
            MassSelection {
                selected_kg: m.first.and_then(|(_, kg)| kg),
                selected_at_s: first.map(|k| crate::replay::frame_time_s(k, 1e-3)),
                after_moving_off_s: first
                    .zip(moving_off)
                    .map(|(k, m)| (k as f64 - m as f64) * 1e-3),
                true_mass_kg,
                corrections: last(mass_correction::CORRECTIONS.name),
                recoveries: last(rls::RECOVERIES.name),
            }
        });
        let (events, events_total, cycles) = events_and_cycles(cpu);
        Summary {
            recording: recording.to_string(),
            pipeline: pipeline.to_string(),
            frames,
            trace_hash,
            accuracy: self.accuracy.map(AccuracySums::finish),
            mass,
            twin,
            events_total,
            events,
            cycles,
            states,
            checkpoint_fields: self.checkpoint_fields,
            checkpoints: self.checkpoints,
        }
    }
}

impl AccuracySums {
    #[inline]
    fn push(&mut self, k: usize, row: &[i32], truth: &TruthSample) {
        let (tv, tm) = (truth.vehicle_rpm, truth.motor_rpm);
        if let Some((j, s)) = self.v_v {
            let v = row[j] as f64 * s;
            self.iae_vehicle.push(v, tv);
            self.vehicle_error.push(k, v - tv);
            if truth.gradient_rad.abs() > 1e-4 {
                self.on_gradient.push(k, v - tv);
            }
            if tv.abs() > 200.0 {
                self.pct.push(100.0 * (v - tv).abs() / tv.abs());
            }
            if k.is_multiple_of(5) {
                self.v_v_5ms.push(u64::from(row[j] as u32));
            }
        }
        if let Some((j, s)) = self.omega_m {
            let w = row[j] as f64 * s;
            self.iae_motor.push(w, tm);
            self.motor_error.push(k, w - tm);
            if k.is_multiple_of(5) {
                self.omega_m_5ms.push(u64::from(row[j] as u32));
            }
        }
    }

    fn finish(self) -> Accuracy {
        let (has_v, has_w) = (self.v_v.is_some(), self.omega_m.is_some());
        let iae_vehicle_pu = self.iae_vehicle.value().filter(|_| has_v);
        let iae_motor_pu = self.iae_motor.value().filter(|_| has_w);
        // the estimate at each 5 ms sample against the measurement it filtered
        let ratio = |raw: &Spilled, scale: Option<(usize, f64)>, m: &Spilled| {
            let s = scale.map_or(1.0, |(_, s)| s);
            let k = raw.len().min(m.len());
            nvr_of(
                || raw.iter_first(k).map(|r| r as u32 as i32 as f64 * s),
                || m.iter_first(k).map(f64::from_bits),
                0.005,
                5.0,
            )
        };
        // the two ratios and the median read series spilled past the
        // drive's first minutes, each on its own thread: they are
        // independent (each the same operations in the same order as on
        // one thread, the same bits), and were 26 ms of a 600 s replay's
        // end with one core idle
        let (nvr_motor, nvr_vehicle, median) = std::thread::scope(|s| {
            let vehicle = s.spawn(|| {
                self.measured
                    .as_ref()
                    .and_then(|m| m.vehicle_rpm.as_ref())
                    .filter(|_| has_v)
                    .and_then(|m| ratio(&self.v_v_5ms, self.v_v, m))
            });
            let median = s.spawn(|| self.pct.at_rank(self.pct.len() / 2));
            let motor = self
                .measured
                .as_ref()
                .filter(|_| has_w)
                .and_then(|m| ratio(&self.omega_m_5ms, self.omega_m, &m.motor_rpm));
            let vehicle = vehicle.join().expect("the vehicle ratio does not panic");
            let median = median.join().expect("the median does not panic");
            (motor, vehicle, median)
        });
        let j = match (iae_motor_pu, iae_vehicle_pu, nvr_motor, nvr_vehicle) {
            (Some(a), Some(b), Some(c), Some(d)) => Some((a + b + c + d) / 4.0),
            _ => None,
        };
        Accuracy {
            iae_motor_pu,
            iae_vehicle_pu,
            nvr_motor,
            nvr_vehicle,
            j,
            vehicle_error_rpm: self.vehicle_error.stats(),
            vehicle_error_median_pct: median,
            vehicle_error_on_gradient_rpm: self.on_gradient.stats(),
            motor_error_rpm: self.motor_error.stats(),
        }
    }
}

/// The event lines (by block, operation and event, with the first frame),
/// the event total and the cycle statistics of a run.
fn events_and_cycles(cpu: &Cpu) -> (Vec<EventLine>, u64, Cycles) {
    let ledger = cpu.ledger();
    let fs = ledger.frames();
    let mut events: Vec<EventLine> = Vec::new();
    for r in cpu.events().log() {
        let (block, op, event) = (
            ledger.block_name(r.block).to_string(),
            r.op.key().to_string(),
            r.event.name().to_string(),
        );
        match events
            .iter_mut()
            .find(|e| e.block == block && e.op == op && e.event == event)
        {
            Some(e) => e.count += 1,
            None => events.push(EventLine {
                block,
                op,
                event,
                count: 1,
                first_frame: r.frame,
            }),
        }
    }
    let cycles = Cycles {
        mean: fs.total_cycles as f64 / fs.frames.max(1) as f64,
        max: fs.worst.map_or(0, |w| w.cycles),
        worst_frame: fs.worst.map_or(0, |w| w.index),
        over_budget: fs.over_budget,
        budget: fs.worst.map_or(0, |w| w.budget),
    };
    (events, cpu.events().total(), cycles)
}

impl Summary {
    /// Summarises a fixed-point run, its twin and, when there is one, the
    /// ground truth: a [`SummaryBuilder`] over the whole traces.
    pub fn new(
        recording: &str,
        pipeline: &str,
        run: &FixedRun,
        twin: &Trace<f64>,
        truth: Option<&Truth>,
        measured: Option<&Measured>,
        trace_hash: String,
    ) -> Summary {
        let t = &run.trace;
        let mut b = SummaryBuilder::new(&t.fields, truth.is_some(), measured.cloned());
        // the frames of both, the twin's differences over all of them at
        // once (a run of rows at a time), the rest row by row: separate
        // sums, each in frame order, as [`SummaryBuilder::push`] row by row
        debug_assert_eq!(t.fields.len(), twin.fields.len());
        let w = t.fields.len().max(1);
        let n = t.frames().min(twin.frames()) * w;
        b.twin.push_rows(&t.values[..n], &twin.values[..n]);
        for (k, row) in t.values[..n].chunks_exact(w).enumerate() {
            b.push_fixed(row, truth.and_then(|t| t.sample(k)).as_ref());
        }
        b.finish(recording, pipeline, &run.cpu, trace_hash)
    }
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "n/a".to_string(), |v| format!("{v:.digits$}"))
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "recording {}  pipeline {}",
            self.recording, self.pipeline
        )?;
        writeln!(
            f,
            "frames {} ({:.3} s)  trace {}",
            self.frames,
            self.frames as f64 * 1e-3,
            self.trace_hash
        )?;
        if let Some(a) = &self.accuracy {
            writeln!(f, "\naccuracy against ground truth")?;
            writeln!(
                f,
                "  IAE motor {}  IAE vehicle {}  NVR motor {}  NVR vehicle {}  J {}",
                opt(a.iae_motor_pu, 5),
                opt(a.iae_vehicle_pu, 5),
                opt(a.nvr_motor, 4),
                opt(a.nvr_vehicle, 4),
                opt(a.j, 4)
            )?;
            if let Some(e) = &a.vehicle_error_rpm {
                writeln!(
                    f,
                    "  vehicle speed error: max {:.2} rpm at frame {}, mean {:.2}, rms {:.2}; median {} % of speed above 200 rpm",
                    e.max_abs,
                    e.max_at,
                    e.mean_abs,
                    e.rms,
                    opt(a.vehicle_error_median_pct, 2)
                )?;
            }
            if let Some(e) = &a.vehicle_error_on_gradient_rpm {
                writeln!(
                    f,
                    "  on the gradient ({} frames): max {:.2} rpm at frame {}, mean {:.2}, rms {:.2}",
                    e.samples, e.max_abs, e.max_at, e.mean_abs, e.rms
                )?;
            }
            if let Some(e) = &a.motor_error_rpm {
                writeln!(
                    f,
                    "  motor speed error: max {:.2} rpm at frame {}, rms {:.2}",
                    e.max_abs, e.max_at, e.rms
                )?;
            }
        }
        if let Some(m) = &self.mass {
            match m.selected_kg {
                Some(kg) => writeln!(
                    f,
                    "\nmass: selected {kg:.1} kg at {} s ({} s after moving off), true {} kg; {} corrections, {} RLS recoveries",
                    opt(m.selected_at_s, 3),
                    opt(m.after_moving_off_s, 3),
                    opt(m.true_mass_kg, 1),
                    m.corrections,
                    m.recoveries
                )?,
                // a valid outcome (`firmware::rls`): too little excitation
                // for a mass the selection rule trusts, so the unloaded one
                None => writeln!(
                    f,
                    "\nmass: none selected (the unloaded mass kept), true {} kg; {} corrections, {} RLS recoveries",
                    opt(m.true_mass_kg, 1),
                    m.corrections,
                    m.recoveries
                )?,
            }
        }
        writeln!(f, "\nfixed point against the f64 twin (worst, rms)")?;
        for d in self.twin.iter().filter(|d| d.worst > 0.0) {
            writeln!(
                f,
                "  {:<24} {:>12.6} {:>12.6} {}",
                d.field, d.worst, d.rms, d.unit
            )?;
        }
        writeln!(f, "\nevents: {}", self.events_total)?;
        for e in &self.events {
            writeln!(
                f,
                "  {} {} {} x{} (first at frame {})",
                e.block, e.op, e.event, e.count, e.first_frame
            )?;
        }
        let c = &self.cycles;
        writeln!(
            f,
            "\ncycles per frame: mean {:.1}, max {} at frame {}, {} frames over the {}-cycle budget",
            c.mean, c.max, c.worst_frame, c.over_budget, c.budget
        )?;
        writeln!(
            f,
            "\nstates (raw): min max last, headroom (max |raw| / format max)"
        )?;
        for s in &self.states {
            let headroom = s.headroom.map_or_else(String::new, |h| format!("{h:.3}"));
            writeln!(
                f,
                "  {:<24} {:<7} {:>12} {:>12} {:>12} {:>6}",
                s.field, s.format, s.min, s.max, s.last, headroom
            )?;
        }
        writeln!(
            f,
            "\ncheckpoints (raw): frame {}",
            self.checkpoint_fields.join(" ")
        )?;
        for (k, v) in self.checkpoints.iter() {
            let v: Vec<String> = v.iter().map(i32::to_string).collect();
            writeln!(f, "  {k} {}", v.join(" "))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rounding by addition is `f64::round_ties_even`, and the
    /// branch-free wrap (either rounding) [`wrapped_in`]'s |value|, bit for bit: ties, the neighbours of
    /// ties, 2^52 and beyond, zeros, infinities and NaN.
    #[test]
    fn branch_free_wrap_is_the_reference() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            1.5,
            2.5,
            0.49999999999999994,
            1.0 - f64::EPSILON,
            TWO_52 - 0.5,
            TWO_52,
            TWO_52 + 1.0,
            2.0 * TWO_52 + 2.0,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            f64::INFINITY,
            f64::NAN,
        ];
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..20_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let bits = seed;
            xs.push(f64::from_bits(bits));
            xs.push((bits >> 11) as f64 / (1u64 << 40) as f64 - 2048.0);
            xs.push(((bits >> 40) as f64 - 8_388_608.0) * 0.5);
        }
        let negated: Vec<f64> = xs.iter().map(|x| -x).collect();
        xs.extend(negated);
        for &x in &xs {
            let (a, b) = (round_even_by_addition(x), x.round_ties_even());
            assert!(
                a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                "{x:e}"
            );
            for q in [16, 18, 23, 28] {
                let span = q_span(q);
                // d / span at x / 4, and at the ties x + 0.5 (x whole
                // below 2^52): a tie rounds to even here, away from zero
                // in the reference
                for d in [x * span / 4.0, (x.trunc() + 0.5) * span] {
                    let b = wrapped_in(d, span, 0.5 * span).abs();
                    for a in [
                        wrapped_abs::<true>(d, span, 1.0 / span),
                        wrapped_abs::<false>(d, span, 1.0 / span),
                    ] {
                        assert!(
                            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                            "{d:e} q{q}"
                        );
                    }
                }
            }
        }
    }

    /// The twin sums (column by column in groups of lanes, the wrap
    /// branch-free, AVX2 where the host has it, and without it) are the
    /// reference's, lane by lane in frame
    /// order with [`wrapped_in`], bit for bit, over rows that wrap, nearly
    /// wrap, and carry a NaN now and then.
    #[test]
    fn twin_sums_are_the_reference() {
        use crate::firmware::pipeline::PipelineKind;
        for kind in PipelineKind::ALL {
            let fields = kind.fields();
            let w = fields.len();
            let mut seed = 0x2545_f491_4f6c_dd1du64;
            let mut next = move || {
                seed ^= seed << 13;
                seed ^= seed >> 7;
                seed ^= seed << 17;
                seed
            };
            let (mut rows, mut twins) = (Vec::new(), Vec::new());
            for _ in 0..3000 {
                for f in &fields {
                    let raw = next() as i32;
                    let x = raw as f64 * scale(f);
                    let span = match f.format {
                        Format::Q(q) => q_span(q),
                        _ => 1.0,
                    };
                    let r = next();
                    let t = match r % 16 {
                        0 => x + span,
                        1 => x - 0.5 * span,
                        2 => x + 0.5 * span * (1.0 + f64::EPSILON),
                        3 if r % 256 == 3 => f64::NAN,
                        _ => x + (r >> 40) as f64 * 1e-9 - 8e-3,
                    };
                    rows.push(raw);
                    twins.push(t);
                }
            }
            let mut sums = TwinSums::new(&fields);
            let cut = 7 * w;
            sums.push_rows(&rows[..cut], &twins[..cut]);
            sums.push(&rows[cut..cut + w], &twins[cut..cut + w]);
            sums.push_rows(&rows[cut + w..], &twins[cut + w..]);
            // the loops without a rounding instruction (hosts without
            // AVX2): the same bits
            let mut plain = TwinSums::new(&fields);
            plain.push_rows_any::<false>(&rows[..cut], &twins[..cut]);
            plain.push_rows_any::<false>(&rows[cut..], &twins[cut..]);
            for ((_, w0, s0), (_, w1, s1)) in sums.iter().zip(plain.iter()) {
                assert_eq!(w0.to_bits(), w1.to_bits(), "{kind}");
                assert!(s0.to_bits() == s1.to_bits() || (s0.is_nan() && s1.is_nan()));
            }
            for (j, worst, sq) in sums.iter() {
                let Format::Q(q) = fields[j].format else {
                    panic!("only Q fields")
                };
                let (span, s) = (q_span(q), scale(&fields[j]));
                let (mut rw, mut rs) = (0.0f64, 0.0f64);
                for (row, twin) in rows.chunks_exact(w).zip(twins.chunks_exact(w)) {
                    let d = wrapped_in(row[j] as f64 * s - twin[j], span, 0.5 * span).abs();
                    if d > rw {
                        rw = d;
                    }
                    rs += d * d;
                }
                assert_eq!(worst.to_bits(), rw.to_bits(), "{kind} {}", fields[j].name);
                assert!(sq.to_bits() == rs.to_bits() || (sq.is_nan() && rs.is_nan()));
            }
        }
    }
}
