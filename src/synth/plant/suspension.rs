//! Mass placement and the half-car suspension (thesis §4.4, eqs.
//! 4.25–4.50; parameters §5.2.5, §5.2.8).
//!
//! Vertical coordinates here are *upwards* and measured from the static
//! equilibrium on a level road, so gravity and spring preload cancel; pitch
//! φ is positive nose-up. (The thesis measures z downwards; the equations
//! are the same with the signs turned.)

use crate::vehicle::{Vehicle, G};

/// Where the sprung mass sits, with a load placed as §5.2.5 describes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassLayout {
    /// Total mass m_total, kg.
    pub total: f64,
    /// Sprung mass m_s, kg.
    pub sprung: f64,
    pub unsprung_front: f64,
    pub unsprung_rear: f64,
    /// Centre of gravity of the sprung mass behind the front axle, m
    /// (l_f-total).
    pub l_front: f64,
    /// ... ahead of the rear axle, m (l_r = l − l_f).
    pub l_rear: f64,
    /// Height of the sprung centre of gravity above the wheel centres, m
    /// (h_steady-state).
    pub h: f64,
    /// Sprung pitch inertia about the centre of gravity, kg·m² (J_v-s, plus
    /// the load by the parallel-axis theorem).
    pub pitch_inertia: f64,
    /// Pitch inertia about the pitch centre, the point at wheel-centre
    /// height below the centre of gravity: J + m_s·h². Eqs. 4.35 and 4.50
    /// together describe rotation about that point (4.50 moves the centre of
    /// gravity by h·θ̈); with J about the centre of gravity instead, the
    /// coupled effective mass m − (m_s h)²/J goes negative with a 200 kg load.
    pub pitch_inertia_pivot: f64,
    /// Static normal loads (Fz_f, Fz_r), N.
    pub fz_static: (f64, f64),
    /// 1/m_s, 1/m_usp-f, 1/m_usp-r.
    pub inv_masses: (f64, f64, f64),
}

impl MassLayout {
    /// §5.2.5: the sprung components plus a load of `load_kg` at the
    /// vehicle file's load position.
    pub fn new(v: &Vehicle, load_kg: f64) -> MassLayout {
        let b = &v.body;
        let mut m = 0.0;
        let mut ml = 0.0;
        let mut mh = 0.0;
        for c in &b.components {
            m += c.mass_kg;
            ml += c.mass_kg * c.l_m;
            mh += c.mass_kg * c.h_m;
        }
        let (m0, l0, h0) = (m, ml / m, mh / m);
        m += load_kg;
        ml += load_kg * b.load_position.l_m;
        mh += load_kg * b.load_position.h_m;
        let (l_front, h) = (ml / m, mh / m);
        // parallel axis: the unloaded J about the new centre plus the load
        let j = b.sprung_pitch_inertia_kgm2
            + m0 * ((l0 - l_front).powi(2) + (h0 - h).powi(2))
            + load_kg
                * ((b.load_position.l_m - l_front).powi(2) + (b.load_position.h_m - h).powi(2));
        let l = b.wheelbase_m;
        let l_rear = l - l_front;
        let fz_f = m * G * l_rear / l + b.unsprung_front_kg * G;
        let fz_r = m * G * l_front / l + b.unsprung_rear_kg * G;
        MassLayout {
            total: m + b.unsprung_front_kg + b.unsprung_rear_kg,
            sprung: m,
            unsprung_front: b.unsprung_front_kg,
            unsprung_rear: b.unsprung_rear_kg,
            l_front,
            l_rear,
            h,
            pitch_inertia: j,
            pitch_inertia_pivot: j + m * h * h,
            fz_static: (fz_f, fz_r),
            inv_masses: (1.0 / m, 1.0 / b.unsprung_front_kg, 1.0 / b.unsprung_rear_kg),
        }
    }
}

/// The half-car state (deviations from static equilibrium).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HalfCar {
    /// Body heave z_v and rate, m, m/s.
    pub z: f64,
    pub z_dot: f64,
    /// Body pitch θ_v (nose-up) and rate, rad, rad/s.
    pub pitch: f64,
    pub pitch_dot: f64,
    /// Unsprung front/rear heights and rates.
    pub zu_f: f64,
    pub zu_f_dot: f64,
    pub zu_r: f64,
    pub zu_r_dot: f64,
}

/// Forces of the half-car model at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfCarForces {
    /// cos θ_v and sin θ_v, computed once.
    pub cos_pitch: f64,
    pub sin_pitch: f64,
    /// Suspension forces on the body, front/rear, N (4.26, 4.27).
    pub f_susp: (f64, f64),
    /// Tyre normal loads Fz_f, Fz_r including the static load, N (4.30,
    /// 4.31); never negative (a wheel can lift off).
    pub fz: (f64, f64),
    /// Tyre force deviations acting on the unsprung masses, N.
    pub f_tyre_dev: (f64, f64),
}

/// Suspension and tyre rates for the whole axle (×2 for two wheels, as in
/// 4.26–4.31).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuspensionRates {
    pub k_f: f64,
    pub k_r: f64,
    pub c_f: f64,
    pub c_r: f64,
    pub kt_f: f64,
    pub kt_r: f64,
}

impl SuspensionRates {
    pub fn new(v: &Vehicle) -> SuspensionRates {
        let s = &v.suspension;
        SuspensionRates {
            k_f: 2.0 * s.k_front_n_per_m,
            k_r: 2.0 * s.k_rear_n_per_m,
            c_f: 2.0 * s.c_front_n_per_mps,
            c_r: 2.0 * s.c_rear_n_per_mps,
            kt_f: 2.0 * s.k_tyre_front_n_per_m,
            kt_r: 2.0 * s.k_tyre_rear_n_per_m,
        }
    }
}

/// sin and cos of a body pitch angle: Taylor series to the φ⁹ / φ¹⁰ terms
/// for |φ| < 0.1 rad (truncation below 3e-17, under one ulp), `libm`
/// otherwise. Pitch angles stay around 0.01 rad, and this is a few times
/// cheaper than a general sincos. The series are evaluated in Estrin's
/// scheme with the reciprocal factorials as constants (no division, a short
/// dependency chain: the pitch feeds the suspension forces every RK4 stage).
#[inline(always)]
pub fn small_sincos(x: f64) -> (f64, f64) {
    const S3: f64 = -1.0 / 6.0;
    const S5: f64 = 1.0 / 120.0;
    const S7: f64 = -1.0 / 5040.0;
    const S9: f64 = 1.0 / 362_880.0;
    const C2: f64 = -0.5;
    const C4: f64 = 1.0 / 24.0;
    const C6: f64 = -1.0 / 720.0;
    const C8: f64 = 1.0 / 40_320.0;
    const C10: f64 = -1.0 / 3_628_800.0;
    if x.abs() < 0.1 {
        let x2 = x * x;
        let x4 = x2 * x2;
        let x8 = x4 * x4;
        // sin: x + x³·(S3 + S5·x² + x⁴·(S7 + S9·x²))
        let s = x + (x * x2) * ((S3 + S5 * x2) + x4 * (S7 + S9 * x2));
        // cos: 1 + C2·x² + x⁴·(C4 + C6·x²) + x⁸·(C8 + C10·x²)
        let c = 1.0 + ((C2 * x2 + x4 * (C4 + C6 * x2)) + x8 * (C8 + C10 * x2));
        (s, c)
    } else {
        libm::sincos(x)
    }
}

impl HalfCar {
    /// Eqs. 4.26–4.31 with the body points of 4.28/4.29 and road heights
    /// under each axle.
    #[inline(always)]
    pub fn forces(&self, m: &MassLayout, k: &SuspensionRates, z_road: (f64, f64)) -> HalfCarForces {
        let (sp, cp) = small_sincos(self.pitch);
        // with the body points zb = z ± l·sin θ, żb = ż ± l·cos θ·θ̇ (4.28,
        // 4.29) multiplied out: the position terms first (an RK4 stage's
        // positions are ready before its rates), the rates last
        let f_sf = (-k.k_f * (self.z - self.zu_f) - k.k_f * m.l_front * sp)
            - k.c_f * (self.z_dot - self.zu_f_dot)
            - (k.c_f * m.l_front * cp) * self.pitch_dot;
        let f_sr = (-k.k_r * (self.z - self.zu_r) + k.k_r * m.l_rear * sp)
            - k.c_r * (self.z_dot - self.zu_r_dot)
            + (k.c_r * m.l_rear * cp) * self.pitch_dot;
        let ft_f = -k.kt_f * (self.zu_f - z_road.0);
        let ft_r = -k.kt_r * (self.zu_r - z_road.1);
        HalfCarForces {
            cos_pitch: cp,
            sin_pitch: sp,
            f_susp: (f_sf, f_sr),
            fz: (
                (m.fz_static.0 + ft_f).max(0.0),
                (m.fz_static.1 + ft_r).max(0.0),
            ),
            f_tyre_dev: (ft_f, ft_r),
        }
    }

    /// The pitch moment on the body about the pitch centre from the springs,
    /// gravity and the wheel-torque
    /// reaction (4.35, 4.40–4.49 reduced to a couple: the thesis removes the
    /// vertical reaction components at the end of 4.48/4.49, which leaves
    /// the reaction torque −T_w acting on the body), nose-up positive. The
    /// longitudinal load transfer m_s·a·h is added by the caller, which
    /// solves it together with the longitudinal force of eq. 4.50.
    #[inline(always)]
    pub fn pitch_moment(&self, m: &MassLayout, f: &HalfCarForces, rear_wheel_torque: f64) -> f64 {
        let cp = f.cos_pitch;
        // plus gravity on the centre of gravity h above the pitch centre
        (m.l_front * cp * f.f_susp.0 - m.l_rear * cp * f.f_susp.1)
            + (rear_wheel_torque + m.sprung * G * m.h * f.sin_pitch)
    }

    /// Heave and unsprung accelerations (4.32–4.34): (z̈_v, z̈_usp-f, z̈_usp-r).
    #[inline(always)]
    pub fn vertical_accels(&self, m: &MassLayout, f: &HalfCarForces) -> (f64, f64, f64) {
        (
            (f.f_susp.0 + f.f_susp.1) * m.inv_masses.0,
            (f.f_tyre_dev.0 - f.f_susp.0) * m.inv_masses.1,
            (f.f_tyre_dev.1 - f.f_susp.1) * m.inv_masses.2,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_sincos_matches_libm() {
        for i in -1000..=1000 {
            let x = i as f64 * 1.3e-4;
            let (s, c) = small_sincos(x);
            let (ls, lc) = libm::sincos(x);
            assert!(
                (s - ls).abs() <= 2.0 * f64::EPSILON * ls.abs().max(1e-300),
                "{x}"
            );
            assert!((c - lc).abs() <= 2.0 * f64::EPSILON, "{x}");
        }
        assert_eq!(small_sincos(0.5), libm::sincos(0.5));
    }

    #[test]
    fn layout_matches_5_2_5() {
        let v = Vehicle::thesis();
        let m = MassLayout::new(&v, 0.0);
        assert!((m.total - 482.5).abs() < 1e-9);
        assert!((m.sprung - 417.5).abs() < 1e-9);
        // Table 5.2: h = 0.33 m; l_f = 1.02 m (the components give 0.978)
        assert!((m.h - 0.33).abs() < 0.005, "{}", m.h);
        assert!((m.l_front - 1.0).abs() < 0.03, "{}", m.l_front);
        assert!(((m.fz_static.0 + m.fz_static.1) - 482.5 * G).abs() < 1e-6);
        // a load at 0.825 m moves the centre of gravity forward and adds J
        let l = MassLayout::new(&v, 200.0);
        assert!(l.l_front < m.l_front && l.pitch_inertia > m.pitch_inertia);
        assert!(((l.fz_static.0 + l.fz_static.1) - 682.5 * G).abs() < 1e-6);
    }

    #[test]
    fn static_equilibrium_is_force_free() {
        let v = Vehicle::thesis();
        let m = MassLayout::new(&v, 0.0);
        let k = SuspensionRates::new(&v);
        let hc = HalfCar::default();
        let f = hc.forces(&m, &k, (0.0, 0.0));
        assert_eq!(f.fz, m.fz_static);
        assert_eq!(hc.vertical_accels(&m, &f), (0.0, 0.0, 0.0));
        // nose-up pitch loads the rear springs (negative force = pushing down)
        let p = HalfCar {
            pitch: 0.01,
            ..HalfCar::default()
        };
        let f = p.forces(&m, &k, (0.0, 0.0));
        assert!(f.f_susp.0 < 0.0 && f.f_susp.1 > 0.0);
        assert!(
            p.pitch_moment(&m, &f, 0.0) < 0.0,
            "springs restore the pitch"
        );
    }
}
