//! The `f64` Taylor jet as it was before `nrfl_core::Jet` became generic over its
//! coefficient scalar (issue 9), frozen: the baseline of the `jet_kernel`
//! benchmark and the reference of `tests/jet_f64_bits.rs`, which checks that
//! `Jet<f64>` still computes exactly these bits. Only the names changed
//! (`Jet` -> `BaselineJet`; `JET_CAPACITY` and `factorial` come from nrfl-core);
//! the backstepping law of the flexible-joint robot written on it, as it was,
//! is [`flexjoint2_z_and_v`].

use std::fmt;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use nrfl_core::Scalar;
use nrfl_core::jet::{JET_CAPACITY, factorial};

/// A truncated Taylor series with up to [`JET_CAPACITY`] coefficients.
///
/// Invariant: coefficients at index `>= len` are zero, so jets of different
/// lengths combine exactly (a constant has length 1).
#[derive(Clone, Copy, PartialEq)]
pub struct BaselineJet {
    c: [f64; JET_CAPACITY],
    len: u8,
}

impl fmt::Debug for BaselineJet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "BaselineJet{:?}", self.coeffs())
    }
}

impl BaselineJet {
    /// A constant.
    #[inline]
    pub fn constant(v: f64) -> Self {
        let mut c = [0.0; JET_CAPACITY];
        c[0] = v;
        BaselineJet { c, len: 1 }
    }

    /// The jet $x_0 + t$ with `len` coefficients (an independent variable).
    /// `len` is clamped to `1..=JET_CAPACITY`.
    pub fn variable(x0: f64, len: usize) -> Self {
        let mut j = Self::constant(x0);
        j.len = len.clamp(1, JET_CAPACITY) as u8;
        if j.len > 1 {
            j.c[1] = 1.0;
        }
        j
    }

    /// A jet from coefficients (at most [`JET_CAPACITY`] are used).
    pub fn from_coeffs(coeffs: &[f64]) -> Self {
        let len = coeffs.len().clamp(1, JET_CAPACITY);
        let mut c = [0.0; JET_CAPACITY];
        c[..coeffs.len().min(JET_CAPACITY)].copy_from_slice(&coeffs[..coeffs.len().min(JET_CAPACITY)]);
        BaselineJet { c, len: len as u8 }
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
    pub fn coeffs(&self) -> &[f64] {
        &self.c[..self.len()]
    }

    /// Coefficient $a_k$ (zero beyond the carried length).
    #[inline]
    pub fn coeff(&self, k: usize) -> f64 {
        if k < JET_CAPACITY { self.c[k] } else { 0.0 }
    }

    /// Set coefficient $a_k$, extending the length if needed (ignored past capacity).
    #[inline]
    pub fn set_coeff(&mut self, k: usize, v: f64) {
        if k < JET_CAPACITY {
            self.c[k] = v;
            if k >= self.len() {
                self.len = (k + 1) as u8;
            }
        }
    }

    /// The $k$-th derivative at $t = 0$: $k!\,a_k$.
    pub fn derivative(&self, k: usize) -> f64 {
        self.coeff(k) * factorial(k)
    }

    #[inline]
    fn empty(len: usize) -> Self {
        BaselineJet { c: [0.0; JET_CAPACITY], len: len as u8 }
    }

    /// $y = a^p$ for constant $p$, given $y_0$ (which fixes the real branch):
    /// from $a\,y' = p\,a'\,y$,
    /// $y_k = \frac{1}{k a_0}\sum_{j=1}^{k} ((p+1)j - k)\,a_j\,y_{k-j}$.
    fn pow_with_value(self, p: f64, y0: f64) -> Self {
        let n = self.len();
        let mut y = Self::empty(n);
        y.c[0] = y0;
        let a = &self.c;
        for k in 1..n {
            let mut s = 0.0;
            for j in 1..=k {
                s += ((p + 1.0) * j as f64 - k as f64) * a[j] * y.c[k - j];
            }
            y.c[k] = s / (k as f64 * a[0]);
        }
        y
    }
}

impl Add for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn add(mut self, rhs: BaselineJet) -> BaselineJet {
        let n = self.len().max(rhs.len());
        for k in 0..n {
            self.c[k] += rhs.c[k];
        }
        self.len = n as u8;
        self
    }
}

impl Sub for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn sub(mut self, rhs: BaselineJet) -> BaselineJet {
        let n = self.len().max(rhs.len());
        for k in 0..n {
            self.c[k] -= rhs.c[k];
        }
        self.len = n as u8;
        self
    }
}

impl Mul for BaselineJet {
    type Output = BaselineJet;
    /// Cauchy product $c_k = \sum_{j=0}^k a_j b_{k-j}$.
    #[inline]
    fn mul(self, rhs: BaselineJet) -> BaselineJet {
        let n = self.len().max(rhs.len());
        let mut out = BaselineJet::empty(n);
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
                let mut s = 0.0;
                for j in 0..=k {
                    s += self.c[j] * rhs.c[k - j];
                }
                out.c[k] = s;
            }
        }
        out
    }
}

impl Div for BaselineJet {
    type Output = BaselineJet;
    /// $c_k = (a_k - \sum_{j=0}^{k-1} c_j b_{k-j}) / b_0$.
    #[inline]
    fn div(self, rhs: BaselineJet) -> BaselineJet {
        let n = self.len().max(rhs.len());
        let mut out = BaselineJet::empty(n);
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

impl Neg for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn neg(mut self) -> BaselineJet {
        for k in 0..self.len() {
            self.c[k] = -self.c[k];
        }
        self
    }
}

impl Add<f64> for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn add(mut self, rhs: f64) -> BaselineJet {
        self.c[0] += rhs;
        self
    }
}
impl Sub<f64> for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn sub(mut self, rhs: f64) -> BaselineJet {
        self.c[0] -= rhs;
        self
    }
}
impl Mul<f64> for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn mul(mut self, rhs: f64) -> BaselineJet {
        for k in 0..self.len() {
            self.c[k] *= rhs;
        }
        self
    }
}
impl Div<f64> for BaselineJet {
    type Output = BaselineJet;
    #[inline]
    fn div(self, rhs: f64) -> BaselineJet {
        self * (1.0 / rhs)
    }
}

macro_rules! assign_ops {
    ($($tr:ident $m:ident $op:tt),*) => {$(
        impl $tr for BaselineJet { #[inline] fn $m(&mut self, rhs: BaselineJet) { *self = *self $op rhs; } }
        impl $tr<f64> for BaselineJet { #[inline] fn $m(&mut self, rhs: f64) { *self = *self $op rhs; } }
    )*};
}
assign_ops!(AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *, DivAssign div_assign /);

impl Scalar for BaselineJet {
    #[inline]
    fn cst(v: f64) -> Self {
        BaselineJet::constant(v)
    }
    #[inline]
    fn re(&self) -> f64 {
        self.c[0]
    }

    /// Binary powering: exact for $a_0 = 0$ too, where the $a^p$ recurrence divides by $a_0$.
    fn powi(self, n: i32) -> Self {
        let mut base = self;
        let mut e = n.unsigned_abs();
        let mut acc = BaselineJet::constant(1.0);
        while e > 0 {
            if e & 1 == 1 {
                acc *= base;
            }
            e >>= 1;
            if e > 0 {
                base = base * base;
            }
        }
        if n < 0 { BaselineJet::constant(1.0) / acc } else { acc }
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
        let mut y = BaselineJet::empty(n);
        y.c[0] = self.c[0].sqrt();
        for k in 1..n {
            let mut s = self.c[k];
            for j in 1..k {
                s -= y.c[j] * y.c[k - j];
            }
            y.c[k] = s / (2.0 * y.c[0]);
        }
        y
    }

    /// Real cube root: the $a^{1/3}$ recurrence holds on the real branch through
    /// $y_0 = \sqrt[3]{a_0}$, negative for negative $a_0$.
    fn cbrt(self) -> Self {
        self.pow_with_value(1.0 / 3.0, self.c[0].cbrt())
    }

    fn root(self, n: u32) -> Self {
        match n {
            1 => self,
            2 => self.sqrt(),
            _ => {
                let a0 = self.c[0];
                let y0 = if n % 2 == 1 && a0 < 0.0 { -(-a0).powf(1.0 / n as f64) } else { a0.powf(1.0 / n as f64) };
                self.pow_with_value(1.0 / n as f64, y0)
            }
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
        let (mut s, mut c) = (BaselineJet::empty(n), BaselineJet::empty(n));
        (s.c[0], c.c[0]) = self.c[0].sin_cos();
        for k in 1..n {
            let (mut ss, mut cs) = (0.0, 0.0);
            for j in 1..=k {
                let ja = j as f64 * self.c[j];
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
        let (mut y, mut w) = (BaselineJet::empty(n), BaselineJet::empty(n));
        y.c[0] = self.c[0].tan();
        w.c[0] = 1.0 + y.c[0] * y.c[0];
        for k in 1..n {
            let mut s = 0.0;
            for j in 1..=k {
                s += j as f64 * self.c[j] * w.c[k - j];
            }
            y.c[k] = s / k as f64;
            let mut q = 0.0;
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
        let mut y = BaselineJet::empty(n);
        y.c[0] = self.c[0].exp();
        for k in 1..n {
            let mut s = 0.0;
            for j in 1..=k {
                s += j as f64 * self.c[j] * y.c[k - j];
            }
            y.c[k] = s / k as f64;
        }
        y
    }

    /// $y_k = (a_k - \frac1k\sum_{j=1}^{k-1} j\,y_j\,a_{k-j}) / a_0$.
    fn ln(self) -> Self {
        let n = self.len();
        let mut y = BaselineJet::empty(n);
        y.c[0] = self.c[0].ln();
        for k in 1..n {
            let mut s = 0.0;
            for j in 1..k {
                s += j as f64 * y.c[j] * self.c[k - j];
            }
            y.c[k] = (self.c[k] - s / k as f64) / self.c[0];
        }
        y
    }
}

/// The flexible-joint robot's backstepping $z_1..z_8$ and $v = \alpha_8$ for step
/// regulation, as `FlexJoint2Backstepping::z_and_v` computed them on the `f64`
/// jet (gains $c_i$, step scales $\sigma_i$, bandwidth $\omega$ given).
pub fn flexjoint2_z_and_v(p: &nrfl_models::FlexJoint2, gains: &[f64; 8], sg: &[f64; 8], w: f64, x: &[f64]) -> ([f64; 8], f64) {
    use nrfl_controllers::backstepping::flexjoint2::{chain_rhs, chain_state, rho};
    const ORDER: usize = 8;
    let derivative_series = |a: &BaselineJet| {
        let mut d = BaselineJet::from_coeffs(&[0.0; ORDER]);
        for k in 0..ORDER - 1 {
            d.set_coeff(k, a.coeff(k + 1) * (k + 1) as f64);
        }
        d
    };
    // flow_series
    let xi0 = chain_state(x);
    let mut xi: [BaselineJet; 8] = std::array::from_fn(|i| {
        let mut c = [0.0; ORDER];
        c[0] = xi0[i];
        BaselineJet::from_coeffs(&c)
    });
    for _ in 0..ORDER - 1 {
        let f = chain_rhs(p, &xi, xi[7]);
        let mut next = xi;
        for i in 0..7 {
            for k in 0..ORDER - 1 {
                next[i].set_coeff(k + 1, f[i].coeff(k) / (k + 1) as f64);
            }
        }
        xi = next;
    }
    // z_and_v_at, step regulation
    let (r1, r2) = rho(p, &xi);
    let xs: [BaselineJet; 8] = std::array::from_fn(|i| xi[i] * sg[i]);
    let zero = BaselineJet::from_coeffs(&[0.0; ORDER]);
    let f = [zero, zero, zero, r1 * sg[3], zero, r2 * sg[5], zero, zero];
    let mut z = [zero; 8];
    let (mut alpha_prev, alpha_dot) = (zero, zero);
    for i in 0..8 {
        z[i] = xs[i] - alpha_prev;
        let da = if i == 0 { alpha_dot } else { derivative_series(&alpha_prev) };
        let mut next = -f[i] + da - z[i] * gains[i];
        if i > 0 {
            next -= z[i - 1] * w;
        }
        alpha_prev = next / if i < 7 { w } else { sg[7] };
    }
    (std::array::from_fn(|i| z[i].coeff(0)), alpha_prev.coeff(0))
}
