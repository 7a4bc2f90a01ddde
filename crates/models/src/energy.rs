//! A mechanical plant given by its Lagrangian alone.
//!
//! The user writes, generically over the scalar ([`EnergiesOf`]), the kinetic
//! energy $T(q, \dot q)$, the potential $V(q)$, the dissipative forces
//! $F(q, \dot q)$ (on the left, as the papers write friction) and the input
//! map $B(q)$. [`LagrangianPlant`] derives the mass matrix and the bias of
//! the Euler–Lagrange equations
//! $$\frac{d}{dt}\frac{\partial T}{\partial \dot q} - \frac{\partial T}{\partial q}
//! + \frac{\partial V}{\partial q} + F = B\tau
//! \iff M(q)\ddot q + N(q,\dot q) = B\tau$$
//! by automatic differentiation with the closed scalar set only (Taylor
//! [`Jet`]s evaluated at `f64` points, no nested scalar):
//! $$M = \frac{\partial^2 T}{\partial \dot q^2},\qquad
//! N_i = \frac{\partial^2 T}{\partial \dot q_i\,\partial q}\,\dot q
//! - \frac{\partial T}{\partial q_i} + \frac{\partial V}{\partial q_i} + F_i,$$
//! since $\frac{d}{dt}\frac{\partial T}{\partial \dot q_i} = M_{i\cdot}\ddot q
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
//! the state). On [`Jet`] states the same holds for jets of length $\le 2$
//! (a length-2 jet is a dual); **coefficients of order $\ge 2$ are NaN**:
//! their exact values need derivatives of $T$ of unbounded mixed order at a
//! jet-valued point, i.e. a nested scalar (a jet of duals), which the closed
//! scalar set does not have. A Lie derivative of order $\ge 2$ through a
//! plant given by energies alone is therefore NaN, never silently wrong;
//! write $M$ and $N$ by hand ([`MechanicsOf`]) where high orders are needed,
//! and check them against this plant (as the flexible-joint and PPR tests do).

use nrfl_core::mechanics::{lagrangian_xdot, MechanicalDims, MechanicsOf, Split};
use nrfl_core::{Dims, Dual64, Dynamics, Jet, Scalar};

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
pub trait Energies: MechanicalDims + EnergiesOf<f64> + EnergiesOf<Dual64> + EnergiesOf<Jet> + Send + Sync {}

impl<T: MechanicalDims + EnergiesOf<f64> + EnergiesOf<Dual64> + EnergiesOf<Jet> + Send + Sync> Energies for T {}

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

/// A jet of length <= 2 as a dual (exact), and back with NaN beyond order 1.
fn jets_to_duals(x: &[Jet]) -> (Vec<Dual64>, usize) {
    let len = x.iter().map(|j| j.len()).max().unwrap_or(1);
    (x.iter().map(|j| Dual64::new(j.coeff(0), j.coeff(1))).collect(), len)
}

fn duals_to_jets(d: &[Dual64], len: usize, out: &mut [Jet]) {
    for (o, d) in out.iter_mut().zip(d) {
        let mut c = vec![f64::NAN; len.max(1)];
        c[0] = d.re;
        if len >= 2 {
            c[1] = d.eps;
        }
        *o = Jet::from_coeffs(&c);
    }
}

impl<E: Energies> MechanicsOf<Jet> for LagrangianPlant<E> {
    fn mass_matrix(&self, q: &[Jet], out: &mut [Jet]) {
        let (qd, len) = jets_to_duals(q);
        let mut m = vec![Dual64::from_re(0.0); out.len()];
        MechanicsOf::<Dual64>::mass_matrix(self, &qd, &mut m);
        duals_to_jets(&m, len, out);
    }
    fn bias(&self, q: &[Jet], qd: &[Jet], out: &mut [Jet]) {
        let (qq, l1) = jets_to_duals(q);
        let (vv, l2) = jets_to_duals(qd);
        let mut b = vec![Dual64::from_re(0.0); out.len()];
        MechanicsOf::<Dual64>::bias(self, &qq, &vv, &mut b);
        duals_to_jets(&b, l1.max(l2), out);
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

    fn closed_form(q: &[f64], qd: &[f64]) -> ([f64; 4], [f64; 2]) {
        let (r, th) = (q[0], q[1]);
        let (rd, thd) = (qd[0], qd[1]);
        (
            [M, 0.0, 0.0, M * r * r],
            [-M * r * thd * thd + K * (r - R0) - M * G * th.cos() + C * rd, 2.0 * M * r * rd * thd + M * G * r * th.sin()],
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
        let n_ref = [
            -(r * thd * thd) * M + (r - R0) * K - th.cos() * (M * G) + rd * C,
            r * rd * thd * (2.0 * M) + r * th.sin() * (M * G),
        ];
        let m11 = r * r * M;
        assert!((m[3].eps - m11.eps).abs() < 1e-12 && m[0].eps.abs() < 1e-12);
        for k in 0..2 {
            assert!((n[k].re - n_ref[k].re).abs() < 1e-12 * (1.0 + n_ref[k].re.abs()));
            assert!((n[k].eps - n_ref[k].eps).abs() < 1e-11 * (1.0 + n_ref[k].eps.abs()), "N[{k}]'");
        }
        // Jets of length 2 are duals; longer jets have NaN beyond order 1.
        let qj = [Jet::from_coeffs(&[1.1, 0.3]), Jet::from_coeffs(&[0.4, -0.7])];
        let vj = [Jet::from_coeffs(&[0.3, 1.1]), Jet::from_coeffs(&[-1.2, 0.2])];
        let mut nj = [Jet::constant(0.0); 2];
        p.bias(&qj, &vj, &mut nj);
        for k in 0..2 {
            assert!((nj[k].coeff(1) - n[k].eps).abs() < 1e-14);
        }
        let q3 = [Jet::from_coeffs(&[1.1, 0.3, 0.1]), Jet::from_coeffs(&[0.4, -0.7, 0.0])];
        p.bias(&q3, &vj, &mut nj);
        assert!(nj[0].coeff(2).is_nan() && !nj[0].coeff(1).is_nan());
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
