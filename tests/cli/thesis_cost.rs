//! The cost model against the thesis' 22 µs: builds and undone optimisations
//! change the cycles, never the values, and `drivebench costs --calibrate`
//! prices the real corpus term by term.

use std::path::Path;

use drivebench::cpu::{Budget, Build, BuildTerms, CostTable, Optimisation};
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::replay::run_fixed;

use crate::cli;
use cli::repo as root;

#[test]
fn pricing_changes_cycles_and_never_values() {
    let recording = root().join("recordings/speed_2000rpm_200kg.mcap");
    for kind in [PipelineKind::Kf5Rls, PipelineKind::Kf4] {
        let file = root().join(drivebench::corpus::default_calibration(kind));
        let cal = drivebench::design::calibration::Calibration::load(&file).unwrap();
        let drive = drivebench::session::load_drive(&recording, &cal).unwrap();
        let shipped = CostTable::shipped();
        let run = |costs: &CostTable| {
            let r = run_fixed(&cal, kind, &drive.inputs, costs, Budget::THESIS).unwrap();
            let total = r.cpu.ledger().frames().total_cycles;
            (r.trace.values, total)
        };
        let (values, firmware) = run(&shipped);
        let terms = BuildTerms::shipped();
        let mut variants = vec![shipped.priced(&terms, Build::THESIS_C)];
        variants.extend(Build::readings().map(|(_, b)| shipped.priced(&terms, b)));
        variants.extend(Optimisation::ALL.iter().map(|&o| shipped.without(o)));
        for costs in &variants {
            let (v, cycles) = run(costs);
            assert_eq!(v, values, "{kind}: a pricing changed the values");
            assert!(cycles >= firmware, "{kind}: {cycles} < {firmware}");
        }
        let (_, thesis) = run(&variants[0]);
        assert!(
            thesis > 2 * firmware,
            "{kind}: thesis build {thesis}, firmware {firmware}"
        );
    }
}

/// The mean cycles of each priced step.
fn step_means(steps: &[serde_json::Value]) -> Vec<f64> {
    steps
        .iter()
        .map(|s| s["cycles"]["mean"].as_f64().unwrap())
        .collect()
}

#[test]
fn calibrate_prices_the_corpus_step_by_step_within_the_thesis_budget() {
    let o = cli::run_at(root(), &["costs", "--calibrate", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", cli::text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let entries = drivebench::corpus::Corpus::open(root())
        .unwrap()
        .manifest
        .entries
        .len();
    assert_eq!(v["recordings"], entries as u64);
    let gap = v["gap"].as_array().unwrap();
    assert_eq!(gap.len(), 6);
    let means = step_means(gap);
    // every term adds cycles, and each step's `added` is the difference
    for (w, s) in means.windows(2).zip(&gap[1..]) {
        assert!(w[1] >= w[0], "{means:?}");
        assert!((s["added"].as_f64().unwrap() - (w[1] - w[0])).abs() < 1e-9);
    }
    // the targets of the issue: kf5-rls within 2200 mean, kf4 at most half
    assert!(means[0] > 0.0 && means[0] <= 2200.0, "{means:?}");
    assert!(means[5] > means[0] * 2.0, "{means:?}");
    // the thesis-faithful readings start at the thesis-c build and each adds
    let readings = v["readings"].as_array().unwrap();
    assert_eq!(readings.len(), 4);
    let faithful = step_means(readings);
    assert_eq!(faithful[0], means[5]);
    assert!(
        faithful[1] > faithful[0] && faithful[2] > faithful[1],
        "{faithful:?}"
    );
    // the figures `profile` states the model's error from are the corpus's
    let validation = drivebench::costs::model_error::thesis_22us();
    for (build, priced) in [
        ("firmware", means[0]),
        ("thesis-c", means[5]),
        ("thesis", faithful[2]),
    ] {
        let stored = validation.priced[build];
        assert!(
            (stored - priced).abs() <= 0.01 * priced,
            "data/c28x_validation.toml: {build} = {stored}, the corpus prices {priced:.1}"
        );
    }
    let savings = v["savings"].as_array().unwrap();
    assert_eq!(savings.len(), 4);
    for s in savings {
        let (with, without) = (
            s["with"]["mean"].as_f64().unwrap(),
            s["without"]["mean"].as_f64().unwrap(),
        );
        assert!(without > with, "{s}");
    }
    let kf4 = &savings[3];
    assert_eq!(kf4["pipeline"], "kf4");
    assert!(kf4["with"]["mean"].as_f64().unwrap() <= 1100.0, "{kf4}");
}

#[test]
fn calibrate_and_build_bad_input_exit_2() {
    let o = cli::run_at(Path::new("/nonexistent/corpus"), &["costs", "--calibrate"]);
    cli::assert_says(&o, 2, "/nonexistent/corpus");
    let o = cli::run(&["profile", "--corpus", "--build", "turbo"]);
    cli::assert_says(&o, 2, "unknown build `turbo`");
}
