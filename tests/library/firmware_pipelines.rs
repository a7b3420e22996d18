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

/// A shipped recording replayed in full (summary, twin) through `kind` on
/// its shipped calibration.
fn replay_recording(name: &str, kind: PipelineKind) -> drivebench::session::Session {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    drivebench::session::run(
        &root.join(format!("recordings/{name}.mcap")),
        kind,
        &root.join(drivebench::corpus::default_calibration(kind)),
        &CostTable::shipped(),
        Budget::THESIS,
    )
    .unwrap()
}

/// The recording replayed by `kind` keeps its vehicle speed within
/// `limit_rpm` of the truth over the whole drive.
fn assert_vehicle_error_below(name: &str, kind: PipelineKind, limit_rpm: f64) {
    let session = replay_recording(name, kind);
    let a = session.summary.accuracy.expect("a synthesised recording");
    let e = a.vehicle_error_rpm.expect("the truth has vehicle speeds");
    assert!(
        e.max_abs < limit_rpm,
        "{name} {kind:?}: max vehicle speed error {} rpm at frame {}",
        e.max_abs,
        e.max_at
    );
}

fn ledger_names<const N: usize, const T: usize, const M: usize>(
    cal: &Calibration,
    kind: PipelineKind,
) -> Vec<String> {
    let mut cpu = drivebench::cpu::Cpu::new(&CostTable::shipped());
    let p = drivebench::calibration::loader::pipeline::<_, N, T, M>(&mut cpu, cal, kind).unwrap();
    assert_eq!(p.fields(), kind.fields());
    let mut names: Vec<String> = cpu
        .ledger()
        .blocks()
        .filter(|(id, _, _)| *id != drivebench::cpu::BlockId::UNATTRIBUTED)
        .map(|(_, n, _)| n.into())
        .collect();
    names.sort();
    names
}

/// A pipeline charges exactly the ledger blocks its blocks declare
/// (`firmware::block`), and its frame is its declared fields.
#[test]
fn pipelines_charge_the_ledger_blocks_their_blocks_declare() {
    for kind in PipelineKind::ALL {
        let cal = calibration(kind);
        let got = drivebench::on_filter!(kind.filter(), ledger_names(&cal, kind));
        let mut declared: Vec<String> = kind
            .blocks()
            .iter()
            .flat_map(|b| b.all_ledger())
            .map(String::from)
            .collect();
        declared.sort();
        assert_eq!(got, declared, "{kind}");
    }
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

/// The RLS runs per unit and pre-filters the Hall speed *step* before
/// scaling it to an acceleration, so the Hall steps of a real drive (tens of
/// rpm per 5 ms at low speed, several times I9Q23's ±256 as rad/s²) pass
/// without a saturation or a wrap anywhere in the RLS, and the fixed-point Θ
/// stays with its f64 twin.
#[test]
fn rls_takes_hall_steps_without_saturating_and_follows_its_twin() {
    let session = replay_recording("speed_2000rpm_200kg", PipelineKind::Kf5Rls);
    // the drive does have Hall steps that an unscaled acceleration clips
    let hall = session.fixed.trace.field("hall_rpm").unwrap();
    let steps: Vec<f64> = session
        .fixed
        .trace
        .column(hall)
        .map(|v| v as f64 / 262144.0)
        .collect::<Vec<_>>()
        .windows(5)
        .map(|w| (w[4] - w[0]).abs() * std::f64::consts::PI / 30.0 * 200.0)
        .collect();
    assert!(
        steps.iter().any(|&a| a > 256.0),
        "no step beyond ±256 rad/s²"
    );
    let ledger = session.fixed.cpu.ledger();
    let in_rls: Vec<_> = session
        .fixed
        .cpu
        .events()
        .log()
        .iter()
        .filter(|e| ledger.block_name(e.block).starts_with("rls."))
        .collect();
    assert!(in_rls.is_empty(), "{in_rls:?}");
    let j = session.fixed.trace.field("rls_theta").unwrap();
    let worst = session
        .fixed
        .trace
        .column(j)
        .zip(session.twin.column(j))
        .map(|(a, b)| (a as f64 / 8388608.0 - b).abs())
        .fold(0.0f64, f64::max);
    // Θ is 1 for the unloaded vehicle, 0.78 with 200 kg
    assert!(worst < 0.01, "Θ differs from the twin by {worst}");
}

/// §6.3.4 on the shipped speed-mode recordings with 200 kg on board: a mass
/// is selected within 2.5 s of moving off and within ±50 kg of the truth.
/// (1.5 s before the selection counted only consecutive enabled samples
/// and asked for a steady run and a small P, `firmware::rls`: 2000 and
/// 3000 rpm now select after 1.8 and 2.0 s, the others within 1.3 s.)
#[test]
fn rls_finds_a_200_kg_load_within_50_kg_and_2_5_s() {
    for (kind, speeds) in [
        (PipelineKind::Kf5Rls, &[1000, 2000, 3000, 4000, 5000][..]),
        (PipelineKind::Kf4Rls, &[2000, 4000][..]),
    ] {
        for rpm in speeds {
            let session = replay_recording(&format!("speed_{rpm}rpm_200kg"), kind);
            let m = session.summary.mass.expect("a mass selection");
            let (selected, truth) = (m.selected_kg.unwrap(), m.true_mass_kg.unwrap());
            let after = m.after_moving_off_s.unwrap();
            assert!(
                (selected - truth).abs() <= 50.0 && after <= 2.5,
                "{kind} {rpm} rpm: selected {selected} kg (true {truth}) {after} s after moving off"
            );
        }
    }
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
    // I16Q16; the synthetic drive's J_total is 0.154 kg m², about 455 kg
    // at the calibration's n²/r² and J_axle (its losses are not the model's)
    let m = t.column(mass).nth(first).unwrap() as f64 / 65536.0;
    assert!(m > 300.0 && m < 700.0, "selected mass {m} kg");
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
    // A_d-co[3][3], in kf5's row form [Δ, ωm, vv, θbl, Tm, F_stic] at [3][2]
    let m = &mut changed.kf.contact_rows;
    m.raw[3][2] += 1;
    m.value[3][2] = m.format.to_f64(m.raw[3][2]);
    let after = run_plain(&changed, PipelineKind::Kf5, &inputs).unwrap();
    assert_ne!(before.values, after.values);
}

/// §6.5.2 against §6.2.7 (Fig. 6.51 against Fig. 6.10): on a 5° ramp the
/// 4-state filter's load-force state takes up the gradient, while the
/// 5-state filter carries it as a speed error. Measured over the frames on
/// the ramp only.
#[test]
fn kf4_tracks_the_gradient_that_kf5_carries_as_an_error() {
    let on_ramp = |kind: PipelineKind| {
        let session = replay_recording("gradient_5deg_10m", kind);
        let a = session.summary.accuracy.expect("a synthesised recording");
        a.vehicle_error_on_gradient_rpm
            .expect("the drive reaches the ramp")
    };
    let (kf5, kf4) = (on_ramp(PipelineKind::Kf5), on_ramp(PipelineKind::Kf4));
    assert!(kf5.samples > 1000, "{} frames on the ramp", kf5.samples);
    assert!(
        kf4.mean_abs < kf5.mean_abs / 2.0 && kf4.max_abs < kf5.max_abs,
        "on the ramp: kf4 mean {} max {}, kf5 mean {} max {} rpm",
        kf4.mean_abs,
        kf4.max_abs,
        kf5.mean_abs,
        kf5.max_abs
    );
}

/// A vehicle that moves off at 300 rpm for 1 s, then stands 3 s on its
/// brakes (the switch on) with 20 Nm still demanded: the Hall sensor sees
/// no edge while it stands (a stale window of 0 rpm every 5 ms).
fn stop_on_the_brakes() -> DriveInputs {
    let ms = 1_000_000i64;
    let torque_times: Vec<i64> = (0..4000).map(|k| k * ms).collect();
    let torque_nm: Vec<f64> = (0..4000)
        .map(|k| if k < 1000 { 5.0 } else { 20.0 })
        .collect();
    let hall_times: Vec<i64> = (0..800).map(|k| k * 5 * ms).collect();
    let moving = |k: i64| k < 200;
    let hall_rpm: Vec<f64> = (0..800)
        .map(|k| if moving(k) { 300.0 } else { 0.0 })
        .collect();
    let fresh: Vec<bool> = (0..800).map(moving).collect();
    let mut inputs =
        DriveInputs::with_freshness(&torque_times, &torque_nm, &hall_times, &hall_rpm, &fresh)
            .unwrap();
    // the brake switch goes on as the vehicle stops
    inputs.set_brakes(&[0, 1000 * ms], &[false, true]);
    inputs
}

#[test]
fn a_standing_vehicle_reads_zero_in_every_pipeline() {
    let inputs = stop_on_the_brakes();
    for kind in PipelineKind::ALL {
        let cal = calibration(kind);
        let run = run_fixed(&cal, kind, &inputs, &CostTable::shipped(), Budget::THESIS).unwrap();
        let t = &run.trace;
        // from 100 ms after the last edge (the zero-speed timeout) on
        for name in ["omega_m", "v_v"] {
            let j = t.field(name).unwrap();
            let worst = t
                .column(j)
                .skip(1110)
                .map(|v| (v as f64 / 262144.0).abs())
                .fold(0.0, f64::max);
            assert!(worst < 5.0, "{kind} {name}: {worst} rpm while standing");
        }
        assert_eq!(run.cpu.events().wraps(), 0, "{kind}");
    }
}

/// A scenario synthesised through the plant and replayed in full through
/// `kind` on its shipped calibration (the recording in a temporary file).
fn synthesised(name: &str, scenario: &str, kind: PipelineKind) -> drivebench::session::Session {
    // a directory of its own: the tests run in parallel
    let dir = std::env::temp_dir().join(format!(
        "drivebench-fw-{}-{name}-{kind}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{name}-{kind}.mcap"));
    let sc = drivebench::synth::scenario::Scenario::from_toml_str(scenario, &file).unwrap();
    let (_, bytes) = drivebench::synth::synthesise_mcap(&sc, sc.file.seed, None, |_| {}, &file)
        .expect("the plant runs");
    std::fs::write(&file, bytes.unwrap()).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let session = drivebench::session::run(
        &file,
        kind,
        &root.join(drivebench::corpus::default_calibration(kind)),
        &CostTable::shipped(),
        Budget::THESIS,
    )
    .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    session
}

/// Every pipeline, replaying the synthesised `scenario`, reads a vehicle
/// speed within 5 rpm of zero from `from_s` on, where the true vehicle
/// stands (below `truth_rpm`), without a wrap.
fn stands_in_every_pipeline(name: &str, scenario: &str, from_s: f64, truth_rpm: f64) {
    let from = (from_s * 1000.0) as usize;
    for kind in PipelineKind::ALL {
        let s = synthesised(name, scenario, kind);
        let t = &s.fixed.trace;
        let estimate = t
            .column(t.field("v_v").unwrap())
            .skip(from)
            .map(|v| (v as f64 / 262144.0).abs())
            .fold(0.0, f64::max);
        let truth = s.drive.truth.as_ref().unwrap().vehicle_rpm[from..]
            .iter()
            .fold(0.0, |m: f64, v| m.max(v.abs()));
        assert!(
            truth < truth_rpm,
            "{name}: the vehicle moves at {truth} rpm"
        );
        assert!(estimate < 5.0, "{name}, {kind}: {estimate} rpm standing");
        assert_eq!(s.fixed.cpu.events().wraps(), 0, "{name}, {kind}");
    }
}

/// The locked-wheel test of §5.2.2: brakes on, 25 Nm against them. The
/// motor winds the shaft and crosses the gap, so Hall edges come while the
/// vehicle stands; with the brake switch read, every pipeline's vehicle
/// speed stays at zero (the switch ignored, kf5 read 103 rpm).
#[test]
fn a_vehicle_held_on_its_brakes_reads_zero_while_the_motor_winds_the_shaft() {
    let scenario = r#"
        duration_s = 2.0
        seed = 1
        [driver]
        kind = "locked"
        profile = [[0.0, 0.0], [0.1, 1.0], [0.6, 25.0], [1.0, 25.0], [1.0, 0.0]]
    "#;
    stands_in_every_pipeline("locked", scenario, 0.0, 1.0);
}

/// A drive, a stop and 35 s parked: every pipeline reads within 5 rpm of
/// zero from 30 s parked on, without a wrap.
#[test]
fn a_parked_vehicle_after_a_drive_reads_zero_in_every_pipeline() {
    let scenario = r#"
        duration_s = 50.0
        seed = 2
        [driver]
        kind = "speed"
        ramp_rpm_per_s = 1000.0
        kp = 117.0
        ki = 16.0
        profile = [[0.0, 0.0], [1.0, 0.0], [3.0, 1500.0], [8.0, 1500.0], [11.0, 0.0]]
    "#;
    stands_in_every_pipeline("parked", scenario, 45.0, 0.1);
}

/// A gentle speed-mode launch from rest (the 1000 rpm run of §6.2.7): the
/// standstill hold lets go as the torque passes the stationary stiction,
/// so kf5 follows the launch (holding vv = 0 until the first Hall edge it
/// lagged by 39 rpm).
#[test]
fn a_gentle_launch_is_tracked_from_rest() {
    let scenario = r#"
        duration_s = 3.2
        seed = 101
        [driver]
        kind = "speed"
        ramp_rpm_per_s = 1000.0
        kp = 117.0
        ki = 16.0
        profile = [[0.0, 0.0], [0.2, 0.0], [0.2, 1000.0], [1.7, 1000.0], [1.7, 0.0]]
    "#;
    let s = synthesised("launch", scenario, PipelineKind::Kf5);
    let error = s.summary.accuracy.unwrap().vehicle_error_rpm.unwrap();
    assert!(error.max_abs < 32.0, "kf5 launch: {} rpm", error.max_abs);
}

/// Full torque from rest on a dry road spins the rear wheels, and then the
/// tyres slide at their friction limit: the vehicle accelerates as a
/// heavier one would. No mass, or one within 50 kg of the truth, is
/// selected (without the slip latch: +189 kg).
#[test]
fn a_slipping_launch_selects_no_wrong_mass() {
    let scenario = r#"
        duration_s = 2.5
        seed = 126
        surface = "dry"
        [driver]
        kind = "torque"
        rate_nm_per_s = 500.0
        speed_limit_rpm = 4500.0
        profile = [[0.0, 50.0], [1.5, 50.0], [1.5, 0.0]]
    "#;
    let s = synthesised("slip", scenario, PipelineKind::Kf5Rls);
    let m = s.summary.mass.unwrap();
    if let Some(kg) = m.selected_kg {
        let truth = m.true_mass_kg.unwrap();
        assert!(
            (kg - truth).abs() <= 50.0,
            "selected {kg} kg, true {truth} kg"
        );
    }
}

/// A cruise at 5000 rpm with 200 kg (speed_5000rpm_200kg) holds a demand
/// near zero and crosses the gap slowly (50–150 ms in backlash). Open loop
/// in backlash (6.38), the model's motor coasted while the real one was
/// still carried, contact was found 48 ms late and the snap back threw vv
/// 49 rpm off (kf5-rls); with the motor side corrected in backlash
/// (`SwitchedKf::correct_motor_side`) it reads 26 rpm. kf4 and kf6 keep
/// (6.38) as printed.
#[test]
fn a_slow_gap_crossing_at_cruise_is_found_in_time() {
    for kind in [PipelineKind::Kf5Rls, PipelineKind::Kf5] {
        assert_vehicle_error_below("speed_5000rpm_200kg", kind, 35.0);
    }
}

/// A +25 -> -25 Nm reversal at 500 Nm/s (Table 7.1 "typical"): after the
/// crossing's impact the wheel, and the Hall speed, sit 80–100 rpm below
/// the vehicle for some 100 ms while the tyre force builds up (with and
/// without the tyres' torsional flex), and kf5's contact corrections
/// dragged vv after it to 106 and 101 rpm off. Its vehicle speed through
/// the ring-out is the accelerometer's (`SwitchedKf::ring_out`, §7.4.3):
/// within the 70 rpm of §6.2.7.
#[test]
fn a_reversal_impact_rings_out_on_the_accelerometer() {
    for name in ["reversal_25nm_pos", "reversal_25nm_three_mass"] {
        assert_vehicle_error_below(name, PipelineKind::Kf5, 70.0);
    }
}

/// A −50 -> +50 Nm reversal (reversal_50nm_neg) spins the wheel both ways
/// for 2.3 s, and kf4's θbl, computed outside the filter from ωm − vv in
/// the model's backlash steps (§6.5.2), integrated the spinning wheel's
/// slip to 10.3 rpm·s, six times α/2. The restart at the slip's end left
/// θdiff at −8.7 rpm·s of twist with no torque demanded, the model's spring
/// drove ωm away from the Hall speed and the corrections took vv 288 rpm
/// off; restarted unwound at the gap's edge (`SwitchedKf::unwind_shaft`:
/// θdiff = 0, θbl = ±α/2) it stays within 73 rpm (the launch's, at 40 ms).
#[test]
fn kf4_restarts_unwound_at_the_gap_after_a_long_slip() {
    for kind in [PipelineKind::Kf4, PipelineKind::Kf4Rls] {
        assert_vehicle_error_below("reversal_50nm_neg", kind, 80.0);
    }
}
