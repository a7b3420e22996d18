//! The build terms fitted to on-target measurements (`drivebench costs
//! --fit`). A measured block or frame is priced exactly as `profile` prices
//! it: Σ_op N_op × P_op, with N_op how many times the replay charges
//! operation op there (per call, or per frame) and P_op its priced cycles
//! for the build ([`CostTable::priced`]). The counts come from one replay
//! per operation (a table with that operation at 1 cycle and the others at
//! 0), so the fit then needs no further replay.
//!
//! P_op is linear in the additive build terms (`c_temporary`,
//! `c_call_setup`, `flash_data_wait`, `flash_refill`) except that the flash
//! fetch stretch (`flash_fetch` %) is rounded per operation. So the fit
//! scans the fetch percent over whole numbers 0..=[`MAX_FETCH_PERCENT`]
//! (only 0 when code is not in flash); for each it solves the additive terms
//! by least squares ([`lsq`]) on the model linearised at a whole-number
//! point (each column the change of the priced cycles for one more cycle of
//! that term), moving the point to the rounded solution until it stays;
//! it keeps the percent with the least residual. A measurement set the
//! model generated with whole-number terms is recovered exactly. The
//! additive terms' uncertainty is the residual variance × (AᵀA)⁻¹; the
//! percent's, the half-width of the percents whose residual is within one
//! residual variance of the best. Anything the model lacks shows as
//! residuals and as the leave-one-out prediction error (percent held).

pub mod lsq;
pub mod measured;

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::corpus::default_calibration;
use crate::cpu::{Budget, BuildTerms, CostTable, FitNote, Op, ADDITIVE};
use crate::design::calibration::Calibration;
use crate::replay::run_fixed;
use crate::session;
pub use measured::{Measurement, Measurements, FRAME};

/// A statistic of one measurement under some pricing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Priced {
    pub mean: f64,
    pub max: f64,
}

/// Prices every measurement's block or frame with each of `tables`: one
/// replay per recording and table. `root` resolves the shipped calibration
/// of a measurement that names none.
pub fn price_all(
    m: &Measurements,
    tables: &[CostTable],
    root: &std::path::Path,
) -> Result<Vec<Vec<Priced>>, String> {
    let mut out = vec![Vec::with_capacity(tables.len()); m.measurements.len()];
    let mut groups: BTreeMap<(PathBuf, PathBuf, &str), Vec<usize>> = BTreeMap::new();
    for (i, x) in m.measurements.iter().enumerate() {
        let cal = x
            .calibration
            .clone()
            .unwrap_or_else(|| root.join(default_calibration(x.pipeline)));
        groups
            .entry((x.recording.clone(), cal, x.pipeline.name()))
            .or_default()
            .push(i);
    }
    for ((recording, cal_file, _), members) in groups {
        let text = |e: &dyn std::error::Error| crate::report::error_chain(e);
        let cal = Calibration::load(&cal_file).map_err(|e| text(&e))?;
        let drive = session::load_drive(&recording, &cal).map_err(|e| text(&e))?;
        let pipeline = m.measurements[members[0]].pipeline;
        for table in tables {
            let run = run_fixed(&cal, pipeline, &drive.inputs, table, Budget::THESIS)
                .map_err(|e| text(&e))?;
            let ledger = run.cpu.ledger();
            for &i in &members {
                let x = &m.measurements[i];
                let priced = if x.block == FRAME {
                    let f = ledger.frames();
                    Priced {
                        mean: f.total_cycles as f64 / f.frames.max(1) as f64,
                        max: f.worst.map_or(0.0, |w| w.cycles as f64),
                    }
                } else {
                    let Some((_, _, s)) = ledger.blocks().find(|(_, n, _)| *n == x.block) else {
                        let known: Vec<&str> = ledger
                            .blocks()
                            .filter(|(_, _, s)| s.calls > 0)
                            .map(|(_, n, _)| n)
                            .collect();
                        return Err(format!(
                            "{}: measurement[{i}].block: no block `{}` in {} on {} (known: {FRAME}, {})",
                            m.file.display(),
                            x.block,
                            pipeline.name(),
                            recording.display(),
                            known.join(", ")
                        ));
                    };
                    if s.calls == 0 {
                        return Err(format!(
                            "{}: measurement[{i}].block: `{}` never runs on {}",
                            m.file.display(),
                            x.block,
                            recording.display()
                        ));
                    }
                    Priced {
                        mean: s.cycles as f64 / s.calls as f64,
                        max: s.max_call as f64,
                    }
                };
                out[i].push(priced);
            }
        }
    }
    Ok(out)
}

/// One fitted term.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedTerm {
    pub key: &'static str,
    /// Cycles, or % for `flash_fetch`.
    pub value: f64,
    /// One standard deviation; `None` with no residual degree of freedom.
    pub sigma: Option<f64>,
    /// The value in the terms the fit started from (the shipped ones).
    pub prior: u32,
}

/// One measurement against the fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FitRow {
    pub recording: String,
    pub pipeline: &'static str,
    pub block: String,
    pub measured: f64,
    pub fitted: f64,
    pub residual: f64,
    /// Measured − predicted by the fit without this measurement.
    pub loo_error: Option<f64>,
    pub measured_max: Option<f64>,
    /// The dearest call or frame the fitted (rounded) terms price: checked
    /// against `measured_max`, not fitted.
    pub model_max: f64,
}

/// Leave-one-out prediction error over all measurements.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LooError {
    pub rms_cycles: f64,
    pub max_abs_cycles: f64,
    /// RMS of the errors as % of each measured value.
    pub rms_percent: f64,
}

/// The fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Fit {
    pub description: String,
    pub measurements: usize,
    /// Measurements − fitted terms.
    pub dof: usize,
    pub terms: Vec<FittedTerm>,
    pub rows: Vec<FitRow>,
    pub loo: Option<LooError>,
    /// The fitted terms rounded to whole cycles and percent, as
    /// `--build-terms` prices them; terms the build does not exercise keep
    /// the prior's values.
    #[serde(skip)]
    pub terms_file: BuildTerms,
}

/// The terms `--fit` fits for a build: the additive terms it enables, then
/// `flash_fetch` when its code is in flash.
pub fn fitted_keys(m: &Measurements) -> Vec<&'static str> {
    let mut keys: Vec<&'static str> = ADDITIVE
        .into_iter()
        .filter(|k| m.build.applies(k))
        .collect();
    if m.build.flash_code {
        keys.push("flash_fetch");
    }
    keys
}

/// The largest flash fetch stretch the fit considers, %.
pub const MAX_FETCH_PERCENT: u32 = 60;

/// Per measurement, how many times each operation is charged (per call of
/// the block, or per frame) under the build's pricing.
pub fn op_counts(
    m: &Measurements,
    costs: &CostTable,
    root: &std::path::Path,
) -> Result<Vec<[f64; Op::COUNT]>, String> {
    let pricing = m.build.pricing(costs.pricing());
    let tables: Vec<CostTable> = Op::ALL
        .iter()
        .map(|op| {
            let mut unit = [0u32; Op::COUNT];
            unit[op.index()] = 1;
            costs.with_pricing(unit, pricing)
        })
        .collect();
    let priced = price_all(m, &tables, root)?;
    Ok(priced
        .iter()
        .map(|per_op| std::array::from_fn(|k| per_op[k].mean))
        .collect())
}

/// Why a fit cannot be made.
#[derive(Debug, Clone, PartialEq)]
pub enum FitError {
    /// A measurement or recording could not be priced.
    Input(String),
    /// The measurements do not determine the terms.
    Underdetermined(String),
}

/// The model's mean for each measurement with `terms`.
fn model(
    counts: &[[f64; Op::COUNT]],
    costs: &CostTable,
    terms: &BuildTerms,
    m: &Measurements,
) -> DVector<f64> {
    let p = costs.priced(terms, m.build);
    let cycles = p.as_array();
    DVector::from_iterator(
        counts.len(),
        counts
            .iter()
            .map(|n| n.iter().zip(cycles).map(|(n, &c)| n * c as f64).sum()),
    )
}

/// One fetch percent's fit of the additive terms.
struct Scan {
    percent: u32,
    rss: f64,
    sol: lsq::Solution,
}

/// The additive terms for a fixed fetch `percent`, from `prior`.
fn fit_additive(
    counts: &[[f64; Op::COUNT]],
    y: &DVector<f64>,
    costs: &CostTable,
    prior: &BuildTerms,
    m: &Measurements,
    additive: &[&'static str],
    percent: u32,
) -> Result<Scan, lsq::Unsolvable> {
    let mut point = prior.clone();
    point.flash_fetch.amount = percent;
    let mut seen = Vec::new();
    loop {
        let at = model(counts, costs, &point, m);
        let mut a = DMatrix::zeros(counts.len(), additive.len());
        for (j, key) in additive.iter().enumerate() {
            let mut up = point.clone();
            set_amount(&mut up, key, point.amount(key) + 1);
            a.set_column(j, &(model(counts, costs, &up, m) - &at));
        }
        let mut sol = lsq::solve(&a, &(y - &at))?;
        for (j, key) in additive.iter().enumerate() {
            sol.coef[j] += point.amount(key) as f64;
        }
        let mut next = point.clone();
        for (j, key) in additive.iter().enumerate() {
            set_amount(&mut next, key, sol.coef[j].round().max(0.0) as u32);
        }
        seen.push(point.clone());
        if next == point || seen.contains(&next) || seen.len() == 10 {
            let rss = sol.residuals.iter().map(|r| r * r).sum();
            return Ok(Scan { percent, rss, sol });
        }
        point = next;
    }
}

/// Fits the build terms of `m.build` to the measurements; `prior` supplies
/// the terms not fitted, the starting point and the values shown beside
/// the fit.
pub fn fit(
    m: &Measurements,
    costs: &CostTable,
    prior: &BuildTerms,
    root: &std::path::Path,
) -> Result<Fit, FitError> {
    let keys = fitted_keys(m);
    if keys.is_empty() {
        return Err(FitError::Underdetermined(format!(
            "{}: the build enables no build term to fit (the firmware build is the cost table as it stands)",
            m.file.display()
        )));
    }
    if m.measurements.len() < keys.len() {
        return Err(FitError::Underdetermined(format!(
            "{}: {} measurement(s) cannot determine {} terms ({}): measure more blocks or recordings",
            m.file.display(),
            m.measurements.len(),
            keys.len(),
            keys.join(", ")
        )));
    }
    let counts = op_counts(m, costs, root).map_err(FitError::Input)?;
    let n = m.measurements.len();
    let y = DVector::from_iterator(n, m.measurements.iter().map(|x| x.mean));
    let additive: Vec<&'static str> = keys
        .iter()
        .copied()
        .filter(|k| *k != "flash_fetch")
        .collect();
    let percents: Vec<u32> = if m.build.flash_code {
        (0..=MAX_FETCH_PERCENT).collect()
    } else {
        vec![prior.flash_fetch.amount]
    };
    let mut scans = Vec::with_capacity(percents.len());
    for &percent in &percents {
        scans.push(
            fit_additive(&counts, &y, costs, prior, m, &additive, percent)
                .map_err(|e| underdetermined(m, &keys, e))?,
        );
    }
    let least = scans.iter().map(|s| s.rss).fold(f64::INFINITY, f64::min);
    let dof = n - keys.len();
    let variance = if dof > 0 { least / dof as f64 } else { 0.0 };
    // percents that fit as well as the best: within one residual variance,
    // or within the rounding of the means as written (the per-operation
    // rounding of the stretch makes neighbouring percents price alike)
    let tie = 1e-6 * n as f64;
    let within: Vec<&Scan> = scans
        .iter()
        .filter(|s| s.rss <= least + variance.max(tie))
        .collect();
    let (lo, hi) = (within[0].percent, within[within.len() - 1].percent);
    if m.build.flash_code && lo == 0 && hi == MAX_FETCH_PERCENT {
        return Err(FitError::Underdetermined(format!(
            "{}: the measurements cannot determine flash_fetch: every stretch of 0..={MAX_FETCH_PERCENT} % fits them as well as the best; measure blocks where the terms differ",
            m.file.display()
        )));
    }
    let mid = (lo + hi) as f64 / 2.0;
    let best = within
        .iter()
        .min_by(|a, b| {
            (a.percent as f64 - mid)
                .abs()
                .total_cmp(&(b.percent as f64 - mid).abs())
        })
        .expect("the least is within");
    let fetch_sigma = Some((hi - lo) as f64 / 2.0);
    let sol = &best.sol;
    let mut terms = Vec::with_capacity(keys.len());
    for (j, key) in additive.iter().enumerate() {
        terms.push(FittedTerm {
            key,
            value: sol.coef[j],
            sigma: sol.cov.as_ref().map(|c| c[(j, j)].max(0.0).sqrt()),
            prior: prior.amount(key),
        });
    }
    if m.build.flash_code {
        terms.push(FittedTerm {
            key: "flash_fetch",
            value: best.percent as f64,
            sigma: fetch_sigma,
            prior: prior.flash_fetch.amount,
        });
    }
    let mut rows: Vec<FitRow> = m
        .measurements
        .iter()
        .enumerate()
        .map(|(i, x)| FitRow {
            recording: session::recording_name(&x.recording),
            pipeline: x.pipeline.name(),
            block: x.block.clone(),
            measured: x.mean,
            fitted: x.mean - sol.residuals[i],
            residual: sol.residuals[i],
            loo_error: sol.loo.as_ref().map(|l| l[i]),
            measured_max: x.max,
            model_max: 0.0,
        })
        .collect();
    let loo = sol.loo.as_ref().map(|l| {
        let rms = (l.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
        let pct = (m
            .measurements
            .iter()
            .zip(l)
            .map(|(x, e)| (100.0 * e / x.mean.max(1.0)).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        LooError {
            rms_cycles: rms,
            max_abs_cycles: l.iter().fold(0.0, |a: f64, e| a.max(e.abs())),
            rms_percent: pct,
        }
    });
    let mut terms_file = prior.clone();
    for t in &terms {
        set_amount(&mut terms_file, t.key, t.value.round().max(0.0) as u32);
        let entry = term_mut(&mut terms_file, t.key);
        entry.basis = crate::cpu::Basis::Derived;
        entry.source = format!(
            "fitted by `drivebench costs --fit {}`: {:.3}{} from {n} measurements of \"{}\"",
            m.file.display(),
            t.value,
            t.sigma.map_or(String::new(), |s| format!(" ± {s:.3}")),
            m.description
        );
    }
    let maxima =
        price_all(m, &[costs.priced(&terms_file, m.build)], root).map_err(FitError::Input)?;
    for (row, priced) in rows.iter_mut().zip(&maxima) {
        row.model_max = priced[0].max;
    }
    terms_file.build = Some(m.build);
    terms_file.fit = Some(FitNote {
        description: m.description.clone(),
        measurements_file: m.file.display().to_string(),
        measurements: n,
        loo_rms_cycles: loo.map(|l| l.rms_cycles),
        loo_rms_percent: loo.map(|l| l.rms_percent),
    });
    Ok(Fit {
        description: m.description.clone(),
        measurements: n,
        dof,
        terms,
        rows,
        loo,
        terms_file,
    })
}

fn term_mut<'a>(terms: &'a mut BuildTerms, key: &str) -> &'a mut crate::cpu::build::Term {
    match key {
        "c_temporary" => &mut terms.c_temporary,
        "c_call_setup" => &mut terms.c_call_setup,
        "flash_data_wait" => &mut terms.flash_data_wait,
        "flash_refill" => &mut terms.flash_refill,
        _ => &mut terms.flash_fetch,
    }
}

fn set_amount(terms: &mut BuildTerms, key: &str, amount: u32) {
    term_mut(terms, key).amount = amount;
}

fn underdetermined(m: &Measurements, keys: &[&str], e: lsq::Unsolvable) -> FitError {
    FitError::Underdetermined(match e {
        lsq::Unsolvable::TooFewRows { rows, columns } => format!(
            "{}: {rows} measurement(s) cannot determine {columns} terms",
            m.file.display()
        ),
        lsq::Unsolvable::Entangled(cols) => {
            let names: Vec<&str> = cols.iter().map(|&j| keys[j]).collect();
            format!(
                "{}: the measurements cannot separate the terms {}: they vary together (or not at all) over the measured blocks; measure blocks where they differ",
                m.file.display(),
                names.join(", ")
            )
        }
    })
}
