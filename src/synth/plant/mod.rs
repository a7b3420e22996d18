//! The vehicle plant (host side, f64): the full model of thesis chapter 4
//! with the parameters of chapter 5, integrated with a fixed step.
//!
//! Drivetrain: motor inertia/friction/stiction ([`motor`], 4.5, 4.6), gear
//! ratio (4.7, 4.8), Nordin backlash with axle stiffness and damping
//! ([`backlash`], 4.12–4.15), optional tyre torsional flex (three-mass,
//! k_w, c_w, §4.2.6, §5.3.1). Vehicle: drag, gradient and rolling
//! resistance ([`resistance`], 4.16–4.24), half-car suspension with load
//! transfer and torque reaction ([`suspension`], 4.25–4.50), rear-wheel
//! slip by the magic formula ([`tyre`], 4.51–4.53; front wheels free).
//!
//! Integration: RK4 ([`integrator`]) at a base step of 125 µs (the torque
//! update period of the firmware, §1.4.2), split into sub-steps no longer
//! than the backlash relaxation time c_g/k_g (so the low-damping case of
//! §4.2.5 stays stable). Stick/slip and brake modes are held over a
//! sub-step and re-evaluated after it.
//!
//! Brakes ([`brake`]): a friction torque at the front and rear wheels that
//! opposes their motion while they turn and, once the vehicle has stopped
//! on it, holds it up to its capacity (static, like the body stiction of
//! 4.22/4.23); the shaft still twists against held wheels (§5.2.2).

pub mod backlash;
pub mod brake;
pub mod driver;
pub mod integrator;
pub mod motor;
pub mod resistance;
pub mod sensors;
pub mod suspension;
pub mod tyre;

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::vehicle::{Cr2, Surface, Vehicle, G};
use motor::StickState;
use resistance::{Road, Rolling};
use suspension::{HalfCar, MassLayout, SuspensionRates};
use tyre::TyreCurve;

/// rad/s → rpm.
pub const RAD_S_TO_RPM: f64 = 30.0 / PI;

/// Model options a scenario may choose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelOptions {
    /// Tyre torsional flex k_w/c_w between axle and wheels (three-mass,
    /// §5.3.1). Off: the two-mass drivetrain of §5.3.2.
    pub three_mass: bool,
    /// Half-car suspension dynamics (§4.4). Off: static loads with
    /// quasi-static load transfer.
    pub suspension: bool,
    /// Rear tyre slip (§4.5). Off: the tyres always grip.
    pub tyre_slip: bool,
    /// Base integration step, µs (default 125).
    pub step_us: f64,
    /// First-order current-loop lag between demand and motor torque, ms
    /// (0 = none: torque equals demand, §5.1.3).
    pub current_loop_tau_ms: f64,
    /// The gearbox model: Nordin's physical model (the plant's model) or,
    /// for the §4.2.5 comparison only, the dead-zone model.
    pub backlash_model: BacklashModel,
}

/// Which gearbox backlash model the plant uses (§4.2.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BacklashModel {
    /// Nordin's physical model, eqs. 4.12–4.15.
    Physical,
    /// The dead-zone model, eq. 4.11 (wrong at high damping, §4.2.5).
    DeadZone,
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions {
            three_mass: false,
            suspension: true,
            tyre_slip: true,
            step_us: 125.0,
            current_loop_tau_ms: 0.0,
            backlash_model: BacklashModel::Physical,
        }
    }
}

/// Parameters derived once from the vehicle file, load and surface.
#[derive(Debug, Clone)]
pub struct Params {
    pub n: f64,
    pub r: f64,
    pub kg: f64,
    pub cg: f64,
    /// Half the backlash gap at the wheel side, rad.
    pub half_gap: f64,
    pub jm: f64,
    pub bm: f64,
    pub tstic_m: f64,
    /// Rear axle inertia (two-mass: with wheels; three-mass: without).
    pub js: f64,
    pub bs: f64,
    pub tstic_s: f64,
    pub jf: f64,
    pub bf: f64,
    pub kw: f64,
    pub cw: f64,
    /// Rear wheel pair inertia (three-mass only).
    pub jw: f64,
    pub t_peak: f64,
    pub p_peak: f64,
    /// (k, C_d, A, ρ) of eq. 4.16, k = ½ or 1 ([`crate::vehicle::DragFormula`]).
    pub drag: (f64, f64, f64, f64),
    pub rolling: Rolling,
    pub mass: MassLayout,
    pub rates: SuspensionRates,
    pub tyre: TyreCurve,
    pub wheelbase: f64,
    /// Reciprocals and combinations used in the hot path (no divisions
    /// there).
    pub k: Precomputed,
}

/// Constants derived once so the derivative needs no division.
#[derive(Debug, Clone, Copy)]
pub struct Precomputed {
    pub inv_n: f64,
    pub kg_over_cg: f64,
    pub inv_jm: f64,
    pub inv_js: f64,
    pub inv_jw: f64,
    pub inv_r: f64,
    pub inv_r2: f64,
    pub inv_wheelbase: f64,
    pub inv_jp: f64,
    /// Vehicle mass with the front wheels' inertia, kg.
    pub m_body: f64,
    /// 1/M for the three couplings (0: axle gripping, 1: sliding, 2:
    /// three-mass wheel gripping), without and with the pitch coupling.
    pub inv_m: [f64; 3],
    pub inv_m_pitch: [f64; 3],
    /// −k·C_d·A·ρ, as eq. 4.16's product starts (the drag is this ·v·|v|).
    pub drag_k: f64,
    /// m_s·h/J_pivot, and that over (M − (m_s h)²/J) for the couplings.
    pub c_inv_jp: f64,
    pub pitch_to_accel: [f64; 3],
}

impl Precomputed {
    fn new(p: &Params) -> Precomputed {
        let r2 = p.r * p.r;
        let m_body = p.mass.total + p.jf / r2;
        let ms = [m_body + p.js / r2, m_body, m_body + p.jw / r2];
        let c = p.mass.sprung * p.mass.h;
        let jp = p.mass.pitch_inertia_pivot;
        Precomputed {
            inv_n: 1.0 / p.n,
            kg_over_cg: if p.cg > 0.0 { p.kg / p.cg } else { 0.0 },
            inv_jm: 1.0 / p.jm,
            inv_js: 1.0 / p.js,
            inv_jw: 1.0 / p.jw,
            inv_r: 1.0 / p.r,
            inv_r2: 1.0 / r2,
            inv_wheelbase: 1.0 / p.wheelbase,
            inv_jp: 1.0 / jp,
            m_body,
            inv_m: ms.map(|m| 1.0 / m),
            inv_m_pitch: ms.map(|m| 1.0 / (m - c * c / jp)),
            drag_k: -p.drag.0 * p.drag.1 * p.drag.2 * p.drag.3,
            c_inv_jp: c / jp,
            pitch_to_accel: ms.map(|m| c / jp / (m - c * c / jp)),
        }
    }
}

impl Params {
    pub fn new(v: &Vehicle, load_kg: f64, surface: Surface, three_mass: bool) -> Params {
        let d = &v.drivetrain;
        let jw = 2.0 * d.wheel_inertia_kgm2;
        let mut p = Params {
            n: d.gear_ratio,
            r: d.tyre_radius_m,
            kg: d.axle_stiffness_nm_per_rad,
            cg: d.axle_damping_nm_per_rad_s,
            half_gap: 0.5 * v.backlash_rad_at_motor() / d.gear_ratio,
            jm: d.motor_inertia_kgm2,
            bm: d.motor_friction_nm_per_rad_s,
            tstic_m: d.motor_stiction_nm,
            js: if three_mass {
                (d.shaft_wheel_inertia_kgm2 - jw).max(0.1 * d.shaft_wheel_inertia_kgm2)
            } else {
                d.shaft_wheel_inertia_kgm2
            },
            bs: d.shaft_wheel_friction_nm_per_rad_s,
            tstic_s: d.shaft_wheel_stiction_nm,
            jf: d.front_axle_inertia_kgm2,
            bf: d.front_axle_friction_nm_per_rad_s,
            kw: d.tyre_rot_stiffness_nm_per_rad,
            cw: d.wheel_rot_damping_nm_per_rad_s,
            jw,
            t_peak: d.peak_motor_torque_nm,
            p_peak: d.peak_motor_power_w,
            drag: (
                v.body.drag_formula.factor(),
                v.body.drag_coefficient,
                v.body.frontal_area_m2,
                v.body.air_density_kg_m3,
            ),
            rolling: Rolling {
                cr0: v.rolling.cr0,
                scaler: v.rolling.cr0_moving_scaler,
                cr1: v.rolling.cr1_s_per_m,
                cr2: match v.rolling.cr2() {
                    Some(Cr2::PerWeight(c)) => c,
                    _ => 0.0,
                },
                cr2_force: match v.rolling.cr2() {
                    Some(Cr2::Force(c)) => c,
                    _ => 0.0,
                },
            },
            mass: MassLayout::new(v, load_kg),
            rates: SuspensionRates::new(v),
            tyre: TyreCurve::new(*v.tyres.for_surface(surface)),
            wheelbase: v.body.wheelbase_m,
            k: Precomputed {
                inv_n: 0.0,
                kg_over_cg: 0.0,
                inv_jm: 0.0,
                inv_js: 0.0,
                inv_jw: 0.0,
                inv_r: 0.0,
                inv_r2: 0.0,
                inv_wheelbase: 0.0,
                inv_jp: 0.0,
                m_body: 0.0,
                inv_m: [0.0; 3],
                inv_m_pitch: [0.0; 3],
                drag_k: 0.0,
                c_inv_jp: 0.0,
                pitch_to_accel: [0.0; 3],
            },
        };
        p.k = Precomputed::new(&p);
        p
    }
}

/// The steady-state losses of the moving vehicle on a level road at one
/// speed, each as a force at the tyre contact, N (torques referred through
/// n/r), with the plant's own terms: eqs. 4.5/4.6 (motor friction and
/// stiction), the axle friction and stiction, 4.24 (rolling), 4.16 (drag).
/// The §5.3.2 loss split (Figs. 5.22, 5.23) groups them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteadyLosses {
    /// C_r0·C_r0-scaler·Fz: the tyre stiction while moving (4.24).
    pub tyre_stiction: f64,
    /// T_stic-s/r: the rear axle stiction (4.6 on the axle).
    pub axle_stiction: f64,
    /// T_stic-m·n/r: the motor stiction (4.6).
    pub motor_stiction: f64,
    /// C_r1·|v|·Fz.
    pub rolling_linear: f64,
    /// b_m·ω_m, b_s·ω_s and the front axle b_f·ω_f.
    pub viscous: f64,
    /// The C_r2 term (per weight or force reading).
    pub rolling_square: f64,
    /// Eq. 4.16.
    pub drag: f64,
}

impl SteadyLosses {
    pub fn total(&self) -> f64 {
        self.constant() + self.rolling_linear + self.viscous + self.speed_squared()
    }

    /// The speed-independent (Coulomb) part: tyre, axle and motor
    /// stiction. §5.3.2's "C_r0" share, the two-mass model's F_stic
    /// input (the axle losses move to the vehicle side there).
    pub fn constant(&self) -> f64 {
        self.tyre_stiction + self.axle_stiction + self.motor_stiction
    }

    /// The speed-squared part: C_r2 and drag. §5.3.2's "speed square
    /// losses" that b_v linearises.
    pub fn speed_squared(&self) -> f64 {
        self.rolling_square + self.drag
    }
}

impl Params {
    /// The steady losses at vehicle speed `v` > 0 on a level road, with the
    /// static axle loads (their sum m·g is all the per-weight terms need).
    pub fn steady_losses(&self, v: f64) -> SteadyLosses {
        let (n, r) = (self.n, self.r);
        let (fzf, fzr) = self.mass.fz_static;
        let w = v / r;
        let per_axle = |c: f64| c * (fzf + fzr);
        let ro = &self.rolling;
        SteadyLosses {
            tyre_stiction: per_axle(ro.cr0 * ro.scaler),
            axle_stiction: motor::moving_stiction(self.tstic_s, v) / r,
            motor_stiction: motor::moving_stiction(self.tstic_m, v) * n / r,
            rolling_linear: per_axle(ro.cr1 * v),
            viscous: (self.bm * w * n * n + self.bs * w + self.bf * w) / r,
            rolling_square: per_axle(ro.cr2 * v * v) + ro.cr2_force * v * v,
            drag: -resistance::drag_force(self.drag.0, self.drag.1, self.drag.2, self.drag.3, v),
        }
    }

    /// The force the motor's envelope (Table 5.1, Fig. 5.9) puts at the
    /// tyres at vehicle speed `v`, N.
    pub fn envelope_force(&self, v: f64) -> f64 {
        motor::peak_torque(v / self.r * self.n, self.t_peak, self.p_peak) * self.n / self.r
    }

    /// The steady-state top speed on a level road at the motor envelope,
    /// m/s: where [`Params::envelope_force`] equals
    /// [`SteadyLosses::total`] (bisection; the surplus falls with speed
    /// above the envelope's corner).
    pub fn top_speed(&self) -> f64 {
        let surplus = |v: f64| self.envelope_force(v) - self.steady_losses(v).total();
        let (mut lo, mut hi) = (1e-3, 1.0);
        while surplus(hi) > 0.0 && hi < 1e3 {
            lo = hi;
            hi *= 2.0;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if surplus(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

// State indices.
const TM: usize = 0; // motor angle, rad
const WM: usize = 1; // motor speed, rad/s
const TBL: usize = 2; // backlash position θ_bl (wheel side), rad
const TS: usize = 3; // rear axle angle, rad
const WS: usize = 4; // rear axle speed, rad/s
const TW: usize = 5; // rear wheel angle (three-mass), rad
const WW: usize = 6; // rear wheel speed (three-mass), rad/s
const X: usize = 7; // distance travelled (front axle track position), m
const V: usize = 8; // vehicle speed, m/s
const ZV: usize = 9; // half-car states (suspension::HalfCar order)
const NS: usize = 17;

/// Hybrid modes, held constant over one sub-step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Modes {
    motor: StickState,
    /// The vehicle body (with the rear axle when gripping) is stationary.
    body: StickState,
    /// Rear tyres sliding (§4.5); `slip_sign` is the sign of the slip speed
    /// when sliding started.
    slipping: bool,
    slip_sign: f64,
    /// The vehicle stopped and held by the brakes (static): the wheels and
    /// the rear axle do not turn while the torque on them stays below the
    /// brakes' capacity and the static rolling resistance.
    brakes: bool,
}

/// Intermediate quantities of one derivative evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Aux {
    t_go: f64,
    t_in_motor: f64,
    /// The terms of the motor acceleration besides the motor torque:
    /// T_go/n, b_m·ω_m and the stiction (so a new torque can update ẋ).
    motor_terms: (f64, f64, f64),
    /// Force on the stationary body, excluding static friction, N.
    f_in_body: f64,
    /// Static friction limit of the body, N (4.22).
    f_static_body: f64,
    /// Rear tyre force needed to keep gripping, N.
    fx_rear_required: f64,
    fx_rear: f64,
    fz: (f64, f64),
    accel: f64,
    pitch_accel: f64,
    slip: f64,
    road: (f64, f64),
}

/// The RK4 stages' derivative: [`Plant::eval`] without the quantities only
/// the mode logic needs, inlined into the step.
struct Stages<'a>(&'a Plant);

impl integrator::Derivative<NS> for Stages<'_> {
    #[inline(always)]
    fn derivative(&self, s: &[f64; NS]) -> [f64; NS] {
        let mut d = [0.0; NS];
        self.0.eval_impl::<false>(s, &mut d);
        d
    }
}

/// Per-step inputs of the sensor models.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kinematics {
    pub motor_angle_rad: f64,
    pub motor_speed_rad_s: f64,
    pub vehicle_speed_mps: f64,
    pub distance_m: f64,
    pub rear_wheel_angle_rad: f64,
    pub accel_mps2: f64,
    /// Body pitch plus road angle, rad (what tilts the accelerometer).
    pub tilt_rad: f64,
}

/// What a synthetic recording calls ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    pub motor_angle_rad: f64,
    pub motor_speed_rad_s: f64,
    pub motor_torque_nm: f64,
    pub vehicle_speed_mps: f64,
    pub distance_m: f64,
    pub accel_mps2: f64,
    /// Position in the backlash gap at the motor, rad (−α/2 … α/2).
    pub backlash_rad_at_motor: f64,
    /// Axle (shaft) twist beyond the backlash at the wheel side, rad:
    /// θ_ds − θ_bl.
    pub shaft_twist_rad: f64,
    pub shaft_torque_nm: f64,
    pub in_backlash: bool,
    pub rear_axle_speed_rad_s: f64,
    pub rear_wheel_speed_rad_s: f64,
    pub rear_wheel_angle_rad: f64,
    pub front_wheel_speed_rad_s: f64,
    pub tyre_slip: f64,
    pub slipping: bool,
    pub fz_front_n: f64,
    pub fz_rear_n: f64,
    pub pitch_rad: f64,
    pub pitch_rate_rad_s: f64,
    pub mass_kg: f64,
    pub gradient_rad: f64,
}

/// The simulated vehicle.
#[derive(Debug, Clone)]
pub struct Plant {
    p: Params,
    opts: ModelOptions,
    road: Option<Road>,
    x: [f64; NS],
    modes: Modes,
    t_ns: i64,
    step_ns: i64,
    substeps: u32,
    torque: f64,
    last_aux: Aux,
    /// ẋ at the present state, valid for motor torque `deriv_torque` (reused
    /// as the first RK4 stage of the next sub-step when nothing changed).
    last_deriv: [f64; NS],
    deriv_torque: Option<f64>,
    /// The modes `last_deriv` was evaluated with.
    deriv_modes: Modes,
    /// The sub-step, s, and the current-loop decay over it.
    h: f64,
    current_loop_decay: f64,
    /// The torque envelope at the present motor speed (Fig. 5.9), kept
    /// up to date with `x[WM]`.
    limit: f64,
    /// Brake capacity this step, (front, rear) wheels, Nm ([`brake`]).
    brake: (f64, f64),
}

impl Plant {
    /// A plant at rest on a level road (or at the start of `road`), backlash
    /// in the middle of the gap, brakes off.
    pub fn new(
        v: &Vehicle,
        load_kg: f64,
        surface: Surface,
        road: Option<Road>,
        opts: ModelOptions,
    ) -> Plant {
        let p = Params::new(v, load_kg, surface, opts.three_mass);
        let step_ns = (opts.step_us * 1000.0).round().max(1.0) as i64;
        let h = step_ns as f64 * 1e-9;
        // sub-steps no longer than c_g/k_g (the in-gap relaxation time of
        // eq. 4.13) and than 1/(c_w/J_w) for the three-mass wheel.
        let mut h_max = h;
        if p.cg > 0.0 && opts.backlash_model == BacklashModel::Physical {
            h_max = h_max.min(p.cg / p.kg);
        }
        if opts.three_mass && opts.tyre_slip && p.cw > 0.0 {
            h_max = h_max.min(p.jw / p.cw);
        }
        let substeps = (h / h_max).ceil().max(1.0) as u32;
        let mut plant = Plant {
            p,
            opts,
            road,
            x: [0.0; NS],
            modes: Modes {
                motor: StickState { stuck: true },
                body: StickState { stuck: true },
                slipping: false,
                slip_sign: 0.0,
                brakes: false,
            },
            t_ns: 0,
            step_ns,
            substeps,
            torque: 0.0,
            last_aux: Aux::default(),
            last_deriv: [0.0; NS],
            deriv_torque: None,
            deriv_modes: Modes {
                motor: StickState { stuck: true },
                body: StickState { stuck: true },
                slipping: false,
                slip_sign: 0.0,
                brakes: false,
            },
            h: step_ns as f64 * 1e-9 / substeps as f64,
            current_loop_decay: 0.0,
            limit: 0.0,
            brake: (0.0, 0.0),
        };
        if opts.current_loop_tau_ms > 0.0 {
            plant.current_loop_decay = libm::exp(-plant.h / (opts.current_loop_tau_ms * 1e-3));
        }
        plant.update_limit();
        plant.settle_on_road();
        plant.last_aux = plant.aux();
        plant
    }

    /// Starts the half car in equilibrium on the road under it (a vehicle
    /// placed on a ramp rather than driven onto it).
    fn settle_on_road(&mut self) {
        let Some(rd) = &self.road else { return };
        let (zf, zr) = (
            rd.height(self.x[X]),
            rd.height(self.x[X] - self.p.wheelbase),
        );
        if zf == 0.0 && zr == 0.0 {
            return;
        }
        let m = &self.p.mass;
        let sp = ((zf - zr) / self.p.wheelbase).clamp(-1.0, 1.0);
        self.x[ZV + 2] = libm::asin(sp);
        self.x[ZV] = zf - m.l_front * sp;
        self.x[ZV + 4] = zf;
        self.x[ZV + 6] = zr;
    }

    /// The derived parameters.
    pub fn params(&self) -> &Params {
        &self.p
    }

    /// Base step, ns.
    pub fn step_ns(&self) -> i64 {
        self.step_ns
    }

    /// Sub-steps per base step.
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Simulated time, ns.
    pub fn time_ns(&self) -> i64 {
        self.t_ns
    }

    /// Motor speed, rad/s (what a speed limiter or the torque envelope uses).
    pub fn motor_speed(&self) -> f64 {
        self.x[WM]
    }

    /// Motor angle, rad.
    pub fn motor_angle(&self) -> f64 {
        self.x[TM]
    }

    /// Peak torque available at the present motor speed (Fig. 5.9).
    pub fn torque_limit(&self) -> f64 {
        self.limit
    }

    fn update_limit(&mut self) {
        self.limit = motor::peak_torque(self.x[WM], self.p.t_peak, self.p.p_peak);
    }

    /// Sets the initial vehicle speed (motor and axle turning with it, the
    /// backlash closed on the driving side), for coast-down style starts.
    pub fn set_initial_speed(&mut self, v: f64) {
        self.x[V] = v;
        self.x[WS] = v / self.p.r;
        self.x[WW] = v / self.p.r;
        self.x[WM] = v / self.p.r * self.p.n;
        self.x[TBL] = self.p.half_gap * v.signum();
        self.x[TM] = self.x[TBL] * self.p.n;
        self.modes.motor.stuck = v == 0.0;
        self.modes.body.stuck = v == 0.0;
        self.last_aux = self.aux();
        self.deriv_torque = None;
        self.update_limit();
    }

    /// Sets the motor speed alone (the rest of the drivetrain at rest), e.g.
    /// to start a free swing across the backlash.
    pub fn set_motor_speed(&mut self, w: f64) {
        self.x[WM] = w;
        self.modes.motor.stuck = w == 0.0;
        self.last_aux = self.aux();
        self.deriv_torque = None;
        self.update_limit();
    }

    /// Places the backlash against a stop (`side` = ±1) or in the middle (0).
    pub fn set_backlash_side(&mut self, side: f64) {
        self.x[TBL] = self.p.half_gap * side.signum();
        self.x[TM] = self.x[TBL] * self.p.n + self.x[TS] * self.p.n;
        self.last_aux = self.aux();
        self.deriv_torque = None;
    }

    /// The torque the motor would apply for `demand` at the present speed
    /// (the envelope of Fig. 5.9).
    pub fn limit_demand(&self, demand: f64) -> f64 {
        // motor::limit_torque with the envelope already known
        demand.clamp(-self.limit, self.limit)
    }

    /// Advances one base step with motor torque demand `demand` (Nm, limited
    /// to the envelope of Fig. 5.9) and the brakes fully on
    /// ([`brake::FULL_PEDAL_NM`]) or off. Returns the torque applied.
    pub fn step(&mut self, demand: f64, brakes: bool) -> f64 {
        self.step_braked(demand, if brakes { brake::FULL_PEDAL_NM } else { 0.0 })
    }

    /// Advances one base step with motor torque demand `demand` and a brake
    /// capacity of `brake_nm` (the four wheels together, split by
    /// [`brake::split`]). A turning vehicle decelerates on the brakes'
    /// torque; a stopped one is held while the torque on it stays below
    /// their capacity. Returns the torque applied.
    pub fn step_braked(&mut self, demand: f64, brake_nm: f64) -> f64 {
        let demand = self.limit_demand(demand);
        let brake = brake::split(brake_nm.max(0.0));
        // a derivative cached with another brake torque is not this step's
        if brake != self.brake {
            self.deriv_torque = None;
            self.brake = brake;
        }
        // the brakes hold a vehicle at rest; released, the body stiction does
        let held = brake_nm > 0.0
            && (self.modes.brakes || (self.modes.body.stuck && !self.modes.slipping));
        if held != self.modes.brakes {
            self.deriv_torque = None;
        }
        self.modes.brakes = held;
        if held {
            self.deriv_torque = None;
            self.x[WS] = 0.0;
            self.x[WW] = 0.0;
            self.x[V] = 0.0;
            self.modes.body.stuck = true;
            self.modes.slipping = false;
        }
        let h = self.h;
        for _ in 0..self.substeps {
            // first-order current loop, exact over the sub-step
            if self.opts.current_loop_tau_ms > 0.0 {
                self.torque = demand + (self.torque - demand) * self.current_loop_decay;
            } else {
                self.torque = demand;
            }
            self.substep(h);
        }
        self.t_ns += self.step_ns;
        self.update_limit();
        self.torque
    }

    fn substep(&mut self, h: f64) {
        let before_wm = self.x[WM];
        let before_v = self.x[V];
        let before_wheel = self.x[self.rear_contact().0];
        // k1: ẋ at the end of the previous sub-step when the inputs are
        // unchanged; after a new motor torque with the same modes only the
        // motor acceleration differs, recomputed by the same expression as
        // in `eval` (the same numbers as a full evaluation)
        let k1_known = if self.deriv_torque == Some(self.torque) {
            true
        } else if self.deriv_torque.is_some() && self.modes == self.deriv_modes {
            self.last_deriv[WM] = self.motor_accel(self.torque, self.last_aux.motor_terms);
            true
        } else {
            false
        };
        let mut x = self.x;
        let k1 = k1_known.then_some(&self.last_deriv);
        // without suspension its states stay as they are
        if self.opts.suspension {
            integrator::rk4_step_staged::<NS, NS>(&mut x, h, k1, &Stages(self));
        } else {
            integrator::rk4_step_staged::<NS, ZV>(&mut x, h, k1, &Stages(self));
        }
        self.x = x;
        // backlash stops: θ_bl never leaves the gap (eq. 4.12)
        if self.p.cg > 0.0 {
            self.x[TBL] = self.x[TBL].clamp(-self.p.half_gap, self.p.half_gap);
        }
        let mut d_after = [0.0; NS];
        let aux = self.eval(&self.x, &mut d_after);
        let modes_chk = self.modes;
        // motor stiction (4.6)
        self.x[WM] = self
            .modes
            .motor
            .update(before_wm, self.x[WM], aux.t_in_motor, self.p.tstic_m);
        if self.modes.brakes {
            self.x[V] = 0.0;
            self.x[WS] = 0.0;
            self.x[WW] = 0.0;
            // more torque than the brakes hold: the vehicle moves, braked
            if aux.f_in_body.abs() > aux.f_static_body {
                self.modes.brakes = false;
                self.modes.body.stuck = false;
            }
        } else if self.modes.slipping {
            // a braked wheel that comes to rest stays locked (held by
            // the brake up to its capacity, brake::torque)
            let (w, _) = self.rear_contact();
            if self.brake.1 > 0.0 && before_wheel * self.x[w] < 0.0 {
                self.x[w] = 0.0;
            }
            self.modes.body.stuck = false;
            let (w, j) = self.rear_contact();
            let slip_speed = self.p.r * self.x[w] - self.x[V];
            if slip_speed * self.modes.slip_sign <= 0.0 {
                // wheels back in step with the road: grip again, momentum kept
                let m_body = self.p.mass.total + self.p.jf / self.p.r.powi(2);
                let jr = j / self.p.r.powi(2);
                let v = (m_body * self.x[V] + jr * self.p.r * self.x[w]) / (m_body + jr);
                self.x[V] = v;
                self.x[w] = v / self.p.r;
                self.modes.slipping = false;
            }
        } else {
            // vehicle body stiction: rolling resistance at rest (4.22, 4.23)
            let v = self
                .modes
                .body
                .update(before_v, self.x[V], aux.f_in_body, aux.f_static_body);
            self.x[V] = v;
            let (w, _) = self.rear_contact();
            self.x[w] = v / self.p.r;
            if !self.opts.three_mass {
                self.x[WS] = self.x[V] / self.p.r;
            }
            // stopped on the brakes: held by them from now on
            if self.modes.body.stuck && self.brake.0 + self.brake.1 > 0.0 {
                self.modes.brakes = true;
                self.x[WS] = 0.0;
                self.x[WW] = 0.0;
            }
            if self.opts.tyre_slip
                && !self.modes.body.stuck
                && aux.fx_rear_required.abs() > self.p.tyre.mu_peak * aux.fz.1
            {
                self.modes.slipping = true;
                self.modes.slip_sign = aux.fx_rear_required.signum();
            }
        }
        // re-evaluate only if a mode switched (a stick, slip or grip event
        // resets speeds); otherwise the only change is rounding, e.g. the
        // axle speed re-tied to the vehicle speed
        if self.modes != modes_chk {
            self.last_aux = self.eval(&self.x, &mut d_after);
        } else {
            self.last_aux = aux;
        }
        self.last_deriv = d_after;
        self.deriv_torque = Some(self.torque);
        self.deriv_modes = self.modes;
    }

    /// Whether θ_bl is an integrated state (Nordin with damping) rather than
    /// the clamped shaft angle (undamped limit, dead-zone model).
    fn uses_gap_state(&self) -> bool {
        self.p.cg > 0.0 && self.opts.backlash_model == BacklashModel::Physical
    }

    /// The rotating body in contact with the road at the rear and its
    /// inertia: the axle (two-mass) or the wheels (three-mass).
    fn rear_contact(&self) -> (usize, f64) {
        if self.opts.three_mass {
            (WW, self.p.jw)
        } else {
            (WS, self.p.js)
        }
    }

    fn aux(&self) -> Aux {
        let mut d = [0.0; NS];
        self.eval(&self.x, &mut d)
    }

    /// The model equations: fills ẋ and returns the intermediate forces.
    #[inline(always)]
    fn eval(&self, s: &[f64; NS], d: &mut [f64; NS]) -> Aux {
        self.eval_impl::<true>(s, d)
    }

    /// The motor acceleration (4.5) for motor torque `torque` and the other
    /// terms of [`Aux::motor_terms`].
    #[inline(always)]
    fn motor_accel(&self, torque: f64, (t_go_n, friction, stiction): (f64, f64, f64)) -> f64 {
        if self.modes.motor.stuck {
            0.0
        } else {
            (torque - t_go_n - friction - stiction) * self.p.k.inv_jm
        }
    }

    /// Road heights under the front and rear axles, m.
    #[inline(always)]
    fn road(&self, x: f64) -> (f64, f64) {
        match &self.road {
            Some(rd) => (rd.height(x), rd.height(x - self.p.wheelbase)),
            None => (0.0, 0.0),
        }
    }

    /// The model equations; with `FULL` false only ẋ is computed (the
    /// returned intermediate quantities are then incomplete).
    #[inline(always)]
    fn eval_impl<const FULL: bool>(&self, s: &[f64; NS], d: &mut [f64; NS]) -> Aux {
        let p = &self.p;
        let m = &self.modes;
        let r = p.r;
        let mut aux = Aux::default();

        // --- drivetrain: gear ratio (4.7, 4.8) and backlash (4.9–4.15)
        let k = &p.k;
        let theta_ds = s[TM] * k.inv_n - s[TS];
        let omega_ds = s[WM] * k.inv_n - s[WS];
        let t_go = if self.opts.backlash_model == BacklashModel::DeadZone {
            d[TBL] = 0.0;
            backlash::dead_zone_torque(p.kg, p.cg, theta_ds, omega_ds, p.half_gap)
        } else if p.cg > 0.0 {
            let w_bl = backlash::nordin_rate(theta_ds, omega_ds, s[TBL], p.half_gap, k.kg_over_cg);
            d[TBL] = w_bl;
            backlash::output_torque(p.kg, p.cg, theta_ds, omega_ds, s[TBL], w_bl)
        } else {
            d[TBL] = 0.0;
            p.kg * (theta_ds - backlash::dead_zone_theta_bl(theta_ds, p.half_gap))
        };
        aux.t_go = t_go;

        // --- motor (4.5, 4.6)
        let motor_terms = (
            t_go * k.inv_n,
            p.bm * s[WM],
            motor::moving_stiction(p.tstic_m, s[WM]),
        );
        aux.motor_terms = motor_terms;
        aux.t_in_motor = self.torque - motor_terms.0;
        d[TM] = s[WM];
        d[WM] = self.motor_accel(self.torque, motor_terms);

        // --- road and normal loads
        let road = self.road(s[X]);
        aux.road = road;
        let hc = HalfCar {
            z: s[ZV],
            z_dot: s[ZV + 1],
            pitch: s[ZV + 2],
            pitch_dot: s[ZV + 3],
            zu_f: s[ZV + 4],
            zu_f_dot: s[ZV + 5],
            zu_r: s[ZV + 6],
            zu_r_dot: s[ZV + 7],
        };
        let hcf = if self.opts.suspension {
            Some(hc.forces(&p.mass, &p.rates, road))
        } else {
            None
        };
        let ms = p.mass.sprung;
        let hh = p.mass.h;
        let fz = match &hcf {
            Some(f) => f.fz,
            None => {
                // quasi-static transfer: wheel-torque reaction plus m_s·a·h
                // with the acceleration the shaft torque alone would give
                let a_est = t_go * k.inv_r * k.inv_m[0];
                let dfz = (ms * a_est * hh + t_go) * k.inv_wheelbase;
                (
                    (p.mass.fz_static.0 - dfz).max(0.0),
                    (p.mass.fz_static.1 + dfz).max(0.0),
                )
            }
        };
        aux.fz = fz;
        let fz_tot = fz.0 + fz.1;

        // --- external longitudinal forces (4.16–4.24)
        let v = s[V];
        // eq. 4.16 (resistance::drag_force with −C_d·A·ρ computed once)
        let f_drag = k.drag_k * v * v.abs();
        let f_grad = if self.road.is_some() {
            resistance::gradient_force(fz_tot, road.0, road.1, p.wheelbase)
        } else {
            0.0
        };
        let moving = !m.body.stuck || m.slipping;
        let f_roll = if moving {
            p.rolling.moving_total(v, fz.0, fz.1)
        } else {
            0.0
        };
        let f_front_axle = -p.bf * v * k.inv_r2;
        let mut f_ext = f_drag + f_grad + f_roll + f_front_axle;
        // the front brakes, on wheels that roll with the body ([`brake`])
        let (brake_f, brake_r) = self.brake;
        if brake_f > 0.0 && !m.brakes {
            f_ext -= motor::moving_stiction(brake_f, v) * k.inv_r;
        }

        // --- rear axle / wheel / vehicle coupling
        d[TS] = s[WS];
        d[TW] = s[WW];
        d[X] = v;
        // (driving force on the body, effective mass, torque reacting on the body)
        let (f_drive, m_eff, t_react);
        if m.brakes {
            d[WS] = 0.0;
            d[WW] = 0.0;
            if FULL {
                // held: the shaft torque on the held axle and the road's
                // forces, against the brakes' capacity and the static
                // rolling resistance (4.22)
                aux.f_in_body = t_go * k.inv_r + f_drag + f_grad;
                aux.f_static_body =
                    p.rolling.stationary_limit(fz_tot) + (p.tstic_s + brake_f + brake_r) * k.inv_r;
            }
            f_drive = 0.0;
            m_eff = 1;
            t_react = t_go;
        } else if !self.opts.three_mass {
            if m.slipping {
                aux.slip = tyre::slip(r * s[WS], v);
                aux.fx_rear = p.tyre.force(aux.slip, fz.1);
                let mut t_axle = t_go
                    - p.bs * s[WS]
                    - motor::moving_stiction(p.tstic_s, s[WS])
                    - aux.fx_rear * r;
                if brake_r > 0.0 {
                    t_axle -= brake::torque(brake_r, s[WS], t_axle);
                }
                d[WS] = t_axle * k.inv_js;
                f_drive = aux.fx_rear;
                m_eff = 1;
            } else {
                let mut t_axle = t_go - p.bs * s[WS] - motor::moving_stiction(p.tstic_s, v);
                if brake_r > 0.0 {
                    t_axle -= motor::moving_stiction(brake_r, v);
                }
                f_drive = t_axle * k.inv_r;
                m_eff = 0;
            }
            t_react = t_go;
        } else {
            let t_tyre = p.kw * (s[TS] - s[TW]) + p.cw * (s[WS] - s[WW]);
            d[WS] = (t_go - t_tyre - p.bs * s[WS]) * k.inv_js;
            // (the rear brakes act on the wheels, behind the tyre flex)
            if m.slipping {
                aux.slip = tyre::slip(r * s[WW], v);
                aux.fx_rear = p.tyre.force(aux.slip, fz.1);
                let mut t_wheel =
                    t_tyre - motor::moving_stiction(p.tstic_s, s[WW]) - aux.fx_rear * r;
                if brake_r > 0.0 {
                    t_wheel -= brake::torque(brake_r, s[WW], t_wheel);
                }
                d[WW] = t_wheel * k.inv_jw;
                f_drive = aux.fx_rear;
                m_eff = 1;
            } else {
                let mut t_wheel = t_tyre - motor::moving_stiction(p.tstic_s, v);
                if brake_r > 0.0 {
                    t_wheel -= motor::moving_stiction(brake_r, v);
                }
                f_drive = t_wheel * k.inv_r;
                m_eff = 2;
            }
            t_react = t_tyre;
        }

        // --- longitudinal and pitch accelerations, solved together: the
        // vehicle M·a = F + m_s·h·θ̈ (4.3, 4.4, 4.50) and the pitch
        // J·θ̈ = M_springs + T_react + m_s·h·a (4.35, 4.48, 4.49)
        let f_total = f_drive + f_ext;
        let body_held = m.brakes || (m.body.stuck && !m.slipping);
        if FULL && !m.brakes && !m.slipping {
            // force the body sees at rest (without static friction), 4.22
            let coupling = if self.opts.three_mass {
                p.kw * (s[TS] - s[TW]) + p.cw * s[WS]
            } else {
                t_go
            };
            aux.f_in_body = coupling * k.inv_r + f_drag + f_grad;
            aux.f_static_body = p.rolling.stationary_limit(fz_tot) + p.tstic_s * k.inv_r;
            if brake_f + brake_r > 0.0 {
                // a braked vehicle coming to rest stops on its brakes
                aux.f_static_body += (brake_f + brake_r) * k.inv_r;
            }
        }
        let (a, pitch_acc) = match &hcf {
            Some(f) => {
                let m_sp = hc.pitch_moment(&p.mass, f, t_react);
                let (zdd, zfd, zrd) = hc.vertical_accels(&p.mass, f);
                d[ZV] = s[ZV + 1];
                d[ZV + 1] = zdd;
                d[ZV + 2] = s[ZV + 3];
                d[ZV + 4] = s[ZV + 5];
                d[ZV + 5] = zfd;
                d[ZV + 6] = s[ZV + 7];
                d[ZV + 7] = zrd;
                // a = (F + c·M/J)/(M − c²/J), θ̈ = (M + c·a)/J with c = m_s·h,
                // the products with constants distributed
                let a = if body_held {
                    0.0
                } else {
                    f_total * k.inv_m_pitch[m_eff] + m_sp * k.pitch_to_accel[m_eff]
                };
                let pa = m_sp * k.inv_jp + a * k.c_inv_jp;
                d[ZV + 3] = pa;
                (a, pa)
            }
            None => (
                if body_held {
                    0.0
                } else {
                    f_total * k.inv_m[m_eff]
                },
                0.0,
            ),
        };
        d[V] = a;
        if !m.brakes && !m.slipping {
            if self.opts.three_mass {
                d[WW] = a * k.inv_r;
            } else {
                d[WS] = a * k.inv_r;
            }
        }
        if m.brakes {
            d[X] = 0.0;
        }
        if FULL {
            aux.accel = a;
            aux.pitch_accel = pitch_acc;
            if !m.slipping && !m.brakes {
                // tyre force needed to grip: driving force minus the wheel's
                // own inertia share
                let j = if self.opts.three_mass { p.jw } else { p.js };
                aux.fx_rear_required = f_drive - j * a * k.inv_r2;
                aux.slip = 0.0;
                aux.fx_rear = aux.fx_rear_required;
            }
        }
        aux
    }

    /// The few quantities the sensors need every step (cheaper than
    /// [`Plant::truth`]).
    #[inline]
    pub fn kinematics(&self) -> Kinematics {
        let s = &self.x;
        let (wheel, _) = self.rear_contact();
        Kinematics {
            motor_angle_rad: s[TM],
            motor_speed_rad_s: s[WM],
            vehicle_speed_mps: s[V],
            distance_m: s[X],
            rear_wheel_angle_rad: s[wheel - 1],
            accel_mps2: self.last_aux.accel,
            tilt_rad: s[ZV + 2]
                + if self.road.is_some() {
                    resistance::vehicle_angle(
                        self.last_aux.road.0,
                        self.last_aux.road.1,
                        self.p.wheelbase,
                    )
                } else {
                    0.0
                },
        }
    }

    /// Ground truth now.
    pub fn truth(&self) -> Truth {
        let p = &self.p;
        let a = &self.last_aux;
        let s = &self.x;
        let theta_ds = s[TM] / p.n - s[TS];
        let theta_bl = if self.uses_gap_state() {
            s[TBL]
        } else {
            backlash::dead_zone_theta_bl(theta_ds, p.half_gap)
        };
        let (wheel, _) = self.rear_contact();
        Truth {
            motor_angle_rad: s[TM],
            motor_speed_rad_s: s[WM],
            motor_torque_nm: self.torque,
            vehicle_speed_mps: s[V],
            distance_m: s[X],
            accel_mps2: a.accel,
            backlash_rad_at_motor: theta_bl * p.n,
            shaft_twist_rad: theta_ds - theta_bl,
            shaft_torque_nm: a.t_go,
            in_backlash: theta_bl.abs() < p.half_gap * (1.0 - 1e-9),
            rear_axle_speed_rad_s: s[WS],
            rear_wheel_speed_rad_s: s[wheel],
            rear_wheel_angle_rad: s[wheel - 1],
            front_wheel_speed_rad_s: s[V] / p.r,
            tyre_slip: a.slip,
            slipping: self.modes.slipping,
            fz_front_n: a.fz.0,
            fz_rear_n: a.fz.1,
            pitch_rad: s[ZV + 2],
            pitch_rate_rad_s: s[ZV + 3],
            mass_kg: p.mass.total,
            gradient_rad: if self.road.is_some() {
                resistance::vehicle_angle(a.road.0, a.road.1, p.wheelbase)
            } else {
                0.0
            },
        }
    }

    /// Total mechanical energy of the drivetrain and vehicle (kinetic,
    /// shaft and tyre springs, suspension, gravity on the ramp), J. Used by
    /// the conservation test.
    pub fn energy(&self) -> f64 {
        let p = &self.p;
        let s = &self.x;
        let t = self.truth();
        let mut e = 0.5 * p.jm * s[WM].powi(2) + 0.5 * p.kg * t.shaft_twist_rad.powi(2);
        let m_body = p.mass.total + p.jf / p.r.powi(2);
        e += 0.5 * m_body * s[V].powi(2);
        e += 0.5 * p.js * s[WS].powi(2);
        if self.opts.three_mass {
            e += 0.5 * p.jw * s[WW].powi(2) + 0.5 * p.kw * (s[TS] - s[TW]).powi(2);
        }
        if self.opts.suspension {
            let m = &p.mass;
            let k = &p.rates;
            let zb_f = s[ZV] + m.l_front * s[ZV + 2].sin();
            let zb_r = s[ZV] - m.l_rear * s[ZV + 2].sin();
            e += 0.5 * m.sprung * s[ZV + 1].powi(2)
                + 0.5 * m.pitch_inertia_pivot * s[ZV + 3].powi(2)
                - m.sprung * s[V] * m.h * s[ZV + 3]
                - m.sprung * G * m.h * (1.0 - libm::cos(s[ZV + 2]))
                + 0.5 * m.unsprung_front * s[ZV + 5].powi(2)
                + 0.5 * m.unsprung_rear * s[ZV + 7].powi(2)
                + 0.5 * k.k_f * (zb_f - s[ZV + 4]).powi(2)
                + 0.5 * k.k_r * (zb_r - s[ZV + 6]).powi(2)
                + 0.5 * k.kt_f * s[ZV + 4].powi(2)
                + 0.5 * k.kt_r * s[ZV + 6].powi(2);
        }
        e
    }
}

#[cfg(test)]
mod tests {
    use super::brake::{PressureRamp, STOP_HOLD_NM};
    use super::*;

    fn plant() -> Plant {
        Plant::new(
            &Vehicle::thesis(),
            0.0,
            Surface::Dry,
            None,
            ModelOptions::default(),
        )
    }

    #[test]
    fn a_braked_stop_from_76_rpm_takes_a_plausible_time() {
        let mut p = plant();
        let rpm_to_mps = p.params().r / p.params().n / RAD_S_TO_RPM;
        p.set_initial_speed(76.0 * rpm_to_mps);
        let mut pedal = PressureRamp::default();
        let dt = p.step_ns() as f64 * 1e-9;
        let (mut stopped_at, mut worst_decel) = (None, 0.0f64);
        for k in 1..=40_000 {
            let v_before = p.truth().vehicle_speed_mps;
            p.step_braked(0.0, pedal.toward(STOP_HOLD_NM, dt));
            let v = p.truth().vehicle_speed_mps;
            worst_decel = worst_decel.max((v_before - v) / dt);
            if stopped_at.is_none() && v == 0.0 {
                stopped_at = Some(k as f64 * dt);
            }
            if stopped_at.is_some() {
                assert_eq!(v, 0.0, "held once stopped ({k})");
            }
        }
        // the old plant stopped in one step (125 µs)
        let t = stopped_at.expect("stops");
        assert!((0.05..0.5).contains(&t), "{t} s");
        // no faster than the stop pressure, rolling resistance and drag give
        let m = p.params().mass.total;
        let limit = (STOP_HOLD_NM / p.params().r + 0.02 * m * G) / m;
        assert!(worst_decel < limit, "{worst_decel} m/s² over {limit}");
        assert!(p.modes.brakes);
    }

    #[test]
    fn locked_wheels_stay_held_while_the_shaft_twists() {
        let mut p = plant();
        for _ in 0..8000 {
            p.step(50.0, true);
        }
        let t = p.truth();
        assert_eq!((t.vehicle_speed_mps, t.rear_axle_speed_rad_s), (0.0, 0.0));
        // 50 Nm through the gear twists the axle by about 614/9100 rad
        let twist = t.shaft_twist_rad;
        assert!((twist - 50.0 * 12.28 / 9100.0).abs() < 0.01, "{twist}");
        assert!(p.modes.brakes);
        // and held when the torque is removed (the motor swings, §5.2.3)
        for _ in 0..8000 {
            p.step(0.0, true);
            assert_eq!(p.truth().vehicle_speed_mps, 0.0);
        }
    }

    #[test]
    fn more_torque_than_the_brakes_hold_moves_the_vehicle_braked() {
        let mut p = plant();
        // 100 Nm of brake against 50 Nm through the gear (614 Nm)
        let mut moved = None;
        for k in 0..16000 {
            p.step_braked(50.0, 100.0);
            if moved.is_none() && p.truth().vehicle_speed_mps > 0.0 {
                moved = Some(k);
            }
        }
        assert!(moved.is_some() && !p.modes.brakes);
        // released, it rolls on; braked hard again it stops and is held
        for _ in 0..16000 {
            p.step_braked(0.0, brake::FULL_PEDAL_NM);
        }
        assert_eq!(p.truth().vehicle_speed_mps, 0.0);
        assert!(p.modes.brakes);
    }
}
