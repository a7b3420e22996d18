//! The pipelines: estimators wired to the task rates (§1.4.2, §6.2.5).
//!
//! - 125 µs: the torque demand is latched;
//! - 1 ms: mass-correction rows (when one is in progress), then the KF
//!   prediction with the latched torque;
//! - 5 ms: the traction-loss detector reads the Hall speed and the
//!   accelerometer (§7.4.2); the Hall speed sample corrects the KF (or, in a
//!   slip, only sets its motor speed); with `kf5-rls`, the RLS updates and a
//!   selected mass starts the Jacobian correction.

use super::frame::Field;
use super::kf::{Layout, Mode, SwitchedKf, KF4, KF5, KF6, Q};
use super::mass_correction::MassCorrection;
use super::rls::{Rls, RlsOutcome};
use super::traction::{Traction, TractionOutcome};
use crate::cpu::scheduler::FAST_SLOTS_PER_FRAME;
use crate::cpu::{Arith, BlockId, Firmware, Op};

/// The Kalman filters a pipeline runs (§6.2, §6.5), each with its layout;
/// its sizes (states N, row terms T, measured outputs M) are
/// [`Filter::sizes`], and [`on_filter!`](crate::on_filter) instantiates
/// generic code at them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Filter {
    /// 5 states θm, ωm, dv, vv, θbl (6.19–6.25).
    Kf5,
    /// 6 states: kf5 plus F_load (6.62–6.68).
    Kf6,
    /// 4 states ωm, vv, θdiff, F_load (6.69–6.76).
    Kf4,
}

impl Filter {
    pub const ALL: [Filter; 3] = [Filter::Kf5, Filter::Kf6, Filter::Kf4];

    /// The model name its calibration is designed for (`kf5`).
    pub const fn name(self) -> &'static str {
        match self {
            Filter::Kf5 => "kf5",
            Filter::Kf6 => "kf6",
            Filter::Kf4 => "kf4",
        }
    }

    /// Where its state lives in the frame and how its positions wrap.
    pub const fn layout(self) -> Layout {
        match self {
            Filter::Kf5 => KF5,
            Filter::Kf6 => KF6,
            Filter::Kf4 => KF4,
        }
    }

    /// (N, T, M): states, terms of a prediction row, measured outputs.
    pub const fn sizes(self) -> (usize, usize, usize) {
        match self {
            Filter::Kf5 => (5, 6, 2),
            Filter::Kf6 => (6, 7, 2),
            Filter::Kf4 => (4, 6, 1),
        }
    }

    /// Number of states.
    pub const fn states(self) -> usize {
        self.sizes().0
    }

    /// Terms of a row of the prediction's row form: [Δ, the other states,
    /// T_m, F_stic] when positions wrap, else [x, T_m, F_stic].
    pub const fn row_terms(self) -> usize {
        self.sizes().1
    }

    /// Number of measured outputs.
    pub const fn outputs(self) -> usize {
        self.sizes().2
    }

    /// Whether the positions θm (state 0) and dv (state 2) wrap, so the
    /// prediction is held in position-difference form (`firmware::kf`).
    pub const fn wrapping_positions(self) -> bool {
        self.layout().wrapping_positions
    }

    /// Whether a pipeline runs the mass estimation (RLS and Jacobian
    /// correction, §6.3) on this filter: its calibration then carries the
    /// `mass_correction` and `rls` sections, and otherwise not.
    pub fn estimates_mass(self) -> bool {
        PipelineKind::ALL
            .iter()
            .any(|p| p.filter() == self && p.estimates_mass())
    }
}

impl std::fmt::Display for Filter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Calls `f::<…, N, T, M>(args)` at the sizes of the filter `filter`
/// ([`Filter::sizes`]): the one place a filter's sizes become const
/// generics. `on_filter!(kind.filter(), run_filter::<A>(ar, cal))`.
#[macro_export]
macro_rules! on_filter {
    ($filter:expr, $f:ident :: < $($t:ty),* > ( $($arg:expr),* $(,)? )) => {
        match $filter {
            $crate::firmware::pipeline::Filter::Kf5 => $f::<$($t,)* 5, 6, 2>($($arg),*),
            $crate::firmware::pipeline::Filter::Kf6 => $f::<$($t,)* 6, 7, 2>($($arg),*),
            $crate::firmware::pipeline::Filter::Kf4 => $f::<$($t,)* 4, 6, 1>($($arg),*),
        }
    };
    ($filter:expr, $f:ident ( $($arg:expr),* $(,)? )) => {
        $crate::on_filter!($filter, $f::<>($($arg),*))
    };
}

/// The pipelines a replay can run, declared once: each is a filter
/// ([`PipelineKind::filter`]) with, or without, the mass estimation riding
/// on it ([`PipelineKind::estimates_mass`]). The CLI's `--pipeline` values
/// and their help are these names and doc comments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum)]
pub enum PipelineKind {
    /// 5-state switched steady-state KF, no-load matrices (§6.2).
    Kf5,
    /// kf5 with the RLS mass estimator and Jacobian correction (§6.3).
    Kf5Rls,
    /// 4-state KF with load force (§6.5.2).
    Kf4,
    /// 6-state KF with load force (§6.5.1).
    Kf6,
    /// kf4 with the RLS mass estimator and Jacobian correction (§6.5.2, §6.3).
    Kf4Rls,
}

impl PipelineKind {
    pub const ALL: [PipelineKind; 5] = [
        PipelineKind::Kf5,
        PipelineKind::Kf5Rls,
        PipelineKind::Kf4,
        PipelineKind::Kf6,
        PipelineKind::Kf4Rls,
    ];

    /// Its filter and whether the RLS mass estimate and the Jacobian mass
    /// correction (§6.3) run after it: the declaration of a pipeline.
    pub const fn blocks(self) -> (Filter, bool) {
        match self {
            PipelineKind::Kf5 => (Filter::Kf5, false),
            PipelineKind::Kf5Rls => (Filter::Kf5, true),
            PipelineKind::Kf4 => (Filter::Kf4, false),
            PipelineKind::Kf6 => (Filter::Kf6, false),
            PipelineKind::Kf4Rls => (Filter::Kf4, true),
        }
    }

    /// The filter it runs.
    pub const fn filter(self) -> Filter {
        self.blocks().0
    }

    /// Whether the mass estimation (§6.3) rides on its filter.
    pub const fn estimates_mass(self) -> bool {
        self.blocks().1
    }

    /// Its name, `kf5-rls`: the CLI's value (clap's kebab case of the
    /// variant; a test holds them equal).
    pub const fn name(self) -> &'static str {
        match self {
            PipelineKind::Kf5 => "kf5",
            PipelineKind::Kf5Rls => "kf5-rls",
            PipelineKind::Kf4 => "kf4",
            PipelineKind::Kf6 => "kf6",
            PipelineKind::Kf4Rls => "kf4-rls",
        }
    }

    /// Parses a pipeline name; the error lists the known ones.
    pub fn parse(name: &str) -> Result<PipelineKind, String> {
        PipelineKind::ALL
            .iter()
            .copied()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                let known: Vec<&str> = PipelineKind::ALL.iter().map(|p| p.name()).collect();
                format!("unknown pipeline `{name}` (known: {})", known.join(", "))
            })
    }
}

impl std::fmt::Display for PipelineKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One frame's inputs: the torque demand of each 125 µs slot (0.01 Nm at the
/// motor) and the latest 5 ms Hall speed (motor rpm), I14Q18.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInputs<A: Arith> {
    pub torque: [A::Num<Q>; FAST_SLOTS_PER_FRAME as usize],
    pub hall_rpm: A::Num<Q>,
    /// A Hall edge arrived in the sample's 5 ms window.
    pub hall_fresh: bool,
    /// The brake switch (a digital input of the controller).
    pub brakes: bool,
    /// The latest accelerometer sample, m/s² (§5.1.5); `None` without an
    /// accelerometer.
    pub accel: Option<A::Num<Q>>,
}

impl<A: Arith> Default for FrameInputs<A> {
    fn default() -> Self {
        FrameInputs {
            torque: [A::zero(); FAST_SLOTS_PER_FRAME as usize],
            hall_rpm: A::zero(),
            hall_fresh: false,
            brakes: false,
            accel: None,
        }
    }
}

/// Mass estimation riding on a filter: the RLS and the Jacobian correction.
pub type MassEstimation<A, const N: usize, const T: usize, const M: usize> =
    (Rls<A>, MassCorrection<A, N, T, M>);

/// A switched KF, optionally with mass estimation.
#[derive(Debug, Clone)]
pub struct Pipeline<A: Arith, const N: usize, const T: usize, const M: usize> {
    pub kf: SwitchedKf<A, N, T, M>,
    pub mass: Option<MassEstimation<A, N, T, M>>,
    pub traction: Traction<A>,
    pub inputs: FrameInputs<A>,
    /// The torque demand latched by the 125 µs task.
    pub torque_demand: A::Num<Q>,
    torque_block: BlockId,
}

const KF_TAIL: &[Field] = &[
    Field::count(
        "pending_steps",
        "1 ms steps of the last correction still to apply",
    ),
    Field::flag("backlash", "mode: 0 contact, 1 backlash (6.26)"),
    Field::count("mode_switches", "mode changes so far"),
    Field::q(
        "theta_measured",
        18,
        "rpm·s",
        "measured position, the integral of the Hall speed (kf5, kf6)",
    ),
    Field::q(
        "theta_bl_used",
        18,
        "rpm·s",
        "θbl as (6.26) uses it: the state, or computed outside the filter (kf4)",
    ),
    Field::q(
        "f_stic",
        18,
        "0.01 Nm",
        "stiction input F_stic, resisting (6.18)",
    ),
    Field::q(
        "stiction_stationary",
        18,
        "0.01 Nm",
        "stationary stiction level (6.17)",
    ),
    Field::q(
        "torque_demand",
        18,
        "0.01 Nm",
        "torque demand latched by the 125 µs task",
    ),
    Field::q("hall_rpm", 18, "rpm", "latest Hall speed sample"),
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

/// The traction-loss detector's fields (`super::traction`), after
/// [`KF_TAIL`] and any mass estimation's.
const TRACTION_FIELDS: &[Field] = &[
    Field::q(
        "accel",
        18,
        "m/s²",
        "latest accelerometer sample (0 without an accelerometer)",
    ),
    Field::flag(
        "slipping",
        "traction lost: the filter runs open loop, vv from the accelerometer (§7.4.2)",
    ),
    Field::q(
        "v_accel",
        18,
        "rpm",
        "the vehicle speed the accelerometer carries through a slip",
    ),
    Field::q(
        "accel_bias",
        18,
        "rpm",
        "the accelerometer's learnt bias, per 5 ms window",
    ),
    Field::count("slip_windows", "5 ms windows of the present slip"),
];

const RLS_FIELDS: &[Field] = &[
    Field::q(
        "rls_theta",
        23,
        "p.u.",
        "RLS parameter Θ = J_unloaded/J_total, per unit (6.41)",
    ),
    Field::q("rls_p", 23, "", "RLS covariance P (6.46)"),
    Field::q("rls_gain", 23, "", "RLS gain K (6.44)"),
    Field::q(
        "rls_torque_x1",
        23,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter x[k-1]",
    ),
    Field::q(
        "rls_torque_x2",
        23,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter x[k-2]",
    ),
    Field::q(
        "rls_torque_y1",
        23,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter y[k-1]",
    ),
    Field::q(
        "rls_torque_y2",
        23,
        "p.u.",
        "net torque (per unit of 64 Nm) pre-filter y[k-2]",
    ),
    Field::q(
        "rls_accel_x1",
        23,
        "rad/s/sample",
        "speed-step (Δω) pre-filter x[k-1]",
    ),
    Field::q(
        "rls_accel_x2",
        23,
        "rad/s/sample",
        "speed-step (Δω) pre-filter x[k-2]",
    ),
    Field::q(
        "rls_accel_y1",
        23,
        "rad/s/sample",
        "speed-step (Δω) pre-filter y[k-1]",
    ),
    Field::q(
        "rls_accel_y2",
        23,
        "rad/s/sample",
        "speed-step (Δω) pre-filter y[k-2]",
    ),
    Field::q("rls_mass", 16, "kg", "mass from Θ (6.42)"),
    Field::q(
        "selected_mass",
        16,
        "kg",
        "selected mass (unloaded until one is selected)",
    ),
    Field::flag("mass_selected", "a mass has been selected"),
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
        16,
        "kg",
        "mass at the first sample of the current steady run",
    ),
    Field::count("rls_stationary_samples", "consecutive stationary samples"),
    Field::count(
        "rls_recoveries",
        "re-initialisations after Θ left its range",
    ),
    Field::flag(
        "rls_slipped",
        "the wheels spun in the present push (Θ above its range): no selection until it ends",
    ),
    Field::q(
        "correction_delta",
        28,
        "1/kg",
        "δ = 1/m_v − 1/m_v,no-load of the Jacobian correction (6.52-6.55)",
    ),
    Field::count(
        "correction_next_job",
        "next row job of the correction (3 N = done)",
    ),
    Field::count("corrections", "Jacobian corrections started"),
];

/// Every field name any pipeline's frame can have (for checking tolerance
/// files).
pub fn all_field_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Vec::new();
    for filter in Filter::ALL {
        let layout = filter.layout();
        names.extend(layout.names);
        names.extend(layout.pending_names);
    }
    names.extend(KF_TAIL.iter().map(|f| f.name));
    names.extend(RLS_FIELDS.iter().map(|f| f.name));
    names.extend(TRACTION_FIELDS.iter().map(|f| f.name));
    names.sort_unstable();
    names.dedup();
    names
}

impl<A: Arith, const N: usize, const T: usize, const M: usize> Pipeline<A, N, T, M> {
    /// A filter alone, or with mass estimation.
    pub fn new(
        ar: &mut A,
        kf: SwitchedKf<A, N, T, M>,
        mass: Option<MassEstimation<A, N, T, M>>,
        traction: Traction<A>,
    ) -> Self {
        Pipeline {
            kf,
            mass,
            traction,
            inputs: FrameInputs::default(),
            torque_demand: A::zero(),
            torque_block: ar.register_block("torque.latch"),
        }
    }

    /// The 125 µs task's work: the torque demand of `slot` latched.
    #[inline(always)]
    fn latch_torque(&mut self, ar: &mut A, slot: u8) {
        ar.charge(Op::Load);
        self.torque_demand = self.inputs.torque[slot as usize];
        ar.charge(Op::Store);
    }

    /// The frame's fields, in snapshot order.
    pub fn fields(&self) -> Vec<Field> {
        let l = self.kf.c.layout;
        let mut f = Vec::new();
        for i in 0..N {
            f.push(Field::q(l.names[i], Q, l.units[i], "KF state"));
        }
        for i in 0..N {
            f.push(Field::q(
                l.pending_names[i],
                Q,
                l.units[i],
                "per-step share of the last correction",
            ));
        }
        f.extend_from_slice(KF_TAIL);
        if self.mass.is_some() {
            f.extend_from_slice(RLS_FIELDS);
        }
        f.extend_from_slice(TRACTION_FIELDS);
        f
    }

    /// Writes the frame: one value per field of [`Pipeline::fields`].
    pub fn snapshot(&self, out: &mut [A::Value]) {
        let kf = &self.kf;
        let q = A::export::<Q>;
        let mut j = 0;
        let mut put = |v: A::Value| {
            out[j] = v;
            j += 1;
        };
        kf.x.iter().for_each(|&x| put(q(x)));
        kf.pending.iter().for_each(|&x| put(q(x)));
        put(A::export_count(kf.pending_steps as u32));
        put(A::export_count((kf.mode == Mode::Backlash) as u32));
        put(A::export_count(kf.mode_switches));
        put(q(kf.theta_measured));
        put(q(kf.theta_bl));
        put(q(kf.f_stic));
        put(q(kf.stiction.stationary));
        put(q(self.torque_demand));
        put(q(self.inputs.hall_rpm));
        put(A::export_count(self.inputs.hall_fresh as u32));
        put(A::export_count(kf.stale_windows as u32));
        put(A::export_count(self.inputs.brakes as u32));
        put(A::export_count(kf.braked as u32));
        if let Some((rls, mc)) = &self.mass {
            let r = A::export::<23>;
            put(r(rls.theta));
            put(r(rls.p));
            put(r(rls.gain));
            rls.torque_filter.memory.iter().for_each(|&x| put(r(x)));
            rls.accel_filter.memory.iter().for_each(|&x| put(r(x)));
            put(A::export::<16>(rls.mass_kg));
            put(A::export::<16>(rls.selected_kg));
            put(A::export_count(rls.selected as u32));
            put(A::export_count(rls.enabled as u32));
            put(A::export_count(rls.steady_samples as u32));
            put(A::export::<16>(rls.run_start_kg));
            put(A::export_count(rls.stationary_samples as u32));
            put(A::export_count(rls.recoveries));
            put(A::export_count(rls.slipped as u32));
            put(A::export::<28>(mc.delta));
            put(A::export_count(mc.next_job as u32));
            put(A::export_count(mc.corrections));
        }
        let t = &self.traction;
        put(q(self.inputs.accel.unwrap_or(A::zero())));
        put(A::export_count(t.slipping as u32));
        put(q(t.v_accel));
        put(q(t.bias));
        put(A::export_count(t.slip_windows as u32));
    }
}

impl<A: Arith, const N: usize, const T: usize, const M: usize> Firmware<A>
    for Pipeline<A, N, T, M>
{
    fn fast(&mut self, ar: &mut A, slot: u8) {
        ar.block(self.torque_block, |ar| self.latch_torque(ar, slot));
    }

    fn fast_slots(&mut self, ar: &mut A, slots: core::ops::Range<u8>) {
        let block = self.torque_block;
        ar.block_each(block, slots, |ar, slot| self.latch_torque(ar, slot));
    }

    fn estimator(&mut self, ar: &mut A) {
        if let Some((_, correction)) = &mut self.mass {
            correction.step(ar, &mut self.kf);
        }
        self.kf.brakes = self.inputs.brakes;
        self.kf.predict(ar, self.torque_demand);
    }

    fn slow(&mut self, ar: &mut A) {
        let hall = self.inputs.hall_rpm;
        let v_v = self.kf.x[self.kf.c.layout.v_v];
        // a held vehicle (brakes, or stiction at a standstill) has no slip
        let held = self.kf.braked || self.kf.at_standstill();
        let contact = self.kf.mode == Mode::Contact && !held;
        let fresh = self.inputs.hall_fresh;
        let outcome = self
            .traction
            .update(ar, hall, fresh, v_v, self.inputs.accel, contact);
        if let TractionOutcome::Regained(v) = outcome {
            self.kf.restart_vehicle_speed(ar, v);
        }
        self.kf.slipping = self.traction.slipping;
        self.kf.slip_speed = self.traction.v_accel;
        self.kf.measure(ar, hall, self.inputs.hall_fresh);
        if let Some((rls, correction)) = &mut self.mass {
            match rls.update(ar, self.torque_demand, hall) {
                RlsOutcome::Selected => correction.begin(ar, &mut self.kf, rls.selected_kg),
                RlsOutcome::Reset => correction.begin(ar, &mut self.kf, rls.c.unloaded_mass_kg),
                RlsOutcome::Nothing => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CLI values are the pipelines' names, and the sizes the layouts'.
    #[test]
    fn names_are_the_cli_values_and_sizes_the_layouts() {
        use clap::ValueEnum;
        for k in PipelineKind::ALL {
            let v = k.to_possible_value().unwrap();
            assert_eq!(v.get_name(), k.name());
            assert_eq!(PipelineKind::parse(k.name()), Ok(k));
        }
        assert_eq!(PipelineKind::value_variants(), PipelineKind::ALL);
        for f in Filter::ALL {
            let (n, t, _) = f.sizes();
            assert_eq!(f.layout().names.len(), n);
            assert_eq!(t, if f.wrapping_positions() { n + 1 } else { n + 2 });
        }
    }
}
