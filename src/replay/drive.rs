//! A recording, read and validated, turned into what a replay needs: the
//! firmware's inputs per frame, and, when the recording has them, the ground
//! truth and the measurements for the thesis' metrics.

use std::path::Path;

use crate::recording::{self, schema, Recording, RecordingError};
use crate::replay::{quantise_input, DriveInputs, InputError};

/// Ground truth a synthesised recording carries, per 1 ms frame (sampled at
/// the time the frame's estimate is for).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Truth {
    pub motor_rpm: Vec<f64>,
    /// Vehicle speed referred to the motor, rpm.
    pub vehicle_rpm: Vec<f64>,
    pub mass_kg: Vec<f64>,
    /// Road gradient under the vehicle, rad (0 on the flat).
    pub gradient_rad: Vec<f64>,
}

/// The truth of one frame (a [`Truth`] row).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TruthSample {
    pub motor_rpm: f64,
    pub vehicle_rpm: f64,
    pub mass_kg: f64,
    pub gradient_rad: f64,
}

impl Truth {
    /// Frame `k`'s truth.
    pub fn sample(&self, k: usize) -> Option<TruthSample> {
        Some(TruthSample {
            motor_rpm: *self.motor_rpm.get(k)?,
            vehicle_rpm: *self.vehicle_rpm.get(k)?,
            mass_kg: self.mass_kg.get(k).copied().unwrap_or(0.0),
            gradient_rad: self.gradient_rad.get(k).copied().unwrap_or(0.0),
        })
    }
}

/// The measurements, per 5 ms sample, for the noise-variance ratios.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Measured {
    /// Hall speed, rpm, one per 5 ms.
    pub motor_rpm: Vec<f64>,
    /// Vehicle speed from the undriven wheel, referred to the motor, rpm,
    /// one per 5 ms (absent in field logs without wheel sensors).
    pub vehicle_rpm: Option<Vec<f64>>,
}

/// A recording that cannot be replayed: the message names the file, and the
/// channel and time where it applies.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("{file}: {message}")]
    Channel { file: String, message: String },
    #[error("{file}: {source}")]
    Input {
        file: String,
        #[source]
        source: InputError,
    },
}

/// Conversions the metrics need, from the calibration's `units`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversions {
    /// Motor rpm per vehicle m/s, (30/π)(n/r) (6.33).
    pub motor_rpm_per_vehicle_mps: f64,
}

/// What a replay reads from a recording.
#[derive(Debug, Clone)]
pub struct Drive {
    /// The recording's metadata; its channels are emptied once they are
    /// in `inputs`, `truth` and `measured` (a replay holds no channel data
    /// twice).
    pub recording: Recording,
    /// The content hash of the file's bytes (`recording::content_hash`).
    pub recording_hash: String,
    pub inputs: DriveInputs,
    pub truth: Option<Truth>,
    pub measured: Measured,
}

/// The newest sample at or before `t` of a sorted series.
fn at(times: &[i64], values: &[f64], t: i64) -> Option<f64> {
    let i = times.partition_point(|&x| x <= t);
    (i > 0).then(|| values[i - 1])
}

/// Reads a recording and prepares its replay.
pub fn load(file: &Path, conv: Conversions) -> Result<Drive, DriveError> {
    let bytes = std::fs::read(file).map_err(|source| DriveError::Read {
        file: file.display().to_string(),
        source,
    })?;
    // the content hash is byte-serial FNV, as slow as the decoding: on a
    // second core beside it
    let (rec, hash) = std::thread::scope(|s| {
        let hash = s.spawn(|| crate::recording::content_hash(&bytes));
        let rec = recording::from_mcap_bytes(&bytes, file);
        (rec, hash.join().expect("hashing does not panic"))
    });
    from_recording(rec?, file, hash, conv)
}

/// Prepares the replay of a recording already read, whose file bytes hash
/// to `recording_hash`.
pub fn from_recording(
    rec: Recording,
    file: &Path,
    recording_hash: String,
    conv: Conversions,
) -> Result<Drive, DriveError> {
    let name = file.display().to_string();
    let channel = |message: String| DriveError::Channel {
        file: name.clone(),
        message,
    };
    let torque = rec.torque_demand().map_err(channel)?;
    let hall = rec.hall_speed().map_err(channel)?;
    let edges = rec.series(schema::HALL, "edges").map_err(channel)?;
    let fresh: Vec<bool> = edges.values.iter().map(|&e| e > 0.0).collect();
    let mut inputs = DriveInputs::with_freshness(
        &torque.times_ns,
        &torque.values,
        &hall.times_ns,
        &hall.values,
        &fresh,
    )
    .map_err(|source| DriveError::Input {
        file: name.clone(),
        source,
    })?;
    // a series' samples as the firmware's integers, the first refused
    // sample's error naming the file
    let raw = |s: &recording::Series, f: &dyn Fn(i64, f64) -> Result<i32, InputError>| {
        s.times_ns
            .iter()
            .zip(&s.values)
            .map(|(&t, &x)| f(t, x))
            .collect::<Result<Vec<i32>, _>>()
            .map_err(|source| DriveError::Input {
                file: name.clone(),
                source,
            })
    };
    if let Ok(position) = rec.series(schema::HALL, "position_edges") {
        let counts = raw(&position, &crate::replay::hall_edge_count)?;
        inputs.set_hall_edges(&position.times_ns, &counts);
    }
    if let Ok(brakes) = rec.series(schema::DRIVER, "brakes") {
        let on: Vec<bool> = brakes.values.iter().map(|&b| b != 0.0).collect();
        inputs.set_brakes(&brakes.times_ns, &on);
    }
    if let Ok(accel) = rec.series(schema::ACCELEROMETER, "accel_x_mps2") {
        let quantised = raw(&accel, &|t, a| quantise_input(schema::ACCELEROMETER, t, a))?;
        inputs.set_accelerometer(&accel.times_ns, &quantised);
    }
    let frames = inputs.frames.len();
    // frame k's snapshot is the estimate for t0 + (k + 1) ms
    let frame_time = |k: usize| crate::replay::frame_time_ns(inputs.t0_ns, k);
    let truth = rec.channel(schema::TRUTH).map(|_| {
        let col = |field: &str| rec.series(schema::TRUTH, field).ok();
        let sample = |s: &Option<recording::Series>, k: usize, scale: f64| {
            s.as_ref()
                .and_then(|s| at(&s.times_ns, &s.values, frame_time(k)))
                .unwrap_or(0.0)
                * scale
        };
        let motor = col("motor_speed_rpm");
        let vehicle = col("vehicle_speed_mps");
        let mass = rec.series(schema::TRUTH_VEHICLE, "mass_kg").ok();
        let gradient = rec.series(schema::TRUTH_VEHICLE, "gradient_rad").ok();
        Truth {
            motor_rpm: (0..frames).map(|k| sample(&motor, k, 1.0)).collect(),
            vehicle_rpm: (0..frames)
                .map(|k| sample(&vehicle, k, conv.motor_rpm_per_vehicle_mps))
                .collect(),
            mass_kg: (0..frames).map(|k| sample(&mass, k, 1.0)).collect(),
            gradient_rad: (0..frames).map(|k| sample(&gradient, k, 1.0)).collect(),
        }
    });
    let hall_times: Vec<i64> = (0..frames).step_by(5).map(frame_time).collect();
    let measured = Measured {
        motor_rpm: hall_times
            .iter()
            .map(|&t| at(&hall.times_ns, &hall.values, t).unwrap_or(0.0))
            .collect(),
        vehicle_rpm: rec
            .series(schema::WHEEL_SPEED, "front_left_mps")
            .ok()
            .map(|w| {
                hall_times
                    .iter()
                    .map(|&t| {
                        at(&w.times_ns, &w.values, t).unwrap_or(0.0)
                            * conv.motor_rpm_per_vehicle_mps
                    })
                    .collect()
            }),
    };
    Ok(Drive {
        recording: Recording {
            channels: Vec::new(),
            metadata: rec.metadata,
        },
        recording_hash,
        inputs,
        truth,
        measured,
    })
}
