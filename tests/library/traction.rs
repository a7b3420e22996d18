//! The traction-loss detector (`src/firmware/traction.rs`, §7.4.2) on
//! hand-made windows: a wheel that spins up is a slip and the vehicle speed
//! is carried from before it; a drivetrain that follows its accelerometer
//! is none; traction regained ends it; without an accelerometer nothing is
//! found.

use drivebench::cpu::{CostTable, Cpu};
use drivebench::firmware::traction::{Traction, TractionConstants, TractionOutcome};
use drivebench::q::I14Q18;

fn q(x: f64) -> I14Q18 {
    I14Q18::from_f64(x).unwrap()
}

fn traction(cpu: &mut Cpu) -> Traction<Cpu> {
    Traction::new(
        cpu,
        TractionConstants {
            accel_step: q(558.4 * 0.005),
            slip_rise: q(250.0),
            grip_band: q(60.0),
            bias_rate: q(1.0 / 256.0),
            bias_step_limit: q(0.25),
            max_slip_windows: 600,
        },
    )
}

/// Windows of a drive: the Hall speed and the filter's vehicle speed
/// (rpm) and the accelerometer (m/s²); returns the slip flag after
/// each.
fn drive(t: &mut Traction<Cpu>, cpu: &mut Cpu, windows: &[(f64, f64, f64)]) -> Vec<bool> {
    windows
        .iter()
        .map(|&(hall, v_v, a)| {
            t.update(cpu, q(hall), true, q(v_v), Some(q(a)), true, q(0.0));
            t.slipping
        })
        .collect()
}

#[test]
fn a_wheel_that_spins_up_is_a_slip_and_the_accelerometer_carries_the_vehicle() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let mut t = traction(&mut cpu);
    // gripping at 100 rpm, then the Hall gains 100 rpm per window while
    // the accelerometer says 0.2 m/s² and the filter's vv is dragged
    let mut w: Vec<(f64, f64, f64)> = (0..10).map(|_| (100.0, 100.0, 0.0)).collect();
    w.extend((1..=6).map(|i| (100.0 + 100.0 * i as f64, 100.0 + 30.0 * i as f64, 0.2)));
    let slips = drive(&mut t, &mut cpu, &w);
    assert!(!slips[..12].iter().any(|&s| s), "{slips:?}");
    assert!(slips[15], "{slips:?}");
    // carried from vv before the windows that found it, not the dragged vv
    let v = t.v_accel.to_f64();
    assert!((100.0..115.0).contains(&v), "v_accel {v}");
}

#[test]
fn a_drivetrain_that_follows_its_accelerometer_is_no_slip() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let mut t = traction(&mut cpu);
    // a 4.9 m/s² launch: 13.7 rpm per window, Hall, vv and accelerometer agree
    let w: Vec<(f64, f64, f64)> = (0..200)
        .map(|i| (13.7 * i as f64, 13.7 * i as f64, 4.9))
        .collect();
    assert!(!drive(&mut t, &mut cpu, &w).iter().any(|&s| s));
}

#[test]
fn traction_regained_ends_the_slip_and_no_accelerometer_finds_none() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let mut t = traction(&mut cpu);
    let mut w: Vec<(f64, f64, f64)> = (0..10).map(|_| (100.0, 100.0, 0.0)).collect();
    w.extend((1..=5).map(|i| (100.0 + 150.0 * i as f64, 100.0, 0.0)));
    w.extend((0..6).map(|_| (110.0, 100.0, 0.0)));
    let slips = drive(&mut t, &mut cpu, &w);
    assert!(slips[14], "{slips:?}");
    assert!(!slips[20], "{slips:?}");

    let mut t = traction(&mut cpu);
    for i in 0..20 {
        let hall = q(100.0 + 300.0 * i as f64);
        let r = t.update(&mut cpu, hall, true, q(100.0), None, true, q(0.0));
        assert_eq!(r, TractionOutcome::Nothing);
        assert!(!t.slipping);
    }
}

/// Windows with a torque demand (0.01 Nm): (Hall, vv, accelerometer,
/// torque); the slip flag after each.
fn drive_torque(
    t: &mut Traction<Cpu>,
    cpu: &mut Cpu,
    windows: &[(f64, f64, f64, f64)],
) -> Vec<bool> {
    windows
        .iter()
        .map(|&(hall, v_v, a, torque)| {
            t.update(cpu, q(hall), true, q(v_v), Some(q(a)), true, q(torque));
            t.slipping
        })
        .collect()
}

/// 30 windows gripping at 300 rpm, then the Hall gaining `rate` rpm per
/// window with the filter's vv `lag` behind it, the accelerometer at 0
/// and the torque demand `torque`.
fn slow_slip(rate: f64, lag: f64, torque: f64) -> Vec<(f64, f64, f64, f64)> {
    let mut w: Vec<_> = (0..30).map(|_| (300.0, 300.0, 0.0, torque)).collect();
    w.extend((1..=40).map(|i| {
        let hall = 300.0 + rate * i as f64;
        (hall, hall - lag, 0.0, torque)
    }));
    w
}

#[test]
fn a_slow_slip_the_filter_follows_is_found_from_its_anchor() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let mut t = traction(&mut cpu);
    // 10 rpm per window (2,000 rpm/s) never rises 250 rpm in 4 windows
    let slips = drive_torque(&mut t, &mut cpu, &slow_slip(10.0, 80.0, 600.0));
    assert!(!slips[..40].iter().any(|&s| s), "{slips:?}");
    assert!(slips[69], "{slips:?}");
    // carried from the anchor's vv, not the dragged one
    let v = t.v_accel.to_f64();
    assert!((295.0..305.0).contains(&v), "v_accel {v}");
}

#[test]
fn the_slow_test_needs_the_torque_driving_the_wheel_and_a_lead_on_the_filter() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    // braking while the Hall speed rises: the motor is not spinning it up
    let mut t = traction(&mut cpu);
    let slips = drive_torque(&mut t, &mut cpu, &slow_slip(10.0, 80.0, -600.0));
    assert!(!slips.iter().any(|&s| s), "{slips:?}");
    // the filter's vv with the Hall speed: the vehicle accelerates with it
    let mut t = traction(&mut cpu);
    let slips = drive_torque(&mut t, &mut cpu, &slow_slip(10.0, 20.0, 600.0));
    assert!(!slips.iter().any(|&s| s), "{slips:?}");
}
