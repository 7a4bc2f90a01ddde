//! A Taylor jet over double-double numbers (~32 significant digits): a
//! second, higher-precision route for the Lie-derivative engine's `f64` jets
//! ([`nrfl_core::Jet`]). It implements [`Scalar`] so the very same generic
//! model code (mass matrix, bias, backward solution) runs on it; only the
//! arithmetic differs. Test-only: `sqrt`, `powf`, `cbrt`, `tan`, `exp`, `ln`
//! are not implemented (the flexible-joint robot needs none of them).
//!
//! Double-double arithmetic: Dekker/Knuth error-free transformations
//! (`two_sum`, `two_prod` by fused multiply-add), as in Bailey's QD library.

use nrfl_core::Scalar;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// $hi + lo$ with $|lo| \le \frac12$ ulp$(hi)$.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Dd {
    pub hi: f64,
    pub lo: f64,
}

#[inline]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

#[inline]
fn quick_two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    (s, b - (s - a))
}

impl Dd {
    pub const fn new(v: f64) -> Dd {
        Dd { hi: v, lo: 0.0 }
    }
    pub fn to_f64(self) -> f64 {
        self.hi + self.lo
    }
    pub fn dd_add(self, b: Dd) -> Dd {
        let (s, e) = two_sum(self.hi, b.hi);
        let (t, f) = two_sum(self.lo, b.lo);
        let (s, e) = quick_two_sum(s, e + t);
        let (hi, lo) = quick_two_sum(s, e + f);
        Dd { hi, lo }
    }
    pub fn dd_neg(self) -> Dd {
        Dd { hi: -self.hi, lo: -self.lo }
    }
    pub fn dd_sub(self, b: Dd) -> Dd {
        self.dd_add(b.dd_neg())
    }
    pub fn dd_mul(self, b: Dd) -> Dd {
        let p = self.hi * b.hi;
        let e = self.hi.mul_add(b.hi, -p);
        let e = e + (self.hi * b.lo + self.lo * b.hi);
        let (hi, lo) = quick_two_sum(p, e);
        Dd { hi, lo }
    }
    pub fn dd_div(self, b: Dd) -> Dd {
        // two Newton-like correction steps on the f64 quotient
        let q1 = self.hi / b.hi;
        let r = self.dd_sub(b.dd_mul(Dd::new(q1)));
        let q2 = r.hi / b.hi;
        let r = r.dd_sub(b.dd_mul(Dd::new(q2)));
        let q3 = r.hi / b.hi;
        let (hi, lo) = quick_two_sum(q1, q2);
        Dd { hi, lo }.dd_add(Dd::new(q3))
    }
    /// sin and cos: reduction by $2\pi$ (double-double $\pi$), Taylor series at
    /// $x/16$, four double-angle steps.
    pub fn sin_cos(self) -> (Dd, Dd) {
        const TWO_PI: Dd = Dd { hi: std::f64::consts::TAU, lo: 2.4492935982947064e-16 };
        let k = (self.to_f64() / TWO_PI.hi).round();
        let r = self.dd_sub(TWO_PI.dd_mul(Dd::new(k)));
        let y = r.dd_mul(Dd::new(1.0 / 16.0));
        let y2 = y.dd_mul(y);
        // |y| <= pi/16: 30 terms are far beyond 1e-32
        let (mut s, mut c) = (Dd::new(0.0), Dd::new(0.0));
        let (mut ts, mut tc) = (y, Dd::new(1.0));
        for i in 0..15 {
            s = s.dd_add(ts);
            c = c.dd_add(tc);
            let a = (2 * i + 2) as f64;
            ts = ts.dd_mul(y2).dd_div(Dd::new(-a * (a + 1.0)));
            tc = tc.dd_mul(y2).dd_div(Dd::new(-(a - 1.0) * a));
        }
        for _ in 0..4 {
            let s2 = Dd::new(2.0).dd_mul(s).dd_mul(c);
            let c2 = c.dd_mul(c).dd_sub(s.dd_mul(s));
            s = s2;
            c = c2;
        }
        (s, c)
    }
}

/// Number of coefficients: orders 0..=16, as [`nrfl_core::Jet`].
pub const DD_CAPACITY: usize = 17;

/// A truncated Taylor series with double-double coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DdJet {
    pub c: [Dd; DD_CAPACITY],
}

impl DdJet {
    pub fn constant(v: Dd) -> Self {
        let mut c = [Dd::default(); DD_CAPACITY];
        c[0] = v;
        DdJet { c }
    }
}

impl Add for DdJet {
    type Output = DdJet;
    fn add(mut self, r: DdJet) -> DdJet {
        for k in 0..DD_CAPACITY {
            self.c[k] = self.c[k].dd_add(r.c[k]);
        }
        self
    }
}
impl Sub for DdJet {
    type Output = DdJet;
    fn sub(self, r: DdJet) -> DdJet {
        self + (-r)
    }
}
impl Neg for DdJet {
    type Output = DdJet;
    fn neg(mut self) -> DdJet {
        for v in self.c.iter_mut() {
            *v = v.dd_neg();
        }
        self
    }
}
impl Mul for DdJet {
    type Output = DdJet;
    fn mul(self, r: DdJet) -> DdJet {
        let mut out = DdJet::constant(Dd::default());
        for k in 0..DD_CAPACITY {
            let mut s = Dd::default();
            for j in 0..=k {
                s = s.dd_add(self.c[j].dd_mul(r.c[k - j]));
            }
            out.c[k] = s;
        }
        out
    }
}
impl Div for DdJet {
    type Output = DdJet;
    fn div(self, r: DdJet) -> DdJet {
        let mut out = DdJet::constant(Dd::default());
        for k in 0..DD_CAPACITY {
            let mut s = self.c[k];
            for j in 0..k {
                s = s.dd_sub(out.c[j].dd_mul(r.c[k - j]));
            }
            out.c[k] = s.dd_div(r.c[0]);
        }
        out
    }
}
macro_rules! assign_and_f64 {
    ($tr:ident, $f:ident, $atr:ident, $af:ident) => {
        impl $atr for DdJet {
            fn $af(&mut self, r: DdJet) {
                *self = $tr::$f(*self, r);
            }
        }
        impl $tr<f64> for DdJet {
            type Output = DdJet;
            fn $f(self, r: f64) -> DdJet {
                $tr::$f(self, DdJet::constant(Dd::new(r)))
            }
        }
    };
}
assign_and_f64!(Add, add, AddAssign, add_assign);
assign_and_f64!(Sub, sub, SubAssign, sub_assign);
assign_and_f64!(Mul, mul, MulAssign, mul_assign);
assign_and_f64!(Div, div, DivAssign, div_assign);

impl Scalar for DdJet {
    fn cst(v: f64) -> Self {
        DdJet::constant(Dd::new(v))
    }
    fn re(&self) -> f64 {
        self.c[0].to_f64()
    }
    fn powi(self, n: i32) -> Self {
        let mut acc = DdJet::cst(1.0);
        for _ in 0..n.unsigned_abs() {
            acc *= self;
        }
        if n < 0 { DdJet::cst(1.0) / acc } else { acc }
    }
    fn powf(self, _p: f64) -> Self {
        unimplemented!("DdJet::powf")
    }
    fn sqrt(self) -> Self {
        unimplemented!("DdJet::sqrt")
    }
    fn cbrt(self) -> Self {
        unimplemented!("DdJet::cbrt")
    }
    fn sin(self) -> Self {
        self.sin_cos().0
    }
    fn cos(self) -> Self {
        self.sin_cos().1
    }
    fn tan(self) -> Self {
        unimplemented!("DdJet::tan")
    }
    fn exp(self) -> Self {
        unimplemented!("DdJet::exp")
    }
    fn ln(self) -> Self {
        unimplemented!("DdJet::ln")
    }
    /// $s_k = \frac1k\sum_{j=1}^k j a_j c_{k-j}$, $c_k = -\frac1k\sum_{j=1}^k j a_j s_{k-j}$.
    fn sin_cos(self) -> (Self, Self) {
        let (mut s, mut c) = (DdJet::cst(0.0), DdJet::cst(0.0));
        (s.c[0], c.c[0]) = self.c[0].sin_cos();
        for k in 1..DD_CAPACITY {
            let (mut ss, mut cs) = (Dd::default(), Dd::default());
            for j in 1..=k {
                let ja = Dd::new(j as f64).dd_mul(self.c[j]);
                ss = ss.dd_add(ja.dd_mul(c.c[k - j]));
                cs = cs.dd_add(ja.dd_mul(s.c[k - j]));
            }
            s.c[k] = ss.dd_div(Dd::new(k as f64));
            c.c[k] = cs.dd_div(Dd::new(k as f64)).dd_neg();
        }
        (s, c)
    }
}

/// The Taylor coefficients of the flow of `field` through `x0` to `order`
/// (the loop of [`nrfl_core::lie::flow_jets`], in double-double).
pub fn dd_flow_jets(field: &dyn Fn(&[DdJet], &mut [DdJet]), x0: &[Dd], order: usize) -> Vec<DdJet> {
    assert!(order < DD_CAPACITY);
    let n = x0.len();
    let mut x: Vec<DdJet> = x0.iter().map(|&v| DdJet::constant(v)).collect();
    let mut fx = vec![DdJet::cst(0.0); n];
    for k in 0..order {
        field(&x, &mut fx);
        for i in 0..n {
            x[i].c[k + 1] = fx[i].c[k].dd_div(Dd::new((k + 1) as f64));
        }
    }
    x
}

/// $k!$ in double-double (exact: $16! < 2^{53}$).
pub fn dd_factorial(k: usize) -> Dd {
    Dd::new((1..=k).fold(1.0, |a, i| a * i as f64))
}

/// The exact solution of the linear closed loop (25)-(26) for any Hurwitz gains:
/// the chain $\dot z_k = z_{k+1}$, $\dot z_r = -\sum_i l_i z_i$ (`gains` $= l_1..l_r$),
/// advanced by its Taylor series (the matrix exponential, to ~1e-30) in double-double,
/// in coordinates $s_k = z_k/\rho^k$ scaled by $\rho = \max_i l_i^{1/(r-i)}$ (a bound on
/// the poles' size, so the scaled matrix has entries $\le$ binomials) with steps
/// $h \le 1/(2\rho)$. Independent of the ODE solvers; for all poles at $-\lambda$ it
/// agrees with [`crate::brunovsky_solution`].
pub struct ChainSolution {
    rho: f64,
    a_last: Vec<Dd>,
    s: Vec<Dd>,
    t: f64,
}

impl ChainSolution {
    pub fn new(z0: &[f64], gains: &[f64]) -> Self {
        let r = z0.len();
        assert_eq!(gains.len(), r);
        let rho = (0..r).map(|i| gains[i].abs().powf(1.0 / (r - i) as f64)).fold(1.0, f64::max);
        // s_{r-1}' = -sum_i l_i z_i / rho^{r-1} = -sum_i l_i rho^{i-r+1} s_i = rho * a_last . s
        let a_last = (0..r).map(|i| Dd::new(-gains[i] / rho.powi((r - i) as i32))).collect();
        let s = (0..r).map(|k| Dd::new(z0[k]).dd_div(Dd::new(rho.powi(k as i32)))).collect();
        ChainSolution { rho, a_last, s, t: 0.0 }
    }

    /// $z(t)$ for $t \ge$ the last time asked.
    pub fn at(&mut self, t: f64) -> Vec<f64> {
        assert!(t >= self.t);
        let r = self.s.len();
        let steps = ((t - self.t) * self.rho * 2.0).ceil().max(1.0) as usize;
        let h = Dd::new(t - self.t).dd_div(Dd::new(steps as f64));
        let hr = h.dd_mul(Dd::new(self.rho));
        for _ in 0..steps {
            let mut term = self.s.clone();
            let mut sum = self.s.clone();
            for m in 1..200 {
                // term <- (h A / m) term, A = rho * (shift; a_last)
                let mut next = vec![Dd::default(); r];
                next[..r - 1].copy_from_slice(&term[1..r]);
                let mut acc = Dd::default();
                for i in 0..r {
                    acc = acc.dd_add(self.a_last[i].dd_mul(term[i]));
                }
                next[r - 1] = acc;
                let f = hr.dd_div(Dd::new(m as f64));
                let mut big = 0.0f64;
                for k in 0..r {
                    term[k] = next[k].dd_mul(f);
                    sum[k] = sum[k].dd_add(term[k]);
                    big = big.max(term[k].hi.abs() / sum[k].hi.abs().max(1e-300));
                }
                if m > 8 && big < 1e-34 {
                    break;
                }
            }
            self.s = sum;
        }
        self.t = t;
        (0..r).map(|k| self.s[k].dd_mul(Dd::new(self.rho.powi(k as i32))).to_f64()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Arithmetic and sin/cos to ~1e-30: $(1/3)\cdot 3 = 1$, $\sin^2 + \cos^2 = 1$,
    /// $\sin(\pi/6) = 1/2$ (with $\pi/6$ in double-double), and jets of
    /// $\sin(t)$ have coefficients $(-1)^k/(2k+1)!$.
    #[test]
    fn double_double_is_accurate() {
        let third = Dd::new(1.0).dd_div(Dd::new(3.0));
        assert!(third.dd_mul(Dd::new(3.0)).dd_sub(Dd::new(1.0)).to_f64().abs() < 1e-31);
        for &x in &[0.3, -1.7, 2.9, 12.0, -40.5] {
            let (s, c) = Dd::new(x).sin_cos();
            assert!(s.dd_mul(s).dd_add(c.dd_mul(c)).dd_sub(Dd::new(1.0)).to_f64().abs() < 1e-30);
            assert!((s.to_f64() - x.sin()).abs() < 1e-15 && (c.to_f64() - x.cos()).abs() < 1e-15);
        }
        let pi6 = Dd { hi: std::f64::consts::PI, lo: 1.2246467991473532e-16 }.dd_div(Dd::new(6.0));
        assert!(pi6.sin_cos().0.dd_sub(Dd::new(0.5)).to_f64().abs() < 1e-30);
        let mut t = DdJet::cst(0.0);
        t.c[1] = Dd::new(1.0);
        let s = t.sin();
        for k in 0..8 {
            let want = if k % 2 == 0 { 1.0 } else { -1.0 } / dd_factorial(2 * k + 1).to_f64();
            assert!((s.c[2 * k + 1].to_f64() - want).abs() < 1e-16 * want.abs());
        }
    }

    /// The chain solution against the closed form for all poles at -lambda (n = 16).
    #[test]
    fn chain_solution_matches_the_closed_form() {
        let lambda = 6.0;
        let r = 16;
        // gains of (s + lambda)^16: l_i = C(16, i) lambda^(16 - i)
        let mut gains = vec![0.0; r];
        let mut binom = 1.0;
        for i in 0..r {
            gains[i] = binom * lambda.powi((r - i) as i32);
            binom = binom * (r - i) as f64 / (i + 1) as f64;
        }
        let z0: Vec<f64> = (0..r).map(|k| (0.3 - 0.05 * k as f64) * 20f64.powi(k as i32)).collect();
        let mut c = ChainSolution::new(&z0, &gains);
        let norm = z0.iter().map(|v| v * v).sum::<f64>().sqrt();
        for &t in &[0.1, 0.5, 1.0, 3.0, 8.0] {
            let (a, b) = (c.at(t), crate::brunovsky_solution(&z0, lambda, t));
            let e = (0..r).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt() / norm;
            // the closed form (f64) sums terms up to C(15, j) lambda^m |z0_j| / m! that cancel:
            // its own rounding is ~1e-12 relative to |z0| (measured: up to 1.1e-12); 1e-10 is
            // still 1e4 below the 1e-6 the run tests check against either route
            assert!(e < 1e-10, "t = {t}: {e:e}");
        }
    }
}
