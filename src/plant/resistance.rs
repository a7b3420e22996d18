//! Vehicle losses (thesis §4.3): aerodynamic drag (4.16), road gradient from
//! front and rear axle heights on a ramp (4.17–4.21), rolling resistance with
//! stationary and moving stiction (4.22–4.24).

/// Eq. 4.16: F_drag = k·C_d·A·ρ·(v + v_wind)²·sgn(v + v_wind), returned as
/// a force opposing the relative air speed (wind speed 0, indoor tests).
/// `factor` k is ½ in the standard form, 1 as the thesis prints 4.16
/// ([`crate::vehicle::DragFormula`]).
#[inline]
pub fn drag_force(factor: f64, cd: f64, area: f64, rho: f64, v: f64) -> f64 {
    -factor * cd * area * rho * v * v.abs()
}

/// A fixed-angle ramp starting `start_m` along the track (Fig. 4.33).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ramp {
    pub start_m: f64,
    pub angle_rad: f64,
}

impl Ramp {
    /// sin θ of the ramp angle.
    #[inline]
    pub fn sin_angle(&self) -> f64 {
        libm::sin(self.angle_rad)
    }

    /// Eqs. 4.20/4.21 integrated in closed form: z = ∫ v·sin θ dt =
    /// sin θ·(x − x_start) once the axle at track position `x` is on the ramp.
    #[inline]
    pub fn road_height(&self, x: f64) -> f64 {
        self.road_height_with(self.sin_angle(), x)
    }

    /// [`Ramp::road_height`] with sin θ ([`Ramp::sin_angle`]) computed by
    /// the caller once.
    #[inline]
    pub fn road_height_with(&self, sin_angle: f64, x: f64) -> f64 {
        if x > self.start_m {
            sin_angle * (x - self.start_m)
        } else {
            0.0
        }
    }
}

/// Eq. 4.17: θ_veh = asin((z_road-f − z_road-r)/l).
#[inline]
pub fn vehicle_angle(z_front: f64, z_rear: f64, wheelbase: f64) -> f64 {
    libm::asin(((z_front - z_rear) / wheelbase).clamp(-1.0, 1.0))
}

/// Eq. 4.19: F_grad = (Fz_f + Fz_r)·(z_road-f − z_road-r)/l, signed to
/// push the vehicle back down an uphill (negative x) slope.
#[inline]
pub fn gradient_force(fz_total: f64, z_front: f64, z_rear: f64, wheelbase: f64) -> f64 {
    -fz_total * (z_front - z_rear) / wheelbase
}

/// Rolling-resistance coefficients of §5.2.6. `cr2` is per unit weight
/// (eq. 4.24 as printed), `cr2_force` a force coefficient, N·s²/m²
/// (F = C_r2·v², independent of the load); a vehicle file sets one of
/// them, the other is 0.
#[derive(Debug, Clone, Copy)]
pub struct Rolling {
    pub cr0: f64,
    pub scaler: f64,
    pub cr1: f64,
    pub cr2: f64,
    pub cr2_force: f64,
}

impl Rolling {
    /// Eq. 4.24, moving: −(C_r0·C_r0-scaler + C_r1|v| + C_r2 v²)·Fz·sgn(v),
    /// per axle (the per-weight terms only; see [`Rolling::moving_total`]).
    #[inline]
    pub fn moving(&self, v: f64, fz: f64) -> f64 {
        let c = self.cr0 * self.scaler + self.cr1 * v.abs() + self.cr2 * v * v;
        -c * fz * v.signum()
    }

    /// The moving rolling resistance of both axles: eq. 4.24 per axle plus
    /// the load-independent −C_r2·v²·sgn(v) of the force reading of C_r2.
    #[inline]
    pub fn moving_total(&self, v: f64, fz_front: f64, fz_rear: f64) -> f64 {
        self.moving(v, fz_front) + self.moving(v, fz_rear) - self.cr2_force * v * v.abs()
    }

    /// The stationary threshold of eqs. 4.22/4.23: while |F_wheel| stays
    /// below C_r0·Fz the vehicle does not move (4.22); above it the rolling
    /// resistance is −C_r0·Fz·sgn(F) (4.23).
    #[inline]
    pub fn stationary_limit(&self, fz_total: f64) -> f64 {
        self.cr0 * fz_total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drag_opposes_motion_and_is_quadratic() {
        assert!((drag_force(1.0, 1.0, 2.0, 1.2, 3.0) + 21.6).abs() < 1e-12);
        assert!((drag_force(1.0, 1.0, 2.0, 1.2, -3.0) - 21.6).abs() < 1e-12);
        assert!((drag_force(0.5, 1.0, 2.0, 1.2, 3.0) + 10.8).abs() < 1e-12);
    }

    #[test]
    fn ramp_heights_and_gradient() {
        let r = Ramp {
            start_m: 5.0,
            angle_rad: 5f64.to_radians(),
        };
        assert_eq!(r.road_height(4.0), 0.0);
        let l = 1.65;
        // fully on the ramp: θ_veh = road angle and F = m g sin θ
        let (zf, zr) = (r.road_height(20.0), r.road_height(20.0 - l));
        assert!((vehicle_angle(zf, zr, l) - 5f64.to_radians()).abs() < 1e-12);
        let f = gradient_force(4733.0, zf, zr, l);
        assert!((f + 4733.0 * 5f64.to_radians().sin()).abs() < 1e-9);
        // half on: a smaller force (Fig. 4.32)
        let (zf, zr) = (r.road_height(5.8), r.road_height(5.8 - l));
        assert!(gradient_force(4733.0, zf, zr, l).abs() < f.abs());
    }

    #[test]
    fn rolling_moving_is_lower_than_breakaway() {
        let r = Rolling {
            cr0: 0.0176,
            scaler: 0.7,
            cr1: 0.0015,
            cr2: 0.0042,
            cr2_force: 0.0,
        };
        let fz = 4733.0;
        assert!(r.moving(1e-3, fz).abs() < r.stationary_limit(fz));
        assert!(r.moving(-2.0, fz) > 0.0);
        // the force reading does not scale with the load
        let f = Rolling {
            cr2: 0.0,
            cr2_force: 0.0042,
            ..r
        };
        let extra = |fz: f64| f.moving_total(3.0, fz, fz) - 2.0 * f.moving(3.0, fz);
        assert!((extra(1000.0) + 0.0042 * 9.0).abs() < 1e-12);
        assert_eq!(extra(1000.0), extra(5000.0));
    }
}
