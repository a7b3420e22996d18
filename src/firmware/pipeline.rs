//! The pipelines: estimators wired to the task rates (§1.4.2, §6.2.5).
//!
//! - 125 µs: the torque demand is latched;
//! - 1 ms: mass-correction rows (when one is in progress), then the kf5
//!   prediction with the latched torque;
//! - 5 ms: the Hall speed sample corrects kf5; with `kf5-rls`, the RLS
//!   updates and a selected mass starts the Jacobian correction.

use super::frame::Field;
use super::kf5::{self, Kf5, Mode};
use super::mass_correction::MassCorrection;
use super::rls::{Rls, RlsOutcome};
use crate::cpu::scheduler::FAST_SLOTS_PER_FRAME;
use crate::cpu::{Arith, BlockId, Firmware, Op};

/// The pipelines a replay can run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum PipelineKind {
    /// 5-state switched steady-state KF, no-load matrices.
    Kf5,
    /// kf5 with the RLS mass estimator and Jacobian correction.
    Kf5Rls,
}

impl PipelineKind {
    pub const ALL: [PipelineKind; 2] = [PipelineKind::Kf5, PipelineKind::Kf5Rls];

    pub const fn name(self) -> &'static str {
        match self {
            PipelineKind::Kf5 => "kf5",
            PipelineKind::Kf5Rls => "kf5-rls",
        }
    }

    /// Parses a pipeline name; the error lists the known ones.
    pub fn parse(name: &str) -> Result<PipelineKind, String> {
        PipelineKind::ALL.iter().copied().find(|p| p.name() == name).ok_or_else(|| {
            let known: Vec<&str> = PipelineKind::ALL.iter().map(|p| p.name()).collect();
            format!("unknown pipeline `{name}` (known: {})", known.join(", "))
        })
    }
}

/// One frame's inputs: the torque demand of each 125 µs slot (0.01 Nm at the
/// motor) and the latest 5 ms Hall speed (motor rpm), I14Q18.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInputs<A: Arith> {
    pub torque: [A::Num<{ kf5::Q }>; FAST_SLOTS_PER_FRAME as usize],
    pub hall_rpm: A::Num<{ kf5::Q }>,
}

impl<A: Arith> Default for FrameInputs<A> {
    fn default() -> Self {
        FrameInputs {
            torque: [A::zero(); FAST_SLOTS_PER_FRAME as usize],
            hall_rpm: A::zero(),
        }
    }
}

/// kf5, optionally with RLS and mass correction.
#[derive(Debug, Clone)]
pub struct Kf5Pipeline<A: Arith> {
    pub kf: Kf5<A>,
    pub mass: Option<(Rls<A>, MassCorrection<A>)>,
    pub inputs: FrameInputs<A>,
    /// The torque demand latched by the 125 µs task.
    pub torque_demand: A::Num<{ kf5::Q }>,
    torque_block: BlockId,
}

const KF5_FIELDS: &[Field] = &[
    Field::q("theta_m", 18, "rpm·s", "motor position θm (6.19)"),
    Field::q("omega_m", 18, "rpm", "motor speed ωm"),
    Field::q("d_v", 18, "rpm·s", "vehicle distance dv, referred to the motor"),
    Field::q("v_v", 18, "rpm", "vehicle speed vv, referred to the motor"),
    Field::q("theta_bl", 18, "rpm·s", "backlash position θbl"),
    Field::q("pending_theta_m", 18, "rpm·s", "per-step share of the last correction, θm"),
    Field::q("pending_omega_m", 18, "rpm", "per-step share of the last correction, ωm"),
    Field::q("pending_d_v", 18, "rpm·s", "per-step share of the last correction, dv"),
    Field::q("pending_v_v", 18, "rpm", "per-step share of the last correction, vv"),
    Field::q("pending_theta_bl", 18, "rpm·s", "per-step share of the last correction, θbl"),
    Field::count("pending_steps", "1 ms steps of the last correction still to apply"),
    Field::flag("backlash", "mode: 0 contact, 1 backlash (6.26)"),
    Field::count("mode_switches", "mode changes so far"),
    Field::q("theta_measured", 18, "rpm·s", "measured position, the integral of the Hall speed"),
    Field::q("f_stic", 18, "0.01 Nm", "stiction input F_stic (6.18)"),
    Field::q("stiction_stationary", 18, "0.01 Nm", "stationary stiction level (6.17)"),
    Field::q("torque_demand", 18, "0.01 Nm", "torque demand latched by the 125 µs task"),
    Field::q("hall_rpm", 18, "rpm", "latest Hall speed sample"),
];

const RLS_FIELDS: &[Field] = &[
    Field::q("rls_theta", 23, "1/(kg m²)", "RLS parameter Θ = 1/J_total (6.41)"),
    Field::q("rls_p", 23, "", "RLS covariance P (6.46)"),
    Field::q("rls_gain", 23, "", "RLS gain K (6.44)"),
    Field::q("rls_torque_x1", 23, "Nm", "torque pre-filter x[k-1]"),
    Field::q("rls_torque_x2", 23, "Nm", "torque pre-filter x[k-2]"),
    Field::q("rls_torque_y1", 23, "Nm", "torque pre-filter y[k-1]"),
    Field::q("rls_torque_y2", 23, "Nm", "torque pre-filter y[k-2]"),
    Field::q("rls_accel_x1", 23, "rad/s²", "acceleration pre-filter x[k-1]"),
    Field::q("rls_accel_x2", 23, "rad/s²", "acceleration pre-filter x[k-2]"),
    Field::q("rls_accel_y1", 23, "rad/s²", "acceleration pre-filter y[k-1]"),
    Field::q("rls_accel_y2", 23, "rad/s²", "acceleration pre-filter y[k-2]"),
    Field::q("rls_mass", 18, "kg", "mass from Θ (6.42)"),
    Field::q("selected_mass", 18, "kg", "selected mass (unloaded until one is selected)"),
    Field::flag("mass_selected", "a mass has been selected"),
    Field::flag("rls_enabled", "torque and acceleration above the enable thresholds"),
    Field::count("rls_steady_samples", "consecutive samples changing less than the selection limit"),
    Field::count("rls_stationary_samples", "consecutive stationary samples"),
    Field::count("rls_recoveries", "re-initialisations after Θ left its range"),
    Field::q("correction_delta", 28, "1/kg", "δ = 1/m_v − 1/m_v,no-load of the Jacobian correction (6.52-6.55)"),
    Field::count("correction_next_job", "next row job of the correction (15 = done)"),
    Field::count("corrections", "Jacobian corrections started"),
];

impl<A: Arith> Kf5Pipeline<A> {
    /// kf5 alone, or with mass estimation.
    pub fn new(ar: &mut A, kf: Kf5<A>, mass: Option<(Rls<A>, MassCorrection<A>)>) -> Self {
        Kf5Pipeline {
            kf,
            mass,
            inputs: FrameInputs::default(),
            torque_demand: A::zero(),
            torque_block: ar.register_block("torque.latch"),
        }
    }

    /// The frame's fields, in snapshot order.
    pub fn fields(&self) -> Vec<Field> {
        let mut f = KF5_FIELDS.to_vec();
        if self.mass.is_some() {
            f.extend_from_slice(RLS_FIELDS);
        }
        f
    }

    /// Writes the frame: one value per field of [`Kf5Pipeline::fields`].
    pub fn snapshot(&self, out: &mut [A::Value]) {
        let kf = &self.kf;
        let q = A::export::<18>;
        let head = [
            q(kf.x[0]),
            q(kf.x[1]),
            q(kf.x[2]),
            q(kf.x[3]),
            q(kf.x[4]),
            q(kf.pending[0]),
            q(kf.pending[1]),
            q(kf.pending[2]),
            q(kf.pending[3]),
            q(kf.pending[4]),
            A::export_count(kf.pending_steps as u32),
            A::export_count((kf.mode == Mode::Backlash) as u32),
            A::export_count(kf.mode_switches),
            q(kf.theta_measured),
            q(kf.f_stic),
            q(kf.stiction.stationary),
            q(self.torque_demand),
            q(self.inputs.hall_rpm),
        ];
        out[..head.len()].copy_from_slice(&head);
        if let Some((rls, mc)) = &self.mass {
            let r = A::export::<23>;
            let [tx1, tx2, ty1, ty2] = rls.torque_filter.memory;
            let [ax1, ax2, ay1, ay2] = rls.accel_filter.memory;
            let tail = [
                r(rls.theta),
                r(rls.p),
                r(rls.gain),
                r(tx1),
                r(tx2),
                r(ty1),
                r(ty2),
                r(ax1),
                r(ax2),
                r(ay1),
                r(ay2),
                q(rls.mass_kg),
                q(rls.selected_kg),
                A::export_count(rls.selected as u32),
                A::export_count(rls.enabled as u32),
                A::export_count(rls.steady_samples as u32),
                A::export_count(rls.stationary_samples as u32),
                A::export_count(rls.recoveries),
                A::export::<28>(mc.delta),
                A::export_count(mc.next_job as u32),
                A::export_count(mc.corrections),
            ];
            out[head.len()..head.len() + tail.len()].copy_from_slice(&tail);
        }
    }
}

impl<A: Arith> Firmware<A> for Kf5Pipeline<A> {
    fn fast(&mut self, ar: &mut A, slot: u8) {
        ar.block(self.torque_block, |ar| {
            ar.charge(Op::Load);
            self.torque_demand = self.inputs.torque[slot as usize];
            ar.charge(Op::Store);
        });
    }

    fn estimator(&mut self, ar: &mut A) {
        if let Some((_, correction)) = &mut self.mass {
            correction.step(ar, &mut self.kf);
        }
        self.kf.predict(ar, self.torque_demand);
    }

    fn slow(&mut self, ar: &mut A) {
        let hall = self.inputs.hall_rpm;
        self.kf.measure(ar, hall);
        if let Some((rls, correction)) = &mut self.mass {
            match rls.update(ar, self.torque_demand, hall) {
                RlsOutcome::Selected => correction.begin(ar, &mut self.kf, rls.selected_kg),
                RlsOutcome::Reset => correction.begin(ar, &mut self.kf, rls.c.unloaded_mass_kg),
                RlsOutcome::Nothing => {}
            }
        }
    }
}
