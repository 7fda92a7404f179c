//! Hertz–Mindlin: the elastic normal force of two spheres of effective radius
//! R* (here the paper's virtual spheres S_P, S_Q), f_n = (4/3) E* √(R*) ξ^{3/2},
//! with the no-slip Mindlin tangential stiffness k_t = 8 G* √(R* ξ) and the
//! viscous damping that gives a restitution e independent of the impact speed
//! (Tsuji et al. 1992, in the form used by LIGGGHTS and EDEM):
//! c = −2 √(5/6) β √(S m*), β = ln e / √(ln² e + π²), S_n = 2 E* √(R* ξ),
//! S_t = 8 G* √(R* ξ). Coulomb caps the tangential force at μ max(f_n, 0).
//!
//! Time steps, none of which depends on the scene's ξ_m:
//! - the contact's: the stiffness grows with ξ; at the peak overlap of an
//!   elastic impact at the scene's impact speed v,
//!   δ = (15 m* v² / (16 E* √R*))^(2/5) (Hertz), it is S_n (the tangent of
//!   f_n) or S_t, whichever is larger, and the step limit is that of a
//!   damped linear oscillator with that stiffness and the pair's rotating
//!   effective mass;
//! - Rayleigh's, a body's: the time a Rayleigh wave takes to cross it,
//!   T_R = π r √(ρ/G) / (0.1631 ν + 0.8766), G = E / (2(1 + ν)) (Li, Xu &
//!   Thornton 2005; the step EDEM and LIGGGHTS users take 10–40 % of). It
//!   holds at any speed well below the speed of sound, where the contact's
//!   rests on the estimated v.
//!
//! The critical step is the smaller of the two.
//!
//! Mixing: 1/E* = (1 − ν_P²)/E_P + (1 − ν_Q²)/E_Q,
//! 1/G* = 2(2 − ν_P)(1 + ν_P)/E_P + 2(2 − ν_Q)(1 + ν_Q)/E_Q; μ and e the
//! smaller of the two.

use glam::DVec3;
use serde::Deserialize;

use super::{
    BodyContext, ContactContext, ForceLaw, Interaction, PairContext, RollingResistance,
    capped_tangential, damped_critical_step,
};

/// Material parameters of Hertz–Mindlin.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HertzMaterial {
    /// Young's modulus E, Pa.
    pub young: f64,
    /// Poisson's ratio ν in (−1, 0.5).
    pub poisson: f64,
    /// Restitution coefficient e in (0, 1].
    pub restitution: f64,
    /// Coulomb friction μ (default 0).
    #[serde(default)]
    pub friction: f64,
}

/// Hertz–Mindlin, registered as `"hertz_mindlin"`.
pub struct HertzMindlin;

/// Precomputed coefficients of a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HertzPair {
    /// E*, Pa.
    pub e_star: f64,
    /// G*, Pa.
    pub g_star: f64,
    /// R*, m.
    pub r_star: f64,
    /// m*, kg.
    pub m_star: f64,
    /// β (≤ 0).
    pub beta: f64,
    /// μ.
    pub friction: f64,
    /// Rolling and twisting resistance.
    pub rolling: RollingResistance,
}

impl ForceLaw for HertzMindlin {
    const NAME: &'static str = "hertz_mindlin";
    type Material = HertzMaterial;
    type Pair = HertzPair;
    /// The tangential overlap ξ_⊥.
    type State = DVec3;

    fn validate(m: &HertzMaterial) -> Result<(), String> {
        if !(m.young.is_finite() && m.young > 0.0) {
            return Err(format!("young must be finite and > 0, got {}", m.young));
        }
        if !(m.poisson > -1.0 && m.poisson < 0.5) {
            return Err(format!("poisson must be in (-1, 0.5), got {}", m.poisson));
        }
        if !(m.restitution > 0.0 && m.restitution <= 1.0) {
            return Err(format!(
                "restitution must be in (0, 1], got {}",
                m.restitution
            ));
        }
        if !(m.friction.is_finite() && m.friction >= 0.0) {
            return Err(format!(
                "friction must be finite and >= 0, got {}",
                m.friction
            ));
        }
        Ok(())
    }

    fn pair(a: &HertzMaterial, b: &HertzMaterial, c: &PairContext) -> HertzPair {
        let e_star = 1.0
            / ((1.0 - a.poisson * a.poisson) / a.young + (1.0 - b.poisson * b.poisson) / b.young);
        let g = |m: &HertzMaterial| 2.0 * (2.0 - m.poisson) * (1.0 + m.poisson) / m.young;
        let e = a.restitution.min(b.restitution);
        let l = e.ln();
        HertzPair {
            e_star,
            g_star: 1.0 / (g(a) + g(b)),
            r_star: c.effective_radius,
            m_star: c.effective_mass,
            beta: l / (l * l + std::f64::consts::PI.powi(2)).sqrt(),
            friction: a.friction.min(b.friction),
            rolling: RollingResistance::of(c),
        }
    }

    /// Against a rigid wall only the grain deforms: E* = E/(1 − ν²) and
    /// G* = E / (2 (2 − ν)(1 + ν)).
    fn rigid_wall(
        a: &HertzMaterial,
        wall: &crate::scene::RigidWalls,
        c: &PairContext,
    ) -> Option<HertzPair> {
        let l = wall.restitution.ln();
        Some(HertzPair {
            e_star: a.young / (1.0 - a.poisson * a.poisson),
            g_star: a.young / (2.0 * (2.0 - a.poisson) * (1.0 + a.poisson)),
            r_star: c.effective_radius,
            m_star: c.effective_mass,
            beta: l / (l * l + std::f64::consts::PI.powi(2)).sqrt(),
            friction: wall.friction,
            rolling: RollingResistance::of(c),
        })
    }

    fn critical_time_step(p: &HertzPair, c: &PairContext) -> f64 {
        let v = c.impact_speed;
        let peak = (15.0 * p.m_star * v * v / (16.0 * p.e_star * p.r_star.sqrt())).powf(0.4);
        let root = (p.r_star * peak).sqrt();
        let k = (2.0 * p.e_star * root).max(8.0 * p.g_star * root);
        if k == 0.0 {
            return f64::INFINITY;
        }
        let m = c.effective_mass_rotating;
        damped_critical_step(k, m, -2.0 * (5.0f64 / 6.0).sqrt() * p.beta * (k * m).sqrt())
    }

    fn body_time_step(m: &HertzMaterial, body: &BodyContext) -> Option<(&'static str, f64)> {
        let shear = m.young / (2.0 * (1.0 + m.poisson));
        let t = std::f64::consts::PI * body.radius * (body.density / shear).sqrt()
            / (0.1631 * m.poisson + 0.8766);
        Some(("Rayleigh", t))
    }

    fn keeps_state(p: &HertzPair) -> bool {
        p.friction > 0.0
    }

    fn exerts_torques(p: &HertzPair) -> bool {
        p.rolling.friction > 0.0
    }

    #[inline(always)]
    fn force(p: &HertzPair, c: &ContactContext, history: &mut DVec3) -> Interaction {
        let root = (p.r_star * c.overlap).sqrt();
        let s_n = 2.0 * p.e_star * root;
        let damp = -2.0 * (5.0f64 / 6.0).sqrt() * p.beta;
        let fn_ = (2.0 / 3.0) * s_n * c.overlap + damp * (s_n * p.m_star).sqrt() * c.overlap_rate;
        let mut f = c.normal * fn_;
        if p.friction > 0.0 {
            let s_t = 8.0 * p.g_star * root;
            let c_t = damp * (s_t * p.m_star).sqrt();
            f += capped_tangential(
                history,
                c.tangential_velocity,
                c.dt,
                s_t,
                c_t,
                p.friction * fn_.max(0.0),
            );
        }
        p.rolling.with(f, fn_, c)
    }
}
