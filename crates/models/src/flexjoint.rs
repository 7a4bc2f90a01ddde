//! Flexible-joint robots with constant link–rotor coupling.
//!
//! The linearization paper's (17)-(19) (Tomei 1991, De Luca 1998b): $n$ links driven through
//! linear torsional springs by $n$ motors, with $q_1$ the link and $q_2$ the
//! motor positions. Under Assumption 4 ($M_2$ constant, strictly upper
//! triangular) the model (17) reduces to
//! $$\begin{aligned}
//! M_1(q_1)\ddot q_1 + M_2\ddot q_2 + C_1(q_1,\dot q_1)\dot q_1 + K_e(q_1 - q_2) + G_1(q_1) + F_1(q_1,\dot q_1) &= 0,\\
//! M_2^T\ddot q_1 + M_3\ddot q_2 + K_e(q_2 - q_1) + F_2(q_2,\dot q_2) &= \tau,
//! \end{aligned}\qquad (19)$$
//! i.e. $M\ddot q + N = B\tau$ with $M = \begin{bmatrix} M_1 & M_2\\ M_2^T & M_3\end{bmatrix}$,
//! $B = \begin{bmatrix} 0 \\ I\end{bmatrix}$, $q_1$ unactuated. $C_1$ is the
//! Christoffel matrix of $M_1$ (the printed $C_{1,ij}$ of section 3.1 is
//! correct; $C_2, C_3, C_4$ vanish for constant $M_2$).
//!
//! - [`FlexJoint`] (`flexjoint`): any $n \ge 2$, with $M_1$ from a
//!   [`LinkInertia`] family (a planar arm of point masses, or constant), user
//!   $M_2$, $M_3$, stiffnesses and viscous friction $F_1 = D_1\dot q_1$,
//!   $F_2 = D_2\dot q_2$. [`FlexJoint::planar_with_rotors`] builds the
//!   physically consistent $M_2$, $M_3$ of rotors mounted on the previous link.
//! - [`FlexJoint2`] (`flexjoint2`): the 2-link robot of the backstepping paper, section 4,
//!   with $M_1 = \mathrm{diag}(p_1 + p_2\cos^2 q_{1,2},\ p_3)$,
//!   $M_2 = \begin{bmatrix}0 & p_4\\0&0\end{bmatrix}$, $M_3 = \mathrm{diag}(p_5, p_6)$,
//!   $\Gamma_1 = (0,\ p_7\cos q_{1,2})$, no friction, Table 1 as defaults.
//!
//! Both are also instances of the cascade (4) of the linearization paper through its (21)
//! ([`crate::cascade::CascadeOf`]): $x = q_1$, $y = q_2$,
//! $f = -M_1^{-1}(C_1\dot q_1 + K_e q_1 + G_1 + F_1)$, $p = M_1^{-1}K_e$,
//! $g = -M_1^{-1}M_2$.
//!
//! State $[q_{1,1..n}, q_{2,1..n}, \dot q_{1,1..n}, \dot q_{2,1..n}]$, named
//! `q1_i`, `q2_i`, `dq1_i`, `dq2_i`; inputs `tau_i`.

use nrfl_core::error::{require_finite, require_positive, require_vector};
use nrfl_core::linalg::{
    diagonal_solve_in_place, ldlt_in_place, ldlt_solve_in_place, solve_spd_in_place, unit_lower_solve_in_place,
    unit_lower_transpose_solve_in_place, with_scratch,
};
use nrfl_core::mechanics::{Lagrangian, is_positive_definite};
use nrfl_core::{CascadeForm, Error, Plant, Scalar};
use serde::{Deserialize, Serialize};

use crate::energy::EnergiesOf;

/// Pivots of the Cholesky test of $M$ below this fraction of its largest
/// diagonal entry count as singular: ~1e4 x machine epsilon of headroom for
/// the sampled entries' rounding, far below any physical inertia ratio.
const PD_REL_TOL: f64 = 1e-12;

/// The link inertia $M_1(q_1)$ (and the gravity $G_1$ that goes with it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LinkInertia {
    /// A planar arm with relative joint angles: link $k$ of length $l_k$
    /// carries a point mass $m_k$ at its tip and a body of central inertia
    /// $I_k$ (`inertias`, default 0); gravity $g$ (`gravity`, default 0 for a
    /// horizontal arm) acts along $-y$ in the arm's plane. With absolute
    /// angles $\theta_k = \sum_{j\le k} q_{1,j}$ and $W_j = \sum_{i \ge j} m_i$:
    /// $$M_{1,ab} = \sum_{k\ge a}\sum_{l \ge b} l_k l_l\cos(\theta_k - \theta_l)\,W_{\max(k,l)} + \sum_{k \ge \max(a,b)} I_k.$$
    PlanarArm {
        masses: Vec<f64>,
        lengths: Vec<f64>,
        #[serde(default)]
        inertias: Vec<f64>,
        #[serde(default)]
        gravity: f64,
    },
    /// A constant $M_1$ (rows), no gravity.
    Constant { m1: Vec<Vec<f64>> },
}

/// The n-link flexible-joint robot of the linearization paper's (19); defaults: a 2-link
/// vertical planar arm with rotors on the previous link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlexJoint {
    /// $M_1(q_1)$.
    pub links: LinkInertia,
    /// $M_2$: constant, strictly upper triangular, rows ($n \times n$).
    pub m2: Vec<Vec<f64>>,
    /// $M_3$: constant motor inertia, symmetric, rows ($n \times n$).
    pub m3: Vec<Vec<f64>>,
    /// Joint stiffnesses $k_1..k_n$ ($K_e = \mathrm{diag}(k)$), positive; fixes $n$.
    pub stiffness: Vec<f64>,
    /// Viscous link friction $D_1 = \mathrm{diag}$ (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub link_damping: Vec<f64>,
    /// Viscous motor friction $D_2 = \mathrm{diag}$ (default none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub motor_damping: Vec<f64>,
}

impl Default for FlexJoint {
    fn default() -> Self {
        FlexJoint::planar_with_rotors(&[1.0, 0.8], &[0.6, 0.5], &[0.05, 0.03], &[0.3, 0.2], &[100.0, 200.0], 9.81)
    }
}

/// The building block of a flexible-joint robot (19): the data a user gives,
/// generic over the scalar where it depends on the state. Implement it for
/// your robot's parameter struct and call [`flexible_joint!`](crate::flexible_joint)
/// on the type: it gets the dynamics on every scalar, the mechanical structure
/// ([`Lagrangian`]: $M$, $N$, $B$, $q_1$ unactuated) and the cascade form of
/// the linearization paper's (21) / the backstepping paper's (6)-(7) ([`CascadeForm`]: $x = q_1$, $y = q_2$,
/// $P = M_1^{-1}$, $H_0 = K_e$, $G_0 = -M_2$), so `cascade-linearizing`,
/// `triangular-backstepping` and `nrfl check` work on it. What remains is the
/// [`Plant`] impl with its typetag name, names and `validate`
/// (see `examples/custom-plant`).
///
/// $M_2$ is constant (the linearization paper's Assumption 4; the controllers check that it is
/// strictly upper triangular with $m_{i,i+1} \ne 0$), $K_e = \mathrm{diag}(k)$.
pub trait FlexJointModel {
    /// Number of links $n$ (the state has $4n$ entries, $[q_1, q_2, \dot q_1, \dot q_2]$).
    fn n(&self) -> usize;
    /// $M_1(q_1)$, $n \times n$ row-major, symmetric positive definite.
    fn link_inertia<S: Scalar>(&self, q1: &[S], out: &mut [S]);
    /// $C_1(q_1, \dot q_1)\dot q_1 + G_1(q_1) + F_1(q_1, \dot q_1)$: everything
    /// on the link side of (19) but the inertia and the springs.
    fn link_bias<S: Scalar>(&self, q1: &[S], qd1: &[S], out: &mut [S]);
    /// $(M_2)_{ij}$ (constant).
    fn m2_entry(&self, i: usize, j: usize) -> f64;
    /// $(M_3)_{ij}$ (constant motor inertia).
    fn m3_entry(&self, i: usize, j: usize) -> f64;
    /// The stiffness $k_i$ of joint $i$.
    fn spring(&self, i: usize) -> f64;
    /// $F_2(q_2, \dot q_2)$, motor friction (default none).
    fn motor_friction<S: Scalar>(&self, _qd2: &[S], out: &mut [S]) {
        out[..self.n()].fill(S::zero());
    }
    /// Whether the parameters are self-consistent (dimensions agree): where
    /// not, the generated dynamics return NaN instead of indexing out of range.
    /// `validate` reports the reason.
    fn is_consistent(&self) -> bool {
        true
    }
}

/// Implements, for a type that implements [`FlexJointModel`], the dynamics
/// (`Dims`, `Dynamics<S>` for every scalar), the mechanical structure
/// (`MechanicalDims`, `MechanicsOf<S>`) and the cascade form (`CascadeDims`,
/// `CascadeOf<S>`, `Assumption1Of<S>`, `CascadeForm`) of the flexible-joint
/// robot (19). The type's `Plant` impl then offers `as_lagrangian` and
/// `cascade_form` with `Some(self)`, and `on_lanes` too when the type's
/// [`FlexJointModel`] terms are branch-free generic code: the generated
/// dynamics ([`flex_xdot`], the $LDL^T$ solve [`flex_solve_mass`]) are.
///
/// ```ignore
/// nrfl_models::flexible_joint!(MyRobot);
/// ```
#[macro_export]
macro_rules! flexible_joint {
    ($t:ty) => {
        const _: () = {
            use $crate::__core::mechanics::{MechanicalDims, MechanicsOf, Split};
            use $crate::__core::{Assumption1Of, CascadeDims, CascadeForm, CascadeOf, Dims, Dynamics, Scalar};
            use $crate::flexjoint::{self as fj, FlexJointModel};

            fn nan<S: Scalar>(outs: &mut [&mut [S]]) {
                for o in outs.iter_mut() {
                    o.fill(S::cst(f64::NAN));
                }
            }

            impl MechanicalDims for $t {
                fn n_q(&self) -> usize {
                    2 * FlexJointModel::n(self)
                }
                fn n_u(&self) -> usize {
                    FlexJointModel::n(self)
                }
                fn split(&self) -> Split {
                    Split::first(FlexJointModel::n(self), 2 * FlexJointModel::n(self))
                }
            }

            impl<S: Scalar> MechanicsOf<S> for $t {
                fn mass_matrix(&self, q: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_mass(self, q, out) } else { nan(&mut [out]) }
                }
                fn bias(&self, q: &[S], qd: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_bias(self, q, qd, out) } else { nan(&mut [out]) }
                }
                fn input_map(&self, _q: &[S], out: &mut [S]) {
                    fj::flex_input_map(FlexJointModel::n(self), out);
                }
                fn solve_mass(&self, q: &[S], c: &mut [S], k: usize) {
                    if self.is_consistent() { fj::flex_solve_mass(self, &q[..FlexJointModel::n(self)], c, k) } else { nan(&mut [c]) }
                }
            }

            impl CascadeDims for $t {
                fn n_x(&self) -> usize {
                    FlexJointModel::n(self)
                }
                fn n_y(&self) -> usize {
                    FlexJointModel::n(self)
                }
            }

            impl<S: Scalar> CascadeOf<S> for $t {
                fn drift(&self, x: &[S], xd: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_cascade_drift(self, x, xd, out) } else { nan(&mut [out]) }
                }
                fn coupling(&self, x: &[S], _xd: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_cascade_coupling(self, x, out) } else { nan(&mut [out]) }
                }
                fn input_gain(&self, x: &[S], _xd: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_cascade_gain(self, x, out) } else { nan(&mut [out]) }
                }
            }

            impl<S: Scalar> Assumption1Of<S> for $t {
                fn factor(&self, x: &[S], _xd: &[S], p_inv: &mut [S], h0: &mut [S], g0: &mut [S]) {
                    if self.is_consistent() { fj::flex_factor(self, x, p_inv, h0, g0) } else { nan(&mut [p_inv, h0, g0]) }
                }
            }

            impl CascadeForm for $t {
                fn to_cascade(&self, s: &[f64], w: &mut [f64]) {
                    fj::flex_to_cascade(FlexJointModel::n(self), s, w)
                }
                fn from_cascade(&self, w: &[f64], s: &mut [f64]) {
                    fj::flex_from_cascade(FlexJointModel::n(self), w, s)
                }
                fn plant_input(&self, s: &[f64], u: &[f64], out: &mut [f64]) -> bool {
                    if !self.is_consistent() {
                        return false;
                    }
                    let n = FlexJointModel::n(self);
                    fj::flex_plant_input(self, s, u, out);
                    out[..n].iter().all(|t| t.is_finite())
                }
                /// [`fj::flex_plant_input`] is generic and branch-free: the whole law traces.
                fn plant_input_on_symbols(
                    &self,
                    s: &[$crate::__core::Sym],
                    u: &[$crate::__core::Sym],
                    out: &mut [$crate::__core::Sym],
                ) -> bool {
                    if !self.is_consistent() {
                        return false;
                    }
                    fj::flex_plant_input(self, s, u, out);
                    true
                }
                /// The form is generic code over the scalar (no branch on a value): it traces.
                fn on_symbols(&self) -> Option<&dyn $crate::__core::SymbolicForm> {
                    Some(self)
                }
                /// A reordering ([`fj::flex_to_cascade`]): it traces.
                fn to_cascade_on_symbols(&self, s: &[$crate::__core::Sym], w: &mut [$crate::__core::Sym]) -> bool {
                    fj::flex_to_cascade(FlexJointModel::n(self), s, w);
                    true
                }
            }

            impl Dims for $t {
                fn n_states(&self) -> usize {
                    4 * FlexJointModel::n(self)
                }
                fn n_inputs(&self) -> usize {
                    FlexJointModel::n(self)
                }
            }

            impl<S: Scalar> Dynamics<S> for $t {
                fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
                    if self.is_consistent() { fj::flex_xdot(self, x, u, out) } else { nan(&mut [out]) }
                }
            }
        };
    };
}

/// The cascade state $w = [x, \dot x, y, \dot y] = [q_1, \dot q_1, q_2, \dot q_2]$
/// from the robot's $[q_1, q_2, \dot q_1, \dot q_2]$.
pub fn flex_to_cascade<S: Copy>(n: usize, s: &[S], w: &mut [S]) {
    w[..n].copy_from_slice(&s[..n]);
    w[n..2 * n].copy_from_slice(&s[2 * n..3 * n]);
    w[2 * n..3 * n].copy_from_slice(&s[n..2 * n]);
    w[3 * n..4 * n].copy_from_slice(&s[3 * n..4 * n]);
}

/// The inverse of [`flex_to_cascade`].
pub fn flex_from_cascade(n: usize, w: &[f64], s: &mut [f64]) {
    s[..n].copy_from_slice(&w[..n]);
    s[2 * n..3 * n].copy_from_slice(&w[n..2 * n]);
    s[n..2 * n].copy_from_slice(&w[2 * n..3 * n]);
    s[3 * n..4 * n].copy_from_slice(&w[3 * n..4 * n]);
}

/// $M = [[M_1, M_2], [M_2^T, M_3]]$.
pub fn flex_mass<S: Scalar, F: FlexJointModel>(f: &F, q: &[S], out: &mut [S]) {
    let n = f.n();
    let nq = 2 * n;
    with_scratch(n * n, |m1: &mut [S]| {
        f.link_inertia(&q[..n], m1);
        for i in 0..n {
            for j in 0..n {
                out[i * nq + j] = m1[i * n + j];
                out[i * nq + n + j] = S::cst(f.m2_entry(i, j));
                out[(n + j) * nq + i] = S::cst(f.m2_entry(i, j));
                out[(n + i) * nq + n + j] = S::cst(f.m3_entry(i, j));
            }
        }
    });
}

/// The state-space field of (19), $\dot x = [\dot q,\ M^{-1}(B\tau - N)]$ with
/// $B\tau - N = [-N_1;\ \tau - N_2]$ and the solve by [`flex_solve_mass`].
/// Branch-free and allocation-free for $n \le 8$ links, so it runs on lanes.
pub fn flex_xdot<S: Scalar, F: FlexJointModel>(f: &F, x: &[S], tau: &[S], out: &mut [S]) {
    let n = f.n();
    let nq = 2 * n;
    let (q, qd) = (&x[..nq], &x[nq..2 * nq]);
    let (vel, acc) = out.split_at_mut(nq);
    vel.copy_from_slice(qd);
    let acc = &mut acc[..nq];
    flex_bias(f, q, qd, acc);
    for i in 0..n {
        acc[i] = -acc[i];
        acc[n + i] = tau[i] - acc[n + i];
    }
    flex_solve_mass(f, &q[..n], acc, 1);
}

/// Solves $M X = R$ in place for the $k$ columns of row-major $R = [R_1; R_2]$
/// ($2n \times k$, link rows first), by $LDL^T$ with the motor coordinates
/// eliminated first, so the constant blocks factor in `f64`:
/// $$\begin{bmatrix} M_3 & M_2^T \\ M_2 & M_1 \end{bmatrix}
/// = \begin{bmatrix} L_3 & 0 \\ W & L_S \end{bmatrix}
/// \begin{bmatrix} D_3 & 0 \\ 0 & D_S \end{bmatrix}
/// \begin{bmatrix} L_3^T & W^T \\ 0 & L_S^T \end{bmatrix},\qquad
/// \begin{aligned} L_3D_3L_3^T &= M_3, & V &= M_2L_3^{-T}, & W &= VD_3^{-1},\\
/// L_SD_SL_S^T &= S(q_1) = M_1(q_1) - VW^T, \end{aligned}$$
/// the Schur complement $M_1 - M_2M_3^{-1}M_2^T$. Then $y_2 = L_3^{-1}R_2$,
/// $X_1 = S^{-1}(R_1 - Wy_2)$, $X_2 = L_3^{-T}(D_3^{-1}y_2 - W^TX_1)$. This is
/// the $LDL^T$ factorization of a symmetric permutation of $M$ (backward
/// stable like any, see [`nrfl_core::linalg`]); only the $n \times n$ matrix
/// $S$ is factored on the scalar, and $L_3$, $D_3$, $V$, $W$ enter as `f64`
/// factors (cheap on lanes and jets; recomputed per call, a few dozen flops
/// for $n \le 4$). A diagonal $M_3$ gives $L_3 = I$ exactly, so $y_2 = R_2$.
/// Branch-free: where $M$ is not positive definite ($M_3$, or $S$ at this
/// $q_1$) the result is non-finite. No heap for $n \le 8$ links ([`with_scratch`]).
pub fn flex_solve_mass<S: Scalar, F: FlexJointModel>(f: &F, q1: &[S], r: &mut [S], k: usize) {
    let n = f.n();
    with_scratch(3 * n * n, |cst: &mut [f64]| {
        let (l3, rest) = cst.split_at_mut(n * n);
        let (vt, wt) = rest.split_at_mut(n * n);
        motor_blocks(f, l3, vt, wt);
        with_scratch(n * n, |ls: &mut [S]| {
            f.link_inertia(q1, ls);
            for i in 0..n {
                for j in 0..=i {
                    let mut c = 0.0;
                    for p in 0..n {
                        c += vt[p * n + i] * wt[p * n + j];
                    }
                    ls[i * n + j] = ls[i * n + j] - c;
                }
            }
            ldlt_in_place(ls, n);
            let (r1, r2) = r[..2 * n * k].split_at_mut(n * k);
            unit_lower_solve_in_place(l3, n, r2, k); // y2
            for i in 0..n {
                for p in 0..n {
                    let w = wt[p * n + i];
                    for col in 0..k {
                        let y = r2[p * k + col];
                        r1[i * k + col] -= y * w;
                    }
                }
            }
            diagonal_solve_in_place(l3, n, r2, k); // D3^-1 y2
            ldlt_solve_in_place(ls, n, r1, k); // X1
            for i in 0..n {
                for p in 0..n {
                    let w = wt[i * n + p];
                    for col in 0..k {
                        let x = r1[p * k + col];
                        r2[i * k + col] -= x * w;
                    }
                }
            }
            unit_lower_transpose_solve_in_place(l3, n, r2, k); // X2
        });
    });
}

/// The constant blocks of [`flex_solve_mass`]: the $LDL^T$ factors of $M_3$
/// in `l3` (as [`ldlt_in_place`] leaves them), $V^T = L_3^{-1}M_2^T$ in `vt` and
/// $W^T = D_3^{-1}V^T$ in `wt` (row-major: `wt[p * n + i]` $= W_{ip}$). NaN
/// where $M_3$ is not positive definite.
fn motor_blocks<F: FlexJointModel>(f: &F, l3: &mut [f64], vt: &mut [f64], wt: &mut [f64]) {
    let n = f.n();
    for i in 0..n {
        for j in 0..n {
            l3[i * n + j] = f.m3_entry(i, j);
            vt[i * n + j] = f.m2_entry(j, i);
        }
    }
    ldlt_in_place(l3, n);
    unit_lower_solve_in_place(l3, n, vt, n);
    wt.copy_from_slice(vt);
    diagonal_solve_in_place(l3, n, wt, n);
}

/// $N = [C_1\dot q_1 + G_1 + F_1 + K_e(q_1 - q_2);\ K_e(q_2 - q_1) + F_2]$.
pub fn flex_bias<S: Scalar, F: FlexJointModel>(f: &F, q: &[S], qd: &[S], out: &mut [S]) {
    let n = f.n();
    let (top, bottom) = out.split_at_mut(n);
    f.link_bias(&q[..n], &qd[..n], top);
    f.motor_friction(&qd[n..2 * n], bottom);
    for i in 0..n {
        let spring = (q[i] - q[n + i]) * f.spring(i);
        top[i] += spring;
        bottom[i] -= spring;
    }
}

/// $B = [0; I]$.
pub fn flex_input_map<S: Scalar>(n: usize, out: &mut [S]) {
    out.fill(S::zero());
    for i in 0..n {
        out[(n + i) * n + i] = S::one();
    }
}

/// The torque that gives the motors the accelerations $u$ ($\ddot q_2 = u$, the
/// partial feedback of the backstepping paper's (2)) at the state $s = [q, \dot q]$:
/// the link rows of (19), $M_1\ddot q_1 + M_2u + N_1 = 0$, give
/// $\ddot q_1 = -M_1^{-1}(N_1 + M_2u)$, and the motor rows
/// $$\tau = M_2^T\ddot q_1 + M_3u + N_2.$$
/// Branch-free ([`solve_link`]: non-finite where $M_1$ is not positive definite)
/// and without heap for $n \le 8$, so it traces and runs on lanes; it equals the
/// general [`nrfl_core::mechanics::partial_feedback`] torque (test: to 1e-13).
pub fn flex_plant_input<S: Scalar, F: FlexJointModel>(f: &F, s: &[S], u: &[S], tau: &mut [S]) {
    let n = f.n();
    let nq = 2 * n;
    let (q, qd) = (&s[..nq], &s[nq..2 * nq]);
    with_scratch(nq, |bias: &mut [S]| {
        flex_bias(f, q, qd, bias);
        with_scratch(n, |acc1: &mut [S]| {
            for i in 0..n {
                let mut c = bias[i];
                for j in 0..n {
                    c += u[j] * f.m2_entry(i, j);
                }
                acc1[i] = -c;
            }
            solve_link(f, &q[..n], acc1, 1);
            for i in 0..n {
                let mut t = bias[n + i];
                for j in 0..n {
                    t += acc1[j] * f.m2_entry(j, i) + u[j] * f.m3_entry(i, j);
                }
                tau[i] = t;
            }
        });
    });
}

/// Solves $M_1 X = C$ for row-major $C$ ($n \times k$) by $LDL^T$
/// (branch-free, no heap for $n \le 8$); non-finite where $M_1$ is not
/// positive definite.
pub fn solve_link<S: Scalar, F: FlexJointModel>(f: &F, q1: &[S], c: &mut [S], k: usize) {
    let n = f.n();
    with_scratch(n * n, |m1: &mut [S]| {
        f.link_inertia(q1, m1);
        solve_spd_in_place(m1, &mut c[..n * k], k);
    });
}

/// Positive definiteness of $M$ at sampled link configurations (the only
/// ones it depends on), naming the key to fix.
pub fn check_mass_matrix<F: FlexJointModel>(f: &F, m1_key: &str, coupling_key: &str) -> Result<(), Error> {
    let n = f.n();
    let nq = 2 * n;
    // Deterministic samples: the zero configuration, +-pi/2 and pseudo-random angles in [-pi, pi].
    let mut seed = 0x9E3779B97F4A7C15u64;
    let mut samples: Vec<Vec<f64>> = vec![vec![0.0; n], vec![std::f64::consts::FRAC_PI_2; n], vec![-std::f64::consts::FRAC_PI_2; n]];
    for _ in 0..64 {
        samples.push(
            (0..n)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    ((seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * std::f64::consts::PI
                })
                .collect(),
        );
    }
    for q1 in &samples {
        let mut m1 = vec![0.0; n * n];
        f.link_inertia(q1, &mut m1);
        if !is_positive_definite(&m1, n, PD_REL_TOL) {
            return Err(Error::invalid(
                m1_key,
                format!("{m1:?} at q1 = {q1:?}"),
                "the link inertia M1 must be symmetric positive definite",
            ));
        }
        let mut q = q1.clone();
        q.extend(std::iter::repeat_n(0.0, n));
        let mut m = vec![0.0; nq * nq];
        flex_mass(f, &q, &mut m);
        if !is_positive_definite(&m, nq, PD_REL_TOL) {
            return Err(Error::invalid(
                coupling_key,
                format!("q1 = {q1:?}"),
                "the inertia matrix [[M1, M2], [M2^T, M3]] is not positive definite there: the motor inertia M3 must exceed M2^T M1^-1 M2",
            ));
        }
    }
    Ok(())
}

/// The cascade (4) of the linearization paper through (21): $f$, $p = M_1^{-1}K_e$, $g = -M_1^{-1}M_2$.
pub fn flex_cascade_drift<S: Scalar, F: FlexJointModel>(f: &F, x: &[S], xd: &[S], out: &mut [S]) {
    let n = f.n();
    f.link_bias(x, xd, out);
    for i in 0..n {
        out[i] = -(out[i] + x[i] * f.spring(i));
    }
    solve_link(f, x, out, 1);
}

pub fn flex_cascade_coupling<S: Scalar, F: FlexJointModel>(f: &F, x: &[S], out: &mut [S]) {
    let n = f.n();
    out.fill(S::zero());
    for i in 0..n {
        out[i * n + i] = S::cst(f.spring(i));
    }
    solve_link(f, x, out, n);
}

pub fn flex_cascade_gain<S: Scalar, F: FlexJointModel>(f: &F, x: &[S], out: &mut [S]) {
    let n = f.n();
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = S::cst(-f.m2_entry(i, j));
        }
    }
    solve_link(f, x, out, n);
}

/// The backstepping paper's Assumption 1 for (19)/(25): $P = M_1^{-1}$ (positive definite),
/// $H_0 = K_e$ (diagonal, $h_{i,i} = k_i \ne 0$), $G_0 = -M_2$ (strictly upper
/// triangular; $g_{i,i+1} = -m_{i,i+1}$ must not vanish, which the controller checks).
/// Exact, without the solve by $M_1$ that $H$ and $G$ need.
pub fn flex_factor<S: Scalar, F: FlexJointModel>(f: &F, x: &[S], p_inv: &mut [S], h0: &mut [S], g0: &mut [S]) {
    let n = f.n();
    f.link_inertia(x, p_inv);
    for i in 0..n {
        for j in 0..n {
            h0[i * n + j] = S::cst(if i == j { f.spring(i) } else { 0.0 });
            g0[i * n + j] = S::cst(-f.m2_entry(i, j));
        }
    }
}

pub fn state_names(n: usize) -> Vec<String> {
    let mut v = Vec::with_capacity(4 * n);
    for prefix in ["q1_", "q2_", "dq1_", "dq2_"] {
        v.extend((1..=n).map(|i| format!("{prefix}{i}")));
    }
    v
}

impl FlexJoint {
    /// A planar arm with one rotor per joint, rotor $i$ mounted on link
    /// $i-1$ (rotor 1 on the base) and turning relative to it: its kinetic
    /// energy $\frac12 I_{r,i}(\omega_{i-1} + \dot q_{2,i})^2$ gives
    /// $(M_2)_{ji} = I_{r,i}$ for $j < i$ (strictly upper triangular and
    /// constant, as De Luca 1998b states for planar arms), $M_3 = \mathrm{diag}(I_r)$,
    /// and adds $I_{r,i}$ to the central inertia of link $i-1$.
    pub fn planar_with_rotors(
        masses: &[f64],
        lengths: &[f64],
        link_inertias: &[f64],
        rotor_inertias: &[f64],
        stiffness: &[f64],
        gravity: f64,
    ) -> Self {
        let n = stiffness.len();
        let mut inertias: Vec<f64> = (0..n).map(|k| link_inertias.get(k).copied().unwrap_or(0.0)).collect();
        let ir = |i: usize| rotor_inertias.get(i).copied().unwrap_or(0.0);
        for i in 1..n {
            inertias[i - 1] += ir(i);
        }
        let m2 = (0..n).map(|j| (0..n).map(|i| if j < i { ir(i) } else { 0.0 }).collect()).collect();
        let m3 = (0..n).map(|j| (0..n).map(|i| if i == j { ir(i) } else { 0.0 }).collect()).collect();
        FlexJoint {
            links: LinkInertia::PlanarArm { masses: masses.to_vec(), lengths: lengths.to_vec(), inertias, gravity },
            m2,
            m3,
            stiffness: stiffness.to_vec(),
            link_damping: Vec::new(),
            motor_damping: Vec::new(),
        }
    }

    /// Number of links $n$.
    pub fn n_links(&self) -> usize {
        self.stiffness.len()
    }

    /// Assumption 4 of the linearization paper: $m_{i,i+1} \ne 0$ (the linearizing
    /// controller needs it; the model itself does not).
    pub fn check_assumption_4(&self) -> Result<(), Error> {
        for i in 0..self.n_links().saturating_sub(1) {
            let v = self.m2_entry(i, i + 1);
            if v == 0.0 {
                return Err(Error::invalid(format!("plant.m2[{i}][{}]", i + 1), v, "Assumption 4 needs m_{i,i+1} != 0"));
            }
        }
        Ok(())
    }

    /// Total energy $T + V$ at $x = [q, \dot q]$.
    pub fn energy<S: Scalar>(&self, x: &[S]) -> S {
        let nq = 2 * self.n_links();
        EnergiesOf::<S>::kinetic(self, &x[..nq], &x[nq..2 * nq]) + EnergiesOf::<S>::potential(self, &x[..nq])
    }

    fn damping(v: &[f64], i: usize) -> f64 {
        v.get(i).copied().unwrap_or(0.0)
    }

    /// Whether the vectors agree with $n$ (checked by `validate`; the dynamics
    /// return NaN rather than index out of range when they do not).
    fn consistent(&self) -> bool {
        let n = self.n_links();
        let square = |m: &Vec<Vec<f64>>| m.len() == n && m.iter().all(|r| r.len() == n);
        let links_ok = match &self.links {
            LinkInertia::PlanarArm { masses, lengths, inertias, .. } => {
                masses.len() == n && lengths.len() == n && (inertias.is_empty() || inertias.len() == n)
            }
            LinkInertia::Constant { m1 } => square(m1),
        };
        n >= 1 && links_ok && square(&self.m2) && square(&self.m3)
    }

    /// Absolute angles' sines, cosines and velocities of the planar arm,
    /// written into `sin`, `cos`, `omega` (length $n$ each).
    fn planar_kinematics<S: Scalar>(q1: &[S], qd1: &[S], sin: &mut [S], cos: &mut [S], omega: &mut [S]) {
        let (mut th, mut om) = (S::zero(), S::zero());
        for k in 0..q1.len() {
            th += q1[k];
            om += qd1[k];
            (sin[k], cos[k]) = th.sin_cos();
            omega[k] = om;
        }
    }

    /// The tail sums $W_j = \sum_{i \ge j} m_i$ into `out` (length $n$).
    fn tail_sums(v: &[f64], out: &mut [f64]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = v.get(j..).map_or(0.0, |t| t.iter().sum());
        }
    }
}

impl FlexJointModel for FlexJoint {
    fn n(&self) -> usize {
        self.n_links()
    }
    fn is_consistent(&self) -> bool {
        self.consistent()
    }

    fn link_inertia<S: Scalar>(&self, q1: &[S], out: &mut [S]) {
        let n = self.n_links();
        match &self.links {
            LinkInertia::PlanarArm { masses, lengths, inertias, .. } => with_scratch(3 * n, |buf: &mut [S]| {
                let (sin, rest) = buf.split_at_mut(n);
                let (cos, omega) = rest.split_at_mut(n);
                Self::planar_kinematics(q1, q1, sin, cos, omega);
                with_scratch(2 * n, |tails: &mut [f64]| {
                    let (tail_mass, tail_inertia) = tails.split_at_mut(n);
                    Self::tail_sums(masses, tail_mass);
                    Self::tail_sums(inertias, tail_inertia);
                    for a in 0..n {
                        for b in a..n {
                            let mut s = S::cst(tail_inertia[b]);
                            for k in a..n {
                                for l in b..n {
                                    let cos_kl = cos[k] * cos[l] + sin[k] * sin[l];
                                    s += cos_kl * (lengths[k] * lengths[l] * tail_mass[k.max(l)]);
                                }
                            }
                            out[a * n + b] = s;
                            out[b * n + a] = s;
                        }
                    }
                });
            }),
            LinkInertia::Constant { m1 } => {
                for i in 0..n {
                    for j in 0..n {
                        out[i * n + j] = S::cst(m1[i][j]);
                    }
                }
            }
        }
    }

    /// Planar arm: $(C_1\dot q_1)_a = \sum_{k\ge a}\sum_l l_k l_l\,\omega_l^2 \sin(\theta_k - \theta_l)\,W_{\max(k,l)}$
    /// (the tip accelerations at $\ddot q = 0$ projected on the Jacobian
    /// columns), $G_{1,a} = g\sum_{k\ge a} l_k\cos\theta_k\,W_k$.
    fn link_bias<S: Scalar>(&self, q1: &[S], qd1: &[S], out: &mut [S]) {
        let n = self.n_links();
        match &self.links {
            LinkInertia::PlanarArm { masses, lengths, gravity, .. } => with_scratch(3 * n, |buf: &mut [S]| {
                let (sin, rest) = buf.split_at_mut(n);
                let (cos, omega) = rest.split_at_mut(n);
                Self::planar_kinematics(q1, qd1, sin, cos, omega);
                with_scratch(n, |tail_mass: &mut [f64]| {
                    Self::tail_sums(masses, tail_mass);
                    for a in 0..n {
                        let mut s = S::zero();
                        for k in a..n {
                            for l in 0..n {
                                let sin_kl = sin[k] * cos[l] - cos[k] * sin[l];
                                s += sin_kl * omega[l] * omega[l] * (lengths[k] * lengths[l] * tail_mass[k.max(l)]);
                            }
                            s += cos[k] * (gravity * lengths[k] * tail_mass[k]);
                        }
                        out[a] = s;
                    }
                });
            }),
            LinkInertia::Constant { .. } => out[..n].fill(S::zero()),
        }
        for i in 0..n {
            out[i] += qd1[i] * Self::damping(&self.link_damping, i);
        }
    }

    fn m2_entry(&self, i: usize, j: usize) -> f64 {
        self.m2[i][j]
    }
    fn m3_entry(&self, i: usize, j: usize) -> f64 {
        self.m3[i][j]
    }
    fn spring(&self, i: usize) -> f64 {
        self.stiffness[i]
    }
    fn motor_friction<S: Scalar>(&self, qd2: &[S], out: &mut [S]) {
        for i in 0..self.n_links() {
            out[i] = qd2[i] * Self::damping(&self.motor_damping, i);
        }
    }
}

/// The energies of (19), written from the geometry (tip velocities), not
/// from $M$: the Lagrangian derivation of [`crate::energy`] checks the
/// hand-written $M$ and $N$ against them.
impl<S: Scalar> EnergiesOf<S> for FlexJoint {
    fn kinetic(&self, q: &[S], qd: &[S]) -> S {
        if !self.consistent() {
            return S::cst(f64::NAN);
        }
        let n = self.n_links();
        let (qd1, qd2) = (&qd[..n], &qd[n..2 * n]);
        let mut t = S::zero();
        match &self.links {
            LinkInertia::PlanarArm { masses, lengths, inertias, .. } => with_scratch(3 * n, |buf: &mut [S]| {
                let (sin, rest) = buf.split_at_mut(n);
                let (cos, omega) = rest.split_at_mut(n);
                Self::planar_kinematics(&q[..n], qd1, sin, cos, omega);
                let (mut vx, mut vy) = (S::zero(), S::zero());
                for k in 0..n {
                    vx -= sin[k] * omega[k] * lengths[k];
                    vy += cos[k] * omega[k] * lengths[k];
                    t += (vx * vx + vy * vy) * (0.5 * masses[k]);
                    t += omega[k] * omega[k] * (0.5 * inertias.get(k).copied().unwrap_or(0.0));
                }
            }),
            LinkInertia::Constant { m1 } => {
                for i in 0..n {
                    for j in 0..n {
                        t += qd1[i] * qd1[j] * (0.5 * m1[i][j]);
                    }
                }
            }
        }
        for i in 0..n {
            for j in 0..n {
                t += qd1[i] * qd2[j] * self.m2[i][j] + qd2[i] * qd2[j] * (0.5 * self.m3[i][j]);
            }
        }
        t
    }

    fn potential(&self, q: &[S]) -> S {
        if !self.consistent() {
            return S::cst(f64::NAN);
        }
        let n = self.n_links();
        let mut v = S::zero();
        if let LinkInertia::PlanarArm { masses, lengths, gravity, .. } = &self.links {
            let mut th = S::zero();
            let mut y = S::zero();
            for k in 0..n {
                th += q[k];
                y += th.sin() * lengths[k];
                v += y * (gravity * masses[k]);
            }
        }
        for i in 0..n {
            let d = q[i] - q[n + i];
            v += d * d * (0.5 * self.stiffness[i]);
        }
        v
    }

    fn friction(&self, _q: &[S], qd: &[S], out: &mut [S]) {
        let n = self.n_links();
        for i in 0..n {
            out[i] = qd[i] * Self::damping(&self.link_damping, i);
            out[n + i] = qd[n + i] * Self::damping(&self.motor_damping, i);
        }
    }

    fn input_map(&self, _q: &[S], out: &mut [S]) {
        flex_input_map(self.n_links(), out);
    }
}

crate::flexible_joint!(FlexJoint);

#[typetag::serde(name = "flexjoint")]
impl Plant for FlexJoint {
    fn state_names(&self) -> Vec<String> {
        state_names(self.n_links())
    }
    fn input_names(&self) -> Vec<String> {
        (1..=self.n_links()).map(|i| format!("tau_{i}")).collect()
    }
    fn validate(&self) -> Result<(), Error> {
        let n = self.n_links();
        if n < 2 {
            return Err(Error::invalid("plant.stiffness", format!("{:?}", self.stiffness), "give one stiffness per joint, n >= 2 joints"));
        }
        for (i, &k) in self.stiffness.iter().enumerate() {
            require_positive(&format!("plant.stiffness[{i}]"), k)?;
        }
        match &self.links {
            LinkInertia::PlanarArm { masses, lengths, inertias, gravity } => {
                require_vector("plant.links.masses", masses, n)?;
                require_vector("plant.links.lengths", lengths, n)?;
                for i in 0..n {
                    require_positive(&format!("plant.links.masses[{i}]"), masses[i])?;
                    require_positive(&format!("plant.links.lengths[{i}]"), lengths[i])?;
                }
                if !inertias.is_empty() {
                    require_vector("plant.links.inertias", inertias, n)?;
                    if let Some(i) = inertias.iter().position(|&v| v < 0.0) {
                        return Err(Error::invalid(format!("plant.links.inertias[{i}]"), inertias[i], "a moment of inertia must be >= 0"));
                    }
                }
                require_finite("plant.links.gravity", *gravity)?;
            }
            LinkInertia::Constant { m1 } => check_square("plant.links.m1", m1, n, true)?,
        }
        check_square("plant.m2", &self.m2, n, false)?;
        check_square("plant.m3", &self.m3, n, true)?;
        for i in 0..n {
            for j in 0..=i {
                if self.m2[i][j] != 0.0 {
                    return Err(Error::invalid(
                        format!("plant.m2[{i}][{j}]"),
                        self.m2[i][j],
                        "M2 must be strictly upper triangular (the linearization paper's (18)): entries on and below the diagonal are 0",
                    ));
                }
            }
        }
        for (key, d) in [("plant.link_damping", &self.link_damping), ("plant.motor_damping", &self.motor_damping)] {
            if !d.is_empty() {
                require_vector(key, d, n)?;
                if let Some(i) = d.iter().position(|&v| v < 0.0) {
                    return Err(Error::invalid(format!("{key}[{i}]"), d[i], "friction coefficients must be >= 0"));
                }
            }
        }
        let m1_key = match self.links {
            LinkInertia::PlanarArm { .. } => "plant.links",
            LinkInertia::Constant { .. } => "plant.links.m1",
        };
        check_mass_matrix(self, m1_key, "plant.m3")
    }
    fn as_lagrangian(&self) -> Option<&dyn Lagrangian> {
        Some(self)
    }
    fn cascade_form(&self) -> Option<&(dyn CascadeForm + 'static)> {
        Some(self)
    }
    /// [`flex_xdot`]: generic, branch-free code (the solve included) that does not read `t`.
    fn on_lanes(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    /// The same generic code, traced once per model (a parameter sweep's lanes).
    fn on_symbols(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Sym>> {
        Some(self)
    }
}

/// An $n \times n$ matrix of finite entries, symmetric if asked.
fn check_square(key: &str, m: &[Vec<f64>], n: usize, symmetric: bool) -> Result<(), Error> {
    if m.len() != n {
        return Err(Error::Dimension { key: key.into(), expected: n, got: m.len() });
    }
    for (i, row) in m.iter().enumerate() {
        require_vector(&format!("{key}[{i}]"), row, n)?;
    }
    if symmetric {
        for i in 0..n {
            for j in 0..i {
                // exact symmetry is what a user writes; 1e-12 relative forgives a printed rounding
                if (m[i][j] - m[j][i]).abs() > 1e-12 * (m[i][j].abs() + m[j][i].abs()) {
                    return Err(Error::invalid(
                        format!("{key}[{i}][{j}]"),
                        m[i][j],
                        format!("must equal {key}[{j}][{i}] = {} (symmetric)", m[j][i]),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// The 2-link robot of the backstepping paper, section 4 (22)-(23); defaults are Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlexJoint2 {
    pub p1: f64,
    pub p2: f64,
    pub p3: f64,
    /// The link-rotor coupling $m_{1,2}$ of (23).
    pub p4: f64,
    pub p5: f64,
    pub p6: f64,
    /// Gravity: $\Gamma_1 = (0, p_7\cos q_{1,2})$.
    pub p7: f64,
    pub k1: f64,
    pub k2: f64,
}

impl Default for FlexJoint2 {
    fn default() -> Self {
        FlexJoint2 { p1: 1.5, p2: 0.5, p3: 2.0, p4: 0.2, p5: 1.0, p6: 1.0, p7: 50.0, k1: 100.0, k2: 200.0 }
    }
}

impl FlexJoint2 {
    /// Total energy $T + V$ at $x = [q, \dot q]$.
    pub fn energy<S: Scalar>(&self, x: &[S]) -> S {
        EnergiesOf::<S>::kinetic(self, &x[..4], &x[4..8]) + EnergiesOf::<S>::potential(self, &x[..4])
    }
}

impl FlexJointModel for FlexJoint2 {
    fn n(&self) -> usize {
        2
    }
    fn link_inertia<S: Scalar>(&self, q1: &[S], out: &mut [S]) {
        let c = q1[1].cos();
        out[0] = c * c * self.p2 + self.p1;
        out[1] = S::zero();
        out[2] = S::zero();
        out[3] = S::cst(self.p3);
    }
    /// $C_1\dot q_1$ with the printed $C_1$ of section 4, plus $\Gamma_1$.
    fn link_bias<S: Scalar>(&self, q1: &[S], qd1: &[S], out: &mut [S]) {
        let (s, c) = q1[1].sin_cos();
        let s2 = s * c * 2.0; // sin 2 q12
        let c1 = [-(qd1[1] * s2) * (0.5 * self.p2), -(qd1[0] * s2) * (0.5 * self.p2), qd1[0] * s2 * (0.5 * self.p2), S::zero()];
        out[0] = c1[0] * qd1[0] + c1[1] * qd1[1];
        out[1] = c1[2] * qd1[0] + c1[3] * qd1[1] + c * self.p7;
    }
    fn m2_entry(&self, i: usize, j: usize) -> f64 {
        if (i, j) == (0, 1) { self.p4 } else { 0.0 }
    }
    fn m3_entry(&self, i: usize, j: usize) -> f64 {
        match (i, j) {
            (0, 0) => self.p5,
            (1, 1) => self.p6,
            _ => 0.0,
        }
    }
    fn spring(&self, i: usize) -> f64 {
        if i == 0 { self.k1 } else { self.k2 }
    }
    fn motor_friction<S: Scalar>(&self, _qd2: &[S], out: &mut [S]) {
        out[..2].fill(S::zero());
    }
}

/// $T = \frac12\dot q^T M\dot q$ with the printed $M$, $V = p_7\sin q_{1,2} + \frac12\sum k_i(q_{1,i} - q_{2,i})^2$:
/// deriving $N$ from these checks the printed $C_1$ and $\Gamma_1$ against the printed $M_1$.
impl<S: Scalar> EnergiesOf<S> for FlexJoint2 {
    fn kinetic(&self, q: &[S], qd: &[S]) -> S {
        let c = q[1].cos();
        ((c * c * self.p2 + self.p1) * qd[0] * qd[0] + qd[1] * qd[1] * self.p3 + qd[2] * qd[2] * self.p5 + qd[3] * qd[3] * self.p6) * 0.5
            + qd[0] * qd[3] * self.p4
    }
    fn potential(&self, q: &[S]) -> S {
        let (d1, d2) = (q[0] - q[2], q[1] - q[3]);
        q[1].sin() * self.p7 + d1 * d1 * (0.5 * self.k1) + d2 * d2 * (0.5 * self.k2)
    }
    fn input_map(&self, _q: &[S], out: &mut [S]) {
        flex_input_map(2, out);
    }
}

crate::flexible_joint!(FlexJoint2);

#[typetag::serde(name = "flexjoint2")]
impl Plant for FlexJoint2 {
    fn state_names(&self) -> Vec<String> {
        state_names(2)
    }
    fn input_names(&self) -> Vec<String> {
        vec!["tau_1".into(), "tau_2".into()]
    }
    fn validate(&self) -> Result<(), Error> {
        for (key, v) in [
            ("plant.p1", self.p1),
            ("plant.p3", self.p3),
            ("plant.p5", self.p5),
            ("plant.p6", self.p6),
            ("plant.k1", self.k1),
            ("plant.k2", self.k2),
        ] {
            require_positive(key, v)?;
        }
        for (key, v) in [("plant.p2", self.p2), ("plant.p4", self.p4), ("plant.p7", self.p7)] {
            require_finite(key, v)?;
        }
        // M11 = p1 + p2 cos^2 ranges over [min(p1, p1+p2), max(..)]
        if self.p1 + self.p2 <= 0.0 {
            return Err(Error::invalid("plant.p2", self.p2, "M1[0][0] = p1 + p2 cos^2 q12 must stay positive: need p1 + p2 > 0"));
        }
        // M = [[M1, M2], [M2^T, M3]] with M1 = diag(p1 + p2 cos^2 q12, p3), the
        // only coupling M2[0][1] = p4 and M3 = diag(p5, p6): by the Schur complement,
        // M > 0 for every q iff M1 > 0 and p6 - p4^2 / M11 > 0 at the smallest
        // M11 = min(p1, p1 + p2). Exact, where sampling configurations
        // (`check_mass_matrix`, for the n-link arm) could miss a thin failing set,
        // and the check runs once per model of a parameter sweep.
        let m11_min = self.p1.min(self.p1 + self.p2);
        if !(self.p6 * m11_min > self.p4 * self.p4) {
            return Err(Error::invalid(
                "plant.p4",
                self.p4,
                format!(
                    "the inertia matrix [[M1, M2], [M2^T, M3]] is not positive definite at cos^2 q12 = {}: need p4^2 < p6 min(p1, p1 + p2) = {}",
                    if self.p2 < 0.0 { 1 } else { 0 },
                    self.p6 * m11_min
                ),
            ));
        }
        Ok(())
    }
    fn as_lagrangian(&self) -> Option<&dyn Lagrangian> {
        Some(self)
    }
    fn cascade_form(&self) -> Option<&(dyn CascadeForm + 'static)> {
        Some(self)
    }
    /// [`flex_xdot`]: generic, branch-free code (the solve included) that does not read `t`.
    fn on_lanes(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    /// The same generic code, traced once per model (a parameter sweep's lanes).
    fn on_symbols(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Sym>> {
        Some(self)
    }
}

#[cfg(test)]
mod tests;
