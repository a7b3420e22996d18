//! Jacobian mass correction of a switched KF (thesis §6.3.5–6.3.6,
//! eqs. 6.51–6.55): once the RLS selects a mass, A_d,co, A_d,bl, B_d and
//! K_d,co are moved from their no-load values along offline Jacobians,
//! linearly in the inverse mass:
//!
//! `M = M_no-load + J_M × δ`,  δ = 1/m_v − 1/m_v,no-load
//!
//! with m_v the model mass: the body mass the RLS selects (6.42, 6.51) plus
//! the wheel-referred rotating inertia, the mass the calibration's Jacobians
//! are taken against. δ is of order 1e-3 1/kg, so it is held in Q28: with m_v in I16Q16, the raw
//! result of `_IQ16div(4096, m_v)` *is* 1/m_v in Q28, and the products
//! J × δ are `_IQ28rmpy(J, δ)` into Q18. The correction is applied as row jobs (each row of each of the
//! three matrices); `rows_per_step` of them per 1 ms step spreads the cost
//! over several frames, as §7.3.4 suggests, or all at once.
//!
//! # Rounding: the losses of a corrected row
//!
//! A change J × δ is a few LSB of Q18 against entries of 10⁵ LSB, so how
//! it is rounded matters where entries cancel. At a steady speed
//! (ω_m = v_v, the shaft's twist constant) a row of A_d,co (6.52) acts on
//! the speeds only through the sum of its ω_m and v_v coefficients, and
//! that sum minus the diagonal's 1 is all that is left of the losses in
//! the row: b_v T/m_v in the v_v row (§5.3.2, about 13 LSB for kf5), where
//! each coefficient alone is 100 to 10⁴ times larger. The offset ω_m − v_v
//! the filter settles at is that sum's error over the ω_m coefficient
//! (c_g T/(m_v n r), 158 LSB), so one LSB of it is 0.6 % of the speed.
//! Two things keep it within half an LSB of the f64 twin's:
//!
//! - every product J × δ is rounded to nearest (`_IQ28rmpy`, TI's called
//!   routine, priced as such: `docs/cost-model.md`), where `_IQmpyIQX`
//!   truncates toward −∞ and so biases every corrected entry by half an
//!   LSB on average, and the pairs that cancel (+J on Δ, −J on θbl) by a
//!   whole one;
//! - in the rows of A_d,co and A_d,bl that have both, the v_v coefficient
//!   is set so that the ω_m and v_v coefficients sum to their nominal sum
//!   plus the rounded change of the sum, (J_ω + J_v) × δ, one rounding in
//!   place of two. A −8 kg selection changes the kf5 v_v row's sum by
//!   −0.20 LSB: truncated separately +2.42 → 2 and −2.62 → −3, rounded
//!   separately 2 and −3, both −1 LSB, +0.45 % of the speed (+22 rpm at
//!   5000 rpm) where the twin stayed on the truth; as one sum, 0.

use super::block::{Block, Constant};
use super::frame::Field;
use super::kf::{Layout, Rows, SwitchedKf, Q};
use crate::cpu::{Arith, BlockId, Op, Task};
use crate::q::{Iq, QFormat};

const KQ: QFormat = Iq::<Q>::FORMAT;

/// [`Jacobians::contact`].
pub const CONTACT_ROWS: Constant =
    Constant::rows("mass_correction.contact_rows", KQ, "(6.47), (6.49)");
/// [`Jacobians::backlash`].
pub const BACKLASH_ROWS: Constant =
    Constant::rows("mass_correction.backlash_rows", KQ, "(6.48), (6.49)");
/// [`Jacobians::gain`].
pub const GAIN: Constant = Constant::gain("mass_correction.j_k", KQ, "(6.50)");
/// [`Jacobians::q28_numerator`].
pub const Q28_NUMERATOR: Constant = Constant::scalar(
    "mass_correction.q28_numerator",
    Iq::<16>::FORMAT,
    "(6.51) _IQ16div(4096, m)",
);
/// [`Jacobians::rotating_equivalent_kg`].
pub const ROTATING_EQUIVALENT: Constant = Constant::scalar(
    "mass_correction.rotating_equivalent_kg",
    Iq::<16>::FORMAT,
    "(6.51) m_v − m_body",
);
/// [`Jacobians::inverse_unloaded`].
pub const INVERSE_UNLOADED: Constant = Constant::scalar(
    "mass_correction.inverse_model_mass_no_load",
    Iq::<DQ>::FORMAT,
    "(6.52)–(6.55) 1/m_v,no-load",
);

/// The ledger block of the correction.
pub const LEDGER: &str = "kf.mass_correction";

/// Corrections started.
pub const CORRECTIONS: Field = Field::count("corrections", "Jacobian corrections started");

/// Its frame fields, after the RLS's.
pub const FIELDS: &[Field] = &[
    Field::q(
        "correction_delta",
        DQ,
        "1/kg",
        "δ = 1/m_v − 1/m_v,no-load of the Jacobian correction (6.52-6.55)",
    ),
    Field::count(
        "correction_next_job",
        "next row job of the correction (3 N = done)",
    ),
    CORRECTIONS,
];

/// The Jacobian mass correction (§6.3.5–6.3.6): begun every 5 ms a mass is
/// selected, its row jobs applied before the 1 ms prediction.
pub const BLOCK: Block = Block {
    name: "mass_correction",
    doc: "Jacobian mass correction of the filter's matrices (§6.3.5–6.3.6)",
    rates: &[Task::Estimator, Task::Slow],
    ledger: &[LEDGER],
    constants: &[
        CONTACT_ROWS,
        BACKLASH_ROWS,
        GAIN,
        Q28_NUMERATOR,
        ROTATING_EQUIVALENT,
        INVERSE_UNLOADED,
    ],
    fields: &[FIELDS],
    parts: &[],
};

/// The offline Jacobians, in the same row form as the filter's matrices.
#[derive(Debug, Clone, PartialEq)]
pub struct Jacobians<A: Arith, const N: usize, const T: usize, const M: usize> {
    pub contact: Rows<A, N, T>,
    pub backlash: Rows<A, N, T>,
    pub gain: [[A::Num<Q>; M]; N],
    /// 4096 in Q16: `_IQ16div(4096, m)` has the raw bits of 1/m in Q28.
    pub q28_numerator: A::Num<16>,
    /// m_v − m_body: the wheel-referred rotating inertia as mass, kg.
    pub rotating_equivalent_kg: A::Num<16>,
    /// 1/m_v,no-load in Q28.
    pub inverse_unloaded: A::Num<DQ>,
}

/// The format of δ and inverse masses, Q28.
pub const DQ: u32 = 28;

/// The no-load matrices and a correction in progress.
#[derive(Debug, Clone, PartialEq)]
pub struct MassCorrection<A: Arith, const N: usize, const T: usize, const M: usize> {
    pub jacobians: Jacobians<A, N, T, M>,
    nominal_contact: Rows<A, N, T>,
    nominal_backlash: Rows<A, N, T>,
    nominal_gain: [[A::Num<Q>; M]; N],
    /// δ of the correction being applied, 1/kg in Q28.
    pub delta: A::Num<DQ>,
    /// The next row job (`3 N` when idle).
    pub next_job: u8,
    pub rows_per_step: u8,
    /// Corrections started so far.
    pub corrections: u32,
    /// The row terms of ω_m and v_v, whose coefficients the A_d rows
    /// correct as one sum (module documentation).
    speed_terms: (usize, usize),
    block: BlockId,
}

impl<A: Arith, const N: usize, const T: usize, const M: usize> MassCorrection<A, N, T, M> {
    /// Row jobs of one correction: every row of contact, backlash and gain.
    pub const JOBS: u8 = 3 * N as u8;

    /// Keeps the filter's current (no-load) matrices as the nominal ones.
    pub fn new(
        ar: &mut A,
        kf: &SwitchedKf<A, N, T, M>,
        jacobians: Jacobians<A, N, T, M>,
        rows_per_step: u8,
    ) -> Self {
        MassCorrection {
            jacobians,
            nominal_contact: kf.c.contact,
            nominal_backlash: kf.c.backlash,
            nominal_gain: kf.c.gain,
            delta: A::zero(),
            next_job: Self::JOBS,
            rows_per_step: rows_per_step.clamp(1, Self::JOBS),
            corrections: 0,
            speed_terms: speed_terms(&kf.c.layout),
            block: ar.register_block(LEDGER),
        }
    }

    /// Writes its [`FIELDS`].
    #[inline(always)]
    pub fn export(&self, put: &mut impl FnMut(A::Value)) {
        put(A::export::<DQ>(self.delta));
        put(A::export_count(self.next_job as u32));
        put(A::export_count(self.corrections));
    }

    /// Starts correcting for `mass_kg` (6.51): computes δ and the stiction
    /// levels of the new mass; the matrices follow in [`MassCorrection::step`].
    pub fn begin(&mut self, ar: &mut A, kf: &mut SwitchedKf<A, N, T, M>, mass_kg: A::Num<16>) {
        ar.block(self.block, |ar| {
            let model_mass = ar.add(mass_kg, self.jacobians.rotating_equivalent_kg);
            let inverse = ar.div(self.jacobians.q28_numerator, model_mass);
            let inverse = A::reinterpret::<16, DQ>(inverse);
            self.delta = ar.sub(inverse, self.jacobians.inverse_unloaded);
            ar.charge(Op::Store);
        });
        kf.set_mass(ar, mass_kg);
        self.next_job = 0;
        self.corrections += 1;
    }

    /// Applies the next `rows_per_step` row jobs (6.52–6.55).
    pub fn step(&mut self, ar: &mut A, kf: &mut SwitchedKf<A, N, T, M>) {
        if !ar.branch(self.next_job < Self::JOBS) {
            let j = &self.jacobians;
            ar.price_idle_mass_correction(self.block, || {
                let rows = j.contact.iter().chain(&j.backlash);
                let entries = rows.flatten().chain(j.gain.iter().flatten());
                let nonzero = entries.filter(|v| **v != A::zero()).count() as u32;
                (nonzero, (2 * N * T + N * M) as u32)
            });
            return;
        }
        ar.block(self.block, |ar| {
            let end = (self.next_job + self.rows_per_step).min(Self::JOBS);
            for job in self.next_job..end {
                let row = (job as usize) % N;
                match job as usize / N {
                    0 => correct_row(
                        ar,
                        &mut kf.c.contact[row],
                        &self.nominal_contact[row],
                        &self.jacobians.contact[row],
                        self.delta,
                        Some(self.speed_terms),
                    ),
                    1 => correct_row(
                        ar,
                        &mut kf.c.backlash[row],
                        &self.nominal_backlash[row],
                        &self.jacobians.backlash[row],
                        self.delta,
                        Some(self.speed_terms),
                    ),
                    _ => correct_row(
                        ar,
                        &mut kf.c.gain[row],
                        &self.nominal_gain[row],
                        &self.jacobians.gain[row],
                        self.delta,
                        None,
                    ),
                }
            }
            self.next_job = end;
        });
        // the prediction's rows moved: their shape with them
        kf.rows_changed();
    }

    /// Whether a correction is still being applied.
    pub fn in_progress(&self) -> bool {
        self.next_job < Self::JOBS
    }
}

/// The row terms of ω_m and v_v ([`Layout::term`]).
fn speed_terms(layout: &Layout) -> (usize, usize) {
    (layout.term(layout.omega_m), layout.term(layout.v_v))
}

/// `row = nominal + jacobian × δ` (6.52–6.55), each product rounded to
/// nearest, skipping entries whose Jacobian is zero (terms the code does
/// not contain). With `pair = Some((ω, v))` and both Jacobians non-zero,
/// entry v is instead set so that entries ω and v sum to their nominal sum
/// plus the rounded change of the sum (module documentation): one more
/// add for J_ω + J_v, the same number of multiplies.
fn correct_row<A: Arith, const N: usize>(
    ar: &mut A,
    row: &mut [A::Num<Q>; N],
    nominal: &[A::Num<Q>; N],
    jacobian: &[A::Num<Q>; N],
    delta: A::Num<DQ>,
    pair: Option<(usize, usize)>,
) {
    let pair = pair.filter(|&(w, v)| jacobian[w] != A::zero() && jacobian[v] != A::zero());
    let mut change_w = A::zero();
    for t in 0..N {
        if jacobian[t] == A::zero() || pair.is_some_and(|(_, v)| t == v) {
            continue;
        }
        let change = ar.rmpy_iqx::<Q, DQ, Q>(jacobian[t], delta);
        row[t] = ar.add(nominal[t], change);
        ar.charge(Op::Store);
        if pair.is_some_and(|(w, _)| t == w) {
            change_w = change;
        }
    }
    if let Some((w, v)) = pair {
        let sum = ar.add(jacobian[w], jacobian[v]);
        let sum_change = ar.rmpy_iqx::<Q, DQ, Q>(sum, delta);
        let change_v = ar.sub(sum_change, change_w);
        row[v] = ar.add(nominal[v], change_v);
        ar.charge(Op::Store);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::{CostTable, Cpu, Plain};

    /// The kf5 contact v_v row (terms Δ, ωm, vv, θbl, Tm, F_stic) and its
    /// Jacobian row of the shipped calibration, raw I14Q18.
    const NOMINAL: [i32; 6] = [101561, 158, 261973, -101561, 1, -162];
    const JACOBIAN: [i32; 6] = [53719294, 83590, -90516, -53719294, 549, -85557];

    fn row(raw: [i32; 6]) -> [Iq<Q>; 6] {
        raw.map(Iq::from_raw)
    }

    /// δ (Q28) for a body mass, against the calibration's no-load model mass.
    fn delta(body_kg: f64) -> Iq<DQ> {
        let (rotating, no_load) = (46.544_217_687_074_82, 529.044_217_687_074_8);
        Iq::from_f64(1.0 / (body_kg + rotating) - 1.0 / no_load).unwrap()
    }

    fn corrected(ar: &mut impl Arith<Num<Q> = Iq<Q>, Num<DQ> = Iq<DQ>>, d: Iq<DQ>) -> [i32; 6] {
        let mut r = row(NOMINAL);
        correct_row(ar, &mut r, &row(NOMINAL), &row(JACOBIAN), d, Some((1, 2)));
        r.map(|v| v.raw())
    }

    /// The loss residual ωm + vv − 1 of the row (§5.3.2 b_v T/m_v, 6.52).
    fn residual(r: &[i32; 6]) -> i32 {
        r[1] + r[2] - (1 << Q)
    }

    /// A −8 kg selection changes the row's loss residual by −0.20 LSB: as one
    /// rounded sum it stays at −13, where two truncated products (or two
    /// rounded ones) made it −14, +0.45 % of the speed (module docs).
    #[test]
    fn the_speed_pair_carries_the_rounded_change_of_its_sum() {
        let d = delta(474.5);
        let exact = |t: usize| JACOBIAN[t] as f64 * d.raw() as f64 / (1u64 << DQ) as f64;
        assert!((exact(1) + exact(2) + 0.197).abs() < 0.01);
        let r = corrected(&mut Plain, d);
        assert_eq!(residual(&r), -13);
        let truncated = |t: usize| {
            NOMINAL[t]
                + Iq::<Q>::from_raw(JACOBIAN[t])
                    .mpy_iqx::<DQ, Q>(d)
                    .value
                    .raw()
        };
        assert_eq!(truncated(1) + truncated(2) - (1 << Q), -14);
        // every other entry is its rounded product; +J on Δ and −J on θbl
        // still cancel, as they do exactly
        for t in [0, 3, 4, 5] {
            assert_eq!(r[t], NOMINAL[t] + exact(t).round() as i32, "term {t}");
        }
        assert_eq!(r[0] + r[3], 0);
        // the ωm entry is its own rounded product
        assert_eq!(r[1], NOMINAL[1] + exact(1).round() as i32);
    }

    /// With 200 kg on board the residual follows b_v T/m_v within half an
    /// LSB of the exact correction, and the emulated CPU computes the same
    /// values as the plain integers, each product charged as `_IQrmpy`.
    #[test]
    fn a_heavy_correction_keeps_the_residual_within_half_an_lsb() {
        let d = delta(682.5);
        let exact: f64 = [1, 2]
            .iter()
            .map(|&t| NOMINAL[t] as f64 + JACOBIAN[t] as f64 * d.raw() as f64 / (1u64 << DQ) as f64)
            .sum::<f64>()
            - (1 << Q) as f64;
        let plain = corrected(&mut Plain, d);
        assert!(
            (residual(&plain) as f64 - exact).abs() <= 0.5,
            "{plain:?} {exact}"
        );
        let table = CostTable::shipped();
        let mut cpu = Cpu::new(&table);
        assert_eq!(corrected(&mut cpu, d), plain);
        // five entries and the pair's sum, each `_IQ28rmpy`, add, store;
        // the pair's J_ω + J_v and its difference two adds more
        let c = |op| table.cycles(op);
        let expected = 6 * c(Op::IqRmpy) + 8 * c(Op::Add) + 6 * c(Op::Store);
        assert_eq!(cpu.ledger().frame_cycles(), expected);
    }
}
