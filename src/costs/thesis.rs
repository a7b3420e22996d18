//! The cost model against the thesis' measurement: the speed and mass
//! estimation "takes around 22 µs to execute on average every 1 ms
//! iteration" on the 100 MHz F2811 (§6.3.6), 2,200 cycles.
//!
//! [`gap`] prices the thesis pipeline (`kf5-rls`) over recordings once per
//! build step of [`Build::steps`], from drivebench's firmware to the thesis'
//! compiled-C build with code and constants in flash, so each term of the
//! difference is a measured number of cycles. [`readings`] goes on from the
//! thesis-c build to the thesis-faithful variant, one reading of the
//! thesis' own algorithm at a time (direct-form positions §6.2.3, divides
//! §6.2.5 and (6.46)), then the bound the thesis rules out (mass matrices
//! every 1 ms, against §6.3.5 and §8.1). [`savings`] prices what each of
//! the thesis' optimisations saves by undoing it ([`CostTable::without`]),
//! and the 4-state form by replaying `kf4` beside `kf5`. Only the pricing
//! changes between the runs; the values are the same, bit for bit.

use std::path::PathBuf;

use serde::Serialize;

use crate::check::parallel_map;
use crate::cpu::{Budget, Build, BuildTerms, CostTable, Optimisation};
use crate::design::calibration::Calibration;
use crate::firmware::pipeline::PipelineKind;
use crate::replay::drive::Drive;
use crate::replay::run_fixed;
use crate::session;

/// The thesis' measured mean, cycles per 1 ms frame (22 µs at 100 MHz).
pub const THESIS_MEAN_CYCLES: f64 = 2200.0;

/// Mean and worst frame over a set of recordings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Cycles {
    /// Mean cycles per frame over all frames of all recordings.
    pub mean: f64,
    /// The dearest single frame.
    pub worst: u32,
}

/// One build step of the gap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GapStep {
    pub step: String,
    pub cycles: Cycles,
    /// Mean cycles this step adds to the one before.
    pub added: f64,
}

/// One optimisation's saving.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Saving {
    pub optimisation: String,
    pub pipeline: String,
    pub with: Cycles,
    pub without: Cycles,
}

/// The recordings to price over, each read once.
pub struct Drives {
    drives: Vec<(String, Drive)>,
}

impl Drives {
    /// Reads `recordings` with the units of `calibration`.
    pub fn load(
        recordings: &[PathBuf],
        calibration: &Calibration,
        jobs: usize,
    ) -> Result<Drives, session::SessionError> {
        let drives = parallel_map(recordings, jobs, |r| {
            session::load_drive(r, calibration).map(|d| (session::recording_name(r), d))
        })
        .into_iter()
        .collect::<Result<_, _>>()?;
        Ok(Drives { drives })
    }

    pub fn len(&self) -> usize {
        self.drives.len()
    }

    pub fn is_empty(&self) -> bool {
        self.drives.is_empty()
    }

    /// Frames over all drives.
    pub fn frames(&self) -> usize {
        self.drives.iter().map(|(_, d)| d.inputs.frames.len()).sum()
    }

    /// `pipeline` priced with `costs` over every drive.
    pub fn price(
        &self,
        cal: &Calibration,
        pipeline: PipelineKind,
        costs: &CostTable,
        jobs: usize,
    ) -> Result<Cycles, crate::calibration::loader::LoadError> {
        let runs = parallel_map(&self.drives, jobs, |(_, d)| {
            run_fixed(cal, pipeline, &d.inputs, costs, Budget::THESIS).map(|r| {
                let f = r.cpu.ledger().frames();
                (f.total_cycles, f.frames, f.worst.map_or(0, |w| w.cycles))
            })
        });
        let (mut total, mut frames, mut worst) = (0u64, 0u64, 0u32);
        for r in runs {
            let (t, n, w) = r?;
            total += t;
            frames += n;
            worst = worst.max(w);
        }
        Ok(Cycles {
            mean: total as f64 / frames.max(1) as f64,
            worst,
        })
    }
}

/// `kf5-rls` priced at every build step of [`Build::steps`].
pub fn gap(
    drives: &Drives,
    cal: &Calibration,
    costs: &CostTable,
    terms: &BuildTerms,
    jobs: usize,
) -> Result<Vec<GapStep>, crate::calibration::loader::LoadError> {
    price_steps(&Build::steps(), drives, cal, costs, terms, jobs)
}

/// `kf5-rls` priced from the thesis-c build to the thesis-faithful variant,
/// one reading of the thesis' algorithm at a time ([`Build::readings`]).
pub fn readings(
    drives: &Drives,
    cal: &Calibration,
    costs: &CostTable,
    terms: &BuildTerms,
    jobs: usize,
) -> Result<Vec<GapStep>, crate::calibration::loader::LoadError> {
    price_steps(&Build::readings(), drives, cal, costs, terms, jobs)
}

/// `kf5-rls` priced at each of `builds`, with what each adds to the one
/// before.
fn price_steps(
    builds: &[(&str, Build)],
    drives: &Drives,
    cal: &Calibration,
    costs: &CostTable,
    terms: &BuildTerms,
    jobs: usize,
) -> Result<Vec<GapStep>, crate::calibration::loader::LoadError> {
    let mut steps: Vec<GapStep> = Vec::new();
    for &(name, build) in builds {
        let cycles = drives.price(cal, PipelineKind::Kf5Rls, &costs.priced(terms, build), jobs)?;
        let added = steps.last().map_or(0.0, |s| cycles.mean - s.cycles.mean);
        steps.push(GapStep {
            step: name.to_string(),
            cycles,
            added,
        });
    }
    Ok(steps)
}

/// What each optimisation saves, on the firmware build: the sparse rows and
/// the reciprocals on `kf5-rls`, the position-difference form on `kf5`
/// (kf4 has no positions), and the 4-state form as `kf4` against `kf5`.
pub fn savings(
    drives: &Drives,
    calibration: impl Fn(PipelineKind) -> Result<Calibration, String>,
    costs: &CostTable,
    jobs: usize,
) -> Result<Vec<Saving>, String> {
    let err = |e: crate::calibration::loader::LoadError| e.to_string();
    let mut out = Vec::new();
    for (opt, pipeline) in [
        (Optimisation::SparseRows, PipelineKind::Kf5Rls),
        (Optimisation::PositionDifference, PipelineKind::Kf5),
        (Optimisation::Reciprocals, PipelineKind::Kf5Rls),
    ] {
        let cal = calibration(pipeline)?;
        out.push(Saving {
            optimisation: opt.describe().to_string(),
            pipeline: pipeline.name().to_string(),
            with: drives.price(&cal, pipeline, costs, jobs).map_err(err)?,
            without: drives
                .price(&cal, pipeline, &costs.without(opt), jobs)
                .map_err(err)?,
        });
    }
    let kf4 = drives
        .price(
            &calibration(PipelineKind::Kf4)?,
            PipelineKind::Kf4,
            costs,
            jobs,
        )
        .map_err(err)?;
    let kf5 = drives
        .price(
            &calibration(PipelineKind::Kf5)?,
            PipelineKind::Kf5,
            costs,
            jobs,
        )
        .map_err(err)?;
    out.push(Saving {
        optimisation: "4-state form (kf4 against kf5)".to_string(),
        pipeline: "kf4".to_string(),
        with: kf4,
        without: kf5,
    });
    Ok(out)
}
