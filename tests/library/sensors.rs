//! The synthesised sensors agree with the plant's ground truth the way the
//! real ones would (§5.1.3–5.1.5), and the current-loop lag behaves as a
//! first-order lag.

use std::f64::consts::TAU;
use std::path::Path;

use drivebench::recording::Recording;
use drivebench::synth::plant::{ModelOptions, Plant};
use drivebench::synth::scenario::Scenario;
use drivebench::synth::synthesise;
use drivebench::vehicle::{Surface, Vehicle};

fn run(extra: &str) -> Recording {
    let text = format!(
        r#"
duration_s = 4.0
seed = 21
{extra}
[driver]
kind = "speed"
kp = 117.0
ki = 16.0
profile = [[0.0, 0.0], [0.2, 0.0], [0.2, 2000.0]]
"#
    );
    let sc = Scenario::from_toml_str(&text, Path::new("sensors.toml")).expect("valid");
    synthesise(&sc, sc.file.seed, None, |_| {}).expect("runs")
}

fn col(r: &Recording, topic: &str, field: &str) -> Vec<f64> {
    r.series(topic, field).expect("present").values
}

#[test]
fn encoders_count_what_the_motor_turned() {
    let r = run("");
    let angle = col(&r, "/truth/drivetrain", "motor_angle_rad"); // 1 ms
    let quad = col(&r, "/sensors/quadrature", "position_counts"); // 5 ms
    let hall = col(&r, "/sensors/hall", "position_edges");
    assert_eq!(quad.len(), 801);
    let mut moved = 0.0f64;
    for (i, (&q, &h)) in quad.iter().zip(&hall).enumerate() {
        let th = angle[i * 5];
        moved = moved.max(th.abs());
        // 256 counts/rev, no noise: the count is the angle floored (±1 at an edge)
        assert!(
            (q - (th * 256.0 / TAU).floor()).abs() <= 1.0,
            "quadrature {q} vs θ {th} at sample {i}"
        );
        // 24 edges/rev with placement noise: within one edge
        assert!(
            (h - th * 24.0 / TAU).abs() <= 1.5,
            "hall {h} vs θ {th} at sample {i}"
        );
    }
    assert!(moved > 100.0, "the motor turned many revolutions: {moved}");
}

#[test]
fn hall_speed_tracks_motor_speed_at_steady_speed_and_is_honest_at_rest() {
    let r = run("");
    let speed = col(&r, "/sensors/hall", "speed_rpm");
    let edges = col(&r, "/sensors/hall", "edges");
    let truth = col(&r, "/truth/drivetrain", "motor_speed_rpm");
    // at rest (before the demand) no edges and zero speed
    assert!(edges[..30].iter().all(|&e| e == 0.0));
    assert!(speed[..30].iter().all(|&s| s == 0.0));
    // at 2000 rpm (≈ 3.3 edges per 5 ms window) the windowed speed is within
    // 3 % of the true speed averaged over the same window
    let mut checked = 0;
    for i in 600..800 {
        let mean: f64 = truth[i * 5 - 5..i * 5].iter().sum::<f64>() / 5.0;
        if mean > 1500.0 {
            assert!(
                (speed[i] - mean).abs() < 0.03 * mean,
                "sample {i}: {} vs {mean}",
                speed[i]
            );
            assert!(edges[i] >= 2.0);
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");
}

#[test]
fn wheel_speeds_show_one_gap_spike_per_revolution() {
    let r = run("sensor_noise = false");
    let fl = col(&r, "/sensors/wheel_speed", "front_left_mps"); // 10 ms
    let v = col(&r, "/truth/drivetrain", "vehicle_speed_mps");
    let dist = col(&r, "/truth/vehicle", "distance_m");
    let (mut near, mut low) = (0, 0);
    for i in 250..400 {
        let vt = v[i * 10];
        if (fl[i] - vt).abs() < 0.03 * vt {
            near += 1;
        } else if fl[i] < 0.8 * vt {
            low += 1;
        }
    }
    // revolutions of the front wheel over that window, each with one gap.
    // The gap interval is the latest one from the edge that closes it to
    // the next edge, one magnet interval T_e, so the 10 ms samples see it
    // revs·T_e/10 ms times: once per revolution at T_e = 10 ms (1.5 m/s),
    // less often faster (at ≈ 2000 rpm T_e ≈ 8 ms)
    let revs = (dist[399] - dist[250]) / (TAU * 0.21);
    let v_mean = (dist[399] - dist[250]) / 1.49;
    let t_edge = TAU * 0.21 / (48.0 + 0.4) / v_mean;
    let expected = revs * (t_edge / 0.010);
    assert!(near > 100, "{near}");
    assert!(
        (low as f64 - expected).abs() <= 1.5,
        "{low} low samples for {revs:.1} revolutions (expected {expected:.1})"
    );
}

#[test]
fn accelerometer_measures_the_vehicle_acceleration() {
    let r = run("");
    let ax = col(&r, "/sensors/accelerometer", "accel_x_mps2"); // 10 ms
    let a = col(&r, "/truth/vehicle", "accel_mps2");
    let pitch = col(&r, "/truth/vehicle", "pitch_rad");
    let n = ax.len().min(a.len());
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let specific: Vec<f64> = (0..n).map(|i| a[i] + 9.81 * pitch[i].sin()).collect();
    let (ma, mt) = (mean(&ax[20..n]), mean(&specific[20..n]));
    assert!((ma - mt).abs() < 0.02, "{ma} vs {mt}");
    // noise is there but small
    let var = ax[20..n]
        .iter()
        .zip(&specific[20..n])
        .map(|(m, t)| (m - t).powi(2))
        .sum::<f64>()
        / (n - 20) as f64;
    assert!(
        var.sqrt() > 0.01 && var.sqrt() < 0.5,
        "rms error {}",
        var.sqrt()
    );
    // and is quantised to 3.9 mg
    assert!(ax
        .iter()
        .all(|x| ((x / 0.0383) - (x / 0.0383).round()).abs() < 0.01));
}

#[test]
fn current_loop_lag_is_first_order() {
    let tau_ms = 2.0;
    let opts = ModelOptions {
        current_loop_tau_ms: tau_ms,
        suspension: false,
        ..ModelOptions::default()
    };
    let mut p = Plant::new(&Vehicle::thesis(), 0.0, Surface::Dry, None, opts);
    let mut applied = Vec::new();
    for _ in 0..80 {
        applied.push(p.step(10.0, true));
    }
    // after one time constant (16 steps of 125 µs) 63 % of the step
    let at_tau = applied[15];
    assert!(
        (at_tau - 10.0 * (1.0 - (-1.0f64).exp())).abs() < 0.05,
        "{at_tau}"
    );
    assert!(applied[79] > 9.8);
    // without the lag the torque is the demand at once
    let mut q = Plant::new(
        &Vehicle::thesis(),
        0.0,
        Surface::Dry,
        None,
        ModelOptions::default(),
    );
    assert_eq!(q.step(10.0, true), 10.0);
}
