//! Tests that would catch a wrong vehicle model (issue 3, §1).

use drivebench::synth::plant::driver::{
    Driver, Measured, Profile, SpeedDriver, SpeedPi, TorqueDriver,
};
use drivebench::synth::plant::{BacklashModel, ModelOptions, Plant, RAD_S_TO_RPM};
use drivebench::vehicle::{Surface, Vehicle};

fn two_mass() -> ModelOptions {
    ModelOptions {
        suspension: false,
        tyre_slip: false,
        three_mass: false,
        ..ModelOptions::default()
    }
}

/// Drives the plant with a torque driver fed with *true* motor speed.
fn run_torque(
    plant: &mut Plant,
    d: &mut TorqueDriver,
    seconds: f64,
    mut each: impl FnMut(&Plant, f64),
) {
    let n = (seconds * 1e9 / plant.step_ns() as f64).round() as i64;
    for _ in 0..n {
        let m = Measured {
            t_ns: plant.time_ns(),
            motor_speed_rpm: plant.motor_speed() * RAD_S_TO_RPM,
            new_speed_sample: true,
            quadrature_counts: 0,
            torque_limit_nm: plant.torque_limit(),
        };
        let c = d.command(&m);
        let applied = plant.step(c.torque_nm, c.brakes);
        each(plant, applied);
    }
}

#[derive(Debug)]
struct Reversal {
    /// time the backlash was entered on the reversal, s
    entry_s: f64,
    /// time the applied motor torque crossed zero, s
    torque_zero_s: f64,
    /// shaft twist at entry, rad
    twist_at_entry: f64,
    /// most negative transmitted torque while the gap was closed on the
    /// driving (positive) side, Nm (< 0 means pulling)
    worst_pull_nm: f64,
    /// time the transmitted (shaft) torque first reached zero on the
    /// reversal, s
    shaft_zero_s: f64,
}

/// §4.2.5: 25 Nm until 2000 rpm, then −25 Nm (fast ramp), two-mass model.
fn reversal(cg: f64, model: BacklashModel) -> Reversal {
    let mut v = Vehicle::thesis();
    v.drivetrain.axle_damping_nm_per_rad_s = cg;
    let opts = ModelOptions {
        backlash_model: model,
        ..two_mass()
    };
    let mut plant = Plant::new(&v, 0.0, Surface::Dry, None, opts);
    let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 25.0)]), 5000.0, None, false);
    let mut reversed_at = None;
    let mut r = Reversal {
        entry_s: f64::NAN,
        torque_zero_s: f64::NAN,
        twist_at_entry: f64::NAN,
        worst_pull_nm: 0.0,
        shaft_zero_s: f64::NAN,
    };
    let mut was_contact = false;
    let n = (3.0e9 / plant.step_ns() as f64) as i64;
    let mut prev_torque = 0.0;
    for _ in 0..n {
        let t = plant.time_ns() as f64 * 1e-9;
        let m = Measured {
            t_ns: plant.time_ns(),
            motor_speed_rpm: plant.motor_speed() * RAD_S_TO_RPM,
            new_speed_sample: true,
            quadrature_counts: 0,
            torque_limit_nm: plant.torque_limit(),
        };
        if reversed_at.is_none() && m.motor_speed_rpm >= 2000.0 {
            reversed_at = Some(t);
            d.profile = Profile::new(vec![(0.0, -25.0)]);
        }
        let c = d.command(&m);
        let applied = plant.step(c.torque_nm, c.brakes);
        let tr = plant.truth();
        let t = plant.time_ns() as f64 * 1e-9;
        if reversed_at.is_some() {
            if r.torque_zero_s.is_nan() && prev_torque > 0.0 && applied <= 0.0 {
                r.torque_zero_s = t;
            }
            if r.shaft_zero_s.is_nan() && tr.shaft_torque_nm <= 0.0 {
                r.shaft_zero_s = t;
            }
            if was_contact && tr.in_backlash && r.entry_s.is_nan() {
                r.entry_s = t;
                r.twist_at_entry = tr.shaft_twist_rad;
            }
        }
        let half = plant.params().half_gap * plant.params().n;
        if !tr.in_backlash
            && tr.backlash_rad_at_motor > 0.0
            && tr.backlash_rad_at_motor >= half * 0.999
        {
            was_contact = true;
            r.worst_pull_nm = r.worst_pull_nm.min(tr.shaft_torque_nm);
        }
        prev_torque = applied;
    }
    r
}

#[test]
fn backlash_experiment_4_2_5() {
    for &cg in &[0.15, 15.0, 150.0] {
        let phys = reversal(cg, BacklashModel::Physical);
        let dz = reversal(cg, BacklashModel::DeadZone);
        eprintln!("cg {cg}: physical {phys:?}\n        dead-zone {dz:?}");
        assert!(phys.entry_s.is_finite() && dz.entry_s.is_finite());
        // the physical model never pulls across the gap
        assert!(
            phys.worst_pull_nm > -1e-6,
            "cg {cg}: pull {}",
            phys.worst_pull_nm
        );
        if cg >= 15.0 {
            // enters the backlash with the shaft still twisted (§4.2.4: "it
            // is possible for the backlash to be entered whilst the shaft is
            // still twisted"): the twist at entry is a sizeable fraction of
            // the 25 Nm contact twist (25·12.28/9100 = 0.034 rad)
            assert!(
                phys.twist_at_entry > 0.1 * 25.0 * 12.28 / 9100.0,
                "cg {cg}: {phys:?}"
            );
            // and earlier than the dead-zone model, which only enters once
            // the twist has unwound, after pulling across the gap
            assert!(phys.twist_at_entry > 0.0, "cg {cg}: {phys:?}");
            assert!(
                dz.entry_s > phys.entry_s,
                "cg {cg}: dz {dz:?} phys {phys:?}"
            );
            assert!(dz.worst_pull_nm < -1.0, "cg {cg}: {dz:?}");
        }
    }
    // at very low damping the two models agree (§4.2.5.2)
    let (p, d) = (
        reversal(0.15, BacklashModel::Physical),
        reversal(0.15, BacklashModel::DeadZone),
    );
    assert!((p.entry_s - d.entry_s).abs() < 0.5e-3, "{p:?} {d:?}");
    assert!(p.twist_at_entry.abs() < 1e-4, "{p:?}");
}

/// A vehicle without any loss: no friction, stiction, damping, rolling
/// resistance or drag.
fn lossless() -> Vehicle {
    let mut v = Vehicle::thesis();
    let d = &mut v.drivetrain;
    d.motor_friction_nm_per_rad_s = 0.0;
    d.motor_stiction_nm = 0.0;
    d.shaft_wheel_friction_nm_per_rad_s = 0.0;
    d.shaft_wheel_stiction_nm = 0.0;
    d.front_axle_friction_nm_per_rad_s = 0.0;
    d.axle_damping_nm_per_rad_s = 0.0;
    d.wheel_rot_damping_nm_per_rad_s = 0.0;
    v.rolling.cr0 = 0.0;
    v.rolling.cr1_s_per_m = 0.0;
    v.rolling.cr2_s2_per_m2 = None;
    v.rolling.cr2_n_s2_per_m2 = Some(0.0);
    v.body.drag_coefficient = 0.0;
    v
}

/// Energy tolerance of the conservation test, relative.
const ENERGY_TOL: f64 = 1e-4;

#[test]
fn no_torque_no_losses_conserves_energy() {
    for three_mass in [false, true] {
        let v = lossless();
        let opts = ModelOptions {
            three_mass,
            ..two_mass()
        };
        let mut plant = Plant::new(&v, 0.0, Surface::Dry, None, opts);
        // the motor swings across the gap at 1000 rpm and hits the vehicle
        plant.set_motor_speed(1000.0 / RAD_S_TO_RPM);
        let e0 = plant.energy();
        let mut worst = 0.0f64;
        let mut impacts = 0;
        let mut was_gap = true;
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 0.0)]), 1e9, None, false);
        run_torque(&mut plant, &mut d, 2.0, |p, _| {
            worst = worst.max((p.energy() - e0).abs() / e0);
            let gap = p.truth().in_backlash;
            if was_gap && !gap {
                impacts += 1;
            }
            was_gap = gap;
        });
        let t = plant.truth();
        eprintln!("three_mass {three_mass}: e0 {e0:.4} J, worst drift {worst:.2e}, impacts {impacts}, v {:.4}", t.vehicle_speed_mps);
        assert!(impacts >= 2, "the test must exercise impacts: {impacts}");
        assert!(t.vehicle_speed_mps > 0.01, "energy went into the vehicle");
        assert!(worst < ENERGY_TOL, "three_mass {three_mass}: drift {worst}");
    }
    // and with the thesis' losses the same swing loses energy (the test can fail)
    let mut plant = Plant::new(&Vehicle::thesis(), 0.0, Surface::Dry, None, two_mass());
    plant.set_motor_speed(1000.0 / RAD_S_TO_RPM);
    let e0 = plant.energy();
    let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 0.0)]), 1e9, None, false);
    run_torque(&mut plant, &mut d, 0.5, |_, _| {});
    assert!(plant.energy() < 0.9 * e0);
}

#[test]
fn locked_wheels_isolate_the_drivetrain() {
    // §5.2.2/5.2.3: brakes on, 37.5 Nm applied then removed
    let run = |load: f64, surface: Surface| {
        let mut plant = Plant::new(
            &Vehicle::thesis(),
            load,
            surface,
            None,
            ModelOptions::default(),
        );
        let mut d = TorqueDriver::new(
            Profile::new(vec![(0.0, 37.5), (1.0, 37.5), (1.0, 0.0)]),
            1e6,
            None,
            true,
        );
        let mut angles = Vec::new();
        let mut held = None;
        let mut moved = 0.0f64;
        run_torque(&mut plant, &mut d, 2.0, |p, _| {
            let t = p.truth();
            angles.push(t.motor_angle_rad);
            moved = moved.max(t.vehicle_speed_mps.abs()).max(t.distance_m.abs());
            if p.time_ns() == 990_000_000 {
                held = Some(t);
            }
        });
        (angles, held.expect("sampled at 0.99 s"), moved)
    };
    let (a, held, moved) = run(0.0, Surface::Dry);
    assert_eq!(moved, 0.0, "the vehicle must not move with the brakes on");
    // steady wind-up: backlash closed, shaft twisted by T·n/k_g at the wheel
    let v = Vehicle::thesis();
    let n = v.drivetrain.gear_ratio;
    let twist = 37.5 * n / v.drivetrain.axle_stiffness_nm_per_rad;
    assert!(
        (held.shaft_twist_rad - twist).abs() < 0.005 * twist,
        "{held:?}"
    );
    let expect_angle = v.backlash_rad_at_motor() / 2.0 + twist * n;
    assert!(
        (held.motor_angle_rad - expect_angle).abs() < 0.005 * expect_angle,
        "{held:?}"
    );
    // after release the motor swings back into the gap
    assert!(a.iter().skip(8000).any(|&th| th < expect_angle - twist * n));
    // mass, load and road surface have no influence at all
    let (b, _, _) = run(500.0, Surface::Icy);
    assert_eq!(a, b);
}

#[test]
fn steady_speed_balances_the_5_3_2_losses() {
    let v = Vehicle::thesis();
    let mut plant = Plant::new(&v, 0.0, Surface::Dry, None, ModelOptions::default());
    let pi = SpeedPi::new(117.0, 32.0, 0.001);
    let mut d = SpeedDriver::new(Profile::new(vec![(0.0, 1500.0)]), 1000.0, pi, None);
    let n = (12.0e9 / plant.step_ns() as f64) as i64;
    let (mut sum_t, mut k) = (0.0, 0);
    let mut last = plant.truth();
    for i in 0..n {
        let m = Measured {
            t_ns: plant.time_ns(),
            motor_speed_rpm: plant.motor_speed() * RAD_S_TO_RPM,
            new_speed_sample: i % 40 == 0,
            quadrature_counts: 0,
            torque_limit_nm: plant.torque_limit(),
        };
        let c = d.command(&m);
        let applied = plant.step(c.torque_nm, false);
        if plant.time_ns() > 10_000_000_000 {
            sum_t += applied;
            k += 1;
            last = plant.truth();
        }
    }
    let t_mean = sum_t / k as f64;
    // the losses of §4.3/§5.3.2 referred to the motor, as the plant states
    // them (Params::steady_losses), against the torque the PI settled at
    let w = last.motor_speed_rad_s;
    let p = plant.params();
    let l = p.steady_losses(w / p.n * p.r);
    let expect = l.total() * p.r / p.n;
    eprintln!(
        "1500 rpm: torque {t_mean:.4} Nm, losses {expect:.4} Nm ({l:?}) at {:.1} rpm",
        w * RAD_S_TO_RPM
    );
    assert!((w * RAD_S_TO_RPM - 1500.0).abs() < 5.0);
    assert!(
        (t_mean - expect).abs() < 0.01 * expect,
        "{t_mean} vs {expect}"
    );
}

/// Convergence tolerance: halving the 125 µs step moves the motor speed by
/// less than this, rpm (0.13 % of the 1860 rpm peak), and the vehicle speed by
/// less than 3e-3 m/s. The largest difference sits at the backlash impact
/// after the reversal (the stop is a kink, so the error there is first
/// order: halving again halves it, see CONV_DEBUG).
const CONVERGENCE_RPM: f64 = 2.5;

#[test]
fn halving_the_step_converges() {
    let run = |step_us: f64| {
        let opts = ModelOptions {
            step_us,
            ..ModelOptions::default()
        };
        let mut plant = Plant::new(&Vehicle::thesis(), 0.0, Surface::Dry, None, opts);
        let prof = Profile::new(vec![
            (0.0, 25.0),
            (1.5, 25.0),
            (1.5, -25.0),
            (2.5, -25.0),
            (2.5, 0.0),
        ]);
        let mut d = TorqueDriver::new(prof, 500.0, None, false);
        let mut out = Vec::new();
        run_torque(&mut plant, &mut d, 3.0, |p, _| {
            if p.time_ns() % 1_000_000 == 0 {
                let t = p.truth();
                out.push((t.motor_speed_rad_s * RAD_S_TO_RPM, t.vehicle_speed_mps));
            }
        });
        out
    };
    let (a, b) = (run(125.0), run(62.5));
    if std::env::var("CONV_DEBUG").is_ok() {
        let c = run(31.25);
        let e = |x: &[(f64, f64)], y: &[(f64, f64)]| {
            x.iter()
                .zip(y)
                .enumerate()
                .map(|(i, (p, q))| ((p.0 - q.0).abs(), i))
                .fold((0.0, 0), |m, z| if z.0 > m.0 { z } else { m })
        };
        eprintln!("125 vs 62.5 {:?}; 62.5 vs 31.25 {:?}", e(&a, &b), e(&b, &c));
    }
    assert_eq!(a.len(), b.len());
    let dw = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.0 - y.0).abs())
        .fold(0.0, f64::max);
    let dv = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x.1 - y.1).abs())
        .fold(0.0, f64::max);
    let peak = a.iter().map(|x| x.0.abs()).fold(0.0, f64::max);
    eprintln!("convergence: max |Δω_m| {dw:.4} rpm (peak {peak:.0} rpm), max |Δv| {dv:.2e} m/s");
    assert!(peak > 1000.0, "the run must reach speed: {peak}");
    assert!(dw < CONVERGENCE_RPM, "{dw}");
    assert!(dv < 3e-3, "{dv}");
}

#[test]
fn load_transfer_under_acceleration_with_any_load() {
    // §4.4: accelerating moves load to the rear axle: in the mean over the
    // (lightly damped) body bounce, ΔFz_r = (T_w + m_s·a·h + m_s·g·h·θ)/l,
    // the wheel-torque reaction plus the inertial moment
    for load in [0.0, 200.0, 500.0] {
        let v = Vehicle::thesis();
        let opts = ModelOptions {
            tyre_slip: false,
            ..ModelOptions::default()
        };
        let mut plant = Plant::new(&v, load, Surface::Dry, None, opts);
        let fz0 = plant.truth();
        let layout = drivebench::synth::plant::suspension::MassLayout::new(&v, load);
        let l = v.body.wheelbase_m;
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 30.0)]), 500.0, None, false);
        let (mut sum_dfz, mut sum_expect, mut sum_total, mut n) = (0.0, 0.0, 0.0, 0.0);
        let mut worst_pitch = 0.0f64;
        run_torque(&mut plant, &mut d, 2.5, |p, _| {
            let t = p.truth();
            worst_pitch = worst_pitch.max(t.pitch_rad.abs());
            if p.time_ns() > 500_000_000 {
                sum_dfz += t.fz_rear_n - fz0.fz_rear_n;
                sum_expect += (t.shaft_torque_nm
                    + layout.sprung
                        * layout.h
                        * (t.accel_mps2 + drivebench::vehicle::G * t.pitch_rad))
                    / l;
                sum_total += t.fz_front_n + t.fz_rear_n;
                n += 1.0;
            }
        });
        let (dfz, expect) = (sum_dfz / n, sum_expect / n);
        let t = plant.truth();
        let m = t.mass_kg;
        eprintln!(
            "load {load}: mean ΔFz_r {dfz:.1} N (expected {expect:.1}), pitch {:.4} rad",
            t.pitch_rad
        );
        assert!(t.accel_mps2 > 0.3, "accelerating");
        assert!(dfz > 200.0, "load moves to the rear: {dfz}");
        assert!(
            (dfz - expect).abs() < 0.05 * expect,
            "load {load}: {dfz} vs {expect}"
        );
        assert!((sum_total / n - m * drivebench::vehicle::G).abs() < 0.005 * m * 9.81);
        assert!(
            t.pitch_rad > 0.0 && worst_pitch < 0.05,
            "squat, nose up, small: {worst_pitch}"
        );
    }
}

#[test]
fn suspension_energy_balances_the_torque_reaction_work() {
    // The half car and its coupling to the longitudinal motion (4.26–4.50),
    // undamped, on a lossless vehicle: the only energy that enters or leaves
    // is the work of the wheel-torque reaction on the body (4.40–4.49 apply
    // it to the body but the drivetrain does not feel the body pitch), so
    // E(t) − E(0) = ∫ T_w·θ̇_v dt.
    let mut v = lossless();
    v.suspension.c_front_n_per_mps = 0.0;
    v.suspension.c_rear_n_per_mps = 0.0;
    let opts = ModelOptions {
        suspension: true,
        ..two_mass()
    };
    let mut plant = Plant::new(&v, 200.0, Surface::Dry, None, opts);
    plant.set_motor_speed(1000.0 / RAD_S_TO_RPM);
    let e0 = plant.energy();
    let h = plant.step_ns() as f64 * 1e-9;
    let mut work = 0.0;
    let mut prev = plant.truth().shaft_torque_nm * plant.truth().pitch_rate_rad_s;
    let (mut worst, mut max_work, mut max_pitch) = (0.0f64, 0.0f64, 0.0f64);
    let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 0.0)]), 1e9, None, false);
    run_torque(&mut plant, &mut d, 2.0, |p, _| {
        let t = p.truth();
        let now = t.shaft_torque_nm * t.pitch_rate_rad_s;
        work += 0.5 * h * (prev + now);
        prev = now;
        worst = worst.max((p.energy() - e0 - work).abs() / e0);
        max_work = max_work.max(work.abs() / e0);
        max_pitch = max_pitch.max(t.pitch_rad.abs());
    });
    eprintln!("suspension: energy balance error {worst:.2e} of E0 (reaction work up to {max_work:.2e}), max pitch {max_pitch:.2e} rad");
    assert!(max_pitch > 1e-4, "the body must pitch: {max_pitch}");
    assert!(
        max_work > 1e-2,
        "the test must see reaction work: {max_work}"
    );
    assert!(worst < 5e-4, "{worst}");
}

#[test]
fn gradient_pulls_the_vehicle_back_by_m_g_sin_theta() {
    use drivebench::synth::plant::resistance::Ramp;
    let v = Vehicle::thesis();
    let angle = 5f64.to_radians();
    // both axles already on the ramp
    let ramp = Ramp {
        start_m: -5.0,
        angle_rad: angle,
    };
    let opts = ModelOptions {
        tyre_slip: false,
        ..ModelOptions::default()
    };
    let mut plant = Plant::new(&v, 0.0, Surface::Dry, Some(ramp.into()), opts);
    let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 0.0)]), 1e9, None, false);
    run_torque(&mut plant, &mut d, 1.0, |_, _| {});
    let t = plant.truth();
    assert!((t.gradient_rad - angle).abs() < 1e-9, "{}", t.gradient_rad);
    assert!(
        t.vehicle_speed_mps < -0.5,
        "rolls back: {}",
        t.vehicle_speed_mps
    );
    // mean deceleration ≈ (m g sin θ − rolling − stiction)/M_eff
    let m = t.mass_kg;
    let m_eff = m
        + (v.drivetrain.shaft_wheel_inertia_kgm2 + v.drivetrain.front_axle_inertia_kgm2)
            / 0.21f64.powi(2)
        + v.drivetrain.motor_inertia_kgm2 * (12.28f64 / 0.21).powi(2);
    let f_grad = m * 9.81 * angle.sin();
    let f_roll = v.rolling.cr0 * v.rolling.cr0_moving_scaler * m * 9.81
        + v.drivetrain.shaft_wheel_stiction_nm / 0.21;
    let expect = -(f_grad - f_roll) / m_eff;
    let mean_a = t.vehicle_speed_mps / 1.0;
    assert!(
        (mean_a - expect).abs() < 0.1 * expect.abs(),
        "{mean_a} vs {expect}"
    );
    // holding torque: m g sin θ · r / n plus a little keeps it still
    let hold = f_grad * 0.21 / 12.28;
    let mut plant = Plant::new(&v, 0.0, Surface::Dry, Some(ramp.into()), opts);
    let mut d = TorqueDriver::new(Profile::new(vec![(0.0, hold)]), 1e9, None, false);
    run_torque(&mut plant, &mut d, 1.0, |_, _| {});
    let t = plant.truth();
    // (it settles back while the backlash closes, then holds)
    assert!(
        t.vehicle_speed_mps.abs() < 1e-3 && t.distance_m.abs() < 0.05,
        "held on the ramp: {t:?}"
    );
}

#[test]
fn traction_is_limited_by_mu_times_the_rear_load() {
    // 50 Nm at the motor = 2924 N at the tyres: more than μ·Fz_r on every
    // surface, so the rear wheels spin and the vehicle accelerates at about
    // μ·Fz_r/m; a gentle 40 % of the traction limit grips
    let v = Vehicle::thesis();
    for (surface, mu, gentle) in [
        (Surface::Dry, 0.6, 12.0),
        (Surface::Wet, 0.5, 10.0),
        (Surface::Icy, 0.2, 4.0),
    ] {
        let mut plant = Plant::new(&v, 0.0, surface, None, ModelOptions::default());
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, 50.0)]), 500.0, Some(4500.0), false);
        // (above 1528 rpm the 8 kW envelope cuts the torque and dry tyres
        // grip again, so look at the first 0.6 s)
        let curve = drivebench::synth::plant::tyre::TyreCurve::new(*v.tyres.for_surface(surface));
        let layout = drivebench::synth::plant::suspension::MassLayout::new(&v, 0.0);
        let m_body = layout.total + v.drivetrain.front_axle_inertia_kgm2 / 0.0441;
        // x momentum of vehicle and pitching body (4.4 with 4.50)
        let momentum = |t: &drivebench::synth::plant::Truth| {
            m_body * t.vehicle_speed_mps - layout.sprung * layout.h * t.pitch_rate_rad_s
        };
        let (mut slipped, mut sum_a, mut sum_fz, mut impulse, mut n) = (true, 0.0, 0.0, 0.0, 0.0);
        let mut p0 = None;
        run_torque(&mut plant, &mut d, 0.6, |p, _| {
            let t = p.truth();
            if p.time_ns() > 300_000_000 {
                p0.get_or_insert(momentum(&t));
                slipped &= t.slipping;
                sum_a += t.accel_mps2;
                sum_fz += t.fz_rear_n;
                // the sliding friction of eq. 4.52 at the present slip, less
                // rolling resistance (4.24) and drag (4.16)
                let vv = t.vehicle_speed_mps;
                let pp = p.params();
                let roll = -pp.rolling.moving_total(vv, t.fz_front_n, t.fz_rear_n);
                let drag = -drivebench::synth::plant::resistance::drag_force(
                    pp.drag.0, pp.drag.1, pp.drag.2, pp.drag.3, vv,
                );
                impulse += (curve.mu_sliding(t.tyre_slip) * t.fz_rear_n - roll - drag) * 125e-6;
                n += 1.0;
            }
        });
        let t = plant.truth();
        let a_max = mu * (sum_fz / n) / t.mass_kg;
        eprintln!("{surface:?}: slipped {slipped}, mean a {:.3} (μFz/m {a_max:.3}), wheel {:.1} rad/s vs v/r {:.1}", sum_a / n, t.rear_wheel_speed_rad_s, t.vehicle_speed_mps / 0.21);
        assert!(slipped, "{surface:?}: sliding throughout 0.3–0.6 s");
        assert!(
            t.rear_wheel_speed_rad_s * 0.21 > 1.2 * t.vehicle_speed_mps,
            "{surface:?}: wheels spin"
        );
        // never more than the peak, and the momentum gained is the impulse
        // of the sliding tyre force
        assert!(
            sum_a / n < a_max,
            "{surface:?}: {} vs peak {a_max}",
            sum_a / n
        );
        let gained = momentum(&t) - p0.expect("window sampled");
        eprintln!("  momentum gained {gained:.2} N s, tyre impulse {impulse:.2} N s");
        assert!(
            (gained - impulse).abs() < 0.03 * impulse.abs() + 0.5,
            "{surface:?}: {gained} vs {impulse}"
        );
        let mut plant = Plant::new(&v, 0.0, surface, None, ModelOptions::default());
        let mut d = TorqueDriver::new(Profile::new(vec![(0.0, gentle)]), 50.0, None, false);
        let mut slipped = false;
        run_torque(&mut plant, &mut d, 1.0, |p, _| {
            slipped |= p.truth().slipping
        });
        assert!(!slipped, "{surface:?}: {gentle} Nm must grip");
        assert!(
            plant.truth().vehicle_speed_mps > 0.1,
            "{surface:?}: and move"
        );
    }
}

#[test]
fn breakaway_needs_the_stationary_rolling_resistance() {
    // 4.22/4.23 with the motor and axle stiction: the vehicle stays put below
    // C_r0·Fz (+ T_stic-s/r) at the wheels plus T_stic-m at the motor, and
    // moves above it
    let v = Vehicle::thesis();
    let (n, r) = (v.drivetrain.gear_ratio, v.drivetrain.tyre_radius_m);
    let fz = v.total_mass_kg(0.0) * drivebench::vehicle::G;
    let threshold = (v.rolling.cr0 * fz + v.drivetrain.shaft_wheel_stiction_nm / r) * r / n
        + v.drivetrain.motor_stiction_nm;
    for (factor, moves) in [(0.9, false), (1.1, true)] {
        // backlash already closed and a slow ramp, so no impact kicks it loose
        // (an impact does: the stiction at rest is 1/0.7 of the moving one)
        let mut plant = Plant::new(&v, 0.0, Surface::Dry, None, ModelOptions::default());
        plant.set_backlash_side(1.0);
        let mut d = TorqueDriver::new(
            Profile::new(vec![(0.0, factor * threshold)]),
            5.0,
            None,
            false,
        );
        let mut dist = 0.0f64;
        run_torque(&mut plant, &mut d, 1.5, |p, _| {
            dist = dist.max(p.truth().distance_m.abs())
        });
        assert_eq!(
            dist > 1e-3,
            moves,
            "{factor} × {threshold:.3} Nm: moved {dist} m"
        );
    }
}
