//! The tyre-stiction input F_stic of the speed estimators (§6.2.3, eqs. 6.17
//! and 6.18), in the firmware's units: 0.01 Nm referred to the motor.
//!
//! Sign convention (the calibration's, from Appendix A.3): F_stic is the
//! *resisting* force, entering the vehicle-speed row as −F_stic/m_v through
//! B_d, so the minus sign of (6.18) is folded into B_d:
//! F_stic = min(|F_w|, F_stationary)·sgn(F_w) at standstill,
//! F_stic = F_moving·sgn(v_v) when moving.

use super::block::{Block, Constant};
use super::frame::Field;
use crate::cpu::Arith;
use crate::cpu::{Op, Task};
use crate::q::{Iq, QFormat};

/// The estimators' format, I14Q18.
const Q: u32 = 18;
const KQ: QFormat = Iq::<Q>::FORMAT;

/// [`StictionConstants::stationary_per_kg`].
pub const STATIONARY_PER_KG: Constant =
    Constant::scalar("stiction.stationary_per_kg_fw", KQ, "(6.17) C_r0 g r/n");
/// [`StictionConstants::moving_per_kg`].
pub const MOVING_PER_KG: Constant = Constant::scalar(
    "stiction.moving_per_kg_fw",
    KQ,
    "(6.17) C_r0 C_r0-scaler g r/n",
);
/// [`StictionConstants::standstill_rpm`].
pub const STANDSTILL: Constant =
    Constant::scalar("stiction.standstill_rpm", KQ, "(6.18) |v_v| = 0");

/// The ledger block the stiction input is charged to (inside the KF's
/// prediction).
pub const LEDGER: &str = "kf.stiction";

/// Its frame fields (shown inside the KF's, `super::kf::BLOCK`).
pub const FIELDS: &[Field] = &[
    Field::q(
        "f_stic",
        Q,
        "0.01 Nm",
        "stiction input F_stic, resisting (6.18)",
    ),
    Field::q(
        "stiction_stationary",
        Q,
        "0.01 Nm",
        "stationary stiction level (6.17)",
    ),
];

/// The stiction input (6.17, 6.18), run by the KF every 1 ms.
pub const BLOCK: Block = Block {
    name: "stiction",
    doc: "tyre-stiction input F_stic (§6.2.3, 6.17, 6.18)",
    rates: &[Task::Estimator],
    ledger: &[LEDGER],
    constants: &[STATIONARY_PER_KG, MOVING_PER_KG, STANDSTILL],
    fields: &[FIELDS],
    parts: &[],
};

/// Calibration constants of the stiction input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StictionConstants<A: Arith> {
    /// `C_r0 · g · (r/n) · 100`: stationary stiction per kg of vehicle mass,
    /// in 0.01 Nm at the motor (6.17).
    pub stationary_per_kg: A::Num<Q>,
    /// `C_r0 · C_r0-scaler · g · (r/n) · 100`: moving stiction per kg (6.17).
    pub moving_per_kg: A::Num<Q>,
    /// A vehicle speed below this (motor rpm) counts as `|v_v| = 0` in (6.18).
    pub standstill_rpm: A::Num<Q>,
}

/// The two stiction levels of (6.17) for the current mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stiction<A: Arith> {
    pub stationary: A::Num<Q>,
    pub moving: A::Num<Q>,
    standstill: A::Num<Q>,
}

impl<A: Arith> Stiction<A> {
    /// The levels for a vehicle of `mass_kg` (I16Q16) (6.17): two multiplies.
    pub fn for_mass(cpu: &mut A, c: &StictionConstants<A>, mass_kg: A::Num<16>) -> Stiction<A> {
        let stationary = cpu.mpy_iqx::<Q, 16, Q>(c.stationary_per_kg, mass_kg);
        let moving = cpu.mpy_iqx::<Q, 16, Q>(c.moving_per_kg, mass_kg);
        cpu.charge(Op::Store);
        cpu.charge(Op::Store);
        Stiction {
            stationary,
            moving,
            standstill: c.standstill_rpm,
        }
    }

    /// Writes its [`FIELDS`]: `f_stic` the last input (6.18) and the
    /// stationary level.
    #[inline(always)]
    pub fn export(&self, f_stic: A::Num<Q>, put: &mut impl FnMut(A::Value)) {
        put(A::export::<Q>(f_stic));
        put(A::export::<Q>(self.stationary));
    }

    /// F_stic (6.18), resisting: at standstill it balances the force at the
    /// wheels up to the stationary level; moving, it opposes the velocity at
    /// the moving level. `wheel_force` is the motor torque referred to the
    /// wheels, in the same units (0.01 Nm at the motor).
    ///
    /// Inline: called once, from the prediction, whose ledger state then
    /// stays in registers across it (as a call, the state went through
    /// memory and back on every step).
    #[inline(always)]
    pub fn input(&self, cpu: &mut A, wheel_force: A::Num<Q>, vehicle_rpm: A::Num<Q>) -> A::Num<Q> {
        let speed = cpu.abs(vehicle_rpm);
        if cpu.lt(speed, self.standstill) {
            let force = cpu.abs(wheel_force);
            let level = if cpu.lt(force, self.stationary) {
                force
            } else {
                self.stationary
            };
            if cpu.lt(wheel_force, A::zero()) {
                cpu.neg(level)
            } else {
                level
            }
        } else if cpu.lt(vehicle_rpm, A::zero()) {
            cpu.neg(self.moving)
        } else {
            self.moving
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::{CostTable, Cpu};
    use crate::q::I14Q18;

    /// A real value in I14Q18 (host-side test helper).
    macro_rules! q {
        ($x:expr) => {
            I14Q18::from_f64($x).unwrap()
        };
    }

    #[test]
    fn levels_and_signs_follow_6_18() {
        let mut cpu = Cpu::new(&CostTable::shipped());
        let c = StictionConstants {
            stationary_per_kg: q!(0.2953),
            moving_per_kg: q!(0.7 * 0.2953),
            standstill_rpm: q!(1.0),
        };
        let s = Stiction::<Cpu>::for_mass(&mut cpu, &c, crate::q::I16Q16::from_f64(482.5).unwrap());
        assert!((s.stationary.to_f64() - 142.48).abs() < 0.01, "{s:?}");
        assert!((s.moving.to_f64() - 0.7 * 142.48).abs() < 0.01, "{s:?}");
        // standstill, small push: balanced exactly (resisting force = push)
        assert_eq!(s.input(&mut cpu, q!(50.0), q!(0.0)), q!(50.0));
        assert_eq!(s.input(&mut cpu, q!(-50.0), q!(0.5)), q!(-50.0));
        // standstill, big push: clamped to the stationary level
        assert_eq!(s.input(&mut cpu, q!(1000.0), q!(0.0)), s.stationary);
        // moving: opposes the velocity whatever the torque
        assert_eq!(s.input(&mut cpu, q!(1000.0), q!(300.0)), s.moving);
        assert_eq!(s.input(&mut cpu, q!(1000.0), q!(-300.0)), cpu.neg(s.moving));
    }
}
