//! The 5-state switched steady-state Kalman filter (thesis §6.2.3–6.2.5):
//! states θm, ωm, dv, vv, θbl (6.19) in motor rpm and rpm·s, I14Q18;
//! inputs Tm and F_stic (6.21) in 0.01 Nm at the motor; measured θm, ωm.
//!
//! - Every 1 ms ([`Kf5::predict`]): x ← A_d,mode x + B_d u, with the contact or
//!   backlash matrices (6.22, 6.23) chosen by (6.26) at the previous step, then
//!   one fifth of the last correction added (contact only), then (6.26)
//!   evaluated for the next step.
//! - Every 5 ms ([`Kf5::measure`]): the Hall speed arrives, the measured
//!   position is its integral; in contact the correction K_d,co (y − C x) of
//!   (6.37) is computed, divided by five, and spread over the next five 1 ms
//!   steps (Figs. 6.4, 6.5). In backlash there is none (6.38).
//!
//! ## Positions that wrap
//!
//! θm and dv grow without bound and wrap past ±8192 rpm·s in I14Q18. The
//! model only ever uses them through their difference Δ = θm − dv (A_d maps
//! the vector "θm = dv = 1" to itself, because positions enter the continuous
//! model only as shaft twist), so the filter is computed in the
//! *position-difference form*: each row of A_d becomes a coefficient on Δ
//! plus, for the two position rows, the position itself carried by a
//! wrapping add. Wrapped positions then give exactly the values unwrapped ones
//! would, and no output jumps. The host builds the form from a calibration's
//! A_d and B_d and checks that A_d has that invariance (`crate::loader`).

use crate::cpu::Arith;
use super::linalg::{dot, mat_vec};
use super::stiction::{Stiction, StictionConstants};
use crate::cpu::{BlockId, Op};

/// The Kalman filters' format, I14Q18.
pub const Q: u32 = 18;
/// States: θm, ωm, dv, vv, θbl.
pub const STATES: usize = 5;
/// Terms of a row in position-difference form: Δ, ωm, vv, θbl, Tm, F_stic.
pub const TERMS: usize = 6;

/// Indices of the states (6.19).
pub mod state {
    pub const THETA_M: usize = 0;
    pub const OMEGA_M: usize = 1;
    pub const D_V: usize = 2;
    pub const V_V: usize = 3;
    pub const THETA_BL: usize = 4;
}
use state::*;

/// Contact or backlash (§6.2.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Contact = 0,
    Backlash = 1,
}

/// A row-wise model `x⁺ = M z` on `z = [Δ, ωm, vv, θbl, Tm, F_stic]`, with the
/// two position rows adding their own position (see the module docs).
pub type PositionForm<A> = [[<A as Arith>::Num<Q>; TERMS]; STATES];

/// The kf5 calibration in firmware units.
#[derive(Debug, Clone, PartialEq)]
pub struct Kf5Constants<A: Arith> {
    /// A_d,co and B_d in position-difference form.
    pub contact: PositionForm<A>,
    /// A_d,bl and B_d in position-difference form (B_d,co is used in both
    /// modes, §6.3.6).
    pub backlash: PositionForm<A>,
    /// K_d,co (5 × 2), on [θm, ωm] innovations.
    pub gain: [[A::Num<Q>; 2]; STATES],
    /// α_bl / 2 in motor rpm·s (6.26).
    pub half_backlash: A::Num<Q>,
    /// c_g / k_g in s (6.26).
    pub damping_time: A::Num<Q>,
    /// The 5 ms Hall period in s: speed × period = position step.
    pub hall_period: A::Num<Q>,
    /// 1/5, the share of a correction applied per 1 ms step.
    pub one_fifth: A::Num<Q>,
    /// Steps per second (1000): ω_bl = Δθ_bl × 1000 (6.26).
    pub steps_per_second: i32,
    /// F_stic constants (6.17, 6.18).
    pub stiction: StictionConstants<A>,
    /// The unloaded vehicle mass, kg.
    pub unloaded_mass_kg: A::Num<Q>,
}

/// Blocks kf5 charges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kf5Blocks {
    pub stiction: BlockId,
    pub predict: BlockId,
    pub mode: BlockId,
    pub correct: BlockId,
}

/// The filter's state: everything a tick's frame shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Kf5<A: Arith> {
    pub c: Kf5Constants<A>,
    pub x: [A::Num<Q>; STATES],
    /// The per-step share of the last correction still to apply.
    pub pending: [A::Num<Q>; STATES],
    pub pending_steps: u8,
    pub mode: Mode,
    /// The measured position: the integral of the Hall speed.
    pub theta_measured: A::Num<Q>,
    /// The last F_stic input.
    pub f_stic: A::Num<Q>,
    /// The stiction levels for the mass in use.
    pub stiction: Stiction<A>,
    /// Mode switches so far.
    pub mode_switches: u32,
    blocks: Kf5Blocks,
}

impl<A: Arith> Kf5<A> {
    /// A filter at rest: all states zero, so (6.26) holds and it starts in
    /// backlash mode until the estimated drivetrain winds up.
    pub fn new(ar: &mut A, c: Kf5Constants<A>) -> Kf5<A> {
        let blocks = Kf5Blocks {
            stiction: ar.register_block("kf5.stiction"),
            predict: ar.register_block("kf5.predict"),
            mode: ar.register_block("kf5.mode"),
            correct: ar.register_block("kf5.correct"),
        };
        let stiction = Stiction::for_mass(ar, &c.stiction, c.unloaded_mass_kg);
        Kf5 {
            x: [A::zero(); STATES],
            pending: [A::zero(); STATES],
            pending_steps: 0,
            mode: Mode::Backlash,
            theta_measured: A::zero(),
            f_stic: A::zero(),
            stiction,
            mode_switches: 0,
            blocks,
            c,
        }
    }

    /// Recomputes the stiction levels for a new mass (6.17).
    pub fn set_mass(&mut self, ar: &mut A, mass_kg: A::Num<Q>) {
        self.stiction = Stiction::for_mass(ar, &self.c.stiction, mass_kg);
    }

    /// The 1 ms step: stiction input, prediction, pending correction, mode.
    /// `torque` is the motor torque demand, 0.01 Nm.
    pub fn predict(&mut self, ar: &mut A, torque: A::Num<Q>) {
        let b = self.blocks;
        self.f_stic = ar.block(b.stiction, |ar| self.stiction.input(ar, torque, self.x[V_V]));
        let theta_bl_before = self.x[THETA_BL];
        ar.block(b.predict, |ar| {
            let delta = ar.wrapping_sub(self.x[THETA_M], self.x[D_V]);
            let z = [delta, self.x[OMEGA_M], self.x[V_V], self.x[THETA_BL], torque, self.f_stic];
            let m = match self.mode {
                Mode::Contact => &self.c.contact,
                Mode::Backlash => &self.c.backlash,
            };
            let s = mat_vec(ar, m, &z);
            self.x[THETA_M] = ar.wrapping_add(self.x[THETA_M], s[THETA_M]);
            self.x[OMEGA_M] = s[OMEGA_M];
            self.x[D_V] = ar.wrapping_add(self.x[D_V], s[D_V]);
            self.x[V_V] = s[V_V];
            self.x[THETA_BL] = s[THETA_BL];
            for _ in 0..STATES {
                ar.charge(Op::Store);
            }
            if ar.branch(self.pending_steps > 0) {
                for i in 0..STATES {
                    self.x[i] = if i == THETA_M || i == D_V {
                        ar.wrapping_add(self.x[i], self.pending[i])
                    } else {
                        ar.add(self.x[i], self.pending[i])
                    };
                }
                self.pending_steps -= 1;
            }
        });
        let mode = ar.block(b.mode, |ar| self.backlash_condition(ar, theta_bl_before));
        if mode != self.mode {
            self.mode_switches += 1;
            if mode == Mode::Backlash {
                // open loop in backlash (6.38): drop what is left of the correction
                self.pending_steps = 0;
            }
        }
        self.mode = mode;
    }

    /// (6.26): in backlash when the twist the damper would see,
    /// |(ωm − vv − ω_bl)(c_g/k_g) + (θm − dv)|, is inside half the gap.
    fn backlash_condition(&self, ar: &mut A, theta_bl_before: A::Num<Q>) -> Mode {
        let d_bl = ar.sub(self.x[THETA_BL], theta_bl_before);
        let omega_bl = ar.mpy_i32(d_bl, self.c.steps_per_second);
        let slip = ar.sub(self.x[OMEGA_M], self.x[V_V]);
        let slip = ar.sub(slip, omega_bl);
        let damped = ar.mpy(slip, self.c.damping_time);
        let delta = ar.wrapping_sub(self.x[THETA_M], self.x[D_V]);
        let z = ar.add(damped, delta);
        let z = ar.abs(z);
        if ar.lt(z, self.c.half_backlash) {
            Mode::Backlash
        } else {
            Mode::Contact
        }
    }

    /// The 5 ms step: a Hall speed sample (motor rpm) arrives.
    pub fn measure(&mut self, ar: &mut A, hall_rpm: A::Num<Q>) {
        let b = self.blocks;
        ar.block(b.correct, |ar| {
            let step = ar.mpy(hall_rpm, self.c.hall_period);
            self.theta_measured = ar.wrapping_add(self.theta_measured, step);
            if !ar.branch(self.mode == Mode::Contact) {
                self.pending_steps = 0;
                return;
            }
            let e = [
                ar.wrapping_sub(self.theta_measured, self.x[THETA_M]),
                ar.sub(hall_rpm, self.x[OMEGA_M]),
            ];
            for i in 0..STATES {
                let correction = dot(ar, &self.c.gain[i], &e);
                self.pending[i] = ar.mpy(correction, self.c.one_fifth);
                ar.charge(Op::Store);
            }
            self.pending_steps = 5;
        });
    }
}
