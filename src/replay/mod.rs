//! Replay: a recording's inputs, tick by tick, through a pipeline — on the
//! emulated CPU (bit-exact, cycles, events) and on the f64 twin — into state
//! frames.
//!
//! The inputs cross into the firmware world here, quantised as the DSP's
//! peripherals deliver them: the torque demand in 0.01 Nm and the Hall speed
//! in rpm, both I14Q18. Frame `k` covers `t0 + k ms`; its eight 125 µs slots
//! hold the torque demand in force at their start (zero-order hold of the
//! 1 ms channel), and its 5 ms task, when it runs, sees the newest Hall sample
//! at or before the frame's start.
//!
//! # Frame time
//!
//! Frame `k`'s state is the estimate at the *end* of its 1 ms step: the
//! prediction for `t0 + (k + 1) ms`. That is the frame's time everywhere
//! ([`frame_time_s`]): the truth the summary compares it with, `time_s` of
//! the Parquet export, the time of a golden drift and of a mass selection.

pub mod drive;
pub mod drive_stream;

use crate::calibration::loader::{self, FromCalibration, LoadError};
use crate::cpu::{Budget, CostTable, Cpu, Plain, Scheduler};
use crate::design::calibration::Calibration;
use crate::firmware::frame::Field;
use crate::firmware::pipeline::{FrameInputs, PipelineKind, ROW_ROOM};
use crate::q::{Iq, QFormat};
use crate::twin::Float;

/// The estimator period: one frame, 1 ms.
pub const FRAME_PERIOD_NS: i64 = 1_000_000;

/// The time frame `k`'s state is for, s from the recording's start: the
/// end of its step, (k + 1) ms (see the module documentation).
pub fn frame_time_s(k: usize, period_s: f64) -> f64 {
    (k as f64 + 1.0) * period_s
}

/// The same in ns from `t0_ns`, for sampling a recording's channels.
pub fn frame_time_ns(t0_ns: i64, k: usize) -> i64 {
    t0_ns + (k as i64 + 1) * FRAME_PERIOD_NS
}

/// 0.01 Nm per Nm: the firmware's torque unit (6.35).
const FW_TORQUE_PER_NM: f64 = 100.0;
const NS_PER_FRAME: i64 = 1_000_000;
const NS_PER_SLOT: i64 = 125_000;

/// Inputs that cannot be replayed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    #[error("channel {channel}: no samples")]
    Empty { channel: &'static str },
    #[error("channel {channel}: at t = {time_s:.6} s: {message}")]
    Sample {
        channel: &'static str,
        time_s: f64,
        message: String,
    },
}

/// One frame of inputs, quantised: raw I14Q18.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RawFrameInputs {
    pub torque: [i32; 8],
    pub hall_rpm: i32,
    /// A Hall edge arrived in the sample's window.
    pub hall_fresh: bool,
    /// The Hall edge count of the sample, signed, since the recording's
    /// start (`/sensors/hall` `position_edges`): the motor position to
    /// 15° (§5.1.3); `None` when the recording does not carry it.
    pub hall_edges: Option<i32>,
    /// The brake switch (`/driver` `brakes`; off when the recording has no
    /// `/driver` channel).
    pub brakes: bool,
    /// The newest accelerometer sample at the frame's start, m/s² in
    /// I14Q18 (`/sensors/accelerometer` `accel_x_mps2`); `None` before the
    /// first and when the recording has no accelerometer.
    pub accel: Option<i32>,
}

/// A recording's inputs, frame by frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DriveInputs {
    /// Time of frame 0, ns.
    pub t0_ns: i64,
    pub frames: Vec<RawFrameInputs>,
}

/// An input sample of `channel` at `t_ns` as the firmware gets it: I14Q18.
pub fn quantise_input(channel: &'static str, t_ns: i64, x: f64) -> Result<i32, InputError> {
    QFormat::new(18)
        .expect("Q18 is a format")
        .quantize(x)
        .map_err(|e| InputError::Sample {
            channel,
            time_s: t_ns as f64 * 1e-9,
            message: e.to_string(),
        })
}

/// A Hall edge count (`/sensors/hall` `position_edges`) at `t_ns` as the
/// firmware's capture counter holds it: 32 bits, wrapping (the filter takes
/// the difference of two, [`crate::firmware::kf::SwitchedKf::measure`]).
pub fn hall_edge_count(t_ns: i64, x: f64) -> Result<i32, InputError> {
    if x.is_finite() && x.fract() == 0.0 && x.abs() < (1u64 << 53) as f64 {
        return Ok(x as i64 as i32);
    }
    Err(InputError::Sample {
        channel: crate::recording::schema::HALL,
        time_s: t_ns as f64 * 1e-9,
        message: format!("position_edges {x} is not an edge count"),
    })
}

/// The newest sample at or before `t`, advancing `i` through sorted times.
fn hold(times: &[i64], i: &mut usize, t: i64) -> Option<usize> {
    while *i + 1 < times.len() && times[*i + 1] <= t {
        *i += 1;
    }
    (times.first().is_some_and(|&t0| t0 <= t)).then_some(*i)
}

impl DriveInputs {
    /// Builds the frames from the torque demand (Nm, any rate) and the Hall
    /// speed (rpm, 5 ms), every Hall sample fresh. Times are ns and must be sorted (the recording
    /// reader checks that). Frames run from the first torque sample to the
    /// last.
    pub fn new(
        torque_times: &[i64],
        torque_nm: &[f64],
        hall_times: &[i64],
        hall_rpm: &[f64],
    ) -> Result<DriveInputs, InputError> {
        let fresh = vec![true; hall_times.len()];
        DriveInputs::with_freshness(torque_times, torque_nm, hall_times, hall_rpm, &fresh)
    }

    /// Like [`DriveInputs::new`], with `hall_fresh[i]` false where Hall
    /// sample `i` saw no edge in its window.
    pub fn with_freshness(
        torque_times: &[i64],
        torque_nm: &[f64],
        hall_times: &[i64],
        hall_rpm: &[f64],
        hall_fresh: &[bool],
    ) -> Result<DriveInputs, InputError> {
        use crate::recording::schema::{HALL, TORQUE_DEMAND as TORQUE};
        let (&t0, &t_end) = match (torque_times.first(), torque_times.last()) {
            (Some(a), Some(b)) => (a, b),
            _ => return Err(InputError::Empty { channel: TORQUE }),
        };
        if hall_times.is_empty() {
            return Err(InputError::Empty { channel: HALL });
        }
        let n = ((t_end - t0) / NS_PER_FRAME + 1) as usize;
        let torque_raw: Vec<i32> = torque_times
            .iter()
            .zip(torque_nm)
            .map(|(&t, &x)| quantise_input(TORQUE, t, x * FW_TORQUE_PER_NM))
            .collect::<Result<_, _>>()?;
        let hall_raw: Vec<i32> = hall_times
            .iter()
            .zip(hall_rpm)
            .map(|(&t, &x)| quantise_input(HALL, t, x))
            .collect::<Result<_, _>>()?;
        let (mut ti, mut hi) = (0usize, 0usize);
        let mut frames = Vec::with_capacity(n);
        for k in 0..n as i64 {
            let t = t0 + k * NS_PER_FRAME;
            let mut torque = [0i32; 8];
            for (s, slot) in torque.iter_mut().enumerate() {
                *slot = hold(torque_times, &mut ti, t + s as i64 * NS_PER_SLOT)
                    .map_or(0, |i| torque_raw[i]);
            }
            let (hall, fresh) =
                hold(hall_times, &mut hi, t).map_or((0, false), |i| (hall_raw[i], hall_fresh[i]));
            frames.push(RawFrameInputs {
                torque,
                hall_rpm: hall,
                hall_fresh: fresh,
                hall_edges: None,
                brakes: false,
                accel: None,
            });
        }
        Ok(DriveInputs { t0_ns: t0, frames })
    }
}

impl DriveInputs {
    /// Sets each frame's accelerometer sample from the samples (`raw[i]`,
    /// I14Q18 m/s², from `times[i]`, ns, sorted), held between samples.
    pub fn set_accelerometer(&mut self, times: &[i64], raw: &[i32]) {
        let mut i = 0usize;
        for (k, frame) in self.frames.iter_mut().enumerate() {
            let t = self.t0_ns + k as i64 * NS_PER_FRAME;
            frame.accel = hold(times, &mut i, t).map(|i| raw[i]);
        }
    }

    /// Sets each frame's brake switch from the switch samples (`on[i]`
    /// from `times[i]`, ns, sorted), held between samples; off before the
    /// first.
    pub fn set_brakes(&mut self, times: &[i64], on: &[bool]) {
        let mut i = 0usize;
        for (k, frame) in self.frames.iter_mut().enumerate() {
            let t = self.t0_ns + k as i64 * NS_PER_FRAME;
            frame.brakes = hold(times, &mut i, t).is_some_and(|i| on[i]);
        }
    }

    /// Sets each frame's Hall edge count from the Hall samples' (`times`
    /// as the Hall speed's, sorted), held at the frame's start as the speed
    /// is; `None` before the first.
    pub fn set_hall_edges(&mut self, times: &[i64], counts: &[i32]) {
        let mut i = 0usize;
        for (k, frame) in self.frames.iter_mut().enumerate() {
            let t = self.t0_ns + k as i64 * NS_PER_FRAME;
            frame.hall_edges = hold(times, &mut i, t).map(|i| counts[i]);
        }
    }
}

impl DriveInputs {
    /// A synthetic drive with no recording behind it, for benchmarks and
    /// tests of the firmware alone (it is not a plant: no backlash, no
    /// tyres): the motor speed of a one-mass vehicle (J = 0.154 kg m² at the
    /// motor) under 20 Nm up to `top_rpm`, 3 Nm to hold it, coasting for the
    /// last quarter; Hall speed every 5 ms with a 0.2 % deterministic ripple.
    pub fn one_mass_drive(seconds: f64, top_rpm: f64) -> DriveInputs {
        let n = (seconds * 1000.0) as usize;
        let j_total = 0.154;
        let mut w_rpm = 0.0f64;
        let (mut t_times, mut t_nm, mut h_times, mut h_rpm) = (vec![], vec![], vec![], vec![]);
        for k in 0..n {
            let torque = match (k < n * 3 / 4, w_rpm < top_rpm) {
                (true, true) => 20.0,
                (true, false) => 3.0,
                (false, _) => 0.0,
            };
            let loss = if w_rpm > 1.0 {
                1.5 + 0.0007 * w_rpm
            } else {
                0.0
            };
            let accel = (torque - loss) / j_total;
            w_rpm = (w_rpm + accel * 0.001 * 30.0 / std::f64::consts::PI).max(0.0);
            t_times.push(k as i64 * NS_PER_FRAME);
            t_nm.push(torque);
            if k % 5 == 0 {
                h_times.push(k as i64 * NS_PER_FRAME);
                h_rpm.push(w_rpm * (1.0 + 0.002 * ((k / 5) as f64 * 1.7).sin()));
            }
        }
        DriveInputs::new(&t_times, &t_nm, &h_times, &h_rpm)
            .expect("the synthetic drive fits I14Q18")
    }
}

/// A replay's frames: one row of values per 1 ms frame, one column per field.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace<V> {
    pub fields: Vec<Field>,
    /// Row-major: frame `k`, field `j` at `k * fields.len() + j`.
    pub values: Vec<V>,
}

impl<V: Copy> Trace<V> {
    pub fn frames(&self) -> usize {
        self.values.len() / self.fields.len().max(1)
    }

    /// Index of a field.
    pub fn field(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|f| f.name == name)
    }

    /// One field over all frames.
    pub fn column(&self, j: usize) -> impl DoubleEndedIterator<Item = V> + ExactSizeIterator + '_ {
        self.values
            .chunks_exact(self.fields.len().max(1))
            .map(move |row| row[j])
    }
}

/// A fixed-point replay: the trace in raw integers and the CPU that ran it
/// (its ledger and event tally).
#[derive(Debug, Clone)]
pub struct FixedRun {
    pub trace: Trace<i32>,
    pub cpu: Cpu,
}

/// Where a replay's frames go, one row at a time, as soon as each frame is
/// done: a replay keeps nothing of the drive itself.
pub trait FrameSink<V> {
    /// The trace's fields, once, before the first row.
    fn fields(&mut self, _fields: &[Field]) {}
    /// The next frame's row.
    fn row(&mut self, row: &[V]);
    /// Whether the sink keeps rows where the replay can write them in
    /// place ([`FrameSink::slot`]): the replay then writes each row there
    /// and calls [`FrameSink::commit`] instead of [`FrameSink::row`], so a
    /// row is written once, not written and copied. A constant: a sink
    /// without it runs the replay's loop as if the choice were not there.
    const IN_PLACE: bool = false;
    /// Where the next frame's row (`width` values) is to be written: the
    /// row's room ([`ROW_ROOM`] values), whose first `width` are the row's,
    /// the rest not part of it (the next row's, or slack); only called when
    /// [`FrameSink::IN_PLACE`].
    fn slot(&mut self, _width: usize) -> &mut [V; ROW_ROOM] {
        unreachable!("only a sink that writes rows in place gives a slot")
    }
    /// The row written into the last [`FrameSink::slot`] is the next
    /// frame's.
    fn commit(&mut self) {}
}

/// Runs `kind` over `inputs` into `sink`; gives back the trace's fields.
fn run<A: FromCalibration, S: FrameSink<A::Value>>(
    ar: &mut A,
    cal: &Calibration,
    kind: PipelineKind,
    inputs: impl IntoIterator<Item = RawFrameInputs>,
    scheduler: &Scheduler,
    to_num: impl Fn(i32) -> A::Num<18>,
    sink: &mut S,
) -> Result<Vec<Field>, LoadError> {
    crate::on_filter!(
        kind.filter(),
        run_filter::<A, S>(ar, cal, kind, inputs, scheduler, to_num, sink)
    )
}

fn run_filter<
    A: FromCalibration,
    S: FrameSink<A::Value>,
    const N: usize,
    const T: usize,
    const M: usize,
>(
    ar: &mut A,
    cal: &Calibration,
    kind: PipelineKind,
    inputs: impl IntoIterator<Item = RawFrameInputs>,
    scheduler: &Scheduler,
    to_num: impl Fn(i32) -> A::Num<18>,
    sink: &mut S,
) -> Result<Vec<Field>, LoadError> {
    let mut pipeline = loader::pipeline::<A, N, T, M>(ar, cal, kind)?;
    let fields = pipeline.fields();
    sink.fields(&fields);
    let width = fields.len();
    let mut row = [A::Value::default(); ROW_ROOM];
    for (k, frame) in inputs.into_iter().enumerate() {
        pipeline.inputs = FrameInputs {
            torque: frame.torque.map(&to_num),
            hall_rpm: to_num(frame.hall_rpm),
            hall_fresh: frame.hall_fresh,
            hall_edges: frame.hall_edges,
            brakes: frame.brakes,
            accel: frame.accel.map(&to_num),
        };
        scheduler.step(ar, k as u64, &mut pipeline);
        if S::IN_PLACE {
            pipeline.snapshot(sink.slot(width));
            sink.commit();
        } else {
            pipeline.snapshot(&mut row);
            sink.row(&row[..width]);
        }
    }
    Ok(fields)
}

/// [`run`] into a whole trace (`capture`) or its last row only.
fn run_trace<A: FromCalibration>(
    ar: &mut A,
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
    scheduler: &Scheduler,
    capture: bool,
    to_num: impl Fn(i32) -> A::Num<18>,
) -> Result<Trace<A::Value>, LoadError> {
    let mut sink = TraceSink {
        values: Vec::new(),
        frames: inputs.frames.len(),
        capture,
    };
    let frames = inputs.frames.iter().copied();
    let fields = run(ar, cal, kind, frames, scheduler, to_num, &mut sink)?;
    Ok(Trace {
        fields,
        values: sink.values,
    })
}

/// A whole trace, or its last row only.
struct TraceSink<V> {
    values: Vec<V>,
    frames: usize,
    capture: bool,
}

impl<V: Copy> FrameSink<V> for TraceSink<V> {
    fn fields(&mut self, fields: &[Field]) {
        // the trace grows frame by frame into room reserved for it: no
        // zeroing of the whole drive's trace before the run
        if self.capture {
            self.values.reserve_exact(fields.len() * self.frames);
        }
    }

    #[inline]
    fn row(&mut self, row: &[V]) {
        if !self.capture {
            self.values.clear();
        }
        self.values.extend_from_slice(row);
    }
}

/// The emulated CPU of a replay (`history`: its ledger counts the frames by
/// cycles, for plots and profiles).
pub fn replay_cpu(costs: &CostTable, history: bool) -> Cpu {
    let mut cpu = Cpu::new(costs);
    if !history {
        cpu.ledger_mut().forget_history();
    }
    cpu
}

/// Replays `frames` on the emulated CPU `cpu`, frame by frame into `sink`;
/// gives back the trace's fields.
pub fn stream_fixed(
    cpu: &mut Cpu,
    cal: &Calibration,
    kind: PipelineKind,
    frames: impl IntoIterator<Item = RawFrameInputs>,
    budget: Budget,
    sink: &mut impl FrameSink<i32>,
) -> Result<Vec<Field>, LoadError> {
    let scheduler = Scheduler::new(budget);
    run(cpu, cal, kind, frames, &scheduler, Iq::<18>::from_raw, sink)
}

/// Replays `frames` on the f64 twin, frame by frame into `sink`.
pub fn stream_twin(
    cal: &Calibration,
    kind: PipelineKind,
    frames: impl IntoIterator<Item = RawFrameInputs>,
    sink: &mut impl FrameSink<f64>,
) -> Result<Vec<Field>, LoadError> {
    let scheduler = Scheduler::new(Budget::THESIS);
    run(&mut Float, cal, kind, frames, &scheduler, twin_input, sink)
}

/// A raw I14Q18 input as the twin sees it.
fn twin_input(raw: i32) -> f64 {
    raw as f64 / (1u64 << 18) as f64
}

/// Replays on the emulated CPU.
pub fn run_fixed(
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
    costs: &CostTable,
    budget: Budget,
) -> Result<FixedRun, LoadError> {
    let mut cpu = replay_cpu(costs, true);
    let scheduler = Scheduler::new(budget);
    let trace = run_trace(
        &mut cpu,
        cal,
        kind,
        inputs,
        &scheduler,
        true,
        Iq::<18>::from_raw,
    )?;
    Ok(FixedRun { trace, cpu })
}

/// Replays with plain integer arithmetic: the same values as [`run_fixed`],
/// with no ledger and no event counting.
pub fn run_plain(
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
) -> Result<Trace<i32>, LoadError> {
    plain(cal, kind, inputs, true)
}

/// Like [`run_plain`] but keeping only the last frame: the baseline of the
/// speed benchmark (no ledger, no events, no capture).
pub fn run_plain_last_frame(
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
) -> Result<Trace<i32>, LoadError> {
    plain(cal, kind, inputs, false)
}

fn plain(
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
    capture: bool,
) -> Result<Trace<i32>, LoadError> {
    let scheduler = Scheduler::new(Budget::THESIS);
    run_trace(
        &mut Plain,
        cal,
        kind,
        inputs,
        &scheduler,
        capture,
        Iq::<18>::from_raw,
    )
}

/// Replays on the f64 twin, with the same quantised inputs.
pub fn run_twin(
    cal: &Calibration,
    kind: PipelineKind,
    inputs: &DriveInputs,
) -> Result<Trace<f64>, LoadError> {
    let scheduler = Scheduler::new(Budget::THESIS);
    run_trace(&mut Float, cal, kind, inputs, &scheduler, true, twin_input)
}
