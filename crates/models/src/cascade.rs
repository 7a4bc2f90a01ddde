//! The second-order cascade of the linearization paper's (4) and the backstepping paper's (6)-(7):
//! $$\ddot x = f(x, \dot x) + H(x, \dot x)\,y + G(x, \dot x)\,u,\qquad \ddot y = u,$$
//! $x \in \mathbb R^n$, $y, u \in \mathbb R^m$ (the linearization paper has $m = n$ and
//! names $H$, $G$ as $p$, $g$). The structural assumptions (the linearization paper
//! Assumptions 1-3, the backstepping paper's Assumption 1: triangular $H_0$, strictly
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
//! The flexible-joint robots are instances through the linearization paper's (21)
//! ([`crate::flexjoint`]).

use nrfl_core::{Dims, Dynamics, Jet, Scalar};

pub use nrfl_core::structure::{Assumption1Of, CascadeDims, CascadeForm, CascadeOf, cascade_acceleration};

/// The cascade as a state-space system, with the state ordered as in the
/// proof of the linearization paper's Theorem 1: $\xi = [x, \dot x, y, \dot y]$.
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

/// A plant that *is* a cascade offers it with the identity state map and input.
impl<C> CascadeForm for Cascade<C>
where
    C: Assumption1Of<f64> + Assumption1Of<Jet> + Send + Sync,
{
    fn to_cascade(&self, s: &[f64], w: &mut [f64]) {
        w.copy_from_slice(&s[..w.len()]);
    }
    fn from_cascade(&self, w: &[f64], s: &mut [f64]) {
        s[..w.len()].copy_from_slice(w);
    }
    fn plant_input(&self, _s: &[f64], u: &[f64], out: &mut [f64]) -> bool {
        out[..u.len()].copy_from_slice(u);
        true
    }
}

impl<C: CascadeDims> CascadeDims for Cascade<C> {
    fn n_x(&self) -> usize {
        self.0.n_x()
    }
    fn n_y(&self) -> usize {
        self.0.n_y()
    }
}

impl<S: Scalar, C: CascadeOf<S>> CascadeOf<S> for Cascade<C> {
    fn drift(&self, x: &[S], xd: &[S], out: &mut [S]) {
        self.0.drift(x, xd, out)
    }
    fn coupling(&self, x: &[S], xd: &[S], out: &mut [S]) {
        self.0.coupling(x, xd, out)
    }
    fn input_gain(&self, x: &[S], xd: &[S], out: &mut [S]) {
        self.0.input_gain(x, xd, out)
    }
}

impl<S: Scalar, C: Assumption1Of<S>> Assumption1Of<S> for Cascade<C> {
    fn factor(&self, x: &[S], xd: &[S], p_inv: &mut [S], h0: &mut [S], g0: &mut [S]) {
        self.0.factor(x, xd, p_inv, h0, g0)
    }
}
