//! Structure checks: the papers' assumptions evaluated for a plant, at the
//! origin and over a sampled region, with the failing entry and state named.
//!
//! - every plant: its parameters (`validate`);
//! - Lagrangian plants: $M(q)$ positive definite (origin and 200 samples of
//!   $q \in [-\pi, \pi]^{n}$); for inputs acting on the actuated coordinates only
//!   (the backstepping paper's class (1)), the partial-feedback form (2)-(3)
//!   defined ($M_1$ and the actuated block invertible), and $m \ge n$
//!   (actuated $\ge$ unactuated, the backstepping paper's Theorem 1);
//! - chained plants (`Plant::chained_orders`): the relative degree $n$ of $h = x_1$ under
//!   $u_1 = y_l^{1/q}$ (the chained-form paper's (15), (28) corrected), by the Lie-derivative
//!   engine at 50 sampled states.
//!
//! The cascade plants' lines (the linearization paper's Assumptions 1-4, the backstepping paper's Assumption 1,
//! the relative degree $4n$) are the controllers' structure checks, listed by
//! `nrfl_controllers::checks`.

use nrfl_core::lie::decoupling;
use nrfl_core::mechanics::{is_positive_definite, partial_feedback};
use nrfl_core::{Jet, Plant, Scalar};
use serde::Serialize;

use crate::Chained;

/// One assumption's verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub assumption: String,
    pub source: String,
    pub holds: bool,
    pub detail: String,
}

fn check(assumption: &str, source: &str, result: Result<String, String>) -> Check {
    let (holds, detail) = match result {
        Ok(d) => (true, d),
        Err(d) => (false, d),
    };
    Check { assumption: assumption.into(), source: source.into(), holds, detail }
}

/// Deterministic samples in $[-s, s]^n$ (a Weyl sequence: no RNG needed).
fn samples(n: usize, count: usize, scale: f64) -> impl Iterator<Item = Vec<f64>> {
    (0..count).map(move |k| {
        (0..n)
            .map(|i| {
                let alpha = ((i + 2) as f64).sqrt().fract();
                scale * (2.0 * ((k as f64 + 1.0) * alpha).fract() - 1.0)
            })
            .collect()
    })
}

/// All checks that apply to `plant`.
/// The change of coordinates of a normal form checked against its inverse:
/// $\Phi^{-1}(\Phi(x)) = x$ and $\Psi(x, \Psi^{-1}(x, w)) = w$ at sampled
/// states where the form is defined (the inverse map is the second route to
/// the forward one; a wrong branch or a typo in either shows here).
fn normal_form_inverts(plant: &dyn Plant, form: &dyn nrfl_core::NormalForm) -> Check {
    let (n, m, nf) = (plant.n_states(), plant.n_inputs(), form.n_form_states());
    let (mut y, mut back, mut u, mut w2) = (vec![0.0; nf], vec![0.0; n], vec![0.0; m], vec![0.0; m]);
    let mut used = 0;
    let result = samples(n, 200, 1.0).enumerate().try_for_each(|(k, x)| {
        // away from the form's singular set, where both maps are well conditioned
        if !form.to_form(&x, &mut y) || form.singularity(&x).abs() < 0.1 {
            return Ok(());
        }
        used += 1;
        // a relative 1e-9: both maps are a few dozen flops of O(1) terms on states of size <= 1
        let tol = |v: &[f64]| 1e-9 * (1.0 + v.iter().fold(0.0f64, |a, b| a.max(b.abs())));
        if !form.from_form(&y, &mut back) || back.iter().zip(&x).any(|(a, b)| (a - b).abs() > tol(&x)) {
            return Err(format!("from_form(to_form(x)) = {back:?} != x = {x:?}"));
        }
        let w: Vec<f64> = (0..m).map(|i| ((k * 7 + i * 3) % 11) as f64 / 5.0 - 1.0).collect();
        if !form.input_to_plant(&x, &w, &mut u)
            || !form.input_to_form(&x, &u, &mut w2)
            || w2.iter().zip(&w).any(|(a, b)| (a - b).abs() > tol(&w))
        {
            return Err(format!("input_to_form(x, input_to_plant(x, w)) = {w2:?} != w = {w:?} at x = {x:?}"));
        }
        Ok(())
    });
    let result = result.and_then(|_| {
        if used > 0 {
            Ok(format!("at {used} sampled states in [-1, 1]^{n} off the singular set"))
        } else {
            Err("no sampled state in [-1, 1]^n where the form is defined".into())
        }
    });
    check(&format!("the {} normal form's maps invert each other", form.form()), "nrfl (second route)", result)
}

pub fn structure_checks(plant: &dyn Plant) -> Vec<Check> {
    let mut out =
        vec![check("parameters are admissible", "nrfl", plant.validate().map(|_| "all keys valid".into()).map_err(|e| e.to_string()))];
    if !out[0].holds {
        // the other checks evaluate the model: on invalid parameters they could index out of range
        return out;
    }
    if let Some(form) = plant.normal_form() {
        out.push(normal_form_inverts(plant, form));
    }
    if let Some(l) = plant.as_lagrangian() {
        let n = l.n_q();
        let mut m = vec![0.0; n * n];
        let pd = std::iter::once(vec![0.0; n]).chain(samples(n, 200, std::f64::consts::PI)).try_for_each(|q| {
            nrfl_core::mechanics::MechanicsOf::<f64>::mass_matrix(l, &q, &mut m);
            if is_positive_definite(&m, n, 1e-12) { Ok(()) } else { Err(format!("not positive definite at q = {q:?}")) }
        });
        out.push(check(
            "mass matrix M(q) is positive definite",
            "Lagrangian mechanics",
            pd.map(|_| "at q = 0 and 200 sampled q in [-pi, pi]^n".into()),
        ));
        let split = l.split();
        // The backstepping paper's class (1): the inputs act on the actuated coordinates only (B1 = 0).
        // Plants driven otherwise (the PPR robot's end-effector forces) are outside it.
        let nu = l.n_u();
        let mut b = vec![0.0; n * nu];
        nrfl_core::mechanics::MechanicsOf::<f64>::input_map(l, &vec![0.0; n], &mut b);
        let collocated = split.unactuated().iter().all(|&i| b[i * nu..(i + 1) * nu].iter().all(|v| *v == 0.0));
        if !collocated {
            return out;
        }
        out.push(check(
            "at least as many actuated as unactuated coordinates (m >= n)",
            "the backstepping paper's Theorem 1",
            if split.n2() >= split.n1() {
                Ok(format!("n = {} unactuated, m = {} actuated", split.n1(), split.n2()))
            } else {
                Err(format!("n = {} unactuated > m = {} actuated", split.n1(), split.n2()))
            },
        ));
        let pf = std::iter::once(vec![0.0; n])
            .chain(samples(n, 50, 1.5))
            .try_for_each(|q| partial_feedback::<f64, _>(l, &q, &vec![0.0; n]).map(|_| ()).map_err(|e| format!("{e} at q = {q:?}")));
        out.push(check(
            "partial-feedback form (2)-(3) is defined",
            "the backstepping paper's (2)-(3)",
            pf.map(|_| "at q = 0 and 50 sampled q".into()),
        ));
    }
    if let Some(orders) = plant.chained_orders() {
        let ch = &Chained { orders };
        let n = ch.n_states();
        let q = if n % 2 == 1 { n as u32 } else { n as u32 + 1 };
        let last = ch.index(ch.n_chains() - 1, 0);
        let feedback = move |x: &[Jet], u: &mut [Jet]| {
            u[0] = x[last].root(q);
            u[1] = Jet::constant(0.0);
        };
        let h = |x: &[Jet]| x[0];
        let rd = samples(n, 50, 2.0).try_for_each(|mut x| {
            x[last] = 0.5 + x[last].abs(); // off the singular surface y_l = 0
            match decoupling(ch, &feedback, 1, &h, &x, n) {
                Ok(d) if d.coefficient.is_finite() && d.coefficient.abs() > 1e-12 => Ok(()),
                Ok(d) => Err(format!("L_g2 L_f^(n-1) h = {} at x = {x:?}", d.coefficient)),
                Err(e) => Err(e.to_string()),
            }
        });
        out.push(check(
            &format!("output x1 has relative degree {n} under u1 = y_l^(1/{q})"),
            "the chained-form paper's (15), (28)",
            rd.map(|_| "decoupling coefficient nonzero at 50 sampled states off y_l = 0".into()),
        ));
    }
    out
}

use nrfl_core::Dims;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_plants_pass_their_checks() {
        for p in [
            Box::new(Chained::second_order()) as Box<dyn Plant>,
            Box::new(crate::PprRobot::default()),
            Box::new(crate::FlexJoint2::default()),
        ] {
            for c in structure_checks(p.as_ref()) {
                assert!(c.holds, "{:?}: {c:?}", p);
            }
        }
    }

    #[test]
    fn violations_name_the_failing_entry() {
        let bad = crate::PprRobot { m1: -1.0, ..Default::default() };
        let c = structure_checks(&bad);
        assert!(!c[0].holds && c[0].detail.contains("plant.m1"));
        // a chained plant whose last chain does not couple: orders [2, 2] fail validation
        let c = structure_checks(&Chained { orders: vec![2, 2] });
        assert!(!c[0].holds);
    }
}
