//! The planar PPR robot of the chained-form paper, section 5: two prismatic joints and a
//! passive revolute joint, steered only by the Cartesian forces
//! $F = [F_x, F_y]^T$ at the end effector (De Luca, Mattone, Oriolo 1998).
//!
//! $$M(q_3)\ddot q + H(q_3, \dot q_3) = J^T(q_3) F \qquad (30)$$
//! with, for the end effector at $(q_2 + l_3\cos q_3,\ q_1 + l_3 \sin q_3)$,
//! $$M = \begin{bmatrix} a_1 & 0 & a_4 c_3 \\ 0 & a_2 & -a_4 s_3 \\ a_4 c_3 & -a_4 s_3 & a_3\end{bmatrix},\
//! H = -a_4 \dot q_3^2 \begin{bmatrix} s_3 \\ c_3 \\ 0 \end{bmatrix},\
//! J = \begin{bmatrix} 0 & 1 & -l_3 s_3 \\ 1 & 0 & l_3 c_3 \end{bmatrix}.$$
//! The paper prints $M_{33} = -a_3$; the kinetic energy gives $+a_3$
//! (`docs/errata.md`, E001-1).
//!
//! Chained coordinates, (32):
//! $y_1 = q_2 - \frac{a_6}{a_5}(\cos q_3 - 1)$, $y_2 = a_5 \tan q_3$,
//! $y_3 = q_1 - a_6 \sin q_3$, with the chained inputs (33) computed from
//! $v = (\ddot q_2, \ddot q_3)$ of (31). The map is singular at
//! $q_3 = \pi/2 + k\pi$.

use nrfl_core::error::{require_finite, require_positive};
use nrfl_core::linalg::guard_pivot;
use nrfl_core::mechanics::{Lagrangian, MechanicalDims, MechanicsOf, Split};
use nrfl_core::trace::Sym;
use nrfl_core::{Dims, Dynamics, Error, FormMapsOf, NormalForm, Plant, Scalar};
use serde::{Deserialize, Serialize};

/// PPR robot parameters; defaults are Table 1 of the chained-form paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PprRobot {
    /// Mass of link 1 (kg).
    pub m1: f64,
    /// Mass of link 2 (kg).
    pub m2: f64,
    /// Mass of link 3 (kg).
    pub m3: f64,
    /// Central moment of inertia of link 3 (kg m^2).
    #[serde(rename = "I3")]
    pub i3: f64,
    /// Distance from joint 3 to the centre of mass of link 3 (m).
    pub d3: f64,
    /// Length of link 3 (m).
    pub l3: f64,
}

impl Default for PprRobot {
    fn default() -> Self {
        PprRobot { m1: 0.5, m2: 0.5, m3: 1.0, i3: 1.0, d3: 1.0, l3: 2.0 }
    }
}

/// The derived constants $a_1..a_6$ of section 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PprConstants {
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
    pub a4: f64,
    pub a5: f64,
    pub a6: f64,
}

impl PprRobot {
    /// $a_1 = m_1+m_2+m_3$, $a_2 = m_2+m_3$, $a_3 = I_3 + m_3 d_3^2$, $a_4 = m_3 d_3$,
    /// $a_5 = \frac{a_4 - a_2 l_3}{a_4 - a_1 l_3}$, $a_6 = \frac{a_4 l_3 - a_3}{a_4 - a_1 l_3}$.
    pub fn constants(&self) -> PprConstants {
        let a1 = self.m1 + self.m2 + self.m3;
        let a2 = self.m2 + self.m3;
        let a3 = self.i3 + self.m3 * self.d3 * self.d3;
        let a4 = self.m3 * self.d3;
        let den = a4 - a1 * self.l3;
        PprConstants { a1, a2, a3, a4, a5: (a4 - a2 * self.l3) / den, a6: (a4 * self.l3 - a3) / den }
    }

    /// Mass matrix (row-major), bias $H$ and $J^T F$ at $(q, \dot q)$.
    fn terms<S: Scalar>(&self, q3: S, dq3: S, f: &[S]) -> ([S; 9], [S; 3], [S; 3]) {
        let k = self.constants();
        let (s, c) = q3.sin_cos();
        let z = S::zero();
        let m = [S::cst(k.a1), z, c * k.a4, z, S::cst(k.a2), -s * k.a4, c * k.a4, -s * k.a4, S::cst(k.a3)];
        let w = dq3 * dq3 * (-k.a4);
        let h = [w * s, w * c, z];
        let jtf = [f[1], f[0], -s * self.l3 * f[0] + c * self.l3 * f[1]];
        (m, h, jtf)
    }

    /// Generalized accelerations $\ddot q = M^{-1}(J^T F - H)$ (branch-free,
    /// non-finite where $M$ is not positive definite).
    pub fn accelerations<S: Scalar>(&self, x: &[S], f: &[S]) -> [S; 3] {
        let (_, h, jtf) = self.terms(x[2], x[5], f);
        let mut b = [jtf[0] - h[0], jtf[1] - h[1], jtf[2] - h[2]];
        self.solve_mass_at(x[2], &mut b, 1);
        b
    }

    /// Solves $M(q_3) X = C$ for the $k$ columns of row-major $C$ ($3 \times k$)
    /// by $LDL^T$. $M$'s leading block $\mathrm{diag}(a_1, a_2)$ is constant:
    /// $d_1 = a_1$, $d_2 = a_2$, $l_{21} = 0$ (in `f64`), $l_{31} = a_4c_3/a_1$,
    /// $l_{32} = -a_4s_3/a_2$, and one pivot remains on the scalar,
    /// $d_3 = a_3 - l_{31}(l_{31}a_1) - l_{32}(l_{32}a_2)$, the Schur complement
    /// $\det M/(a_1a_2)$: positive for every $q_3$ when `validate` passes,
    /// guarded to NaN where not ([`nrfl_core::linalg::guard_pivot`]). The
    /// operations are those of the generic [`nrfl_core::linalg::ldlt_in_place`]
    /// and [`nrfl_core::linalg::ldlt_solve_in_place`] on $M$ with the terms of
    /// $l_{21} = 0$ left out, so both give the same numbers (the tests compare them).
    fn solve_mass_at<S: Scalar>(&self, q3: S, c: &mut [S], k: usize) {
        let a = self.constants();
        let (s, co) = q3.sin_cos();
        let (d1, d2) = (guard_pivot(a.a1), guard_pivot(a.a2));
        let (u13, u23) = (co * a.a4, -s * a.a4);
        let (l31, l32) = (u13 / d1, u23 / d2);
        let d3 = guard_pivot(S::cst(a.a3) - l31 * u13 - l32 * u23);
        for col in 0..k {
            let (y1, y2) = (c[col], c[k + col]);
            let y3 = c[2 * k + col] - y1 * l31 - y2 * l32;
            let x3 = y3 / d3;
            c[2 * k + col] = x3;
            c[k + col] = y2 / d2 - x3 * l32;
            c[col] = y1 / d1 - x3 * l31;
        }
    }
}

/// (30) as a mechanical system: $M$ and $H$ from `PprRobot::terms`, input
/// map $B = J^T(q_3)$, $q_3$ (the passive joint) unactuated. $B$ has no zero
/// row, so the printed collocated form (2) of the backstepping paper does not apply; the
/// general partial-feedback route of [`nrfl_core::mechanics`] does.
impl MechanicalDims for PprRobot {
    fn n_q(&self) -> usize {
        3
    }
    fn n_u(&self) -> usize {
        2
    }
    fn split(&self) -> Split {
        Split::from_unactuated(&[2], 3).unwrap_or_else(|_| Split::first(0, 3))
    }
}

impl<S: Scalar> MechanicsOf<S> for PprRobot {
    fn mass_matrix(&self, q: &[S], out: &mut [S]) {
        let (m, _, _) = self.terms(q[2], S::zero(), &[S::zero(), S::zero()]);
        out[..9].copy_from_slice(&m);
    }
    fn bias(&self, q: &[S], qd: &[S], out: &mut [S]) {
        let (_, h, _) = self.terms(q[2], qd[2], &[S::zero(), S::zero()]);
        out[..3].copy_from_slice(&h);
    }
    fn solve_mass(&self, q: &[S], c: &mut [S], k: usize) {
        self.solve_mass_at(q[2], c, k);
    }
    fn input_map(&self, q: &[S], out: &mut [S]) {
        // column k of J^T is J^T e_k
        for k in 0..2 {
            let mut f = [S::zero(), S::zero()];
            f[k] = S::one();
            let (_, _, jtf) = self.terms(q[2], S::zero(), &f);
            for i in 0..3 {
                out[i * 2 + k] = jtf[i];
            }
        }
    }
}

impl Dims for PprRobot {
    fn n_states(&self) -> usize {
        6
    }
    fn n_inputs(&self) -> usize {
        2
    }
}

impl<S: Scalar> Dynamics<S> for PprRobot {
    fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
        let a = self.accelerations(x, u);
        out[..3].copy_from_slice(&x[3..6]);
        out[3..].copy_from_slice(&a);
    }
}

#[typetag::serde(name = "ppr")]
impl Plant for PprRobot {
    fn state_names(&self) -> Vec<String> {
        ["q1", "q2", "q3", "dq1", "dq2", "dq3"].map(String::from).to_vec()
    }
    fn input_names(&self) -> Vec<String> {
        vec!["Fx".into(), "Fy".into()]
    }
    fn validate(&self) -> Result<(), Error> {
        require_positive("plant.m1", self.m1)?;
        require_positive("plant.m2", self.m2)?;
        require_positive("plant.m3", self.m3)?;
        require_positive("plant.d3", self.d3)?;
        require_positive("plant.l3", self.l3)?;
        require_finite("plant.I3", self.i3)?;
        if self.i3 < 0.0 {
            return Err(Error::invalid("plant.I3", self.i3, "a moment of inertia must be >= 0"));
        }
        let k = self.constants();
        // det M = a1 a2 a3 - a4^2 (a1 s^2 + a2 c^2) > 0 for all q3 iff a2 a3 > a4^2 (a1 >= a2).
        if k.a2 * k.a3 <= k.a4 * k.a4 {
            return Err(Error::invalid("plant.I3", self.i3, "mass matrix is singular: need (m2+m3)(I3+m3 d3^2) > (m3 d3)^2"));
        }
        if (k.a4 - k.a1 * self.l3).abs() < 1e-12 * k.a1 * self.l3 {
            return Err(Error::invalid("plant.l3", self.l3, "the Caplygin form (31) needs m3 d3 != (m1+m2+m3) l3"));
        }
        if (k.a4 - k.a2 * self.l3).abs() < 1e-12 * k.a2 * self.l3 {
            return Err(Error::invalid("plant.l3", self.l3, "the chained form (32) needs a5 != 0, i.e. m3 d3 != (m2+m3) l3"));
        }
        Ok(())
    }
    fn normal_form(&self) -> Option<&dyn NormalForm> {
        Some(self)
    }
    fn as_lagrangian(&self) -> Option<&dyn Lagrangian> {
        Some(self)
    }
    /// The dynamics are generic, branch-free code (the solve included) and do not read `t`.
    fn on_lanes(&self) -> Option<&dyn Dynamics<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    /// The same generic code, traced once per model (a parameter sweep's lanes).
    fn on_symbols(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Sym>> {
        Some(self)
    }
}

/// (32)-(33) on any scalar: the `f64` maps of [`NormalForm`] and the traced ones are this code.
impl<S: Scalar> FormMapsOf<S> for PprRobot {
    /// $y = \Phi(x)$ of (32), branch-free.
    fn map_to_form(&self, x: &[S], y: &mut [S]) {
        let k = self.constants();
        let (s, c) = x[2].sin_cos();
        let r = k.a6 / k.a5;
        y[0] = x[1] - (c - 1.0) * r;
        y[1] = x[4] + s * r * x[5];
        y[2] = s * k.a5 / c;
        y[3] = x[5] * k.a5 / (c * c);
        y[4] = x[0] - s * k.a6;
        y[5] = x[3] - c * k.a6 * x[5];
    }

    /// The plant input for form input $w$ (see [`NormalForm::input_to_plant`]) on
    /// any scalar, branch-free. $J J^T = I + l_3^2 n n^T$ with $n = (s_3, -c_3)$, so
    /// by Sherman–Morrison $F = Jb - n\,\frac{l_3^2\, n^T Jb}{1 + l_3^2 (s_3^2 + c_3^2)}$
    /// for $b = M\ddot q + H$ (exact for every $q_3$, no pivoting: a pivoting LU
    /// branched on values and could not be traced).
    fn map_input_to_plant(&self, x: &[S], w: &[S], u: &mut [S]) {
        let k = self.constants();
        let (s, c) = x[2].sin_cos();
        let dq3s = x[5] * x[5];
        let t = s / c;
        let v2 = w[1] * c * c / k.a5 - t * 2.0 * dq3s;
        let v1 = w[0] - (s * v2 + c * dq3s) * (k.a6 / k.a5);
        let qdd = [t * k.a5 * v1 + v2 * k.a6 / c, v1, v2];
        let (m, h, _) = self.terms(x[2], x[5], &[S::zero(), S::zero()]);
        let b: [S; 3] = std::array::from_fn(|i| m[3 * i] * qdd[0] + m[3 * i + 1] * qdd[1] + m[3 * i + 2] * qdd[2] + h[i]);
        // J b for J = [[0, 1, -l s], [1, 0, l c]]
        let l = self.l3;
        let jb = [b[1] - s * l * b[2], b[0] + c * l * b[2]];
        let g = (s * jb[0] - c * jb[1]) * (l * l) / ((s * s + c * c) * (l * l) + 1.0);
        u[0] = jb[0] - s * g;
        u[1] = jb[1] + c * g;
    }
}

impl NormalForm for PprRobot {
    fn form(&self) -> &'static str {
        "chained"
    }
    fn n_form_states(&self) -> usize {
        6
    }

    /// (32) and its time derivative:
    /// $\dot y_1 = \dot q_2 + \frac{a_6}{a_5} s_3 \dot q_3$, $\dot y_2 = a_5 \sec^2 q_3\, \dot q_3$,
    /// $\dot y_3 = \dot q_1 - a_6 c_3 \dot q_3$.
    fn to_form(&self, x: &[f64], y: &mut [f64]) -> bool {
        // `cos` of a double is never exactly 0 (pi/2 is irrational): kept as the contract's guard
        if x[2].cos() == 0.0 {
            return false;
        }
        self.map_to_form(x, y);
        true
    }

    /// Inverse of (32) on the branch $q_3 \in (-\pi/2, \pi/2)$.
    fn from_form(&self, y: &[f64], x: &mut [f64]) -> bool {
        let k = self.constants();
        let q3 = (y[2] / k.a5).atan();
        let (s, c) = q3.sin_cos();
        let r = k.a6 / k.a5;
        let dq3 = y[3] * c * c / k.a5;
        x[2] = q3;
        x[1] = y[0] + r * (c - 1.0);
        x[0] = y[4] + k.a6 * s;
        x[5] = dq3;
        x[4] = y[1] - r * s * dq3;
        x[3] = y[5] + k.a6 * c * dq3;
        x.iter().all(|v| v.is_finite())
    }

    /// Inverts (33) for $v = (\ddot q_2, \ddot q_3)$, completes $\ddot q_1$ by (31), and
    /// returns the unique $F$ with $J^T F = M \ddot q + H$ (consistent by construction;
    /// $F = (J J^T)^{-1} J (M\ddot q + H)$, see [`FormMapsOf::map_input_to_plant`]).
    fn input_to_plant(&self, x: &[f64], w: &[f64], u: &mut [f64]) -> bool {
        if x[2].cos() == 0.0 {
            return false;
        }
        self.map_input_to_plant(x, w, u);
        u[..2].iter().all(|v| v.is_finite())
    }

    fn on_symbols(&self) -> Option<&dyn FormMapsOf<Sym>> {
        Some(self)
    }

    /// (33) with $v = (\ddot q_2, \ddot q_3)$ from the dynamics (30):
    /// $u_1 = v_1 + \frac{a_6}{a_5}(s_3 v_2 + c_3 \dot q_3^2)$,
    /// $u_2 = a_5 \sec^2 q_3\,(v_2 + 2 \tan q_3\, \dot q_3^2)$.
    fn input_to_form(&self, x: &[f64], u: &[f64], w: &mut [f64]) -> bool {
        let k = self.constants();
        let (s, c) = x[2].sin_cos();
        if c == 0.0 {
            return false;
        }
        let a = self.accelerations(x, u);
        let (v1, v2) = (a[1], a[2]);
        let dq3s = x[5] * x[5];
        w[0] = v1 + (k.a6 / k.a5) * (s * v2 + c * dq3s);
        w[1] = k.a5 / (c * c) * (v2 + 2.0 * (s / c) * dq3s);
        w.iter().all(|v| v.is_finite())
    }

    fn singularity(&self, x: &[f64]) -> f64 {
        x[2].cos()
    }

    fn form_state_names(&self) -> Vec<String> {
        (1..=6).map(|i| format!("x{i}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrfl_core::linalg::solve_in_place;

    /// Kinetic energy written from the geometry, independent of `M`:
    /// link 1 moves with $q_1$ (y), link 2 with $(q_2, q_1)$, link 3's centre of
    /// mass at $(q_2 + d_3 c_3, q_1 + d_3 s_3)$.
    fn kinetic_energy(p: &PprRobot, x: &[f64]) -> f64 {
        let (s, c) = x[2].sin_cos();
        let (dq1, dq2, dq3) = (x[3], x[4], x[5]);
        let vx3 = dq2 - p.d3 * s * dq3;
        let vy3 = dq1 + p.d3 * c * dq3;
        0.5 * p.m1 * dq1 * dq1 + 0.5 * p.m2 * (dq1 * dq1 + dq2 * dq2) + 0.5 * p.m3 * (vx3 * vx3 + vy3 * vy3) + 0.5 * p.i3 * dq3 * dq3
    }

    /// Deterministic pseudo-random states, |q3| < 1.3 (away from pi/2).
    fn states(n: usize) -> Vec<([f64; 6], [f64; 2])> {
        let mut rng = crate::test_rng::Rng(0x2545F4914F6CDD1Du64);
        let mut rnd = move || rng.next();
        (0..n)
            .map(|_| {
                let x = [3.0 * rnd(), 3.0 * rnd(), 1.3 * rnd(), 2.0 * rnd(), 2.0 * rnd(), 2.0 * rnd()];
                (x, [5.0 * rnd(), 5.0 * rnd()])
            })
            .collect()
    }

    /// Power balance $\frac{d}{dt} T = \dot q^T J^T F$ along (30): checks M, H and J
    /// together against the kinetic energy (a sign error in M33 breaks it).
    #[test]
    fn dynamics_satisfy_the_power_balance() {
        let p = PprRobot::default();
        for (x, f) in states(50) {
            let mut xd = [0.0; 6];
            p.xdot(0.0, &x, &f, &mut xd);
            let h = 1e-6;
            let xp: Vec<f64> = (0..6).map(|i| x[i] + h * xd[i]).collect();
            let xm: Vec<f64> = (0..6).map(|i| x[i] - h * xd[i]).collect();
            let dtdt = (kinetic_energy(&p, &xp) - kinetic_energy(&p, &xm)) / (2.0 * h);
            let (s, c) = x[2].sin_cos();
            let v_ee = [x[4] - p.l3 * s * x[5], x[3] + p.l3 * c * x[5]];
            let power = f[0] * v_ee[0] + f[1] * v_ee[1];
            // central difference: O(h^2) ~ 1e-12 truncation, ~1e-10 rounding on O(10) values
            assert!((dtdt - power).abs() < 1e-7 * (1.0 + power.abs()), "{dtdt} vs {power}");
        }
    }

    /// $M$ equals the Hessian of $T$ in $\dot q$ (polarization of the quadratic form).
    #[test]
    fn mass_matrix_is_the_kinetic_energy_hessian() {
        let p = PprRobot::default();
        let q3 = 0.7;
        let (m, _, _) = p.terms(q3, 0.0, &[0.0, 0.0]);
        let t = |v: [f64; 3]| kinetic_energy(&p, &[0.0, 0.0, q3, v[0], v[1], v[2]]);
        for i in 0..3 {
            for j in 0..3 {
                let mut e = [0.0; 3];
                e[i] += 1.0;
                e[j] += 1.0;
                let mut ei = [0.0; 3];
                ei[i] = 1.0;
                let mut ej = [0.0; 3];
                ej[j] = 1.0;
                let mij = if i == j { 2.0 * t(ei) } else { t(e) - t(ei) - t(ej) };
                assert!((mij - m[3 * i + j]).abs() < 1e-13, "M[{i}][{j}]");
            }
        }
    }

    /// Along (30), the chained coordinates (32) obey the chained system (16) with
    /// the inputs (33): $\frac{d}{dt}\Phi(x) = F_{16}(\Phi(x), w(x, F))$.
    #[test]
    fn chained_coordinates_obey_system_16() {
        let p = PprRobot::default();
        for (x, f) in states(50) {
            let mut xd = [0.0; 6];
            p.xdot(0.0, &x, &f, &mut xd);
            let h = 1e-6;
            let phi = |x: &[f64]| {
                let mut y = [0.0; 6];
                assert!(p.to_form(x, &mut y));
                y
            };
            let xp: Vec<f64> = (0..6).map(|i| x[i] + h * xd[i]).collect();
            let xm: Vec<f64> = (0..6).map(|i| x[i] - h * xd[i]).collect();
            let (yp, ym, y) = (phi(&xp), phi(&xm), phi(&x));
            let mut w = [0.0; 2];
            assert!(p.input_to_form(&x, &f, &mut w));
            let expected = [y[1], w[0], y[3], w[1], y[5], y[2] * w[0]];
            for i in 0..6 {
                let fd = (yp[i] - ym[i]) / (2.0 * h);
                // O(h^2) truncation with third derivatives up to ~1e3 near |q3| = 1.3 (sec^2 terms)
                assert!((fd - expected[i]).abs() < 1e-5 * (1.0 + expected[i].abs()), "component {i}: {fd} vs {}", expected[i]);
            }
        }
    }

    /// The maps on symbols, traced once, give the `f64` maps' numbers at every
    /// state (`==`: the same operations), so a traced controller through the
    /// form is the `f64` one.
    #[test]
    fn form_maps_on_symbols_trace_to_the_f64_maps() {
        let p = PprRobot { m1: 0.7, m2: 0.4, m3: 1.3, i3: 0.6, d3: 0.8, l3: 1.5 };
        let maps = NormalForm::on_symbols(&p).expect("the maps trace");
        let x0 = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
        let tape = nrfl_core::trace::trace(&x0, |s| {
            let (x, w) = s.split_at(6);
            let mut out = vec![Sym::zero(); 8];
            let (y, u) = out.split_at_mut(6);
            maps.map_to_form(x, y);
            maps.map_input_to_plant(x, w, u);
            out
        })
        .unwrap();
        let mut scratch = nrfl_core::Scratch::new();
        for (x, f) in states(50) {
            let (mut y, mut u, mut out) = ([0.0; 6], [0.0; 2], [0.0; 8]);
            assert!(p.to_form(&x, &mut y) && p.input_to_plant(&x, &f, &mut u));
            let xw: Vec<f64> = x.iter().chain(&f).copied().collect();
            tape.eval(&xw, &mut out, &mut scratch).unwrap();
            assert_eq!(out[..6], y, "at {x:?}");
            assert_eq!(out[6..], u, "at {x:?}");
        }
    }

    #[test]
    fn state_and_input_maps_invert_each_other() {
        let p = PprRobot { m1: 0.7, m2: 0.4, m3: 1.3, i3: 0.6, d3: 0.8, l3: 1.5 }; // a6 != 0
        assert!(p.constants().a6.abs() > 0.05);
        for (x, f) in states(50) {
            let (mut y, mut xb) = ([0.0; 6], [0.0; 6]);
            assert!(p.to_form(&x, &mut y));
            assert!(p.from_form(&y, &mut xb));
            for i in 0..6 {
                assert!((xb[i] - x[i]).abs() < 1e-12 * (1.0 + x[i].abs()), "state {i}");
            }
            let (mut w, mut fb) = ([0.0; 2], [0.0; 2]);
            assert!(p.input_to_form(&x, &f, &mut w));
            assert!(p.input_to_plant(&x, &w, &mut fb));
            for i in 0..2 {
                // conditioning of M and sec^2 q3 (<= 15 at |q3| = 1.3)
                assert!((fb[i] - f[i]).abs() < 1e-10 * (1.0 + f[i].abs()), "force {i}: {} vs {}", fb[i], f[i]);
            }
        }
    }

    /// The PPR robot given by its energies alone: $T$ from the geometry (as in
    /// [`kinetic_energy`], generic), $V = 0$ (horizontal plane), $B = J^T$.
    struct PprEnergies(PprRobot);
    impl MechanicalDims for PprEnergies {
        fn n_q(&self) -> usize {
            3
        }
        fn n_u(&self) -> usize {
            2
        }
        fn split(&self) -> Split {
            self.0.split()
        }
    }
    impl<S: Scalar> crate::energy::EnergiesOf<S> for PprEnergies {
        fn kinetic(&self, q: &[S], qd: &[S]) -> S {
            let p = &self.0;
            let (s, c) = q[2].sin_cos();
            let vx3 = qd[1] - s * qd[2] * p.d3;
            let vy3 = qd[0] + c * qd[2] * p.d3;
            (qd[0] * qd[0] * (p.m1 + p.m2) + qd[1] * qd[1] * p.m2 + (vx3 * vx3 + vy3 * vy3) * p.m3 + qd[2] * qd[2] * p.i3) * 0.5
        }
        fn potential(&self, _q: &[S]) -> S {
            S::zero()
        }
        fn input_map(&self, q: &[S], out: &mut [S]) {
            let (s, c) = q[2].sin_cos();
            let z = S::zero();
            out[..6].copy_from_slice(&[z, S::one(), S::one(), z, -s * self.0.l3, c * self.0.l3]);
        }
    }

    /// Hand-written $M$, $H$ and $J^T$ of (30) against the Euler-Lagrange
    /// derivation from the geometric kinetic energy, on f64 and on duals.
    #[test]
    fn hand_written_terms_match_the_lagrangian_of_the_geometry() {
        use crate::energy::LagrangianPlant;
        use nrfl_core::Dual64;
        let p = PprRobot { m1: 0.7, m2: 0.4, m3: 1.3, i3: 0.6, d3: 0.8, l3: 1.5 };
        let derived = LagrangianPlant(PprEnergies(p.clone()));
        for (x, _) in states(30) {
            let (q, qd) = (&x[..3], &x[3..]);
            let (mut m, mut md, mut h, mut hd) = ([0.0; 9], [0.0; 9], [0.0; 3], [0.0; 3]);
            MechanicsOf::<f64>::mass_matrix(&p, q, &mut m);
            derived.mass_matrix(q, &mut md);
            MechanicsOf::<f64>::bias(&p, q, qd, &mut h);
            derived.bias(q, qd, &mut hd);
            // jet coefficients of trigonometric polynomials: a few dozen roundings on O(1..10) values
            for k in 0..9 {
                assert!((m[k] - md[k]).abs() < 1e-12 * (1.0 + m[k].abs()), "M[{k}]: {} vs {}", m[k], md[k]);
            }
            for k in 0..3 {
                assert!((h[k] - hd[k]).abs() < 1e-12 * (1.0 + h[k].abs()), "H[{k}]: {} vs {}", h[k], hd[k]);
            }
            let (mut b, mut bd) = ([0.0; 6], [0.0; 6]);
            MechanicsOf::<f64>::input_map(&p, q, &mut b);
            derived.input_map(q, &mut bd);
            assert_eq!(b, bd);
            // derivatives along a state direction agree too (dual parts)
            let qq: Vec<Dual64> = (0..3).map(|i| Dual64::new(q[i], qd[i])).collect();
            let vv: Vec<Dual64> = (0..3).map(|i| Dual64::new(qd[i], 0.3 * i as f64 - 0.5)).collect();
            let (mut h1, mut h2) = ([Dual64::from_re(0.0); 3], [Dual64::from_re(0.0); 3]);
            MechanicsOf::<Dual64>::bias(&p, &qq, &vv, &mut h1);
            derived.bias(&qq, &vv, &mut h2);
            for k in 0..3 {
                assert!((h1[k].eps - h2[k].eps).abs() < 1e-11 * (1.0 + h1[k].eps.abs()), "dH[{k}]");
            }
        }
    }

    /// The same on jets of order 12 and 16 (the exact jet path of the
    /// derivation: polarization in $\dot q$, duals over jets), at random
    /// jet-valued points, coefficient by coefficient relative to each order's
    /// largest coefficient over the entries. The geometric $T$ squares
    /// $v_{x3}, v_{y3}$, whose $\sin^2 q_3 + \cos^2 q_3$ cancels to the
    /// hand-written constants, and the jets of $\sin q_3$, $\cos q_3$ at random
    /// coefficients grow like $2^k$, so the intermediate terms exceed the
    /// result: measured worst 3.4e-15 for $M$ and 1.6e-14 for $H$; 1e-12 leaves
    /// a factor 60, and the old NaN path (or a missing term) fails it.
    #[test]
    fn jet_path_of_the_lagrangian_equals_the_hand_written_terms() {
        use crate::energy::LagrangianPlant;
        use nrfl_core::Jet;
        let p = PprRobot { m1: 0.7, m2: 0.4, m3: 1.3, i3: 0.6, d3: 0.8, l3: 1.5 };
        let derived = LagrangianPlant(PprEnergies(p.clone()));
        let mut rng = crate::test_rng::Rng(0x9E37_79B9_7F4A_7C15u64);
        let mut rnd = move || rng.next();
        let check = |what: &str, got: &[Jet], want: &[Jet], len: usize| {
            for k in 0..len {
                let scale = want.iter().fold(f64::MIN_POSITIVE, |a, w| a.max(w.coeff(k).abs()));
                for (e, (g, w)) in got.iter().zip(want).enumerate() {
                    let err = (g.coeff(k) - w.coeff(k)).abs();
                    assert!(err <= 1e-12 * scale, "{what}[{e}], length {len}, coefficient {k}: {} vs {}", g.coeff(k), w.coeff(k));
                }
            }
        };
        for (x, _) in states(10) {
            for len in [13, 17] {
                let mut jet = |v0: f64| {
                    let mut c: Vec<f64> = (0..len).map(|_| rnd()).collect();
                    c[0] = v0;
                    Jet::from_coeffs(&c)
                };
                let q: Vec<Jet> = x[..3].iter().map(|&v| jet(v)).collect();
                let qd: Vec<Jet> = x[3..].iter().map(|&v| jet(v)).collect();
                let (mut m, mut md) = ([Jet::constant(0.0); 9], [Jet::constant(0.0); 9]);
                MechanicsOf::<Jet>::mass_matrix(&p, &q, &mut m);
                MechanicsOf::<Jet>::mass_matrix(&derived, &q, &mut md);
                check("M", &md, &m, len);
                let (mut h, mut hd) = ([Jet::constant(0.0); 3], [Jet::constant(0.0); 3]);
                MechanicsOf::<Jet>::bias(&p, &q, &qd, &mut h);
                MechanicsOf::<Jet>::bias(&derived, &q, &qd, &mut hd);
                check("H", &hd, &h, len);
            }
        }
    }

    /// The general partial-feedback route with the passive $q_3$ unactuated:
    /// under its torque (here the forces F), $\ddot q_{1,2} = u$ and
    /// $\ddot q_3 = J u + R$ along the robot's own dynamics (30).
    #[test]
    fn partial_feedback_applies_with_a_non_collocated_input_map() {
        use nrfl_core::mechanics::partial_feedback;
        let p = PprRobot { m1: 0.7, m2: 0.4, m3: 1.3, i3: 0.6, d3: 0.8, l3: 1.5 };
        for (x, f) in states(30) {
            let pf = partial_feedback(&p, &x[..3], &x[3..]).unwrap();
            let mut force = [0.0; 2];
            pf.torque(&f, &mut force);
            let a = p.accelerations(&x, &force);
            let mut q3dd = [0.0];
            pf.unactuated_acceleration(&f, &mut q3dd);
            // conditioning of M and of [M^-1 J^T]_2 at |q3| < 1.3: ~1e2 amplification of 1e-16
            assert!((a[0] - f[0]).abs() < 1e-11 * (1.0 + f[0].abs()));
            assert!((a[1] - f[1]).abs() < 1e-11 * (1.0 + f[1].abs()));
            assert!((a[2] - q3dd[0]).abs() < 1e-11 * (1.0 + a[2].abs()));
        }
    }

    #[test]
    fn table_1_constants() {
        let k = PprRobot::default().constants();
        assert_eq!((k.a1, k.a2, k.a3, k.a4), (2.0, 1.5, 2.0, 1.0));
        assert!((k.a5 - 2.0 / 3.0).abs() < 1e-15);
        assert_eq!(k.a6, 0.0);
    }

    #[test]
    fn non_physical_parameters_are_refused() {
        let bad = PprRobot { m1: -1.0, ..Default::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("plant.m1"));
        let nan = PprRobot { d3: f64::NAN, ..Default::default() };
        assert!(nan.validate().unwrap_err().to_string().contains("plant.d3"));
        assert!(PprRobot::default().validate().is_ok());
    }

    /// The structured solve (constant leading block in f64) equals the generic
    /// $LDL^T$ of the assembled $M$ exactly (`==`: the same operations with
    /// the terms of $l_{21} = 0$ left out, which only could flip the sign of
    /// a zero), and the pivoting LU to a few roundings ($\kappa(M) \le 30$ for
    /// Table 1 at these states: $10^{-13}$ relative).
    #[test]
    fn structured_solve_is_the_generic_ldlt() {
        let p = PprRobot::default();
        for (x, f) in states(50) {
            let mut c = [f[0], f[1], x[5], -f[1], 2.0 * f[0], x[4]]; // two columns
            let mut generic = c;
            p.solve_mass_at(x[2], &mut c, 2);
            let (mut m, _, _) = p.terms(x[2], x[5], &f);
            nrfl_core::linalg::solve_spd_in_place(&mut m, &mut generic, 2);
            assert_eq!(c, generic, "at {x:?}");
            let rhs = [[f[0], x[5], 2.0 * f[0]], [f[1], -f[1], x[4]]];
            for (col, b) in rhs.iter().enumerate() {
                let (mut m, _, _) = p.terms(x[2], x[5], &f);
                let mut lu = *b;
                assert!(solve_in_place(&mut m, &mut lu));
                for i in 0..3 {
                    assert!((c[i * 2 + col] - lu[i]).abs() <= 1e-13 * (1.0 + lu[i].abs()), "at {x:?}: {} vs LU {}", c[i * 2 + col], lu[i]);
                }
            }
        }
    }

    /// An unphysical robot ($I_3 < 0$ with $a_2a_3 < a_4^2$, which `validate`
    /// refuses) has an indefinite $M$ near $q_3 = 0$: NaN accelerations, no panic.
    #[test]
    fn a_mass_matrix_that_is_not_positive_definite_gives_nan() {
        let bad = PprRobot { m2: 0.01, i3: -0.5, ..Default::default() };
        assert!(bad.validate().is_err());
        let a = bad.accelerations(&[0.1, 0.2, 0.3, 0.0, 0.0, 0.0], &[1.0, 2.0]);
        assert!(a.iter().all(|v| v.is_nan()), "{a:?}");
    }
}
