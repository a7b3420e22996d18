//! Modelled C28x cycles per 1 ms frame, as a criterion measurement, so
//! `cargo bench --bench cycles` tracks the firmware's modelled cost beside
//! its host time: a change that makes a pipeline dearer on the DSP shows as
//! a regression here even when the host does not notice.
//!
//! Also the host time of a plant step (one 125 µs base step of the §4
//! vehicle model with its sub-steps).

use std::path::Path;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use drivebench::cpu::{Budget, Build, BuildTerms, CostTable};
use drivebench::design::calibration::Calibration;
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::replay::{run_fixed, DriveInputs};
use drivebench::synth::plant::{ModelOptions, Plant};
use drivebench::vehicle::{Surface, Vehicle};

/// Modelled cycles: the routine reports them (`iter_custom`), criterion
/// keeps the statistics.
struct ModelledCycles;

struct CyclesFormatter;

impl ValueFormatter for CyclesFormatter {
    fn scale_values(&self, _typical: f64, _values: &mut [f64]) -> &'static str {
        "cycles"
    }
    fn scale_throughputs(
        &self,
        _typical: f64,
        throughput: &Throughput,
        values: &mut [f64],
    ) -> &'static str {
        if let Throughput::Elements(n) = throughput {
            for v in values.iter_mut() {
                *v /= *n as f64;
            }
        }
        "cycles/frame"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "cycles"
    }
}

impl Measurement for ModelledCycles {
    type Intermediate = ();
    type Value = u64;
    fn start(&self) -> Self::Intermediate {}
    fn end(&self, _i: Self::Intermediate) -> Self::Value {
        0
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CyclesFormatter
    }
}

fn calibration(kind: PipelineKind) -> Calibration {
    let file =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(drivebench::corpus::default_calibration(kind));
    Calibration::load(&file).expect("shipped calibration")
}

fn modelled_cycles(c: &mut Criterion<ModelledCycles>) {
    let inputs = DriveInputs::one_mass_drive(2.0, 3000.0);
    let shipped = CostTable::shipped();
    let thesis_c = shipped.priced(&BuildTerms::shipped(), Build::THESIS_C);
    let mut g = c.benchmark_group("c28x");
    // one "iteration" is one 1 ms frame: the value is modelled cycles per frame
    g.throughput(Throughput::Elements(1));
    for (build, costs) in [("", &shipped), ("/thesis-c", &thesis_c)] {
        for kind in PipelineKind::ALL {
            let cal = calibration(kind);
            let run = run_fixed(&cal, kind, &inputs, costs, Budget::THESIS).expect("replay");
            // `iters` frames at the run's mean: the sum over whole passes
            // of the run's frames is the same as summing them in order
            let f = run.cpu.ledger().frames();
            let (total, frames) = (f.total_cycles as u128, f.frames.max(1) as u128);
            g.bench_function(format!("{}{build}", kind.name()), |b| {
                b.iter_custom(|iters| (iters as u128 * total / frames) as u64)
            });
        }
    }
    g.finish();
}

fn plant_step(c: &mut Criterion) {
    let vehicle = Vehicle::thesis();
    let mut g = c.benchmark_group("plant");
    g.throughput(Throughput::Elements(8));
    g.bench_function("1ms_of_simulation", |b| {
        let mut plant = Plant::new(&vehicle, 0.0, Surface::Dry, None, ModelOptions::default());
        let mut k = 0u64;
        b.iter(|| {
            for _ in 0..8 {
                k += 1;
                let demand = if (k / 4000).is_multiple_of(2) {
                    25.0
                } else {
                    -25.0
                };
                std::hint::black_box(plant.step(demand, false));
            }
        })
    });
    g.finish();
}

criterion_group! {
    name = cycles;
    config = Criterion::default().with_measurement(ModelledCycles).warm_up_time(Duration::from_millis(100)).measurement_time(Duration::from_millis(500));
    targets = modelled_cycles
}
criterion_group!(host, plant_step);
criterion_main!(cycles, host);
