//! Mechanical systems in Lagrangian form and their partial-feedback form.
//!
//! A plant that is a mechanical system exposes (through
//! [`Plant::as_lagrangian`](crate::Plant::as_lagrangian)) its mass matrix,
//! bias and input map,
//! $$M(q)\,\ddot q + N(q, \dot q) = B(q)\,\tau, \qquad q \in \mathbb R^{n_q},\ \tau \in \mathbb R^{n_u},$$
//! where $N$ collects Coriolis, centrifugal, gravity, spring and friction
//! forces, together with the split of $q$ into unactuated coordinates $q_1$
//! ($n_1$ of them) and actuated ones $q_2$ ($n_2$). Everything is written once
//! over a generic [`Scalar`] ([`MechanicsOf`]); [`Lagrangian`] is the
//! object-safe umbrella over the closed scalar set.
//!
//! From these, generically for any $n_q$ and scalar:
//! - [`forward_dynamics`]: $\ddot q = M^{-1}(B\tau - N)$, the solve by
//!   [`MechanicsOf::solve_mass`] ($LDL^T$, branch-free, so a plant's field
//!   [`lagrangian_xdot`] runs on [`crate::Batch`] lanes bit for bit like on `f64`);
//! - [`partial_feedback`]: the partial-feedback form of the backstepping paper, (2)-(3):
//!   the torque $\tau(q, \dot q, u)$ under which $\ddot q_2 = u$ and
//!   $\ddot q_1 = J(q)\,u + R(q, \dot q)$.
//!
//! ## The partial-feedback form, derived
//!
//! Write $A = M^{-1}B$ and $b = M^{-1}N$, so $\ddot q = A\tau - b$, and split
//! their rows into unactuated ($A_1, b_1$) and actuated ($A_2, b_2$) ones. With
//! $n_u = n_2$ and $A_2$ invertible, $\ddot q_2 = u$ is solved by
//! $$\tau = A_2^{-1}(u + b_2),\qquad
//! \ddot q_1 = \underbrace{A_1 A_2^{-1}}_{J(q)}\,u + \underbrace{A_1 A_2^{-1} b_2 - b_1}_{R(q,\dot q)}.$$
//! In the collocated case of the backstepping paper's (1), $B = [0;\ \Lambda]$ with
//! $M = \begin{bmatrix} M_1 & M_2 \\ M_2^T & M_3\end{bmatrix}$, the block inverse
//! $[M^{-1}]_{22} = \bar M^{-1}$, $[M^{-1}]_{21} = -\bar M^{-1}M_2^T M_1^{-1}$,
//! $\bar M = M_3 - M_2^T M_1^{-1} M_2$, turns this into
//! $$\Lambda\tau = N_2 - M_2^T M_1^{-1} N_1 + \bar M u \quad (2),\qquad
//! J = -M_1^{-1}M_2,\quad R = -M_1^{-1} N_1 \quad (3),$$
//! exactly as printed (the Schur identity
//! $[M^{-1}]_{11} - [M^{-1}]_{12}[M^{-1}]_{22}^{-1}[M^{-1}]_{21} = M_1^{-1}$ gives $R$).
//! The general route also covers input maps with $B_1 \ne 0$ (the PPR robot's
//! $J^T$), where the printed (2) does not apply.

use crate::error::Error;
use crate::linalg::{solve_in_place, solve_spd_in_place, with_scratch};
use crate::scalar::{Dual64, Jet, Scalar};

/// The split of $q$ into unactuated $q_1$ and actuated $q_2$ coordinates.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Split {
    unactuated: Vec<usize>,
    actuated: Vec<usize>,
}

impl Split {
    /// $q_1$ = the first `n1` coordinates (the papers' order), $q_2$ the rest
    /// (`n1` is capped at `n_q`).
    pub fn first(n1: usize, n_q: usize) -> Split {
        let n1 = n1.min(n_q);
        Split { unactuated: (0..n1).collect(), actuated: (n1..n_q).collect() }
    }

    /// $q_1$ = the coordinates at `indices` (any order, kept as given), $q_2$ the others in increasing order.
    pub fn from_unactuated(indices: &[usize], n_q: usize) -> Result<Split, Error> {
        let mut seen = vec![false; n_q];
        for (k, &i) in indices.iter().enumerate() {
            if i >= n_q {
                return Err(Error::invalid(format!("split.unactuated[{k}]"), i, format!("must be < n_q = {n_q}")));
            }
            if seen[i] {
                return Err(Error::invalid(format!("split.unactuated[{k}]"), i, "listed twice"));
            }
            seen[i] = true;
        }
        Ok(Split { unactuated: indices.to_vec(), actuated: (0..n_q).filter(|&i| !seen[i]).collect() })
    }

    pub fn unactuated(&self) -> &[usize] {
        &self.unactuated
    }
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
    }
    pub fn n1(&self) -> usize {
        self.unactuated.len()
    }
    pub fn n2(&self) -> usize {
        self.actuated.len()
    }
    pub fn n_q(&self) -> usize {
        self.n1() + self.n2()
    }
}

/// Dimensions of a mechanical system and its actuation split.
pub trait MechanicalDims {
    /// Number of generalized coordinates $n_q$.
    fn n_q(&self) -> usize;
    /// Number of inputs $n_u$ (columns of $B$).
    fn n_u(&self) -> usize;
    /// Which coordinates are unactuated ($q_1$) and actuated ($q_2$).
    fn split(&self) -> Split;
}

/// $M(q)\ddot q + N(q, \dot q) = B(q)\tau$ over one scalar type.
///
/// Matrices are row-major slices: `mass_matrix` writes $n_q \times n_q$,
/// `input_map` $n_q \times n_u$.
pub trait MechanicsOf<S: Scalar>: MechanicalDims {
    /// The symmetric positive definite mass matrix $M(q)$.
    fn mass_matrix(&self, q: &[S], out: &mut [S]);
    /// The bias $N(q, \dot q)$: Coriolis and centrifugal, gravity, springs, friction.
    fn bias(&self, q: &[S], qd: &[S], out: &mut [S]);
    /// The input map $B(q)$: generalized forces are $B(q)\tau$.
    fn input_map(&self, q: &[S], out: &mut [S]);
    /// Solves $M(q)\,X = C$ in place for the $k$ columns of row-major $C$
    /// ($n_q \times k$). Default: [`mass_matrix`](MechanicsOf::mass_matrix),
    /// then $LDL^T$ ([`crate::linalg::solve_spd_in_place`]; stack scratch for
    /// $n_q \le 8$). An override exploits structure (constant blocks, known
    /// sparsity) and must stay free of branches on values, so the plant runs
    /// on lanes; where $M$ is not positive definite the result must be
    /// non-finite (the guarded pivots of [`crate::linalg`] do that).
    fn solve_mass(&self, q: &[S], c: &mut [S], k: usize) {
        let n = self.n_q();
        with_scratch(n * n, |m| {
            self.mass_matrix(q, m);
            solve_spd_in_place(m, &mut c[..n * k], k);
        });
    }
}

/// The object-safe umbrella over the closed scalar set, reached from a plant
/// by [`Plant::as_lagrangian`](crate::Plant::as_lagrangian). Implemented for
/// every type with the three [`MechanicsOf`] (usually one generic impl).
pub trait Lagrangian: MechanicsOf<f64> + MechanicsOf<Dual64> + MechanicsOf<Jet> + Send + Sync {}

impl<T: MechanicsOf<f64> + MechanicsOf<Dual64> + MechanicsOf<Jet> + Send + Sync> Lagrangian for T {}

/// $y = A x$ for row-major $A$ ($r \times c$).
fn mat_vec<S: Scalar>(a: &[S], x: &[S], rows: usize, out: &mut [S]) {
    let c = x.len();
    for i in 0..rows {
        let mut s = S::zero();
        for j in 0..c {
            s += a[i * c + j] * x[j];
        }
        out[i] = s;
    }
}

/// Solves $A X = C$ for the columns of row-major $C$ ($n \times k$), in place.
fn solve_columns<S: Scalar>(a: &[S], n: usize, c: &mut [S], k: usize) -> bool {
    let mut col = vec![S::zero(); n];
    for j in 0..k {
        for i in 0..n {
            col[i] = c[i * k + j];
        }
        let mut lu = a.to_vec();
        if !solve_in_place(&mut lu, &mut col) {
            return false;
        }
        for i in 0..n {
            c[i * k + j] = col[i];
        }
    }
    true
}

/// Generalized accelerations $\ddot q = M^{-1}(q)\,(B(q)\tau - N(q,\dot q))$.
/// Returns whether they are finite (on the value part): `false` where $M$ is
/// not positive definite at $q$ (they are then non-finite) or the arguments
/// are not finite. The check reads values; [`lagrangian_xdot`] does not.
pub fn forward_dynamics<S: Scalar, L: MechanicsOf<S> + ?Sized>(l: &L, q: &[S], qd: &[S], tau: &[S], qdd: &mut [S]) -> bool {
    accelerations(l, q, qd, tau, qdd);
    qdd.iter().all(|v| v.re().is_finite())
}

/// $\ddot q = M^{-1}(B\tau - N)$ without a value read or a heap allocation
/// for $n_q (n_u + 1) \le 64$: non-finite where $M$ is not positive definite.
fn accelerations<S: Scalar, L: MechanicsOf<S> + ?Sized>(l: &L, q: &[S], qd: &[S], tau: &[S], qdd: &mut [S]) {
    let (n, m) = (l.n_q(), l.n_u());
    with_scratch(n * m + n, |buf| {
        let (b, bias) = buf.split_at_mut(n * m);
        l.input_map(q, b);
        l.bias(q, qd, bias);
        mat_vec(b, tau, n, qdd);
        for i in 0..n {
            qdd[i] -= bias[i];
        }
    });
    l.solve_mass(q, qdd, 1);
}

/// The state-space field of a mechanical plant, $x = [q, \dot q]$:
/// $\dot x = [\dot q,\ M^{-1}(B u - N)]$. Branch-free (it runs on lanes when
/// the plant's terms do); the accelerations are non-finite where $M$ is not
/// positive definite, so the simulator reports a non-finite outcome.
pub fn lagrangian_xdot<S: Scalar, L: MechanicsOf<S> + ?Sized>(l: &L, x: &[S], u: &[S], out: &mut [S]) {
    let n = l.n_q();
    let (q, qd) = x.split_at(n);
    out[..n].copy_from_slice(&qd[..n]);
    accelerations(l, q, &qd[..n], u, &mut out[n..2 * n]);
}

/// The partial-feedback form of the backstepping paper's (2)-(3) at one state $(q, \dot q)$:
/// $\tau = \tau_0 + T u$ gives $\ddot q_2 = u$ and $\ddot q_1 = J u + R$.
#[derive(Debug, Clone, PartialEq)]
pub struct PartialFeedback<S> {
    pub n1: usize,
    pub n2: usize,
    /// $J(q)$, $n_1 \times n_2$ row-major.
    pub j: Vec<S>,
    /// $R(q, \dot q)$, length $n_1$.
    pub r: Vec<S>,
    /// $T = A_2^{-1}$, $n_u \times n_2$ row-major (in the collocated case $\Lambda^{-1}\bar M$).
    pub tau_gain: Vec<S>,
    /// $\tau_0 = A_2^{-1} b_2$ (collocated: $\Lambda^{-1}(N_2 - M_2^T M_1^{-1} N_1)$).
    pub tau_offset: Vec<S>,
}

impl<S: Scalar> PartialFeedback<S> {
    /// The torque $\tau = \tau_0 + T u$ that makes $\ddot q_2 = u$.
    pub fn torque(&self, u: &[S], tau: &mut [S]) {
        mat_vec(&self.tau_gain, u, self.tau_offset.len(), tau);
        for (t, o) in tau.iter_mut().zip(&self.tau_offset) {
            *t += *o;
        }
    }

    /// $\ddot q_1 = J u + R$, (3).
    pub fn unactuated_acceleration(&self, u: &[S], out: &mut [S]) {
        mat_vec(&self.j, u, self.n1, out);
        for (o, r) in out.iter_mut().zip(&self.r) {
            *o += *r;
        }
    }
}

/// Why the partial-feedback form is unavailable.
fn not_applicable(what: String) -> Error {
    Error::NotApplicable(what)
}

/// The partial-feedback form (the backstepping paper's (2)-(3)) at $(q, \dot q)$, by the
/// general route of the module docs. Errors: the number of inputs differs
/// from the number of actuated coordinates, or $M$ or $A_2 = [M^{-1}B]_2$ is
/// singular at this state.
pub fn partial_feedback<S: Scalar, L: MechanicsOf<S> + ?Sized>(l: &L, q: &[S], qd: &[S]) -> Result<PartialFeedback<S>, Error> {
    let (n, m) = (l.n_q(), l.n_u());
    let split = l.split();
    let (n1, n2) = (split.n1(), split.n2());
    if m != n2 || split.n_q() != n {
        return Err(not_applicable(format!("the partial-feedback form needs as many inputs ({m}) as actuated coordinates ({n2} of {n})")));
    }
    // [A | b] = M^{-1} [B | N], solved together: n x (m + 1).
    let mut ab = vec![S::zero(); n * (m + 1)];
    let mut b = vec![S::zero(); n * m];
    let mut bias = vec![S::zero(); n];
    l.input_map(q, &mut b);
    l.bias(q, qd, &mut bias);
    for i in 0..n {
        ab[i * (m + 1)..i * (m + 1) + m].copy_from_slice(&b[i * m..(i + 1) * m]);
        ab[i * (m + 1) + m] = bias[i];
    }
    l.solve_mass(q, &mut ab, m + 1);
    // The columns of A depend on M and B only: non-finite there means M is
    // not positive definite at q (or q is not finite).
    let a_cols_finite = (0..n).all(|i| ab[i * (m + 1)..i * (m + 1) + m].iter().all(|v| v.re().is_finite()));
    if !a_cols_finite {
        return Err(not_applicable("the mass matrix is not positive definite at this state".into()));
    }
    let row = |i: usize| &ab[i * (m + 1)..(i + 1) * (m + 1)];
    // A2 and [I | b2]: T = A2^{-1}, c = A2^{-1} b2.
    let mut a2 = vec![S::zero(); n2 * m];
    let mut rhs = vec![S::zero(); n2 * (n2 + 1)];
    for (r, &i) in split.actuated().iter().enumerate() {
        a2[r * m..(r + 1) * m].copy_from_slice(&row(i)[..m]);
        rhs[r * (n2 + 1) + r] = S::one();
        rhs[r * (n2 + 1) + n2] = row(i)[m];
    }
    if !solve_columns(&a2, n2, &mut rhs, n2 + 1) {
        return Err(not_applicable(
            "the actuated accelerations do not depend invertibly on the inputs here ([M^-1 B]_2 is singular)".into(),
        ));
    }
    let mut tau_gain = vec![S::zero(); m * n2];
    let mut tau_offset = vec![S::zero(); m];
    for i in 0..m {
        tau_gain[i * n2..(i + 1) * n2].copy_from_slice(&rhs[i * (n2 + 1)..i * (n2 + 1) + n2]);
        tau_offset[i] = rhs[i * (n2 + 1) + n2];
    }
    let mut j = vec![S::zero(); n1 * n2];
    let mut r = vec![S::zero(); n1];
    for (k, &i) in split.unactuated().iter().enumerate() {
        let a1 = &row(i)[..m];
        for c in 0..n2 {
            let mut s = S::zero();
            for t in 0..m {
                s += a1[t] * tau_gain[t * n2 + c];
            }
            j[k * n2 + c] = s;
        }
        let mut s = -row(i)[m];
        for t in 0..m {
            s += a1[t] * tau_offset[t];
        }
        r[k] = s;
    }
    Ok(PartialFeedback { n1, n2, j, r, tau_gain, tau_offset })
}

/// $J(q)$ of (3), $n_1 \times n_2$ row-major (it does not depend on $\dot q$).
pub fn coupling_j<S: Scalar, L: MechanicsOf<S> + ?Sized>(l: &L, q: &[S]) -> Result<Vec<S>, Error> {
    let zero = vec![S::zero(); l.n_q()];
    Ok(partial_feedback(l, q, &zero)?.j)
}

/// Whether the symmetric row-major $n \times n$ matrix `a` is positive
/// definite (a Cholesky factorization succeeds with pivots above
/// `rel_tol` times the largest diagonal entry).
pub fn is_positive_definite(a: &[f64], n: usize, rel_tol: f64) -> bool {
    if a.len() != n * n || a.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let scale = (0..n).map(|i| a[i * n + i].abs()).fold(0.0, f64::max);
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if !(s > rel_tol * scale) {
                    return false;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cart (unactuated, spring k, damping c) carrying a pendulum driven at
    /// its pivot (actuated): small enough to write the partial-feedback form
    /// by hand. $M = [[m_c + m, m l \cos\theta],[m l\cos\theta, m l^2]]$.
    struct CartPendulum;
    const MC: f64 = 2.0;
    const MP: f64 = 0.5;
    const LEN: f64 = 0.8;
    impl MechanicalDims for CartPendulum {
        fn n_q(&self) -> usize {
            2
        }
        fn n_u(&self) -> usize {
            1
        }
        fn split(&self) -> Split {
            Split::first(1, 2)
        }
    }
    impl<S: Scalar> MechanicsOf<S> for CartPendulum {
        fn mass_matrix(&self, q: &[S], out: &mut [S]) {
            let c = q[1].cos() * (MP * LEN);
            out.copy_from_slice(&[S::cst(MC + MP), c, c, S::cst(MP * LEN * LEN)]);
        }
        fn bias(&self, q: &[S], qd: &[S], out: &mut [S]) {
            let s = q[1].sin();
            out[0] = -(s * qd[1] * qd[1]) * (MP * LEN) + q[0] * 3.0 + qd[0] * 0.2;
            out[1] = s * (MP * 9.81 * LEN);
        }
        fn input_map(&self, _q: &[S], out: &mut [S]) {
            out[0] = S::zero();
            out[1] = S::one();
        }
    }

    /// The general route against (2)-(3) written out for 1 + 1 coordinates:
    /// $J = -M_{12}/M_{11}$, $R = -N_1/M_{11}$, $\tau = N_2 - M_{12} N_1/M_{11} + \bar M u$.
    #[test]
    fn general_route_matches_printed_2_and_3_on_a_cart_pendulum() {
        let q = [0.3, -0.9];
        let qd = [0.7, 1.4];
        let pf = partial_feedback(&CartPendulum, &q, &qd).unwrap();
        let (mut m, mut n) = ([0.0; 4], [0.0; 2]);
        CartPendulum.mass_matrix(&q, &mut m);
        CartPendulum.bias(&q, &qd, &mut n);
        let mbar = m[3] - m[1] * m[1] / m[0];
        // few roundings on O(1) numbers
        assert!((pf.j[0] + m[1] / m[0]).abs() < 1e-14);
        assert!((pf.r[0] + n[0] / m[0]).abs() < 1e-14);
        assert!((pf.tau_gain[0] - mbar).abs() < 1e-14);
        assert!((pf.tau_offset[0] - (n[1] - m[1] * n[0] / m[0])).abs() < 1e-14);
        // and the forward dynamics under that torque give q2'' = u, q1'' = J u + R
        let u = [-1.7];
        let mut tau = [0.0];
        pf.torque(&u, &mut tau);
        let mut qdd = [0.0; 2];
        assert!(forward_dynamics(&CartPendulum, &q, &qd, &tau, &mut qdd));
        let mut q1dd = [0.0];
        pf.unactuated_acceleration(&u, &mut q1dd);
        assert!((qdd[1] - u[0]).abs() < 1e-13);
        assert!((qdd[0] - q1dd[0]).abs() < 1e-13);
    }

    /// The same computation on duals: the derivative of J(q) along q matches a
    /// central difference (h = 1e-6: O(h^2) truncation, ~1e-10 rounding).
    #[test]
    fn partial_feedback_differentiates_on_duals() {
        let q = [Dual64::new(0.3, 0.0), Dual64::new(-0.9, 1.0)];
        let j = coupling_j(&CartPendulum, &q).unwrap()[0];
        let h = 1e-6;
        let f = |t: f64| coupling_j(&CartPendulum, &[0.3, t]).unwrap()[0];
        let fd = (f(-0.9 + h) - f(-0.9 - h)) / (2.0 * h);
        assert!((j.eps - fd).abs() < 1e-8, "{} vs {fd}", j.eps);
    }

    #[test]
    fn mismatched_inputs_and_bad_splits_are_errors() {
        struct TwoInputs;
        impl MechanicalDims for TwoInputs {
            fn n_q(&self) -> usize {
                2
            }
            fn n_u(&self) -> usize {
                2
            }
            fn split(&self) -> Split {
                Split::first(1, 2)
            }
        }
        impl<S: Scalar> MechanicsOf<S> for TwoInputs {
            fn mass_matrix(&self, _q: &[S], out: &mut [S]) {
                out.copy_from_slice(&[S::one(), S::zero(), S::zero(), S::one()]);
            }
            fn bias(&self, _q: &[S], _qd: &[S], out: &mut [S]) {
                out.fill(S::zero());
            }
            fn input_map(&self, _q: &[S], out: &mut [S]) {
                out.fill(S::one());
            }
        }
        assert!(matches!(partial_feedback(&TwoInputs, &[0.0, 0.0], &[0.0, 0.0]), Err(Error::NotApplicable(_))));
        assert_eq!(Split::first(3, 2).n1(), 2);
        assert!(Split::from_unactuated(&[0, 0], 3).is_err());
        assert!(Split::from_unactuated(&[5], 3).is_err());
        let s = Split::from_unactuated(&[2, 0], 4).unwrap();
        assert_eq!((s.unactuated(), s.actuated()), (&[2, 0][..], &[1, 3][..]));
    }

    #[test]
    fn positive_definiteness_by_cholesky() {
        assert!(is_positive_definite(&[2.0, 1.0, 1.0, 2.0], 2, 1e-12));
        assert!(!is_positive_definite(&[1.0, 2.0, 2.0, 1.0], 2, 1e-12));
        assert!(!is_positive_definite(&[1.0, f64::NAN, 0.0, 1.0], 2, 1e-12));
    }
}
