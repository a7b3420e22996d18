//! The vehicle parameter file (thesis Tables 5.1, 5.2, §5.2.2–5.2.8, tyre
//! Table 4.1). One schema, read by both the plant (`plant`) and the offline
//! design (`design`). The shipped default is `data/vehicles/thesis.toml`.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::util::config::{self, require_non_negative, require_positive, ConfigError};

/// The default vehicle file, compiled in so the binary works from anywhere.
pub const THESIS_VEHICLE_TOML: &str = include_str!("../data/vehicles/thesis.toml");

/// Standard gravity, m/s².
pub const G: f64 = 9.81;

/// A complete vehicle description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Vehicle {
    pub name: String,
    pub drivetrain: Drivetrain,
    pub body: Body,
    pub rolling: Rolling,
    pub suspension: Suspension,
    pub tyres: Tyres,
}

/// Motor, gearbox, backlash, axle and wheels (Table 5.2, §5.2.2–5.2.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drivetrain {
    pub gear_ratio: f64,
    pub tyre_radius_m: f64,
    pub axle_stiffness_nm_per_rad: f64,
    pub axle_damping_nm_per_rad_s: f64,
    pub backlash_deg_at_motor: f64,
    pub motor_inertia_kgm2: f64,
    pub motor_friction_nm_per_rad_s: f64,
    pub motor_stiction_nm: f64,
    pub shaft_wheel_inertia_kgm2: f64,
    pub shaft_wheel_friction_nm_per_rad_s: f64,
    pub shaft_wheel_stiction_nm: f64,
    pub front_axle_inertia_kgm2: f64,
    pub front_axle_friction_nm_per_rad_s: f64,
    pub tyre_rot_stiffness_nm_per_rad: f64,
    pub wheel_inertia_kgm2: f64,
    pub wheel_rot_damping_nm_per_rad_s: f64,
    pub vehicle_combined_friction_n_per_mps: f64,
    pub peak_motor_torque_nm: f64,
    pub peak_motor_power_w: f64,
    pub peak_motor_speed_rpm: f64,
}

/// Masses, geometry and aerodynamics (Table 5.2, §5.2.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    pub unloaded_mass_kg: f64,
    pub sprung_pitch_inertia_kgm2: f64,
    pub wheelbase_m: f64,
    pub drag_coefficient: f64,
    pub frontal_area_m2: f64,
    pub air_density_kg_m3: f64,
    /// Which form of eq. 4.16 the drag takes (required: the thesis prints
    /// it without the ½ of the standard form, `docs/plant.md`).
    pub drag_formula: DragFormula,
    pub unsprung_front_kg: f64,
    pub unsprung_rear_kg: f64,
    pub components: Vec<MassComponent>,
    pub load_position: Position,
}

/// One sprung mass: its distance `l_m` behind the front axle and height
/// `h_m` above the wheel centres (§5.2.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassComponent {
    pub name: String,
    pub mass_kg: f64,
    pub l_m: f64,
    pub h_m: f64,
}

/// Where a load sits (§5.2.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Position {
    pub l_m: f64,
    pub h_m: f64,
}

/// The form of the aerodynamic drag, eq. 4.16.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragFormula {
    /// The standard form ½·C_d·A·ρ·v² (what the thesis' reference [79]
    /// uses).
    Half,
    /// Eq. 4.16 as printed: C_d·A·ρ·v², no ½.
    AsPrinted,
}

impl DragFormula {
    /// The factor in front of C_d·A·ρ·v².
    pub fn factor(self) -> f64 {
        match self {
            DragFormula::Half => 0.5,
            DragFormula::AsPrinted => 1.0,
        }
    }
}

/// Rolling resistance coefficients (§5.2.6, eqs. 4.22–4.24). The
/// speed-squared coefficient comes in exactly one of two readings
/// (`docs/plant.md`, "Road load: which reading of §5.2.6"): per unit
/// weight, as eq. 4.24 multiplies it by Fz (`cr2_s2_per_m2`), or as an
/// absolute force coefficient, F = C_r2·v² (`cr2_n_s2_per_m2`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rolling {
    pub cr0: f64,
    pub cr0_moving_scaler: f64,
    pub cr1_s_per_m: f64,
    /// C_r2 per unit weight, s²/m² (eq. 4.24 as printed: ·Fz).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cr2_s2_per_m2: Option<f64>,
    /// C_r2 as a force coefficient, N·s²/m² (not multiplied by Fz).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cr2_n_s2_per_m2: Option<f64>,
}

/// The speed-squared rolling coefficient in its reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cr2 {
    /// s²/m², multiplied by the axle load (eq. 4.24 as printed).
    PerWeight(f64),
    /// N·s²/m², a force coefficient independent of the load.
    Force(f64),
}

impl Rolling {
    /// C_r2 in the reading the file gives; `None` when the file gives
    /// neither key or both ([`Vehicle::validate`] refuses that).
    pub fn cr2(&self) -> Option<Cr2> {
        match (self.cr2_s2_per_m2, self.cr2_n_s2_per_m2) {
            (Some(c), None) => Some(Cr2::PerWeight(c)),
            (None, Some(c)) => Some(Cr2::Force(c)),
            _ => None,
        }
    }
}

/// Suspension and tyre vertical stiffness and damping (§5.2.8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suspension {
    pub k_front_n_per_m: f64,
    pub k_rear_n_per_m: f64,
    pub c_front_n_per_mps: f64,
    pub c_rear_n_per_mps: f64,
    pub k_tyre_front_n_per_m: f64,
    pub k_tyre_rear_n_per_m: f64,
}

/// Magic-formula coefficients per surface (Table 4.1, eq. 4.52).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tyres {
    pub dry: MagicFormula,
    pub wet: MagicFormula,
    pub icy: MagicFormula,
}

/// μ(slip) = D sin(C atan(B s − E (B s − atan(B s)))), D = μ_max (eq. 4.52).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MagicFormula {
    pub mu_max: f64,
    pub b: f64,
    pub c: f64,
    pub e: f64,
}

/// Road surfaces of Table 4.1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Surface {
    Dry,
    Wet,
    Icy,
}

impl Tyres {
    /// The coefficients for a surface.
    pub fn for_surface(&self, surface: Surface) -> &MagicFormula {
        match surface {
            Surface::Dry => &self.dry,
            Surface::Wet => &self.wet,
            Surface::Icy => &self.icy,
        }
    }
}

impl Vehicle {
    /// The thesis vehicle (`data/vehicles/thesis.toml`).
    pub fn thesis() -> Vehicle {
        Vehicle::from_toml_str(THESIS_VEHICLE_TOML, Path::new("data/vehicles/thesis.toml"))
            .expect("the shipped vehicle file is valid (tested)")
    }

    /// Reads and validates a vehicle file.
    pub fn load(file: &Path) -> Result<Vehicle, ConfigError> {
        Vehicle::from_toml_str(&config::read_text(file)?, file)
    }

    /// Parses and validates vehicle TOML; `file` labels errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Vehicle, ConfigError> {
        let vehicle: Vehicle = config::parse_toml(text, file)?;
        vehicle.validate(file)?;
        Ok(vehicle)
    }

    /// Rejects physically impossible parameters, naming the key.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let d = &self.drivetrain;
        for (key, v) in [
            ("drivetrain.gear_ratio", d.gear_ratio),
            ("drivetrain.tyre_radius_m", d.tyre_radius_m),
            (
                "drivetrain.axle_stiffness_nm_per_rad",
                d.axle_stiffness_nm_per_rad,
            ),
            ("drivetrain.backlash_deg_at_motor", d.backlash_deg_at_motor),
            ("drivetrain.motor_inertia_kgm2", d.motor_inertia_kgm2),
            (
                "drivetrain.shaft_wheel_inertia_kgm2",
                d.shaft_wheel_inertia_kgm2,
            ),
            (
                "drivetrain.front_axle_inertia_kgm2",
                d.front_axle_inertia_kgm2,
            ),
            (
                "drivetrain.tyre_rot_stiffness_nm_per_rad",
                d.tyre_rot_stiffness_nm_per_rad,
            ),
            ("drivetrain.wheel_inertia_kgm2", d.wheel_inertia_kgm2),
            ("drivetrain.peak_motor_torque_nm", d.peak_motor_torque_nm),
            ("drivetrain.peak_motor_power_w", d.peak_motor_power_w),
            ("drivetrain.peak_motor_speed_rpm", d.peak_motor_speed_rpm),
            ("body.unloaded_mass_kg", self.body.unloaded_mass_kg),
            (
                "body.sprung_pitch_inertia_kgm2",
                self.body.sprung_pitch_inertia_kgm2,
            ),
            ("body.wheelbase_m", self.body.wheelbase_m),
            (
                "suspension.k_front_n_per_m",
                self.suspension.k_front_n_per_m,
            ),
            ("suspension.k_rear_n_per_m", self.suspension.k_rear_n_per_m),
            (
                "suspension.k_tyre_front_n_per_m",
                self.suspension.k_tyre_front_n_per_m,
            ),
            (
                "suspension.k_tyre_rear_n_per_m",
                self.suspension.k_tyre_rear_n_per_m,
            ),
        ] {
            require_positive(file, key, v)?;
        }
        for (key, v) in [
            (
                "drivetrain.axle_damping_nm_per_rad_s",
                d.axle_damping_nm_per_rad_s,
            ),
            (
                "drivetrain.motor_friction_nm_per_rad_s",
                d.motor_friction_nm_per_rad_s,
            ),
            ("drivetrain.motor_stiction_nm", d.motor_stiction_nm),
            (
                "drivetrain.shaft_wheel_friction_nm_per_rad_s",
                d.shaft_wheel_friction_nm_per_rad_s,
            ),
            (
                "drivetrain.shaft_wheel_stiction_nm",
                d.shaft_wheel_stiction_nm,
            ),
            (
                "drivetrain.front_axle_friction_nm_per_rad_s",
                d.front_axle_friction_nm_per_rad_s,
            ),
            (
                "drivetrain.wheel_rot_damping_nm_per_rad_s",
                d.wheel_rot_damping_nm_per_rad_s,
            ),
            (
                "drivetrain.vehicle_combined_friction_n_per_mps",
                d.vehicle_combined_friction_n_per_mps,
            ),
            ("body.drag_coefficient", self.body.drag_coefficient),
            ("body.frontal_area_m2", self.body.frontal_area_m2),
            ("body.air_density_kg_m3", self.body.air_density_kg_m3),
            ("body.unsprung_front_kg", self.body.unsprung_front_kg),
            ("body.unsprung_rear_kg", self.body.unsprung_rear_kg),
            ("rolling.cr0", self.rolling.cr0),
            ("rolling.cr0_moving_scaler", self.rolling.cr0_moving_scaler),
            ("rolling.cr1_s_per_m", self.rolling.cr1_s_per_m),
            (
                "suspension.c_front_n_per_mps",
                self.suspension.c_front_n_per_mps,
            ),
            (
                "suspension.c_rear_n_per_mps",
                self.suspension.c_rear_n_per_mps,
            ),
        ] {
            require_non_negative(file, key, v)?;
        }
        let cr2_key = match self.rolling.cr2() {
            Some(Cr2::PerWeight(c)) => ("rolling.cr2_s2_per_m2", c),
            Some(Cr2::Force(c)) => ("rolling.cr2_n_s2_per_m2", c),
            None => {
                return Err(ConfigError::invalid(
                    file,
                    "rolling.cr2_s2_per_m2",
                    "give exactly one of `cr2_s2_per_m2` (per unit weight, s²/m², \
                     multiplied by Fz as eq. 4.24 prints it) and `cr2_n_s2_per_m2` \
                     (a force coefficient, N·s²/m²): the thesis' C_r2 is ambiguous \
                     (docs/plant.md)",
                ))
            }
        };
        require_non_negative(file, cr2_key.0, cr2_key.1)?;
        for (i, c) in self.body.components.iter().enumerate() {
            require_positive(file, &format!("body.components[{i}].mass_kg"), c.mass_kg)?;
        }
        for (name, t) in [
            ("dry", &self.tyres.dry),
            ("wet", &self.tyres.wet),
            ("icy", &self.tyres.icy),
        ] {
            require_positive(file, &format!("tyres.{name}.mu_max"), t.mu_max)?;
            require_positive(file, &format!("tyres.{name}.b"), t.b)?;
            require_positive(file, &format!("tyres.{name}.c"), t.c)?;
        }
        Ok(())
    }

    /// Backlash gap at the motor, rad.
    pub fn backlash_rad_at_motor(&self) -> f64 {
        self.drivetrain.backlash_deg_at_motor.to_radians()
    }

    /// Total vehicle mass with a load, kg (§5.2.5).
    pub fn total_mass_kg(&self, load_kg: f64) -> f64 {
        self.body.unloaded_mass_kg + load_kg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_vehicle_is_table_5_2() {
        let v = Vehicle::thesis();
        assert_eq!(v.drivetrain.gear_ratio, 12.28);
        assert_eq!(v.drivetrain.axle_stiffness_nm_per_rad, 9100.0);
        assert_eq!(v.body.unloaded_mass_kg, 482.5);
        // the sprung components plus unsprung masses make the 482.5 kg of §5.2.5
        let sprung: f64 = v.body.components.iter().map(|c| c.mass_kg).sum();
        let total = sprung + v.body.unsprung_front_kg + v.body.unsprung_rear_kg;
        assert!((total - 482.5).abs() < 1e-9, "{total}");
    }

    #[test]
    fn impossible_parameters_name_their_key() {
        let bad =
            THESIS_VEHICLE_TOML.replace("motor_inertia_kgm2 = 0.0065", "motor_inertia_kgm2 = 0.0");
        let err = Vehicle::from_toml_str(&bad, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("drivetrain.motor_inertia_kgm2"), "{err}");
        let bad = THESIS_VEHICLE_TOML.replace(
            "backlash_deg_at_motor = 20.0",
            "backlash_deg_at_motor = -1.0",
        );
        let err = Vehicle::from_toml_str(&bad, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("backlash_deg_at_motor"), "{err}");
    }

    #[test]
    fn ambiguous_road_load_is_refused() {
        // the error for the thesis vehicle with `from` replaced by `to`
        let err = |from: &str, to: &str| {
            Vehicle::from_toml_str(&THESIS_VEHICLE_TOML.replace(from, to), Path::new("v.toml"))
                .unwrap_err()
                .to_string()
        };
        // both readings of C_r2 at once, or neither
        let cr2 = "cr2_n_s2_per_m2 = 0.0042";
        for to in [format!("{cr2}\ncr2_s2_per_m2 = 0.0042"), String::new()] {
            let e = err(cr2, &to);
            assert!(e.contains("v.toml") && e.contains("exactly one of"), "{e}");
        }
        // the drag formula must be stated, and be one of the two
        let drag = "drag_formula = \"half\"";
        assert!(err(drag, "").contains("drag_formula"));
        assert!(err(drag, "drag_formula = \"full\"").contains("full"));
        let v = Vehicle::thesis();
        assert_eq!(v.rolling.cr2(), Some(Cr2::Force(0.0042)));
        assert_eq!(v.body.drag_formula, DragFormula::Half);
    }

    #[test]
    fn missing_and_unknown_keys_are_errors() {
        let missing = THESIS_VEHICLE_TOML.replace("gear_ratio = 12.28", "");
        let err = Vehicle::from_toml_str(&missing, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("gear_ratio") && err.contains("v.toml"),
            "{err}"
        );
        let unknown = THESIS_VEHICLE_TOML.replace(
            "gear_ratio = 12.28",
            "gear_ratio = 12.28\ngear_ration = 1.0",
        );
        let err = Vehicle::from_toml_str(&unknown, Path::new("v.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("gear_ration"), "{err}");
    }
}
