//! Motor inertia, viscous friction and stiction (thesis §4.2.3, eqs. 4.5,
//! 4.6) and the peak-torque envelope (Table 5.1, Fig. 5.9).

/// The three-stage stiction torque of eq. 4.6 for a body that is *moving*
/// (stage 3): `T_stiction · sgn(ω)`. Stages 1 and 2 (ω = 0) are handled by
/// [`StickState`], which holds a stationary body until the applied torque
/// exceeds the stiction level.
#[inline]
pub fn moving_stiction(t_stiction: f64, omega: f64) -> f64 {
    if omega > 0.0 {
        t_stiction
    } else if omega < 0.0 {
        -t_stiction
    } else {
        0.0
    }
}

/// Eq. 4.6 in full: the stiction torque for applied torque `t_in` at speed
/// `omega`. Stage 1: stationary and |T_in| ≤ T_stiction → T_in (the body
/// stays put); stage 2: stationary and |T_in| > T_stiction →
/// T_stiction·sgn(T_in); stage 3: moving → T_stiction·sgn(ω).
pub fn stiction_torque(t_in: f64, omega: f64, t_stiction: f64) -> (f64, StictionStage) {
    if omega == 0.0 {
        if t_in.abs() <= t_stiction {
            (t_in, StictionStage::Held)
        } else {
            (t_stiction * t_in.signum(), StictionStage::Breakaway)
        }
    } else {
        (moving_stiction(t_stiction, omega), StictionStage::Moving)
    }
}

/// Which part of eq. 4.6 applies (Fig. 4.14's stages 1–3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StictionStage {
    /// Stage 1: stationary, applied torque below stiction.
    Held,
    /// Stage 2: stationary, applied torque above stiction: starts moving.
    Breakaway,
    /// Stage 3: moving.
    Moving,
}

/// Hybrid state for eq. 4.6 under a fixed-step integrator: "ω = 0" is a
/// state (stuck), not a floating-point coincidence. A stuck body has zero
/// acceleration; it breaks free when |T_in| exceeds the stiction level
/// (stage 2), and sticks again when its speed crosses zero while |T_in| is
/// below it (back to stage 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StickState {
    pub stuck: bool,
}

impl StickState {
    /// Updates the stuck flag after a step from `omega_before` to
    /// `omega_after` with applied (non-friction) torque `t_in`. Returns the
    /// speed to continue with (0 when the body has just stuck).
    pub fn update(&mut self, omega_before: f64, omega_after: f64, t_in: f64, t_static: f64) -> f64 {
        if self.stuck {
            if t_in.abs() > t_static {
                self.stuck = false;
            }
            0.0
        } else if omega_after == 0.0 || omega_before * omega_after < 0.0 {
            // crossed zero: stage 1 if the torque cannot hold it moving
            if t_in.abs() <= t_static {
                self.stuck = true;
                0.0
            } else {
                omega_after
            }
        } else {
            omega_after
        }
    }
}

/// Peak motor torque at speed `omega` (rad/s): `T_pk` up to base speed,
/// then constant power `P_pk/|ω|` (the battery-voltage limited fall-off of
/// Fig. 5.9; ≈8 kW, base speed 8000/50 = 160 rad/s ≈ 1528 rpm).
#[inline]
pub fn peak_torque(omega: f64, t_peak: f64, p_peak: f64) -> f64 {
    let w = omega.abs();
    if w * t_peak <= p_peak {
        t_peak
    } else {
        p_peak / w
    }
}

/// Clamps a torque demand to the envelope of [`peak_torque`].
#[inline]
pub fn limit_torque(demand: f64, omega: f64, t_peak: f64, p_peak: f64) -> f64 {
    let lim = peak_torque(omega, t_peak, p_peak);
    demand.clamp(-lim, lim)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stiction_three_stages() {
        // stage 1: stationary, below stiction → equals the applied torque
        assert_eq!(stiction_torque(0.2, 0.0, 0.35), (0.2, StictionStage::Held));
        assert_eq!(stiction_torque(-0.2, 0.0, 0.35).0, -0.2);
        // stage 2: stationary, above → signed by the applied torque
        assert_eq!(
            stiction_torque(-1.0, 0.0, 0.35),
            (-0.35, StictionStage::Breakaway)
        );
        // stage 3: moving → signed by the speed, whatever the torque
        assert_eq!(
            stiction_torque(5.0, -0.1, 0.35),
            (-0.35, StictionStage::Moving)
        );
    }

    #[test]
    fn stick_state_holds_and_breaks_free() {
        let mut s = StickState { stuck: true };
        assert_eq!(s.update(0.0, 0.0, 0.3, 0.35), 0.0);
        assert!(s.stuck);
        s.update(0.0, 0.0, 0.4, 0.35);
        assert!(!s.stuck);
        // crossing zero with small torque sticks again
        assert_eq!(s.update(0.01, -0.01, 0.1, 0.35), 0.0);
        assert!(s.stuck);
        // crossing zero with large torque keeps moving
        let mut m = StickState { stuck: false };
        assert_eq!(m.update(0.01, -0.01, 2.0, 0.35), -0.01);
        assert!(!m.stuck);
    }

    #[test]
    fn torque_envelope_is_8kw_above_base_speed() {
        assert_eq!(peak_torque(100.0, 50.0, 8000.0), 50.0);
        let w = 5000.0 * std::f64::consts::PI / 30.0;
        let t = peak_torque(w, 50.0, 8000.0);
        assert!((t * w - 8000.0).abs() < 1e-9);
        assert!(t < 15.5 && t > 15.0, "{t}");
        assert_eq!(limit_torque(-60.0, -w, 50.0, 8000.0), -t);
    }
}
