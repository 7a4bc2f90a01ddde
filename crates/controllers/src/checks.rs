//! The structural checks of the cascade controllers, for `nrfl check`: any
//! plant that offers [`nrfl_core::Plant::cascade_form`] gets them.
//!
//! - the linearization paper's Assumptions 1-3 (the class of Theorem 1 / Remark 1: $m = n$,
//!   $Mp$ upper triangular with nonzero diagonal, $Mg$ strictly upper
//!   triangular with $(Mg)_{i,i+1} \ne 0$);
//! - the linearization paper's Assumption 4 (flexible joints: $Mg = -M_2$ constant);
//! - the relative degree $4n$ of $h = x_1$ (the linearization paper's Theorem 1, (10)-(12));
//! - the backstepping paper's Assumption 1 ($P > 0$, $H_0$ upper, $G_0$ strictly upper
//!   triangular with nonzero (super)diagonals, $m \ge n$).

use nrfl_core::{Assumption1Of, Plant};
use nrfl_models::checks::Check;

use crate::backstepping::triangular::{PlantCascade, Seed002Plant, check_assumption_1};
use crate::linearizing::cascade::CascadeLinearizing;

fn check(assumption: &str, source: &str, result: Result<String, String>) -> Check {
    let (holds, detail) = match result {
        Ok(d) => (true, d),
        Err(d) => (false, d),
    };
    Check { assumption: assumption.into(), source: source.into(), holds, detail }
}

/// Relative change of $G_0$ above which it counts as state dependent: 1e-12
/// of its largest entry, the rounding of a constant written through $M_1$.
const CONSTANT_TOL: f64 = 1e-12;

/// The cascade lines for `plant` (none if it offers no cascade form).
pub fn cascade_checks(plant: &dyn Plant) -> Vec<Check> {
    let Ok(p) = PlantCascade::new(plant, "check") else {
        return Vec::new();
    };
    let form = p.form();
    let (n, m) = (form.n_x(), form.n_y());
    let mut out = Vec::new();
    // the linearization paper: structure and relative degree, by building the controller with all poles at -1
    let built = CascadeLinearizing::all_poles_at(p.clone(), 1.0);
    let (structure, degree) = match &built {
        Ok(_) => (
            Ok(format!("n = m = {n}, at the origin and 3 sampled states")),
            Ok(format!("decoupling coefficient nonzero at a probe state (4n = {})", 4 * n)),
        ),
        Err(e) if e.to_string().contains("relative degree") => {
            (Ok(format!("n = m = {n}, at the origin and 3 sampled states")), Err(e.to_string()))
        }
        Err(e) => (Err(e.to_string()), Err("not checked: the structure fails".into())),
    };
    out.push(check(
        "cascade (4) in the class of Theorem 1: Mp upper, Mg strictly upper triangular, (Mg)_{i,i+1} != 0",
        "the linearization paper's Assumptions 1-3",
        structure,
    ));
    // Assumption 4: G0 = Mg constant over sampled states
    let states: Vec<Vec<f64>> = (0..8).map(|k| (0..2 * n).map(|i| 0.7 * (((i * 5 + k * 3) % 7) as f64 / 3.0 - 1.0)).collect()).collect();
    let g0_at = |w: &[f64]| {
        let (mut pi, mut h0, mut g0) = (vec![0.0; n * n], vec![0.0; n * m], vec![0.0; n * m]);
        Assumption1Of::<f64>::factor(form, &w[..n], &w[n..], &mut pi, &mut h0, &mut g0);
        g0
    };
    let g_origin = g0_at(&vec![0.0; 2 * n]);
    let scale = g_origin.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    let constant = states.iter().try_for_each(|w| {
        let g = g0_at(w);
        match g.iter().zip(&g_origin).position(|(a, b)| (a - b).abs() > CONSTANT_TOL * scale) {
            Some(k) => Err(format!("(Mg)[{}][{}] changes from {:e} to {:e} at x, xdot = {w:?}", k / m + 1, k % m + 1, g_origin[k], g[k])),
            None => Ok(()),
        }
    });
    out.push(check(
        "Mg = -M2 constant (flexible joints)",
        "the linearization paper's Assumption 4",
        constant.map(|_| "at 8 sampled states".into()),
    ));
    out.push(check(
        &format!("output x1 has relative degree {} under the backward solution (9)", 4 * n),
        "the linearization paper's Theorem 1",
        degree,
    ));
    out.push(check(
        "P > 0, H0 upper triangular, G0 strictly upper triangular, g_{i,i+1} != 0, m >= n",
        "the backstepping paper's Assumption 1",
        check_assumption_1(form).map(|_| format!("n = {n}, m = {m}, at sampled states")).map_err(|e| e.to_string()),
    ));
    out
}
