//! The import policies (`docs/import.md`): the samples of a log put on its
//! logging grid and resampled onto the firmware's rates.
//!
//! - **time base**: the time column or signal in its unit, from its epoch;
//!   a wrapping counter (a 16-bit CPU timer) is unwrapped;
//! - **order**: times strictly increase (after unwrapping);
//! - **jitter**: each time is snapped to the logging grid, refused beyond
//!   `policy.jitter_tolerance_us`;
//! - **dropped frames**: grid slots without a sample are counted; a gap over
//!   `policy.max_gap_ms` is an error;
//! - **counter wrap**: a counter with `wrap = N` steps by less than N/2
//!   between samples, so a larger step is a wrap and is unwrapped;
//! - **torque**: zero-order hold onto the 1 ms frames (a 500 µs log is
//!   decimated, a 20 ms log held), as the torque demand is applied over
//!   [t, t + 1 ms) (`docs/recording-format.md`);
//! - **Hall**: each 5 ms window (§6.2.3: the correction runs every 5 ms)
//!   takes the sample in effect at its end. A window whose end has no sample
//!   (the frame was dropped, or the log is slower than 5 ms) is under
//!   `missing_hall = "stale"` a window with no edge — the last speed, edges
//!   0 — which is what the firmware sees when no edge arrives and what it
//!   bounds (the stale-window treatment); it is never interpolated. Under
//!   `"hold"` the previous window is repeated.

use std::collections::BTreeMap;

use serde::Serialize;

use super::mapping::{time_unit_ns, unit_factor, Epoch, Mapping, MissingHall, Source};
use super::{fmt_time, ImportError, RawLog};
use crate::recording::schema::{self, CHANNELS, HALL, TORQUE_DEMAND};
use crate::recording::{Channel, Recording, META_RUN};

/// One value the samples carry.
#[derive(Debug, Clone, PartialEq)]
pub struct Slot {
    pub source: Source,
    /// From the log's unit to the recording field's.
    pub factor: f64,
    /// The recording field's unit and decimals (0 for counts).
    pub unit: String,
    pub decimals: u8,
}

impl Slot {
    /// The largest magnitude the recording holds exactly at the field's
    /// resolution, with room for differences and rebasing: 2^51 units of
    /// its last decimal (counts are exact below 2^53).
    pub fn limit(&self) -> f64 {
        (1u64 << 51) as f64 / 10f64.powi(i32::from(self.decimals))
    }
}

fn decimals_of(topic: &str, field: &str) -> u8 {
    match schema::spec(topic)
        .and_then(|c| c.fields.iter().find(|f| f.name == field))
        .map(|f| f.kind)
    {
        Some(crate::recording::FieldKind::Number { decimals }) => decimals,
        _ => 0,
    }
}

/// The values of a sample, in order: torque, Hall speed, then the Hall
/// edges and position when mapped, then the extras.
#[derive(Debug, Clone, PartialEq)]
pub struct Slots {
    pub list: Vec<Slot>,
    pub edges: Option<usize>,
    pub position: Option<usize>,
    /// (topic, field, index) of each extra.
    pub extras: Vec<(String, String, usize)>,
}

pub const TORQUE: usize = 0;
pub const SPEED: usize = 1;

impl Slots {
    /// The slots of a mapping (already validated).
    pub fn of(m: &Mapping) -> Slots {
        let slot = |s: &Source, to: &str, decimals: u8| Slot {
            source: s.clone(),
            factor: unit_factor(&s.unit, to).unwrap_or(1.0),
            unit: to.to_string(),
            decimals,
        };
        let mut list = vec![
            slot(&m.torque, "Nm", decimals_of(TORQUE_DEMAND, "torque_nm")),
            slot(&m.hall.speed, "rpm", decimals_of(HALL, "speed_rpm")),
        ];
        let mut push = |s: &Option<Source>| {
            s.as_ref().map(|s| {
                list.push(slot(s, "edges", 0));
                list.len() - 1
            })
        };
        let edges = push(&m.hall.edges);
        let position = push(&m.hall.position);
        let mut extras = Vec::new();
        for x in &m.extra {
            let unit = schema::spec(&x.topic)
                .and_then(|c| c.fields.iter().find(|f| f.name == x.field))
                .map(|f| f.unit)
                .unwrap_or("");
            list.push(slot(&x.source, unit, decimals_of(&x.topic, &x.field)));
            extras.push((x.topic.clone(), x.field.clone(), list.len() - 1));
        }
        Slots {
            list,
            edges,
            position,
            extras,
        }
    }
}

/// What an import did, for the user and for the recording's metadata.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub lines: usize,
    pub samples: usize,
    pub skipped: usize,
    pub skipped_what: String,
    pub period_us: u32,
    pub duration_s: f64,
    /// Grid slots without a sample, and the longest gap between samples.
    pub dropped: u64,
    pub longest_gap_ms: f64,
    pub max_gap_ms: u32,
    /// Samples off the grid (snapped), and the largest offset.
    pub snapped: usize,
    pub max_jitter_us: f64,
    pub jitter_tolerance_us: u32,
    /// Counter wraps unwrapped: the time counter, and each value counter.
    pub time_wraps: u64,
    pub counter_wraps: BTreeMap<String, u64>,
    /// Torque frames: taken from a sample at that millisecond, or held.
    pub torque_frames: usize,
    pub torque_exact: usize,
    pub torque_held: usize,
    /// Hall windows: with a sample at their end, and without (stale or held).
    pub hall_windows: usize,
    pub hall_sampled: usize,
    pub hall_missing: usize,
    pub missing_hall: String,
    /// Extra channels written, with their sample counts.
    pub extras: BTreeMap<String, usize>,
    pub notes: Vec<String>,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "read {} lines: {} samples, {} skipped{}",
            self.lines,
            self.samples,
            self.skipped,
            if self.skipped > 0 {
                format!(" ({})", self.skipped_what)
            } else {
                String::new()
            }
        )?;
        writeln!(
            f,
            "time: {:.3} s on a {} µs grid; {} samples snapped (largest {:.1} µs, tolerance {} µs); {} time-counter wraps unwrapped",
            self.duration_s, self.period_us, self.snapped, self.max_jitter_us, self.jitter_tolerance_us, self.time_wraps
        )?;
        writeln!(
            f,
            "dropped: {} grid slots; longest gap {:.3} ms (limit {} ms)",
            self.dropped, self.longest_gap_ms, self.max_gap_ms
        )?;
        for (name, n) in &self.counter_wraps {
            writeln!(f, "counter {name}: {n} wraps unwrapped")?;
        }
        writeln!(
            f,
            "torque: {} frames of 1 ms, {} from a sample at that time, {} held (zero-order hold)",
            self.torque_frames, self.torque_exact, self.torque_held
        )?;
        writeln!(
            f,
            "hall: {} windows of 5 ms, {} with a sample at their end, {} without ({})",
            self.hall_windows, self.hall_sampled, self.hall_missing, self.missing_hall
        )?;
        for (topic, n) in &self.extras {
            writeln!(f, "extra {topic}: {n} samples (zero-order hold)")?;
        }
        for n in &self.notes {
            writeln!(f, "note: {n}")?;
        }
        Ok(())
    }
}

/// Parses a decimal number (`-12.345`, no exponent) in a unit of `unit_ns`
/// nanoseconds into integer nanoseconds, exactly (digits beyond 1 ns are
/// rounded half away from zero).
pub fn parse_decimal_ns(s: &str, unit_ns: i64) -> Option<i128> {
    let s = s.trim();
    let (neg, body) = match s.strip_prefix('-') {
        Some(b) => (true, b),
        None => (false, s.strip_prefix('+').unwrap_or(s)),
    };
    let (int, frac) = body.split_once('.').unwrap_or((body, ""));
    if (int.is_empty() && frac.is_empty())
        || !int.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
        || int.len() > 20
    {
        return None;
    }
    let unit = unit_ns as i128;
    let mut ns: i128 = if int.is_empty() {
        0
    } else {
        int.parse::<i128>().ok()?
    };
    ns = ns.checked_mul(unit)?;
    // the fraction: digits × unit / 10^len, rounded
    let frac = &frac[..frac.len().min(30)];
    if !frac.is_empty() {
        let num: i128 = frac.parse().ok()?;
        let den = 10i128.checked_pow(frac.len() as u32)?;
        let part = (num.checked_mul(unit)? * 2 + den) / (2 * den);
        ns = ns.checked_add(part)?;
    }
    // 2^62 ns is 146 years: no drive time
    if ns > 1i128 << 62 {
        return None;
    }
    Some(if neg { -ns } else { ns })
}

fn round_div(a: i128, b: i128) -> i128 {
    let q = a.div_euclid(b);
    let r = a.rem_euclid(b);
    if 2 * r >= b {
        q + 1
    } else {
        q
    }
}

/// What a pass over a log counted besides its samples.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Counts {
    /// Lines read.
    pub lines: usize,
    /// Lines skipped, and what they were.
    pub skipped: usize,
    pub skipped_what: String,
}

/// Appends a block of resampled channels to the channels so far (the
/// in-memory import: the whole recording from its blocks).
pub(crate) fn append_block(channels: &mut Vec<Channel>, block: &[Channel]) {
    if channels.is_empty() {
        channels.extend_from_slice(block);
    } else {
        for (c, b) in channels.iter_mut().zip(block) {
            c.times_ns.extend_from_slice(&b.times_ns);
            c.values.extend_from_slice(&b.values);
        }
    }
}

impl RawLog {
    /// Reads every sample of a log into memory (the in-memory path;
    /// `import` itself streams the log).
    pub fn read_all(log: &mut dyn Samples) -> Result<RawLog, ImportError> {
        let mut samples = Vec::new();
        let c = log.each(&mut |s| {
            samples.push(s.clone());
            Ok(())
        })?;
        Ok(RawLog {
            samples,
            lines: c.lines,
            skipped: c.skipped,
            skipped_what: c.skipped_what,
        })
    }
}

/// A log's samples, read again for each pass of [`resample_into`]: from
/// memory ([`RawLog`]) or from the file, a record at a time.
pub trait Samples {
    /// Hands every sample to `f` in the log's order; the first error (the
    /// log's or `f`'s) ends the pass.
    fn each(
        &mut self,
        f: &mut dyn FnMut(&super::RawSample) -> Result<(), ImportError>,
    ) -> Result<Counts, ImportError>;
}

impl Samples for &RawLog {
    fn each(
        &mut self,
        f: &mut dyn FnMut(&super::RawSample) -> Result<(), ImportError>,
    ) -> Result<Counts, ImportError> {
        for s in &self.samples {
            f(s)?;
        }
        Ok(Counts {
            lines: self.lines,
            skipped: self.skipped,
            skipped_what: self.skipped_what.clone(),
        })
    }
}

/// A time counter that wraps at a modulus, unwrapped sample by sample: a
/// step back over half the range is a wrap.
#[derive(Default)]
struct TimeUnwrap {
    offset: i128,
    wraps: u64,
    prev: Option<i128>,
}

impl TimeUnwrap {
    fn next(&mut self, raw: i128, modulus: Option<i128>) -> i128 {
        if let (Some(m), Some(p)) = (modulus, self.prev) {
            if raw - p < -m / 2 {
                self.offset += m;
                self.wraps += 1;
            }
        }
        self.prev = Some(raw);
        raw + self.offset
    }
}

/// A value counter that wraps at a modulus, unwrapped sample by sample: a
/// step over half the range either way is a wrap.
#[derive(Default, Clone)]
struct CounterUnwrap {
    offset: f64,
    wraps: u64,
    prev: Option<f64>,
}

impl CounterUnwrap {
    fn next(&mut self, raw: f64, modulus: f64) -> f64 {
        if let Some(p) = self.prev {
            let d = raw - p;
            if d < -modulus / 2.0 {
                self.offset += modulus;
                self.wraps += 1;
            } else if d > modulus / 2.0 {
                self.offset -= modulus;
                self.wraps += 1;
            }
        }
        self.prev = Some(raw);
        raw + self.offset
    }
}

/// The values of a sample as the recording takes them: counters unwrapped
/// (`state`, one per slot), scaled into the field's unit.
fn scaled(slots: &Slots, state: &mut [CounterUnwrap], raw: &[f64], out: &mut Vec<f64>) {
    out.clear();
    for ((slot, st), &r) in slots.list.iter().zip(state.iter_mut()).zip(raw) {
        let mut v = r;
        if let Some(w) = slot.source.wrap {
            v = st.next(r, w);
        }
        v *= slot.source.scale * slot.factor;
        out.push(v);
    }
}

/// Hands a block to the sink and empties the channels for the next.
fn flush(
    channels: &mut [Channel],
    sink: &mut dyn FnMut(&[Channel]) -> Result<(), ImportError>,
) -> Result<(), ImportError> {
    sink(channels)?;
    for c in channels.iter_mut() {
        c.times_ns.clear();
        c.values.clear();
    }
    Ok(())
}

/// Rows handed on to the sink at a time (torque frames of 1 ms).
const BLOCK_FRAMES: usize = 8192;

/// Puts the samples of `raw` on the grid and resamples them into a
/// recording, under the mapping's policies (in memory: the tests', the
/// fuzzer's and [`super::import`]'s form of [`resample_into`]).
pub fn resample(
    raw: &RawLog,
    file: &str,
    m: &Mapping,
    slots: &Slots,
) -> Result<(Recording, Report), ImportError> {
    let mut channels: Vec<Channel> = Vec::new();
    let report = resample_into(&mut &*raw, file, m, slots, &mut |block| {
        append_block(&mut channels, block);
        Ok(())
    })?;
    let metadata = BTreeMap::from([(META_RUN.to_string(), run_metadata(file))]);
    Ok((Recording { channels, metadata }, report))
}

/// The `drivebench.run` metadata record of an imported recording.
pub fn run_metadata(file: &str) -> BTreeMap<String, String> {
    BTreeMap::from([
        (
            "drivebench_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        ("kind".to_string(), "field".to_string()),
        ("source".to_string(), file.to_string()),
    ])
}

/// The channels an import writes: torque, Hall, then each mapped extra
/// topic in [`CHANNELS`] order with the slot of each of its fields.
fn channel_plan(file: &str, slots: &Slots) -> Result<(Vec<Channel>, Vec<Vec<usize>>), ImportError> {
    let mut channels = vec![
        Channel::from_spec(schema::spec(TORQUE_DEMAND).expect("known topic")),
        Channel::from_spec(schema::spec(HALL).expect("known topic")),
    ];
    let mut indices = Vec::new();
    let mut by_topic: BTreeMap<&str, Vec<(&str, usize)>> = BTreeMap::new();
    for (topic, field, k) in &slots.extras {
        by_topic.entry(topic).or_default().push((field, *k));
    }
    for spec in CHANNELS {
        let Some(mapped) = by_topic.get(spec.topic) else {
            continue;
        };
        let mut index = Vec::new();
        for f in spec.fields {
            let k = mapped
                .iter()
                .find(|(name, _)| *name == f.name)
                .map(|x| x.1)
                .ok_or_else(|| {
                    ImportError::new(
                        file,
                        format!(
                            "extra channel {}: field `{}` is not mapped (a channel needs all its fields: {})",
                            spec.topic,
                            f.name,
                            spec.fields.iter().map(|f| f.name).collect::<Vec<_>>().join(", ")
                        ),
                    )
                })?;
            index.push(k);
        }
        channels.push(Channel::from_spec(spec));
        indices.push(index);
    }
    Ok((channels, indices))
}

/// The first bad value of a slot: not finite, or beyond the recording's
/// limit (the former wins, as it is checked over the whole log first).
#[derive(Default, Clone)]
struct FirstBad {
    nonfinite: Option<ImportError>,
    beyond: Option<ImportError>,
}

/// Puts the samples on the grid and resamples them onto the firmware's
/// rates, handing the recording's channels to `sink` a block at a time
/// (every row before some time, nothing at or after it that a later block
/// holds: as [`crate::recording::StreamEncoder::rows`] takes them). Three
/// passes over the samples, none of which keeps them: the grid's phase;
/// the order, grid, gap and value checks (the errors those of the whole
/// log checked at once, in the same order); the frames. Memory does not
/// grow with the log.
pub fn resample_into(
    src: &mut dyn Samples,
    file: &str,
    m: &Mapping,
    slots: &Slots,
    sink: &mut dyn FnMut(&[Channel]) -> Result<(), ImportError>,
) -> Result<Report, ImportError> {
    let unit_ns = time_unit_ns(&m.time.unit).unwrap_or(1) as i128;
    let modulus = match m.time.wrap {
        Some(w) => {
            let modulus = (w * unit_ns as f64).round() as i128;
            if modulus <= 0 {
                Err(w)
            } else {
                Ok(Some(modulus))
            }
        }
        None => Ok(None),
    };
    let wrap = modulus.unwrap_or(None);
    // pass 1: the grid's phase, the mean offset of the samples from a
    // grid through the first one (whose own time has jitter too)
    let p = m.log.period_us as i128 * 1000;
    let (mut n, mut first, mut r) = (0usize, None::<i128>, 0i128);
    let mut tu = TimeUnwrap::default();
    src.each(&mut |s| {
        let t = tu.next(s.time_ns, wrap);
        let t0 = *first.get_or_insert(t);
        let d = t - t0;
        r += d - round_div(d, p) * p;
        n += 1;
        Ok(())
    })?;
    if n < 2 {
        return Err(ImportError::new(
            file,
            format!("{n} samples: a recording needs at least two"),
        ));
    }
    if let Err(w) = modulus {
        return Err(ImportError::new(
            file,
            format!("time.wrap {w} is below 1 ns"),
        ));
    }
    let first = first.unwrap_or(0);
    let epoch = match &m.time.epoch {
        Epoch::First => first,
        Epoch::At(e) => parse_decimal_ns(e, unit_ns as i64).ok_or_else(|| {
            ImportError::new(file, format!("time.epoch `{e}` is not a decimal number"))
        })?,
    };
    let phase = first - epoch + round_div(r, n as i128);
    // pass 2: order, grid, gaps; the first bad value of each slot
    let tol = m.policy.jitter_tolerance_us as i128 * 1000;
    let max_gap = m.policy.max_gap_ms as i128 * 1_000_000;
    let (mut snapped, mut max_jitter, mut dropped, mut longest) = (0usize, 0i128, 0u64, 0i128);
    let mut tu = TimeUnwrap::default();
    let mut prev: Option<(i128, i128, usize)> = None; // time, slot, line
    let mut n0 = None::<i128>;
    let mut bad = vec![FirstBad::default(); slots.list.len()];
    let mut state = vec![CounterUnwrap::default(); slots.list.len()];
    let mut vals = Vec::with_capacity(slots.list.len());
    src.each(&mut |s| {
        let t = tu.next(s.time_ns, wrap) - epoch;
        let line = format!("line {}", s.line);
        if let Some((pt, _, pl)) = prev {
            if t <= pt {
                return Err(ImportError::at(
                    file,
                    line,
                    format!(
                        "time goes {} ({} after {} on line {pl}): timestamps must strictly increase",
                        if t == pt { "nowhere" } else { "backwards" },
                        fmt_time(t),
                        fmt_time(pt),
                    ),
                )
                .time(t));
            }
        }
        let k = round_div(t - phase, p);
        let jitter = t - phase - k * p;
        if jitter.abs() > tol {
            return Err(ImportError::at(
                file,
                line,
                format!(
                    "{:.1} µs off the {} µs logging grid (policy.jitter_tolerance_us = {})",
                    jitter as f64 / 1000.0,
                    m.log.period_us,
                    m.policy.jitter_tolerance_us
                ),
            )
            .time(t));
        }
        if jitter != 0 {
            snapped += 1;
            max_jitter = max_jitter.max(jitter.abs());
        }
        if let Some((_, pk, pl)) = prev {
            if k == pk {
                return Err(ImportError::at(
                    file,
                    line,
                    format!(
                        "two samples in one {} µs grid slot (this and line {pl})",
                        m.log.period_us,
                    ),
                )
                .time(t));
            }
            let gap = (k - pk) * p;
            if gap > max_gap {
                return Err(ImportError::at(
                    file,
                    line,
                    format!(
                        "gap of {:.3} ms since the sample on line {pl} (policy.max_gap_ms = {})",
                        gap as f64 / 1e6,
                        m.policy.max_gap_ms
                    ),
                )
                .time(t));
            }
            longest = longest.max(gap);
            dropped += (k - pk - 1) as u64;
        }
        n0.get_or_insert(k);
        prev = Some((t, k, s.line));
        // values: finite, counters unwrapped, scaled into the field's unit,
        // within what the recording holds exactly (an integer below 2^53
        // at the field's resolution)
        scaled(slots, &mut state, &s.values, &mut vals);
        for (j, slot) in slots.list.iter().enumerate() {
            let b = &mut bad[j];
            if b.nonfinite.is_some() {
                continue;
            }
            let place = || format!("{line}, {}", slot.source.name());
            if !s.values[j].is_finite() {
                b.nonfinite = Some(
                    ImportError::at(
                        file,
                        place(),
                        format!("value {} is not a finite number", s.values[j]),
                    )
                    .time(t),
                );
                continue;
            }
            let limit = slot.limit();
            let v = vals[j];
            if b.beyond.is_none() && (v.is_nan() || v.abs() >= limit) {
                b.beyond = Some(
                    ImportError::at(
                        file,
                        place(),
                        format!(
                            "value {} ({v} {}) is beyond what a recording holds (|v| < {limit:e})",
                            s.values[j], slot.unit
                        ),
                    )
                    .time(t),
                );
            }
        }
        Ok(())
    })?;
    let (Some(n0), Some((_, last, _))) = (n0, prev) else {
        unreachable!("two samples or more");
    };
    let end = ((last - n0) * p) as i64;
    if end < 5_000_000 {
        return Err(ImportError::new(
            file,
            format!(
                "the log spans {}: a recording needs at least one 5 ms Hall window",
                fmt_time(end as i128)
            ),
        ));
    }
    for b in &bad {
        if let Some(e) = b.nonfinite.clone().or_else(|| b.beyond.clone()) {
            return Err(e);
        }
    }
    let counter_wraps: BTreeMap<String, u64> = slots
        .list
        .iter()
        .zip(&state)
        .filter(|(s, _)| s.source.wrap.is_some())
        .map(|(s, st)| (s.source.name(), st.wraps))
        .collect();
    let (mut channels, extra_index) = channel_plan(file, slots)?;
    // pass 3: the frames, each channel's rows from the sample in effect
    let mut gen = Frames::new(m, slots, end, extra_index);
    let mut tu = TimeUnwrap::default();
    let mut state = vec![CounterUnwrap::default(); slots.list.len()];
    let mut cur: Option<(i64, Vec<f64>)> = None;
    let mut vals = Vec::with_capacity(slots.list.len());
    let counts = src.each(&mut |s| {
        let t = tu.next(s.time_ns, wrap) - epoch;
        let g = ((round_div(t - phase, p) - n0) * p) as i64;
        scaled(slots, &mut state, &s.values, &mut vals);
        if let Some((cg, cv)) = &cur {
            gen.until(g, *cg, cv, &mut channels);
            if channels[0].len() >= BLOCK_FRAMES {
                flush(&mut channels, sink)?;
            }
        }
        match &mut cur {
            Some((cg, cv)) => {
                *cg = g;
                cv.clone_from(&vals);
            }
            None => cur = Some((g, vals.clone())),
        }
        Ok(())
    })?;
    let (cg, cv) = cur.expect("two samples or more");
    gen.until(end + 1, cg, &cv, &mut channels);
    flush(&mut channels, sink)?;
    let mut notes = Vec::new();
    if m.log.period_us > 5000 && m.policy.missing_hall == MissingHall::Stale {
        notes.push(format!(
            "the log ({} µs) is slower than the 5 ms Hall window: with missing_hall = \"stale\" \
             the windows between its samples see no edge; \"hold\" repeats the last sample",
            m.log.period_us
        ));
    }
    Ok(Report {
        lines: counts.lines,
        samples: n,
        skipped: counts.skipped,
        skipped_what: counts.skipped_what,
        period_us: m.log.period_us,
        duration_s: end as f64 * 1e-9,
        dropped,
        longest_gap_ms: longest as f64 / 1e6,
        max_gap_ms: m.policy.max_gap_ms,
        snapped,
        max_jitter_us: max_jitter as f64 / 1000.0,
        jitter_tolerance_us: m.policy.jitter_tolerance_us,
        time_wraps: tu.wraps,
        counter_wraps,
        torque_frames: gen.torque_frames,
        torque_exact: gen.exact,
        torque_held: gen.torque_frames - gen.exact,
        hall_windows: gen.sampled + gen.missing,
        hall_sampled: gen.sampled,
        hall_missing: gen.missing,
        missing_hall: match m.policy.missing_hall {
            MissingHall::Stale => "stale: no edge",
            MissingHall::Hold => "hold: previous window repeated",
        }
        .to_string(),
        extras: gen.extras,
        notes,
    })
}

/// The frames of every channel, made as the samples go by: each frame at
/// `t` from the sample in effect (the newest one at or before `t`).
struct Frames<'a> {
    m: &'a Mapping,
    slots: &'a Slots,
    end: i64,
    /// The next frame's time: torque, Hall, each extra.
    next: Vec<i64>,
    extra_index: Vec<Vec<usize>>,
    torque_frames: usize,
    exact: usize,
    sampled: usize,
    missing: usize,
    prev: Option<[f64; 3]>,
    position_from_edges: f64,
    pos0: Option<f64>,
    extras: BTreeMap<String, usize>,
    row: Vec<f64>,
}

impl<'a> Frames<'a> {
    fn new(m: &'a Mapping, slots: &'a Slots, end: i64, extra_index: Vec<Vec<usize>>) -> Self {
        Frames {
            m,
            slots,
            end,
            next: vec![0; 2 + extra_index.len()],
            extra_index,
            torque_frames: 0,
            exact: 0,
            sampled: 0,
            missing: 0,
            prev: None,
            position_from_edges: 0.0,
            pos0: None,
            extras: BTreeMap::new(),
            row: Vec::new(),
        }
    }

    /// Every frame before `before` (and not after the end) from the sample
    /// at grid time `g` with values `v`.
    fn until(&mut self, before: i64, g: i64, v: &[f64], ch: &mut [Channel]) {
        let stop = before.min(self.end + 1);
        // torque: zero-order hold onto 1 ms
        while self.next[0] < stop {
            let t = self.next[0];
            if g == t {
                self.exact += 1;
            }
            ch[0].push(t, &[v[TORQUE]]);
            self.torque_frames += 1;
            self.next[0] += 1_000_000;
        }
        // Hall: the sample in effect at each 5 ms window's end
        while self.next[1] < stop {
            let t = self.next[1];
            let row = if let Some(p) = self.prev.filter(|_| g != t) {
                self.missing += 1;
                match self.m.policy.missing_hall {
                    MissingHall::Stale => [p[0], 0.0, p[2]],
                    MissingHall::Hold => p,
                }
            } else {
                self.sampled += 1;
                let speed = v[SPEED];
                let pos = match self.slots.position {
                    Some(k) => {
                        let p0 = *self.pos0.get_or_insert(v[k].round());
                        v[k].round() - p0
                    }
                    None => {
                        let e = self.slots.edges.map_or(0.0, |k| v[k].round().abs());
                        self.position_from_edges += e * speed.signum();
                        self.position_from_edges
                    }
                };
                let edges = match (self.slots.edges, self.prev) {
                    (Some(k), _) => v[k].round().abs(),
                    (None, Some(p)) => (pos - p[2]).abs(),
                    (None, None) => 0.0,
                };
                [speed, edges, pos]
            };
            ch[1].push(t, &row);
            self.prev = Some(row);
            self.next[1] += 5_000_000;
        }
        // extras: zero-order hold at each channel's period
        for (x, index) in self.extra_index.iter().enumerate() {
            let c = &mut ch[2 + x];
            while self.next[2 + x] < stop {
                let t = self.next[2 + x];
                self.row.clear();
                self.row.extend(index.iter().map(|&k| v[k]));
                c.push(t, &self.row);
                *self.extras.entry(c.topic.clone()).or_default() += 1;
                self.next[2 + x] += c.period_ns;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimal_times_are_exact() {
        assert_eq!(
            parse_decimal_ns("1703059200.000001", 1_000_000_000),
            Some(1_703_059_200_000_001_000)
        );
        assert_eq!(parse_decimal_ns("-0.5", 1_000_000), Some(-500_000));
        assert_eq!(parse_decimal_ns("12", 1000), Some(12_000));
        assert_eq!(parse_decimal_ns(".25", 1000), Some(250));
        assert_eq!(parse_decimal_ns("0.0000000005", 1_000_000_000), Some(1));
        for bad in [
            "",
            ".",
            "1e3",
            "1.2.3",
            "abc",
            "--1",
            "1 2",
            "99999999999999999999999",
        ] {
            assert_eq!(parse_decimal_ns(bad, 1_000_000_000), None, "{bad}");
        }
    }

    fn mapping(period_us: u32, missing: &str) -> Mapping {
        let text = format!(
            "[log]\nformat = \"csv\"\nperiod_us = {period_us}\n[time]\ncolumn = \"t\"\nunit = \"us\"\n\
             [torque]\ncolumn = \"q\"\nunit = \"Nm\"\n[hall]\nspeed = {{ column = \"w\", unit = \"rpm\" }}\n\
             position = {{ column = \"p\", unit = \"edges\", wrap = 256 }}\n\
             [policy]\njitter_tolerance_us = {}\nmissing_hall = \"{missing}\"\n",
            period_us / 4
        );
        Mapping::parse(&text, "m.toml").unwrap()
    }

    /// Samples every `period_us` for 20 ms, skipping `drop`: torque = the
    /// sample's time in ms, speed = 100 × the 5 ms window it belongs to,
    /// the 8-bit position counter advancing 100 edges a window (it wraps).
    fn log(period_us: i128, drop: &[i128]) -> RawLog {
        let mut samples = Vec::new();
        let mut t = 0;
        while t <= 20_000 {
            if !drop.contains(&t) {
                let window = (t / 5000) as f64;
                samples.push(super::super::RawSample {
                    line: samples.len() + 2,
                    time_ns: 7_000_000 + t * 1000 + if t % 2000 == 0 { 40_000 } else { 0 },
                    values: vec![t as f64 / 1000.0, 100.0 * window, (100.0 * window) % 256.0],
                });
            }
            t += period_us;
        }
        RawLog {
            samples,
            ..RawLog::default()
        }
    }

    fn run(period_us: u32, drop: &[i128], missing: &str) -> (Recording, Report) {
        let m = mapping(period_us, missing);
        resample(&log(period_us as i128, drop), "log.csv", &m, &Slots::of(&m)).unwrap()
    }

    #[test]
    fn torque_is_held_and_decimated_and_hall_takes_the_window_end() {
        // 500 µs: the torque of each millisecond is the sample at it; a
        // dropped sample holds the one before
        let (rec, r) = run(500, &[3000], "stale");
        let q = rec.torque_demand().unwrap();
        assert_eq!(q.values[..6], [0.0, 1.0, 2.0, 2.5, 4.0, 5.0]);
        assert_eq!((r.dropped, r.torque_held), (1, 1));
        assert!(r.snapped > 0 && r.max_jitter_us < 40.0, "{r:?}");
        let w = rec.hall_speed().unwrap();
        assert_eq!(w.values, [0.0, 100.0, 200.0, 300.0, 400.0]);
        let e = rec.series(HALL, "edges").unwrap();
        assert_eq!(e.values, [0.0, 100.0, 100.0, 100.0, 100.0]);
        let p = rec.series(HALL, "position_edges").unwrap();
        assert_eq!(p.values, [0.0, 100.0, 200.0, 300.0, 400.0], "unwrapped");
        assert_eq!(r.counter_wraps.values().sum::<u64>(), 1);
    }

    #[test]
    fn a_dropped_window_end_is_stale_or_held_never_interpolated() {
        // the 10 ms sample is dropped: the 9 ms one is in effect
        let (rec, r) = run(1000, &[10_000], "stale");
        assert_eq!((r.hall_sampled, r.hall_missing), (4, 1));
        let w = rec.hall_speed().unwrap();
        let e = rec.series(HALL, "edges").unwrap();
        assert_eq!(w.values, [0.0, 100.0, 100.0, 300.0, 400.0]);
        assert_eq!(e.values, [0.0, 100.0, 0.0, 200.0, 100.0]);
        let (rec, _) = run(1000, &[10_000], "hold");
        let e = rec.series(HALL, "edges").unwrap();
        assert_eq!(
            rec.hall_speed().unwrap().values,
            [0.0, 100.0, 100.0, 300.0, 400.0]
        );
        assert_eq!(e.values, [0.0, 100.0, 100.0, 200.0, 100.0]);
    }

    #[test]
    fn a_log_slower_than_the_hall_window_holds_between_samples() {
        let (rec, r) = run(10_000, &[], "hold");
        assert_eq!(
            rec.hall_speed().unwrap().values,
            [0.0, 0.0, 200.0, 200.0, 400.0]
        );
        assert_eq!(
            rec.torque_demand().unwrap().values[9..12],
            [0.0, 10.0, 10.0]
        );
        assert_eq!(r.hall_missing, 2);
        let (_, r) = run(10_000, &[], "stale");
        assert_eq!(r.notes.len(), 1, "{:?}", r.notes);
    }

    #[test]
    fn counters_unwrap_both_ways() {
        let mut c = CounterUnwrap::default();
        let v: Vec<f64> = [250.0, 254.0, 2.0, 6.0, 1.0, 253.0, 250.0]
            .iter()
            .map(|&x| c.next(x, 256.0))
            .collect();
        assert_eq!(c.wraps, 2);
        assert_eq!(v, vec![250.0, 254.0, 258.0, 262.0, 257.0, 253.0, 250.0]);
        let mut u = TimeUnwrap::default();
        let t: Vec<i128> = [65_000, 65_530, 4, 500]
            .iter()
            .map(|&x| u.next(x, Some(65_536)))
            .collect();
        assert_eq!(u.wraps, 1);
        assert_eq!(t, vec![65_000, 65_530, 65_540, 66_036]);
    }
}
