//! Truncated Taylor series ("jets") for Taylor-mode automatic differentiation.
//!
//! A [`Jet`] holds the coefficients $a_0, \dots, a_{n-1}$ of
//! $a(t) = \sum_k a_k t^k + O(t^n)$, with $n \le$ [`JET_CAPACITY`] (order 16).
//! Elementary functions use the classical recurrences (Griewank & Walther,
//! *Evaluating Derivatives*, ch. 13): one coefficient costs $O(k)$, a whole
//! jet $O(n^2)$.
//!
//! The coefficients are any [`Scalar`] `S` (default `f64`): `Jet<Dual64>`
//! differentiates a series, `Jet<Lanes<8>>` expands eight points at once, and a
//! tracing scalar records the whole recurrence as a straight-line tape. Every
//! operation performs, on the coefficients, exactly the `f64` operations of
//! `Jet<f64>` in the same order, so `Jet<Lanes<L>>` reproduces `Jet<f64>` lane
//! by lane, bit for bit. The recurrences read no coefficient value (no
//! shortcut on a zero coefficient): only the length, which is structural.
//! The one value test is the sign of an odd root's argument, and it is left to
//! the coefficient scalar ([`Scalar::root_powf`]), which `Lanes` answers lane by lane.
//!
//! Written by hand: the only Taylor-mode crate found (echidna, first released
//! 2026) is young and fixes the order at compile time, while the Lie-derivative
//! engine wants a runtime order (cost adapts to the relative degree) and real
//! odd roots of negative numbers ($x_5^{1/3}$ of the chained-form paper).

use std::fmt;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::scalar::Scalar;

/// Number of stored coefficients: orders 0..=16.
pub const JET_CAPACITY: usize = 17;

/// A truncated Taylor series with up to [`JET_CAPACITY`] coefficients of type `S`.
///
/// Invariant: coefficients at index `>= len` are zero (`S::zero()`), so jets of
/// different lengths combine exactly (a constant has length 1).
#[derive(Clone, Copy, PartialEq)]
pub struct Jet<S = f64> {
    c: [S; JET_CAPACITY],
    len: u8,
}

impl<S: fmt::Debug> fmt::Debug for Jet<S> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Jet{:?}", &self.c[..self.len as usize])
    }
}

impl<S: Scalar> Jet<S> {
    /// A constant.
    #[inline]
    pub fn constant(v: S) -> Self {
        let mut c = [S::zero(); JET_CAPACITY];
        c[0] = v;
        Jet { c, len: 1 }
    }

    /// The jet $x_0 + t$ with `len` coefficients (an independent variable).
    /// `len` is clamped to `1..=JET_CAPACITY`.
    pub fn variable(x0: S, len: usize) -> Self {
        let mut j = Self::constant(x0);
        j.len = len.clamp(1, JET_CAPACITY) as u8;
        if j.len > 1 {
            j.c[1] = S::one();
        }
        j
    }

    /// A jet from coefficients (at most [`JET_CAPACITY`] are used).
    pub fn from_coeffs(coeffs: &[S]) -> Self {
        let len = coeffs.len().clamp(1, JET_CAPACITY);
        let mut c = [S::zero(); JET_CAPACITY];
        c[..coeffs.len().min(JET_CAPACITY)].copy_from_slice(&coeffs[..coeffs.len().min(JET_CAPACITY)]);
        Jet { c, len: len as u8 }
    }

    /// Number of coefficients carried.
    #[inline]
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Always false: a jet carries at least its value.
    #[inline]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The coefficients $a_0, \dots, a_{n-1}$.
    #[inline]
    pub fn coeffs(&self) -> &[S] {
        &self.c[..self.len()]
    }

    /// Coefficient $a_k$ (zero beyond the carried length).
    #[inline]
    pub fn coeff(&self, k: usize) -> S {
        if k < JET_CAPACITY { self.c[k] } else { S::zero() }
    }

    /// Set coefficient $a_k$, extending the length if needed (ignored past capacity).
    #[inline]
    pub fn set_coeff(&mut self, k: usize, v: S) {
        if k < JET_CAPACITY {
            self.c[k] = v;
            if k >= self.len() {
                self.len = (k + 1) as u8;
            }
        }
    }

    /// The $k$-th derivative at $t = 0$: $k!\,a_k$.
    pub fn derivative(&self, k: usize) -> S {
        self.coeff(k) * factorial(k)
    }

    /// `len` zero coefficients.
    #[inline]
    fn empty(len: usize) -> Self {
        Jet { c: [S::zero(); JET_CAPACITY], len: len as u8 }
    }

    /// $y = a^p$ for constant $p$, given $y_0$ (which fixes the real branch):
    /// from $a\,y' = p\,a'\,y$,
    /// $y_k = \frac{1}{k a_0}\sum_{j=1}^{k} ((p+1)j - k)\,a_j\,y_{k-j}$.
    fn pow_with_value(self, p: f64, y0: S) -> Self {
        let n = self.len();
        let mut y = Self::empty(n);
        y.c[0] = y0;
        let a = &self.c;
        for k in 1..n {
            let mut s = S::zero();
            for j in 1..=k {
                s += a[j] * ((p + 1.0) * j as f64 - k as f64) * y.c[k - j];
            }
            y.c[k] = s / (a[0] * k as f64);
        }
        y
    }
}

/// $k!$ as f64 (exact up to 22!).
pub fn factorial(k: usize) -> f64 {
    (1..=k).fold(1.0, |acc, i| acc * i as f64)
}

impl<S: Scalar> Add for Jet<S> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: Self) -> Self {
        let n = self.len().max(rhs.len());
        for k in 0..n {
            self.c[k] += rhs.c[k];
        }
        self.len = n as u8;
        self
    }
}

impl<S: Scalar> Sub for Jet<S> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: Self) -> Self {
        let n = self.len().max(rhs.len());
        for k in 0..n {
            self.c[k] -= rhs.c[k];
        }
        self.len = n as u8;
        self
    }
}

impl<S: Scalar> Mul for Jet<S> {
    type Output = Self;
    /// Cauchy product $c_k = \sum_{j=0}^k a_j b_{k-j}$ (a constant factor, told by
    /// its length, scales instead).
    #[inline]
    fn mul(self, rhs: Self) -> Self {
        let n = self.len().max(rhs.len());
        let mut out = Self::empty(n);
        if self.len() == 1 {
            for k in 0..n {
                out.c[k] = self.c[0] * rhs.c[k];
            }
        } else if rhs.len() == 1 {
            for k in 0..n {
                out.c[k] = self.c[k] * rhs.c[0];
            }
        } else {
            for k in 0..n {
                let mut s = S::zero();
                for j in 0..=k {
                    s += self.c[j] * rhs.c[k - j];
                }
                out.c[k] = s;
            }
        }
        out
    }
}

impl<S: Scalar> Div for Jet<S> {
    type Output = Self;
    /// $c_k = (a_k - \sum_{j=0}^{k-1} c_j b_{k-j}) / b_0$.
    #[inline]
    fn div(self, rhs: Self) -> Self {
        let n = self.len().max(rhs.len());
        let mut out = Self::empty(n);
        let b0 = rhs.c[0];
        for k in 0..n {
            let mut s = self.c[k];
            for j in 0..k {
                s -= out.c[j] * rhs.c[k - j];
            }
            out.c[k] = s / b0;
        }
        out
    }
}

impl<S: Scalar> Neg for Jet<S> {
    type Output = Self;
    #[inline]
    fn neg(mut self) -> Self {
        for k in 0..self.len() {
            self.c[k] = -self.c[k];
        }
        self
    }
}

impl<S: Scalar> Add<f64> for Jet<S> {
    type Output = Self;
    #[inline]
    fn add(mut self, rhs: f64) -> Self {
        self.c[0] = self.c[0] + rhs;
        self
    }
}
impl<S: Scalar> Sub<f64> for Jet<S> {
    type Output = Self;
    #[inline]
    fn sub(mut self, rhs: f64) -> Self {
        self.c[0] = self.c[0] - rhs;
        self
    }
}
impl<S: Scalar> Mul<f64> for Jet<S> {
    type Output = Self;
    #[inline]
    fn mul(mut self, rhs: f64) -> Self {
        for k in 0..self.len() {
            self.c[k] = self.c[k] * rhs;
        }
        self
    }
}
impl<S: Scalar> Div<f64> for Jet<S> {
    type Output = Self;
    /// A product with $1/r$ (one division, as for `f64` jets before they were generic).
    #[inline]
    fn div(self, rhs: f64) -> Self {
        self * (1.0 / rhs)
    }
}

macro_rules! assign_ops {
    ($($tr:ident $m:ident $op:tt),*) => {$(
        impl<S: Scalar> $tr for Jet<S> { #[inline] fn $m(&mut self, rhs: Self) { *self = *self $op rhs; } }
        impl<S: Scalar> $tr<f64> for Jet<S> { #[inline] fn $m(&mut self, rhs: f64) { *self = *self $op rhs; } }
    )*};
}
assign_ops!(AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *, DivAssign div_assign /);

impl<S: Scalar> Scalar for Jet<S> {
    #[inline]
    fn cst(v: f64) -> Self {
        Jet::constant(S::cst(v))
    }
    /// The value part's value: `re()` of $a_0$.
    #[inline]
    fn re(&self) -> f64 {
        self.c[0].re()
    }

    /// Binary powering: exact for $a_0 = 0$ too, where the $a^p$ recurrence divides by $a_0$.
    fn powi(self, n: i32) -> Self {
        let mut base = self;
        let mut e = n.unsigned_abs();
        let mut acc = Self::one();
        while e > 0 {
            if e & 1 == 1 {
                acc *= base;
            }
            e >>= 1;
            if e > 0 {
                base = base * base;
            }
        }
        if n < 0 { Self::one() / acc } else { acc }
    }

    fn powf(self, p: f64) -> Self {
        if p.fract() == 0.0 && p.abs() < i32::MAX as f64 {
            return self.powi(p as i32);
        }
        self.pow_with_value(p, self.c[0].powf(p))
    }

    /// $y_k = (a_k - \sum_{j=1}^{k-1} y_j y_{k-j}) / (2 y_0)$.
    fn sqrt(self) -> Self {
        let n = self.len();
        let mut y = Self::empty(n);
        y.c[0] = self.c[0].sqrt();
        for k in 1..n {
            let mut s = self.c[k];
            for j in 1..k {
                s -= y.c[j] * y.c[k - j];
            }
            y.c[k] = s / (y.c[0] * 2.0);
        }
        y
    }

    /// Real cube root: the $a^{1/3}$ recurrence holds on the real branch through
    /// $y_0 = a_0^{1/3}$, negative for negative $a_0$. $y_0$ is the correctly
    /// rounded root ([`Scalar::cbrt_correctly_rounded`]), as jets always took it.
    fn cbrt(self) -> Self {
        self.pow_with_value(1.0 / 3.0, self.c[0].cbrt_correctly_rounded())
    }

    /// $y_0 = a_0^{1/n}$ through `powf` ([`Scalar::root_powf`]: real for odd $n$
    /// and negative $a_0$), then the $a^{1/n}$ recurrence. $n = 3$ too: a jet's
    /// `root(3)` is `powf`'s $a_0^{1/3}$, not its [`cbrt`](Scalar::cbrt).
    fn root(self, n: u32) -> Self {
        match n {
            1 => self,
            2 => self.sqrt(),
            _ => self.pow_with_value(1.0 / n as f64, self.c[0].root_powf(n)),
        }
    }

    fn sin(self) -> Self {
        self.sin_cos().0
    }
    fn cos(self) -> Self {
        self.sin_cos().1
    }

    /// $s' = c\,a'$, $c' = -s\,a'$: $s_k = \frac1k\sum_{j=1}^k j a_j c_{k-j}$,
    /// $c_k = -\frac1k\sum_{j=1}^k j a_j s_{k-j}$.
    fn sin_cos(self) -> (Self, Self) {
        let n = self.len();
        let (mut s, mut c) = (Self::empty(n), Self::empty(n));
        (s.c[0], c.c[0]) = self.c[0].sin_cos();
        for k in 1..n {
            let (mut ss, mut cs) = (S::zero(), S::zero());
            for j in 1..=k {
                let ja = self.c[j] * j as f64;
                ss += ja * c.c[k - j];
                cs += ja * s.c[k - j];
            }
            s.c[k] = ss / k as f64;
            c.c[k] = -cs / k as f64;
        }
        (s, c)
    }

    /// $y' = (1 + y^2)\,a'$ with $w = 1 + y^2$ built alongside.
    fn tan(self) -> Self {
        let n = self.len();
        let (mut y, mut w) = (Self::empty(n), Self::empty(n));
        y.c[0] = self.c[0].tan();
        w.c[0] = y.c[0] * y.c[0] + 1.0;
        for k in 1..n {
            let mut s = S::zero();
            for j in 1..=k {
                s += self.c[j] * j as f64 * w.c[k - j];
            }
            y.c[k] = s / k as f64;
            let mut q = S::zero();
            for j in 0..=k {
                q += y.c[j] * y.c[k - j];
            }
            w.c[k] = q;
        }
        y
    }

    /// $y_k = \frac1k \sum_{j=1}^k j a_j y_{k-j}$.
    fn exp(self) -> Self {
        let n = self.len();
        let mut y = Self::empty(n);
        y.c[0] = self.c[0].exp();
        for k in 1..n {
            let mut s = S::zero();
            for j in 1..=k {
                s += self.c[j] * j as f64 * y.c[k - j];
            }
            y.c[k] = s / k as f64;
        }
        y
    }

    /// $y_k = (a_k - \frac1k\sum_{j=1}^{k-1} j\,y_j\,a_{k-j}) / a_0$.
    fn ln(self) -> Self {
        let n = self.len();
        let mut y = Self::empty(n);
        y.c[0] = self.c[0].ln();
        for k in 1..n {
            let mut s = S::zero();
            for j in 1..k {
                s += y.c[j] * j as f64 * self.c[k - j];
            }
            y.c[k] = (self.c[k] - s / k as f64) / self.c[0];
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = JET_CAPACITY;

    fn t_var(x0: f64) -> Jet {
        Jet::variable(x0, N)
    }

    /// Coefficient-wise comparison with a known series, relative to the
    /// coefficient scale: every recurrence is a short sum of O(k) products, so
    /// 1e-12 leaves room for ~16 orders of cancellation-free accumulation.
    fn assert_series(j: Jet, expected: impl Fn(usize) -> f64, what: &str) {
        for k in 0..N {
            let e = expected(k);
            let got = j.coeff(k);
            assert!((got - e).abs() <= 1e-12 * (1.0 + e.abs()), "{what}: coefficient {k}: got {got}, expected {e}");
        }
    }

    fn binom_general(p: f64, k: usize) -> f64 {
        (0..k).fold(1.0, |acc, i| acc * (p - i as f64) / (i as f64 + 1.0))
    }

    #[test]
    fn exp_ln_sin_cos_match_known_series_at_zero() {
        let t = t_var(0.0);
        assert_series(t.exp(), |k| 1.0 / factorial(k), "exp(t)");
        assert_series((t + 1.0).ln(), |k| if k == 0 { 0.0 } else { (-1f64).powi(k as i32 + 1) / k as f64 }, "ln(1+t)");
        assert_series(t.sin(), |k| if k % 2 == 1 { (-1f64).powi((k / 2) as i32) / factorial(k) } else { 0.0 }, "sin t");
        assert_series(t.cos(), |k| if k % 2 == 0 { (-1f64).powi((k / 2) as i32) / factorial(k) } else { 0.0 }, "cos t");
    }

    #[test]
    fn powers_and_roots_match_binomial_series() {
        let t = t_var(0.0);
        // (1+t)^p = sum binom(p, k) t^k
        for &p in &[0.5, 1.0 / 3.0, -2.0 / 3.0, 2.5] {
            assert_series((t + 1.0).powf(p), |k| binom_general(p, k), "(1+t)^p");
        }
        assert_series((t + 1.0).sqrt(), |k| binom_general(0.5, k), "sqrt(1+t)");
        assert_series((t + 1.0).cbrt(), |k| binom_general(1.0 / 3.0, k), "cbrt(1+t)");
        // real odd root of a negative argument: cbrt(-8 + t) = -2 cbrt(1 - t/8)
        let neg = (t - 8.0).cbrt();
        assert_series(neg, |k| -2.0 * binom_general(1.0 / 3.0, k) * (-1.0f64 / 8.0).powi(k as i32), "cbrt(-8+t)");
        let r5 = (t - 32.0).root(5);
        assert_series(r5, |k| -2.0 * binom_general(0.2, k) * (-1.0f64 / 32.0).powi(k as i32), "root5(-32+t)");
        // powi through zero value: t^3
        assert_series(t.powi(3), |k| if k == 3 { 1.0 } else { 0.0 }, "t^3");
        assert_series((t + 2.0).powi(-1), |k| 0.5 * (-0.5f64).powi(k as i32), "1/(2+t)");
    }

    #[test]
    fn tan_and_division_satisfy_identities() {
        let t = t_var(0.3);
        let a = (t * 0.7 + t.sin()).exp() * 0.4; // a generic non-polynomial jet, value 0.66 (far from tan poles)
        let lhs = a.tan() * a.cos();
        let rhs = a.sin();
        for k in 0..N {
            assert!((lhs.coeff(k) - rhs.coeff(k)).abs() < 1e-10 * (1.0 + rhs.coeff(k).abs()));
        }
        let q = (a / (t + 3.0)) * (t + 3.0);
        for k in 0..N {
            assert!((q.coeff(k) - a.coeff(k)).abs() < 1e-11 * (1.0 + a.coeff(k).abs()));
        }
        let l = a.ln().exp();
        for k in 0..N {
            assert!((l.coeff(k) - a.coeff(k)).abs() < 1e-10 * (1.0 + a.coeff(k).abs()));
        }
    }

    #[test]
    fn derivatives_agree_with_dual_numbers() {
        use crate::scalar::Dual64;
        fn g<S: Scalar>(x: S) -> S {
            (x * x + 1.0).sqrt() * x.tan() - x.pow_ratio(7, 3) / (x.exp() + 2.0)
        }
        for &x0 in &[-1.1, 0.2, 0.9] {
            let jet = g(Jet::variable(x0, 2));
            let dual = g(Dual64::new(x0, 1.0));
            assert!((jet.coeff(0) - dual.re).abs() < 1e-14);
            assert!((jet.coeff(1) - dual.eps).abs() < 1e-13 * (1.0 + dual.eps.abs()));
        }
    }

    #[test]
    fn mixed_lengths_combine_exactly() {
        let a = Jet::variable(1.0, 4);
        let b = Jet::constant(2.0);
        let c = a * b + b;
        assert_eq!(c.coeffs(), &[4.0, 2.0, 0.0, 0.0]);
    }

    // ---- generic coefficients: every operation on `Jet<Lanes<8>>` and `Jet<Dual64>` against `Jet<f64>` ----

    /// xorshift64, uniform in [-1, 1).
    fn pseudo(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// A composite touching every rule, the odd roots of negative values included.
    fn composite<S: Scalar>(x: S) -> S {
        let a = x.sin() * x.cbrt() + (x * 0.5).exp() / (x.powi(2) + 1.0) - x.pow_ratio(5, 3);
        let b = (x * x + 2.0).sqrt() * (x * 0.3).tan() + (x * x + 0.5).ln() * x.cos() - x.root(5) * x.powi(-2);
        let c = (x * x + 1.5).powf(0.7) - x.recip() + x.sin_cos().1 * x.powf(3.0);
        a * b - c / (b * b + 1.0)
    }

    /// The operations under test, by number, and whether the argument `a` needs a
    /// positive value part (`true`: sqrt, ln, non-integer powers) or may have
    /// either sign (at least 0.3 away from zero, at most 1.2, inside tan's poles).
    /// `b` always has a value part in [0.5, 1.5] (a divisor).
    const OPS: [(&str, bool); 31] = [
        ("a + b", false),
        ("a - b", false),
        ("a * b", false),
        ("a / b", false),
        ("-a", false),
        ("a + 2.5", false),
        ("a - 0.7", false),
        ("a * 1.3", false),
        ("a / 0.3", false),
        ("assign ops", false),
        ("powi(3)", false),
        ("powi(-2)", false),
        ("powi(0)", false),
        ("powf(0.7)", true),
        ("powf(-1.5)", true),
        ("powf(2.0)", false),
        ("sqrt", true),
        ("cbrt", false),
        ("root(3)", false),
        ("root(5)", false),
        ("root(4)", true),
        ("pow_ratio(5, 3)", false),
        ("sin", false),
        ("cos", false),
        ("sin_cos", false),
        ("tan", false),
        ("exp", false),
        ("ln", true),
        ("recip", false),
        ("constant factors", false),
        ("composite", false),
    ];

    fn apply<S: Scalar>(op: usize, a: Jet<S>, b: Jet<S>) -> Jet<S> {
        match op {
            0 => a + b,
            1 => a - b,
            2 => a * b,
            3 => a / b,
            4 => -a,
            5 => a + 2.5,
            6 => a - 0.7,
            7 => a * 1.3,
            8 => a / 0.3,
            9 => {
                let mut c = a;
                c += b;
                c -= a * 0.5;
                c *= b;
                c /= b + 1.0;
                c += 0.25;
                c -= 1.5;
                c *= -2.0;
                c /= 3.0;
                c
            }
            10 => a.powi(3),
            11 => a.powi(-2),
            12 => a.powi(0),
            13 => a.powf(0.7),
            14 => a.powf(-1.5),
            15 => a.powf(2.0),
            16 => a.sqrt(),
            17 => a.cbrt(),
            18 => a.root(3),
            19 => a.root(5),
            20 => a.root(4),
            21 => a.pow_ratio(5, 3),
            22 => a.sin(),
            23 => a.cos(),
            24 => {
                let (s, c) = a.sin_cos();
                s - c * 2.0
            }
            25 => a.tan(),
            26 => a.exp(),
            27 => a.ln(),
            28 => a.recip(),
            // the length-1 shortcuts of the product
            29 => a * Jet::constant(b.coeff(0)) + Jet::constant(a.coeff(0)) * b,
            _ => composite(a),
        }
    }

    /// (length of `a`, length of `b`): equal, mixed both ways, constants, full capacity.
    const LENGTHS: [(usize, usize); 5] = [(1, 1), (6, 4), (4, 9), (11, 1), (N, N)];

    /// Random coefficients of `a` for `op` (value part of the given sign, see [`OPS`]) and of `b`.
    fn random_args(seed: &mut u64, op: usize, negative: bool, (la, lb): (usize, usize)) -> (Vec<f64>, Vec<f64>) {
        let mut a: Vec<f64> = (0..la).map(|_| 0.3 * pseudo(seed)).collect();
        let mag = if OPS[op].1 { 0.3 + 1.5 * (pseudo(seed) + 1.0) / 2.0 } else { 0.3 + 0.9 * (pseudo(seed) + 1.0) / 2.0 };
        a[0] = if negative && !OPS[op].1 { -mag } else { mag };
        let mut b: Vec<f64> = (0..lb).map(|_| 0.3 * pseudo(seed)).collect();
        b[0] = 1.0 + 0.5 * pseudo(seed);
        (a, b)
    }

    /// `Jet<Lanes<8>>` is `Jet<f64>` in every lane, bit for bit, for every operation
    /// and every mix of lengths: the property batched Taylor-mode laws need. Lanes
    /// alternate the sign of `a`'s value part, so one lane jet holds both real
    /// branches of the odd roots (`root_powf` tests the sign lane by lane).
    #[test]
    fn lane_jets_are_f64_jets_lane_by_lane() {
        use crate::lanes::Lanes;
        const L: usize = 8;
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        for &lens in &LENGTHS {
            for (op, (name, _)) in OPS.iter().enumerate() {
                let args: Vec<(Vec<f64>, Vec<f64>)> = (0..L).map(|l| random_args(&mut seed, op, l % 2 == 1, lens)).collect();
                // lane l of coefficient i is coefficient i of lane l's jet
                let lane_jet = |per_lane: Vec<&Vec<f64>>| -> Jet<Lanes<L>> {
                    let n = per_lane[0].len();
                    Jet::from_coeffs(&(0..n).map(|i| Lanes(std::array::from_fn(|l| per_lane[l][i]))).collect::<Vec<_>>())
                };
                let out = apply(op, lane_jet(args.iter().map(|p| &p.0).collect()), lane_jet(args.iter().map(|p| &p.1).collect()));
                for (l, (a, b)) in args.iter().enumerate() {
                    let want = apply(op, Jet::from_coeffs(a), Jet::from_coeffs(b));
                    assert_eq!(out.len(), want.len(), "{name} {lens:?}: length");
                    for k in 0..N {
                        let (got, w) = (out.coeff(k).0[l], want.coeff(k));
                        assert!(w.is_finite(), "{name} {lens:?} lane {l}: coefficient {k} = {w} (domain)");
                        assert_eq!(got.to_bits(), w.to_bits(), "{name} {lens:?} lane {l}: coefficient {k}: {got} vs {w}");
                    }
                }
            }
        }
    }

    /// Operations whose `Jet<Dual64>` value part is `Jet<f64>`'s bit for bit:
    /// those whose coefficient steps num-dual evaluates as `f64` does (sums,
    /// products, divisions by an `f64`, `sin_cos`, `exp`). The others divide by a
    /// dual (num-dual's `re` of $a/b$ is $a \cdot (1/b)$), take a `powf` (num-dual:
    /// $x^{p-3}\,x\,x\,x$) or a `tan` (num-dual: $\sin/\cos$): a few ulp apart.
    fn dual_value_is_exact(op: usize) -> bool {
        matches!(op, 0..=2 | 4..=8 | 10 | 12 | 15 | 22..=24 | 26 | 29)
    }

    /// `Jet<Dual64>` at the coefficients $a_k + \varepsilon\,\delta a_k$, $b_k + \varepsilon\,\delta b_k$:
    /// - the value parts are `Jet<f64>` at $a, b$: bit for bit where num-dual computes
    ///   as `f64` does ([`dual_value_is_exact`]), else within 1e-13 of the jet's largest
    ///   coefficient (a few ulp at the value part, carried through at most 16 steps of
    ///   O(1) recurrences; measured worst 1.8e-15);
    /// - the dual parts are the directional derivative $\frac{d}{ds} g(a + s\,\delta a)$,
    ///   coefficient by coefficient, against the fourth-order central difference of
    ///   `Jet<f64>` evaluations with $h = 3 \cdot 10^{-4}$, between truncation $O(h^4)$ times the
    ///   fifth $s$-derivative (tangents of size 0.3, value parts at least 0.3 from the poles)
    ///   and rounding $\sim 10^{-16}\,|g|/h$: measured worst 6e-12 of the largest derivative
    ///   (1.2e-10 at $h = 10^{-3}$, 1.5e-11 at $10^{-4}$). 1e-9 leaves a factor 150 and still
    ///   catches a wrong rule, which is off by O(1) of the scale.
    #[test]
    fn dual_jets_carry_the_directional_derivative() {
        use crate::scalar::Dual64;
        let mut seed = 0x5DEE_CE66_D1CE_4E5Bu64;
        let (mut worst_value, mut worst_dual) = (0.0f64, 0.0f64);
        for &lens in &LENGTHS {
            for (op, (name, _)) in OPS.iter().enumerate() {
                for negative in [false, true] {
                    let (a, b) = random_args(&mut seed, op, negative, lens);
                    let da: Vec<f64> = a.iter().map(|_| 0.3 * pseudo(&mut seed)).collect();
                    let db: Vec<f64> = b.iter().map(|_| 0.3 * pseudo(&mut seed)).collect();
                    let dual =
                        |v: &[f64], d: &[f64]| Jet::from_coeffs(&v.iter().zip(d).map(|(&v, &d)| Dual64::new(v, d)).collect::<Vec<_>>());
                    let out = apply(op, dual(&a, &da), dual(&b, &db));
                    let at = |s: f64| {
                        let shift = |v: &[f64], d: &[f64]| Jet::from_coeffs(&v.iter().zip(d).map(|(v, d)| v + s * d).collect::<Vec<_>>());
                        apply(op, shift(&a, &da), shift(&b, &db))
                    };
                    let want = at(0.0);
                    assert_eq!(out.len(), want.len(), "{name} {lens:?}: length");
                    let scale = (0..N).map(|k| want.coeff(k).abs()).fold(1.0, f64::max);
                    let h = 3e-4;
                    let (p1, m1, p2, m2) = (at(h), at(-h), at(2.0 * h), at(-2.0 * h));
                    let dscale = (0..N).map(|k| out.coeff(k).eps.abs()).fold(1.0, f64::max);
                    for k in 0..N {
                        let (got, w) = (out.coeff(k), want.coeff(k));
                        if dual_value_is_exact(op) {
                            assert_eq!(got.re.to_bits(), w.to_bits(), "{name} {lens:?}: value of coefficient {k}: {} vs {w}", got.re);
                        } else {
                            let err = (got.re - w).abs() / scale;
                            worst_value = worst_value.max(err);
                            assert!(err < 1e-13, "{name} {lens:?}: value of coefficient {k}: {} vs {w}", got.re);
                        }
                        let fd = (8.0 * (p1.coeff(k) - m1.coeff(k)) - (p2.coeff(k) - m2.coeff(k))) / (12.0 * h);
                        let err = (got.eps - fd).abs() / dscale;
                        worst_dual = worst_dual.max(err);
                        assert!(err < 1e-9, "{name} {lens:?}: derivative of coefficient {k}: {} vs fd {fd} (scale {dscale})", got.eps);
                    }
                }
            }
        }
        eprintln!("worst value error {worst_value:e}, worst derivative error {worst_dual:e}");
    }
}
