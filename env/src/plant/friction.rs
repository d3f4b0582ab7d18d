//! Friction of the cylinder seals and the guide (DESIGN §2.2): a Stribeck curve while the rod
//! slides and true stiction at rest.
//!
//! While the rod slides with velocity v ≠ 0 in direction σ = sign(v),
//! ```text
//! F_fric(v) = σ·(F_c + (F_s − F_c)·e^(−(v/v_str)²))        (Stribeck curve)
//! ```
//! with the viscous b·v of Eq. 4.1 beside it, and F_s, F_c scaled by `retraction_scale` for
//! σ < 0 (Fig. 7.24). The curve falls from the breakaway force F_s to the Coulomb level F_c over
//! the Stribeck velocity v_str: the negative damping that gives stick-slip at low speed
//! (Armstrong-Hélouvry, Dupont & Canudas de Wit, *A survey of models, analysis tools and
//! compensation methods for the control of machines with friction*, Automatica 30(7), 1994).
//!
//! **Stiction** ([`FrictionModel::Stiction`], the default) is a stick state with a breakaway test
//! (D. Karnopp, *Computer simulation of stick-slip friction in mechanical dynamic systems*, ASME
//! J. Dyn. Syst. Meas. Control 107, 1985), without Karnopp's velocity band: the rod is stuck when
//! its velocity is exactly zero, and
//! - stuck, friction balances the applied force F = A1·p_a − A2·p_b − m·g − F_ext (+ F_stop) as
//!   long as |F| ≤ F_s of the direction F pushes ([`FrictionLaw::holds`]): the rod does not move
//!   at all, however long the force is held;
//! - above it, the rod breaks away in the direction of F and slides on the curve, which starts at
//!   F_s with zero slope;
//! - a sliding velocity that reaches zero within a step stops there, and the test decides
//!   whether it sticks or breaks away the other way. The integrators locate that instant: the
//!   semi-implicit kick stops at zero, the RK4 reference bisects the step for the crossing and
//!   for the breakaway.
//!
//! **Regularized** ([`FrictionModel::Regularized`]) replaces sign(v) by tanh(v/v_eps), a smooth
//! law without a stick state: at rest it yields at once, and a net force F below F_s makes the
//! rod creep at the speed where the law gives F (0.76 mm/s for the empty testbed platform at
//! zero command). It stays for comparison.

use super::circuit::at_least;
use crate::exp::{EXP_INV_STEP, exp_parts};
use crate::params::{FrictionModel, FrictionParams};

/// Friction levels of one direction of motion.
#[derive(Clone, Copy, Debug)]
struct Levels {
    /// Breakaway force F_s [N].
    breakaway: f64,
    /// Coulomb friction F_c [N].
    coulomb: f64,
    /// F_s − F_c [N].
    stribeck_drop: f64,
    /// 2·(F_s − F_c)/v_str [N·s/m], the factor of the Stribeck slope.
    stribeck_slope: f64,
}

/// The friction law with its constants derived once.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FrictionLaw {
    /// The stiction model (else the regularized one).
    pub stiction: bool,
    /// Viscous coefficient b [N·s/m].
    pub viscous: f64,
    /// Levels of the extending (index 0) and the retracting rod (index 1).
    levels: [Levels; 2],
    /// 1/v_str [s/m].
    inv_stribeck_velocity: f64,
    /// −128/(ln2·v_str²): v² times this is the rounding target of e^(−(v/v_str)²) [s²/m²].
    stribeck_exp_target: f64,
    /// 1/v_eps [s/m] (regularized model).
    pub inv_regularization_velocity: f64,
    /// −256/(ln2·v_eps): |v| times this is the rounding target of e^(−2|v|/v_eps) [s/m].
    sign_exp_target: f64,
}

/// The friction law at one velocity.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Friction {
    /// F_fric [N].
    pub force: f64,
    /// ∂F_fric/∂v [N·s/m] (negative on the falling Stribeck branch).
    pub slope: f64,
    /// −kick·(b + ∂F_fric/∂v), the exponent of an exponential-Euler half kick with the factor
    /// kick = (h/2)/m [-].
    pub kick_exponent: f64,
    /// ≈ 128/ln2 times `kick_exponent`, the rounding target of its exponential (see
    /// [`exp_parts`]); unused when `saturated`.
    pub kick_exponent_target: f64,
    /// Sliding fast: ±F_c without slope, so the kick exponent is −kick·b.
    pub saturated: bool,
}

impl FrictionLaw {
    pub fn new(f: &FrictionParams) -> Self {
        let levels = |scale: f64| {
            let (breakaway, coulomb) = (f.static_friction_n * scale, f.coulomb_friction_n * scale);
            Levels {
                breakaway,
                coulomb,
                stribeck_drop: breakaway - coulomb,
                stribeck_slope: (breakaway - coulomb) * 2.0 / f.stribeck_velocity_m_per_s,
            }
        };
        Self {
            stiction: f.model == FrictionModel::Stiction,
            viscous: f.viscous_friction_n_s_per_m,
            levels: [levels(1.0), levels(f.retraction_scale)],
            inv_stribeck_velocity: 1.0 / f.stribeck_velocity_m_per_s,
            stribeck_exp_target: -EXP_INV_STEP / (f.stribeck_velocity_m_per_s * f.stribeck_velocity_m_per_s),
            inv_regularization_velocity: 1.0 / f.regularization_velocity_m_per_s,
            sign_exp_target: -2.0 * EXP_INV_STEP / f.regularization_velocity_m_per_s,
        }
    }

    /// At rest, the rod stays stuck under the net applied force `applied` [N]: |F| ≤ F_s of the
    /// direction F pushes. False for a NaN force.
    #[inline(always)]
    pub fn holds(&self, applied: f64) -> bool {
        applied.abs() <= self.levels[usize::from(applied < 0.0)].breakaway
    }

    /// The breakaway force F_s of direction `sigma` (±1) [N].
    #[inline(always)]
    pub fn breakaway(&self, sigma: f64) -> f64 {
        self.levels[usize::from(sigma < 0.0)].breakaway
    }

    /// The direction σ = ±1 in which the rod moves: the sign of its velocity, or at rest the
    /// sign of the applied force it breaks away under.
    #[inline(always)]
    pub fn direction(v: f64, applied: f64) -> f64 {
        if v != 0.0 {
            1.0f64.copysign(v)
        } else {
            1.0f64.copysign(applied)
        }
    }

    /// The Stribeck curve F_fric = σ·(F_c + (F_s − F_c)·e^(−(v/v_str)²)) of the rod sliding in
    /// direction `sigma` (±1) at velocity v, its slope and the half-kick exponent for the factor
    /// `kick` (0 if unused). As a function of v at fixed σ the curve is smooth through v = 0
    /// (zero slope there), which the RK4 reference uses inside a step that crosses zero.
    ///
    /// The exponential is that of [`exp_parts`] (error bounds there). The kick exponent is summed
    /// so that the last-known factor enters last: it ends the longest dependency chain of the
    /// substep.
    #[inline(always)]
    pub fn sliding(&self, v: f64, sigma: f64, kick: f64) -> Friction {
        let levels = &self.levels[usize::from(sigma < 0.0)];
        let b = self.viscous;
        let ratio = v * self.inv_stribeck_velocity;
        // Past this bound the Stribeck term is below e^(−50) of its scale: skip the exponential
        // while the rod slides fast.
        if ratio * ratio >= 50.0 {
            return Friction {
                force: levels.coulomb * sigma,
                slope: 0.0,
                kick_exponent: -(kick * b),
                kick_exponent_target: 0.0,
                saturated: true,
            };
        }
        // e^(−(v/v_str)²) = S·(1 + m); products with it are distributed over the two parts, so
        // that only one multiply-add follows m (the rounding target is formed from v² directly).
        let (scale, m) = exp_parts(-ratio * ratio, (v * v) * self.stribeck_exp_target);
        let drop = levels.stribeck_drop * scale;
        let level = (levels.coulomb + drop) + drop * m;
        let slope_part = levels.stribeck_slope * ratio * scale;
        let kick_part = kick * levels.stribeck_slope * ratio * sigma * scale;
        let kick_exponent = (-(kick * b) + kick_part) + kick_part * m;
        Friction {
            force: level * sigma,
            slope: -((slope_part + slope_part * m) * sigma),
            kick_exponent,
            kick_exponent_target: kick_exponent * EXP_INV_STEP,
            saturated: false,
        }
    }

    /// The regularized law F_fric = (F_c + (F_s − F_c)·e^(−(v/v_str)²))·tanh(v/v_eps), its slope
    /// and the half-kick exponent for the factor `kick` (0 if unused).
    ///
    /// tanh is within 5 ulp, and 1 − tanh² is evaluated as 4E/(1 + E)² with E = e^(−2|v|/v_eps),
    /// within 6 ulp (bounds of [`exp_parts`]).
    #[inline(always)]
    pub fn regularized(&self, v: f64, kick: f64) -> Friction {
        let u = v * self.inv_regularization_velocity;
        let sign_regularized = u.abs() < 20.0;
        // Past 20 regularization velocities 1 − tanh rounds to 0: the sliding curve itself.
        if !sign_regularized {
            return self.sliding(v, 1.0f64.copysign(u), kick);
        }
        let levels = &self.levels[usize::from(v < 0.0)];
        let b = self.viscous;
        let ratio = v * self.inv_stribeck_velocity;
        let (scale, m) = exp_parts(-ratio * ratio, (v * v) * self.stribeck_exp_target);
        let drop = levels.stribeck_drop * scale;
        let level = (levels.coulomb + drop) + drop * m;
        let slope_part = levels.stribeck_slope * ratio * scale;
        let stribeck_slope = slope_part + slope_part * m;
        // With E = e^(−2|u|) and R = 1/(1 + E), tanh(u) = ±(1 − E)·R and 1 − tanh² = 4E·R², the
        // latter free of the cancellation of 1 − tanh² near |u| = 20.
        let (scale, m) = exp_parts(-2.0 * u.abs(), v.abs() * self.sign_exp_target);
        let rest = scale * m;
        let e = scale + rest;
        let one_minus_e = (1.0 - scale) - rest;
        let reciprocal = 1.0 / ((scale + 1.0) + rest);
        let sign = (one_minus_e * reciprocal).copysign(u);
        let e4 = 4.0 * e;
        let level_slope = level * self.inv_regularization_velocity;
        let reciprocal2 = reciprocal * reciprocal;
        // −kick·(b + level_slope·4E·R² − stribeck_slope·sign), grouped by powers of R.
        let linear = kick * stribeck_slope * one_minus_e.copysign(u);
        let quadratic = kick * level_slope * e4;
        let kick_exponent = (-(kick * b) + linear * reciprocal) - quadratic * reciprocal2;
        let kick_exponent_target = (-(kick * b) * EXP_INV_STEP + (linear * EXP_INV_STEP) * reciprocal)
            - (quadratic * EXP_INV_STEP) * reciprocal2;
        Friction {
            force: level * sign,
            slope: level_slope * (e4 * reciprocal2) - stribeck_slope * sign,
            kick_exponent,
            kick_exponent_target,
            saturated: false,
        }
    }

    /// The friction force on a rod moving at `v` [N] (stiction: the sliding curve for v ≠ 0 and
    /// 0 at rest, where friction does no work), for the energy account.
    #[inline(always)]
    pub fn sliding_force(&self, v: f64) -> f64 {
        if !self.stiction {
            self.regularized(v, 0.0).force
        } else if v == 0.0 {
            0.0
        } else {
            self.sliding(v, 1.0f64.copysign(v), 0.0).force
        }
    }

    /// The part of ∂F_fric/∂v that an implicit step may treat implicitly (≥ 0) [N·s/m].
    #[inline(always)]
    pub fn implicit_slope(slope: f64) -> f64 {
        at_least(slope, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law(model: FrictionModel) -> (FrictionLaw, FrictionParams) {
        let mut f = crate::config::preset("testbed").unwrap().friction;
        f.model = model;
        f.retraction_scale = 0.8;
        (FrictionLaw::new(&f), f)
    }

    /// Textbook Stribeck level (F_c + (F_s − F_c)·e^(−(v/v_str)²)) of the direction of `v`.
    fn level(f: &FrictionParams, v: f64) -> f64 {
        let scale = if v < 0.0 { f.retraction_scale } else { 1.0 };
        let ratio = v / f.stribeck_velocity_m_per_s;
        scale * (f.coulomb_friction_n + (f.static_friction_n - f.coulomb_friction_n) * (-ratio * ratio).exp())
    }

    /// `fr` against the textbook force and slope at `v`, each against the scale of its terms:
    /// the slope against `slope_scale`, the kick exponent against kick·(b + slope_scale) (sums
    /// of terms of both signs).
    fn assert_law(fr: &Friction, force: f64, slope: f64, slope_scale: f64, kick: f64, f: &FrictionParams, v: f64) {
        assert!((fr.force - force).abs() <= 1e-14 * force.abs(), "force at v = {v}");
        assert!((fr.slope - slope).abs() <= 1e-13 * slope_scale, "slope at v = {v}");
        let exponent = -kick * (f.viscous_friction_n_s_per_m + slope);
        let exponent_scale = kick * (f.viscous_friction_n_s_per_m + slope_scale);
        assert!(
            (fr.kick_exponent - exponent).abs() <= 1e-13 * exponent_scale,
            "exponent at v = {v}"
        );
    }

    #[test]
    fn sliding_curve_matches_its_textbook_form() {
        let (law, f) = law(FrictionModel::Stiction);
        let kick = 1e-5;
        let mut v: f64 = 1e-9;
        while v < 2.0 {
            for v in [v, -v] {
                let sigma = v.signum();
                let fr = law.sliding(v, sigma, kick);
                let force = sigma * level(&f, v);
                let scale = if v < 0.0 { f.retraction_scale } else { 1.0 };
                let ratio = v / f.stribeck_velocity_m_per_s;
                let slope = -scale * (f.static_friction_n - f.coulomb_friction_n) * 2.0 * ratio.abs()
                    / f.stribeck_velocity_m_per_s
                    * (-ratio * ratio).exp();
                assert_law(
                    &fr,
                    force,
                    slope,
                    f.static_friction_n / f.stribeck_velocity_m_per_s,
                    kick,
                    &f,
                    v,
                );
            }
            v *= 1.003;
        }
        // The curve starts at the breakaway force with zero slope.
        let start = law.sliding(0.0, -1.0, 0.0);
        assert_eq!(start.force, -f.static_friction_n * f.retraction_scale);
        assert_eq!(start.slope, 0.0);
    }

    #[test]
    fn regularized_law_matches_its_textbook_form() {
        let (law, f) = law(FrictionModel::Regularized);
        let kick = 1e-5;
        let mut v: f64 = 1e-9;
        while v < 2.0 {
            for v in [v, -v] {
                let fr = law.regularized(v, kick);
                let scale = if v < 0.0 { f.retraction_scale } else { 1.0 };
                let ratio = v / f.stribeck_velocity_m_per_s;
                let stribeck = (-ratio * ratio).exp();
                let u = v / f.regularization_velocity_m_per_s;
                let sech2 = 1.0 / u.cosh().powi(2);
                let force = level(&f, v) * u.tanh();
                let slope = level(&f, v) * sech2 / f.regularization_velocity_m_per_s
                    - scale * (f.static_friction_n - f.coulomb_friction_n) * stribeck * 2.0 * ratio
                        / f.stribeck_velocity_m_per_s
                        * u.tanh();
                let slope_scale = f.static_friction_n / f.regularization_velocity_m_per_s;
                assert_law(&fr, force, slope, slope_scale, kick, &f, v);
            }
            v *= 1.003;
        }
    }

    #[test]
    fn stuck_rod_holds_up_to_the_breakaway_force_of_the_pushed_direction() {
        let (law, f) = law(FrictionModel::Stiction);
        let (up, down) = (f.static_friction_n, f.static_friction_n * f.retraction_scale);
        assert!(law.holds(0.0) && law.holds(up) && law.holds(-down));
        assert!(!law.holds(up * (1.0 + 1e-12)) && !law.holds(-down * (1.0 + 1e-12)));
        // Retracting, the rod breaks away below the extending breakaway force (scale 0.8).
        assert!(!law.holds(-0.81 * up));
        assert!(!law.holds(f64::NAN));
        assert_eq!(FrictionLaw::direction(0.0, -3.0), -1.0);
        assert_eq!(FrictionLaw::direction(2e-9, -3.0), 1.0);
    }
}
