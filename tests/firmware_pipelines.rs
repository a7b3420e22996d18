//! The fixed-point pipelines on the shipped calibrations: bit-exact between
//! the emulated CPU and plain integers, deterministic, close to their f64
//! twins, and free of jumps when positions wrap.

use std::path::Path;

use drivebench::cpu::{Budget, CostTable};
use drivebench::design::calibration::Calibration;
use drivebench::firmware::pipeline::PipelineKind;
use drivebench::replay::{run_fixed, run_plain, run_twin, DriveInputs};

fn calibration(kind: PipelineKind) -> Calibration {
    let file = drivebench::corpus::default_calibration(kind);
    Calibration::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(file)).unwrap()
}

fn drive(seconds: f64, top_rpm: f64) -> DriveInputs {
    DriveInputs::one_mass_drive(seconds, top_rpm)
}

/// RMS of (fixed − twin) over RMS of the twin, for an I14Q18 field.
fn relative_rms(fixed: impl Iterator<Item = i32>, twin: impl Iterator<Item = f64>) -> f64 {
    let (mut d2, mut s2) = (0.0, 0.0);
    for (a, b) in fixed.zip(twin) {
        d2 += (a as f64 / 262144.0 - b).powi(2);
        s2 += b * b;
    }
    (d2 / s2).sqrt()
}

#[test]
fn cpu_and_plain_integers_agree_bit_for_bit_and_runs_repeat() {
    let inputs = drive(4.0, 3000.0);
    for kind in PipelineKind::ALL {
        let cal = calibration(kind);
        let fixed = run_fixed(&cal, kind, &inputs, &CostTable::shipped(), Budget::THESIS).unwrap();
        let plain = run_plain(&cal, kind, &inputs).unwrap();
        assert_eq!(fixed.trace.values, plain.values, "{kind}");
        let again = run_fixed(&cal, kind, &inputs, &CostTable::shipped(), Budget::THESIS).unwrap();
        assert_eq!(fixed.trace.values, again.trace.values, "{kind}");
        assert!(fixed.cpu.ledger().frames().total_cycles > 0);
    }
}

#[test]
fn fixed_point_tracks_its_twin() {
    let inputs = drive(4.0, 3000.0);
    for kind in [PipelineKind::Kf5, PipelineKind::Kf4, PipelineKind::Kf6] {
        let cal = calibration(kind);
        let fixed = run_fixed(&cal, kind, &inputs, &CostTable::shipped(), Budget::THESIS).unwrap();
        let twin = run_twin(&cal, kind, &inputs).unwrap();
        for name in ["omega_m", "v_v"] {
            let j = fixed.trace.field(name).unwrap();
            let ratio = relative_rms(fixed.trace.column(j), twin.column(j));
            // quantisation moves the estimate by a small fraction of the signal
            // (this drive is not a plant: backlash transients make the switched
            // filter sensitive, so the bound is on the RMS, not the worst tick)
            assert!(
                ratio < 0.03,
                "{kind}: fixed vs twin {name} RMS difference {ratio} of the signal"
            );
        }
        let j = fixed.trace.field("omega_m").unwrap();
        let top = twin.column(j).fold(0.0f64, f64::max);
        assert!(top > 2500.0, "{kind}: the twin never reached speed: {top}");
    }
}

#[test]
fn positions_wrap_without_a_jump_in_any_output() {
    // 5000 rpm: θm passes +8192 rpm·s (the I14Q18 limit) after about 2 s
    let inputs = drive(8.0, 5000.0);
    for kind in [PipelineKind::Kf5, PipelineKind::Kf6, PipelineKind::Kf5Rls] {
        let cal = calibration(kind);
        let fixed = run_fixed(&cal, kind, &inputs, &CostTable::shipped(), Budget::THESIS).unwrap();
        let t = &fixed.trace;
        let theta = t.field("theta_m").unwrap();
        let wraps = t
            .column(theta)
            .collect::<Vec<i32>>()
            .windows(2)
            .filter(|w| (w[1] as i64 - w[0] as i64).abs() > 1 << 30)
            .count();
        assert!(
            wraps >= 2,
            "{kind}: θm wrapped {wraps} times; the test must exercise the wrap"
        );
        for name in ["omega_m", "v_v", "theta_bl"] {
            let j = t.field(name).unwrap();
            let col: Vec<f64> = t.column(j).map(|v| v as f64 / 262144.0).collect();
            let jump = col
                .windows(2)
                .map(|w| (w[1] - w[0]).abs())
                .fold(0.0f64, f64::max);
            assert!(
                jump < 50.0,
                "{kind}: {name} jumps by {jump} in one 1 ms step"
            );
        }
        // and the difference form keeps it equal to the twin, whose positions do not wrap
        let twin = run_twin(&cal, kind, &inputs).unwrap();
        let j = t.field("v_v").unwrap();
        let ratio = relative_rms(t.column(j), twin.column(j));
        assert!(
            ratio < 0.01,
            "{kind}: v_v differs from the twin by {ratio} of the signal (RMS)"
        );
    }
}

/// The RLS acceleration, Δω × 200, would leave I9Q23 (±256) when the Hall
/// speed steps by more than about 12 rpm in 5 ms (Fig. 6.23). It is computed
/// in I14Q18 and clamped to ±128 rad/s² before the pre-filter: on this
/// drive's ripple at speed the clamp acts, the ledger counts it as a
/// saturation in `rls.prefilter`, nothing wraps, and the fixed-point Θ stays
/// with its twin (which clamps the same way).
#[test]
fn rls_acceleration_spikes_are_clamped_and_counted() {
    let inputs = drive(4.0, 3000.0);
    let cal = calibration(PipelineKind::Kf5Rls);
    let fixed = run_fixed(
        &cal,
        PipelineKind::Kf5Rls,
        &inputs,
        &CostTable::shipped(),
        Budget::THESIS,
    )
    .unwrap();
    let events = fixed.cpu.events();
    let first = events.log().first().expect("the clamp acts on this drive");
    assert_eq!(fixed.cpu.ledger().block_name(first.block), "rls.prefilter");
    assert_eq!(first.op, drivebench::cpu::Op::IqSat);
    assert_eq!(first.event, drivebench::q::Event::Saturate);
    assert!(
        events
            .log()
            .iter()
            .all(|e| e.event != drivebench::q::Event::Wrap),
        "{:?}",
        events.log()
    );
    let twin = run_twin(&cal, PipelineKind::Kf5Rls, &inputs).unwrap();
    let j = fixed.trace.field("rls_theta").unwrap();
    let worst = fixed
        .trace
        .column(j)
        .zip(twin.column(j))
        .map(|(a, b)| (a as f64 / 8388608.0 - b).abs() / b.abs().max(1e-9))
        .fold(0.0f64, f64::max);
    assert!(
        worst < 0.01,
        "Θ differs from the twin by {worst} (relative)"
    );
}

#[test]
fn rls_selects_a_mass_and_corrects_the_filter() {
    let inputs = drive(4.0, 3000.0);
    let cal = calibration(PipelineKind::Kf5Rls);
    let fixed = run_fixed(
        &cal,
        PipelineKind::Kf5Rls,
        &inputs,
        &CostTable::shipped(),
        Budget::THESIS,
    )
    .unwrap();
    let t = &fixed.trace;
    let selected = t.field("mass_selected").unwrap();
    let first = t
        .column(selected)
        .position(|v| v != 0)
        .expect("a mass is selected");
    let corrections = t.field("corrections").unwrap();
    assert!(t.column(corrections).nth(first + 1).unwrap() >= 1);
    let mass = t.field("selected_mass").unwrap();
    let m = t.column(mass).nth(first).unwrap() as f64 / 262144.0;
    assert!(m > 100.0 && m < 2000.0, "selected mass {m} kg");
}

#[test]
fn a_calibration_for_another_model_is_refused() {
    let inputs = drive(0.1, 100.0);
    let kf4 = calibration(PipelineKind::Kf4);
    let err = run_plain(&kf4, PipelineKind::Kf5, &inputs)
        .unwrap_err()
        .to_string();
    assert!(err.contains("kf4") && err.contains("kf5"), "{err}");
}

#[test]
fn a_one_lsb_change_of_a_constant_changes_the_trace() {
    let inputs = drive(2.0, 2000.0);
    let cal = calibration(PipelineKind::Kf5);
    let before = run_plain(&cal, PipelineKind::Kf5, &inputs).unwrap();
    let mut changed = cal.clone();
    changed.kf.contact.a_d_1ms.raw[3][3] += 1;
    changed.kf.contact.a_d_1ms.value[3][3] = changed
        .kf
        .contact
        .a_d_1ms
        .format
        .to_f64(changed.kf.contact.a_d_1ms.raw[3][3]);
    let after = run_plain(&changed, PipelineKind::Kf5, &inputs).unwrap();
    assert_ne!(before.values, after.values);
}
