//! Nonregular feedback linearizing controllers.
//!
//! - [`chained`]: the second-order chained system (16), seed 001 section 3, (17)-(25);
//! - [`high_order`]: high-order chained systems (14), seed 001 section 4, (28)-(29),
//!   with the coordinates computed by the Lie-derivative engine;
//! - [`cascade`]: seed 000 Theorem 1 / Remark 1 for any cascade (4) in the class;
//! - [`flexjoint`]: the n-link flexible-joint robot, seed 000 section 3, (20)-(27).

pub mod cascade;
pub mod chained;
pub mod flexjoint;
pub mod high_order;

use nrfl_core::hurwitz::{gains_all_at, gains_from_poles};
use nrfl_core::jet::factorial;
use nrfl_core::lie::{flow_jets, MAX_ORDER};
use nrfl_core::{Error, Jet};

/// The scenario default `lambda = 1` (all poles at -1) of the linearizing specs.
pub(crate) fn default_lambda() -> f64 {
    1.0
}

/// The gains of $v = -Lz$ for relative degree `r` from a spec's `poles`
/// (`[re, im]` pairs, exactly `r` of them) or else all poles at $-$`lambda`.
pub(crate) fn spec_gains(lambda: f64, poles: Option<&[[f64; 2]]>, r: usize) -> Result<Vec<f64>, Error> {
    match poles {
        Some(p) => {
            if p.len() != r {
                return Err(Error::Dimension { key: "controller.poles".into(), expected: r, got: p.len() });
            }
            gains_from_poles(&p.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>())
                .map_err(|e| Error::invalid("controller.poles", format!("{p:?}"), e.to_string()))
        }
        None => gains_all_at(lambda, r).map_err(|e| Error::invalid("controller.lambda", lambda, e.to_string())),
    }
}

/// Checks that relative degree `r` fits the Lie engine and that `gains` are `r` finite numbers.
pub(crate) fn check_gains(gains: &[f64], r: usize) -> Result<(), Error> {
    if r > MAX_ORDER {
        return Err(Error::NotApplicable(format!(
            "relative degree {r} exceeds the Lie-derivative engine's maximum order {MAX_ORDER} (n <= 4 links)"
        )));
    }
    if gains.len() != r {
        return Err(Error::Dimension { key: "controller.poles".into(), expected: r, got: gains.len() });
    }
    match gains.iter().enumerate().find(|(_, g)| !g.is_finite()) {
        Some((i, g)) => Err(Error::invalid(format!("controller.gains[{i}]"), g, "must be finite")),
        None => Ok(()),
    }
}

/// The output derivatives and the decoupling coefficient at one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization {
    /// $z = [h, L_X h, \dots, L_X^{r-1} h]$ (seed 000 (11), (22)).
    pub z: Vec<f64>,
    /// $L_X^{r} h$.
    pub lf_r: f64,
    /// $\gamma_1 = L_{g_1} L_X^{r-1} h$: how $u_1$ enters $h^{(r)}$.
    pub gamma1: f64,
}

/// $z$, $L_X^r h$ and $\gamma_1$ for $h$ = the first state, relative degree `r`,
/// by the Taylor-mode engine: the flow of `field(w, u1)` from `w` expanded to
/// order `r` twice, with $u_1 = 0$ and $u_1 = 1$ (the $r$-th coefficient is affine
/// in $u_1$, the others do not see it). NaN everywhere if the flow fails.
pub(crate) fn linearization_of(field: impl Fn(&[Jet], Jet, &mut [Jet]), w: &[f64], r: usize) -> Linearization {
    let run = |u1: f64| -> Option<Jet> {
        let f = |wj: &[Jet], out: &mut [Jet]| field(wj, Jet::constant(u1), out);
        flow_jets(&f, w, r).ok().map(|ws| ws[0])
    };
    match (run(0.0), run(1.0)) {
        (Some(h0), Some(h1)) => Linearization {
            z: (0..r).map(|k| h0.coeff(k) * factorial(k)).collect(),
            lf_r: h0.coeff(r) * factorial(r),
            gamma1: (h1.coeff(r) - h0.coeff(r)) * factorial(r),
        },
        _ => Linearization { z: vec![f64::NAN; r], lf_r: f64::NAN, gamma1: f64::NAN },
    }
}
