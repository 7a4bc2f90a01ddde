//! A mechanical plant given by its Lagrangian alone.
//!
//! The user writes, generically over the scalar ([`EnergiesOf`]), the kinetic
//! energy $T(q, \dot q)$, the potential $V(q)$, the dissipative forces
//! $F(q, \dot q)$ (on the left, as the papers write friction) and the input
//! map $B(q)$. [`LagrangianPlant`] derives the mass matrix and the bias of
//! the Euler–Lagrange equations
//! $$\frac{d}{dt}\frac{\partial T}{\partial \dot q} - \frac{\partial T}{\partial q}
//! + \frac{\partial V}{\partial q} + F = B\tau \iff M(q)\ddot q + N(q,\dot q) = B\tau$$
//!   by automatic differentiation: on `f64` and [`Dual64`] states with the
//!   closed scalar set only (Taylor [`Jet`]s evaluated at `f64` points, no
//!   nested scalar), on [`Jet`] states with [`DualJet`]s (see the last section):
//!   $$M = \frac{\partial^2 T}{\partial \dot q^2},\qquad N_i = \frac{\partial^2 T}{\partial \dot q_i\,\partial q}\,\dot q
//! - \frac{\partial T}{\partial q_i} + \frac{\partial V}{\partial q_i} + F_i,$$
//!   since $\frac{d}{dt}\frac{\partial T}{\partial \dot q_i} = M_{i\cdot}\ddot q
//! + \frac{\partial^2 T}{\partial \dot q_i\,\partial q}\dot q$.
//!
//! ## How the derivatives come from univariate jets
//!
//! With $z = (q, \dot q)$ and a direction $d$, the jet $T(z + t d)$ has
//! coefficients $c_k(d) = \frac{1}{k!} D^kT(z)[d, \dots, d]$, homogeneous of
//! degree $k$ in $d$. Mixed derivatives follow by polarization:
//! $$D^2T[a, b] = \tfrac12\big(c_2(a + b) - c_2(a - b)\big),\qquad
//! D^3T[a, b, c] = \tfrac14 \sum_{\epsilon_2, \epsilon_3 = \pm 1} \epsilon_2\epsilon_3\,
//! c_3(a + \epsilon_2 b + \epsilon_3 c).$$
//! With $P_i = (0, e_i)$, $Q_i = (e_i, 0)$ and $W = (\dot q, 0)$:
//! - $M_{ij} = D^2T[P_i, P_j]$ (on the diagonal $2c_2(P_i)$): second
//!   directional derivatives of order-2 jets along $\dot q + t v$;
//! - $\frac{\partial^2 T}{\partial \dot q_i\partial q}\dot q = D^2T[W, P_i]$,
//!   the total time derivative of the momentum $\partial T/\partial \dot q_i$
//!   along the motion $q(t) = q + \dot q\,t$ at constant velocity: the jets
//!   $T(q + t\dot q,\ \dot q \pm t e_i)$ give it as $\frac12(c_2^+ - c_2^-)$;
//! - $\partial T/\partial q_i = c_1(Q_i)$, $\partial V/\partial q_i$ likewise.
//!
//! On [`Dual64`] states $z + \varepsilon w$ each of these is extended by its
//! exact derivative along $w$, one order higher: e.g.
//! $M_{ij} + \varepsilon D^3T[P_i, P_j, w]$, and for the momentum term
//! $D^3T[W, P_i, w] + D^2T[(\dot q_w, 0), P_i]$ (the direction $W$ moves with
//! the state).
//!
//! ## On jets: polarization in $\dot q$, a dual over jets in $q$
//!
//! On [`Jet`] states (the Lie-derivative engine's scalar, up to order 16) the
//! point itself is a series in $t$, and every coefficient must be exact. The
//! route above would need derivatives of $T$ of unbounded mixed order;
//! instead this path uses that **$T$ is a quadratic form in $\dot q$**,
//! $T = \frac12\dot q^T M(q)\dot q$, as it is for every mechanical system
//! (scleronomic coordinates: no term linear in $\dot q$, none free of it).
//! Then, with $\partial T/\partial\dot q = M\dot q$ and
//! $\frac{d}{dt}M_{ij}(q) = DM_{ij}(q)[\dot q]$,
//! $$\frac{d}{dt}\frac{\partial T}{\partial \dot q_i} = (M\ddot q)_i + \sum_j DM_{ij}[\dot q]\,\dot q_j,
//! \qquad \frac{\partial T}{\partial q_i} = \tfrac12\,\dot q^T\,\frac{\partial M}{\partial q_i}\,\dot q,$$
//! so the Euler–Lagrange equations give
//! $$N_i = \sum_j DM_{ij}[\dot q]\,\dot q_j - \tfrac12\,\dot q^T\frac{\partial M}{\partial q_i}\dot q
//! + \frac{\partial V}{\partial q_i} + F_i$$
//!   (the Christoffel form $\sum_{jk}(\partial_k M_{ij} - \frac12\partial_i M_{jk})\dot q_j\dot q_k$).
//!   Each piece is evaluated exactly at the jet-valued point:
//! - $M$ by polarization, no derivative at all:
//!   $M_{ii} = 2T(q, e_i)$, $M_{ij} = T(q, e_i + e_j) - T(q, e_i) - T(q, e_j)$
//!   ($n(n+1)/2$ jet evaluations of $T$);
//! - $DM[\dot q]$ by the same polarization on [`DualJet`]s
//!   $q + \varepsilon\dot q$: the eps parts are $DM_{ij}(q)[\dot q]$ (the
//!   polarization is linear in $T$, so it commutes with the derivative); the
//!   contraction with $\dot q$ is then jet arithmetic, as in a hand-written $N$;
//! - $\partial T/\partial q_i$ and $\partial V/\partial q_i$ as the eps parts of
//!   $T(q + \varepsilon e_i, \dot q)$ and $V(q + \varepsilon e_i)$;
//! - $F$ and $B$ directly on jets (user code, generic).
//!
//! A [`DualJet`] carries a jet-valued point and a jet-valued tangent, so each
//! coefficient is exact to the jets' full length: a Lie derivative of any
//! order up to [`nrfl_core::lie::MAX_ORDER`] through a plant given by its
//! energies alone equals the one through hand-written $M$ and $N$ up to
//! rounding (the flexible-joint tests: $M$, $N$ on order-16 jets within
//! 1e-11 of each order's scale, closed-loop Lie derivatives to order 16
//! within 1e-10; the PPR test likewise). The price is $n(n+1)/2$ evaluations
//! of $T$ on jets per mass matrix and $n(n+1)/2 + n$ of $T$ plus $n$ of $V$
//! on [`DualJet`]s (each product three jet products) per bias; write $M$ and
//! $N$ by hand ([`MechanicsOf`]) where speed matters.
//!
//! The quadratic form is an assumption on the user's $T$, not checked: a
//! term linear in $\dot q$ (a moving frame) or free of it would make the jet
//! path wrong. The `f64` and [`Dual64`] paths make the same assumption for
//! $M$ (they evaluate it at $\dot q = 0$), not for $N$.

use nrfl_core::mechanics::{MechanicalDims, MechanicsOf, Split, lagrangian_xdot};
use nrfl_core::{Dims, Dual64, DualJet, Dynamics, Jet, Scalar};

/// Energies and forces of a mechanical system over one scalar type.
pub trait EnergiesOf<S: Scalar> {
    /// Kinetic energy $T(q, \dot q)$.
    fn kinetic(&self, q: &[S], qd: &[S]) -> S;
    /// Potential energy $V(q)$ (gravity, springs).
    fn potential(&self, q: &[S]) -> S;
    /// Dissipative generalized forces $F(q, \dot q)$ on the left-hand side
    /// (viscous friction $F = D\dot q$). Default: none.
    fn friction(&self, _q: &[S], _qd: &[S], out: &mut [S]) {
        out.fill(S::zero());
    }
    /// Input map $B(q)$, $n_q \times n_u$ row-major.
    fn input_map(&self, q: &[S], out: &mut [S]);
}

/// The umbrella a user implements (usually with one generic
/// `impl<S: Scalar> EnergiesOf<S>` plus [`MechanicalDims`]).
///
/// [`DualJet`] (a dual over jets) is what the exact [`Jet`] path differentiates on.
pub trait Energies: MechanicalDims + EnergiesOf<f64> + EnergiesOf<Dual64> + EnergiesOf<Jet> + EnergiesOf<DualJet> + Send + Sync {}

impl<T: MechanicalDims + EnergiesOf<f64> + EnergiesOf<Dual64> + EnergiesOf<Jet> + EnergiesOf<DualJet> + Send + Sync> Energies for T {}

/// A mechanical plant whose $M$ and $N$ are derived from its energies.
///
/// It is a [`Lagrangian`](nrfl_core::mechanics::Lagrangian) and has
/// [`Dims`]/[`Dynamics`] for the three scalars (state $[q, \dot q]$). To use
/// it from scenario files, wrap it in a serde struct that implements
/// [`Plant`](nrfl_core::Plant) by delegation.
#[derive(Debug, Clone, PartialEq)]
pub struct LagrangianPlant<E>(pub E);

/// Which energy a jet evaluation differentiates.
#[derive(Clone, Copy)]
enum Which {
    Kinetic,
    Potential,
}

impl<E: Energies> LagrangianPlant<E> {
    fn n(&self) -> usize {
        self.0.n_q()
    }

    /// $c_k(d)$: coefficient $k$ of $t \mapsto$ energy$(z + t d)$, with
    /// $z = (q, \dot q)$ (only $q$ for the potential).
    fn coeff(&self, which: Which, z: &[f64], d: &[f64], k: usize) -> f64 {
        let n = self.n();
        let len = k + 1;
        let jz: Vec<Jet> = z
            .iter()
            .zip(d)
            .map(|(&z, &d)| {
                let mut j = Jet::variable(z, len) * d;
                j.set_coeff(0, z);
                j
            })
            .collect();
        let e = match which {
            Which::Kinetic => EnergiesOf::<Jet>::kinetic(&self.0, &jz[..n], &jz[n..2 * n]),
            Which::Potential => EnergiesOf::<Jet>::potential(&self.0, &jz[..n]),
        };
        e.coeff(k)
    }

    /// $D^2E[a, b]$ by polarization of order-2 jets.
    fn d2(&self, which: Which, z: &[f64], a: &[f64], b: &[f64]) -> f64 {
        let plus: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + y).collect();
        let minus: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
        0.5 * (self.coeff(which, z, &plus, 2) - self.coeff(which, z, &minus, 2))
    }

    /// $D^3E[a, b, c]$ by polarization of order-3 jets.
    fn d3(&self, which: Which, z: &[f64], a: &[f64], b: &[f64], c: &[f64]) -> f64 {
        let mut s = 0.0;
        for (e2, e3) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let d: Vec<f64> = (0..a.len()).map(|i| a[i] + e2 * b[i] + e3 * c[i]).collect();
            s += e2 * e3 * self.coeff(which, z, &d, 3);
        }
        0.25 * s
    }

    fn unit(len: usize, i: usize) -> Vec<f64> {
        let mut e = vec![0.0; len];
        e[i] = 1.0;
        e
    }

    /// $M(q)$ at an f64 point, and its derivative along $w_q$ if given.
    fn mass_parts(&self, q: &[f64], wq: Option<&[f64]>, out_val: &mut [f64], out_eps: &mut [f64]) {
        let n = self.n();
        let mut z = q.to_vec();
        // M(q) takes no velocity: T must be quadratic in qd (as T = qd^T M(q) qd / 2 is), so evaluate at qd = 0.
        z.extend(std::iter::repeat_n(0.0, n));
        let w: Option<Vec<f64>> = wq.map(|wq| {
            let mut w = wq.to_vec();
            w.extend(std::iter::repeat_n(0.0, n));
            w
        });
        for i in 0..n {
            let pi = Self::unit(2 * n, n + i);
            for j in i..n {
                let pj = Self::unit(2 * n, n + j);
                let v = if i == j { 2.0 * self.coeff(Which::Kinetic, &z, &pi, 2) } else { self.d2(Which::Kinetic, &z, &pi, &pj) };
                out_val[i * n + j] = v;
                out_val[j * n + i] = v;
                if let Some(w) = &w {
                    let e = self.d3(Which::Kinetic, &z, &pi, &pj, w);
                    out_eps[i * n + j] = e;
                    out_eps[j * n + i] = e;
                }
            }
        }
    }

    /// The conservative part of the bias, $N_i - F_i$, at an f64 point, and its
    /// derivative along $(w_q, w_{\dot q})$ if given.
    fn bias_parts(&self, q: &[f64], qd: &[f64], w: Option<(&[f64], &[f64])>, out_val: &mut [f64], out_eps: &mut [f64]) {
        let n = self.n();
        let z: Vec<f64> = q.iter().chain(qd).copied().collect();
        let mut wdir: Vec<f64> = qd.to_vec(); // W = (qd, 0)
        wdir.extend(std::iter::repeat_n(0.0, n));
        let wz: Option<Vec<f64>> = w.map(|(wq, wqd)| wq.iter().chain(wqd).copied().collect());
        for i in 0..n {
            let pi = Self::unit(2 * n, n + i);
            let qi = Self::unit(2 * n, i);
            let ei = Self::unit(n, i);
            let momentum_rate = self.d2(Which::Kinetic, &z, &wdir, &pi);
            let dt_dq = self.coeff(Which::Kinetic, &z, &qi, 1);
            let dv_dq = self.coeff(Which::Potential, q, &ei, 1);
            out_val[i] = momentum_rate - dt_dq + dv_dq;
            if let (Some(wz), Some((wq, wqd))) = (&wz, w) {
                let mut wmove: Vec<f64> = wqd.to_vec(); // how W moves: (w_qd, 0)
                wmove.extend(std::iter::repeat_n(0.0, n));
                out_eps[i] = self.d3(Which::Kinetic, &z, &wdir, &pi, wz) + self.d2(Which::Kinetic, &z, &wmove, &pi)
                    - self.d2(Which::Kinetic, &z, &qi, wz)
                    + self.d2(Which::Potential, q, &ei, wq);
            }
        }
    }
}

impl<E: Energies> MechanicalDims for LagrangianPlant<E> {
    fn n_q(&self) -> usize {
        self.0.n_q()
    }
    fn n_u(&self) -> usize {
        self.0.n_u()
    }
    fn split(&self) -> Split {
        self.0.split()
    }
}

impl<E: Energies> MechanicsOf<f64> for LagrangianPlant<E> {
    fn mass_matrix(&self, q: &[f64], out: &mut [f64]) {
        self.mass_parts(q, None, out, &mut []);
    }
    fn bias(&self, q: &[f64], qd: &[f64], out: &mut [f64]) {
        self.bias_parts(q, qd, None, out, &mut []);
        let mut f = vec![0.0; self.n()];
        EnergiesOf::<f64>::friction(&self.0, q, qd, &mut f);
        for (o, f) in out.iter_mut().zip(&f) {
            *o += *f;
        }
    }
    fn input_map(&self, q: &[f64], out: &mut [f64]) {
        EnergiesOf::<f64>::input_map(&self.0, q, out);
    }
}

impl<E: Energies> MechanicsOf<Dual64> for LagrangianPlant<E> {
    fn mass_matrix(&self, q: &[Dual64], out: &mut [Dual64]) {
        let n = self.n();
        let (re, eps): (Vec<f64>, Vec<f64>) = q.iter().map(|d| (d.re, d.eps)).unzip();
        let (mut v, mut e) = (vec![0.0; n * n], vec![0.0; n * n]);
        self.mass_parts(&re, Some(&eps), &mut v, &mut e);
        for k in 0..n * n {
            out[k] = Dual64::new(v[k], e[k]);
        }
    }
    fn bias(&self, q: &[Dual64], qd: &[Dual64], out: &mut [Dual64]) {
        let n = self.n();
        let (qr, qe): (Vec<f64>, Vec<f64>) = q.iter().map(|d| (d.re, d.eps)).unzip();
        let (vr, ve): (Vec<f64>, Vec<f64>) = qd.iter().map(|d| (d.re, d.eps)).unzip();
        let (mut v, mut e) = (vec![0.0; n], vec![0.0; n]);
        self.bias_parts(&qr, &vr, Some((&qe, &ve)), &mut v, &mut e);
        EnergiesOf::<Dual64>::friction(&self.0, q, qd, out);
        for i in 0..n {
            out[i] += Dual64::new(v[i], e[i]);
        }
    }
    fn input_map(&self, q: &[Dual64], out: &mut [Dual64]) {
        EnergiesOf::<Dual64>::input_map(&self.0, q, out);
    }
}

/// $M(q)$ by polarization of $T$ in $\dot q$ (exact for $T$ quadratic in
/// $\dot q$): $M_{ii} = 2T(q, e_i)$, $M_{ij} = T(q, e_i + e_j) - T(q, e_i) - T(q, e_j)$.
fn polarized_mass<S: Scalar, E: EnergiesOf<S> + ?Sized>(e: &E, q: &[S], n: usize, out: &mut [S]) {
    let mut v = vec![S::zero(); n];
    let mut t_ii = vec![S::zero(); n];
    for i in 0..n {
        v[i] = S::one();
        t_ii[i] = e.kinetic(q, &v);
        out[i * n + i] = t_ii[i] * 2.0;
        v[i] = S::zero();
    }
    for i in 0..n {
        for j in i + 1..n {
            v[i] = S::one();
            v[j] = S::one();
            let m = e.kinetic(q, &v) - t_ii[i] - t_ii[j];
            out[i * n + j] = m;
            out[j * n + i] = m;
            v[i] = S::zero();
            v[j] = S::zero();
        }
    }
}

/// Exact at every jet order (see the module doc): assumes $T$ quadratic in $\dot q$.
impl<E: Energies> MechanicsOf<Jet> for LagrangianPlant<E> {
    fn mass_matrix(&self, q: &[Jet], out: &mut [Jet]) {
        polarized_mass::<Jet, E>(&self.0, q, self.n(), out);
    }

    /// $N_i = \sum_j DM_{ij}[\dot q]\dot q_j - \partial T/\partial q_i + \partial V/\partial q_i + F_i$.
    fn bias(&self, q: &[Jet], qd: &[Jet], out: &mut [Jet]) {
        let n = self.n();
        let zero = Jet::constant(0.0);
        // DM[qd] as the eps parts of M at q + eps qd
        let moving: Vec<DualJet> = q.iter().zip(qd).map(|(&q, &v)| DualJet::new(q, v)).collect();
        let mut m = vec![DualJet::cst(0.0); n * n];
        polarized_mass::<DualJet, E>(&self.0, &moving, n, &mut m);
        // dT/dq_i, dV/dq_i: eps parts at q + eps e_i
        let mut qe: Vec<DualJet> = q.iter().map(|&q| DualJet::from_re(q)).collect();
        let vd: Vec<DualJet> = qd.iter().map(|&v| DualJet::from_re(v)).collect();
        EnergiesOf::<Jet>::friction(&self.0, q, qd, out);
        for i in 0..n {
            let mut c = zero;
            for j in 0..n {
                c += m[i * n + j].eps * qd[j];
            }
            qe[i].eps = Jet::constant(1.0);
            let dt = EnergiesOf::<DualJet>::kinetic(&self.0, &qe, &vd).eps;
            let dv = EnergiesOf::<DualJet>::potential(&self.0, &qe).eps;
            qe[i].eps = zero;
            out[i] += c - dt + dv;
        }
    }

    fn input_map(&self, q: &[Jet], out: &mut [Jet]) {
        // B is user code, generic: exact at every order.
        EnergiesOf::<Jet>::input_map(&self.0, q, out);
    }
}

impl<E: Energies> Dims for LagrangianPlant<E> {
    fn n_states(&self) -> usize {
        2 * self.0.n_q()
    }
    fn n_inputs(&self) -> usize {
        self.0.n_u()
    }
}

impl<S: Scalar, E: Energies> Dynamics<S> for LagrangianPlant<E>
where
    LagrangianPlant<E>: MechanicsOf<S>,
{
    fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
        lagrangian_xdot(self, x, u, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrfl_core::mechanics::forward_dynamics;

    /// A point mass on a vertical spring-pendulum (polar coordinates r, theta),
    /// whose M and N are known in closed form:
    /// $T = \frac m2(\dot r^2 + r^2\dot\theta^2)$, $V = \frac k2(r - r_0)^2 - m g r\cos\theta$,
    /// $M = \mathrm{diag}(m, m r^2)$,
    /// $N = (-m r\dot\theta^2 + k(r - r_0) - m g\cos\theta + c\dot r,\ 2 m r\dot r\dot\theta + m g r\sin\theta)$.
    struct SpringPendulum;
    const M: f64 = 1.3;
    const K: f64 = 20.0;
    const R0: f64 = 0.9;
    const G: f64 = 9.81;
    const C: f64 = 0.4;
    impl MechanicalDims for SpringPendulum {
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
    impl<S: Scalar> EnergiesOf<S> for SpringPendulum {
        fn kinetic(&self, q: &[S], qd: &[S]) -> S {
            (qd[0] * qd[0] + q[0] * q[0] * qd[1] * qd[1]) * (0.5 * M)
        }
        fn potential(&self, q: &[S]) -> S {
            (q[0] - R0) * (q[0] - R0) * (0.5 * K) - q[0] * q[1].cos() * (M * G)
        }
        fn friction(&self, _q: &[S], qd: &[S], out: &mut [S]) {
            out[0] = qd[0] * C;
            out[1] = S::zero();
        }
        fn input_map(&self, _q: &[S], out: &mut [S]) {
            out[0] = S::zero();
            out[1] = S::one();
        }
    }

    fn closed_form<S: Scalar>(q: &[S], qd: &[S]) -> ([S; 4], [S; 2]) {
        let (r, th) = (q[0], q[1]);
        let (rd, thd) = (qd[0], qd[1]);
        (
            [S::cst(M), S::zero(), S::zero(), r * r * M],
            [-(r * thd * thd) * M + (r - R0) * K - th.cos() * (M * G) + rd * C, r * rd * thd * (2.0 * M) + r * th.sin() * (M * G)],
        )
    }

    /// Jet coefficients of polynomials of degree <= 3 are exact sums of a few
    /// products: 1e-12 relative covers their rounding.
    #[test]
    fn derived_terms_match_the_closed_form() {
        let p = LagrangianPlant(SpringPendulum);
        for (q, qd) in [([1.1, 0.4], [0.3, -1.2]), ([0.7, -2.0], [-0.8, 0.5]), ([1.5, 3.0], [0.0, 2.0])] {
            let (m_ref, n_ref) = closed_form(&q, &qd);
            let (mut m, mut n) = ([0.0; 4], [0.0; 2]);
            p.mass_matrix(&q, &mut m);
            p.bias(&q, &qd, &mut n);
            for k in 0..4 {
                assert!((m[k] - m_ref[k]).abs() < 1e-12 * (1.0 + m_ref[k].abs()), "M[{k}]: {} vs {}", m[k], m_ref[k]);
            }
            for k in 0..2 {
                assert!((n[k] - n_ref[k]).abs() < 1e-12 * (1.0 + n_ref[k].abs()), "N[{k}]: {} vs {}", n[k], n_ref[k]);
            }
        }
    }

    /// Dual parts are the exact directional derivatives: compared with the
    /// closed form differentiated by num-dual itself.
    #[test]
    fn dual_parts_are_exact_derivatives() {
        let p = LagrangianPlant(SpringPendulum);
        let q = [Dual64::new(1.1, 0.3), Dual64::new(0.4, -0.7)];
        let qd = [Dual64::new(0.3, 1.1), Dual64::new(-1.2, 0.2)];
        let (mut m, mut n) = ([Dual64::from_re(0.0); 4], [Dual64::from_re(0.0); 2]);
        p.mass_matrix(&q, &mut m);
        p.bias(&q, &qd, &mut n);
        // closed form on duals
        let (r, th, rd, thd) = (q[0], q[1], qd[0], qd[1]);
        let n_ref = [-(r * thd * thd) * M + (r - R0) * K - th.cos() * (M * G) + rd * C, r * rd * thd * (2.0 * M) + r * th.sin() * (M * G)];
        let m11 = r * r * M;
        assert!((m[3].eps - m11.eps).abs() < 1e-12 && m[0].eps.abs() < 1e-12);
        for k in 0..2 {
            assert!((n[k].re - n_ref[k].re).abs() < 1e-12 * (1.0 + n_ref[k].re.abs()));
            assert!((n[k].eps - n_ref[k].eps).abs() < 1e-11 * (1.0 + n_ref[k].eps.abs()), "N[{k}]'");
        }
        // Jets of length 2 are duals: the jet path (another route) agrees
        // to the rounding of O(10) terms.
        let qj = [Jet::from_coeffs(&[1.1, 0.3]), Jet::from_coeffs(&[0.4, -0.7])];
        let vj = [Jet::from_coeffs(&[0.3, 1.1]), Jet::from_coeffs(&[-1.2, 0.2])];
        let mut nj = [Jet::constant(0.0); 2];
        p.bias(&qj, &vj, &mut nj);
        for k in 0..2 {
            assert!((nj[k].coeff(1) - n[k].eps).abs() < 1e-13 * (1.0 + n[k].eps.abs()));
        }
    }

    /// On jets of every length up to the capacity the derived $M$ and $N$
    /// equal the closed form evaluated on the same jets, coefficient by
    /// coefficient, at random jet-valued points (coefficients in [-1, 1]).
    /// Both sides are short sums of jet products of O(1..30) terms; the
    /// polarization and the eps parts add a few roundings: 1e-12 relative to
    /// each entry's largest coefficient (measured 2e-16). A wrong order-k
    /// coefficient (the old NaN, or a missing term) fails it.
    #[test]
    fn jet_path_is_exact_at_every_order() {
        let p = LagrangianPlant(SpringPendulum);
        let mut rng = crate::test_rng::Rng(0x2545_F491_4F6C_DD1Du64);
        let mut next = move || rng.next();
        for len in [1, 2, 3, 5, 9, 13, 17] {
            let mut jet = |v0: f64| {
                let mut c: Vec<f64> = (0..len).map(|_| next()).collect();
                c[0] = v0;
                Jet::from_coeffs(&c)
            };
            let (q, qd) = ([jet(1.1), jet(0.4)], [jet(0.3), jet(-1.2)]);
            let (m_ref, n_ref) = closed_form(&q, &qd);
            let (mut m, mut n) = ([Jet::constant(0.0); 4], [Jet::constant(0.0); 2]);
            p.mass_matrix(&q, &mut m);
            p.bias(&q, &qd, &mut n);
            let pairs = m.iter().zip(&m_ref).chain(n.iter().zip(&n_ref));
            for (e, (got, want)) in pairs.enumerate() {
                let scale = want.coeffs().iter().fold(1.0f64, |a, c| a.max(c.abs()));
                for k in 0..len {
                    let (g, w) = (got.coeff(k), want.coeff(k));
                    assert!((g - w).abs() < 1e-12 * scale, "len {len}, entry {e}, coefficient {k}: {g} vs {w}");
                }
            }
        }
    }

    /// Power balance $\dot E = \dot q^T(B\tau - F)$ along the derived dynamics,
    /// with $\dot E$ from a dual along $\dot x$ (exact): only the solve's rounding remains.
    #[test]
    fn derived_dynamics_balance_energy() {
        let p = LagrangianPlant(SpringPendulum);
        let (q, qd, tau) = ([1.2, 0.8], [0.5, -1.5], [2.5]);
        let mut qdd = [0.0; 2];
        assert!(forward_dynamics(&p, &q, &qd, &tau, &mut qdd));
        let qq: Vec<Dual64> = (0..2).map(|i| Dual64::new(q[i], qd[i])).collect();
        let vv: Vec<Dual64> = (0..2).map(|i| Dual64::new(qd[i], qdd[i])).collect();
        let e = EnergiesOf::<Dual64>::kinetic(&SpringPendulum, &qq, &vv) + EnergiesOf::<Dual64>::potential(&SpringPendulum, &qq);
        let power = qd[1] * tau[0] - qd[0] * C * qd[0];
        assert!((e.eps - power).abs() < 1e-12 * (1.0 + power.abs()), "{} vs {power}", e.eps);
    }
}
