//! Structural capabilities a plant can offer ([`crate::Plant::cascade_form`]):
//! the second-order cascade of the linearization paper's (4) and the backstepping paper's (6)-(7),
//! $$\ddot x = f(x, \dot x) + H(x, \dot x)\,y + G(x, \dot x)\,u,\qquad \ddot y = u,$$
//! $x \in \mathbb R^n$, $y, u \in \mathbb R^m$ (the linearization paper has $m = n$ and
//! names $H$, $G$ as $p$, $g$). The structural assumptions (the linearization paper
//! Assumptions 1-3, the backstepping paper's Assumption 1: triangular $H_0$, strictly
//! triangular $G_0$) are the controllers' to check; the form only fixes
//! the shape.
//!
//! These traits live in the core (not in `nrfl-models`) because [`crate::Plant`]
//! offers them: a plant written anywhere implements them once, generically
//! over the scalar, and every controller family built on the cascade drives it.

use crate::scalar::{Jet, Scalar};
use crate::trace::Sym;

/// Dimensions of the cascade: $n = \dim x$, $m = \dim y = \dim u$.
pub trait CascadeDims {
    fn n_x(&self) -> usize;
    fn n_y(&self) -> usize;
}

/// $f$, $H$, $G$ of (4) / (6) over one scalar type; matrices are $n \times m$ row-major.
pub trait CascadeOf<S: Scalar>: CascadeDims {
    /// $f(x, \dot x)$.
    fn drift(&self, x: &[S], xd: &[S], out: &mut [S]);
    /// $H(x, \dot x)$ (the linearization paper: $p$).
    fn coupling(&self, x: &[S], xd: &[S], out: &mut [S]);
    /// $G(x, \dot x)$ (the linearization paper: $g$).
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

/// The backstepping paper, Assumption 1: a positive definite $P(x, \dot x)$ with
/// $H = P H_0$, $G = P G_0$, $H_0$ upper triangular with $h_{i,i} \ne 0$ (8)
/// and $G_0$ strictly upper triangular with $g_{i,i+1} \ne 0$ (9). Rewritten as (11),
/// $$P^{-1}(\bar x)\,(\ddot x - f(\bar x)) = H_0(\bar x)\,y + G_0(\bar x)\,u,$$
/// which is all Theorem 1's construction reads: $f$, $P^{-1}$, $H_0$, $G_0$.
/// The linearization paper's Assumption 3 is the same structure with $M = P^{-1}$,
/// $Mp = H_0$, $Mg = G_0$.
///
/// The default is $P = I$ ($H_0 = H$, $G_0 = G$), for cascades whose $H$, $G$
/// are triangular already. Whether the structure holds is the controller's
/// to check (`nrfl_controllers` refuses a plant where it fails, or where
/// $P H_0 \ne H$, naming the entry).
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

/// The cascade capability of a plant: its form (6)-(7) on `f64` and on jets
/// (the controllers differentiate it by Taylor mode), and how the plant's own
/// state and input relate to the cascade's $w = [x, \dot x, y, \dot y]$ and
/// $u = \ddot y$.
///
/// A mechanical plant with state $[q_1, q_2, \dot q_1, \dot q_2]$ ($q_1$
/// unactuated) reorders the state and applies $u$ through its partial
/// feedback (the backstepping paper's (2)); a plant that *is* a cascade uses the identity.
pub trait CascadeForm: Assumption1Of<f64> + Assumption1Of<Jet> + Send + Sync {
    /// $w = [x, \dot x, y, \dot y]$ from the plant state.
    fn to_cascade(&self, state: &[f64], w: &mut [f64]);
    /// The plant state from $w$.
    fn from_cascade(&self, w: &[f64], state: &mut [f64]);
    /// The plant input that produces $\ddot y = u$ at `state`; `false` where there is none.
    fn plant_input(&self, state: &[f64], u: &[f64], out: &mut [f64]) -> bool;
    /// The same form on the tracing scalar ([`crate::trace`]) and its jets, for
    /// a form written generically over the scalar: a controller built on the
    /// cascade then records its Taylor-mode law once as a tape. `None` (the
    /// default): the form exists on `f64` and [`Jet`] only, and the controller
    /// runs its jet code at every call.
    fn on_symbols(&self) -> Option<&dyn SymbolicForm> {
        None
    }
    /// [`CascadeForm::plant_input`] on the tracing scalar, for a plant whose input
    /// map is generic, branch-free code: a controller then records its whole law,
    /// torque included, as one tape (which also runs on lanes). `false` (the
    /// default): not available, the controller applies `plant_input` on `f64`.
    fn plant_input_on_symbols(&self, _state: &[Sym], _u: &[Sym], _out: &mut [Sym]) -> bool {
        false
    }
    /// [`CascadeForm::to_cascade`] on the tracing scalar, for a map that is
    /// generic, branch-free code (a reordering, for a mechanical plant): a
    /// controller then records its whole law as one tape of the *plant* state,
    /// a straight-line program the sweeps trace together with the plant
    /// (`Controller::straight_line`). `false` (the default): not available.
    fn to_cascade_on_symbols(&self, _state: &[Sym], _w: &mut [Sym]) -> bool {
        false
    }
}

/// A cascade form on the tracing scalar [`Sym`] and on `Jet<Sym>`
/// ([`CascadeForm::on_symbols`]); every form generic over the scalar is one.
pub trait SymbolicForm: Assumption1Of<Sym> + Assumption1Of<Jet<Sym>> {}

impl<T: Assumption1Of<Sym> + Assumption1Of<Jet<Sym>> + ?Sized> SymbolicForm for T {}
