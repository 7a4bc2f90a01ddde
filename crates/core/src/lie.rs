//! Lie derivatives by Taylor-mode propagation along a vector field.
//!
//! For a field $f$ and an output $h$, expand the flow through $x_0$ as
//! $x(t) = \sum_k x_k t^k$ with $x_{k+1} = [f(x(t))]_k / (k+1)$, where $[\cdot]_k$
//! is the $k$-th Taylor coefficient of $f$ evaluated on jets. Then
//! $h(x(t)) = \sum_k h_k t^k$ and $L_f^k h(x_0) = k!\,h_k$.
//!
//! For an input that enters affinely, $u_j = \alpha_j(x) + w$, and an output
//! of relative degree $r$ with respect to it,
//! $h^{(r)} = L_f^r h + (L_{g_j} L_f^{r-1} h)\,w$, so the decoupling coefficient
//! is $r!$ times the difference of the order-$r$ coefficients at $w = 1$ and
//! $w = 0$: exact (it is affine in $w$), with no finite difference.

use crate::jet::{JET_CAPACITY, Jet, factorial};
use crate::scalar::Scalar;
use crate::system::Plant;

/// Highest supported derivative order.
pub const MAX_ORDER: usize = JET_CAPACITY - 1;

/// Error from the engine: only an order beyond the jets' capacity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("Lie derivative order {order} exceeds the maximum {MAX_ORDER}")]
pub struct OrderTooHigh {
    pub order: usize,
}

/// The Taylor coefficients of the flow of `field` through `x0`, to `order`:
/// jets of length `order + 1`.
pub fn flow_jets(field: &dyn Fn(&[Jet], &mut [Jet]), x0: &[f64], order: usize) -> Result<Vec<Jet>, OrderTooHigh> {
    flow_jets_of(field, x0, order)
}

/// [`flow_jets`] over any coefficient scalar (`f64`, [`crate::Batch`] lanes, the
/// tracing scalar of [`crate::trace`]): the same operations, no branch on a value.
pub fn flow_jets_of<S: Scalar, F: Fn(&[Jet<S>], &mut [Jet<S>]) + ?Sized>(
    field: &F,
    x0: &[S],
    order: usize,
) -> Result<Vec<Jet<S>>, OrderTooHigh> {
    if order > MAX_ORDER {
        return Err(OrderTooHigh { order });
    }
    let n = x0.len();
    let mut x: Vec<Jet<S>> = x0.iter().map(|&v| Jet::constant(v)).collect();
    let mut fx = vec![Jet::constant(S::zero()); n];
    for k in 0..order {
        // x carries coefficients 0..=k; the k-th coefficient of f(x) depends on exactly those.
        field(&x, &mut fx);
        for i in 0..n {
            let next = fx[i].coeff(k) / (k + 1) as f64;
            x[i].set_coeff(k + 1, next);
        }
    }
    Ok(x)
}

/// $[h, L_f h, \dots, L_f^{r} h]$ at `x0`, `r = order`.
pub fn lie_derivatives(
    field: &dyn Fn(&[Jet], &mut [Jet]),
    h: &dyn Fn(&[Jet]) -> Jet,
    x0: &[f64],
    order: usize,
) -> Result<Vec<f64>, OrderTooHigh> {
    let x = flow_jets(field, x0, order)?;
    let hj = h(&x);
    Ok((0..=order).map(|k| hj.coeff(k) * factorial(k)).collect())
}

/// The closed loop of `plant` under the feedback `u = feedback(x)`, with
/// `offset` added to input `input` (used for decoupling coefficients).
fn closed_loop_field<'a>(
    plant: &'a dyn Plant,
    feedback: &'a dyn Fn(&[Jet], &mut [Jet]),
    input: Option<(usize, f64)>,
) -> impl Fn(&[Jet], &mut [Jet]) + 'a {
    move |x: &[Jet], out: &mut [Jet]| {
        let mut u = vec![Jet::constant(0.0); plant.n_inputs()];
        feedback(x, &mut u);
        if let Some((j, w)) = input
            && let Some(uj) = u.get_mut(j)
        {
            *uj += w;
        }
        plant.xdot(0.0, x, &u, out);
    }
}

/// $[h, L_f h, \dots, L_f^{r} h]$ along the closed loop
/// $f(x) = F(x, \kappa(x))$ of a plant under a state feedback.
pub fn closed_loop_lie_derivatives(
    plant: &dyn Plant,
    feedback: &dyn Fn(&[Jet], &mut [Jet]),
    h: &dyn Fn(&[Jet]) -> Jet,
    x0: &[f64],
    order: usize,
) -> Result<Vec<f64>, OrderTooHigh> {
    let f = closed_loop_field(plant, feedback, None);
    lie_derivatives(&f, h, x0, order)
}

/// The output derivatives along the closed loop and the decoupling
/// coefficient of one input, at one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoupling {
    /// $h, L_f h, \dots, L_f^r h$ with the input's offset at zero.
    pub derivatives: Vec<f64>,
    /// $L_{g_j} L_f^{r-1} h$.
    pub coefficient: f64,
}

/// The decoupling coefficient $L_{g_j} L_f^{r-1} h(x_0)$ of input `input` at
/// relative degree `r`, along the closed loop under `feedback` (which fixes
/// the other inputs), with the derivatives $L_f^k h(x_0)$, $k \le r$.
pub fn decoupling(
    plant: &dyn Plant,
    feedback: &dyn Fn(&[Jet], &mut [Jet]),
    input: usize,
    h: &dyn Fn(&[Jet]) -> Jet,
    x0: &[f64],
    r: usize,
) -> Result<Decoupling, OrderTooHigh> {
    let f0 = closed_loop_field(plant, feedback, Some((input, 0.0)));
    let f1 = closed_loop_field(plant, feedback, Some((input, 1.0)));
    let h0 = h(&flow_jets(&f0, x0, r)?);
    let h1 = h(&flow_jets(&f1, x0, r)?);
    Ok(Decoupling {
        derivatives: (0..=r).map(|k| h0.coeff(k) * factorial(k)).collect(),
        coefficient: (h1.coeff(r) - h0.coeff(r)) * factorial(r),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::Scalar;

    /// On a linear field $\dot x = Ax$, $L_f^k (c^T x) = c^T A^k x$ exactly.
    #[test]
    fn linear_system_lie_derivatives_are_c_a_k_x() {
        let a = [[0.0, 1.0, 0.0], [-2.0, -0.3, 1.0], [0.5, 0.0, -1.0]];
        let c = [1.0, -0.5, 2.0];
        let field = move |x: &[Jet], out: &mut [Jet]| {
            for i in 0..3 {
                out[i] = x[0] * a[i][0] + x[1] * a[i][1] + x[2] * a[i][2];
            }
        };
        let h = move |x: &[Jet]| x[0] * c[0] + x[1] * c[1] + x[2] * c[2];
        let x0 = [0.7, -1.2, 0.4];
        let got = lie_derivatives(&field, &h, &x0, 16).unwrap();
        let mut ak = x0;
        for (k, &g) in got.iter().enumerate() {
            let expected: f64 = (0..3).map(|i| c[i] * ak[i]).sum();
            // relative to the growing scale |A|^k: 1e-13 is ~500 ulp after 16 products
            let scale = ak.iter().map(|v| v.abs()).sum::<f64>().max(1.0);
            assert!((g - expected).abs() < 1e-13 * scale, "order {k}: {g} vs {expected}");
            let mut next = [0.0; 3];
            for i in 0..3 {
                next[i] = (0..3).map(|j| a[i][j] * ak[j]).sum();
            }
            ak = next;
        }
    }

    /// Against hand-derived Lie derivatives of a nonlinear field (pendulum):
    /// $f = (x_2, -\sin x_1)$, $h = x_1$: $L h = x_2$, $L^2 h = -\sin x_1$,
    /// $L^3 h = -x_2 \cos x_1$, $L^4 h = x_2^2 \sin x_1 + \sin x_1 \cos x_1$.
    #[test]
    fn pendulum_lie_derivatives_match_hand_formulas() {
        let field = |x: &[Jet], out: &mut [Jet]| {
            out[0] = x[1];
            out[1] = -x[0].sin();
        };
        let h = |x: &[Jet]| x[0];
        let (x1, x2) = (0.8_f64, -0.6_f64);
        let l = lie_derivatives(&field, &h, &[x1, x2], 4).unwrap();
        let expected = [x1, x2, -x1.sin(), -x2 * x1.cos(), x2 * x2 * x1.sin() + x1.sin() * x1.cos()];
        for k in 0..5 {
            assert!((l[k] - expected[k]).abs() < 1e-14, "order {k}");
        }
    }

    #[test]
    fn order_beyond_capacity_is_an_error() {
        let field = |x: &[Jet], out: &mut [Jet]| out.copy_from_slice(x);
        let h = |x: &[Jet]| x[0];
        assert_eq!(lie_derivatives(&field, &h, &[1.0], 17), Err(OrderTooHigh { order: 17 }));
        // exp(t) flow: L^k x = x
        let l = lie_derivatives(&field, &h, &[2.0], 16).unwrap();
        assert!(l.iter().all(|&v| (v - 2.0).abs() < 1e-12));
        let _ = Jet::<f64>::cst(0.0);
    }
}
