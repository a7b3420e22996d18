//! SVG plots for the HTML reports, drawn with `plotters`' SVG backend only
//! (no font files, no C: text is left to the browser): line charts of
//! series against time, and a histogram with a budget line. Long series are
//! decimated to a few hundred points, keeping each bucket's extremes.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::cpu::CycleHistogram;

/// Chart size in SVG pixels.
const WIDTH: u32 = 900;
const HEIGHT: u32 = 260;

/// A line to draw.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    /// Stroke width in pixels: the reference drawn wide under the replay,
    /// so both show where they coincide.
    pub width: u32,
}

pub const GOLDEN: RGBColor = RGBColor(140, 140, 140);
pub const NOW: RGBColor = RGBColor(200, 30, 30);
pub const TRUTH: RGBColor = RGBColor(100, 100, 100);
pub const ESTIMATE: RGBColor = RGBColor(30, 90, 200);

/// At most about `max_points` points of `(x, y)`: each bucket of
/// consecutive points keeps its first, lowest and highest (a one-frame
/// spike survives decimation), in x order.
pub fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let buckets = (max_points / 3).max(1);
    if points.len() <= max_points {
        return points.to_vec();
    }
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(buckets * 3);
    for chunk in points.chunks(per) {
        let lo = chunk
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("chunk not empty");
        let hi = chunk
            .iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("chunk not empty");
        let mut keep = [chunk[0], *lo, *hi];
        keep.sort_by(|a, b| a.0.total_cmp(&b.0));
        for p in keep {
            if out.last() != Some(&p) {
                out.push(p);
            }
        }
    }
    out
}

/// [`decimate`] of a series that streams, in memory bounded by
/// `max_points` whatever its length: the points are kept in buckets of a
/// width (in points) that doubles, two buckets merged into one, whenever
/// [`HELD`] × `max_points` of them are held; at the end the buckets are
/// merged in groups to at most `max_points / 3`. Each bucket keeps its
/// first, lowest and highest point, as [`decimate`]'s do, so a one-frame
/// spike survives. The result is [`decimate`]'s when the series has at
/// most [`HELD`] × `max_points` points (7,200 for a drive's plot: 7.2 s),
/// or when [`decimate`]'s bucket width (the length over `max_points / 3`,
/// rounded up) is a power of two; otherwise the buckets are a little wider
/// (at most about 1 + 2 / (3 [`HELD`]) times: for a 10 min drive, 2048
/// frames instead of 2001): the same curve, a few per cent fewer points.
/// [`Decimator`]'s buckets held, per point it gives at most.
pub const HELD: usize = 8;

#[derive(Debug, Clone)]
pub struct Decimator {
    max_points: usize,
    /// Buckets held at most.
    capacity: usize,
    /// Points per bucket (a power of two).
    width: usize,
    buckets: Vec<Bucket>,
    /// Points in the last bucket.
    filled: usize,
}

/// A bucket of consecutive points: its first, lowest and highest.
#[derive(Debug, Clone, Copy)]
struct Bucket {
    first: (f64, f64),
    lo: (f64, f64),
    hi: (f64, f64),
}

impl Bucket {
    fn of(p: (f64, f64)) -> Bucket {
        Bucket {
            first: p,
            lo: p,
            hi: p,
        }
    }

    /// `later` merged in, with [`decimate`]'s ties: the first lowest and
    /// the last highest.
    fn merge(&mut self, later: &Bucket) {
        if later.lo.1.total_cmp(&self.lo.1).is_lt() {
            self.lo = later.lo;
        }
        if later.hi.1.total_cmp(&self.hi.1).is_ge() {
            self.hi = later.hi;
        }
    }
}

impl Decimator {
    pub fn new(max_points: usize) -> Decimator {
        Decimator {
            max_points: max_points.max(3),
            capacity: HELD * max_points.max(3),
            width: 1,
            buckets: Vec::new(),
            filled: 0,
        }
    }

    /// The next point (in x order).
    pub fn push(&mut self, p: (f64, f64)) {
        if self.filled > 0 && self.filled < self.width {
            let last = self.buckets.last_mut().expect("a bucket being filled");
            last.merge(&Bucket::of(p));
            self.filled += 1;
            return;
        }
        if self.buckets.len() == self.capacity {
            self.halve();
        }
        if self.filled > 0 && self.filled < self.width {
            self.push(p);
            return;
        }
        self.buckets.push(Bucket::of(p));
        self.filled = 1;
    }

    /// Buckets merged in pairs: twice as wide.
    fn halve(&mut self) {
        let merged: Vec<Bucket> = self
            .buckets
            .chunks(2)
            .map(|pair| {
                let mut b = pair[0];
                if let Some(later) = pair.get(1) {
                    b.merge(later);
                }
                b
            })
            .collect();
        // the last pair whole, else its one bucket half-filled
        self.filled = if self.buckets.len().is_multiple_of(2) {
            self.width * 2
        } else {
            self.filled
        };
        self.buckets = merged;
        self.width *= 2;
    }

    /// Points pushed so far.
    pub fn len(&self) -> usize {
        match self.buckets.len() {
            0 => 0,
            n => (n - 1) * self.width + self.filled,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The decimated series.
    pub fn points(&self) -> Vec<(f64, f64)> {
        if self.len() <= self.max_points {
            return self.buckets.iter().map(|b| b.first).collect();
        }
        let keep = (self.max_points / 3).max(1);
        let group = self.buckets.len().div_ceil(keep);
        let mut out = Vec::with_capacity(keep * 3);
        for run in self.buckets.chunks(group) {
            let mut b = run[0];
            for later in &run[1..] {
                b.merge(later);
            }
            let mut points = [b.first, b.lo, b.hi];
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            for p in points {
                if out.last() != Some(&p) {
                    out.push(p);
                }
            }
        }
        out
    }
}

/// The range of `values` padded by 5 % (and never empty).
fn padded(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.05)
        .max(hi.abs().max(lo.abs()) * 1e-9)
        .max(1e-9);
    (lo - pad)..(hi + pad)
}

fn svg_error<E: std::fmt::Debug>(e: E) -> String {
    format!("drawing the plot: {e:?}")
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The legend, then the drawing flushed into its string.
fn finish<'b>(
    chart: &mut Chart<'b, 'b>,
    root: &DrawingArea<SVGBackend<'b>, Shift>,
    at: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(200, 200, 200))
        .position(at)
        .draw()
        .map_err(svg_error)?;
    root.present().map_err(svg_error)
}

/// A line chart of `series` against x, with a dashed vertical marker at
/// `marker` (the first divergence) when given. Returns the `<svg>` element.
pub fn lines(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    marker: Option<f64>,
) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(svg_error)?;
        let xs = padded(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
        let ys = padded(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(80)
            .build_cartesian_2d(xs.clone(), ys.clone())
            .map_err(svg_error)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_labels(8)
            .y_labels(6)
            .max_light_lines(0)
            .draw()
            .map_err(svg_error)?;
        for s in series {
            let (color, width) = (s.color, s.width);
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.stroke_width(width),
                ))
                .map_err(svg_error)?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], color.stroke_width(width))
                });
        }
        if let Some(m) = marker {
            chart
                .draw_series(DashedLineSeries::new(
                    [(m, ys.start), (m, ys.end)],
                    4,
                    3,
                    RGBColor(230, 140, 0).stroke_width(1),
                ))
                .map_err(svg_error)?
                .label("first divergence")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(230, 140, 0)));
        }
        finish(&mut chart, &root, SeriesLabelPosition::UpperLeft)?;
    }
    Ok(svg)
}

/// A histogram of per-frame cycles (the ledger's count of frames by cycles)
/// in `bin`-cycle bins, with the budget as
/// a vertical line. Returns the `<svg>` element.
pub fn cycle_histogram(
    title: &str,
    cycles: &CycleHistogram,
    bin: u32,
    budget: u32,
) -> Result<String, String> {
    let bin = bin.max(1);
    let lo = cycles.min().unwrap_or(0) / bin * bin;
    let hi = cycles.max().unwrap_or(0).max(budget) / bin * bin + bin;
    let mut counts = vec![0u64; ((hi - lo) / bin) as usize];
    for (c, n) in cycles.iter() {
        counts[((c - lo) / bin) as usize] += n;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.08;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(svg_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(80)
            .build_cartesian_2d(lo as f64..hi as f64, 0.0..top)
            .map_err(svg_error)?;
        chart
            .configure_mesh()
            .x_desc("cycles per 1 ms frame")
            .y_desc("frames")
            .x_labels(10)
            .y_labels(6)
            .max_light_lines(0)
            .draw()
            .map_err(svg_error)?;
        let bars = counts
            .iter()
            .enumerate()
            .filter(|(_, &n)| n > 0)
            .map(|(k, &n)| {
                let x0 = (lo + k as u32 * bin) as f64;
                Rectangle::new([(x0, 0.0), (x0 + bin as f64, n as f64)], ESTIMATE.filled())
            });
        chart
            .draw_series(bars)
            .map_err(svg_error)?
            .label("frames")
            .legend(|(x, y)| Rectangle::new([(x, y - 4), (x + 12, y + 4)], ESTIMATE.filled()));
        chart
            .draw_series(LineSeries::new(
                [(budget as f64, 0.0), (budget as f64, top)],
                NOW.stroke_width(2),
            ))
            .map_err(svg_error)?
            .label(format!("budget {budget} cycles"))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], NOW));
        finish(&mut chart, &root, SeriesLabelPosition::UpperMiddle)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_a_one_frame_spike_and_bounds_the_points() {
        let mut p: Vec<(f64, f64)> = (0..100_000).map(|k| (k as f64, 0.0)).collect();
        p[54_321].1 = 9.0;
        p[77_777].1 = -4.0;
        let d = decimate(&p, 600);
        assert!(d.len() <= 600, "{}", d.len());
        assert!(d.contains(&(54_321.0, 9.0)) && d.contains(&(77_777.0, -4.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(decimate(&p[..10], 600), p[..10].to_vec());
    }

    fn streamed(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
        let mut d = Decimator::new(max_points);
        for &p in points {
            d.push(p);
        }
        assert_eq!(d.len(), points.len());
        d.points()
    }

    /// The streamed decimation is the whole one when the series fits, and
    /// when its bucket width is a power of two; else buckets at most twice
    /// as wide, the spikes kept, the points bounded and in x order.
    #[test]
    fn streamed_decimation_is_the_whole_one_or_as_faithful() {
        let wave = |n: usize| -> Vec<(f64, f64)> {
            (0..n)
                .map(|k| (k as f64, ((k * 7919) % 1013) as f64 - (k % 17) as f64))
                .collect()
        };
        for n in [
            0,
            1,
            2,
            599,
            900,
            901,
            7200,
            7201,
            12_001,
            300 * 1024,
            300 * 64 + 1 - 64,
        ] {
            let p = wave(n);
            if n <= 7200 || n.div_ceil(300).is_power_of_two() {
                assert_eq!(streamed(&p, 900), decimate(&p, 900), "{n} points");
            }
        }
        let mut p: Vec<(f64, f64)> = (0..600_001).map(|k| (k as f64, 0.0)).collect();
        p[54_321].1 = 9.0;
        p[477_777].1 = -4.0;
        let d = streamed(&p, 900);
        assert!(d.len() <= 900, "{}", d.len());
        assert!(d.contains(&(54_321.0, 9.0)) && d.contains(&(477_777.0, -4.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        assert_eq!(d.first(), Some(&(0.0, 0.0)));
    }

    #[test]
    fn charts_are_svg_with_drawn_paths() {
        let s = Series {
            name: "now".into(),
            points: (0..50)
                .map(|k| (k as f64 * 0.001, (k as f64).sin()))
                .collect(),
            color: NOW,
            width: 1,
        };
        let svg = lines("t", "time, s", "rpm", &[s], Some(0.02)).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.contains("<polyline"),
            "{svg}"
        );
        let mut frames = CycleHistogram::default();
        [1000, 1010, 1500, 2100]
            .into_iter()
            .for_each(|c| frames.record(c));
        let h = cycle_histogram("c", &frames, 25, 2200).unwrap();
        assert!(
            h.contains("<rect") && h.contains("budget 2200 cycles"),
            "{h}"
        );
    }
}
