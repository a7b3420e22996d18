//! Closed-loop synthesis: a scenario's driver drives the plant, the sensors
//! observe it, and everything lands in a [`Recording`] (see
//! `docs/recording-format.md`). Deterministic: the same scenario and seed
//! give the same recording, and so the same MCAP bytes.

pub mod plant;
pub mod scenario;

use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::Path;

use crate::recording::schema::{
    self, ACCELEROMETER, DRIVER, HALL, QUADRATURE, TORQUE_DEMAND, TRUTH, TRUTH_VEHICLE, WHEEL_SPEED,
};
use crate::recording::{
    to_mcap_bytes, Channel, Compression, Encoding, Recording, RecordingError, Rows, StreamEncoder,
    META_RUN, META_SCENARIO, META_VEHICLE,
};
use crate::synth::plant::driver::{Command, Driver, Measured};
use crate::synth::plant::sensors::{Accelerometer, EdgeEncoder, EdgeTimingSpeed, WheelSpeedSensor};
use crate::synth::plant::{Plant, Truth, RAD_S_TO_RPM};
use crate::synth::scenario::Scenario;
use crate::util::num::round;
use crate::vehicle::G;

/// Hall edges per motor revolution (§5.1.3).
pub const HALL_EDGES_PER_REV: usize = 24;
/// Quadrature edges per motor revolution (64 ppr, §5.1.3).
pub const QUADRATURE_EDGES_PER_REV: usize = 256;
/// No Hall edge for this long: speed reported as 0.
pub const HALL_TIMEOUT_NS: i64 = 100_000_000;

/// Torque demand resolution, Nm: the firmware's 0.01 Nm unit (§6.2.3).
pub const TORQUE_LSB_NM: f64 = 0.01;

/// Sensor noise stream ids (one ChaCha8 stream each).
const STREAM_HALL: u64 = 1;
const STREAM_QUAD: u64 = 2;
const STREAM_WHEEL_FL: u64 = 3;
const STREAM_WHEEL_RR: u64 = 4;
const STREAM_ACCEL: u64 = 5;

fn channel(topic: &str, duration_s: f64) -> Channel {
    let spec = schema::spec(topic).expect("drivebench channel");
    let mut c = Channel::from_spec(spec);
    let n = (duration_s * 1e9 / spec.period_ns as f64) as usize + 1;
    c.times_ns.reserve(n);
    c.values.reserve(n * c.fields.len());
    c
}

/// Runs `sc` with `seed` (the scenario's own unless overridden) and returns
/// the recording. `progress` is called with the fraction done, about every
/// 1 % of the run.
/// The simulation left the physically meaningful range (a model bug or
/// parameters far outside the vehicle's).
#[derive(Debug, thiserror::Error)]
#[error("{scenario}: the plant diverged at t = {t_s:.6} s ({what})")]
pub struct SynthError {
    pub scenario: String,
    pub t_s: f64,
    pub what: String,
}

/// Runs the scenario; see above.
pub fn synthesise(
    sc: &Scenario,
    seed: u64,
    driver: Option<Box<dyn Driver>>,
    progress: impl FnMut(f64),
) -> Result<Recording, SynthError> {
    synthesise_in_blocks(sc, seed, driver, progress, true, |_| {})
}

/// The channels of a synthetic recording, in order.
const TOPICS: [&str; 8] = [
    TORQUE_DEMAND,
    HALL,
    QUADRATURE,
    WHEEL_SPEED,
    ACCELEROMETER,
    DRIVER,
    TRUTH,
    TRUTH_VEHICLE,
];

/// Simulated time between the blocks [`synthesise_in_blocks`] hands out, ns.
const BLOCK_NS: i64 = 250_000_000;

/// [`synthesise`] that also hands the channels (in recording order) to
/// `block` every [`BLOCK_NS`] of simulated time and at the end, each time
/// holding every sample before the time reached and none after it; unless
/// `keep`, the channels are emptied after each block (they then hold the
/// samples since the block before, and the recording returned only the
/// last block's).
fn synthesise_in_blocks(
    sc: &Scenario,
    seed: u64,
    driver: Option<Box<dyn Driver>>,
    mut progress: impl FnMut(f64),
    keep: bool,
    mut block: impl FnMut(&[&Channel]),
) -> Result<Recording, SynthError> {
    let f = &sc.file;
    let mut plant = Plant::new(&sc.vehicle, f.load_kg, f.surface, sc.road(), f.model);
    if f.initial_speed_mps != 0.0 {
        plant.set_initial_speed(f.initial_speed_mps);
    }
    let mut driver = driver.unwrap_or_else(|| sc.driver());
    let noise = sc.noise();
    let r = plant.params().r;
    let jitter_ns = noise.edge_timing_jitter_us * 1e3;
    let mut hall = EdgeEncoder::new(
        HALL_EDGES_PER_REV,
        noise.hall_edge_placement_deg.to_radians(),
        jitter_ns,
        seed,
        STREAM_HALL,
        0.0,
    );
    let mut hall_speed = EdgeTimingSpeed::new(TAU / HALL_EDGES_PER_REV as f64, HALL_TIMEOUT_NS);
    let mut quad = EdgeEncoder::new(QUADRATURE_EDGES_PER_REV, 0.0, 0.0, seed, STREAM_QUAD, 0.0);
    // magnet placement error as an angle on a ring of ~0.1 m radius
    let wheel_sd = noise.wheel_magnet_placement_mm * 1e-3 / 0.1;
    let mut wheel_fl = WheelSpeedSensor::new(wheel_sd, jitter_ns, seed, STREAM_WHEEL_FL);
    let mut wheel_rr = WheelSpeedSensor::new(wheel_sd, jitter_ns, seed, STREAM_WHEEL_RR);
    let mut accel = Accelerometer::new(
        noise.accel_noise_mps2,
        noise.accel_lsb_mps2,
        seed,
        STREAM_ACCEL,
    );
    let t0 = plant.truth();
    hall.reset(t0.motor_angle_rad);
    quad.reset(t0.motor_angle_rad);
    wheel_fl.encoder.reset(t0.distance_m / r);
    wheel_rr.encoder.reset(t0.rear_wheel_angle_rad);

    let dur = f.duration_s;
    let mut ch_torque = channel(TORQUE_DEMAND, dur);
    let mut ch_hall = channel(HALL, dur);
    let mut ch_quad = channel(QUADRATURE, dur);
    let mut ch_wheel = channel(WHEEL_SPEED, dur);
    let mut ch_accel = channel(ACCELEROMETER, dur);
    let mut ch_driver = channel(DRIVER, dur);
    let mut ch_truth = channel(TRUTH, dur);
    let mut ch_truth_v = channel(TRUTH_VEHICLE, dur);
    // the channels so far, in recording order (TOPICS)
    macro_rules! channels {
        () => {
            [
                &ch_torque,
                &ch_hall,
                &ch_quad,
                &ch_wheel,
                &ch_accel,
                &ch_driver,
                &ch_truth,
                &ch_truth_v,
            ]
        };
    }

    let step = plant.step_ns();
    let end_ns = (dur * 1e9).round() as i64;
    let mode = sc.mode_code() as f64;
    let mut measured = Measured::default();
    let mut next_progress = 0i64;
    let mut hall_count = hall.count();
    let mut t = 0i64;
    let mut kin = plant.kinematics();
    // the front wheel angle at t (distance / r), carried over from the step before
    let mut fl_angle_before = kin.distance_m / r;
    loop {
        if t % BLOCK_NS == 0 && t > 0 {
            block(&channels!());
            if !keep {
                for c in [
                    &mut ch_torque,
                    &mut ch_hall,
                    &mut ch_quad,
                    &mut ch_wheel,
                    &mut ch_accel,
                    &mut ch_driver,
                    &mut ch_truth,
                    &mut ch_truth_v,
                ] {
                    c.times_ns.clear();
                    c.values.clear();
                }
            }
        }
        // --- samples at time t (state at t, sensors up to t)
        let new_speed = t % 5_000_000 == 0;
        if new_speed {
            let s = hall_speed.sample(t);
            measured.motor_speed_rpm = s.speed * RAD_S_TO_RPM;
            ch_hall.push(
                t,
                &[measured.motor_speed_rpm, s.edges as f64, hall_count as f64],
            );
            ch_quad.push(t, &[quad.count() as f64]);
        }
        let truth = if t % 1_000_000 == 0 {
            plant.truth()
        } else {
            Truth::default()
        };
        if t % 10_000_000 == 0 {
            let fl = wheel_fl.speed(t) * r;
            let rr = wheel_rr.speed(t) * r;
            ch_wheel.push(t, &[fl, rr]);
            if t == 0 {
                accel.accumulate_tilted(kin.accel_mps2, kin.tilt_rad);
            }
            ch_accel.push(t, &[accel.sample_tilted(G)]);
        }
        // --- the driver at t
        measured.t_ns = t;
        measured.new_speed_sample = new_speed;
        measured.quadrature_counts = quad.count();
        measured.torque_limit_nm = plant.torque_limit();
        let cmd: Command = driver.command(&measured);
        let demand = round(plant.limit_demand(cmd.torque_nm) / TORQUE_LSB_NM) * TORQUE_LSB_NM;
        if t % 1_000_000 == 0 {
            ch_torque.push(t, &[demand]);
            ch_truth.push(
                t,
                &[
                    truth.motor_speed_rad_s * RAD_S_TO_RPM,
                    truth.motor_angle_rad,
                    truth.motor_torque_nm,
                    truth.vehicle_speed_mps,
                    truth.backlash_rad_at_motor,
                    f64::from(u8::from(truth.in_backlash)),
                    truth.shaft_twist_rad,
                    truth.shaft_torque_nm,
                ],
            );
        }
        if t % 10_000_000 == 0 {
            ch_truth_v.push(
                t,
                &[
                    truth.distance_m,
                    truth.accel_mps2,
                    truth.rear_wheel_speed_rad_s,
                    truth.front_wheel_speed_rad_s,
                    truth.tyre_slip,
                    f64::from(u8::from(truth.slipping)),
                    truth.fz_front_n,
                    truth.fz_rear_n,
                    truth.pitch_rad,
                    truth.mass_kg,
                    truth.gradient_rad,
                ],
            );
        }
        if t % 10_000_000 == 0 {
            let sd = if cmd.speed_demand_rpm.is_finite() {
                cmd.speed_demand_rpm
            } else {
                0.0
            };
            ch_driver.push(t, &[mode, sd, cmd.pedal, f64::from(u8::from(cmd.brakes))]);
        }
        if t >= end_ns {
            break;
        }
        // --- advance the plant over [t, t + step]
        plant.step_braked(demand, cmd.brake_nm);
        let t1 = t + step;
        let after = plant.kinematics();
        if !(after.motor_speed_rad_s.abs() < 5000.0
            && after.vehicle_speed_mps.abs() < 100.0
            && after.tilt_rad.abs() < 1.0)
        {
            return Err(SynthError {
                scenario: sc.name.clone(),
                t_s: t1 as f64 * 1e-9,
                what: format!(
                    "motor {:.1} rad/s, vehicle {:.2} m/s, pitch {:.3} rad",
                    after.motor_speed_rad_s, after.vehicle_speed_mps, after.tilt_rad
                ),
            });
        }
        let mut c = hall_count;
        hall.advance(
            t,
            kin.motor_angle_rad,
            t1,
            after.motor_angle_rad,
            |te, d| {
                c += d;
                hall_speed.edge(te, c);
            },
        );
        hall_count = c;
        // (only its count is recorded)
        quad.advance_count(after.motor_angle_rad);
        let fl_angle = after.distance_m / r;
        wheel_fl.advance(t, fl_angle_before, t1, fl_angle);
        fl_angle_before = fl_angle;
        wheel_rr.advance(t, kin.rear_wheel_angle_rad, t1, after.rear_wheel_angle_rad);
        accel.accumulate_tilted(after.accel_mps2, after.tilt_rad);
        t = t1;
        kin = after;
        if t >= next_progress {
            progress(t as f64 / end_ns as f64);
            next_progress += end_ns / 100 + 1;
        }
    }
    progress(1.0);
    block(&channels!());

    let mut metadata = BTreeMap::new();
    let mut run = BTreeMap::new();
    run.insert(
        "drivebench_version".to_string(),
        env!("CARGO_PKG_VERSION").to_string(),
    );
    run.insert("seed".to_string(), seed.to_string());
    run.insert("scenario".to_string(), sc.name.clone());
    run.insert("kind".to_string(), "synthetic".to_string());
    run.insert("step_ns".to_string(), step.to_string());
    run.insert("substeps".to_string(), plant.substeps().to_string());
    metadata.insert(META_RUN.to_string(), run);
    let mut s = BTreeMap::new();
    s.insert("file".to_string(), sc.name.clone());
    s.insert("toml".to_string(), sc.text.clone());
    metadata.insert(META_SCENARIO.to_string(), s);
    let mut v = BTreeMap::new();
    v.insert("toml".to_string(), sc.vehicle_text.clone());
    metadata.insert(META_VEHICLE.to_string(), v);
    Ok(Recording {
        channels: vec![
            ch_torque, ch_hall, ch_quad, ch_wheel, ch_accel, ch_driver, ch_truth, ch_truth_v,
        ],
        metadata,
    })
}

/// [`synthesise`] and [`to_mcap_bytes`] at once: the MCAP encoding runs on a
/// second thread while the simulation proceeds (fed every
/// [`BLOCK_NS`] of simulated time). The same recording and the same bytes
/// as `to_mcap_bytes(&synthesise(..)?)`, sooner (with one CPU, the two run
/// one after the other). `path` only labels encoding errors.
pub fn synthesise_mcap(
    sc: &Scenario,
    seed: u64,
    driver: Option<Box<dyn Driver>>,
    progress: impl FnMut(f64),
    path: &Path,
) -> Result<(Recording, Result<Vec<u8>, RecordingError>), SynthError> {
    if std::thread::available_parallelism().map_or(1, |n| n.get()) < 2 {
        let rec = synthesise(sc, seed, driver, progress)?;
        let bytes = to_mcap_bytes(&rec, path);
        return Ok((rec, bytes));
    }
    let mut bytes = Vec::new();
    let (rec, encoded) = synthesise_into(
        sc,
        seed,
        driver,
        progress,
        path,
        (true, (Encoding::Json, Compression::Zstd)),
        &mut bytes,
    )?;
    Ok((rec, encoded.map(|()| bytes)))
}

/// [`synthesise_mcap`] in constant memory: the MCAP bytes written to `out`
/// as they are made (the same bytes), the simulated channels dropped after
/// each block. `path` labels the errors.
pub fn synthesise_mcap_to(
    sc: &Scenario,
    seed: u64,
    driver: Option<Box<dyn Driver>>,
    progress: impl FnMut(f64),
    path: &Path,
    out: &mut (dyn std::io::Write + Send),
) -> Result<Result<(), RecordingError>, SynthError> {
    let format = (Encoding::Json, Compression::Zstd);
    synthesise_mcap_as(sc, seed, (driver, format), progress, path, out)
}

/// [`synthesise_mcap_to`] with the messages in `encoding`, the chunks
/// stored with `compression`.
#[allow(clippy::type_complexity)]
pub fn synthesise_mcap_as(
    sc: &Scenario,
    seed: u64,
    (driver, format): (Option<Box<dyn Driver>>, (Encoding, Compression)),
    progress: impl FnMut(f64),
    path: &Path,
    out: &mut (dyn std::io::Write + Send),
) -> Result<Result<(), RecordingError>, SynthError> {
    Ok(synthesise_into(sc, seed, driver, progress, path, (false, format), out)?.1)
}

/// The simulation on this thread, the encoding (in `format`) on a second
/// one writing to `out`; `keep`: as [`synthesise_in_blocks`].
fn synthesise_into(
    sc: &Scenario,
    seed: u64,
    driver: Option<Box<dyn Driver>>,
    progress: impl FnMut(f64),
    path: &Path,
    (keep, format): (bool, (Encoding, Compression)),
    out: &mut (dyn std::io::Write + Send),
) -> Result<(Recording, Result<(), RecordingError>), SynthError> {
    // the channels as the simulation creates them (topics and fields)
    let templates: Vec<Channel> = TOPICS
        .iter()
        .map(|t| Channel::from_spec(schema::spec(t).expect("drivebench channel")))
        .collect();
    let write_error = |e: std::io::Error| RecordingError {
        file: path.to_path_buf(),
        channel: None,
        time_ns: None,
        message: format!("cannot write: {e}"),
    };
    std::thread::scope(|scope| {
        // bounded: the simulation waits for a slow disk rather than
        // filling memory
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<(Vec<i64>, Vec<f64>)>>(4);
        let encoder = scope.spawn(move || {
            let mut e = StreamEncoder::new_as(&templates, path, format)?;
            for b in rx {
                let rows: Vec<Rows> = b
                    .iter()
                    .map(|(times_ns, values)| Rows { times_ns, values })
                    .collect();
                e.rows(&rows)?;
                out.write_all(&e.take_written()).map_err(write_error)?;
            }
            Ok::<_, RecordingError>((e, out))
        });
        let mut sent = [0usize; TOPICS.len()];
        let rec = synthesise_in_blocks(sc, seed, driver, progress, keep, |chs| {
            debug_assert!(chs.iter().zip(&TOPICS).all(|(c, t)| c.topic == *t));
            let b = chs
                .iter()
                .zip(&mut sent)
                .map(|(c, s)| {
                    let w = c.fields.len();
                    let rows = (c.times_ns[*s..].to_vec(), c.values[*s * w..].to_vec());
                    // (emptied after the block unless kept)
                    *s = if keep { c.len() } else { 0 };
                    rows
                })
                .collect();
            // (an encoder that stopped on an error reports it below)
            let _ = tx.send(b);
        });
        drop(tx);
        let encoded = encoder.join().expect("the encoder thread does not panic");
        let rec = rec?;
        let written = encoded.and_then(|(e, out)| {
            out.write_all(&e.finish(&rec.metadata))
                .and_then(|()| out.flush())
                .map_err(write_error)
        });
        Ok((rec, written))
    })
}
