//! Host speed of a replay: `cargo bench --bench replay`.
//!
//! - `replay/<pipeline>`: the pipeline on the emulated CPU, ledger on and
//!   every frame captured; throughput in ticks (1 ms frames) per second.
//! - `replay/kf5-plain`: the same kf5 in plain integer arithmetic, no ledger,
//!   no event counting, no capture: the baseline the emulation is measured
//!   against, side by side in the same run.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use drivebench::cpu::{Budget, CostTable};
use drivebench::design::calibration::Calibration;
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::replay::{run_fixed, run_plain_last_frame, DriveInputs};

fn calibration(kind: PipelineKind) -> Calibration {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(drivebench::corpus::default_calibration(kind));
    Calibration::load(&file).expect("shipped calibration")
}

fn replay(c: &mut Criterion) {
    let inputs = DriveInputs::one_mass_drive(10.0, 3000.0);
    let costs = CostTable::shipped();
    let mut g = c.benchmark_group("replay");
    g.throughput(Throughput::Elements(inputs.frames.len() as u64));
    g.sample_size(20);
    for kind in PipelineKind::ALL {
        let cal = calibration(kind);
        g.bench_function(kind.name(), |b| {
            b.iter(|| {
                run_fixed(
                    black_box(&cal),
                    kind,
                    black_box(&inputs),
                    &costs,
                    Budget::THESIS,
                )
                .unwrap()
            })
        });
    }
    let cal = calibration(PipelineKind::Kf5);
    g.bench_function("kf5-plain", |b| {
        b.iter(|| {
            run_plain_last_frame(black_box(&cal), PipelineKind::Kf5, black_box(&inputs)).unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, replay);
criterion_main!(benches);
