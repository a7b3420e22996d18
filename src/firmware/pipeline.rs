//! The pipelines: estimators wired to the task rates (§1.4.2, §6.2.5).
//!
//! - 125 µs: the torque demand is latched;
//! - 1 ms: mass-correction rows (when one is in progress), then the KF
//!   prediction with the latched torque;
//! - 5 ms: the traction-loss detector reads the Hall speed and the
//!   accelerometer (§7.4.2); the Hall speed sample corrects the KF (or, in a
//!   slip, only sets its motor speed); with `kf5-rls`, the RLS updates and a
//!   selected mass starts the Jacobian correction.

use super::block::Block;
use super::frame::Field;
use super::kf::{self, KfInputs, Layout, Mode, SwitchedKf, KF4, KF5, KF6, Q};
use super::mass_correction::{self, MassCorrection};
use super::rls::{self, Rls, RlsOutcome};
use super::traction::{self, Traction, TractionOutcome};
use crate::cpu::scheduler::FAST_SLOTS_PER_FRAME;
use crate::cpu::{Arith, BlockId, Firmware, Op, Task};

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

    /// The declaration of a pipeline: its filter and its blocks, in frame
    /// order (each block declares its constants, fields, rates and ledger
    /// blocks, `super::block`).
    pub const fn declaration(self) -> (Filter, &'static [&'static Block]) {
        match self {
            PipelineKind::Kf5 => (Filter::Kf5, FILTER_BLOCKS),
            PipelineKind::Kf5Rls => (Filter::Kf5, MASS_BLOCKS),
            PipelineKind::Kf4 => (Filter::Kf4, FILTER_BLOCKS),
            PipelineKind::Kf6 => (Filter::Kf6, FILTER_BLOCKS),
            PipelineKind::Kf4Rls => (Filter::Kf4, MASS_BLOCKS),
        }
    }

    /// The filter it runs.
    pub const fn filter(self) -> Filter {
        self.declaration().0
    }

    /// Its blocks, in frame order.
    pub const fn blocks(self) -> &'static [&'static Block] {
        self.declaration().1
    }

    /// Whether the mass estimation (§6.3: the RLS and the Jacobian
    /// correction) rides on its filter.
    pub fn estimates_mass(self) -> bool {
        self.blocks().iter().any(|b| b.name == rls::BLOCK.name)
    }

    /// Its frame's fields, in snapshot (and trace column) order: the
    /// filter's states and their pending corrections (named by its
    /// [`Layout`]), then each block's fields in block order.
    pub fn fields(self) -> Vec<Field> {
        let l = self.filter().layout();
        let mut f = Vec::new();
        for (name, unit) in l.names.iter().zip(l.units) {
            f.push(Field::q(name, Q, unit, "KF state"));
        }
        for (name, unit) in l.pending_names.iter().zip(l.units) {
            f.push(Field::q(
                name,
                Q,
                unit,
                "per-step share of the last correction",
            ));
        }
        f.extend(self.blocks().iter().flat_map(|b| b.frame_fields()).copied());
        f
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
    /// The Hall edge count, signed (the capture counter, wrapping);
    /// `None` where the recording has none.
    pub hall_edges: Option<i32>,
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
            hall_edges: None,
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
    kind: PipelineKind,
    torque_block: BlockId,
}

/// Room for one frame of any pipeline: [`Pipeline::snapshot`] writes a
/// frame's values at the start of a row of this many (a test holds every
/// pipeline's frame within it).
pub const ROW_ROOM: usize = 64;

/// The ledger block of the 125 µs torque latch.
pub const LEDGER_TORQUE_LATCH: &str = "torque.latch";

/// The 125 µs task: latches the torque demand of its slot (shown in the
/// KF's inputs, `super::kf::INPUT_FIELDS`).
pub const TORQUE_LATCH: Block = Block {
    name: "torque_latch",
    doc: "torque demand latched every 125 µs (§1.4.2)",
    rates: &[Task::Fast],
    ledger: &[LEDGER_TORQUE_LATCH],
    constants: &[],
    fields: &[],
    parts: &[],
};

/// A filter alone: the blocks of `kf5`, `kf4`, `kf6`, in frame order.
const FILTER_BLOCKS: &[&Block] = &[&TORQUE_LATCH, &kf::BLOCK, &traction::BLOCK];

/// A filter with the mass estimation riding on it (`kf5-rls`, `kf4-rls`).
const MASS_BLOCKS: &[&Block] = &[
    &TORQUE_LATCH,
    &kf::BLOCK,
    &rls::BLOCK,
    &mass_correction::BLOCK,
    &traction::BLOCK,
];

/// Every field name any pipeline's frame can have (for checking tolerance
/// files).
pub fn all_field_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = PipelineKind::ALL
        .iter()
        .flat_map(|p| p.fields())
        .map(|f| f.name)
        .collect();
    names.sort_unstable();
    names.dedup();
    names
}

impl<A: Arith, const N: usize, const T: usize, const M: usize> Pipeline<A, N, T, M> {
    /// A filter alone, or with mass estimation, as pipeline `kind`.
    pub fn new(
        ar: &mut A,
        kind: PipelineKind,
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
            kind,
            torque_block: ar.register_block(LEDGER_TORQUE_LATCH),
        }
    }

    /// The 125 µs task's work: the torque demand of `slot` latched.
    #[inline(always)]
    fn latch_torque(&mut self, ar: &mut A, slot: u8) {
        ar.charge(Op::Load);
        self.torque_demand = self.inputs.torque[slot as usize];
        ar.charge(Op::Store);
    }

    /// The frame's fields, in snapshot order ([`PipelineKind::fields`]).
    pub fn fields(&self) -> Vec<Field> {
        self.kind.fields()
    }

    /// Writes the frame into the first values of `out`: one value per field
    /// of [`Pipeline::fields`], each block its own fields, in block order
    /// (the rest of `out` is left as it is). `out` has room for any
    /// pipeline's frame ([`ROW_ROOM`]), so no write needs a bounds check:
    /// each index is masked into the room, and the frame's width is at most
    /// the room (`names_are_the_cli_values_and_sizes_the_layouts`). One
    /// function, each block's export inlined into it (so each index is a
    /// constant): not inlined into the replay's loop, where the exports
    /// were left as calls through the closure.
    #[inline(never)]
    pub fn snapshot(&self, out: &mut [A::Value; ROW_ROOM]) {
        let mut j = 0;
        let mut put = |v: A::Value| {
            out[j % ROW_ROOM] = v;
            j += 1;
        };
        let inputs = KfInputs {
            torque_demand: self.torque_demand,
            hall_rpm: self.inputs.hall_rpm,
            hall_fresh: self.inputs.hall_fresh,
            brakes: self.inputs.brakes,
        };
        self.kf.export(&inputs, &mut put);
        if let Some((rls, mc)) = &self.mass {
            rls.export(&mut put);
            mc.export(&mut put);
        }
        self.traction.export(self.inputs.accel, &mut put);
        debug_assert_eq!(j, self.kind.fields().len(), "one value per field");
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
        // the latch is straight code: every slot costs the same
        ar.block_each_alike(block, slots, |ar, slot| self.latch_torque(ar, slot));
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
        let v_v = self.kf.x[SwitchedKf::<A, N, T, M>::LAYOUT.v_v];
        // a held vehicle (brakes, or stiction at a standstill) has no slip
        let held = self.kf.braked || self.kf.at_standstill();
        let contact = self.kf.mode == Mode::Contact && !held;
        let fresh = self.inputs.hall_fresh;
        if ar.branch(self.kf.at_standstill()) {
            self.traction.at_rest(ar);
        }
        self.traction.brakes = self.inputs.brakes;
        let outcome = self.traction.update(
            ar,
            hall,
            fresh,
            v_v,
            self.inputs.accel,
            contact,
            self.torque_demand,
        );
        let mut restart = false;
        if let TractionOutcome::Regained(v) = outcome {
            self.kf.restart_vehicle_speed(ar, v);
            restart = ar.branch(self.traction.confirmed());
            if restart {
                self.kf.unwind_shaft(ar);
            }
        }
        // the window a confirmed slip ends is still the slip's for the
        // filter: the Hall sample sets ωm and corrects nothing, so the
        // restart is the accelerometer's vv with the measured ωm (between
        // Hall samples the slip's open-loop prediction of ωm drifted by up
        // to 250 rpm from it, and the restart's first correction, or a
        // backlash that followed it, carried that into vv); the measured
        // position restarts from θm
        if SwitchedKf::<A, N, T, M>::LAYOUT.accel_in_backlash {
            self.kf.vehicle_accel =
                self.traction
                    .step_speed(ar, self.inputs.accel, self.kf.c.one_fifth);
        }
        self.kf.slipping = self.traction.slipping || restart;
        self.kf.slip_speed = self.traction.v_accel;
        self.kf
            .measure(ar, hall, self.inputs.hall_fresh, self.inputs.hall_edges);
        self.kf.slipping = self.traction.slipping;
        if restart {
            self.kf.realign_measured_position(ar);
        }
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
        for k in PipelineKind::ALL {
            assert!(
                k.fields().len() <= ROW_ROOM,
                "{k}'s frame fits the row room"
            );
        }
        for f in Filter::ALL {
            let (n, t, _) = f.sizes();
            assert_eq!(f.layout().names.len(), n);
            assert_eq!(t, if f.wrapping_positions() { n + 1 } else { n + 2 });
        }
    }
}
