//! The per-tick cost profile of a replay, from the ledger: per block and per
//! task, cycles per call and share of the frame; per 1 ms frame, mean, p50,
//! p99, max and the worst frame's composition; a text histogram. Host side.

use std::fmt;

use serde::Serialize;

use crate::cpu::{Budget, Cpu, CycleHistogram, Task};

/// One block's line of the profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BlockLine {
    pub block: String,
    pub calls: u64,
    pub cycles: u64,
    pub mean_per_call: f64,
    pub max_per_call: u32,
    /// Cycles per frame, on average.
    pub per_frame: f64,
    /// Share of all cycles.
    pub share: f64,
}

/// One task's line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskLine {
    pub task: &'static str,
    pub cycles: u64,
    pub per_frame: f64,
    pub share: f64,
}

/// Frame statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameLine {
    pub frames: u64,
    pub mean: f64,
    pub p50: u32,
    pub p99: u32,
    pub max: u32,
    pub worst_frame: u64,
    /// The worst frame by block, dearest first.
    pub worst_composition: Vec<(String, u32)>,
    pub over_budget: u64,
}

/// A profile against a budget.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    pub clock_mhz: f64,
    pub budget_cycles: u32,
    pub budget_us: f64,
    pub blocks: Vec<BlockLine>,
    pub tasks: Vec<TaskLine>,
    pub frames: FrameLine,
    /// Histogram of frame cycles: (from, to, frames), `to` exclusive.
    pub histogram: Vec<(u32, u32, u64)>,
}

/// The `p` percentile of the frames' cycles: the frame of rank
/// ceil(p/100 · n), clamped to 1..n, cheapest first (0 with no frames).
fn percentile(h: &CycleHistogram, p: f64) -> u32 {
    let n = h.frames();
    if n == 0 {
        return 0;
    }
    let rank = ((p / 100.0) * n as f64).ceil() as u64;
    h.nth(rank.clamp(1, n)).unwrap_or(0)
}

impl Profile {
    /// The profile of everything `cpu` ran.
    pub fn of(cpu: &Cpu, budget: Budget) -> Profile {
        let ledger = cpu.ledger();
        let stats = ledger.frames();
        let n = stats.frames.max(1) as f64;
        let total = stats.total_cycles.max(1) as f64;
        let mut blocks: Vec<BlockLine> = ledger
            .blocks()
            .filter(|(_, _, s)| s.cycles > 0)
            .map(|(_, name, s)| BlockLine {
                block: name.to_string(),
                calls: s.calls,
                cycles: s.cycles,
                mean_per_call: s.cycles as f64 / s.calls.max(1) as f64,
                max_per_call: s.max_call,
                per_frame: s.cycles as f64 / n,
                share: s.cycles as f64 / total,
            })
            .collect();
        blocks.sort_by(|a, b| b.cycles.cmp(&a.cycles).then(a.block.cmp(&b.block)));
        let tasks = Task::ALL
            .iter()
            .map(|t| TaskLine {
                task: t.name(),
                cycles: stats.by_task[t.index()],
                per_frame: stats.by_task[t.index()] as f64 / n,
                share: stats.by_task[t.index()] as f64 / total,
            })
            .collect();
        let empty = CycleHistogram::default();
        let cycles = ledger.cycle_histogram().unwrap_or(&empty);
        let worst = stats.worst;
        let mut worst_composition: Vec<(String, u32)> = ledger
            .blocks()
            .map(|(id, name, _)| (name.to_string(), stats.worst_by_block[id.index()]))
            .filter(|(_, c)| *c > 0)
            .collect();
        worst_composition.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let max = worst.map_or(0, |w| w.cycles);
        Profile {
            clock_mhz: budget.clock_hz as f64 / 1e6,
            budget_cycles: budget.cycles_per_frame,
            budget_us: budget.cycles_per_frame as f64 / (budget.clock_hz as f64 / 1e6),
            blocks,
            tasks,
            frames: FrameLine {
                frames: stats.frames,
                mean: stats.total_cycles as f64 / n,
                p50: percentile(cycles, 50.0),
                p99: percentile(cycles, 99.0),
                max,
                worst_frame: worst.map_or(0, |w| w.index),
                worst_composition,
                over_budget: stats.over_budget,
            },
            histogram: histogram(cycles, 12),
        }
    }

    /// Cycles as µs at the profile's clock.
    pub fn us(&self, cycles: f64) -> f64 {
        cycles / self.clock_mhz
    }
}

/// `bins` bins of equal width from the cheapest frame to the dearest, the
/// empty ones at the top dropped.
fn histogram(h: &CycleHistogram, bins: u32) -> Vec<(u32, u32, u64)> {
    let (Some(lo), Some(hi)) = (h.min(), h.max()) else {
        return Vec::new();
    };
    let width = ((hi - lo) / bins + 1).max(1);
    let mut out: Vec<(u32, u32, u64)> = (0..bins)
        .map(|b| (lo + b * width, lo + (b + 1) * width, 0))
        .collect();
    for (c, n) in h.iter() {
        let b = ((c - lo) / width).min(bins - 1) as usize;
        out[b].2 += n;
    }
    while out.last().is_some_and(|b| b.2 == 0) {
        out.pop();
    }
    out
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let fr = &self.frames;
        writeln!(
            f,
            "budget {} cycles per 1 ms frame ({:.1} µs at {} MHz)",
            self.budget_cycles, self.budget_us, self.clock_mhz
        )?;
        writeln!(
            f,
            "\n{:<24} {:>9} {:>11} {:>9} {:>11} {:>7}",
            "block", "calls", "cyc/call", "max", "cyc/frame", "share"
        )?;
        for b in &self.blocks {
            // cycles outside any block have no calls to divide by
            let (per_call, max) = if b.calls == 0 {
                ("-".to_string(), "-".to_string())
            } else {
                (
                    format!("{:.1}", b.mean_per_call),
                    b.max_per_call.to_string(),
                )
            };
            writeln!(
                f,
                "{:<24} {:>9} {:>11} {:>9} {:>11.1} {:>6.1}%",
                b.block,
                b.calls,
                per_call,
                max,
                b.per_frame,
                100.0 * b.share
            )?;
        }
        writeln!(f, "\n{:<24} {:>11} {:>7}", "task", "cyc/frame", "share")?;
        for t in &self.tasks {
            writeln!(
                f,
                "{:<24} {:>11.1} {:>6.1}%",
                t.task,
                t.per_frame,
                100.0 * t.share
            )?;
        }
        writeln!(
            f,
            "\nframes {}: mean {:.1} cycles ({:.2} µs), p50 {}, p99 {}, max {} ({:.2} µs) at frame {}; {} over budget",
            fr.frames,
            fr.mean,
            self.us(fr.mean),
            fr.p50,
            fr.p99,
            fr.max,
            self.us(fr.max as f64),
            fr.worst_frame,
            fr.over_budget
        )?;
        let parts: Vec<String> = fr
            .worst_composition
            .iter()
            .map(|(b, c)| format!("{b} {c}"))
            .collect();
        writeln!(f, "worst frame: {}", parts.join(", "))?;
        let peak = self.histogram.iter().map(|b| b.2).max().unwrap_or(1).max(1);
        writeln!(f, "\nframe cycles")?;
        for (lo, hi, n) in &self.histogram {
            let bar = "#".repeat(((*n as f64 / peak as f64) * 50.0).ceil() as usize);
            writeln!(f, "{lo:>6}..{hi:<6} {n:>8} {bar}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn of(frames: &[u32]) -> CycleHistogram {
        let mut h = CycleHistogram::default();
        frames.iter().for_each(|&c| h.record(c));
        h
    }

    /// The percentile as computed from the sorted list of every frame.
    fn sorted_percentile(sorted: &[u32], p: f64) -> u32 {
        if sorted.is_empty() {
            return 0;
        }
        let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
        sorted[rank.clamp(1, sorted.len()) - 1]
    }

    /// The bins as computed from the sorted list of every frame.
    fn sorted_histogram(sorted: &[u32], bins: u32) -> Vec<(u32, u32, u64)> {
        let (Some(&lo), Some(&hi)) = (sorted.first(), sorted.last()) else {
            return Vec::new();
        };
        let width = ((hi - lo) / bins + 1).max(1);
        let mut out: Vec<(u32, u32, u64)> = (0..bins)
            .map(|b| (lo + b * width, lo + (b + 1) * width, 0))
            .collect();
        for &c in sorted {
            out[((c - lo) / width).min(bins - 1) as usize].2 += 1;
        }
        while out.last().is_some_and(|b| b.2 == 0) {
            out.pop();
        }
        out
    }

    fn same_as_sorted(frames: &[u32]) {
        let h = of(frames);
        let mut sorted = frames.to_vec();
        sorted.sort_unstable();
        assert_eq!(h.frames(), sorted.len() as u64);
        assert_eq!(h.min(), sorted.first().copied());
        assert_eq!(h.max(), sorted.last().copied());
        for p in [0.0, 0.1, 1.0, 25.0, 50.0, 90.0, 99.0, 99.9, 100.0] {
            assert_eq!(percentile(&h, p), sorted_percentile(&sorted, p), "p{p}");
        }
        for bins in [1, 7, 12, 80] {
            assert_eq!(histogram(&h, bins), sorted_histogram(&sorted, bins));
        }
        for (k, &c) in sorted.iter().enumerate() {
            assert_eq!(h.nth(k as u64 + 1), Some(c));
        }
        assert_eq!(h.nth(0), None);
        assert_eq!(h.nth(sorted.len() as u64 + 1), None);
    }

    #[test]
    fn percentiles_and_histogram() {
        let v: Vec<u32> = (1..=100).collect();
        let h = of(&v);
        assert_eq!(percentile(&h, 50.0), 50);
        assert_eq!(percentile(&h, 99.0), 99);
        assert_eq!(percentile(&h, 100.0), 100);
        let bins = histogram(&h, 10);
        assert_eq!(bins.iter().map(|b| b.2).sum::<u64>(), 100);
        assert_eq!(bins[0].0, 1);
    }

    #[test]
    fn histogram_gives_what_the_sorted_frames_give() {
        same_as_sorted(&[]);
        same_as_sorted(&[737]);
        same_as_sorted(&[0]);
        same_as_sorted(&[512; 1000]);
        let mut outlier = vec![600u32; 5000];
        outlier[1234] = 1_000_000;
        same_as_sorted(&outlier);
        // pseudo-random frames (xorshift), in a few spreads
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for spread in [3u32, 50, 900, 20_000] {
            let frames: Vec<u32> = (0..3001)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    400 + (x % spread as u64) as u32
                })
                .collect();
            same_as_sorted(&frames);
        }
        assert_eq!(percentile(&of(&[]), 50.0), 0);
    }
}
