//! A recording's frames assembled while its messages are decoded: what
//! [`crate::replay::drive::from_recording`] makes of a whole recording (the inputs
//! per frame, the truth at each frame's time, the 5 ms measurements), made
//! from the rows as the strict reader hands them over, a batch at a time
//! and each channel's as a column ([`crate::recording::read_batches_of`]:
//! a column is queued in one loop, then the frames it completes are
//! emitted), in blocks, with only the samples not yet passed by the frames
//! held. Memory does not grow with the drive.
//!
//! Frame `k` (start `t = t0 + k ms`) is complete once every channel it
//! samples has a sample after the latest time it needs (`t + 7/8 ms` for
//! the torque slots, the frame time `t + 1 ms` for the truth and the
//! measurements) or has ended; the samples are the same ones the whole
//! recording gives ("newest at or before"), so the blocks are the same
//! frames. An input that does not fit I14Q18 is kept as the error a whole
//! recording gives (the torque's first, else the Hall speed's) and the
//! frames stop; the reader's errors, found later in the file, come first.

use std::path::Path;

use crate::recording::mcap_reader::Release;
use crate::recording::{self, schema, Channel, RowBatch};
use crate::replay::drive::TruthSample;
use crate::replay::drive::{Conversions, DriveError};
use crate::replay::{hall_edge_count, quantise_input, InputError, RawFrameInputs, FRAME_PERIOD_NS};

const NS_PER_SLOT: i64 = 125_000;
/// 0.01 Nm per Nm: the firmware's torque unit (6.35).
const FW_TORQUE_PER_NM: f64 = 100.0;

/// Frames per block passed between the stages.
pub const BLOCK_FRAMES: usize = 2048;

/// A block of a drive's frames, as a source hands them to the stages:
/// the inputs, each frame's truth (when the drive has one) and the 5 ms
/// measurements whose time falls in the block (motor, and vehicle when the
/// drive has wheel speeds).
#[derive(Debug, Clone, Default)]
pub struct FrameBlock {
    pub inputs: Vec<RawFrameInputs>,
    pub truth: Option<Vec<TruthSample>>,
    pub measured: Vec<(f64, Option<f64>)>,
}

/// Hands a source's blocks on, as they come; it returns whether the
/// stages still want more (false once they stopped on an error).
pub type BlockOut<'b> = dyn FnMut(FrameBlock) -> bool + 'b;

/// One channel's samples, asked for "the newest at or before `t`" at
/// non-decreasing times: the newest passed sample and those still ahead
/// (`ahead[head..]`: a queue in a vector, the passed ones taken out of its
/// front every [`COMPACT`] samples; a `VecDeque`'s wrapped index was most
/// of each look-up, fifteen a frame).
#[derive(Debug)]
struct Held<T> {
    current: Option<T>,
    ahead: Vec<(i64, T)>,
    head: usize,
    /// The newest sample's time (`i64::MIN` before the first): what
    /// [`Held::before`] bounds by, without finding the queue's last entry.
    newest: i64,
    ended: bool,
}

/// Passed samples a [`Held`] keeps before moving the rest to its front.
const COMPACT: usize = 256;

impl<T: Copy> Held<T> {
    fn new() -> Self {
        Held {
            current: None,
            ahead: Vec::new(),
            head: 0,
            newest: i64::MIN,
            ended: false,
        }
    }

    /// The samples `(t, v)` (in time order, after those held) queued,
    /// the passed ones first taken out of the front.
    #[inline]
    fn extend(&mut self, samples: impl ExactSizeIterator<Item = (i64, T)>) {
        if self.head >= COMPACT {
            self.ahead.drain(..self.head);
            self.head = 0;
        }
        self.ahead.reserve(samples.len());
        self.ahead.extend(samples);
        if let Some(&(t, _)) = self.ahead.last() {
            self.newest = t;
        }
    }

    /// The times `t` before which no later sample can change the answer
    /// at `t + lead`: `t + lead` before the newest sample's time (a sample
    /// after it is held: the newest is never passed while it is after
    /// every time asked for), none when the channel ended (every time).
    #[inline]
    fn before(&self, lead: i64) -> Option<i128> {
        (!self.ended).then(|| i128::from(self.newest) - i128::from(lead))
    }

    /// A sample still ahead is at or before `t`: [`Held::at`] at `t` would
    /// move on from the current one.
    #[inline]
    fn next_at_or_before(&self, t: i64) -> bool {
        self.ahead.get(self.head).is_some_and(|&(s, _)| s <= t)
    }

    #[inline]
    fn at(&mut self, t: i64) -> Option<T> {
        while let Some(&(s, v)) = self.ahead.get(self.head) {
            if s > t {
                break;
            }
            self.current = Some(v);
            self.head += 1;
        }
        self.current
    }
}

/// [`quantise_input`]: `x` in I14Q18, rounded half to even, or its error.
/// A value well inside the format is rounded by adding and taking away
/// 1.5·2^52 (where the doubles are the integers: the sum is rounded to
/// nearest, ties to even, as `round_ties_even` does, without its libm
/// call); the scaling by 2^18 is exact. The same integer for every input;
/// anything else (out of range, not finite) goes to [`quantise_input`].
#[inline]
fn quantise(channel: &'static str, t: i64, x: f64) -> Result<i32, InputError> {
    const SCALE: f64 = (1u64 << 18) as f64;
    const ROUND: f64 = 6_755_399_441_055_744.0;
    let y = x * SCALE;
    // (false for a NaN)
    if y.abs() <= i32::MAX as f64 {
        return Ok(((y + ROUND) - ROUND) as i32);
    }
    quantise_input(channel, t, x)
}

/// The quantised inputs whose first error a drive keeps.
#[derive(Debug, Clone, Copy)]
enum Input {
    Torque,
    Hall,
    Accel,
}

/// Where the assembler finds a field: the channel's index among the
/// declared ones and the field's index in its row.
type At = Option<(usize, usize)>;

/// What the assembler makes of a channel's rows: the queue they feed and
/// the fields read (by index in the row), found once per channel rather
/// than by comparing each row's channel with every field's.
#[derive(Debug, Clone, Copy)]
enum Role {
    Unread,
    Torque(usize),
    /// speed, edges in the window, edge count
    Hall(usize, Option<usize>, Option<usize>),
    /// motor speed, vehicle speed
    Motor(usize, Option<usize>),
    /// mass, gradient
    Mass(usize, Option<usize>),
    Wheel(usize),
    Brakes(usize),
    Accel(usize),
}

/// Each of `channels` channels' [`Role`] for the fields found: a field
/// paired with another of its channel (`second`) is read only with it.
#[allow(clippy::too_many_arguments)]
fn roles(
    channels: usize,
    torque: At,
    hall: (At, At, At),
    motor: (At, At),
    mass: (At, At),
    wheel: At,
    brakes: At,
    accel: At,
) -> Vec<Role> {
    let mut roles = vec![Role::Unread; channels];
    let second = |(c, _): (usize, usize), at: At| at.filter(|&(d, _)| d == c).map(|(_, j)| j);
    let mut set = |at: At, role: &dyn Fn(usize, usize) -> Role| {
        if let Some((c, j)) = at {
            roles[c] = role(c, j);
        }
    };
    set(torque, &|_, j| Role::Torque(j));
    set(hall.0, &|c, j| {
        Role::Hall(j, second((c, j), hall.1), second((c, j), hall.2))
    });
    set(motor.0, &|c, j| Role::Motor(j, second((c, j), motor.1)));
    set(mass.0, &|c, j| Role::Mass(j, second((c, j), mass.1)));
    set(wheel, &|_, j| Role::Wheel(j));
    set(brakes, &|_, j| Role::Brakes(j));
    set(accel, &|_, j| Role::Accel(j));
    roles
}

/// The frames of a recording, assembled row by row.
struct Assembler<'o, 'b> {
    conv: Conversions,
    motor_at: At,
    mass_at: At,
    wheel_at: At,
    brakes_at: At,
    accel_at: At,
    /// Per channel, what its rows feed ([`roles`]).
    roles: Vec<Role>,
    torque: Held<i32>,
    /// raw speed, fresh, speed in rpm, edge count
    hall: Held<(i32, bool, f64, Option<i32>)>,
    /// motor speed (rpm) and vehicle speed (m/s), of one message
    motor: Held<(f64, f64)>,
    /// mass and gradient, of one message
    mass: Held<(f64, f64)>,
    wheel: Held<f64>,
    /// The brake switch, sampled at each frame's start like the Hall speed.
    brakes: Held<bool>,
    /// The accelerometer, I14Q18 m/s², sampled at each frame's start.
    accel: Held<i32>,
    has_truth: bool,
    has_wheel: bool,
    t0: Option<i64>,
    last_torque: i64,
    /// The next frame.
    k: usize,
    torque_error: Option<InputError>,
    hall_error: Option<InputError>,
    accel_error: Option<InputError>,
    /// The stages stopped: decode on for the reader's errors only.
    done: bool,
    /// No more frames: the stages stopped, or an input's error is kept
    /// (one flag for the frame loop to test, not four).
    halted: bool,
    /// The 5 ms measurements are wanted ([`Wants::measured`]).
    measured: bool,
    block: FrameBlock,
    out: &'o mut BlockOut<'b>,
}

/// What a consumer reads of the frames besides the inputs: each frame's
/// truth (a summary's accuracy) and the 5 ms measurements (the twin's
/// and the summary's). `check` compares the firmware's states with its
/// goldens and reads neither: the truth and wheel-speed channels are then
/// checked but not assembled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wants {
    pub truth: bool,
    pub measured: bool,
}

impl Wants {
    /// Everything a replay summarises.
    pub const ALL: Wants = Wants {
        truth: true,
        measured: true,
    };
    /// The firmware's inputs only.
    pub const INPUTS: Wants = Wants {
        truth: false,
        measured: false,
    };

    /// The field `topic`/`field` of [`USED`] is read.
    fn reads(self, topic: &str, field: &str) -> bool {
        USED.contains(&(topic, field))
            && match topic {
                schema::TRUTH | schema::TRUTH_VEHICLE => self.truth,
                schema::WHEEL_SPEED => self.measured,
                _ => true,
            }
    }
}

/// The fields the assembler reads: the reader converts only these.
const USED: &[(&str, &str)] = &[
    (schema::TORQUE_DEMAND, "torque_nm"),
    (schema::HALL, "speed_rpm"),
    (schema::HALL, "edges"),
    (schema::HALL, "position_edges"),
    (schema::TRUTH, "motor_speed_rpm"),
    (schema::TRUTH, "vehicle_speed_mps"),
    (schema::TRUTH_VEHICLE, "mass_kg"),
    (schema::TRUTH_VEHICLE, "gradient_rad"),
    (schema::WHEEL_SPEED, "front_left_mps"),
    (schema::DRIVER, "brakes"),
    (schema::ACCELEROMETER, "accel_x_mps2"),
];

/// Where `topic`/`field` is among `channels`, when `wants` reads it.
fn find(channels: &[Channel], wants: Wants, topic: &str, field: &str) -> At {
    debug_assert!(USED.contains(&(topic, field)), "{topic} {field} in USED");
    if !wants.reads(topic, field) {
        return None;
    }
    let c = channels.iter().position(|c| c.topic == topic)?;
    Some((c, channels[c].field_index(field)?))
}

impl Assembler<'_, '_> {
    /// A batch's rows queued, a channel's column at a time, then every
    /// frame they complete emitted.
    fn batch(&mut self, batch: &RowBatch) {
        for c in 0..self.roles.len().min(batch.channels()) {
            let rows = batch.channel(c);
            if rows.is_empty() {
                continue;
            }
            match self.roles[c] {
                Role::Unread => {}
                Role::Torque(j) => {
                    let mut first = None;
                    let samples = rows.times.iter().enumerate().map(|(i, &t)| {
                        let raw = quantise(
                            schema::TORQUE_DEMAND,
                            t,
                            rows.value(i, j) * FW_TORQUE_PER_NM,
                        );
                        let raw = raw.unwrap_or_else(|e| {
                            first.get_or_insert(e);
                            0
                        });
                        (t, raw)
                    });
                    self.torque.extend(samples);
                    self.keep_first(first, Input::Torque);
                    self.t0.get_or_insert(rows.times[0]);
                    self.last_torque = rows.times[rows.len() - 1];
                }
                Role::Hall(j, edges, position) => {
                    let mut first = None;
                    let samples = rows.times.iter().enumerate().map(|(i, &t)| {
                        let rpm = rows.value(i, j);
                        let raw = quantise(schema::HALL, t, rpm).unwrap_or_else(|e| {
                            first.get_or_insert(e);
                            0
                        });
                        let fresh = edges.is_some_and(|e| rows.value(i, e) > 0.0);
                        let count = position.map(|p| {
                            hall_edge_count(t, rows.value(i, p)).unwrap_or_else(|e| {
                                first.get_or_insert(e);
                                0
                            })
                        });
                        (t, (raw, fresh, rpm, count))
                    });
                    self.hall.extend(samples);
                    self.keep_first(first, Input::Hall);
                }
                // the two truths of a channel are held as one sample (the
                // same times: fewer queues to look through per frame)
                Role::Motor(j, vehicle) => {
                    let samples = rows.times.iter().enumerate().map(|(i, &t)| {
                        (
                            t,
                            (rows.value(i, j), vehicle.map_or(0.0, |k| rows.value(i, k))),
                        )
                    });
                    self.motor.extend(samples);
                }
                Role::Mass(j, gradient) => {
                    let samples = rows.times.iter().enumerate().map(|(i, &t)| {
                        (
                            t,
                            (rows.value(i, j), gradient.map_or(0.0, |k| rows.value(i, k))),
                        )
                    });
                    self.mass.extend(samples);
                }
                Role::Wheel(j) => {
                    let samples = rows
                        .times
                        .iter()
                        .enumerate()
                        .map(|(i, &t)| (t, rows.value(i, j)));
                    self.wheel.extend(samples);
                }
                Role::Brakes(j) => {
                    let samples = rows
                        .times
                        .iter()
                        .enumerate()
                        .map(|(i, &t)| (t, rows.value(i, j) != 0.0));
                    self.brakes.extend(samples);
                }
                Role::Accel(j) => {
                    let mut first = None;
                    let samples = rows.times.iter().enumerate().map(|(i, &t)| {
                        let raw = quantise(schema::ACCELEROMETER, t, rows.value(i, j));
                        let raw = raw.unwrap_or_else(|e| {
                            first.get_or_insert(e);
                            0
                        });
                        (t, raw)
                    });
                    self.accel.extend(samples);
                    self.keep_first(first, Input::Accel);
                }
            }
        }
        self.frames();
    }

    /// A column's first error kept, when its input has none yet: the
    /// frames then stop.
    fn keep_first(&mut self, error: Option<InputError>, input: Input) {
        let Some(e) = error else { return };
        let slot = match input {
            Input::Torque => &mut self.torque_error,
            Input::Hall => &mut self.hall_error,
            Input::Accel => &mut self.accel_error,
        };
        slot.get_or_insert(e);
        self.halted = true;
    }

    /// Emits every frame that is complete.
    fn frames(&mut self) {
        let Some(t0) = self.t0 else { return };
        let end = self.complete_before(t0);
        while !self.halted && self.k < end {
            let t = t0 + self.k as i64 * FRAME_PERIOD_NS;
            self.frame(t, t + FRAME_PERIOD_NS);
        }
    }

    /// The frames before this index have every sample they need (frame
    /// `k` starting at `t = t0 + k ms`): a torque sample after its last
    /// slot, `t + 7/8 ms`, samples after the frame time `t + 1 ms` of the
    /// Hall speed, the truths and the wheel speed, after its start of the
    /// brakes and the accelerometer (or the channel ended), and a torque
    /// sample at or after its start (a frame past the torque's last is
    /// not one). Each bounds the frames' start times, so the complete
    /// frames are found once per batch, not checked one by one.
    fn complete_before(&self, t0: i64) -> usize {
        let p = FRAME_PERIOD_NS;
        let bounds = [
            self.torque.before(7 * NS_PER_SLOT),
            self.hall.before(p),
            self.motor.before(p),
            self.mass.before(p),
            self.wheel.before(p),
            self.brakes.before(0),
            self.accel.before(0),
            Some(i128::from(self.last_torque) + 1),
        ];
        let limit = bounds
            .into_iter()
            .flatten()
            .min()
            .expect("the torque bounds");
        // the frames with t0 + k p < limit
        let k = (limit - i128::from(t0) + i128::from(p) - 1).div_euclid(i128::from(p));
        usize::try_from(k.max(0)).unwrap_or(usize::MAX)
    }

    fn frame(&mut self, t: i64, frame_time: i64) {
        // the torque is sampled once a millisecond: when no sample falls
        // after the first slot's and within the frame, the eight slots are
        // the first's (the same newest-at-or-before answer, without seven
        // more look-ups)
        let first = self.torque.at(t).unwrap_or(0);
        let mut torque = [first; 8];
        if self.torque.next_at_or_before(t + 7 * NS_PER_SLOT) {
            for (s, slot) in torque.iter_mut().enumerate().skip(1) {
                *slot = self.torque.at(t + s as i64 * NS_PER_SLOT).unwrap_or(0);
            }
        }
        let (hall_rpm, hall_fresh, hall_edges) = self
            .hall
            .at(t)
            .map_or((0, false, None), |(r, f, _, e)| (r, f, e));
        let brakes = self.brakes.at(t).unwrap_or(false);
        let accel = self.accel.at(t);
        self.block.inputs.push(RawFrameInputs {
            torque,
            hall_rpm,
            hall_fresh,
            hall_edges,
            brakes,
            accel,
        });
        let conv = self.conv.motor_rpm_per_vehicle_mps;
        if self.has_truth {
            let (motor_rpm, vehicle_mps) = self.motor.at(frame_time).unwrap_or((0.0, 0.0));
            let (mass_kg, gradient_rad) = self.mass.at(frame_time).unwrap_or((0.0, 0.0));
            let sample = TruthSample {
                motor_rpm,
                vehicle_rpm: vehicle_mps * conv,
                mass_kg,
                gradient_rad,
            };
            self.block.truth.get_or_insert_with(Vec::new).push(sample);
        }
        if self.measured && self.k.is_multiple_of(5) {
            let motor = self.hall.at(frame_time).map_or(0.0, |(_, _, rpm, _)| rpm);
            let vehicle = self
                .has_wheel
                .then(|| self.wheel.at(frame_time).unwrap_or(0.0) * conv);
            self.block.measured.push((motor, vehicle));
        }
        self.k += 1;
        if self.block.inputs.len() == BLOCK_FRAMES {
            self.flush();
        }
    }

    fn flush(&mut self) {
        if !self.block.inputs.is_empty() && !self.done {
            let next = FrameBlock {
                inputs: Vec::with_capacity(BLOCK_FRAMES),
                truth: self.has_truth.then(|| Vec::with_capacity(BLOCK_FRAMES)),
                measured: Vec::with_capacity(BLOCK_FRAMES / 5 + 1),
            };
            let block = std::mem::replace(&mut self.block, next);
            self.done = !(self.out)(block);
            self.halted |= self.done;
        }
    }

    fn finish(&mut self) {
        self.motor.ended = true;
        self.mass.ended = true;
        self.wheel.ended = true;
        self.torque.ended = true;
        self.hall.ended = true;
        self.brakes.ended = true;
        self.accel.ended = true;
        self.frames();
        self.flush();
    }
}

/// What the stages need to know of a recording before its frames: whether
/// it has truth and wheel speeds.
#[derive(Debug, Clone, Copy, Default)]
pub struct Shape {
    pub truth: bool,
    pub wheel: bool,
}

impl Shape {
    /// The shape of the recording `bytes` declares (its summary only); the
    /// default when it cannot be read (reading it then gives the error).
    pub fn of(bytes: &[u8]) -> Shape {
        let topics = recording::declared_topics(bytes).unwrap_or_default();
        let has = |topic: &str| topics.iter().any(|t| t == topic);
        Shape {
            truth: has(schema::TRUTH),
            wheel: has(schema::WHEEL_SPEED),
        }
    }
}

/// Reads `bytes` (the recording `file`; `release` is told of the bytes
/// passed) with the strict reader and hands
/// its frames to `out` in blocks as they are assembled. The errors are those of
/// reading the whole recording and then preparing its replay
/// ([`crate::replay::drive::load`]).
pub fn stream_frames(
    bytes: &[u8],
    release: &Release<'_>,
    file: &Path,
    conv: Conversions,
    out: &mut BlockOut,
) -> Result<(), DriveError> {
    stream_frames_metadata(bytes, release, file, conv, out).map(|_| ())
}

/// [`stream_frames`], giving the recording's metadata records too.
pub fn stream_frames_metadata(
    bytes: &[u8],
    release: &Release<'_>,
    file: &Path,
    conv: Conversions,
    out: &mut BlockOut,
) -> Result<Metadata, DriveError> {
    stream_frames_wanting(bytes, release, file, conv, Wants::ALL, out)
}

/// [`stream_frames_metadata`] with only what `wants` asks for besides the
/// inputs in the blocks (without it, `truth` is `None` and `measured`
/// empty). The inputs, and the errors, are [`stream_frames`]'s.
pub fn stream_frames_wanting(
    bytes: &[u8],
    release: &Release<'_>,
    file: &Path,
    conv: Conversions,
    wants: Wants,
    out: &mut BlockOut,
) -> Result<Metadata, DriveError> {
    let name = file.display().to_string();
    let mut assembler: Option<Assembler> = None;
    let out_ref = &mut *out;
    let used = |topic: &str, field: &str| wants.reads(topic, field);
    let metadata = recording::read_batches_of(bytes, release, file, &used, |channels| {
        let has = |topic: &str| channels.iter().any(|c| c.topic == topic);
        let has_truth = wants.truth && has(schema::TRUTH);
        let has_wheel = wants.measured && has(schema::WHEEL_SPEED);
        let at = |topic: &str, field: &str| find(channels, wants, topic, field);
        let torque_at = at(schema::TORQUE_DEMAND, "torque_nm");
        let hall_at = at(schema::HALL, "speed_rpm");
        let edges_at = at(schema::HALL, "edges");
        let count_at = at(schema::HALL, "position_edges");
        let motor_at = at(schema::TRUTH, "motor_speed_rpm");
        let vehicle_at = at(schema::TRUTH, "vehicle_speed_mps");
        let mass_at = at(schema::TRUTH_VEHICLE, "mass_kg");
        let gradient_at = at(schema::TRUTH_VEHICLE, "gradient_rad");
        let wheel_at = at(schema::WHEEL_SPEED, "front_left_mps");
        let brakes_at = at(schema::DRIVER, "brakes");
        let accel_at = at(schema::ACCELEROMETER, "accel_x_mps2");
        let mut a = Assembler {
            conv,
            motor_at,
            mass_at,
            wheel_at,
            brakes_at,
            accel_at,
            roles: roles(
                channels.len(),
                torque_at,
                (hall_at, edges_at, count_at),
                (motor_at, vehicle_at),
                (mass_at, gradient_at),
                wheel_at,
                brakes_at,
                accel_at,
            ),
            torque: Held::new(),
            hall: Held::new(),
            motor: Held::new(),
            mass: Held::new(),
            wheel: Held::new(),
            brakes: Held::new(),
            accel: Held::new(),
            has_truth,
            has_wheel,
            t0: None,
            last_torque: i64::MIN,
            k: 0,
            torque_error: None,
            hall_error: None,
            accel_error: None,
            done: false,
            halted: false,
            measured: wants.measured,
            block: FrameBlock::default(),
            out: out_ref,
        };
        // an absent channel has ended before it began
        a.motor.ended = a.motor_at.is_none();
        a.mass.ended = a.mass_at.is_none();
        a.wheel.ended = a.wheel_at.is_none();
        a.brakes.ended = a.brakes_at.is_none();
        a.accel.ended = a.accel_at.is_none();
        let a = assembler.insert(a);
        move |batch: &RowBatch| a.batch(batch)
    })?;
    let Some(mut a) = assembler else {
        return Ok(metadata);
    };
    let input = |source: InputError| DriveError::Input {
        file: name.clone(),
        source,
    };
    if let Some(e) = a
        .torque_error
        .take()
        .or(a.hall_error.take())
        .or(a.accel_error.take())
    {
        return Err(input(e));
    }
    if a.t0.is_none() {
        return Err(input(InputError::Empty {
            channel: schema::TORQUE_DEMAND,
        }));
    }
    a.finish();
    Ok(metadata)
}

/// A recording's metadata records: name → key → value.
pub type Metadata = std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::{read_mcap, to_mcap_bytes};
    use crate::replay::drive;

    const CONV: Conversions = Conversions {
        motor_rpm_per_vehicle_mps: 57.3,
    };

    /// Everything `stream_frames` hands out, joined.
    fn streamed(bytes: &[u8], file: &Path) -> Result<FrameBlock, DriveError> {
        streamed_wanting(bytes, file, Wants::ALL)
    }

    /// Everything `stream_frames_wanting` hands out, joined.
    fn streamed_wanting(bytes: &[u8], file: &Path, wants: Wants) -> Result<FrameBlock, DriveError> {
        let mut all = FrameBlock::default();
        stream_frames_wanting(
            bytes,
            &|_, _| {},
            file,
            CONV,
            wants,
            &mut |b: FrameBlock| {
                all.inputs.extend(b.inputs);
                if let Some(t) = b.truth {
                    all.truth.get_or_insert_with(Vec::new).extend(t);
                }
                all.measured.extend(b.measured);
                true
            },
        )?;
        Ok(all)
    }

    /// The frames, truth and measurements of a whole recording's drive,
    /// from corpus recordings with and without truth.
    #[test]
    fn streamed_frames_are_the_drives() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for name in [
            "gradient_5deg_10m",
            "coastdown",
            "csv_speed_wave",
            "locked_50pct",
        ] {
            let file = root.join(format!("recordings/{name}.mcap"));
            let bytes = std::fs::read(&file).unwrap();
            let d = drive::load(&file, CONV).unwrap();
            let s = streamed(&bytes, &file).unwrap();
            assert!(s.inputs == d.inputs.frames, "{name}");
            let truth = d.truth.map(|t| {
                (0..d.inputs.frames.len())
                    .map(|k| t.sample(k).unwrap())
                    .collect()
            });
            assert_eq!(s.truth, truth, "{name}");
            let m = &d.measured;
            let measured: Vec<(f64, Option<f64>)> = (0..m.motor_rpm.len())
                .map(|i| (m.motor_rpm[i], m.vehicle_rpm.as_ref().map(|v| v[i])))
                .collect();
            assert_eq!(s.measured, measured, "{name}");
            // the inputs alone, as `check` wants them: the same frames
            let i = streamed_wanting(&bytes, &file, Wants::INPUTS).unwrap();
            assert!(i.inputs == s.inputs, "{name}");
            assert_eq!(i.truth, None, "{name}");
            assert!(i.measured.is_empty(), "{name}");
        }
    }

    /// The rounding by 1.5·2^52 gives `quantise_input`'s integer for every
    /// value, ties and the format's edges included, and its error beyond.
    #[test]
    fn quantise_is_quantise_input() {
        let q18 = 262_144.0;
        let mut xs = vec![0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300];
        for k in [
            0i64,
            1,
            2,
            3,
            1 << 20,
            (1 << 31) - 2,
            (1 << 31) - 1,
            1 << 31,
        ] {
            for off in [-0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.5] {
                let y = k as f64 + off;
                xs.extend([y / q18, -y / q18, f64::from_bits((y / q18).to_bits() + 1)]);
            }
        }
        let mut z = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..100_000 {
            z = z.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            let scale = [1e-6, 1e-2, 1.0, 100.0, 8191.0, 8192.5][(z >> 60) as usize % 6];
            xs.push(((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * scale);
        }
        for x in xs {
            let fast = quantise(schema::HALL, 5, x).map_err(|e| e.to_string());
            let slow = quantise_input(schema::HALL, 5, x).map_err(|e| e.to_string());
            assert_eq!(fast, slow, "{x:e}");
        }
    }

    /// An input out of I14Q18 gives the error the whole recording gives:
    /// the torque's first even when the Hall speed's comes earlier.
    #[test]
    fn an_input_out_of_range_is_the_same_error() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let file = root.join("recordings/coastdown.mcap");
        let mut rec = read_mcap(&file).unwrap();
        for (topic, at) in [(schema::HALL, 3), (schema::TORQUE_DEMAND, 700)] {
            let c = rec.channels.iter_mut().find(|c| c.topic == topic).unwrap();
            let n = c.fields.len();
            c.values[at * n] = 1.0e9;
        }
        let bad = Path::new("bad.mcap");
        let bytes = to_mcap_bytes(&rec, bad).unwrap();
        let whole = crate::recording::from_mcap_bytes(&bytes, bad).unwrap();
        let expected = drive::from_recording(whole, bad, String::new(), CONV).unwrap_err();
        let got = streamed(&bytes, bad).unwrap_err();
        assert_eq!(got.to_string(), expected.to_string());
        let inputs = streamed_wanting(&bytes, bad, Wants::INPUTS).unwrap_err();
        assert_eq!(inputs.to_string(), expected.to_string());
        assert!(got.to_string().contains("torque"), "{got}");
    }
}
