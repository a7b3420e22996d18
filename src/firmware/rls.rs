//! The RLS mass estimator (thesis §6.3.2–6.3.4), every 5 ms, in I9Q23.
//!
//! One parameter, Θ ∝ 1/J_total (6.41): the net motor torque
//! F = Tm − T_stiction − b_total ωm drives the motor acceleration Y = dωm/dt
//! through Θ. Both are pre-filtered by a 10 Hz 2nd-order Butterworth
//! low-pass. Per sample, when enabled:
//!
//! - K = P F / (F P F + λ)            (6.44)
//! - Θ ← Θ + K (Y − F Θ)              (6.45)
//! - P ← (1 − K F) P / λ              (6.46, as a multiply by 1/λ)
//!
//! with λ = 0.98. The estimate is converted to mass by (6.42),
//! m = (1/Θ − J_axle) n²/r², and the stiction torque of the next sample is
//! recomputed from it (6.43). It is disabled at low torque or acceleration,
//! initialised from the unloaded mass just before it is enabled, and a mass is
//! *selected* once it has stayed within 10 kg for 20 consecutive enabled
//! samples (§6.3.4 selects on a change below 10 kg per sample for 20
//! samples; counting across the gaps where the estimator is disabled, or
//! letting the mass creep by 9 kg a sample, selected a gentle launch 173 kg
//! low) and P has fallen to `rls.select_max_p`, so that a mass is selected
//! only after enough excitation, and never in a push during which the wheels
//! spun (Θ above its range for 40 ms, see [`Rls::estimate`]). No selection is a valid outcome: the KF
//! keeps the unloaded matrices, which is better than a wrong mass.
//! After 2 s stationary everything returns to the unloaded mass. When noise
//! spikes wrap or saturate the I9Q23 arithmetic (Fig. 6.23) and Θ leaves its
//! plausible range, the estimator re-initialises and counts a recovery.
//!
//! # Per-unit scaling
//!
//! I9Q23 holds ±256, which SI units do not respect: the unloaded vehicle at
//! 50 Nm accelerates at about 310 rad/s², F P F at P = 1 and 25 Nm is 625,
//! and F Θ at 50 Nm is 309. "Care needs to be taken to ensure that the
//! maximum possible number size of 256 is not exceeded" (§6.3.2), so the
//! estimator runs per unit, as motor-control firmware on IQmath does:
//! torques over a base torque T_b (64 Nm, above the 50 Nm peak),
//! accelerations over α_b = T_b / J_unloaded. Then Θ = J_unloaded / J_total
//! is 1 for the unloaded vehicle, F and Y stay within about ±1.3, and every
//! product of (6.44)–(6.46) stays far inside the format. The recursion is
//! the thesis' one: scaling F and Y only rescales P. The design derives the
//! per-unit constants from the SI quantities (`design::build`); the
//! loader copies them ([`BLOCK`] declares them).

use super::biquad::{Biquad, BiquadCoefficients};
use super::block::{Block, Constant};
use super::frame::Field;
use crate::cpu::Arith;
use crate::cpu::{BlockId, Op, Task};
use crate::q::{Iq, QFormat};

/// The RLS format, I9Q23 (range ±256).
pub const RQ: u32 = 23;
/// The estimators' format, I14Q18, for KF-side quantities.
pub const KQ: u32 = 18;
/// Masses, kg, I16Q16 (range 32768 kg).
pub const MQ: u32 = 16;

/// A format for small constants (0.01, π/30), I2Q30.
pub const FQ: u32 = 30;

/// Consecutive enabled samples with Θ above its range (40 ms) that mark a
/// push as one in which the wheels spun (see [`Rls::estimate`]). A spinning
/// wheel keeps the motor accelerating as no vehicle would for as long as it
/// spins (the dry full-torque launch: 36 samples in a row); the shuffle
/// after a backlash impact, the first drivetrain mode at about 15 Hz
/// (k_g = 9100 Nm/rad against J_m n², §5.3.2), swings through the range for
/// at most half a period (5 samples at the start of the −25 Nm reversal,
/// which otherwise latched the whole 1 s push as slipping and selected the
/// mass later, in the shuffle after the reversal, 92 kg low).
pub const SLIP_CONFIRM_SAMPLES: u16 = 8;

const R: QFormat = Iq::<RQ>::FORMAT;
const K: QFormat = Iq::<KQ>::FORMAT;
const M: QFormat = Iq::<MQ>::FORMAT;
const F: QFormat = Iq::<FQ>::FORMAT;

/// [`RlsConstants::forgetting`].
pub const FORGETTING: Constant = Constant::scalar("rls.forgetting", R, "(6.44)–(6.46) λ");
/// [`RlsConstants::inv_forgetting`].
pub const INV_FORGETTING: Constant = Constant::scalar("rls.inv_forgetting", R, "(6.46) 1/λ");
/// [`RlsConstants::p_initial`].
pub const P_INITIAL: Constant = Constant::scalar("rls.p_initial", R, "(6.46) P₀");
/// [`RlsConstants::pu_per_fw_torque`].
pub const PU_PER_FW_TORQUE: Constant =
    Constant::scalar("rls.pu_per_fw_torque", F, "(6.41) F per unit");
/// [`RlsConstants::rad_s_per_rpm`].
pub const RAD_S_PER_RPM: Constant = Constant::scalar("rls.rad_s_per_rpm", F, "(6.29) π/30");
/// [`RlsConstants::max_step_rpm`].
pub const MAX_STEP: Constant = Constant::scalar("rls.max_step_rpm", K, "§6.3.2 Δω range");
/// [`RlsConstants::pu_accel_per_step`].
pub const PU_ACCEL_PER_STEP: Constant =
    Constant::scalar("rls.pu_accel_per_step", F, "(6.41) Y per unit");
/// [`RlsConstants::pu_friction_per_rpm`].
pub const PU_FRICTION_PER_RPM: Constant =
    Constant::scalar("rls.pu_friction_per_rpm", F, "(6.41) b_total ωm");
/// [`RlsConstants::pu_stiction_per_kg`].
pub const PU_STICTION_PER_KG: Constant = Constant::scalar("rls.pu_stiction_per_kg", F, "(6.43)");
/// [`RlsConstants::min_speed_rpm`].
pub const MIN_SPEED: Constant = Constant::scalar("rls.min_speed_rpm", K, "§6.3.3 enable");
/// [`RlsConstants::torque_threshold`].
pub const TORQUE_THRESHOLD: Constant = Constant::scalar("rls.torque_threshold", R, "§6.3.3 enable");
/// [`RlsConstants::accel_threshold`].
pub const ACCEL_THRESHOLD: Constant = Constant::scalar("rls.accel_threshold", R, "§6.3.3 enable");
/// [`RlsConstants::theta_min`].
pub const THETA_MIN: Constant = Constant::scalar("rls.theta_min", R, "(6.41) Θ range");
/// [`RlsConstants::theta_max`].
pub const THETA_MAX: Constant = Constant::scalar("rls.theta_max", R, "(6.41) Θ range");
/// [`RlsConstants::unloaded_equivalent_kg`].
pub const UNLOADED_EQUIVALENT: Constant =
    Constant::scalar("rls.unloaded_equivalent_kg", M, "(6.42) J_unloaded n²/r²");
/// [`RlsConstants::axle_equivalent_kg`].
pub const AXLE_EQUIVALENT: Constant =
    Constant::scalar("rls.axle_equivalent_kg", M, "(6.42) J_axle n²/r²");
/// [`RlsConstants::unloaded_mass_kg`].
pub const UNLOADED_MASS: Constant =
    Constant::scalar("rls.unloaded_mass_kg", M, "§6.3.4 initialisation, reset");
/// [`RlsConstants::select_delta_kg`].
pub const SELECT_DELTA: Constant = Constant::scalar("rls.select_delta_kg", M, "§6.3.4 selection");
/// [`RlsConstants::select_samples`].
pub const SELECT_SAMPLES: Constant = Constant::count("rls.select_samples", "§6.3.4 selection");
/// [`RlsConstants::select_max_p`].
pub const SELECT_MAX_P: Constant = Constant::scalar("rls.select_max_p", R, "§6.3.4 selection");
/// [`RlsConstants::stationary_rpm`].
pub const STATIONARY: Constant = Constant::scalar("rls.stationary_rpm", K, "§6.3.4 reset");
/// [`RlsConstants::reset_samples`].
pub const RESET_SAMPLES: Constant =
    Constant::count("rls.reset_stationary_iterations", "§6.3.4 reset");
/// The pre-filter's taps ([`RlsConstants::prefilter`], `super::biquad`):
/// b0, b1, b2, −a1, −a2 of a 10 Hz Butterworth low-pass at 5 ms.
pub const PREFILTER: [Constant; 5] = [
    Constant::scalar("rls.prefilter.b0", R, "§6.3.2 pre-filter b0"),
    Constant::scalar("rls.prefilter.b1", R, "§6.3.2 pre-filter b1"),
    Constant::scalar("rls.prefilter.b2", R, "§6.3.2 pre-filter b2"),
    Constant::scalar("rls.prefilter.neg_a1", R, "§6.3.2 pre-filter −a1"),
    Constant::scalar("rls.prefilter.neg_a2", R, "§6.3.2 pre-filter −a2"),
];

/// The ledger blocks of the estimator.
pub const LEDGER_PREFILTER: &str = "rls.prefilter";
pub const LEDGER_UPDATE: &str = "rls.update";
pub const LEDGER_MASS: &str = "rls.mass";

/// The mass from Θ (6.42).
pub const RLS_MASS: Field = Field::q("rls_mass", MQ, "kg", "mass from Θ (6.42)");
/// The selected mass.
pub const SELECTED_MASS: Field = Field::q(
    "selected_mass",
    MQ,
    "kg",
    "selected mass (unloaded until one is selected)",
);
/// Whether a mass is selected.
pub const MASS_SELECTED: Field = Field::flag("mass_selected", "a mass has been selected");
/// Re-initialisations.
pub const RECOVERIES: Field = Field::count(
    "rls_recoveries",
    "re-initialisations after Θ left its range",
);

/// Its frame fields, after the KF's.
pub const FIELDS: &[Field] = &[
    Field::q(
        "rls_theta",
        RQ,
        "p.u.",
        "RLS parameter Θ = J_unloaded/J_total, per unit (6.41)",
    ),
    Field::q("rls_p", RQ, "", "RLS covariance P (6.46)"),
    Field::q("rls_gain", RQ, "", "RLS gain K (6.44)"),
    Field::q(
        "rls_torque_x1",
        RQ,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter x[k-1]",
    ),
    Field::q(
        "rls_torque_x2",
        RQ,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter x[k-2]",
    ),
    Field::q(
        "rls_torque_y1",
        RQ,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter y[k-1]",
    ),
    Field::q(
        "rls_torque_y2",
        RQ,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter y[k-2]",
    ),
    Field::q(
        "rls_accel_x1",
        RQ,
        "rad/s/sample",
        "speed-step (Δω) pre-filter x[k-1]",
    ),
    Field::q(
        "rls_accel_x2",
        RQ,
        "rad/s/sample",
        "speed-step (Δω) pre-filter x[k-2]",
    ),
    Field::q(
        "rls_accel_y1",
        RQ,
        "rad/s/sample",
        "speed-step (Δω) pre-filter y[k-1]",
    ),
    Field::q(
        "rls_accel_y2",
        RQ,
        "rad/s/sample",
        "speed-step (Δω) pre-filter y[k-2]",
    ),
    RLS_MASS,
    SELECTED_MASS,
    MASS_SELECTED,
    Field::flag(
        "rls_enabled",
        "torque and acceleration above the enable thresholds",
    ),
    Field::count(
        "rls_steady_samples",
        "consecutive enabled samples within the selection limit of the run's first",
    ),
    Field::q(
        "rls_run_start_mass",
        MQ,
        "kg",
        "mass at the first sample of the current steady run",
    ),
    Field::count("rls_stationary_samples", "consecutive stationary samples"),
    RECOVERIES,
    Field::flag(
        "rls_slipped",
        "the wheels spun in the present push (Θ above its range for 40 ms): no selection until it ends",
    ),
    Field::count(
        "rls_light_samples",
        "consecutive enabled samples with Θ above its range",
    ),
];

/// The RLS mass estimator (§6.3.2–6.3.4) with its pre-filters, every 5 ms.
pub const BLOCK: Block = Block {
    name: "rls",
    doc: "RLS mass estimator with its 10 Hz pre-filters (§6.3.2–6.3.4)",
    rates: &[Task::Slow],
    ledger: &[LEDGER_PREFILTER, LEDGER_UPDATE, LEDGER_MASS],
    constants: &[
        FORGETTING,
        INV_FORGETTING,
        P_INITIAL,
        PU_PER_FW_TORQUE,
        RAD_S_PER_RPM,
        MAX_STEP,
        PU_ACCEL_PER_STEP,
        PU_FRICTION_PER_RPM,
        PU_STICTION_PER_KG,
        MIN_SPEED,
        TORQUE_THRESHOLD,
        ACCEL_THRESHOLD,
        THETA_MIN,
        THETA_MAX,
        UNLOADED_EQUIVALENT,
        AXLE_EQUIVALENT,
        UNLOADED_MASS,
        SELECT_DELTA,
        SELECT_SAMPLES,
        SELECT_MAX_P,
        STATIONARY,
        RESET_SAMPLES,
        PREFILTER[0],
        PREFILTER[1],
        PREFILTER[2],
        PREFILTER[3],
        PREFILTER[4],
    ],
    fields: &[FIELDS],
    parts: &[],
};

/// RLS calibration in firmware units, per unit where noted (see the module
/// documentation): T_b is the base torque, α_b = T_b / J_unloaded.
#[derive(Debug, Clone, PartialEq)]
pub struct RlsConstants<A: Arith> {
    /// λ, the forgetting factor (0.98).
    pub forgetting: A::Num<RQ>,
    /// 1/λ: (6.46) multiplies by it instead of dividing.
    pub inv_forgetting: A::Num<RQ>,
    /// P at initialisation.
    pub p_initial: A::Num<RQ>,
    /// The 10 Hz Butterworth pre-filter at 5 ms.
    pub prefilter: BiquadCoefficients<A, RQ>,
    /// Firmware torque (0.01 Nm) to per unit: 0.01 / T_b.
    pub pu_per_fw_torque: A::Num<FQ>,
    /// π/30: rpm to rad/s (6.29).
    pub rad_s_per_rpm: A::Num<FQ>,
    /// The largest Hall speed step per sample the I9Q23 Δω holds, rpm
    /// (I14Q18): 2400 rpm is 251 rad/s, inside ±256, and 160 times the step
    /// of the peak acceleration (about 15 rpm per 5 ms); a larger step is
    /// not a measurement and is saturated, not wrapped (`docs/ranges.md`).
    pub max_step_rpm: A::Num<KQ>,
    /// Filtered speed step (rad/s per sample) to per-unit acceleration:
    /// samples per second / α_b.
    pub pu_accel_per_step: A::Num<FQ>,
    /// Viscous losses b_total ωm (6.41) per rpm of Hall speed, per unit:
    /// b_total π/30 / T_b.
    pub pu_friction_per_rpm: A::Num<FQ>,
    /// Stiction (6.43) per kg of mass, per unit: g C_0 r/n / T_b.
    pub pu_stiction_per_kg: A::Num<FQ>,
    /// Enabled only at |Hall speed| ≥ this, rpm (I14Q18).
    pub min_speed_rpm: A::Num<KQ>,
    /// Enable thresholds on the filtered torque and acceleration, per unit.
    pub torque_threshold: A::Num<RQ>,
    pub accel_threshold: A::Num<RQ>,
    /// Plausible Θ range (Θ = 1 unloaded); outside it the estimator
    /// re-initialises.
    pub theta_min: A::Num<RQ>,
    pub theta_max: A::Num<RQ>,
    /// J_unloaded n²/r² (6.42): the unloaded total inertia as a mass, kg.
    pub unloaded_equivalent_kg: A::Num<MQ>,
    /// J_axle n²/r² (6.42): motor and drivetrain inertia as a mass, kg.
    pub axle_equivalent_kg: A::Num<MQ>,
    /// The unloaded vehicle mass, kg.
    pub unloaded_mass_kg: A::Num<MQ>,
    /// Selection: change below this (kg per sample) ...
    pub select_delta_kg: A::Num<MQ>,
    /// ... for this many consecutive enabled samples, all within this of
    /// the first of them ...
    pub select_samples: u16,
    /// ... and P at most this: enough excitation since initialisation that
    /// Θ is known, not merely steady (per unit, like P).
    pub select_max_p: A::Num<RQ>,
    /// Stationary: |ωm| below this (rpm) ...
    pub stationary_rpm: A::Num<KQ>,
    /// ... for this many samples (2 s / 5 ms) resets to unloaded.
    pub reset_samples: u16,
}

/// What one RLS sample did, for the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RlsOutcome {
    /// Nothing for the KF.
    Nothing,
    /// A mass was selected this sample: correct the KF.
    Selected,
    /// Stationary long enough: back to the unloaded mass.
    Reset,
}

/// Estimator state: every field is in the tick's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Rls<A: Arith> {
    pub c: RlsConstants<A>,
    pub theta: A::Num<RQ>,
    pub p: A::Num<RQ>,
    pub gain: A::Num<RQ>,
    pub torque_filter: Biquad<A, RQ>,
    pub accel_filter: Biquad<A, RQ>,
    /// Mass from the current Θ (6.42), kg.
    pub mass_kg: A::Num<MQ>,
    /// The selected mass, kg (the unloaded mass until one is selected).
    pub selected_kg: A::Num<MQ>,
    pub selected: bool,
    pub enabled: bool,
    /// Initialised on this drive (cleared by the stationary reset).
    pub initialised: bool,
    /// Consecutive enabled samples within the selection limit of
    /// `run_start_kg`.
    pub steady_samples: u16,
    /// The mass at the first sample of the current steady run, kg.
    pub run_start_kg: A::Num<MQ>,
    /// Consecutive stationary samples.
    pub stationary_samples: u16,
    /// Re-initialisations after Θ left its range.
    pub recoveries: u32,
    /// The wheels spun during the present push: Θ stayed above its range
    /// for [`SLIP_CONFIRM_SAMPLES`] enabled samples in a row (see
    /// [`Rls::estimate`]); no selection until the push ends.
    pub slipped: bool,
    /// Consecutive enabled samples with Θ above its range.
    pub light_samples: u16,
    last_rpm: A::Num<KQ>,
    blocks: [BlockId; 3],
}

impl<A: Arith> Rls<A> {
    /// Writes its [`FIELDS`].
    #[inline(always)]
    pub fn export(&self, put: &mut impl FnMut(A::Value)) {
        let r = A::export::<RQ>;
        put(r(self.theta));
        put(r(self.p));
        put(r(self.gain));
        self.torque_filter.memory.iter().for_each(|&x| put(r(x)));
        self.accel_filter.memory.iter().for_each(|&x| put(r(x)));
        put(A::export::<MQ>(self.mass_kg));
        put(A::export::<MQ>(self.selected_kg));
        put(A::export_count(self.selected as u32));
        put(A::export_count(self.enabled as u32));
        put(A::export_count(self.steady_samples as u32));
        put(A::export::<MQ>(self.run_start_kg));
        put(A::export_count(self.stationary_samples as u32));
        put(A::export_count(self.recoveries));
        put(A::export_count(self.slipped as u32));
        put(A::export_count(self.light_samples as u32));
    }

    pub fn new(ar: &mut A, c: RlsConstants<A>) -> Rls<A> {
        let blocks = [
            ar.register_block(LEDGER_PREFILTER),
            ar.register_block(LEDGER_UPDATE),
            ar.register_block(LEDGER_MASS),
        ];
        Rls {
            theta: A::one(),
            p: c.p_initial,
            gain: A::zero(),
            torque_filter: Biquad::default(),
            accel_filter: Biquad::default(),
            mass_kg: c.unloaded_mass_kg,
            selected_kg: c.unloaded_mass_kg,
            selected: false,
            enabled: false,
            initialised: false,
            steady_samples: 0,
            run_start_kg: c.unloaded_mass_kg,
            stationary_samples: 0,
            recoveries: 0,
            slipped: false,
            light_samples: 0,
            last_rpm: A::zero(),
            blocks,
            c,
        }
    }

    /// One 5 ms sample: `torque` is the motor torque demand (0.01 Nm) and
    /// `hall_rpm` the Hall speed, both I14Q18.
    pub fn update(&mut self, ar: &mut A, torque: A::Num<KQ>, hall_rpm: A::Num<KQ>) -> RlsOutcome {
        let [prefilter, update, mass] = self.blocks;
        let (f, y, speed) = ar.block(prefilter, |ar| self.inputs(ar, torque, hall_rpm));
        ar.block(update, |ar| self.estimate(ar, f, y, speed));
        ar.block(mass, |ar| self.select(ar, speed))
    }

    /// Net torque F and acceleration Y, per unit, pre-filtered, and the
    /// Hall speed's magnitude (rpm) for the enable and stationary tests.
    fn inputs(
        &mut self,
        ar: &mut A,
        torque: A::Num<KQ>,
        hall_rpm: A::Num<KQ>,
    ) -> (A::Num<RQ>, A::Num<RQ>, A::Num<KQ>) {
        let c = &self.c;
        let torque = ar.mpy_iqx::<KQ, FQ, RQ>(torque, c.pu_per_fw_torque);
        // (6.43): stiction from the previous mass estimate, against the motion
        let stiction = ar.mpy_iqx::<MQ, FQ, RQ>(self.mass_kg, c.pu_stiction_per_kg);
        let stiction = if ar.lt(hall_rpm, A::zero()) {
            ar.neg(stiction)
        } else {
            stiction
        };
        // (6.41): viscous losses b_total ωm
        let friction = ar.mpy_iqx::<KQ, FQ, RQ>(hall_rpm, c.pu_friction_per_rpm);
        let f = ar.sub(torque, stiction);
        let f = ar.sub(f, friction);
        // Y = dωm/dt from successive Hall samples. The pre-filter runs on the
        // speed step Δω (rad/s per sample) and its output is then scaled to
        // an acceleration: the filter is linear, so this is the filtered
        // Δω/T, but a single Hall step (at low speed a fresh edge after stale
        // windows is a step of tens of rpm) never has to be clipped to fit,
        // which would bias the acceleration low and the mass high.
        let step = ar.sub(hall_rpm, self.last_rpm);
        self.last_rpm = hall_rpm;
        let floor = ar.neg(c.max_step_rpm);
        let step = ar.sat(step, c.max_step_rpm, floor);
        let step = ar.mpy_iqx::<KQ, FQ, RQ>(step, c.rad_s_per_rpm);
        let f = self.torque_filter.step(ar, &c.prefilter, f);
        let step = self.accel_filter.step(ar, &c.prefilter, step);
        let y = ar.mpy_iqx::<RQ, FQ, RQ>(step, c.pu_accel_per_step);
        (f, y, ar.abs(hall_rpm))
    }

    /// Enable logic, initialisation, (6.44)–(6.46), range recovery.
    fn estimate(&mut self, ar: &mut A, f: A::Num<RQ>, y: A::Num<RQ>, speed: A::Num<KQ>) {
        let f_abs = ar.abs(f);
        let y_abs = ar.abs(y);
        // Θ = 1/J is positive: a sample where the net torque and the
        // acceleration disagree in sign (a stale Hall window read as a
        // deceleration while the motor drives) carries no information on J
        // and would only drive Θ out of range
        let same_sign = ar.lt(f, A::zero()) == ar.lt(y, A::zero());
        let pushing = !ar.lt(f_abs, self.c.torque_threshold);
        if !ar.branch(pushing) {
            // the push that spun the wheels has ended
            self.slipped = false;
        }
        let enable = same_sign
            && pushing
            && !ar.lt(speed, self.c.min_speed_rpm)
            && !ar.lt(y_abs, self.c.accel_threshold);
        if !ar.branch(enable) {
            // steadiness is counted over consecutive enabled samples only:
            // a run interrupted by a pause (a stop, a coast) starts again
            self.enabled = false;
            self.steady_samples = 0;
            self.light_samples = 0;
            return;
        }
        if ar.branch(!self.initialised) {
            // initialised just before it is first enabled on a drive, from the
            // unloaded mass; later pauses below the thresholds keep Θ and P
            self.theta = A::one();
            self.p = self.c.p_initial;
            self.initialised = true;
        }
        self.enabled = true;
        let c = &self.c;
        let pf = ar.mpy(self.p, f);
        let fpf = ar.mpy(f, pf);
        let denominator = ar.add(fpf, c.forgetting);
        self.gain = ar.div(pf, denominator);
        let predicted = ar.mpy(f, self.theta);
        let error = ar.sub(y, predicted);
        let step = ar.mpy(self.gain, error);
        self.theta = ar.add(self.theta, step);
        let kf = ar.mpy(self.gain, f);
        let p_decay = ar.mpy(kf, self.p);
        let p = ar.sub(self.p, p_decay);
        self.p = ar.mpy_reciprocal(p, c.inv_forgetting);
        ar.charge(Op::Store);
        ar.charge(Op::Store);
        ar.charge(Op::Store);
        let too_light = !ar.lt(self.theta, c.theta_max);
        self.light_samples = if ar.branch(too_light) {
            self.light_samples.saturating_add(1)
        } else {
            0
        };
        if ar.branch(self.light_samples >= SLIP_CONFIRM_SAMPLES) {
            // Θ above its range, sample after sample: the motor accelerates
            // as no plausible vehicle would under this torque, the driven
            // wheels spin (§4.5) and the motor no longer sees the vehicle's
            // inertia. What follows in the same push is no better: a tyre
            // sliding at its friction limit passes μN, not the torque, and
            // the vehicle then accelerates as a heavier one would (the dry
            // full-torque launch selected +189 kg). No mass is selected
            // until the push ends (the filtered net torque under the enable
            // threshold). A shorter excursion is the drivetrain shuffle
            // after a backlash impact: a recovery, not a slip.
            self.slipped = true;
        }
        let out_of_range = ar.lt(self.theta, c.theta_min) || too_light;
        if ar.branch(out_of_range) {
            self.recoveries += 1;
            self.theta = A::one();
            self.p = c.p_initial;
            self.steady_samples = 0;
        }
    }

    /// Mass (6.42), the selection rule and the stationary reset.
    fn select(&mut self, ar: &mut A, speed: A::Num<KQ>) -> RlsOutcome {
        let c = &self.c;
        if ar.lt(speed, c.stationary_rpm) {
            self.stationary_samples = self.stationary_samples.saturating_add(1);
        } else {
            self.stationary_samples = 0;
        }
        if ar.branch(self.stationary_samples >= c.reset_samples) {
            let was = self.selected || self.mass_kg != c.unloaded_mass_kg;
            self.selected = false;
            self.selected_kg = c.unloaded_mass_kg;
            self.mass_kg = c.unloaded_mass_kg;
            self.steady_samples = 0;
            self.theta = A::one();
            self.p = c.p_initial;
            self.initialised = false;
            self.slipped = false;
            return if was {
                RlsOutcome::Reset
            } else {
                RlsOutcome::Nothing
            };
        }
        if !ar.branch(self.enabled) {
            return RlsOutcome::Nothing;
        }
        // (6.42): m = (J_total − J_axle) n²/r², J_total = J_unloaded / Θ
        let theta = ar.convert::<RQ, MQ>(self.theta);
        let total = ar.div(c.unloaded_equivalent_kg, theta);
        let mass = ar.sub(total, c.axle_equivalent_kg);
        self.mass_kg = mass;
        ar.charge(Op::Store);
        // a steady run: every mass of it within the limit of its first, so a
        // slow drift (under the limit per sample) is not mistaken for one
        let change = ar.sub(mass, self.run_start_kg);
        let change = ar.abs(change);
        let within = ar.lt(change, c.select_delta_kg);
        if ar.branch(self.steady_samples > 0 && within) {
            self.steady_samples = self.steady_samples.saturating_add(1);
        } else {
            self.run_start_kg = mass;
            self.steady_samples = 1;
        }
        // and only once P has fallen far enough: steady is not known
        let excited = !ar.lt(c.select_max_p, self.p);
        let ready = excited && !self.slipped && self.steady_samples >= c.select_samples;
        if ar.branch(!self.selected && ready) {
            self.selected = true;
            self.selected_kg = mass;
            return RlsOutcome::Selected;
        }
        RlsOutcome::Nothing
    }
}
