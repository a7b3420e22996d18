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

/// One window: (Hall, fresh, vv, accelerometer, contact, torque); the
/// slip flag after it.
type Window = (f64, bool, f64, f64, bool, f64);

fn drive_windows(t: &mut Traction<Cpu>, cpu: &mut Cpu, windows: &[Window]) -> Vec<bool> {
    windows
        .iter()
        .map(|&(hall, fresh, v_v, a, contact, torque)| {
            t.update(cpu, q(hall), fresh, q(v_v), Some(q(a)), contact, q(torque));
            t.slipping
        })
        .collect()
}

#[test]
fn a_slip_from_a_standstill_is_found_against_the_vehicle_at_rest() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    // at rest from power-up (no edge), then a reversed wheel on ice gaining
    // 7 rpm per window with the filter's vv following it at 70 %, the
    // vehicle creeping off at -0.2 m/s²
    let mut w: Vec<Window> = (0..10)
        .map(|_| (0.0, false, 0.0, 0.0, false, -600.0))
        .collect();
    w.extend((1..=60).map(|i| {
        let hall = -7.0 * i as f64;
        (hall, true, 0.7 * hall, -0.2, true, -600.0)
    }));
    let mut t = traction(&mut cpu);
    let slips = drive_windows(&mut t, &mut cpu, &w);
    let found = slips.iter().position(|&s| s).expect("a slip");
    // anchored at 0 rpm: found by the position test once the wheel's
    // travel leads the accelerometer's by the gap, a pitch and the twist
    // of 6 Nm (1617 rpm·window), 21 windows after the first edge (the
    // speed test alone, 250 rpm beyond the accelerometer, needs 40;
    // anchored after 100 ms of contact instead, 60)
    assert!((10 + 19..=10 + 23).contains(&found), "found at {found}");
    // carried from the standstill, not from the filter that followed
    let v = t.v_accel.to_f64();
    // (and on by the accelerometer to the last window, -0.56 rpm each)
    assert!((-40.0..-28.0).contains(&v), "v_accel {v}");

    // the same windows from a traction that has seen an edge: no rest
    let mut t = traction(&mut cpu);
    t.update(&mut cpu, q(0.0), true, q(0.0), Some(q(0.0)), false, q(0.0));
    let slips = drive_windows(&mut t, &mut cpu, &w);
    assert!(!slips[..55].iter().any(|&s| s), "{slips:?}");
}

/// Gripping at 800 rpm under a 30 Nm regenerative brake, a tentative slip
/// upwards (the Hall jumping 300 rpm) that ends as the Hall comes back,
/// then the Hall falling `fall` rpm per window for `windows`, then level,
/// the filter's vv 100 rpm above it.
fn swing_back(fall: f64, windows: usize) -> Vec<Window> {
    let mut w: Vec<Window> = (0..10)
        .map(|_| (800.0, true, 800.0, 0.0, true, -3000.0))
        .collect();
    w.push((1100.0, true, 800.0, 0.0, true, -3000.0));
    w.extend((0..5).map(|_| (800.0, true, 800.0, 0.0, true, -3000.0)));
    let mut hall = 800.0;
    for i in 0..16 {
        if i < windows {
            hall -= fall;
        }
        w.push((hall, true, hall + 100.0, 0.0, true, -3000.0));
    }
    w
}

#[test]
fn a_wheel_swung_back_beyond_the_vehicle_after_a_tentative_slip_is_a_slip() {
    let mut cpu = Cpu::new(&CostTable::shipped());
    let mut t = traction(&mut cpu);
    let slips = drive_windows(&mut t, &mut cpu, &swing_back(60.0, 16));
    assert!(slips[10], "{slips:?}");
    assert!(!slips[15], "the tentative slip ended: {slips:?}");
    // 60 rpm per window never rises 250 rpm within 4 windows, but is
    // beyond the accelerometer's 800 rpm by more than that from the 5th
    // window of the fall: the 4th beyond is the slip
    let found = slips[16..].iter().position(|&s| s).map(|i| i + 16);
    assert_eq!(found, Some(16 + 7), "{slips:?}");
    let v = t.v_accel.to_f64();
    assert!((795.0..805.0).contains(&v), "v_accel {v}");

    // a shaft swinging back beyond it for 3 edge windows and returning:
    // none
    let mut t = traction(&mut cpu);
    let mut w = swing_back(60.0, 5);
    for x in w.iter_mut().skip(16 + 7) {
        x.0 = 780.0;
        x.2 = 780.0;
    }
    let slips = drive_windows(&mut t, &mut cpu, &w);
    assert!(!slips[16..].iter().any(|&s| s), "{slips:?}");
}
