//! The switched steady-state Kalman filters of the thesis, one
//! implementation for the three models:
//!
//! - **kf5** (§6.2.3–6.2.5): θm, ωm, dv, vv, θbl (6.19); measured θm, ωm;
//! - **kf6** (§6.5.1): kf5 plus the load force F_load (6.62);
//! - **kf4** (§6.5.2): ωm, vv, θdiff, F_load (6.70); measured ωm only; the
//!   backlash position is computed outside the filter.
//!
//! All in I14Q18: speeds in motor rpm, positions in motor rpm·s, torques and
//! forces in 0.01 Nm at the motor; inputs Tm and F_stic (6.21).
//!
//! - Every 1 ms ([`SwitchedKf::predict`]): x ← A_d,mode x + B_d u with the
//!   contact or backlash matrices chosen by (6.26) at the previous step, then
//!   one fifth of the last correction (contact only), then (6.26) for the
//!   next step.
//! - Every 5 ms ([`SwitchedKf::measure`]): the Hall speed arrives (and, for
//!   kf5/kf6, the measured position, its integral); in contact the correction
//!   K_d,co (y − C x) of (6.37) is computed, divided by five and spread over
//!   the next five 1 ms steps (Figs. 6.4, 6.5). In backlash the vehicle
//!   side gets none (6.38) and what is left of the last one is dropped;
//!   kf5 corrects its motor side (θm, ωm) with their rows of K_d,co above
//!   500 rpm ([`SwitchedKf::correct_motor_side`]), kf4 and kf6 get no
//!   correction as (6.38) prints; the vehicle speed of all three is carried
//!   by the accelerometer for the first 50 ms of a backlash interval (kf5's
//!   above 500 rpm: [`SwitchedKf::carry_vehicle_in_backlash`], §7.4.3), and
//!   kf5's through the ring-out of a reversal's impact, 30–180 ms into the
//!   contact after a crossing to the other side of the gap
//!   ([`SwitchedKf::ring_out`]).
//!   A window without a
//!   Hall edge is a bound on the speed, and 100 ms of them a standstill,
//!   held while stiction or the brakes hold the vehicle (see
//!   [`SwitchedKf::measure`]).
//!
//! ## Positions that wrap (kf5, kf6)
//!
//! θm and dv grow without bound and wrap past ±8192 rpm·s in I14Q18. The
//! model only uses them through Δ = θm − dv (A_d maps "θm = dv = 1" to
//! itself: positions enter the continuous model only as shaft twist), so the
//! filter runs in *position-difference form*: each row of [A_d B_d] becomes a
//! coefficient on Δ, on the other states and on the inputs, and the two
//! position rows add their own position with a wrapping add. Wrapped
//! positions then give exactly what unwrapped ones would, and no output
//! jumps. The host builds the form and checks A_d's invariance when it loads
//! a calibration (`crate::calibration::loader`). kf4 has no growing position at all.

use super::block::{Block, Constant};
use super::frame::Field;
use super::linalg::dot;
use super::stiction::{self, Stiction, StictionConstants};
use crate::cpu::{Arith, BlockId, Op, RowsShape, Task};
use crate::q::{Iq, QFormat};

/// The Kalman filters' format, I14Q18.
pub const Q: u32 = 18;

/// I14Q18, I2Q30, I16Q16: the formats the filter holds its constants in.
const KQ: QFormat = Iq::<Q>::FORMAT;
const FINE: QFormat = Iq::<30>::FORMAT;
const MASS: QFormat = Iq::<16>::FORMAT;

/// α_bl / 2 at the motor, rpm·s ([`KfConstants::half_backlash`]).
pub const HALF_GAP: Constant =
    Constant::scalar("backlash_switch.half_gap_rpm_s", KQ, "(6.26) α_bl/2");
/// c_g / k_g, s ([`KfConstants::damping_time`]).
pub const DAMPING_TIME: Constant = Constant::scalar(
    "backlash_switch.damping_over_stiffness_s",
    FINE,
    "(6.26) c_g/k_g",
);
/// `[A_d,co B_d,co]` at 1 ms in row form ([`KfConstants::contact`]).
pub const CONTACT_ROWS: Constant = Constant::rows("kf.contact_rows", KQ, "(6.7), (6.8)");
/// `[A_d,bl B_d,co]` at 1 ms in row form ([`KfConstants::backlash`]).
pub const BACKLASH_ROWS: Constant = Constant::rows("kf.backlash_rows", KQ, "(6.7), (6.8), §6.3.6");
/// K_d,co ([`KfConstants::gain`]).
pub const GAIN: Constant = Constant::gain("kf.gain.k", KQ, "(6.37)");
/// 1/5 ([`KfConstants::one_fifth`]).
pub const SHARE_PER_STEP: Constant =
    Constant::scalar("kf.gain.share_per_step", KQ, "§6.2.5, Figs. 6.4, 6.5");
/// The 5 ms Hall period, s ([`KfConstants::hall_period`]).
pub const HALL_PERIOD: Constant = Constant::scalar("kf.hall_period_s", KQ, "§6.2.5");
/// The 1 ms step, s ([`KfConstants::step_period`]).
pub const STEP_PERIOD: Constant = Constant::scalar("kf.step_period_s", FINE, "§6.5.2 (kf4's θbl)");
/// The Hall edge pitch, rpm·s ([`KfConstants::edge_pitch`]).
pub const EDGE_PITCH: Constant = Constant::scalar("kf.edge_pitch_rpm_s", KQ, "§5.1.4 Hall edges");
/// The unloaded body mass, kg ([`KfConstants::unloaded_mass_kg`]).
pub const UNLOADED_MASS: Constant =
    Constant::scalar("kf.vehicle_mass_no_load_kg", MASS, "(6.17) at no load");
/// Steps per second ([`KfConstants::steps_per_second`]).
pub const STEPS_PER_SECOND: Constant = Constant::count("kf.steps_per_second", "(6.26) ω_bl");

/// The ledger blocks of the filter.
pub const LEDGER_PREDICT: &str = "kf.predict";
pub const LEDGER_MODE: &str = "kf.mode";
pub const LEDGER_CORRECT: &str = "kf.correct";

/// The frame fields that wrap by design: the motor and vehicle positions
/// and the measured position of kf5/kf6, integrated with a wrapping add in
/// position-difference form (module doc), of which only differences are
/// ever used. Two runs of them differ by their modular difference, the
/// shorter way round the format (`golden::compare`): a position that has
/// just wrapped in one run and not yet in the other differs by a few LSB,
/// not by 2³².
pub const WRAPPING_FIELDS: &[&str] = &["theta_m", "d_v", "theta_measured"];

/// The filter's frame fields after its states and pending corrections:
/// its mode and positions, then (after the stiction's, [`stiction::FIELDS`])
/// the inputs it ran on.
pub const MODE_FIELDS: &[Field] = &[
    Field::count(
        "pending_steps",
        "1 ms steps of the last correction still to apply",
    ),
    BACKLASH_FLAG,
    Field::count("mode_switches", "mode changes so far"),
    Field::q(
        "theta_measured",
        Q,
        "rpm·s",
        "measured position: kf5 the Hall edges counted, 15° each; kf6 the integral of the Hall speed",
    ),
    Field::q(
        "theta_bl_used",
        Q,
        "rpm·s",
        "θbl as (6.26) uses it: the state, or computed outside the filter (kf4)",
    ),
];

/// The inputs the filter ran on this tick, and its standstill holds.
pub const INPUT_FIELDS: &[Field] = &[
    Field::q(
        "torque_demand",
        Q,
        "0.01 Nm",
        "torque demand latched by the 125 µs task",
    ),
    Field::q("hall_rpm", Q, "rpm", "latest Hall speed sample"),
    Field::flag("hall_fresh", "a Hall edge arrived in the sample's window"),
    Field::count(
        "stale_windows",
        "consecutive Hall windows without an edge (20: standstill)",
    ),
    Field::flag("brakes", "the brake switch"),
    Field::flag(
        "braked_standstill",
        "stopped with the brakes on: the vehicle speed is held at zero",
    ),
];

/// The switched steady-state KF (§6.2.3–6.2.5, §6.5): predicts every 1 ms,
/// corrects from the 5 ms Hall sample. Its states and pending corrections
/// lead the frame (named by its [`Layout`]), then these fields.
pub const BLOCK: Block = Block {
    name: "kf",
    doc: "switched steady-state Kalman filter (§6.2.3–6.2.5, §6.5)",
    rates: &[Task::Estimator, Task::Slow],
    ledger: &[LEDGER_PREDICT, LEDGER_MODE, LEDGER_CORRECT],
    constants: &[
        HALF_GAP,
        DAMPING_TIME,
        CONTACT_ROWS,
        BACKLASH_ROWS,
        GAIN,
        SHARE_PER_STEP,
        HALL_PERIOD,
        STEP_PERIOD,
        EDGE_PITCH,
        UNLOADED_MASS,
        STEPS_PER_SECOND,
    ],
    fields: &[MODE_FIELDS, stiction::FIELDS, INPUT_FIELDS],
    parts: &[&stiction::BLOCK],
};

/// Stale Hall windows in a row that make a standstill: 20 × 5 ms, the
/// sensor's 100 ms zero-speed timeout (`docs/recording-format.md`).
pub const STANDSTILL_WINDOWS: u8 = 20;

/// Windows after power-up or a standstill that are a launch, not a creep
/// (kf4, [`SwitchedKf::edge_interval_speed`]): 500 ms.
pub const LAUNCH_WINDOWS: u8 = 100;

/// The longest a backlash interval's vehicle speed is carried by the
/// accelerometer, 1 ms steps ([`SwitchedKf::carry_vehicle_in_backlash`]).
pub const ACCEL_CARRY_STEPS: u8 = 50;

/// The longest the contact after a reversal's backlash crossing is carried
/// by the accelerometer, 1 ms steps ([`SwitchedKf::ring_out`]). Measured
/// over the 250 ms after the crossing: with 100 steps reversal_25nm_neg and
/// reversal_25nm_pos reach 57.2 and 46.9 rpm, with 150 37.9 and 37.3.
pub const RING_OUT_STEPS: u8 = 150;

/// The 1 ms steps of contact after a reversal's crossing before its
/// ring-out is carried: the impact itself the model follows
/// ([`SwitchedKf::ring_out`]).
pub const RING_OUT_DELAY: u8 = 30;

/// The torque demand at contact, 0.01 Nm at the motor, from which a
/// crossing of the gap is an impact that rings out: 5 Nm
/// ([`SwitchedKf::ring_out`]).
pub const RING_OUT_TORQUE: i32 = 500;

/// How far, motor rpm, a launch's carried vehicle speed may lead the
/// model's own in the torque's direction before the carry ends
/// ([`SwitchedKf::ring_out`]): a few steps of the accelerometer's noise.
pub const LAUNCH_RING_LEAD: i32 = 10;

/// The 5-state filter: N = 5 states, T = 6 terms per row, M = 2 outputs.
pub type Kf5<A> = SwitchedKf<A, 5, 6, 2>;
/// The 6-state filter: kf5 plus F_load.
pub type Kf6<A> = SwitchedKf<A, 6, 7, 2>;
/// The 4-state filter: ωm, vv, θdiff, F_load; 6 terms (4 states, 2 inputs).
pub type Kf4<A> = SwitchedKf<A, 4, 6, 1>;

/// Contact or backlash (§6.2.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Contact = 0,
    Backlash = 1,
}

/// Where a model keeps what (6.19, 6.62, 6.70).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// State names, as frames label them.
    pub names: &'static [&'static str],
    /// The names of the pending-correction fields, one per state.
    pub pending_names: &'static [&'static str],
    /// State units.
    pub units: &'static [&'static str],
    /// θm at state 0 and dv at state 2, wrapping; rows in
    /// position-difference form.
    pub wrapping_positions: bool,
    pub omega_m: usize,
    pub v_v: usize,
    /// θbl's state, or `None` when it is computed outside the filter (kf4),
    /// in which case `twist` is θdiff's state.
    pub theta_bl: Option<usize>,
    pub twist: usize,
    /// In backlash the motor side (θm, ωm) is corrected from the Hall
    /// sample, the vehicle side left open loop
    /// ([`SwitchedKf::correct_motor_side`]); otherwise (6.38) as printed,
    /// no correction at all.
    pub motor_side_in_backlash: bool,
    /// In backlash the vehicle speed is carried by the accelerometer for
    /// up to [`ACCEL_CARRY_STEPS`] ([`SwitchedKf::carry_vehicle_in_backlash`]);
    /// otherwise by the model's vehicle row as (6.38) prints.
    pub accel_in_backlash: bool,
    /// For [`RING_OUT_STEPS`] of contact from [`RING_OUT_DELAY`] after a
    /// crossing of the gap under torque (a reversal's impact), the vehicle
    /// speed shown is carried by the accelerometer while the model runs on
    /// ([`SwitchedKf::ring_out`]).
    pub ring_out_in_contact: bool,
    /// Until the first Hall edge since power-up the motor is known only to
    /// have turned less than one edge pitch, and the first edge's sample
    /// (0, no edge before it) only to be moving: both are bounds
    /// ([`SwitchedKf::power_up_speed`]); otherwise the first edge reads as
    /// a speed of zero and every window without an edge bounds ωm.
    pub first_edge_bound: bool,
    /// Through a slip the vehicle speed shown moves on every 1 ms step by
    /// the accelerometer's share of the window (`vehicle_accel`), not only
    /// every 5 ms ([`SwitchedKf::follow_slip`]).
    pub slip_carry_per_step: bool,
    /// Creeping, a Hall sample that follows windows without an edge is
    /// compared with the model's mean motor speed over those windows, not
    /// its speed at the sample ([`SwitchedKf::edge_interval_speed`]).
    pub creep_edge_mean: bool,
    /// Creeping, the motor turning less than one edge pitch per window
    /// (below 500 rpm), a backlash interval's vehicle speed is carried by
    /// the accelerometer for as long as it lasts, not only its first
    /// [`ACCEL_CARRY_STEPS`] ([`SwitchedKf::carry_vehicle_in_backlash`]).
    pub creep_carry: bool,
    /// The measured position θm is the Hall edges counted, one edge pitch
    /// each, where the recording gives the count, not the integral of the
    /// Hall speed ([`SwitchedKf::measure`]).
    pub edge_count_position: bool,
}

/// The frame names of the states the host reads by name (summaries,
/// reports, recordings).
pub const OMEGA_M: &str = "omega_m";
pub const V_V: &str = "v_v";
pub const F_LOAD: &str = "f_load";

/// The mode flag ([`MODE_FIELDS`]).
pub const BACKLASH_FLAG: Field = Field::flag("backlash", "mode: 0 contact, 1 backlash (6.26)");

/// kf5's layout (6.19).
pub const KF5: Layout = Layout {
    names: &["theta_m", OMEGA_M, "d_v", V_V, "theta_bl"],
    pending_names: &[
        "pending_theta_m",
        "pending_omega_m",
        "pending_d_v",
        "pending_v_v",
        "pending_theta_bl",
    ],
    units: &["rpm·s", "rpm", "rpm·s", "rpm", "rpm·s"],
    wrapping_positions: true,
    omega_m: 1,
    v_v: 3,
    theta_bl: Some(4),
    twist: 4,
    motor_side_in_backlash: true,
    // above 500 rpm only, with the motor-side correction (measured with
    // tools/issue12_table.py: at every speed reversal_10nm_pos 58.6 -> 78.0
    // and eudc_extra_urban 55.6 -> 64.2 rpm; kf4 and kf6 lose most of their
    // gain with the limit: reversal_50nm_neg kf4 114 -> 251)
    accel_in_backlash: true,
    ring_out_in_contact: true,
    first_edge_bound: true,
    slip_carry_per_step: true,
    creep_edge_mean: false,
    creep_carry: false,
    edge_count_position: true,
};
/// kf6's layout (6.62).
pub const KF6: Layout = Layout {
    names: &["theta_m", OMEGA_M, "d_v", V_V, "theta_bl", F_LOAD],
    pending_names: &[
        "pending_theta_m",
        "pending_omega_m",
        "pending_d_v",
        "pending_v_v",
        "pending_theta_bl",
        "pending_f_load",
    ],
    units: &["rpm·s", "rpm", "rpm·s", "rpm", "rpm·s", "0.1 Nm"],
    // measured (correct_motor_side): gradient_5deg_15m 52 -> 108 rpm,
    // reversal_50nm_neg 314 -> 748 with it
    motor_side_in_backlash: false,
    accel_in_backlash: true,
    ring_out_in_contact: false,
    first_edge_bound: false,
    slip_carry_per_step: false,
    creep_edge_mean: false,
    creep_carry: true,
    edge_count_position: false,
    ..KF5
};
/// kf4's layout (6.70).
pub const KF4: Layout = Layout {
    names: &[OMEGA_M, V_V, "theta_diff", F_LOAD],
    pending_names: &[
        "pending_omega_m",
        "pending_v_v",
        "pending_theta_diff",
        "pending_f_load",
    ],
    units: &["rpm", "rpm", "rpm·s", "0.1 Nm"],
    wrapping_positions: false,
    omega_m: 0,
    v_v: 1,
    theta_bl: None,
    twist: 2,
    // measured (correct_motor_side): sae_j227a_b 143 -> 168 rpm with it
    motor_side_in_backlash: false,
    accel_in_backlash: true,
    ring_out_in_contact: false,
    first_edge_bound: false,
    slip_carry_per_step: false,
    creep_edge_mean: true,
    creep_carry: true,
    edge_count_position: false,
};

const THETA_M: usize = 0;
const D_V: usize = 2;

impl Layout {
    /// The layout of the model with `n` states, `t` terms per prediction
    /// row and `m` measured outputs: kf5 (5, 6, 2), kf6 (6, 7, 2) or kf4
    /// (4, 6, 1), the sizes telling the three apart.
    pub const fn of_sizes(n: usize, t: usize, m: usize) -> Layout {
        match (n, t, m) {
            (5, 6, 2) => KF5,
            (6, 7, 2) => KF6,
            (4, 6, 1) => KF4,
            _ => panic!("no model has these sizes"),
        }
    }

    /// The index of state `state`'s term in a row of [`Rows`]: in the
    /// position-difference form the terms are `[Δ, the states but θm and
    /// dv, ...]`, otherwise the states in order.
    pub fn term(&self, state: usize) -> usize {
        if self.wrapping_positions {
            1 + state - usize::from(state > THETA_M) - usize::from(state > D_V)
        } else {
            state
        }
    }
}

/// The rows of `[A_d B_d]` as the filter uses them: for kf5/kf6 in
/// position-difference form on `[Δ, ωm, vv, θbl, (F_load), Tm, F_stic]`, for
/// kf4 on `[x, Tm, F_stic]`.
pub type Rows<A, const N: usize, const T: usize> = [[<A as Arith>::Num<Q>; T]; N];

/// A calibration in firmware units.
#[derive(Debug, Clone, PartialEq)]
pub struct KfConstants<A: Arith, const N: usize, const T: usize, const M: usize> {
    pub layout: Layout,
    pub contact: Rows<A, N, T>,
    /// A_d,bl with B_d,co (the contact B_d in both modes, §6.3.6).
    pub backlash: Rows<A, N, T>,
    /// K_d,co (N × M) on the innovations of the measured outputs.
    pub gain: [[A::Num<Q>; M]; N],
    /// α_bl / 2 in motor rpm·s (6.26).
    pub half_backlash: A::Num<Q>,
    /// c_g / k_g in s (6.26), I2Q30.
    pub damping_time: A::Num<30>,
    /// The 5 ms Hall period in s: speed × period = position step.
    pub hall_period: A::Num<Q>,
    /// The 1 ms estimator period in s, in Q30 (kf4's external θbl).
    pub step_period: A::Num<30>,
    /// 1/5, the share of a correction applied per 1 ms step.
    pub one_fifth: A::Num<Q>,
    /// Steps per second (1000): ω_bl = Δθ_bl × 1000 (6.26).
    pub steps_per_second: i32,
    /// The Hall edge pitch, 15°, in motor rpm·s (2.5): a window without an
    /// edge bounds the speed by it over the time since the last edge.
    pub edge_pitch: A::Num<Q>,
    pub stiction: StictionConstants<A>,
    /// The unloaded vehicle mass, kg, I16Q16.
    pub unloaded_mass_kg: A::Num<16>,
}

/// The pipeline's inputs a filter's frame shows ([`INPUT_FIELDS`]).
#[derive(Debug, Clone, Copy)]
pub struct KfInputs<A: Arith> {
    /// The torque demand latched by the 125 µs task.
    pub torque_demand: A::Num<Q>,
    pub hall_rpm: A::Num<Q>,
    pub hall_fresh: bool,
    pub brakes: bool,
}

/// The blocks a filter charges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Blocks {
    stiction: BlockId,
    predict: BlockId,
    mode: BlockId,
    correct: BlockId,
}

/// A switched steady-state KF and everything a tick's frame shows of it.
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchedKf<A: Arith, const N: usize, const T: usize, const M: usize> {
    pub c: KfConstants<A, N, T, M>,
    pub x: [A::Num<Q>; N],
    /// The per-step share of the last correction still to apply.
    pub pending: [A::Num<Q>; N],
    pub pending_steps: u8,
    pub mode: Mode,
    /// The measured position (kf5, kf6): the Hall edges counted, one edge
    /// pitch each, where the recording gives the count; else the integral
    /// of the Hall speed ([`SwitchedKf::measure`]).
    pub theta_measured: A::Num<Q>,
    /// The Hall edge count of the last window (the capture counter).
    pub edge_count: Option<i32>,
    /// θbl, a state (kf5, kf6) or computed outside the filter (kf4).
    pub theta_bl: A::Num<Q>,
    /// The last F_stic input.
    pub f_stic: A::Num<Q>,
    /// The stiction levels for the mass in use.
    pub stiction: Stiction<A>,
    pub mode_switches: u32,
    /// Consecutive 5 ms windows without a Hall edge (saturating).
    pub stale_windows: u8,
    /// A Hall edge has come since power-up ([`SwitchedKf::power_up_speed`]).
    pub edge_seen: bool,
    /// The torque demand of the last 1 ms step (0.01 Nm at the motor): the
    /// standstill hold lets go when it exceeds what stiction holds.
    pub torque: A::Num<Q>,
    /// The brake switch, an input set by the pipeline every 1 ms.
    pub brakes: bool,
    /// Stopped with the brakes on: vv is held at zero while the brakes stay
    /// on, whatever the motor does (see [`SwitchedKf::measure`]).
    pub braked: bool,
    /// Traction is lost (`super::traction`, §7.4.2), set by the pipeline
    /// every 5 ms: the filter runs open loop, vv is `slip_speed`.
    pub slipping: bool,
    /// The vehicle speed the accelerometer contributes per 1 ms step
    /// (`a·Δt − b`, motor rpm), set by the pipeline every 5 ms; `None`
    /// without an accelerometer. In backlash it carries vv (see
    /// [`SwitchedKf::carry_vehicle_in_backlash`]).
    pub vehicle_accel: Option<A::Num<Q>>,
    /// 1 ms steps in backlash since the last contact (saturating).
    pub backlash_steps: u8,
    /// The displacement θm − dv was negative when the present (or last)
    /// backlash interval began: the side of the gap the shaft left.
    pub left_negative: bool,
    /// 1 ms steps of a reversal's ring-out still to carry
    /// ([`SwitchedKf::ring_out`]).
    pub ring_out_steps: u8,
    /// The model's own vehicle speed through a ring-out, vv being the
    /// accelerometer's meanwhile ([`SwitchedKf::ring_out`]).
    pub ring_model_vv: A::Num<Q>,
    /// The vehicle stood (power-up, or held at a standstill) and the shaft
    /// has not come into contact since: the next contact under torque is a
    /// launch's impact ([`SwitchedKf::watch_crossing`]).
    pub from_rest: bool,
    /// The present ring-out is a launch's ([`SwitchedKf::watch_crossing`]).
    pub launch_ring: bool,
    /// The vehicle speed the accelerometer carries through a slip.
    pub slip_speed: A::Num<Q>,
    /// The model's motor travel, rpm·s, summed over the windows since the
    /// last Hall edge ([`SwitchedKf::edge_interval_speed`]).
    pub edge_travel: A::Num<Q>,
    /// Windows since power-up or the last standstill hold (saturating,
    /// [`SwitchedKf::edge_interval_speed`]).
    pub windows_moving: u8,
    blocks: Blocks,
    /// The shapes of the contact and backlash rows ([`Arith::shape`]),
    /// found when the filter is built and whenever its rows change
    /// ([`SwitchedKf::rows_changed`]).
    shapes: [RowsShape; 2],
}

impl<A: Arith, const N: usize, const T: usize, const M: usize> SwitchedKf<A, N, T, M> {
    /// The layout of the model of these sizes ([`Layout::of_sizes`]): a
    /// constant of the build, so each of its flags and state indices is
    /// folded into the code (the firmware's C code is written for one
    /// model, §6.2.3, §6.5), not loaded and tested every step.
    pub const LAYOUT: Layout = Layout::of_sizes(N, T, M);

    /// A filter at rest: all states zero, so (6.26) holds and it starts in
    /// backlash until the estimated drivetrain winds up.
    pub fn new(ar: &mut A, c: KfConstants<A, N, T, M>) -> Self {
        assert_eq!(c.layout.names.len(), N, "layout and state count agree");
        assert_eq!(c.layout, Self::LAYOUT, "the constants are the model's");
        let blocks = Blocks {
            stiction: ar.register_block(stiction::LEDGER),
            predict: ar.register_block(LEDGER_PREDICT),
            mode: ar.register_block(LEDGER_MODE),
            correct: ar.register_block(LEDGER_CORRECT),
        };
        let stiction = Stiction::for_mass(ar, &c.stiction, c.unloaded_mass_kg);
        SwitchedKf {
            x: [A::zero(); N],
            pending: [A::zero(); N],
            pending_steps: 0,
            mode: Mode::Backlash,
            theta_measured: A::zero(),
            edge_count: None,
            theta_bl: A::zero(),
            f_stic: A::zero(),
            stiction,
            mode_switches: 0,
            stale_windows: 0,
            edge_seen: false,
            torque: A::zero(),
            brakes: false,
            braked: false,
            slipping: false,
            vehicle_accel: None,
            backlash_steps: 0,
            left_negative: false,
            ring_out_steps: 0,
            ring_model_vv: A::zero(),
            from_rest: true,
            launch_ring: false,
            slip_speed: A::zero(),
            edge_travel: A::zero(),
            windows_moving: 0,
            blocks,
            shapes: [A::shape(&c.contact), A::shape(&c.backlash)],
            c,
        }
    }

    /// The contact or backlash rows were changed (the mass correction,
    /// (6.52)–(6.55), writes them a row at a time): their shapes found
    /// again, so the prediction's product counts the terms the rows now
    /// have and bounds their sums by them ([`Arith::shape`]). Host work,
    /// nothing charged.
    pub fn rows_changed(&mut self) {
        self.shapes = [A::shape(&self.c.contact), A::shape(&self.c.backlash)];
    }

    /// Recomputes the stiction levels for a new mass (6.17).
    pub fn set_mass(&mut self, ar: &mut A, mass_kg: A::Num<16>) {
        self.stiction = Stiction::for_mass(ar, &self.c.stiction, mass_kg);
    }

    /// θm − dv (kf5, kf6) or θdiff + θbl (kf4): the displacement across
    /// gap and shaft that (6.26) compares with the gap.
    fn displacement(&self, ar: &mut A) -> A::Num<Q> {
        if Self::LAYOUT.wrapping_positions {
            ar.wrapping_sub(self.x[THETA_M], self.x[D_V])
        } else {
            ar.add(self.x[Self::LAYOUT.twist], self.theta_bl)
        }
    }

    /// The filter's terms for one row product.
    fn terms(&self, ar: &mut A, torque: A::Num<Q>) -> [A::Num<Q>; T] {
        let mut z = [A::zero(); T];
        let mut t = 0;
        if Self::LAYOUT.wrapping_positions {
            z[0] = self.displacement(ar);
            t = 1;
        }
        for (i, &xi) in self.x.iter().enumerate() {
            if !(Self::LAYOUT.wrapping_positions && (i == THETA_M || i == D_V)) {
                z[t] = xi;
                t += 1;
            }
        }
        z[t] = torque;
        z[t + 1] = self.f_stic;
        z
    }

    /// Adds `d` to state `i`, wrapping for the positions.
    fn add_to_state(&mut self, ar: &mut A, i: usize, d: A::Num<Q>) {
        self.x[i] = if Self::LAYOUT.wrapping_positions && (i == THETA_M || i == D_V) {
            ar.wrapping_add(self.x[i], d)
        } else {
            ar.add(self.x[i], d)
        };
    }

    /// The 1 ms step: stiction input, prediction, pending correction, the
    /// external θbl (kf4) and the mode. `torque` is the demand, 0.01 Nm.
    pub fn predict(&mut self, ar: &mut A, torque: A::Num<Q>) {
        let b = self.blocks;
        self.torque = torque;
        // the layout's flag is the build's, not a run-time test
        let ringing = Self::LAYOUT.ring_out_in_contact && ar.branch(self.ring_out_steps > 0);
        let carrying = ringing && ar.branch(self.ring_out_steps <= RING_OUT_STEPS);
        if ringing && !carrying {
            self.ring_out_steps -= 1;
            self.ring_model_vv = self.x[Self::LAYOUT.v_v];
        }
        let v_shown = self.x[Self::LAYOUT.v_v];
        if carrying {
            self.x[Self::LAYOUT.v_v] = self.ring_model_vv;
            ar.charge(Op::Store);
        }
        let v_v = self.x[Self::LAYOUT.v_v];
        // the force at the wheels is the motor's only through a closed gap
        let wheel_force = if ar.branch(self.mode == Mode::Contact) {
            torque
        } else {
            A::zero()
        };
        self.f_stic = ar.block(b.stiction, |ar| self.stiction.input(ar, wheel_force, v_v));
        let theta_bl_before = self.theta_bl;
        let twist_before = self.x[Self::LAYOUT.twist];
        let displacement_before = if ar.branch(self.slipping) {
            self.displacement(ar)
        } else {
            A::zero()
        };
        let slip_before = ar.sub(self.x[Self::LAYOUT.omega_m], v_v);
        ar.block(b.predict, |ar| {
            let z = self.terms(ar, torque);
            let (rows, shape) = match self.mode {
                Mode::Contact => (&self.c.contact, &self.shapes[0]),
                Mode::Backlash => (&self.c.backlash, &self.shapes[1]),
            };
            if Self::LAYOUT.wrapping_positions {
                ar.price_direct_positions(|| {
                    rows.iter().filter(|r| r[0] != A::zero()).count() as u32
                });
            }
            let s = ar.mat_vec_shaped(rows, &z, shape);
            for (i, &si) in s.iter().enumerate() {
                if Self::LAYOUT.wrapping_positions && (i == THETA_M || i == D_V) {
                    self.x[i] = ar.wrapping_add(self.x[i], si);
                } else {
                    self.x[i] = si;
                }
                ar.charge(Op::Store);
            }
            // the layout's flag is the build's, not a run-time test
            if Self::LAYOUT.accel_in_backlash {
                self.backlash_steps = if ar.branch(self.mode == Mode::Backlash) {
                    self.carry_vehicle_in_backlash(ar, v_v);
                    self.backlash_steps.saturating_add(1)
                } else {
                    0
                };
            }
            if ar.branch(self.pending_steps > 0) {
                for i in 0..N {
                    self.add_to_state(ar, i, self.pending[i]);
                }
                self.pending_steps -= 1;
            }
            if !ar.branch(self.brakes) {
                self.braked = false;
            }
            let held = self.held(ar);
            if ar.branch(held) {
                self.hold_standstill(ar);
            } else if ar.branch(self.braked) {
                self.hold_vehicle(ar);
            } else if ar.branch(self.slipping) {
                self.follow_slip(ar, displacement_before, twist_before);
            }
            match Self::LAYOUT.theta_bl {
                Some(i) => self.theta_bl = self.x[i],
                None => {
                    if ar.branch(self.mode == Mode::Backlash) {
                        // θbl = (θm − dv) − θdiff: its change is the slip
                        // integrated over the step less the change of θdiff
                        let moved = ar.mpy_iqx::<Q, 30, Q>(slip_before, self.c.step_period);
                        let untwist = ar.sub(self.x[Self::LAYOUT.twist], twist_before);
                        let d = ar.sub(moved, untwist);
                        self.theta_bl = ar.add(self.theta_bl, d);
                        ar.charge(Op::Store);
                    }
                }
            }
        });
        let mode = ar.block(b.mode, |ar| self.backlash_condition(ar, theta_bl_before));
        if mode != self.mode {
            self.mode_switches += 1;
            if mode == Mode::Backlash {
                // open loop in backlash (6.38)
                self.pending_steps = 0;
            }
            // the layout's flag is the build's, not a run-time test
            if Self::LAYOUT.ring_out_in_contact {
                ar.block(b.mode, |ar| self.watch_crossing(ar, mode));
            }
        }
        self.mode = mode;
        if carrying {
            self.ring_out(ar, v_shown);
        }
    }

    /// (6.26): in backlash when the displacement the damper would see,
    /// |(ωm − vv − ω_bl)(c_g/k_g) + (θm − dv)|, is inside half the gap.
    fn backlash_condition(&self, ar: &mut A, theta_bl_before: A::Num<Q>) -> Mode {
        let l = Self::LAYOUT;
        let d_bl = ar.sub(self.theta_bl, theta_bl_before);
        let omega_bl = ar.mpy_i32(d_bl, self.c.steps_per_second);
        let slip = ar.sub(self.x[l.omega_m], self.x[l.v_v]);
        let slip = ar.sub(slip, omega_bl);
        let damped = ar.mpy_iqx::<Q, 30, Q>(slip, self.c.damping_time);
        let displacement = self.displacement(ar);
        let z = ar.add(damped, displacement);
        let z = ar.abs(z);
        if ar.lt(z, self.c.half_backlash) {
            Mode::Backlash
        } else {
            Mode::Contact
        }
    }

    /// The 5 ms step: a Hall speed sample (motor rpm) arrives. `fresh` is
    /// false when no Hall edge arrived in the window.
    ///
    /// # Stale windows, creeping and standstill
    ///
    /// The thesis corrects with every 5 ms Hall sample (§6.2.4, 6.37) and
    /// notes that with 24 edges per revolution "it is not possible to
    /// calculate a new speed at a faster rate than 5ms at all vehicle
    /// speeds" (§6.2.5), the speed being "based on timing between edges"
    /// (§6.2.6); it does not say what the filter does with a window that has
    /// no edge. Skipping the correction (what this code did) leaves a
    /// stopped or creeping vehicle's filter open loop for as long as it
    /// stands. A window without an edge is not a measurement of the
    /// speed but a bound on it: the motor has turned less than one edge
    /// pitch (15°) since the last edge, so |ωm| is at most what
    /// the edge timing gives: 15° over the time since the last edge, at
    /// least n × 5 ms after n windows without one (500 rpm / n). The window
    /// is treated as a production firmware on this sensor treats it:
    ///
    /// - **stale window, estimate inside the bound**: no information, no
    ///   correction (what is left of the last one is dropped);
    /// - **stale window, estimate outside the bound**: the bound is the
    ///   measurement: the speed innovation is the distance from ωm to the
    ///   bound, through the designed K_d,co (6.37), so the other states
    ///   (vv, F_load) move with ωm as the filter's correlations say; the
    ///   measured position integrates the bounded speed, not the bound;
    /// - **standstill**: [`STANDSTILL_WINDOWS`] stale windows in a row are
    ///   the sensor's 100 ms zero-speed timeout. ωm and vv are zero, in
    ///   either mode, held at zero by every 1 ms step until the next edge
    ///   (between 5 ms corrections 20 Nm would otherwise wind the
    ///   prediction up by 15 rpm), and the measured position restarts from
    ///   θm, as long as the vehicle is held: the torque demand within the
    ///   stationary stiction of (6.17, 6.18), or the brake switch on. A
    ///   larger demand with the brakes off breaks the vehicle away before
    ///   the first edge can say so (at 5 rpm one comes every 0.5 s): the
    ///   hold lets go and the window is a stale one, a bound, so the filter
    ///   predicts the launch instead of lagging it from the first edge on;
    /// - **braked standstill**: stopped (the timeout ran out) with the brake
    ///   switch on, the wheels are held: the brakes hold more than the
    ///   motor's 50 Nm through the gearing can push (the locked-wheel tests
    ///   of §5.2.2–5.2.3 hold 100 % torque). While the switch stays on, vv
    ///   is zero, and the Hall edges that come are the motor winding the
    ///   shaft and crossing the gap against the locked wheels: they correct
    ///   ωm and θm, and the shaft twist θm − dv follows them as (6.19)
    ///   describes a vehicle that does not move. Braking while moving is no
    ///   standstill and holds nothing.
    ///
    /// Creeping below one edge per window (3–6 rpm) is then a speed between
    /// zero and the last edge's, never an open-loop drift.
    ///
    /// - **creeping through the gap** (kf4, kf6): at 100–500 rpm an edge
    ///   comes every 1–5 windows and the speed PI's few Nm rattle the
    ///   shaft through the backlash; kf4 compares a sample after stale
    ///   windows with its model's mean motor speed over them
    ///   ([`Self::edge_interval_speed`]), and both carry the vehicle speed
    ///   on the accelerometer through the model's backlash intervals for
    ///   as long as they last ([`Self::carry_vehicle_in_backlash`]).
    ///
    /// The measured position θm of (6.25) is the Hall sensor's: the UVW
    /// encoder "gives the absolute position information at a low
    /// resolution", 15° a motor edge (§5.1.3), and the capture counts the
    /// edges. kf5 ([`Layout::edge_count_position`]) adds each window's
    /// edges (`edges`, the count of `/sensors/hall` `position_edges`)
    /// times the pitch; without a count (inputs built from speeds alone,
    /// `crate::replay::DriveInputs::new`), and in kf6, the window's speed
    /// times its length. That integral loses the position in a rattle
    /// through the gap: the Hall sample is the mean over the last edge
    /// interval and is held over the next, so a fast interval's speed is
    /// counted for a slow one's time. In a 90 rpm creep with the speed PI
    /// rattling the shaft it fell 130 rpm·s (52 edges) behind the count
    /// over 5 s, and the model's vehicle position with it: vv 23 rpm low
    /// on average, 98.6 rpm at worst; 75.7 with the count. kf6 keeps the
    /// integral: its model, open loop in backlash, runs ahead of the real
    /// motor in a creep, and the count's position innovation then drives
    /// F_load (city_stop_go_level 69.2 -> 91.8 rpm with it).
    pub fn measure(&mut self, ar: &mut A, hall_rpm: A::Num<Q>, fresh: bool, edges: Option<i32>) {
        let b = self.blocks;
        ar.block(b.correct, |ar| {
            let edge_step = match (edges, self.edge_count) {
                (Some(now), Some(before)) if Self::LAYOUT.edge_count_position => {
                    ar.charge(Op::Add);
                    Some(now.wrapping_sub(before))
                }
                _ => None,
            };
            self.edge_count = edges;
            let stale_before = self.stale_windows;
            self.stale_windows = if ar.branch(fresh) {
                0
            } else {
                self.stale_windows.saturating_add(1)
            };
            if ar.branch(self.brakes && self.at_standstill()) {
                self.braked = true;
            }
            let held = self.held(ar);
            if ar.branch(held) {
                self.hold_standstill(ar);
                self.edge_travel = A::zero();
                self.windows_moving = 0;
                if Self::LAYOUT.wrapping_positions {
                    self.theta_measured = self.x[THETA_M];
                    ar.charge(Op::Store);
                }
                return;
            }
            let omega = self.x[Self::LAYOUT.omega_m];
            // the layout's flag is the build's, not a run-time test
            let reference = if Self::LAYOUT.creep_edge_mean {
                self.edge_interval_speed(ar, omega, fresh, stale_before)
            } else {
                omega
            };
            // the layout's flag is the build's, not a run-time test
            let power_up = Self::LAYOUT.first_edge_bound && ar.branch(!self.edge_seen);
            self.edge_seen |= fresh;
            let timed = fresh && !power_up;
            // a launch that leaves the standstill in contact has no impact
            // to ring out ([`Self::watch_crossing`]); the layout's flag is
            // the build's, not a run-time test
            if Self::LAYOUT.ring_out_in_contact && ar.branch(fresh && self.mode == Mode::Contact) {
                self.from_rest = false;
                ar.charge(Op::Store);
            }
            let speed = if power_up {
                self.power_up_speed(ar, omega, fresh, stale_before)
            } else if fresh {
                hall_rpm
            } else {
                self.bounded(ar, omega, self.stale_windows)
            };
            if Self::LAYOUT.wrapping_positions {
                let step = match edge_step {
                    Some(n) => ar.mpy_i32(self.c.edge_pitch, n),
                    None => ar.mpy(speed, self.c.hall_period),
                };
                self.theta_measured = ar.wrapping_add(self.theta_measured, step);
            }
            if ar.branch(self.slipping) {
                // open loop (§7.4.2): the Hall speed is the wheels', not
                // the vehicle's; it sets ωm and corrects nothing
                self.x[Self::LAYOUT.omega_m] = speed;
                ar.charge(Op::Store);
                self.pending_steps = 0;
                return;
            }
            let informative = timed || speed != omega;
            // the layout's flag is the build's, not a run-time test
            let observed = self.mode == Mode::Contact || Self::LAYOUT.motor_side_in_backlash;
            if !ar.branch(observed && informative) {
                self.pending_steps = 0;
                return;
            }
            let mut e = [A::zero(); M];
            if M == 2 {
                e[0] = ar.wrapping_sub(self.theta_measured, self.x[THETA_M]);
            }
            e[M - 1] = if fresh {
                ar.sub(speed, reference)
            } else {
                ar.sub(speed, omega)
            };
            if Self::LAYOUT.motor_side_in_backlash && ar.branch(self.mode == Mode::Backlash) {
                self.correct_motor_side(ar, &e);
                return;
            }
            for i in 0..N {
                let correction = dot(ar, &self.c.gain[i], &e);
                self.pending[i] = ar.mpy_reciprocal(correction, self.c.one_fifth);
                ar.charge(Op::Store);
            }
            self.pending_steps = 5;
        });
    }

    /// The correction in backlash: the motor side only.
    ///
    /// (6.38) runs the filter open loop in backlash because "the system is
    /// not observable or controllable due to the disconnect between the
    /// motor and vehicle; there is only feedback and controllable inputs on
    /// the motor side", and "as this only occurs for very short intervals
    /// the Kalman gain is set to zero" (§6.2.4). The first half holds for
    /// the vehicle side; the premise of the second does not hold at a light
    /// cruise, where the demand hovers near zero and the gap is crossed
    /// slowly (speed_5000rpm_200kg: 50–150 ms in backlash). Open loop, the
    /// model's motor then coasts on its own losses while the real one is
    /// still carried by the shaft, the estimated gap lags the real one
    /// (θbl follows θm − dv, 6.23), contact is found 48 ms late and 0.85
    /// rpm·s inside the gap edge, and the twist that snaps back throws vv
    /// 35 rpm off. The motor side is observed in either mode (C of 6.25
    /// measures θm and ωm), so its states take their rows of K_d,co on the
    /// innovations, spread over five steps like a contact correction
    /// (§6.2.5); the vehicle side (dv, vv) and θbl get none, as (6.38)
    /// says. θbl then follows the corrected motor position through its row
    /// of A_d,bl: the corrected θm − dv is where the motor stands in the
    /// gap. (Moving dv with θm instead, or correcting ωm alone, leaves the
    /// model stuck in the gap under a regenerating torque while the real
    /// shaft is in contact: the model's free motor decelerates as fast as
    /// the correction lifts it; ece15_urban 66 -> 104 and 72 rpm.)
    ///
    /// Only while the motor turns at least one edge pitch per window
    /// (500 rpm): below it the Hall speed of a motor rocking in the gap
    /// (a launch against stiction) is edge jitter, ±150–270 rpm where the
    /// motor turns at ±40 (speed_1000rpm_200kg), and the window is left
    /// open loop as (6.38) has it.
    ///
    /// After a slip (`super::traction`) the measured position could stand
    /// 177 rpm·s off θm, and this θm correction in backlash moved the model
    /// across the gap (traction_accel_fwd_wet 299 -> 417 rpm,
    /// reversal_50nm_neg 324 -> 415); the restart at a confirmed slip's end
    /// realigns the measured position with θm
    /// ([`Self::realign_measured_position`]), and with both the two
    /// runs are at 57 and 62 rpm.
    fn correct_motor_side(&mut self, ar: &mut A, e: &[A::Num<Q>; M]) {
        let l = Self::LAYOUT;
        let speed = ar.abs(self.x[l.omega_m]);
        let travel = ar.mpy(speed, self.c.hall_period);
        let slow = ar.lt(travel, self.c.edge_pitch);
        if ar.branch(slow) {
            self.pending_steps = 0;
            return;
        }
        self.pending = [A::zero(); N];
        for i in 0..N {
            let motor = i == l.omega_m || (l.wrapping_positions && i == THETA_M);
            if motor {
                let correction = dot(ar, &self.c.gain[i], e);
                self.pending[i] = ar.mpy_reciprocal(correction, self.c.one_fifth);
                ar.charge(Op::Store);
            }
        }
        self.pending_steps = 5;
    }

    /// ωm limited to the bound of `stale_windows` windows without an edge:
    /// less than one edge pitch in that time, |ωm| ≤ 15° / (n × 5 ms). The
    /// sensor's own stale sample also holds its last estimate, which is no
    /// bound while the motor accelerates from rest, so only the edge timing
    /// is used.
    fn bounded(&self, ar: &mut A, omega: A::Num<Q>, windows: u8) -> A::Num<Q> {
        let elapsed = ar.mpy_i32(self.c.hall_period, windows as i32);
        let bound = ar.div(self.c.edge_pitch, elapsed);
        let magnitude = ar.abs(omega);
        if !ar.lt(bound, magnitude) {
            omega
        } else if ar.lt(omega, A::zero()) {
            ar.neg(bound)
        } else {
            bound
        }
    }

    /// The model's motor speed a Hall sample is compared with (kf4, kf6,
    /// [`Layout::creep_edge_mean`]): at a sample after windows without an
    /// edge, the model's mean motor speed over those windows and this one,
    /// its travel summed window by window (`edge_travel`) over their time;
    /// otherwise ωm.
    ///
    /// The sensor's speed is "calculated by timing between edges" (§5.3.2,
    /// §6.2.6), one edge pitch (15°, §6.2.5: 24 edges per revolution) over
    /// the time from the edge before the window to the latest: above 500
    /// rpm an edge comes in every window and that time is within a window,
    /// but creeping it spans the windows since the last edge, and the
    /// sample is the motor's mean speed over them. Compared with the
    /// model's speed at the sample it is no measurement of that speed
    /// while the shaft rattles through the gap: at 120 rpm the motor swings
    /// 25–190 rpm every 80 ms (city_stop_go_level) and an edge comes every
    /// 10–40 ms, so each innovation was the swing's phase, ±80 rpm, which
    /// the designed gain (6.37) put into vv and F_load (kf6's F_load
    /// moved by 0.6–0.8 Nm at a sample, −0.8 to 2 Nm over 300 ms; vv 102
    /// rpm below the vehicle). Against the model's mean over the same
    /// windows the innovation is what the model got wrong about the
    /// motion.
    ///
    /// Not in the first [`LAUNCH_WINDOWS`] (500 ms) after power-up or a
    /// standstill hold (coastdown, whose power-up launch drives the model's
    /// vv to −30 rpm in the rattle: 44.7 -> 72.5 rpm against the mean), nor
    /// while the model's vehicle turns the motor by less than one edge
    /// pitch within the standstill timeout (below 25 rpm): leaving a
    /// standstill, the launch's rattle (the motor rocking −40 to +80 rpm
    /// about a vehicle at 0–15 rpm, speed_3000rpm_0kg at 0.3 s) is no
    /// steady creep, the windows since the edge before it are mostly the
    /// standstill's, and against their mean kf4's vv went 69 rpm off
    /// where it goes 55 against ωm. kf6, which also measures the position
    /// (6.62), is left comparing with ωm: against the mean its vv went 89
    /// rpm off in the same launch, and the creep's error is carried off by
    /// [`Self::carry_vehicle_in_backlash`] alone (city_stop_go_level 102.4
    /// -> 63.8 rpm). The sum is kept up to the standstill timeout's
    /// [`STANDSTILL_WINDOWS`] (at most 20 windows of a motor below the
    /// stale-window bound, far inside I14Q18) and restarts at every edge.
    fn edge_interval_speed(
        &mut self,
        ar: &mut A,
        omega: A::Num<Q>,
        fresh: bool,
        stale_before: u8,
    ) -> A::Num<Q> {
        let windows = if fresh {
            stale_before.saturating_add(1)
        } else {
            self.stale_windows
        };
        self.windows_moving = self.windows_moving.saturating_add(1);
        let counted = ar.branch(windows <= STANDSTILL_WINDOWS);
        let travel = if counted {
            let step = ar.mpy(omega, self.c.hall_period);
            ar.add(self.edge_travel, step)
        } else {
            self.edge_travel
        };
        self.edge_travel = if ar.branch(fresh) { A::zero() } else { travel };
        ar.charge(Op::Store);
        if !ar.branch(fresh && counted && windows > 1) {
            return omega;
        }
        let launching = ar.branch(self.windows_moving < LAUNCH_WINDOWS);
        if launching || !self.vehicle_creeps(ar) {
            return omega;
        }
        let elapsed = ar.mpy_i32(self.c.hall_period, windows as i32);
        ar.div(travel, elapsed)
    }

    /// Creeping, not leaving a standstill: the model's vehicle turns the
    /// motor by at least one edge pitch within the standstill timeout,
    /// |vv| × 100 ms ≥ 15° (25 rpm; [`Self::edge_interval_speed`],
    /// [`Self::carry_vehicle_in_backlash`]).
    fn vehicle_creeps(&self, ar: &mut A) -> bool {
        let vehicle = ar.abs(self.x[Self::LAYOUT.v_v]);
        let timeout = ar.mpy_i32(self.c.hall_period, STANDSTILL_WINDOWS as i32);
        let travel = ar.mpy(vehicle, timeout);
        let leaving = ar.lt(travel, self.c.edge_pitch);
        !ar.branch(leaving)
    }

    /// The speed a window shows until the first Hall edge since power-up,
    /// and at it (kf5, [`Layout::first_edge_bound`]).
    ///
    /// The sensor times edges (§6.2.6: the speed is "based on timing
    /// between edges"): the first after power-up has none before it, and
    /// its sample reads 0 whatever the motor does. It says that the motor
    /// moves and has turned at most one edge pitch (15°) in the windows
    /// since power-up, nothing more: its speed is bounded as a stale
    /// window's is, by 15° over the windows before it (at least that long
    /// since power-up), and inside the bound it is no measurement. Read as
    /// 0 rpm it pulled the model's motor from 215 rpm, near the truth's
    /// 276, towards zero in the launch of traction_accel_fwd_dry; left out
    /// altogether, a slow launch's model motor, 105 rpm where the ringing
    /// shaft's is at 39 (speed_1000rpm_0kg, 290 ms after power-up), kept
    /// its lead, which the bound (9 rpm there) takes back.
    ///
    /// Before that edge, a window without one bounds the speed only once
    /// the model's motor has turned more than the pitch since power-up
    /// (θm starts at 0): the bound 15° / (n × 5 ms) is the motor's mean
    /// speed since power-up, and a motor accelerating from rest is above
    /// its mean (the 500 Nm/s launch of traction_accel_fwd_dry is at 229
    /// rpm 25 ms after power-up, 2.0 rpm·s turned, where the bound is 83).
    /// After the first edge the edges time the motor, and a stale window
    /// bounds it by the time since the last ([`Self::bounded`]).
    fn power_up_speed(
        &self,
        ar: &mut A,
        omega: A::Num<Q>,
        fresh: bool,
        stale_before: u8,
    ) -> A::Num<Q> {
        if ar.branch(fresh) {
            // an edge in the very first window: no time to bound it by
            return if ar.branch(stale_before == 0) {
                omega
            } else {
                self.bounded(ar, omega, stale_before)
            };
        }
        let turned = ar.abs(self.x[THETA_M]);
        if ar.lt(self.c.edge_pitch, turned) {
            self.bounded(ar, omega, self.stale_windows)
        } else {
            omega
        }
    }

    /// The zero-speed timeout has run out: no edge for 100 ms.
    /// Writes its frame: its states, their pending corrections, then
    /// [`MODE_FIELDS`], the stiction's ([`stiction::FIELDS`]) and
    /// [`INPUT_FIELDS`], the inputs the pipeline gave it this tick.
    #[inline(always)]
    pub fn export(&self, inputs: &KfInputs<A>, put: &mut impl FnMut(A::Value)) {
        let q = A::export::<Q>;
        self.x.iter().for_each(|&x| put(q(x)));
        self.pending.iter().for_each(|&x| put(q(x)));
        put(A::export_count(self.pending_steps as u32));
        put(A::export_count((self.mode == Mode::Backlash) as u32));
        put(A::export_count(self.mode_switches));
        put(q(self.theta_measured));
        put(q(self.theta_bl));
        self.stiction.export(self.f_stic, put);
        put(q(inputs.torque_demand));
        put(q(inputs.hall_rpm));
        put(A::export_count(inputs.hall_fresh as u32));
        put(A::export_count(self.stale_windows as u32));
        put(A::export_count(inputs.brakes as u32));
        put(A::export_count(self.braked as u32));
    }

    pub fn at_standstill(&self) -> bool {
        self.stale_windows >= STANDSTILL_WINDOWS
    }

    /// At standstill and held there: the brake switch is on, or the torque
    /// demand is within what the tyres' stationary stiction holds (6.17,
    /// 6.18: at |v_v| = 0 F_stic balances the force at the wheels up to
    /// F_stationary). Above it, brakes off, the
    /// vehicle breaks away before the first Hall edge can say so (at 5 rpm
    /// one edge takes 0.5 s), so the hold lets go at once and the filter
    /// predicts the launch, corrected against the stale-window bound,
    /// instead of holding ωm = vv = 0 until the first edge and then lagging
    /// the launch.
    fn held(&self, ar: &mut A) -> bool {
        if !ar.branch(self.at_standstill()) {
            return false;
        }
        if ar.branch(self.brakes) {
            return true;
        }
        let demand = ar.abs(self.torque);
        !ar.lt(self.stiction.stationary, demand)
    }

    /// vv = 0, and no vv correction pending: the brakes hold the wheels
    /// while the motor may still wind the shaft and the gap (see
    /// [`SwitchedKf::measure`]).
    fn hold_vehicle(&mut self, ar: &mut A) {
        let v = Self::LAYOUT.v_v;
        self.x[v] = A::zero();
        self.pending[v] = A::zero();
        ar.charge(Op::Store);
        ar.charge(Op::Store);
    }

    /// In backlash the vehicle side runs open loop (6.38): nothing the
    /// motor does reaches it, and the model's own vehicle row is all that
    /// moves vv. For kf4 and kf6 that row carries the load force F_load,
    /// an estimate that only contact corrections keep (6.62, 6.70): after a
    /// reversal, a slip or a launch it is whatever the last corrections
    /// left (kf4 restarted after the slip of reversal_50nm_neg with F_load
    /// at 16 Nm and crossed the gap 250 rpm below the truth). A braking,
    /// a road-load or a gradient change while the shaft is in the gap is
    /// no input of the model at all (the brake switch is a digital input:
    /// it says that the brakes act, not how hard). The controller's
    /// accelerometer (§5.1.5) measures exactly what that open loop lacks,
    /// the vehicle's acceleration, whatever the drivetrain does: as in
    /// §7.4.3 ("the vehicle speed comes from the accelerometer during
    /// transients"), vv in backlash is carried by it,
    /// `vv ← vv + (a·Δt − b)/5` per 1 ms step, with the bias `b` (sensor
    /// offset and gravity on a gradient) learnt against the filter in
    /// contact (`super::traction`). The vehicle-side position dv (kf6) and
    /// θdiff (kf4) keep their model rows (over a crossing of some 10 ms the
    /// difference is far below the gap).
    ///
    /// Only for the first [`ACCEL_CARRY_STEPS`] of a backlash interval: a
    /// crossing under torque lasts 10–50 ms (§6.2.4: "this only occurs for
    /// very short intervals"); a model that stays in backlash longer while
    /// the real shaft is in contact (kf6 at 5,000 rpm in sae_j227a_b, kf5
    /// in eudc_extra_urban) is a model out of step, and unbounded the carry
    /// let its vv leave the motor's: sae_j227a_b kf6 176 -> 908 rpm,
    /// mixed_10min kf4 115 -> 213. Without an accelerometer, and while
    /// the vehicle is parked at power-up and the accelerometer's bias is
    /// being learnt (`super::traction::Traction::step_speed`), (6.38) as
    /// printed.
    ///
    /// kf5 carries vv so only while its motor side is corrected in
    /// backlash, at 500 rpm and above ([`Self::correct_motor_side`]): below
    /// it a launch's shaft rattles through the gap with the body pitching
    /// (the x-axis sensor reads that share of g as acceleration,
    /// `super::traction::PITCH_Q`), and the carry moved kf5's
    /// reversal_10nm_pos 58.6 -> 78.0 rpm; kf4 and kf6, whose F_load
    /// otherwise drives the open loop, carry it at every speed.
    ///
    /// kf4 and kf6 ([`Layout::creep_edge_mean`]) carry it for as long as
    /// the interval lasts while the motor turns less than one edge pitch
    /// per window: creeping, the speed PI's 0–3 Nm rattles the shaft
    /// through the gap (city_stop_go_level at 120 rpm: the motor swings
    /// 25–190 rpm around the vehicle's 105 every 80 ms), and the model,
    /// out of phase with the real shaft, sat in its gap for 100–200 ms at
    /// a time while the real one was in contact; after the first 50 ms its
    /// vehicle row, driven by an F_load the rattle's corrections had left
    /// at 1.4–2 Nm, took vv 100 rpm below the vehicle. A creeping
    /// vehicle's speed changes little over such an interval, and what
    /// changes it the accelerometer measures (§7.4.3). Not below 25 rpm
    /// of the model's vehicle speed ([`Self::vehicle_creeps`]): leaving a
    /// standstill, the body pitches into the launch and the accelerometer
    /// reads that share of g (`super::traction::PITCH_Q`); carried on, it
    /// took kf6's ece15_urban from 81.7 to 97.1 rpm off.
    fn carry_vehicle_in_backlash(&mut self, ar: &mut A, v_before: A::Num<Q>) {
        // the layout's flag is the build's, not a run-time test
        let creeping = Self::LAYOUT.creep_carry && {
            let speed = ar.abs(self.x[Self::LAYOUT.omega_m]);
            let travel = ar.mpy(speed, self.c.hall_period);
            ar.lt(travel, self.c.edge_pitch) && self.vehicle_creeps(ar)
        };
        if !creeping && !ar.branch(self.backlash_steps < ACCEL_CARRY_STEPS) {
            return;
        }
        // kf5: only with its motor side corrected (one edge pitch per
        // window, [`Self::correct_motor_side`]); the layout's flag is the
        // build's, not a run-time test
        if Self::LAYOUT.motor_side_in_backlash {
            let speed = ar.abs(self.x[Self::LAYOUT.omega_m]);
            let travel = ar.mpy(speed, self.c.hall_period);
            let slow = ar.lt(travel, self.c.edge_pitch);
            if ar.branch(slow) {
                return;
            }
        }
        if let Some(dv) = self.vehicle_accel {
            self.x[Self::LAYOUT.v_v] = ar.add(v_before, dv);
            ar.charge(Op::Store);
        }
    }

    /// At a mode switch (kf5): the side of the gap a backlash interval
    /// leaves, and at contact whether the shaft came out on the other side
    /// under a torque demand of at least [`RING_OUT_TORQUE`] (a reversal's
    /// crossing, an impact), which starts a ring-out ([`Self::ring_out`])
    /// while the motor turns at least one edge pitch per window and an
    /// accelerometer carries the vehicle speed. A crossing at a coast's
    /// 0–4 Nm (the decelerations of the speed runs, `mixed_10min`'s gentle
    /// regeneration) lands softly and does not ring: carried, the
    /// accelerometer's bias only drifted vv (`mixed_10min` 8 -> 25 rpm there).
    ///
    /// A launch from rest is such an impact too, at any speed: the first
    /// contact since power-up or since the vehicle was held at a standstill
    /// ([`Self::from_rest`]), under the same torque. The shaft leaves the
    /// gap at 200–300 rpm of motor speed into a vehicle at rest, and the
    /// motor rings on it (traction_accel_fwd_dry: 17–392 rpm over the next
    /// 80 ms while the vehicle gains 30); the Hall edges, one per 5–10 ms,
    /// time means over that swing, and their corrections through the
    /// two-mass model's gain (6.37) dragged vv 50–70 rpm below the truth,
    /// or on ice, where the wheel starts spinning inside the ring-out
    /// before the slip can be told from the rattle (`super::traction`:
    /// the Hall speed 180 rpm ahead of the vehicle, as the dry launch's
    /// rattle is), 85 rpm above it (traction_accel_fwd_icy). The vehicle
    /// speed since rest is what the accelerometer measures (§5.1.5,
    /// §7.4.3).
    fn watch_crossing(&mut self, ar: &mut A, mode: Mode) {
        let d = self.displacement(ar);
        let negative = ar.lt(d, A::zero());
        if ar.branch(mode == Mode::Backlash) {
            self.left_negative = negative;
            self.ring_out_steps = 0;
            return;
        }
        let speed = ar.abs(self.x[Self::LAYOUT.omega_m]);
        let travel = ar.mpy(speed, self.c.hall_period);
        let slow = ar.lt(travel, self.c.edge_pitch);
        let demand = ar.abs(self.torque);
        let impact = ar.mpy_i32(A::one(), RING_OUT_TORQUE);
        let soft = ar.lt(demand, impact);
        let crossed = negative != self.left_negative;
        let reversal = crossed && !slow;
        let launch = self.from_rest;
        self.from_rest = false;
        if ar.branch((reversal || launch) && !soft && self.vehicle_accel.is_some()) {
            self.ring_out_steps = RING_OUT_DELAY + RING_OUT_STEPS;
            self.launch_ring = !reversal;
        }
    }

    /// The first [`RING_OUT_STEPS`] of contact after a reversal's crossing
    /// of the gap, or a launch's first contact from rest (kf5, see
    /// [`Self::watch_crossing`]; a launch's carry ends early where the
    /// accelerometer leads the model, [`Self::leads_model`]): the vehicle speed the filter shows is carried by
    /// the accelerometer, `vv ← vv + (a·Δt − b)/5` per 1 ms step, while the
    /// model runs on as designed with its own vehicle state
    /// (`ring_model_vv`), corrected by the Hall samples (6.37) as in any
    /// contact; at the end the model goes on from the carried speed, its
    /// shaft twist as the model left it.
    ///
    /// The crossing ends in an impact: the shaft, the tyres' torsional and
    /// longitudinal compliance (§4.5, §5.2.8) and the body ring for
    /// 100–150 ms, and under a regenerating 25 Nm the tyre force builds up
    /// behind the wheel's deceleration (the wheel, and the Hall speed, sit
    /// 80–100 rpm below the vehicle for 100 ms while the vehicle has not
    /// yet slowed: reversal_25nm_pos, reversal_25nm_three_mass). The
    /// two-mass model of (6.19) has neither the tyre's compliance nor its
    /// slip: its vehicle is the wheel, and its contact corrections drag vv
    /// after the wheel to 100 rpm below the vehicle. The vehicle's own
    /// acceleration is what the accelerometer measures (§5.1.5), whatever
    /// the wheel does: as in §7.4.3 ("the vehicle speed comes from the
    /// accelerometer during transients"), the transient after the impact
    /// is carried by it, with the bias learnt against the filter in contact
    /// (`super::traction`). A slip (`super::traction`) or a return to
    /// backlash ends it (the slip's speed or the carry of
    /// [`Self::carry_vehicle_in_backlash`] takes over from the carried vv).
    fn ring_out(&mut self, ar: &mut A, v_shown: A::Num<Q>) {
        let v = Self::LAYOUT.v_v;
        if ar.branch(self.slipping) {
            // paused: the slip's speed is shown, and the model restarts
            // from it
            self.ring_model_vv = self.x[v];
            return;
        }
        self.ring_out_steps = if ar.branch(self.mode == Mode::Backlash) {
            0
        } else {
            self.ring_out_steps - 1
        };
        self.ring_model_vv = self.x[v];
        if let Some(dv) = self.vehicle_accel {
            let carried = ar.add(v_shown, dv);
            if ar.branch(self.launch_ring) && self.leads_model(ar, carried) {
                // the model's own vv is shown and goes on
                self.ring_out_steps = 0;
                return;
            }
            self.x[v] = carried;
        }
        ar.charge(Op::Store);
        ar.charge(Op::Store);
    }

    /// A launch's carried vehicle speed leads the model's own by more than
    /// [`LAUNCH_RING_LEAD`] in the direction the torque drives
    /// ([`Self::ring_out`]). What the launch's carry corrects is a model
    /// dragged after a wheel that turns faster than the vehicle (the
    /// rattle's Hall speed, a wheel starting to spin): the vehicle is then
    /// behind the model in the torque's direction, never ahead of a model
    /// that the whole torque drives. An accelerometer ahead of it reads the
    /// body's pitch and sway with the vehicle's acceleration (§3.4, its
    /// ref. 13), with its bias not yet learnt at power-up: on the
    /// three-mass plant's 25 Nm launch it integrated to 190 rpm above the
    /// vehicle's speed in 200 ms (reversal_25nm_three_mass), and carried
    /// on, it took kf5 there from 56 to 214 rpm off.
    fn leads_model(&self, ar: &mut A, carried: A::Num<Q>) -> bool {
        let lead = ar.sub(carried, self.x[Self::LAYOUT.v_v]);
        let lead = if ar.lt(self.torque, A::zero()) {
            ar.neg(lead)
        } else {
            lead
        };
        let band = ar.mpy_i32(A::one(), LAUNCH_RING_LEAD);
        ar.lt(band, lead)
    }

    /// Traction is back (`super::traction`): vv restarts from `v`.
    pub fn restart_vehicle_speed(&mut self, ar: &mut A, v: A::Num<Q>) {
        self.x[Self::LAYOUT.v_v] = v;
        ar.charge(Op::Store);
    }

    /// After a confirmed slip (`super::traction`), unless the torque still
    /// drives the way the shaft is wound: the shaft restarts unwound, at
    /// the contact edge of the backlash on the side it was wound to
    /// (θm − dv, or θdiff + θbl, = ±α/2). Through the slip it kept
    /// the twist of the torque that spun the wheel (see
    /// `SwitchedKf::follow_slip`); a wheel that grips again has only
    /// carried its friction, and a model shaft still wound for the launch
    /// torque drove vv 250 rpm past the Hall speed after a wet launch.
    ///
    /// kf4 restarts with θdiff = 0 and θbl = ±α/2: unwound is no twist
    /// (6.69: θdiff = θm − θs − θbl is the shaft's twist, what the contact
    /// rows of (6.73) turn into torque through k_g), and in contact the
    /// backlash position rests at the edge of the gap, −α/2 ≤ θbl ≤ α/2
    /// (§4.2.4: the cogs meshed). Its θbl is computed outside the filter (§6.5.2, row 5 of
    /// (6.66)) from ωm − vv in every step the model spends in backlash, and
    /// through a slip ωm is the spinning wheel's: the model's mode flips
    /// with the damped term of (6.26), and each backlash step integrated
    /// the wheel's slip into θbl while θdiff was held
    /// (`SwitchedKf::follow_slip`). After the 2.3 s slip of
    /// reversal_50nm_neg (−50 Nm, then +50 Nm, spinning both ways) θbl stood
    /// at 10.3 rpm·s against α/2 = 1.67, and restarting θdiff as
    /// `edge − θbl` left the shaft twisted by −8.7 rpm·s: with no torque
    /// demanded the model's spring drove ωm 65 rpm per 1 ms step above the
    /// Hall speed, and the corrections (6.37) that pulled it back took vv
    /// 288 rpm below the truth and F_load to 85 Nm. F_load itself is held
    /// through the slip and kept here: it is the road's load (rolling
    /// resistance, gradient, the mass the model lacks: §4.3, §6.5), which a
    /// spinning tyre does not change.
    pub fn unwind_shaft(&mut self, ar: &mut A) {
        let l = Self::LAYOUT;
        let d = self.displacement(ar);
        let negative = ar.lt(d, A::zero());
        // a torque still driving the way the shaft is wound holds it wound
        // (a dry launch that grips again at 38 Nm): the twist kept
        let driving = if negative {
            ar.lt(self.torque, A::zero())
        } else {
            ar.lt(A::zero(), self.torque)
        };
        if ar.branch(driving) {
            return;
        }
        let edge = if negative {
            ar.neg(self.c.half_backlash)
        } else {
            self.c.half_backlash
        };
        if l.wrapping_positions {
            self.x[D_V] = ar.wrapping_sub(self.x[THETA_M], edge);
        } else {
            self.x[l.twist] = A::zero();
            self.theta_bl = edge;
            ar.charge(Op::Store);
        }
        ar.charge(Op::Store);
    }

    /// After a confirmed slip (`super::traction`): the measured position
    /// restarts from the filter's θm (kf5, kf6). Through the slip the Hall
    /// speed set ωm every 5 ms and the measured position integrated it,
    /// while θm integrated the open-loop prediction between the samples,
    /// which the wound model shaft pulls away from the Hall speed by up to
    /// 250 rpm: after a 2 s wet launch the two positions were 365 rpm·s
    /// apart, and the position innovation (6.37) of every correction after
    /// the restart dragged vv 300 rpm from the truth.
    pub fn realign_measured_position(&mut self, ar: &mut A) {
        if Self::LAYOUT.wrapping_positions {
            self.theta_measured = self.x[THETA_M];
            ar.charge(Op::Store);
        }
    }

    /// Through a slip (§7.4.2): vv is the accelerometer's, and the shaft
    /// keeps the twist it had, so the spinning motor does not wind the
    /// model's shaft up (θm − dv, or kf4's θdiff, held at its value before
    /// the step; the vehicle-side position moves with the motor's).
    ///
    /// kf5 ([`Layout::slip_carry_per_step`]): the traction detector carries
    /// the slip's speed once per 5 ms window (`v_a ← v_a + a·Δt − b`,
    /// `super::traction`), and held for the window's five steps it is up to
    /// a window's change behind the vehicle: through the 1.3 s slip of
    /// reversal_50nm_pos, decelerating at 2.2 rpm/ms, 11 rpm at the
    /// window's end. Each 1 ms step moves it on by the step's share of the
    /// window's accelerometer change, as a ring-out's carry does
    /// ([`Self::ring_out`]); the next window's `v_a` takes over from it.
    fn follow_slip(&mut self, ar: &mut A, displacement: A::Num<Q>, twist: A::Num<Q>) {
        let l = Self::LAYOUT;
        // the layout's flag is the build's, not a run-time test
        if l.slip_carry_per_step {
            if let Some(dv) = self.vehicle_accel {
                self.slip_speed = ar.add(self.slip_speed, dv);
                ar.charge(Op::Store);
            }
        }
        self.x[l.v_v] = self.slip_speed;
        self.pending[l.v_v] = A::zero();
        if l.wrapping_positions {
            self.x[D_V] = ar.wrapping_sub(self.x[THETA_M], displacement);
        } else {
            self.x[l.twist] = twist;
        }
        ar.charge(Op::Store);
        ar.charge(Op::Store);
        ar.charge(Op::Store);
    }

    /// ωm = vv = 0 and no correction pending (see [`SwitchedKf::measure`]).
    fn hold_standstill(&mut self, ar: &mut A) {
        let l = Self::LAYOUT;
        // the layout's flag is the build's, not a run-time test
        if l.ring_out_in_contact {
            self.from_rest = true;
            ar.charge(Op::Store);
        }
        self.x[l.omega_m] = A::zero();
        self.x[l.v_v] = A::zero();
        ar.charge(Op::Store);
        ar.charge(Op::Store);
        self.pending = [A::zero(); N];
        self.pending_steps = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibration::loader::{kf_constants, Source};
    use crate::cpu::Plain;
    use crate::design::calibration::Calibration;
    use crate::q::Iq;

    fn filter<const N: usize, const T: usize, const M: usize>(
        file: &str,
        layout: Layout,
    ) -> SwitchedKf<Plain, N, T, M> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        let cal = Calibration::load(&path).unwrap();
        let c = kf_constants::<Plain, N, T, M>(&Source::new(&cal), layout).unwrap();
        SwitchedKf::new(&mut Plain, c)
    }

    fn rpm(x: f64) -> Iq<Q> {
        Iq::from_f64(x).unwrap()
    }

    /// Creeping (kf4), a Hall sample after three windows without an edge
    /// is compared with the model's mean motor speed over the four
    /// windows, a rattle's 20, 180, 100 and 40 rpm: 85, not the 40 at the
    /// sample; leaving a standstill (the model's vehicle below one edge
    /// pitch in the timeout, or a launch's first 500 ms) with ωm itself.
    #[test]
    fn a_creeping_sample_is_compared_with_the_mean_over_its_windows() {
        let mut kf: Kf4<Plain> = filter("calibrations/kf4-thesis.toml", KF4);
        let omega = KF4.omega_m;
        let mean_after = |kf: &mut Kf4<Plain>, vehicle: f64, moving: u8| {
            kf.x[KF4.v_v] = rpm(vehicle);
            kf.windows_moving = moving;
            kf.edge_travel = Iq::ZERO;
            for (n, w) in [20.0, 180.0, 100.0].into_iter().enumerate() {
                kf.stale_windows = n as u8 + 1;
                kf.x[omega] = rpm(w);
                assert_eq!(
                    kf.edge_interval_speed(&mut Plain, rpm(w), false, n as u8),
                    rpm(w)
                );
            }
            kf.stale_windows = 0;
            kf.x[omega] = rpm(40.0);
            let m = kf.edge_interval_speed(&mut Plain, rpm(40.0), true, 3);
            assert_eq!(kf.edge_travel, Iq::ZERO, "the sum restarts at the edge");
            m.to_f64()
        };
        let m = mean_after(&mut kf, 105.0, LAUNCH_WINDOWS);
        assert!((m - 85.0).abs() < 0.01, "mean {m}");
        assert_eq!(mean_after(&mut kf, 10.0, LAUNCH_WINDOWS), 40.0);
        // a launch's first 500 ms: ωm
        assert_eq!(mean_after(&mut kf, 105.0, LAUNCH_WINDOWS - 10), 40.0);
        // an edge in every window: ωm
        kf.x[omega] = rpm(600.0);
        assert_eq!(
            kf.edge_interval_speed(&mut Plain, rpm(600.0), true, 0),
            rpm(600.0)
        );
    }

    /// kf5 measures its position by the Hall edges counted: a window with
    /// two edges adds two pitches to θm whatever its speed sample says (a
    /// reversal's 1271 rpm over one window is 2.5 pitches), a window with
    /// none adds nothing; without a count, and in kf6, the sample's speed
    /// times the window.
    #[test]
    fn the_measured_position_counts_the_hall_edges() {
        let mut kf: Kf5<Plain> = filter("calibrations/kf5-thesis.toml", KF5);
        let pitch = kf.c.edge_pitch;
        let window = kf.c.hall_period;
        kf.edge_seen = true;
        kf.x[KF5.omega_m] = rpm(100.0);
        kf.measure(&mut Plain, rpm(100.0), true, Some(40));
        let start = kf.theta_measured;
        kf.measure(&mut Plain, rpm(1271.0), true, Some(42));
        assert_eq!(
            kf.theta_measured,
            start.wrapping_add(pitch.mpy_i32(2).ignore_event())
        );
        let after_two = kf.theta_measured;
        kf.measure(&mut Plain, rpm(100.0), false, Some(42));
        assert_eq!(kf.theta_measured, after_two, "no edge, no travel");
        // the counter wraps: i32::MAX to i32::MIN is one edge
        kf.edge_count = Some(i32::MAX);
        kf.measure(&mut Plain, rpm(100.0), true, Some(i32::MIN));
        assert_eq!(kf.theta_measured, after_two.wrapping_add(pitch));
        // no count: the speed times the window
        let before = kf.theta_measured;
        kf.measure(&mut Plain, rpm(1271.0), true, None);
        let by_speed = rpm(1271.0).mpy(window).ignore_event();
        assert_eq!(kf.theta_measured, before.wrapping_add(by_speed));

        let mut kf6: Kf6<Plain> = filter("calibrations/kf6-thesis.toml", KF6);
        kf6.edge_seen = true;
        kf6.measure(&mut Plain, rpm(100.0), true, Some(40));
        let start = kf6.theta_measured;
        kf6.measure(&mut Plain, rpm(1271.0), true, Some(42));
        assert_eq!(
            kf6.theta_measured,
            start.wrapping_add(by_speed),
            "kf6 integrates the speed"
        );
    }

    /// Creeping (kf6), the accelerometer carries vv through a backlash
    /// interval past its first [`ACCEL_CARRY_STEPS`]; above one edge pitch
    /// per window the carry ends there as before.
    #[test]
    fn a_creeping_backlash_interval_is_carried_past_its_first_50_ms() {
        let mut kf: Kf6<Plain> = filter("calibrations/kf6-thesis.toml", KF6);
        kf.vehicle_accel = Some(rpm(0.25));
        kf.backlash_steps = ACCEL_CARRY_STEPS + 10;
        kf.x[KF6.omega_m] = rpm(120.0);
        kf.x[KF6.v_v] = rpm(90.0);
        kf.carry_vehicle_in_backlash(&mut Plain, rpm(105.0));
        assert_eq!(kf.x[KF6.v_v], rpm(105.25));
        // leaving a standstill (below 25 rpm): the first 50 ms only
        kf.x[KF6.v_v] = rpm(10.0);
        kf.carry_vehicle_in_backlash(&mut Plain, rpm(12.0));
        assert_eq!(kf.x[KF6.v_v], rpm(10.0));
        kf.x[KF6.omega_m] = rpm(1200.0);
        kf.x[KF6.v_v] = rpm(1190.0);
        kf.carry_vehicle_in_backlash(&mut Plain, rpm(1205.0));
        assert_eq!(kf.x[KF6.v_v], rpm(1190.0), "the model's row, (6.38)");
        const { assert!(!KF5.creep_carry && !KF5.creep_edge_mean, "kf5 unchanged") };
    }
}
