//! Certificates of the closed loop (16) + (25): the set D of the chained-form paper
//! section 3 and the exact set W of initial states whose $z_3(t)$ never
//! reaches zero.
//!
//! With all poles at $-\lambda$, every $z_i$ of the linear closed loop (23)-(24)
//! is $e^{-\lambda t}$ times a quintic; for $z_3$, (26):
//! $$z_3(t) = e^{-\lambda t} \sum_{i=1}^6 a_i t^{i-1},\qquad a_{m+1} = \frac{1}{m!}
//! \frac{d^m}{dt^m}\big(e^{\lambda t} z_3\big)(0) = \frac{1}{m!}\sum_{j=0}^m \binom{m}{j}
//! \lambda^{m-j} z_3^{(j)}(0),$$
//! where $z_3^{(j)} = z_{3+j}$ for $j \le 3$, $z_3^{(4)} = v = -Kz$ and
//! $z_3^{(5)} = \dot v$. This generic form is how the code computes them; the
//! printed closed forms of (26) are checked against it in the tests.
//!
//! - $D = \{x: z_3(0)\,a_i > 0,\ i = 1..6\}$: all coefficients of the same sign
//!   as $z_3(0)$, a sufficient condition.
//! - $W = \{x: x_5 \ne 0,\ \sum a_i t^{i-1} \text{ has no root in } (0, \infty)\}$:
//!   decided exactly by a Sturm sequence ([`nrfl_core::poly`]), not by
//!   simulation. $D \subset W$ by Descartes' rule of signs.

use nrfl_core::hurwitz::gains_all_at;
use nrfl_core::poly::{Poly, SturmChain};
use nrfl_core::{Batch, Scalar};

use crate::linearizing::chained::transform;

/// The certificate for all poles at $-\lambda$.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Certificate {
    pub lambda: f64,
    gains: [f64; 6],
}

/// Where an initial state stands with respect to D and W, with the evidence.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Classification {
    pub in_d: bool,
    pub in_w: bool,
    /// $z_3(0)\,a_i$, $i = 1..6$ (all positive iff in D).
    pub z3_a: [f64; 6],
    /// The first $t > 0$ at which $z_3(t) = 0$ under (25), if any: the time the
    /// run reaches the singular surface $x_5 = 0$.
    pub singular_time: Option<f64>,
}

impl Certificate {
    pub fn new(lambda: f64) -> Self {
        let g = gains_all_at(lambda, 6).unwrap_or_else(|_| vec![f64::NAN; 6]);
        Certificate { lambda, gains: [g[0], g[1], g[2], g[3], g[4], g[5]] }
    }

    /// $a_1..a_6$ of (26) from $z(0)$.
    pub fn a_coefficients(&self, z: &[f64; 6]) -> [f64; 6] {
        let k = &self.gains;
        let v = -(0..6).map(|i| k[i] * z[i]).sum::<f64>();
        // \dot v = -K \dot z, \dot z = [z2..z6, v]
        let vdot = -(0..5).map(|i| k[i] * z[i + 1]).sum::<f64>() - k[5] * v;
        let d = [z[2], z[3], z[4], z[5], v, vdot]; // z3^{(j)}(0), j = 0..5
        let l = self.lambda;
        let mut a = [0.0; 6];
        let mut fact = 1.0;
        for m in 0..6 {
            if m > 0 {
                fact *= m as f64;
            }
            let mut binom = 1.0;
            let mut s = 0.0;
            for j in 0..=m {
                s += binom * l.powi((m - j) as i32) * d[j];
                binom = binom * (m - j) as f64 / (j + 1) as f64;
            }
            a[m] = s / fact;
        }
        a
    }

    /// Membership of the state `x` of (16) in D and W.
    pub fn classify(&self, x: &[f64]) -> Classification {
        let z = transform(x);
        if x[4] == 0.0 || !z.iter().all(|v| v.is_finite()) {
            return Classification { in_d: false, in_w: false, z3_a: [0.0; 6], singular_time: Some(0.0) };
        }
        let a = self.a_coefficients(&z);
        let z3_a = a.map(|ai| z[2] * ai);
        let in_d = z3_a.iter().all(|&v| v > 0.0);
        let singular_time = Poly::new(a.to_vec()).ok().and_then(|p| SturmChain::new(&p).first_root_after(0.0));
        Classification { in_d, in_w: singular_time.is_none(), z3_a, singular_time }
    }

    /// $\min_{i \ge 2} z_3 a_i (i-1)! / (\lambda^{i-1} z_3^2)$: positive exactly in D
    /// (the $i = 1$ term is $1$). The normalization makes the terms $i = 2..4$ equal
    /// to $1$ where $x_3 = x_4 = x_6 = 0$, so the value is a dimensionless margin.
    pub fn d_margin(&self, x: &[f64]) -> f64 {
        let z = transform(x);
        if !z.iter().all(|v| v.is_finite()) || z[2] == 0.0 {
            return -1.0;
        }
        let a = self.a_coefficients(&z);
        let mut m = f64::INFINITY;
        let mut fact = 1.0;
        for i in 1..6 {
            fact *= i as f64;
            m = m.min(a[i] * fact / (self.lambda.powi(i as i32) * z[2]));
        }
        m
    }
}

/// The chained-form paper's sets for (25): `D` (the sufficient condition $z_3(0)a_i > 0$) and
/// `W` (exact: $z_3(t) \ne 0$ for all $t > 0$, by Sturm counting on (26)).
impl nrfl_core::Certificate for Certificate {
    fn sets(&self) -> Vec<String> {
        vec!["D".into(), "W".into()]
    }
    fn contains(&self, x: &[f64], out: &mut [bool]) {
        let c = self.classify(x);
        out[0] = c.in_d;
        out[1] = c.in_w;
    }
    fn singular_time(&self, x: &[f64]) -> Option<f64> {
        self.classify(x).singular_time
    }
}

/// The singular distance of (25): $z_3 / \lVert z \rVert$ with $z = T(x)$. Under a
/// converging closed loop all $z_i$ decay alike ($e^{-\lambda t} t^5$), so this
/// stays away from zero; it tends to zero only when $z_3$ itself crosses zero.
pub fn singular_distance(x: &[f64]) -> f64 {
    let (z3, norm) = singular_parts(x);
    singular_ratio(z3, norm)
}

/// [`singular_distance`] on lanes, equal to it lane by lane bit for bit (the
/// batched sweep evaluates it once per round for all its lanes).
/// Compiled twice, the second time for AVX2 (picked at run time, [`nrfl_core::has_avx2`]).
pub fn singular_distance_lanes(x: &[Batch]) -> Batch {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn wide(x: &[Batch]) -> Batch {
            singular_distance_on_lanes(x)
        }
        if nrfl_core::has_avx2() {
            // SAFETY: the CPU has AVX2.
            return unsafe { wide(x) };
        }
    }
    singular_distance_on_lanes(x)
}

#[inline(always)]
fn singular_distance_on_lanes(x: &[Batch]) -> Batch {
    let (z3, norm) = singular_parts(x);
    let mut out = z3;
    for (o, (z, n)) in out.0.iter_mut().zip(z3.0.into_iter().zip(norm.0)) {
        *o = singular_ratio(z, n);
    }
    out
}

/// $z_3$ and $\lVert z \rVert$, branch-free and generic.
#[inline(always)]
fn singular_parts<S: Scalar>(x: &[S]) -> (S, S) {
    let z = transform(x);
    let norm = z.iter().fold(S::zero(), |acc, v| acc + *v * *v).sqrt();
    (z[2], norm)
}

#[inline(always)]
fn singular_ratio(z3: f64, norm: f64) -> f64 {
    if !norm.is_finite() {
        return 0.0;
    }
    if norm == 0.0 { 1.0 } else { z3 / norm }
}

/// The set D exactly as printed in the chained-form paper's section 3 (five inequalities),
/// kept to document the misprints (errata E001-5): returns which of the five
/// printed inequalities hold.
pub fn printed_d_inequalities(x: &[f64], lambda: f64) -> [bool; 5] {
    let (x1, x2, x3, x4, x5, x6) = (x[0], x[1], x[2], x[3], x[4], x[5]);
    let l = lambda;
    let p13 = x5.cbrt();
    let p43 = p13.powi(4);
    let p53 = p13.powi(5);
    [
        x5 * (3.0 * l + x6) > 0.0,
        9.0 * l * l * x5 * x5 + 6.0 * l * x5 * x6 + 3.0 * x3 * p43 - 2.0 * x6 * x6 > 0.0,
        l.powi(3) * x5 * x5 + l * l * x5 * x6 + l * x3 * p43 - 2.0 / 3.0 * l * x6 * x6 + 0.5 * x4 * p43 - 5.0 / 9.0 * x3 * p13 * x6
            + 10.0 / 27.0 * x6.powi(3) / x5
            > 0.0,
        (l.powi(5) * x1 + 5.0 * l.powi(4) * x2) * p53
            + 10.0 * l.powi(3) * x5 * x5
            + 10.0 / 3.0 * l * l * x5 * x6
            + (5.0 / 3.0 * l * x3 + 1.0 / 3.0 * x4) * p43
            - 10.0 / 9.0 * l * x6 * x6
            - 5.0 / 9.0 * x3 * p13 * x6
            + 10.0 / 27.0 * x6.powi(3) / x5
            > 0.0,
        (l.powi(5) * x1 + 6.0 * l.powi(4) * x2) * p53
            + 14.0 * l.powi(3) * x5 * x5
            + 16.0 / 3.0 * l * l * x5 * x6
            + (3.0 * l * x3 + 2.0 / 3.0 * x4) * p43
            - 2.0 * l * x6 * x6
            - 10.0 / 9.0 * x3 * p13 * x6
            + 20.0 / 27.0 * x6.powi(3) / x5
            < 0.0,
    ]
}
