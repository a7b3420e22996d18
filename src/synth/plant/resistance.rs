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

/// A road of level and fixed-angle stretches (§4.3.3: "a level surface
/// followed by a fixed gradient ramp", or a varying gradient "lookup
/// table"): segment i has angle θ_i from its start x_i to the next
/// segment's start (the last one without end); the road is level at height
/// 0 before the first. The height is continuous: eqs. 4.20/4.21 integrated
/// in closed form, z(x) = z_i + sin θ_i·(x − x_i) with z_i the height at
/// x_i. One segment is the ramp of Fig. 4.33 ([`Ramp`]), with the same
/// arithmetic.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// Segment starts, strictly increasing, m.
    start: Vec<f64>,
    angle: Vec<f64>,
    sin: Vec<f64>,
    /// Height at each segment's start, m.
    z0: Vec<f64>,
}

impl Road {
    /// A road from (start m, angle rad) segments with strictly increasing
    /// starts (the scenario loader checks this and names the segment);
    /// `None` for no segment (a level road).
    pub fn new(segments: &[(f64, f64)]) -> Option<Road> {
        if segments.is_empty() {
            return None;
        }
        let start: Vec<f64> = segments.iter().map(|s| s.0).collect();
        let angle: Vec<f64> = segments.iter().map(|s| s.1).collect();
        let sin: Vec<f64> = angle.iter().map(|&a| libm::sin(a)).collect();
        let mut z0 = vec![0.0; start.len()];
        for i in 1..start.len() {
            z0[i] = z0[i - 1] + sin[i - 1] * (start[i] - start[i - 1]);
        }
        Some(Road {
            start,
            angle,
            sin,
            z0,
        })
    }

    /// The road height at track position `x`, m.
    #[inline]
    pub fn height(&self, x: f64) -> f64 {
        // segments whose start lies behind x (x > x_i, as the ramp's test)
        let i = self.start.partition_point(|&s| s < x);
        match i {
            0 => 0.0,
            // the first segment starts at height 0: the ramp's expression
            1 => self.sin[0] * (x - self.start[0]),
            _ => self.z0[i - 1] + self.sin[i - 1] * (x - self.start[i - 1]),
        }
    }

    /// The road angle at track position `x`, rad (0 before the first
    /// segment).
    pub fn angle_at(&self, x: f64) -> f64 {
        match self.start.partition_point(|&s| s < x) {
            0 => 0.0,
            i => self.angle[i - 1],
        }
    }

    /// The (start m, angle rad) segments.
    pub fn segments(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.start.iter().copied().zip(self.angle.iter().copied())
    }
}

impl From<Ramp> for Road {
    fn from(r: Ramp) -> Road {
        Road::new(&[(r.start_m, r.angle_rad)]).expect("one segment")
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
    fn one_segment_road_is_the_ramp_bit_for_bit() {
        let r = Ramp {
            start_m: 10.0,
            angle_rad: 5f64.to_radians(),
        };
        let road = Road::from(r);
        for k in 0..4000 {
            let x = -3.0 + k as f64 * 0.0137;
            assert_eq!(road.height(x).to_bits(), r.road_height(x).to_bits(), "{x}");
        }
    }

    #[test]
    fn segmented_road_is_continuous_up_and_down() {
        let deg = |d: f64| d.to_radians();
        let road = Road::new(&[
            (5.0, deg(5.0)),
            (15.0, 0.0),
            (20.0, deg(-3.0)),
            (40.0, deg(2.0)),
        ])
        .unwrap();
        assert_eq!(road.height(5.0), 0.0);
        let top = 10.0 * deg(5.0).sin();
        assert!((road.height(17.0) - top).abs() < 1e-12);
        assert!((road.height(30.0) - (top - 10.0 * deg(3.0).sin())).abs() < 1e-12);
        assert_eq!(road.angle_at(30.0), deg(-3.0));
        assert_eq!(road.angle_at(1.0), 0.0);
        // continuous at every segment start: no step in the height
        for (x0, _) in road.segments() {
            let (a, b) = (road.height(x0 - 1e-9), road.height(x0 + 1e-9));
            assert!((a - b).abs() < 1e-9, "{x0}: {a} {b}");
        }
        // fully on the downhill stretch the gradient force pushes forward
        let l = 1.65;
        let f = gradient_force(4733.0, road.height(30.0), road.height(30.0 - l), l);
        assert!((f - 4733.0 * deg(3.0).sin()).abs() < 1e-9, "{f}");
        assert!(Road::new(&[]).is_none());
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
        assert!((extra(1000.0) - extra(5000.0)).abs() < 1e-9);
    }
}
