//! The second-order cascade of seed 000 (4) and seed 002 (6)-(7):
//! $$\ddot x = f(x, \dot x) + H(x, \dot x)\,y + G(x, \dot x)\,u,\qquad \ddot y = u,$$
//! $x \in \mathbb R^n$, $y, u \in \mathbb R^m$ (seed 000 has $m = n$ and
//! names $H$, $G$ as $p$, $g$). The structural assumptions (seed 000
//! Assumptions 1-3, seed 002 Assumption 1: triangular $H_0$, strictly
//! triangular $G_0$) are the controllers' to check; the family only fixes
//! the form.
//!
//! A user instantiates it from their own $f$, $H$, $G$ written once over a
//! generic scalar:
//! ```
//! use nrfl_core::{Dynamics, Scalar};
//! use nrfl_models::cascade::{Cascade, CascadeDims, CascadeOf};
//! struct Mine;
//! impl CascadeDims for Mine {
//!     fn n_x(&self) -> usize { 1 }
//!     fn n_y(&self) -> usize { 1 }
//! }
//! impl<S: Scalar> CascadeOf<S> for Mine {
//!     fn drift(&self, x: &[S], _xd: &[S], out: &mut [S]) { out[0] = -x[0].sin(); }
//!     fn coupling(&self, _x: &[S], _xd: &[S], out: &mut [S]) { out[0] = S::one(); }
//!     fn input_gain(&self, _x: &[S], _xd: &[S], out: &mut [S]) { out[0] = S::zero(); }
//! }
//! let mut xi_dot = [0.0; 4];
//! Cascade(Mine).xdot(0.0, &[0.5, 0.0, 1.0, 0.0], &[2.0], &mut xi_dot);
//! assert_eq!(xi_dot, [0.0, 1.0 - 0.5f64.sin(), 0.0, 2.0]);
//! ```
//! The flexible-joint robots are instances through seed 000 (21)
//! ([`crate::flexjoint`]).

use nrfl_core::{Dims, Dynamics, Scalar};

/// Dimensions of the cascade: $n = \dim x$, $m = \dim y = \dim u$.
pub trait CascadeDims {
    fn n_x(&self) -> usize;
    fn n_y(&self) -> usize;
}

/// $f$, $H$, $G$ of (4) / (6) over one scalar type; matrices are $n \times m$ row-major.
pub trait CascadeOf<S: Scalar>: CascadeDims {
    /// $f(x, \dot x)$.
    fn drift(&self, x: &[S], xd: &[S], out: &mut [S]);
    /// $H(x, \dot x)$ (seed 000: $p$).
    fn coupling(&self, x: &[S], xd: &[S], out: &mut [S]);
    /// $G(x, \dot x)$ (seed 000: $g$).
    fn input_gain(&self, x: &[S], xd: &[S], out: &mut [S]);
}

/// $\ddot x = f + H y + G u$.
pub fn cascade_acceleration<S: Scalar, C: CascadeOf<S> + ?Sized>(c: &C, x: &[S], xd: &[S], y: &[S], u: &[S], out: &mut [S]) {
    let (n, m) = (c.n_x(), c.n_y());
    let mut h = vec![S::zero(); n * m];
    let mut g = vec![S::zero(); n * m];
    c.drift(x, xd, out);
    c.coupling(x, xd, &mut h);
    c.input_gain(x, xd, &mut g);
    for i in 0..n {
        for j in 0..m {
            out[i] += h[i * m + j] * y[j] + g[i * m + j] * u[j];
        }
    }
}

/// The cascade as a state-space system, with the state ordered as in the
/// proof of seed 000 Theorem 1: $\xi = [x, \dot x, y, \dot y]$.
#[derive(Debug, Clone, PartialEq)]
pub struct Cascade<C>(pub C);

impl<C: CascadeDims> Dims for Cascade<C> {
    fn n_states(&self) -> usize {
        2 * (self.0.n_x() + self.0.n_y())
    }
    fn n_inputs(&self) -> usize {
        self.0.n_y()
    }
}

impl<S: Scalar, C: CascadeOf<S>> Dynamics<S> for Cascade<C> {
    fn xdot(&self, _t: f64, xi: &[S], u: &[S], out: &mut [S]) {
        let (n, m) = (self.0.n_x(), self.0.n_y());
        let (x, rest) = xi.split_at(n);
        let (xd, rest) = rest.split_at(n);
        let (y, yd) = rest.split_at(m);
        out[..n].copy_from_slice(xd);
        let (_, tail) = out.split_at_mut(n);
        let (xdd, tail) = tail.split_at_mut(n);
        cascade_acceleration(&self.0, x, xd, y, u, xdd);
        tail[..m].copy_from_slice(&yd[..m]);
        tail[m..2 * m].copy_from_slice(&u[..m]);
    }
}

/// Seed 002, Assumption 1: a positive definite $P(x, \dot x)$ with
/// $H = P H_0$, $G = P G_0$, $H_0$ upper triangular with $h_{i,i} \ne 0$ (8)
/// and $G_0$ strictly upper triangular with $g_{i,i+1} \ne 0$ (9). Rewritten as (11),
/// $$P^{-1}(\bar x)\,(\ddot x - f(\bar x)) = H_0(\bar x)\,y + G_0(\bar x)\,u,$$
/// which is all Theorem 1's construction reads: $f$, $P^{-1}$, $H_0$, $G_0$.
///
/// The default is $P = I$ ($H_0 = H$, $G_0 = G$), for cascades whose $H$, $G$
/// are triangular already. Whether the structure holds is the controller's
/// to check (`nrfl_controllers::backstepping::triangular` refuses a plant
/// where it fails, or where $P H_0 \ne H$).
pub trait Assumption1Of<S: Scalar>: CascadeOf<S> {
    /// Writes $P^{-1}$ ($n \times n$), $H_0$ and $G_0$ ($n \times m$), row-major.
    fn factor(&self, x: &[S], xd: &[S], p_inv: &mut [S], h0: &mut [S], g0: &mut [S]) {
        let n = self.n_x();
        p_inv.fill(S::zero());
        for i in 0..n {
            p_inv[i * n + i] = S::one();
        }
        self.coupling(x, xd, h0);
        self.input_gain(x, xd, g0);
    }
}
