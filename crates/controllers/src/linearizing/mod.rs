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

use nrfl_core::jet::factorial;
use nrfl_core::lie::flow_jets;
use nrfl_core::Jet;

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
