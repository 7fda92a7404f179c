//! The linear spring-dashpot law of Cundall & Strack (1979), Eq. 2 of the
//! paper: f_n = k_n ξ_n + c_n dξ_n/dt, and a tangential spring k_t on the
//! tangential overlap ξ_⊥ with a dashpot c_t, capped by Coulomb μ f_n.
//!
//! Damping is given either as a restitution coefficient e, turned into c_n in
//! closed form (c_n = 2ζ√(m* k_n), ζ = −ln e / √(π² + ln² e), exact for the
//! model, whose contact ends when ξ_n returns to 0), or as LAMMPS's γ_n and
//! γ_t per effective mass (c = m* γ), so that a LAMMPS gran/hooke/history
//! input maps one to one. The normal force is not clamped at zero (as in
//! LAMMPS): the closed-form restitution holds exactly, and the Coulomb cap uses
//! max(f_n, 0).
//!
//! Stability: for symplectic Euler on a damped oscillator of natural frequency
//! ω = √(k/m*) and damping ratio ζ, dt < 2(√(1 + ζ²) − ζ)/ω, with k the
//! stiffer of k_n and k_t and m* including rotation at the bodies' rims.
//!
//! Mixing of two materials: k_n and k_t harmonic means (equal materials keep
//! their values), μ and e the smaller of the two.

use glam::DVec3;
use serde::Deserialize;

use super::{
    ContactContext, ForceLaw, Interaction, PairContext, RollingResistance, capped_tangential,
    damped_critical_step, damping_ratio, harmonic,
};

/// Material parameters of the linear law.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinearMaterial {
    /// Normal stiffness k_n, N/m.
    pub kn: f64,
    /// Tangential stiffness k_t, N/m (default 2/7 k_n).
    #[serde(default)]
    pub kt: Option<f64>,
    /// Normal restitution coefficient e in (0, 1]; exclusive with `gamma_n`.
    #[serde(default)]
    pub restitution: Option<f64>,
    /// Normal damping per effective mass γ_n, 1/s (LAMMPS); exclusive with
    /// `restitution`.
    #[serde(default)]
    pub gamma_n: Option<f64>,
    /// Tangential damping per effective mass γ_t, 1/s (default 0).
    #[serde(default)]
    pub gamma_t: f64,
    /// Coulomb friction coefficient μ (default 0: frictionless).
    #[serde(default)]
    pub friction: f64,
}

/// The linear law, registered as `"linear"`.
pub struct Linear;

/// Precomputed coefficients of a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearPair {
    /// k_n, N/m.
    pub kn: f64,
    /// k_t, N/m.
    pub kt: f64,
    /// c_n, N s/m.
    pub cn: f64,
    /// c_t, N s/m.
    pub ct: f64,
    /// μ.
    pub friction: f64,
    /// Rolling and twisting resistance.
    pub rolling: RollingResistance,
}

impl ForceLaw for Linear {
    const NAME: &'static str = "linear";
    type Material = LinearMaterial;
    type Pair = LinearPair;
    /// The tangential overlap ξ_⊥.
    type State = DVec3;

    fn validate(m: &LinearMaterial) -> Result<(), String> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be finite and > 0, got {v}"))
            }
        };
        positive("kn", m.kn)?;
        if let Some(kt) = m.kt
            && !(kt.is_finite() && kt >= 0.0)
        {
            return Err(format!("kt must be finite and >= 0, got {kt}"));
        }
        match (m.restitution, m.gamma_n) {
            (Some(_), Some(_)) => return Err("give restitution or gamma_n, not both".into()),
            (None, None) => return Err("missing restitution (or gamma_n)".into()),
            (Some(e), None) if !(e > 0.0 && e <= 1.0) => {
                return Err(format!("restitution must be in (0, 1], got {e}"));
            }
            (None, Some(g)) if !(g.is_finite() && g >= 0.0) => {
                return Err(format!("gamma_n must be finite and >= 0, got {g}"));
            }
            _ => {}
        }
        if !(m.gamma_t.is_finite() && m.gamma_t >= 0.0) {
            return Err(format!(
                "gamma_t must be finite and >= 0, got {}",
                m.gamma_t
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

    fn pair(a: &LinearMaterial, b: &LinearMaterial, c: &PairContext) -> LinearPair {
        let kn = harmonic(a.kn, b.kn);
        let kt = harmonic(
            a.kt.unwrap_or(a.kn * 2.0 / 7.0),
            b.kt.unwrap_or(b.kn * 2.0 / 7.0),
        );
        let m = c.effective_mass;
        let cn = match (a.restitution, b.restitution) {
            (Some(ea), Some(eb)) => 2.0 * damping_ratio(ea.min(eb)) * (m * kn).sqrt(),
            _ => m * a.gamma_n.unwrap_or(0.0).max(b.gamma_n.unwrap_or(0.0)),
        };
        LinearPair {
            kn,
            kt,
            cn,
            ct: m * a.gamma_t.max(b.gamma_t),
            friction: a.friction.min(b.friction),
            rolling: RollingResistance::of(c),
        }
    }

    /// A grain's spring against a rigid wall is its own half of a contact
    /// between two grains of its material, in series with nothing: twice
    /// that contact's stiffness, the limit of [`harmonic`] as the wall's
    /// stiffness grows.
    fn rigid_wall(
        a: &LinearMaterial,
        wall: &crate::scene::RigidWalls,
        c: &PairContext,
    ) -> Option<LinearPair> {
        let kn = 2.0 * a.kn;
        let m = c.effective_mass;
        Some(LinearPair {
            kn,
            kt: 2.0 * a.kt.unwrap_or(a.kn * 2.0 / 7.0),
            cn: 2.0 * damping_ratio(wall.restitution) * (m * kn).sqrt(),
            ct: m * a.gamma_t,
            friction: wall.friction,
            rolling: RollingResistance::of(c),
        })
    }

    fn critical_time_step(p: &LinearPair, c: &PairContext) -> f64 {
        damped_critical_step(p.kn.max(p.kt), c.effective_mass_rotating, p.cn.max(p.ct))
    }

    fn keeps_state(p: &LinearPair) -> bool {
        p.friction > 0.0 && p.kt > 0.0
    }

    fn exerts_torques(p: &LinearPair) -> bool {
        p.rolling.friction > 0.0
    }

    #[inline(always)]
    fn force(p: &LinearPair, c: &ContactContext, history: &mut DVec3) -> Interaction {
        let fn_ = p.kn * c.overlap + p.cn * c.overlap_rate;
        let mut f = c.normal * fn_;
        if p.friction > 0.0 {
            f += capped_tangential(
                history,
                c.tangential_velocity,
                c.dt,
                p.kt,
                p.ct,
                p.friction * fn_.max(0.0),
            );
        }
        p.rolling.with(f, fn_, c)
    }
}
