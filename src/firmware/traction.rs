//! Traction loss: detected from the motor speed rising faster than the
//! accelerometer says the vehicle does, and the vehicle speed carried by the
//! accelerometer while it lasts (§7.4.2, §5.1.5).
//!
//! The filters have no tyre slip in their models (6.19, 6.62, 6.70). When
//! the driven wheels spin or lock, the Hall speed is the wheels' and no
//! longer the vehicle's, and every correction (6.37) drags the vehicle speed
//! after it: on ice kf5 followed a spinning wheel to 4,400 rpm while the
//! vehicle crept at 30. The thesis' answer (§7.4.2) is to detect the motor
//! and vehicle speeds "moving apart, more than what is normally seen during
//! transients" and to switch the estimator "to open loop as soon as traction
//! is lost, so that the large change in motor speed does not wrongly correct
//! the vehicle speed estimation"; during transients its vehicle speed "comes
//! from the accelerometer" (§7.4.3, Figs. 7.15, 7.19), the x-axis
//! accelerometer on the controller's own processor (§5.1.5).
//!
//! Every 5 ms, with the Hall sample:
//!
//! - **gripping**: the accelerometer's bias against the filter's vehicle
//!   speed is learnt slowly (gravity on a gradient and the sensor's offset:
//!   `b ← b + clip(a·Δt − Δvv − b)/256`, about 1.3 s, each window's
//!   disagreement clipped to [`TractionConstants::bias_step_limit`]).
//!   Traction is lost when, over the last [`SLIP_WINDOWS`] windows in
//!   contact (and not held at a standstill), the Hall speed rose
//!   by more than [`TractionConstants::slip_rise`] beyond what the
//!   accelerometer gives (`Σ (a·Δt − b)`), away from the vehicle speed: a
//!   spinning wheel gains thousands of rpm per second, a gripping drivetrain
//!   at most its shaft oscillation. In backlash the motor is free and is not
//!   tested. A **slow slip** (a reversed wheel on ice gaining ~8 rpm per
//!   window, which the filter follows) never rises that fast; it is found
//!   by the slow test (`watch_slow`): from an anchor window the Hall speed
//!   leaves the accelerometer's `Σ (a·Δt − b)` by more than `slip_rise`
//!   within [`ANCHOR_WINDOWS`] (200 ms), away from zero, in the direction
//!   the torque drives the wheel, and ahead of the filter's vehicle speed
//!   by more than `grip_band`. That is the slip estimation of §3.9 (its
//!   ref. 76: from an accelerometer, without the vehicle speed) in its
//!   simplest form, for a single-motor vehicle with no undriven-wheel
//!   speed: only the motor can push a wheel away from the vehicle, so the
//!   torque's sign rules out a shaft rattling at a launch and a vehicle
//!   rolling down a gradient. What bounds the threshold from below is the
//!   learnt bias, which follows a change of gradient at 0.001 rpm per
//!   window per window: after the long descents of `mixed_10min` it is
//!   ~2 rpm per window stale, and with the Hall speed's jitter the
//!   drives without slip reach 173 rpm over the window (250 at half the
//!   threshold without the lead test: both found slips there);
//! - **parked at power-up** (the brake switch on, no Hall edge since
//!   power-up): the bias is the mean of the windows' accelerometer steps,
//!   the vehicle standing (`Traction::calibrate_at_power_up`), and the
//!   accelerometer carries no vehicle speed until it is released;
//! - **at rest** (the zero-speed timeout ran out, or no Hall edge since
//!   power-up: `Traction::at_rest`) the slow test anchors at a vehicle
//!   speed of zero, the one speed known exactly, and keeps that anchor
//!   through the launch's backlash and rattle for [`REST_ANCHOR_WINDOWS`]
//!   (400 ms), tested from [`SETTLE_WINDOWS`] after the first edge and
//!   with no lead on the filter required: a wheel that starts slipping at
//!   a standstill (a reversed wheel on ice) has the filter following it
//!   from the first edge (kf4 and kf6 within 30 rpm), and an anchor taken
//!   after 100 ms of contact started from a filter already 100–250 rpm
//!   off. On the corpus' drives without slip the Hall speed comes at most
//!   224 rpm beyond the accelerometer's from rest (a 10 Nm launch's
//!   rattle). A slip the fast test finds under a rest anchor starts from
//!   the accelerometer's speed since the standstill, not from the filter
//!   (which lags a launch through the backlash by ~50 rpm). The fast test
//!   also takes a window with an edge after one without, once the last
//!   [`SLIP_WINDOWS`] samples are all timed edges (after the second edge
//!   since power-up): a wheel locking at 150–300 rpm gives an edge only
//!   every other window, and demanding two in a row found the icy brake
//!   lock 55 ms late (§6.2.5: the speed is the edge timing's). For the
//!   first [`ANCHOR_WINDOWS`] under a rest anchor the motor's travel since
//!   the standstill (the edges' Hall speed times the windows each was
//!   timed over) is also held against the vehicle's from the
//!   accelerometer: without slip it leads by at most the backlash gap and
//!   the twist the torque winds up (`Traction::watch_rest_lead`), a test
//!   on position that the rattle's speed swings do not reach;
//! - **slipping**: the vehicle speed is the filter's from before the
//!   windows that detected it, carried on by the accelerometer,
//!   `v_a ← v_a + a·Δt − b`, through a confirmed slip with `a·Δt` less its
//!   pitch share ([`PITCH_Q`]); the filter runs open loop on the motor side
//!   (see `SwitchedKf::measure`). For its first [`CONFIRM_WINDOWS`]
//!   (100 ms) a slip is tentative: traction is back when for
//!   [`SLIP_WINDOWS`] windows the Hall speed has not been ahead of `v_a`
//!   (in the direction the slip went) by more than
//!   [`TractionConstants::grip_band`], and the filter restarts from `v_a`
//!   (a shaft still swinging after a reversal or a rattling launch is found
//!   as a slip for up to 65 ms in the corpus, and ends so). For
//!   [`CONFIRM_WINDOWS`] after such an end the accelerometer carries `v_a`
//!   on, and a Hall speed beyond it by more than `slip_rise` one way for
//!   [`SLIP_WINDOWS`] edge windows is a slip from `v_a` (`watch_after`:
//!   the regenerative brake after a reversal locking the wheel that the
//!   backlash crossing threw forward, which the filter restarted in would
//!   follow down below the fast test's rise). A confirmed
//!   slip ends only when the wheel also moves as the vehicle does (its
//!   rise over [`SLIP_WINDOWS`] within the grip band of the
//!   accelerometer's): a wheel that a reversed torque swings back through
//!   `v_a` is not gripping, and one beyond `v_a` the other way by more than
//!   `slip_rise` is a slip that way. Within the band both ways, the filter
//!   restarts from `v_a`; behind it but steady for [`CONFIRM_WINDOWS`], the
//!   accelerometer has drifted and it restarts from the Hall speed; either
//!   way its shaft restarts unwound (`SwitchedKf::unwind_shaft`), since a
//!   slipping tyre carried only its friction, its ωm is the Hall sample of
//!   that window with no correction, and its measured position restarts
//!   from θm (`SwitchedKf::realign_measured_position`; `Pipeline::slow`).
//!   After
//!   [`TractionConstants::max_slip_windows`] the slip is no longer believed
//!   (an accelerometer integrated open loop drifts) and the filter restarts
//!   from the Hall speed.
//!
//! Only windows with a Hall edge in each of the last [`FRESH_WINDOWS`], or
//! with an edge once the last [`SLIP_WINDOWS`] samples are all timed, are
//! tested: the first edge after power-up has no edge before it and reads
//! 0, and the second jumps from it to the edge timing's speed, which is no
//! slip. The slow test anchors only after
//! [`SETTLE_WINDOWS`] (100 ms) in contact and not held, or at rest.
//!
//! Without an accelerometer (a field log that has none) nothing is detected
//! and the filters behave as before.
//!
//! The thresholds (`design::build::firmware_choices`) were chosen on the
//! corpus' slip and reversal recordings. What stays beyond it: the
//! position test's gap and twist ([`REST_GAP`], [`REST_TWIST_X4`]) are the
//! thesis vehicle's, constants, not designed from its calibration; at
//! 50 Nm its bound (4917 rpm·window) is far above what a launch's slip
//! reaches in 200 ms, so those are still left to the fast test (a
//! 50 Nm launch from rest on ice, traction_accel_rev_icy, is found 20 ms
//! after the wheel starts spinning; kf5 shows the accelerometer's speed
//! through that launch's ring-out, `SwitchedKf::watch_crossing`, and is
//! 37 rpm off there, where the filter it carries had followed the wheel
//! to 81); the accelerometer's pitch share is a
//! constant for the thesis vehicle,
//! not designed from its suspension; and kf4 and kf6 restart with the load
//! force the slip left stale (their vehicle speed in the backlash that
//! follows is the accelerometer's, `SwitchedKf::carry_vehicle_in_backlash`,
//! which took kf4's reversal_50nm_neg from 251 to 114 rpm, but F_load
//! itself is not re-estimated).

use super::block::{Block, Constant};
use super::frame::Field;
use super::kf::Q;
use crate::cpu::{Arith, BlockId, Op, Task};
use crate::q::{Iq, QFormat};

const KQ: QFormat = Iq::<Q>::FORMAT;

/// [`TractionConstants::accel_step`].
pub const ACCEL_STEP: Constant =
    Constant::scalar("traction.accel_step_rpm", KQ, "§5.1.5, (6.34) × 5 ms");
/// [`TractionConstants::slip_rise`].
pub const SLIP_RISE: Constant = Constant::scalar("traction.slip_rise_rpm", KQ, "§7.4.2");
/// [`TractionConstants::grip_band`].
pub const GRIP_BAND: Constant = Constant::scalar("traction.grip_band_rpm", KQ, "§7.4.2");
/// [`TractionConstants::bias_rate`].
pub const BIAS_RATE: Constant = Constant::scalar("traction.bias_rate", KQ, "§5.1.5");
/// [`TractionConstants::bias_step_limit`].
pub const BIAS_STEP_LIMIT: Constant =
    Constant::scalar("traction.bias_step_limit_rpm", KQ, "§5.1.5");
/// [`TractionConstants::max_slip_windows`].
pub const MAX_SLIP_WINDOWS: Constant = Constant::count("traction.max_slip_windows", "§7.4.2");

/// The ledger block of the detector.
pub const LEDGER: &str = "traction";

/// Its frame fields, after the KF's and any mass estimation's.
pub const FIELDS: &[Field] = &[
    Field::q(
        "accel",
        Q,
        "m/s²",
        "latest accelerometer sample (0 without an accelerometer)",
    ),
    Field::flag(
        "slipping",
        "traction lost: the filter runs open loop, vv from the accelerometer (§7.4.2)",
    ),
    Field::q(
        "v_accel",
        Q,
        "rpm",
        "the vehicle speed the accelerometer carries through a slip",
    ),
    Field::q(
        "accel_bias",
        Q,
        "rpm",
        "the accelerometer's learnt bias, per 5 ms window",
    ),
    Field::count("slip_windows", "5 ms windows of the present slip"),
];

/// The traction-loss detector (§7.4.2), every 5 ms before the correction.
pub const BLOCK: Block = Block {
    name: "traction",
    doc: "traction-loss detector and accelerometer vehicle speed (§7.4.2, §5.1.5)",
    rates: &[Task::Slow],
    ledger: &[LEDGER],
    constants: &[
        ACCEL_STEP,
        SLIP_RISE,
        GRIP_BAND,
        BIAS_RATE,
        BIAS_STEP_LIMIT,
        MAX_SLIP_WINDOWS,
    ],
    fields: &[FIELDS],
    parts: &[],
};

/// Windows the detector looks back over, and the windows in the grip band
/// that end a slip: 4 × 5 ms.
pub const SLIP_WINDOWS: usize = 4;

/// Windows in a row with a Hall edge before a rise is tested: the speed of
/// the first edge after a standstill is a jump from zero, no slip.
pub const FRESH_WINDOWS: u8 = 2;

/// Windows of contact (not held) before the slow test anchors: the first
/// 100 ms after a backlash crossing or a launch rattle the motor is still
/// swinging on the shaft, which is no slip.
pub const SETTLE_WINDOWS: u8 = 20;

/// The longest the slow test integrates before it anchors anew, windows
/// (200 ms): long enough for a slip of ~1 rpm per ms to exceed its
/// threshold, short enough that the accelerometer's error stays small.
pub const ANCHOR_WINDOWS: u8 = 40;

/// The longest the slow test integrates from an anchor at rest, windows
/// (400 ms): a wheel that starts slipping at a standstill (a reversed
/// wheel on ice gaining ~7 rpm per window from the first Hall edge) has
/// the filter following it from the start, and only the vehicle speed of
/// the standstill, zero, is known good; the accelerometer's error over
/// 400 ms with the bias learnt at rest is a few rpm.
pub const REST_ANCHOR_WINDOWS: u8 = 80;

/// The motor's largest lead in position over the vehicle's from a
/// standstill without slip, less the shaft's twist, rpm·window (1° at the
/// motor is 33.3 rpm for one 5 ms window): the backlash gap, 20° at the
/// motor (Table 5.2), across it from either side, and one Hall edge pitch,
/// 15° (§6.2.5), for the edge timing ([`Traction::watch_rest_lead`]).
pub const REST_GAP: i32 = 1167;

/// The shaft's and tyres' twist per 0.01 Nm of motor torque, ×4, rpm·window:
/// n²(1/k_g + 1/k_w) = 1.17°/Nm at the motor (Table 5.2: n 12.28, k_g
/// 9100, k_w 40000 Nm/rad), twice for the overshoot of a rattle, is
/// 0.78 rpm·window per 0.01 Nm; 3/4 here.
pub const REST_TWIST_X4: i32 = 3;

/// The rest lead's clip, rpm·window: far beyond any bound (50 Nm: 4917),
/// inside the format's ±8192.
pub const REST_LEAD_LIMIT: i32 = 6000;

/// The accelerometer's pitch gain, 2^(PITCH_Q − 30) = 1/16: the body
/// pitches with the longitudinal acceleration, and the x-axis sensor tilted
/// with it reads that share of g as acceleration too (§3.4, its ref. 13: an
/// accelerometer "calibrated and compensated for changes in vehicle pitch
/// when accelerating or braking" integrates to the vehicle speed). On the
/// corpus' confirmed slips (the thesis vehicle, 0–20 kg payload) the
/// accelerometer's integral gained 4.1–6.2 % of the true speed change
/// (median 5.4 %); its steps are scaled by 1 − 1/16 through a confirmed
/// slip. A tentative slip is too short for it to matter.
pub const PITCH_Q: u32 = 26;

/// Windows of the power-up standstill whose mean is the accelerometer's
/// bias (1.28 s, the ordinary learning's time constant, 1/256 per window;
/// [`Traction::calibrate_at_power_up`]): beyond it the ordinary learning
/// goes on, and the sum stays far inside its format (±8192 rpm, at most
/// 256 × 2.8 rpm per window on a 10 % gradient).
pub const POWER_UP_WINDOWS: u16 = 256;

/// Windows after which a slip is confirmed (100 ms): before, it ends as
/// soon as the Hall speed is back in the grip band (a shaft still swinging
/// after a reversal or a launch is found as a slip for up to 65 ms in the
/// corpus); after, it ends only when the wheel also moves as the vehicle
/// does, and a wheel beyond the vehicle the other way is a slip that way.
pub const CONFIRM_WINDOWS: u8 = 20;

/// The detector's constants, firmware units.
#[derive(Debug, Clone, PartialEq)]
pub struct TractionConstants<A: Arith> {
    /// Motor rpm per 5 ms window per m/s² of vehicle acceleration (the
    /// gearing and tyre radius × 5 ms): an accelerometer sample as a speed
    /// step.
    pub accel_step: A::Num<Q>,
    /// Hall speed rise over [`SLIP_WINDOWS`] windows beyond the
    /// accelerometer's that means traction is lost, rpm.
    pub slip_rise: A::Num<Q>,
    /// Hall speed within this of the accelerometer's vehicle speed is
    /// traction regained, rpm.
    pub grip_band: A::Num<Q>,
    /// The bias learning rate per window, 1/256.
    pub bias_rate: A::Num<Q>,
    /// The most one window's disagreement teaches the bias, rpm per window
    /// (a launch or a slip's first windows disagree by far more than any
    /// offset or gradient: clipped, they move the bias by little).
    pub bias_step_limit: A::Num<Q>,
    /// The longest slip believed, windows.
    pub max_slip_windows: u16,
}

/// The detector and the accelerometer's vehicle speed.
#[derive(Debug, Clone, PartialEq)]
pub struct Traction<A: Arith> {
    pub c: TractionConstants<A>,
    /// The last [`SLIP_WINDOWS`] + 1 Hall samples, oldest first.
    hall: [A::Num<Q>; SLIP_WINDOWS + 1],
    /// The filter's vehicle speed at those samples.
    v_v: [A::Num<Q>; SLIP_WINDOWS + 1],
    /// The accelerometer's speed steps of those windows.
    steps: [A::Num<Q>; SLIP_WINDOWS + 1],
    /// The accelerometer's bias, rpm per window.
    pub bias: A::Num<Q>,
    /// The vehicle speed the accelerometer carries through a slip, motor
    /// rpm.
    pub v_accel: A::Num<Q>,
    pub slipping: bool,
    /// Windows in the present slip (saturating).
    pub slip_windows: u16,
    /// Consecutive windows of the present slip within the grip band.
    gripping: u8,
    /// The slip's direction: the Hall speed ran ahead of the vehicle's
    /// upwards (a spinning wheel driving forwards, or braking in reverse).
    upwards: bool,
    /// Consecutive windows with a Hall edge (saturating).
    fresh_windows: u8,
    /// Consecutive windows without a Hall edge (saturating), and the
    /// windows the present edge's speed was timed over (that run and its
    /// own window; 0 without an edge): `hall × edge_span` is the motor's
    /// travel since the edge before, about `edges × 15°`.
    stale_run: u8,
    edge_span: u8,
    /// Hall edges since power-up, counted to 2 (the first edge's sample is
    /// 0: the sensor times an edge against the one before it).
    edges: u8,
    /// Windows since the second Hall edge after power-up (saturating): the
    /// Hall samples of the last [`SLIP_WINDOWS`] are all timed edges or
    /// their bounds ([`Traction::watch`]).
    timed_windows: u8,
    /// Consecutive windows in contact and not held (saturating).
    contact_windows: u8,
    /// The slow test has an anchor: the Hall speed and the filter's vehicle
    /// speed of a window, and the accelerometer's speed change since.
    anchored: bool,
    anchor_hall: A::Num<Q>,
    anchor_v_v: A::Num<Q>,
    /// `Σ (a·Δt − b)` since the anchor, rpm.
    drift: A::Num<Q>,
    /// Windows since the anchor.
    anchor_windows: u8,
    /// The anchor is the last window at rest (see [`Traction::at_rest`]).
    rest_anchor: bool,
    /// `Σ (hall − Σ (a·Δt − b))` since the rest anchor, rpm·window: the
    /// motor's lead in position over the vehicle's as the accelerometer
    /// gives it ([`Traction::watch_rest_lead`]), within ±[`REST_LEAD_LIMIT`].
    rest_lead: A::Num<Q>,
    /// A Hall edge has come since power-up.
    moved: bool,
    /// The brake switch, an input set by the pipeline every 5 ms.
    pub brakes: bool,
    /// Parked at power-up: no Hall edge yet and the brake switch on
    /// ([`Traction::calibrate_at_power_up`]).
    parked: bool,
    /// The power-up standstill's calibration ([`Traction::calibrate_at_power_up`]):
    /// the sum of its windows' accelerometer steps, and their number.
    power_up_sum: A::Num<Q>,
    power_up_windows: u16,
    /// Consecutive tested windows beyond the slow test's threshold.
    beyond_windows: u8,
    /// Windows left after a tentative slip's end in which the
    /// accelerometer's vehicle speed `v_after` is carried on.
    after_windows: u8,
    v_after: A::Num<Q>,
    /// Consecutive windows since with the Hall speed beyond `v_after` by
    /// more than `slip_rise`, one way.
    after_beyond: u8,
    after_upwards: bool,
    block: BlockId,
}

/// What a window ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TractionOutcome<N> {
    Nothing,
    /// Traction is back: the filter restarts from this vehicle speed.
    Regained(N),
}

impl<A: Arith> Traction<A> {
    pub fn new(ar: &mut A, c: TractionConstants<A>) -> Self {
        Traction {
            c,
            hall: [A::zero(); SLIP_WINDOWS + 1],
            v_v: [A::zero(); SLIP_WINDOWS + 1],
            steps: [A::zero(); SLIP_WINDOWS + 1],
            bias: A::zero(),
            v_accel: A::zero(),
            slipping: false,
            slip_windows: 0,
            gripping: 0,
            upwards: false,
            fresh_windows: 0,
            stale_run: 0,
            edge_span: 0,
            edges: 0,
            timed_windows: 0,
            contact_windows: 0,
            anchored: false,
            anchor_hall: A::zero(),
            anchor_v_v: A::zero(),
            drift: A::zero(),
            anchor_windows: 0,
            rest_anchor: false,
            rest_lead: A::zero(),
            moved: false,
            brakes: false,
            parked: false,
            power_up_sum: A::zero(),
            power_up_windows: 0,
            beyond_windows: 0,
            after_windows: 0,
            v_after: A::zero(),
            after_beyond: 0,
            after_upwards: false,
            block: ar.register_block(LEDGER),
        }
    }

    /// The accelerometer's vehicle speed change per 1 ms step, motor rpm:
    /// `(a·Δt − b) / 5` with the learnt bias (`SwitchedKf::vehicle_accel`);
    /// `None` without an accelerometer.
    pub fn step_speed(
        &self,
        ar: &mut A,
        accel: Option<A::Num<Q>>,
        one_fifth: A::Num<Q>,
    ) -> Option<A::Num<Q>> {
        let accel = accel?;
        // parked at power-up the vehicle stands and the bias is still
        // being learnt ([`Traction::calibrate_at_power_up`])
        if ar.branch(self.parked) {
            return None;
        }
        Some(ar.block(self.block, |ar| {
            let step = ar.mpy(accel, self.c.accel_step);
            let s = ar.sub(step, self.bias);
            ar.mpy(s, one_fifth)
        }))
    }

    /// The present (or last) slip lasted [`CONFIRM_WINDOWS`]: confirmed.
    pub fn confirmed(&self) -> bool {
        self.slip_windows >= CONFIRM_WINDOWS as u16
    }

    /// Writes its [`FIELDS`], `accel` the latest accelerometer sample.
    #[inline(always)]
    pub fn export(&self, accel: Option<A::Num<Q>>, put: &mut impl FnMut(A::Value)) {
        put(A::export::<Q>(accel.unwrap_or(A::zero())));
        put(A::export_count(self.slipping as u32));
        put(A::export::<Q>(self.v_accel));
        put(A::export::<Q>(self.bias));
        put(A::export_count(self.slip_windows as u32));
    }

    /// The 5 ms step: the Hall sample (`fresh`: an edge in its window), the
    /// filter's vehicle speed before its correction, the accelerometer
    /// sample (m/s², `None` without an accelerometer), whether the filter
    /// is in contact and not held at a standstill, and the torque demand
    /// (0.01 Nm at the motor).
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        ar: &mut A,
        hall: A::Num<Q>,
        fresh: bool,
        v_v: A::Num<Q>,
        accel: Option<A::Num<Q>>,
        contact: bool,
        torque: A::Num<Q>,
    ) -> TractionOutcome<A::Num<Q>> {
        let Some(accel) = accel else {
            return TractionOutcome::Nothing;
        };
        ar.block(self.block, |ar| {
            if ar.branch(!fresh && !self.moved) {
                // no edge since power-up: at rest, as the filter starts
                self.anchor_at_rest(ar);
            }
            self.moved |= fresh;
            if ar.branch(self.edges < 2) {
                self.edges += fresh as u8;
            } else {
                self.timed_windows = self.timed_windows.saturating_add(1);
            }
            self.fresh_windows = if ar.branch(fresh) {
                self.fresh_windows.saturating_add(1)
            } else {
                0
            };
            (self.edge_span, self.stale_run) = if fresh {
                (self.stale_run.saturating_add(1), 0)
            } else {
                (0, self.stale_run.saturating_add(1))
            };
            ar.charge(Op::Store);
            let step = ar.mpy(accel, self.c.accel_step);
            // each window's value one place down, the newest set below (a
            // copy of a few words: `rotate_left` was a memmove call each)
            self.hall.copy_within(1.., 0);
            self.v_v.copy_within(1.., 0);
            self.steps.copy_within(1.., 0);
            self.hall[SLIP_WINDOWS] = hall;
            self.v_v[SLIP_WINDOWS] = v_v;
            self.steps[SLIP_WINDOWS] = step;
            for _ in 0..3 {
                ar.charge(Op::Store);
            }
            self.contact_windows = if ar.branch(contact) {
                self.contact_windows.saturating_add(1)
            } else {
                0
            };
            self.parked = !self.moved && self.brakes;
            if ar.branch(self.parked) {
                self.calibrate_at_power_up(ar, step);
                return TractionOutcome::Nothing;
            }
            if ar.branch(self.slipping) {
                self.anchored = false;
                self.carry(ar, hall, step)
            } else {
                // a window with an edge after a stale one is tested too
                // once every sample of the span is timed: a wheel locking
                // at 150–300 rpm gives an edge every other window
                // (traction_brake_fwd_icy: found at frame 1305, 55 ms after
                // the motor had reversed, instead of 1250)
                let timed = self.timed_windows as usize > SLIP_WINDOWS;
                let tested = contact && fresh && (self.fresh_windows >= FRESH_WINDOWS || timed);
                self.watch(ar, step, tested);
                if ar.branch(!self.slipping && self.after_windows > 0) {
                    self.watch_after(ar, hall, step, fresh);
                }
                if !ar.branch(self.slipping) {
                    self.watch_slow(ar, step, fresh, torque);
                }
                TractionOutcome::Nothing
            }
        })
    }

    /// Parked at power-up (the brake switch on and no Hall edge since
    /// power-up): the vehicle stands, so every window's accelerometer step
    /// `a·Δt` is bias alone (the sensor's offset, gravity on a parked
    /// gradient and the body's pitch, §5.1.5), and the bias is their mean,
    /// `b = Σ a·Δt / n`, over the first [`POWER_UP_WINDOWS`] (then the
    /// ordinary slow learning of [`Traction::watch`] against the filter,
    /// held at zero by the zero-speed timeout). This is the zero-velocity
    /// calibration a production firmware runs at key-on; while it runs
    /// the accelerometer carries no vehicle speed ([`Traction::step_speed`]
    /// gives `None`, and `SwitchedKf::carry_vehicle_in_backlash` leaves vv
    /// to the model as (6.38) prints): carried with the bias still at
    /// zero, it integrated the standstill's sensor noise into vv (kf4 and
    /// kf6 on locked_75pct and locked_100pct: 5.7–7.2 rpm off a vehicle
    /// held by its brakes, at frame 94).
    ///
    /// Only with the brake switch on: a power-up without it may be a
    /// launch, which the first Hall edge says only 5–300 ms later (the
    /// corpus' launches from t = 0), and a bias learnt from its first
    /// windows is the launch's acceleration: calibrating and withholding
    /// the carry until the first edge whatever the brakes, measured with
    /// `tools/issue12_table.py`, took reversal_50nm_neg kf5 62 -> 107 rpm
    /// (one window before its first edge) and coastdown kf4 45 -> 74 (its
    /// first edge at 90 ms, the launch carried in the gap).
    fn calibrate_at_power_up(&mut self, ar: &mut A, step: A::Num<Q>) {
        if ar.branch(self.power_up_windows >= POWER_UP_WINDOWS) {
            self.watch(ar, step, false);
            return;
        }
        self.power_up_windows += 1;
        self.power_up_sum = ar.add(self.power_up_sum, step);
        let n = ar.mpy_i32(A::one(), self.power_up_windows as i32);
        self.bias = ar.div(self.power_up_sum, n);
        ar.charge(Op::Store);
        ar.charge(Op::Store);
    }

    /// Gripping: learn the bias, and (`tested`) test the last windows for
    /// a slip.
    fn watch(&mut self, ar: &mut A, step: A::Num<Q>, tested: bool) {
        let w = SLIP_WINDOWS;
        let dv = ar.sub(self.v_v[w], self.v_v[w - 1]);
        let seen = ar.sub(step, dv);
        let off = ar.sub(seen, self.bias);
        let off = self.clipped(ar, off);
        let learn = ar.mpy(off, self.c.bias_rate);
        self.bias = ar.add(self.bias, learn);
        ar.charge(Op::Store);
        if !ar.branch(tested) {
            return;
        }
        let (excess, accel_rise) = self.rise_beyond_accel(ar);
        let apart = ar.sub(self.hall[w], self.v_v[w]);
        let upwards = ar.lt(A::zero(), excess);
        let away = upwards == ar.lt(A::zero(), apart);
        let magnitude = ar.abs(excess);
        let beyond = ar.lt(self.c.slip_rise, magnitude);
        if ar.branch(away && beyond) {
            // from a rest anchor the accelerometer's speed since the
            // standstill is the start (the filter lags a launch through
            // the backlash by ~50 rpm, and a slip that starts from it is
            // carried from that lag: traction_accel_fwd_dry 78 -> 72 rpm
            // with the start taken at once, not at confirmation)
            let v = if ar.branch(self.anchored && self.rest_anchor) {
                let s = ar.sub(step, self.bias);
                ar.add(self.drift, s)
            } else {
                ar.add(self.v_v[0], accel_rise)
            };
            self.begin_slip(ar, upwards, v);
            ar.charge(Op::Store);
        }
    }

    /// The Hall speed's rise over the last [`SLIP_WINDOWS`] beyond the
    /// accelerometer's `Σ (a·Δt − b)`, and that sum.
    fn rise_beyond_accel(&self, ar: &mut A) -> (A::Num<Q>, A::Num<Q>) {
        let w = SLIP_WINDOWS;
        let mut accel_rise = A::zero();
        for &s in &self.steps[1..] {
            let s = ar.sub(s, self.bias);
            accel_rise = ar.add(accel_rise, s);
        }
        let motor_rise = ar.sub(self.hall[w], self.hall[0]);
        (ar.sub(motor_rise, accel_rise), accel_rise)
    }

    /// Traction lost: the filter goes open loop, the vehicle speed `v`
    /// carried on by the accelerometer from here.
    fn begin_slip(&mut self, ar: &mut A, upwards: bool, v: A::Num<Q>) {
        self.slipping = true;
        self.slip_windows = 0;
        self.after_windows = 0;
        self.gripping = 0;
        self.upwards = upwards;
        self.anchored = false;
        self.v_accel = v;
        ar.charge(Op::Store);
    }

    /// After a tentative slip's end: a wheel that the torque swung back
    /// through the vehicle's speed and on beyond it (a regenerative brake
    /// after a reversal locking the wheel that the reversal's backlash
    /// crossing had thrown forward) is slipping the other way even though
    /// it crossed the grip band; the filter restarted in it follows the
    /// wheel down at 6 rpm per ms, below the fast test's rise. For
    /// [`CONFIRM_WINDOWS`] the accelerometer carries the vehicle speed on
    /// from the restart, and a Hall speed beyond it by more than
    /// [`TractionConstants::slip_rise`] one way for [`SLIP_WINDOWS`] edge
    /// windows in a row is a slip, carried from that speed (§7.4.2). A
    /// shaft still swinging after a reversal comes back within 20 ms (in
    /// the corpus at most 228 rpm beyond it, for 15 ms).
    fn watch_after(&mut self, ar: &mut A, hall: A::Num<Q>, step: A::Num<Q>, fresh: bool) {
        self.after_windows -= 1;
        let s = ar.sub(step, self.bias);
        self.v_after = ar.add(self.v_after, s);
        ar.charge(Op::Store);
        if !ar.branch(fresh) {
            return;
        }
        let apart = ar.sub(hall, self.v_after);
        let upwards = ar.lt(A::zero(), apart);
        let magnitude = ar.abs(apart);
        let beyond = ar.lt(self.c.slip_rise, magnitude);
        self.after_beyond = if !beyond {
            0
        } else if self.after_beyond > 0 && upwards != self.after_upwards {
            1
        } else {
            self.after_beyond + 1
        };
        self.after_upwards = upwards;
        if ar.branch(self.after_beyond as usize >= SLIP_WINDOWS) {
            self.after_windows = 0;
            let v = self.v_after;
            self.begin_slip(ar, upwards, v);
        }
    }

    /// The slow test: a wheel that the motor drives away from the vehicle
    /// a little at a time (a reversed wheel on ice gaining ~8 rpm per
    /// window, which the filter follows) never rises by
    /// [`TractionConstants::slip_rise`] within [`SLIP_WINDOWS`], but over
    /// up to [`ANCHOR_WINDOWS`] its Hall speed leaves the accelerometer's
    /// `Σ (a·Δt − b)` from an anchor window by more than it, and leads the
    /// filter's vehicle speed by more than [`TractionConstants::grip_band`].
    /// Only a wheel spinning away from zero in the direction the torque
    /// drives it is tested: the motor cannot push a gripping drivetrain
    /// faster than the vehicle accelerates. Anchored only after
    /// [`SETTLE_WINDOWS`] in contact and [`FRESH_WINDOWS`] with an edge;
    /// tested only on windows with an edge; the anchor dropped when the
    /// filter leaves contact or is held.
    fn watch_slow(&mut self, ar: &mut A, step: A::Num<Q>, fresh: bool, torque: A::Num<Q>) {
        let w = SLIP_WINDOWS;
        let hall = self.hall[w];
        // an anchor at rest is kept through the launch's backlash and
        // rattle: the accelerometer integrates the vehicle's speed from
        // zero whatever the drivetrain does
        let rest = self.anchored && self.rest_anchor;
        if !ar.branch(self.contact_windows > 0 || rest) {
            self.anchored = false;
            return;
        }
        if !ar.branch(self.anchored) {
            let settled = self.contact_windows >= SETTLE_WINDOWS;
            if ar.branch(settled && self.fresh_windows >= FRESH_WINDOWS) {
                self.anchor(ar);
            }
            return;
        }
        let s = ar.sub(step, self.bias);
        self.drift = ar.add(self.drift, s);
        ar.charge(Op::Store);
        self.anchor_windows = self.anchor_windows.saturating_add(1);
        let early = self.anchor_windows <= ANCHOR_WINDOWS;
        if ar.branch(rest && early) && self.watch_rest_lead(ar, hall, torque) {
            return;
        }
        // from rest, tested only in contact [`SETTLE_WINDOWS`] after the
        // first edge: the launch's rattle is no slip
        let testable = !rest || (self.contact_windows > 0 && self.anchor_windows >= SETTLE_WINDOWS);
        if !ar.branch(fresh && testable) {
            if ar.branch(rest) {
                self.expire_rest_anchor(ar);
            }
            return;
        }
        let positive = ar.lt(A::zero(), hall);
        // from rest every direction is away from zero
        let same_sign = rest || positive == ar.lt(A::zero(), self.anchor_hall);
        let driven = if positive {
            ar.lt(A::zero(), torque)
        } else {
            ar.lt(torque, A::zero())
        };
        let moved = ar.sub(hall, self.anchor_hall);
        let rise = ar.sub(moved, self.drift);
        let away = if positive { rise } else { ar.neg(rise) };
        let beyond = ar.lt(self.c.slip_rise, away);
        let lead = ar.sub(hall, self.v_v[w]);
        let lead = if positive { lead } else { ar.neg(lead) };
        // from rest the accelerometer's speed is the reference, whatever
        // the filter does: kf4 and kf6 follow a slow slip within 30 rpm
        let ahead = rest || ar.lt(self.c.grip_band, lead);
        // twice in a row: one window's Hall jitter is no slip (the f64 twin
        // of kf5 found one in mixed_10min on a single window)
        self.beyond_windows = if same_sign && driven && beyond && ahead {
            self.beyond_windows + 1
        } else {
            0
        };
        if ar.branch(self.beyond_windows >= 2) {
            let v = ar.add(self.anchor_v_v, self.drift);
            self.begin_slip(ar, positive, v);
        } else if ar.branch(rest) {
            self.expire_rest_anchor(ar);
        } else if ar.branch(self.anchor_windows >= ANCHOR_WINDOWS) {
            self.anchor(ar);
        }
    }

    /// The position test from rest: from a standstill the motor can lead
    /// the vehicle in position by no more than the backlash gap and the
    /// twist of the shaft and tyres the torque winds up (§5.3.2, eqs.
    /// 6.23–6.26: θm − dv = θbl + θdiff), whatever the rattle does to its
    /// speed; beyond it the wheel has turned on the road. The vehicle's
    /// position is the accelerometer's speed since the standstill summed
    /// (`drift`), the motor's the Hall speed summed: a slip from a
    /// standstill on ice that the Hall speed's swings (±100 rpm on the
    /// rattling shaft) hide from the slow test for 300 ms leads by 130 rpm
    /// on average from the first edge, and is found here in ~100 ms
    /// (traction_brake_rev_icy: at frame 315 by the slow test, with kf5
    /// 161 rpm off). Tested in the direction the torque drives only (a
    /// vehicle rolling down a gradient is no slip), every window under a
    /// rest anchor, in backlash too (its motor is still inside the gap),
    /// for its first [`ANCHOR_WINDOWS`] (200 ms): the accelerometer's speed
    /// error grows with time and its position error with the square (the
    /// corpus' launches without slip reached the bound 270–375 ms after
    /// their rest anchor: speed_5000rpm_0kg, ece15_urban, creep_hall_gaps;
    /// the icy slip 170 ms after it).
    /// The bound ([`REST_GAP`] + [`REST_TWIST_X4`]·|torque|/4) is the thesis
    /// vehicle's; the summed Hall speed lags the edges (the first edge
    /// reads 0, a stale window only a bound), which errs on the side of no
    /// slip. True when a slip began.
    fn watch_rest_lead(&mut self, ar: &mut A, hall: A::Num<Q>, torque: A::Num<Q>) -> bool {
        // the motor's travel is the edges' (the Hall speed times the
        // windows it was timed over), not the stale windows' bounds: at a
        // creep those hold the last edge's speed for up to 100 ms
        let travel = ar.mpy_i32(hall, self.edge_span as i32);
        let d = ar.sub(travel, self.drift);
        let lead = ar.add(self.rest_lead, d);
        let limit = ar.mpy_i32(A::one(), REST_LEAD_LIMIT);
        let floor = ar.neg(limit);
        self.rest_lead = if ar.lt(limit, lead) {
            limit
        } else if ar.lt(lead, floor) {
            floor
        } else {
            lead
        };
        ar.charge(Op::Store);
        let positive = ar.lt(A::zero(), self.rest_lead);
        let driven = if positive {
            ar.lt(A::zero(), torque)
        } else {
            ar.lt(torque, A::zero())
        };
        let gap = ar.mpy_i32(A::one(), REST_GAP);
        // REST_TWIST_X4/4 in Q30 (|torque| reaches 5000: times 3 first
        // would wrap)
        let twist = ar.mpy_i32(A::one::<28>(), REST_TWIST_X4);
        let wound = ar.abs(torque);
        let wound = ar.mpy_iqx::<Q, 30, Q>(wound, A::reinterpret::<28, 30>(twist));
        let bound = ar.add(gap, wound);
        let magnitude = ar.abs(self.rest_lead);
        let beyond = ar.lt(bound, magnitude);
        // and the wheel ahead of the vehicle now, beyond twice the grip
        // band, on a window with an edge (a launch's creep whose edge
        // timing over-reads the travel is at the vehicle's speed)
        let apart = ar.sub(hall, self.drift);
        let apart = if positive { apart } else { ar.neg(apart) };
        let band = ar.mpy_i32(self.c.grip_band, 2);
        let ahead = self.edge_span > 0 && ar.lt(band, apart);
        if !ar.branch(driven && beyond && ahead) {
            return false;
        }
        let v = ar.add(self.anchor_v_v, self.drift);
        self.begin_slip(ar, positive, v);
        true
    }

    /// After [`REST_ANCHOR_WINDOWS`] the slow test anchors anew, from this
    /// window if the filter has settled in contact, else once it has.
    fn expire_rest_anchor(&mut self, ar: &mut A) {
        if !ar.branch(self.anchor_windows >= REST_ANCHOR_WINDOWS) {
            return;
        }
        let settled = self.contact_windows >= SETTLE_WINDOWS;
        if ar.branch(settled && self.fresh_windows >= FRESH_WINDOWS) {
            self.anchor(ar);
        } else {
            self.anchored = false;
            self.rest_anchor = false;
        }
    }

    /// The vehicle stands (the zero-speed timeout ran out, or no Hall edge
    /// since power-up): the slow test anchors at rest, at a vehicle speed
    /// of zero, so a wheel that starts slipping from a standstill is
    /// measured against the accelerometer from zero, not from a filter
    /// that has followed it (§3.9, §7.4.2). Called by the pipeline every
    /// window at a standstill.
    pub fn at_rest(&mut self, ar: &mut A) {
        ar.block(self.block, |ar| self.anchor_at_rest(ar));
    }

    fn anchor_at_rest(&mut self, ar: &mut A) {
        self.anchored = true;
        self.rest_anchor = true;
        self.anchor_hall = A::zero();
        self.anchor_v_v = A::zero();
        self.drift = A::zero();
        self.rest_lead = A::zero();
        self.anchor_windows = 0;
        self.beyond_windows = 0;
        for _ in 0..4 {
            ar.charge(Op::Store);
        }
    }

    /// The slow test starts anew from this window.
    fn anchor(&mut self, ar: &mut A) {
        let w = SLIP_WINDOWS;
        self.anchored = true;
        self.rest_anchor = false;
        self.anchor_hall = self.hall[w];
        self.anchor_v_v = self.v_v[w];
        self.drift = A::zero();
        self.anchor_windows = 0;
        self.beyond_windows = 0;
        for _ in 0..3 {
            ar.charge(Op::Store);
        }
    }

    /// `x` within ±[`TractionConstants::bias_step_limit`]: a designed
    /// limit, compared and branched on (not `_IQsat`, whose saturations the
    /// emulation counts as range events).
    fn clipped(&self, ar: &mut A, x: A::Num<Q>) -> A::Num<Q> {
        let limit = self.c.bias_step_limit;
        let floor = ar.neg(limit);
        if ar.lt(limit, x) {
            limit
        } else if ar.lt(x, floor) {
            floor
        } else {
            x
        }
    }

    /// Slipping: carry the vehicle speed on the accelerometer; end the
    /// slip when the Hall speed is no longer ahead of it, or when it has
    /// lasted too long to believe.
    fn carry(
        &mut self,
        ar: &mut A,
        hall: A::Num<Q>,
        step: A::Num<Q>,
    ) -> TractionOutcome<A::Num<Q>> {
        let step = if ar.branch(self.confirmed()) {
            // a confirmed slip's acceleration is the tyre's friction, for
            // seconds: the body's pitch with it is read as acceleration
            let pitch = ar.mpy_iqx::<Q, 30, Q>(step, A::reinterpret::<PITCH_Q, 30>(A::one()));
            ar.sub(step, pitch)
        } else {
            step
        };
        let s = ar.sub(step, self.bias);
        self.v_accel = ar.add(self.v_accel, s);
        ar.charge(Op::Store);
        self.slip_windows = self.slip_windows.saturating_add(1);
        let ahead = ar.sub(hall, self.v_accel);
        let ahead = if self.upwards { ahead } else { ar.neg(ahead) };
        // the wheel beyond the vehicle the other way (a locked wheel spun
        // backwards, a reversed torque spinning it the other way) is a slip
        // in that direction: it goes on, and ends only in the band
        let confirmed = self.confirmed();
        let floor = ar.neg(self.c.slip_rise);
        let reversed = confirmed && ar.lt(ahead, floor);
        if ar.branch(reversed) {
            self.upwards = !self.upwards;
            ar.charge(Op::Store);
        }
        let in_band = ar.lt(ahead, self.c.grip_band);
        let (gripped, from_hall) = if ar.branch(confirmed) {
            // moving as the vehicle does: a wheel that swings back through
            // the vehicle's speed (a reversed torque spinning it the other
            // way) is not gripping, nor one still ahead of the vehicle (a
            // wheel freewheeling on ice is steady too). Not ahead and within
            // the band both ways for [`SLIP_WINDOWS`]: grip, at the
            // accelerometer's speed; not ahead and steady for
            // [`CONFIRM_WINDOWS`] but behind: grip, and the accelerometer's
            // speed has drifted: the Hall speed's
            let (excess, _) = self.rise_beyond_accel(ar);
            let unsteady = ar.abs(excess);
            let steady = ar.lt(unsteady, self.c.grip_band);
            let apart = ar.sub(hall, self.v_accel);
            let apart = ar.abs(apart);
            let close = ar.lt(apart, self.c.grip_band);
            self.gripping = if !reversed && in_band && steady {
                self.gripping.saturating_add(1)
            } else {
                0
            };
            let settled = self.gripping >= CONFIRM_WINDOWS;
            let gripped = close && self.gripping as usize >= SLIP_WINDOWS;
            (gripped || settled, settled && !gripped)
        } else {
            self.gripping = if in_band { self.gripping + 1 } else { 0 };
            (self.gripping as usize >= SLIP_WINDOWS, false)
        };
        let expired = self.slip_windows >= self.c.max_slip_windows;
        if !ar.branch(gripped || expired) {
            return TractionOutcome::Nothing;
        }
        self.slipping = false;
        self.gripping = 0;
        if ar.branch(expired || from_hall) {
            self.v_accel = hall;
            ar.charge(Op::Store);
        }
        if ar.branch(!confirmed && !expired) {
            // a tentative slip's end: the accelerometer's speed is kept on
            // for [`CONFIRM_WINDOWS`] (see `Traction::watch_after`)
            self.after_windows = CONFIRM_WINDOWS;
            self.after_beyond = 0;
            self.v_after = self.v_accel;
            ar.charge(Op::Store);
        }
        TractionOutcome::Regained(self.v_accel)
    }
}
