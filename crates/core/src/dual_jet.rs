//! A first-order dual number over Taylor jets: $a(t) + \varepsilon\, b(t)$, $\varepsilon^2 = 0$.
//!
//! A [`DualJet`] carries a jet-valued point $a$ (the `re` part) and a
//! jet-valued tangent $b$ (the `eps` part). Evaluating a generic function
//! $f$ on it gives
//! $$f(a + \varepsilon b) = f(a) + \varepsilon\, Df(a)\cdot b,$$
//! both parts as jets: the value *and the exact directional derivative* at a
//! point that moves with $t$, to the jets' full order. This is the one nested
//! scalar that deriving the Euler–Lagrange equations on jets needs
//! (`nrfl_models::energy`: $\partial T/\partial q$,
//! $\partial V/\partial q$ and $\partial M/\partial q$ at a jet-valued $q$).
//!
//! Every rule is the first-order chain rule written with [`Jet`] operations,
//! so the `re` part is bit-identical to the same expression evaluated on
//! [`Jet`] and the `eps` part costs one or two jet products more per
//! operation (a product costs three jet products).
//!
//! It implements [`Scalar`], so user code written once over `S: Scalar`
//! runs on it unchanged. It is not one of the scalars every
//! [`Plant`](crate::Plant) must support; only energies
//! (`nrfl_models::energy::Energies`) require it.

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::jet::Jet;
use crate::scalar::Scalar;

/// $a(t) + \varepsilon\, b(t)$ with $\varepsilon^2 = 0$, $a$ and $b$ Taylor jets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DualJet {
    /// The point $a(t)$.
    pub re: Jet,
    /// The tangent $b(t)$: after evaluation, $Df(a)\cdot b$.
    pub eps: Jet,
}

impl DualJet {
    /// $a + \varepsilon b$.
    #[inline]
    pub fn new(re: Jet, eps: Jet) -> Self {
        DualJet { re, eps }
    }

    /// A jet with no tangent ($b = 0$).
    #[inline]
    pub fn from_re(re: Jet) -> Self {
        DualJet { re, eps: Jet::constant(0.0) }
    }
}

impl Add for DualJet {
    type Output = DualJet;
    #[inline]
    fn add(self, rhs: DualJet) -> DualJet {
        DualJet { re: self.re + rhs.re, eps: self.eps + rhs.eps }
    }
}

impl Sub for DualJet {
    type Output = DualJet;
    #[inline]
    fn sub(self, rhs: DualJet) -> DualJet {
        DualJet { re: self.re - rhs.re, eps: self.eps - rhs.eps }
    }
}

impl Mul for DualJet {
    type Output = DualJet;
    /// $(a + \varepsilon b)(c + \varepsilon d) = ac + \varepsilon(ad + bc)$.
    #[inline]
    fn mul(self, rhs: DualJet) -> DualJet {
        DualJet { re: self.re * rhs.re, eps: self.re * rhs.eps + self.eps * rhs.re }
    }
}

impl Div for DualJet {
    type Output = DualJet;
    /// $\frac{a + \varepsilon b}{c + \varepsilon d} = r + \varepsilon\,\frac{b - r d}{c}$, $r = a/c$.
    #[inline]
    fn div(self, rhs: DualJet) -> DualJet {
        let r = self.re / rhs.re;
        DualJet { re: r, eps: (self.eps - r * rhs.eps) / rhs.re }
    }
}

impl Neg for DualJet {
    type Output = DualJet;
    #[inline]
    fn neg(self) -> DualJet {
        DualJet { re: -self.re, eps: -self.eps }
    }
}

impl Add<f64> for DualJet {
    type Output = DualJet;
    #[inline]
    fn add(self, rhs: f64) -> DualJet {
        DualJet { re: self.re + rhs, eps: self.eps }
    }
}

impl Sub<f64> for DualJet {
    type Output = DualJet;
    #[inline]
    fn sub(self, rhs: f64) -> DualJet {
        DualJet { re: self.re - rhs, eps: self.eps }
    }
}

impl Mul<f64> for DualJet {
    type Output = DualJet;
    #[inline]
    fn mul(self, rhs: f64) -> DualJet {
        DualJet { re: self.re * rhs, eps: self.eps * rhs }
    }
}

impl Div<f64> for DualJet {
    type Output = DualJet;
    #[inline]
    fn div(self, rhs: f64) -> DualJet {
        DualJet { re: self.re / rhs, eps: self.eps / rhs }
    }
}

macro_rules! assign_ops {
    ($($tr:ident $m:ident $op:tt),*) => {$(
        impl $tr for DualJet { #[inline] fn $m(&mut self, rhs: DualJet) { *self = *self $op rhs; } }
        impl $tr<f64> for DualJet { #[inline] fn $m(&mut self, rhs: f64) { *self = *self $op rhs; } }
    )*};
}
assign_ops!(AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *, DivAssign div_assign /);

impl Scalar for DualJet {
    #[inline]
    fn cst(v: f64) -> Self {
        DualJet::from_re(Jet::constant(v))
    }
    #[inline]
    fn re(&self) -> f64 {
        self.re.coeff(0)
    }

    /// $a^n + \varepsilon\, n a^{n-1} b$ (binary powering on the jet: exact at $a_0 = 0$ for $n \ge 1$).
    fn powi(self, n: i32) -> Self {
        if n == 0 {
            return DualJet::cst(1.0);
        }
        DualJet { re: self.re.powi(n), eps: self.eps * self.re.powi(n - 1) * n as f64 }
    }

    /// $a^p + \varepsilon\, p a^{p-1} b$ (integer $p$ through [`Scalar::powi`]).
    fn powf(self, p: f64) -> Self {
        if p.fract() == 0.0 && p.abs() < i32::MAX as f64 {
            return self.powi(p as i32);
        }
        DualJet { re: self.re.powf(p), eps: self.eps * self.re.powf(p - 1.0) * p }
    }

    /// $\sqrt a + \varepsilon\, \frac{b}{2\sqrt a}$.
    fn sqrt(self) -> Self {
        let y = self.re.sqrt();
        DualJet { re: y, eps: self.eps / (y * 2.0) }
    }

    /// Real cube root: $y + \varepsilon\,\frac{b}{3y^2}$, $y = a^{1/3}$ (negative for negative $a_0$).
    fn cbrt(self) -> Self {
        let y = self.re.cbrt();
        DualJet { re: y, eps: self.eps / (y * y * 3.0) }
    }

    /// Real root $y = a^{1/n}$ (odd $n$: real for negative $a_0$):
    /// $y + \varepsilon\,\frac{b}{n y^{n-1}}$, no division by $a$.
    fn root(self, n: u32) -> Self {
        match n {
            1 => self,
            2 => self.sqrt(),
            3 => self.cbrt(),
            _ => {
                let y = self.re.root(n);
                DualJet { re: y, eps: self.eps / (y.powi(n as i32 - 1) * n as f64) }
            }
        }
    }

    fn sin(self) -> Self {
        self.sin_cos().0
    }
    fn cos(self) -> Self {
        self.sin_cos().1
    }

    /// $(\sin a + \varepsilon b\cos a,\ \cos a - \varepsilon b \sin a)$ from one jet `sin_cos`.
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (DualJet { re: s, eps: self.eps * c }, DualJet { re: c, eps: -(self.eps * s) })
    }

    /// $\tan a + \varepsilon\,(1 + \tan^2 a)\,b$.
    fn tan(self) -> Self {
        let y = self.re.tan();
        DualJet { re: y, eps: self.eps * (y * y + 1.0) }
    }

    /// $e^a + \varepsilon\, e^a b$.
    fn exp(self) -> Self {
        let y = self.re.exp();
        DualJet { re: y, eps: self.eps * y }
    }

    /// $\ln a + \varepsilon\, b / a$.
    fn ln(self) -> Self {
        DualJet { re: self.re.ln(), eps: self.eps / self.re }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jet::JET_CAPACITY;
    use crate::scalar::Dual64;

    /// A composite touching every rule (the branch-sensitive roots at negative
    /// values included): smooth near the test points.
    fn g<S: Scalar>(x: S) -> S {
        let a = x.sin() * x.cbrt() + (x * 0.5).exp() / (x.powi(2) + 1.0) - x.pow_ratio(5, 3);
        let b = (x * x + 2.0).sqrt() * (x * 0.3).tan() + (x * x + 0.5).ln() * x.cos() - x.root(5) * x.powi(-2);
        let c = (x * x + 1.5).powf(0.7) - x.recip() + x.sin_cos().1 * x.powf(3.0);
        a * b - c / (b * b + 1.0)
    }

    fn pseudo(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// On the identity jet $a = x_0 + t$ with tangent $b = 1$, the eps part is
    /// $g'(x_0 + t)$, whose coefficients are the shifted coefficients of
    /// $g(x_0 + t)$: $[g']_k = (k+1)[g]_{k+1}$. Both sides are the same
    /// recurrences in a different order: 1e-11 relative to the coefficient
    /// scale (the terms reach ~1e2 and cancel; k!-sized factors are not
    /// involved since Taylor coefficients, not derivatives, are compared).
    #[test]
    fn eps_part_is_the_shifted_series() {
        let n = JET_CAPACITY - 1;
        for &x0 in &[-1.3, -0.6, 0.4, 1.1] {
            let full = g(Jet::variable(x0, JET_CAPACITY));
            let d = g(DualJet::new(Jet::variable(x0, n), Jet::constant(1.0)));
            let scale = (0..JET_CAPACITY).map(|k| full.coeff(k).abs() * k as f64).fold(1.0, f64::max);
            for k in 0..n {
                // value part: the same jet expression, bit for bit
                assert_eq!(d.re.coeff(k).to_bits(), full.coeff(k).to_bits(), "x0={x0}: re[{k}]");
                let expected = (k + 1) as f64 * full.coeff(k + 1);
                let got = d.eps.coeff(k);
                assert!((got - expected).abs() < 1e-11 * scale, "x0={x0}: eps[{k}] = {got}, expected {expected}");
            }
        }
    }

    /// With constant jets it is [`Dual64`]: same value and derivative.
    /// The rules are the same formulas in a different order: 1e-14 relative.
    #[test]
    fn constant_jets_agree_with_dual64() {
        for &x0 in &[-1.3, -0.6, 0.4, 1.1] {
            let d = g(DualJet::new(Jet::constant(x0), Jet::constant(1.0)));
            let r = g(Dual64::new(x0, 1.0));
            assert!((d.re.coeff(0) - r.re).abs() < 1e-14 * (1.0 + r.re.abs()));
            assert!((d.eps.coeff(0) - r.eps).abs() < 1e-13 * (1.0 + r.eps.abs()), "x0={x0}: {} vs {}", d.eps.coeff(0), r.eps);
        }
    }

    /// At a random jet-valued point along a random jet tangent, the eps part
    /// equals the fourth-order central difference
    /// $[8(g_{h} - g_{-h}) - (g_{2h} - g_{-2h})]/(12h)$, $g_{s} = g(a + sb)$, of
    /// jet evaluations, coefficient by coefficient. The truncation is $O(h^4)$
    /// with a large constant for the high coefficients (the poles of $1/x$,
    /// $x^{-2}$, $\sqrt[5]{x}$ are 0.4 away): measured 1.7e-8 of the scale at
    /// $h = 10^{-3}$, so ~2e-12 at $h = 10^{-4}$, where the rounding
    /// $\sim 10^{-16}\,|g|/h$ is ~1e-12 too (measured worst 2.1e-12). 1e-9
    /// relative to each jet's largest coefficient leaves a factor 500 and still
    /// catches any wrong rule, which changes coefficients by O(1) of the scale.
    #[test]
    fn eps_part_matches_central_differences_at_jet_points() {
        let mut seed = 0x5DEE_CE66_D1CE_4E5Bu64;
        let len = 13;
        for &x0 in &[-1.3, -0.6, 0.4, 1.1] {
            let mut a: Vec<f64> = (0..len).map(|_| 0.3 * pseudo(&mut seed)).collect();
            a[0] = x0;
            let b: Vec<f64> = (0..len).map(|_| pseudo(&mut seed)).collect();
            let (aj, bj) = (Jet::from_coeffs(&a), Jet::from_coeffs(&b));
            let d = g(DualJet::new(aj, bj));
            let h = 1e-4;
            let gs = |s: f64| g(aj + bj * s);
            let (p1, m1, p2, m2) = (gs(h), gs(-h), gs(2.0 * h), gs(-2.0 * h));
            let scale = (0..len).map(|k| d.eps.coeff(k).abs()).fold(1.0, f64::max);
            for k in 0..len {
                let fd = (8.0 * (p1.coeff(k) - m1.coeff(k)) - (p2.coeff(k) - m2.coeff(k))) / (12.0 * h);
                let err = (d.eps.coeff(k) - fd).abs() / scale;
                assert!(err < 1e-9, "x0={x0}: eps[{k}] = {} vs fd {fd}, scale {scale}", d.eps.coeff(k));
            }
        }
    }

    /// Known derivatives, exactly representable: $d(a^3)[b] = 3a^2 b$ on
    /// polynomial jets (all products of small integers, no rounding), and
    /// $d(\sin^2 + \cos^2)[b] = 0$ up to rounding of O(1) terms (1e-14).
    #[test]
    fn known_derivatives() {
        let a = Jet::from_coeffs(&[1.0, 2.0, -1.0, 3.0]);
        let b = Jet::from_coeffs(&[0.0, 1.0, 2.0]);
        let y = DualJet::new(a, b).powi(3);
        let expected = a * a * b * 3.0;
        assert_eq!(y.eps.coeffs(), expected.coeffs());
        let z = DualJet::new(a, b) * DualJet::new(a, b) * DualJet::new(a, b);
        assert_eq!(z.eps.coeffs(), expected.coeffs());
        let (s, c) = DualJet::new(a * 0.3, b).sin_cos();
        let one = s * s + c * c;
        for k in 0..a.len() {
            assert!((one.re.coeff(k) - if k == 0 { 1.0 } else { 0.0 }).abs() < 1e-14);
            assert!(one.eps.coeff(k).abs() < 1e-14, "eps[{k}] = {}", one.eps.coeff(k));
        }
        // f64 on the right, and constants carry no tangent
        let w = (DualJet::new(a, b) + 1.0) * 2.0 - 3.0;
        assert_eq!(w.eps.coeffs(), (b * 2.0).coeffs());
        assert_eq!(DualJet::cst(2.5).eps.coeffs(), &[0.0]);
        assert_eq!(Scalar::re(&DualJet::new(a, b)), 1.0);
    }
}
