//! Longitudinal tyre slip by the magic formula (thesis §4.5, eqs.
//! 4.51–4.53, Table 4.1), with the approximation of Fig. 4.39: the friction
//! coefficient does not vary with slip until the peak is passed.

use crate::vehicle::MagicFormula;

/// Slip speeds below this are treated as this in the denominator of
/// eq. 4.51, m/s. (The thesis formula is singular at standstill; the floor
/// only matters below walking pace.)
pub const SLIP_SPEED_FLOOR_MPS: f64 = 0.1;

/// Eq. 4.51: s = (r·ω − v) / max(|r·ω|, |v|).
#[inline]
pub fn slip(wheel_surface_speed: f64, vehicle_speed: f64) -> f64 {
    let den = wheel_surface_speed
        .abs()
        .max(vehicle_speed.abs())
        .max(SLIP_SPEED_FLOOR_MPS);
    (wheel_surface_speed - vehicle_speed) / den
}

/// Eq. 4.52: μ = D sin(C atan(B s − E(B s − atan(B s)))), D = μ_max.
#[inline]
pub fn magic_formula(mf: &MagicFormula, s: f64) -> f64 {
    let bs = mf.b * s;
    mf.mu_max * libm::sin(mf.c * libm::atan(bs - mf.e * (bs - libm::atan(bs))))
}

/// A surface's tyre curve with its peak located once.
#[derive(Debug, Clone, Copy)]
pub struct TyreCurve {
    pub mf: MagicFormula,
    /// Slip at which eq. 4.52 peaks.
    pub s_peak: f64,
    /// The peak friction coefficient (≈ μ_max).
    pub mu_peak: f64,
}

impl TyreCurve {
    /// Finds the peak of eq. 4.52 on 0 < s ≤ 5 by a fine scan then golden
    /// section refinement.
    pub fn new(mf: MagicFormula) -> TyreCurve {
        let n = 5000;
        let mut best = (0.0, 0.0);
        for i in 1..=n {
            let s = 5.0 * i as f64 / n as f64;
            let mu = magic_formula(&mf, s);
            if mu > best.1 {
                best = (s, mu);
            }
        }
        let (mut a, mut b) = ((best.0 - 0.001).max(0.0), best.0 + 0.001);
        let g = 0.5 * (5f64.sqrt() - 1.0);
        for _ in 0..60 {
            let c = b - g * (b - a);
            let d = a + g * (b - a);
            if magic_formula(&mf, c) > magic_formula(&mf, d) {
                b = d;
            } else {
                a = c;
            }
        }
        let s_peak = 0.5 * (a + b);
        TyreCurve {
            mf,
            s_peak,
            mu_peak: magic_formula(&mf, s_peak),
        }
    }

    /// Fig. 4.39: μ is the peak value (signed by slip) up to the peak slip,
    /// then eq. 4.52.
    #[inline]
    pub fn mu_sliding(&self, s: f64) -> f64 {
        if s.abs() <= self.s_peak {
            self.mu_peak * s.signum()
        } else {
            magic_formula(&self.mf, s)
        }
    }

    /// Eq. 4.53, Fx = μ·Fz, while sliding.
    #[inline]
    pub fn force(&self, s: f64, fz: f64) -> f64 {
        self.mu_sliding(s) * fz
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::{Surface, Vehicle};

    #[test]
    fn slip_definition() {
        assert_eq!(slip(2.0, 2.0), 0.0);
        assert_eq!(slip(0.0, 2.0), -1.0); // locked wheel
        assert!((slip(-1.0, 2.0) + 1.5).abs() < 1e-12); // driven backwards
        assert!((slip(3.0, 2.0) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn table_4_1_peaks_in_order() {
        let v = Vehicle::thesis();
        let dry = TyreCurve::new(v.tyres.for_surface(Surface::Dry).to_owned());
        let wet = TyreCurve::new(*v.tyres.for_surface(Surface::Wet));
        let icy = TyreCurve::new(*v.tyres.for_surface(Surface::Icy));
        // D = μ_max is reached (C > 1 so sin reaches 1)
        assert!((dry.mu_peak - 0.6).abs() < 1e-6, "{}", dry.mu_peak);
        assert!((wet.mu_peak - 0.5).abs() < 1e-6);
        assert!((icy.mu_peak - 0.2).abs() < 1e-6);
        // a larger C peaks earlier and falls faster (§4.5)
        assert!(icy.s_peak < wet.s_peak && wet.s_peak < dry.s_peak);
        assert!(magic_formula(&icy.mf, 1.0) / 0.2 < magic_formula(&dry.mf, 1.0) / 0.6);
        // odd in slip; flat below the peak (Fig. 4.39)
        assert_eq!(dry.mu_sliding(-0.01), -dry.mu_peak);
        assert!((magic_formula(&dry.mf, -0.3) + magic_formula(&dry.mf, 0.3)).abs() < 1e-12);
    }
}
