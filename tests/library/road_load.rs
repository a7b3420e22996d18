//! The road load of the default vehicle (`docs/plant.md`, "Road load: which
//! reading of §5.2.6"): the §5.3.2 loss split at 1500 rpm and the top speed
//! at the motor envelope (Table 5.1, Fig. 5.9), computed with the plant's
//! own loss terms (`Params::steady_losses`, `Params::top_speed`).

use std::f64::consts::PI;

use drivebench::synth::plant::{ModelOptions, Params, Plant, RAD_S_TO_RPM};
use drivebench::vehicle::{DragFormula, Surface, Vehicle};

/// §5.3.2: at 1500 rpm the "C_r0" (speed-independent stiction) losses are
/// 56 % and the speed-squared losses 4 % of the total.
const THESIS_CONSTANT: f64 = 0.56;
const THESIS_SQUARE: f64 = 0.04;
/// Tolerances, as fractions of the total. The thesis' split is read off a
/// bar chart (Fig. 5.23) and quoted to whole percent; its own operating
/// point is inconsistent (1500 rpm is 2.69 m/s, the text says 2.75 m/s,
/// which moves the split by 0.6 points here); and the two-mass model it
/// was made for lumps the drivetrain losses differently (b_v 18.8 in
/// Table 5.2, 72.7 in Appendix A). ±5 points on the 56 % and ±2 points
/// (half of it) on the 4 % keep the claims' meaning: stiction is the
/// majority, the speed-squared part a small minority that linearising in
/// b_v may neglect. The literal §5.2.6 reading misses both by far (30 %,
/// 52 %).
const TOL_CONSTANT: f64 = 0.05;
const TOL_SQUARE: f64 = 0.02;

fn rpm_to_mps(p: &Params, rpm: f64) -> f64 {
    rpm * PI / 30.0 / p.n * p.r
}

fn params(v: &Vehicle, load_kg: f64) -> Params {
    Params::new(v, load_kg, Surface::Dry, false)
}

/// (constant share, speed-squared share) at 1500 rpm, unloaded.
fn split_1500(v: &Vehicle) -> (f64, f64) {
    let p = params(v, 0.0);
    let l = p.steady_losses(rpm_to_mps(&p, 1500.0));
    eprintln!(
        "1500 rpm: total {:.1} N ({:.3} Nm at the motor), constant {:.1} %, speed² {:.1} %, {l:?}",
        l.total(),
        l.total() * p.r / p.n,
        100.0 * l.constant() / l.total(),
        100.0 * l.speed_squared() / l.total()
    );
    (l.constant() / l.total(), l.speed_squared() / l.total())
}

fn meets_5_3_2((constant, square): (f64, f64)) -> bool {
    (constant - THESIS_CONSTANT).abs() <= TOL_CONSTANT
        && (square - THESIS_SQUARE).abs() <= TOL_SQUARE
}

#[test]
fn default_vehicle_meets_the_5_3_2_loss_split() {
    let split = split_1500(&Vehicle::thesis());
    assert!(meets_5_3_2(split), "{split:?}");
}

#[test]
fn the_rejected_readings_miss_the_5_3_2_loss_split() {
    // §5.2.6 as printed: C_r2 per unit weight, drag without ½
    let mut literal = Vehicle::thesis();
    literal.rolling.cr2_n_s2_per_m2 = None;
    literal.rolling.cr2_s2_per_m2 = Some(0.0042);
    literal.body.drag_formula = DragFormula::AsPrinted;
    assert!(!meets_5_3_2(split_1500(&literal)));
    // C_r2 per unit weight with the standard drag
    literal.body.drag_formula = DragFormula::Half;
    assert!(!meets_5_3_2(split_1500(&literal)));
    // C_r2 as a force coefficient, drag as printed (speed² ≈ 10 %)
    let mut no_half = Vehicle::thesis();
    no_half.body.drag_formula = DragFormula::AsPrinted;
    assert!(!meets_5_3_2(split_1500(&no_half)));
}

#[test]
fn top_speed_at_the_envelope_is_above_5000_rpm_with_every_load() {
    let v = Vehicle::thesis();
    for load in [0.0, 200.0, 500.0] {
        let p = params(&v, load);
        let top = p.top_speed();
        let rpm = top / p.r * p.n * RAD_S_TO_RPM;
        eprintln!("{load} kg: top speed {top:.2} m/s = {rpm:.0} rpm");
        assert!(rpm >= 5000.0, "{load} kg: {rpm} rpm");
        // the balance holds there: the envelope force equals the losses
        let (f, l) = (p.envelope_force(top), p.steady_losses(top).total());
        assert!((f - l).abs() < 1e-6 * f, "{f} vs {l}");
    }
    // with the literal reading it stays near 3700 rpm
    let mut literal = v.clone();
    literal.rolling.cr2_n_s2_per_m2 = None;
    literal.rolling.cr2_s2_per_m2 = Some(0.0042);
    literal.body.drag_formula = DragFormula::AsPrinted;
    let p = params(&literal, 0.0);
    let rpm = p.top_speed() / p.r * p.n * RAD_S_TO_RPM;
    assert!((3600.0..3800.0).contains(&rpm), "{rpm}");
}

#[test]
fn full_plant_at_peak_torque_passes_5000_rpm() {
    // the whole plant (suspension, tyre slip) with 50 Nm demanded, which the
    // plant limits to its envelope (P_pk/ω above the corner); the vehicle
    // speed, not the motor's (the tyres may spin at the start), must pass
    // the 5000 rpm equivalent
    let v = Vehicle::thesis();
    let mut plant = Plant::new(&v, 0.0, Surface::Dry, None, ModelOptions::default());
    let (n, r) = (plant.params().n, plant.params().r);
    let mut t_5000 = None;
    let steps = (20e9 / plant.step_ns() as f64) as i64;
    for _ in 0..steps {
        plant.step(50.0, false);
        if plant.truth().vehicle_speed_mps / r * n * RAD_S_TO_RPM >= 5000.0 {
            t_5000 = Some(plant.time_ns() as f64 * 1e-9);
            break;
        }
    }
    eprintln!("vehicle at the 5000 rpm equivalent after {t_5000:?} s at the envelope");
    assert!(t_5000.is_some(), "not at 5000 rpm after 20 s");
}
