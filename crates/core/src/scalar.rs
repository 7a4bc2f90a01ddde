//! The closed set of scalars every model is written over.
//!
//! Physics is written once, generic over [`Scalar`], and evaluated with
//! - `f64` for simulation,
//! - [`Dual64`] (forward dual, from `num-dual`) for Jacobians and structure checks,
//! - [`Jet`] (truncated Taylor series) for repeated Lie derivatives; its
//!   coefficients are any scalar of this set (`Jet` alone is `Jet<f64>`),
//! - [`crate::Lanes`] (several `f64` at once) for batched sweeps: opt-in
//!   (`Plant::on_lanes`, `Controller::on_lanes`), not required of every model.
//!
//! Adding a required scalar is a deliberate, workspace-wide change: the umbrella
//! traits `Plant` and `Controller` list exactly the first three. A fourth,
//! [`crate::DualJet`] (a first-order dual over jets), is required only of
//! energies (`nrfl_models::energy::Energies`), which differentiate on jets.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

pub use crate::jet::Jet;
pub use num_dual::Dual64;

/// A real scalar: `f64`, a forward dual, or a Taylor jet.
///
/// Mixed arithmetic with `f64` works with the `f64` on the right
/// (`x * 2.0`); write `S::cst(2.0) * x` when it must stand on the left.
pub trait Scalar:
    Copy
    + Debug
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant (all derivative parts zero).
    fn cst(v: f64) -> Self;
    /// The value part (the real part of a dual, the zeroth coefficient of a jet).
    fn re(&self) -> f64;
    fn powi(self, n: i32) -> Self;
    /// `self^p` for a constant real exponent; the value part must be positive
    /// unless `p` is an integer.
    fn powf(self, p: f64) -> Self;
    fn sqrt(self) -> Self;
    /// Real cube root, defined for negative values: `cbrt(-8) = -2`.
    fn cbrt(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn tan(self) -> Self;
    fn exp(self) -> Self;
    fn ln(self) -> Self;

    fn zero() -> Self {
        Self::cst(0.0)
    }
    fn one() -> Self {
        Self::cst(1.0)
    }
    fn recip(self) -> Self {
        Self::one() / self
    }
    fn sin_cos(self) -> (Self, Self) {
        (self.sin(), self.cos())
    }
    /// Real odd root `x^(1/n)` for odd `n`, defined for negative `x`
    /// (`x^(1/n) = -|x|^(1/n)`); `n` even is the ordinary root of `x >= 0`.
    fn root(self, n: u32) -> Self {
        match n {
            1 => self,
            2 => self.sqrt(),
            3 => self.cbrt(),
            _ => self.root_powf(n),
        }
    }
    /// The real root `x^(1/n)` through [`Scalar::powf`], `-(-x)^(1/n)` for odd `n`
    /// and negative `x`: what [`Scalar::root`] does for `n >= 4`, and the value
    /// part a [`Jet`] gives `root(n)` for every `n >= 3`. The default branches on
    /// [`Scalar::re`]; a scalar of several values (`Lanes`) tests each one.
    fn root_powf(self, n: u32) -> Self {
        if n % 2 == 1 && self.re() < 0.0 { -((-self).powf(1.0 / n as f64)) } else { self.powf(1.0 / n as f64) }
    }
    /// The correctly rounded real cube root (`f64::cbrt`, std's), the value part
    /// a [`Jet`] gives `cbrt`; [`Scalar::cbrt`] of `f64` is the faster
    /// [`fast_cbrt`] (< 0.667 ulp), and the two differ in the last bit now and then.
    /// Apart from `cbrt` only so that `Jet<f64>` kept its bits when it became
    /// generic. Default: [`Scalar::cbrt`] (`f64` and `Lanes` override it; a
    /// tracing scalar that must reproduce `Jet<f64>` should record it as its own operation).
    fn cbrt_correctly_rounded(self) -> Self {
        self.cbrt()
    }
    /// Real power `x^(p/q)` of a real odd root, `(x^(1/q))^p`, for odd `q`:
    /// `x^(2/3)` is positive for negative `x`, `x^(5/3)` negative.
    fn pow_ratio(self, p: i32, q: u32) -> Self {
        self.root(q).powi(p)
    }
}

impl Scalar for f64 {
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn re(&self) -> f64 {
        *self
    }
    #[inline]
    fn powi(self, n: i32) -> Self {
        f64::powi(self, n)
    }
    #[inline]
    fn powf(self, p: f64) -> Self {
        f64::powf(self, p)
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn cbrt(self) -> Self {
        fast_cbrt(self)
    }
    #[inline]
    fn cbrt_correctly_rounded(self) -> Self {
        f64::cbrt(self)
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline]
    fn tan(self) -> Self {
        f64::tan(self)
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
}

/// fdlibm's constants of [`fast_cbrt`] (shared with the lane-wise cube root).
#[allow(clippy::excessive_precision)] // fdlibm's digits, kept as published
pub(crate) mod cbrt_consts {
    pub const B1: u32 = 715_094_163; // (1023 - 1023/3 - 0.03306235651) * 2^20
    pub const B2: u32 = 696_219_795; // (1023 - 1023/3 - 54/3 - 0.03306235651) * 2^20
    pub const P0: f64 = 1.875_951_824_271_770_096_43;
    pub const P1: f64 = -1.884_979_795_433_771_698_75;
    pub const P2: f64 = 1.621_429_720_105_354_466_140;
    pub const P3: f64 = -0.758_397_934_778_766_047_437;
    pub const P4: f64 = 0.145_996_192_886_612_446_982;
}

/// Real cube root, fdlibm/musl's algorithm (error < 0.667 ulp): a bit-level
/// estimate, a polynomial to 23 bits, one Newton step to 53 bits.
///
/// Written here because `f64::cbrt` resolves to the correctly rounded CORE-MATH
/// port in `compiler_builtins`, which took a quarter of the closed-loop time of
/// (25) (one cube root per right-hand side): this is ~3x faster.
#[inline]
pub fn fast_cbrt(x: f64) -> f64 {
    use cbrt_consts::*;
    let mut ui = x.to_bits();
    let mut hx = (ui >> 32) as u32 & 0x7fff_ffff;
    if hx >= 0x7ff0_0000 {
        return x + x; // NaN, inf
    }
    if hx < 0x0010_0000 {
        // zero or subnormal: scale by 2^54 first
        ui = (x * f64::from_bits(0x4350_0000_0000_0000)).to_bits();
        hx = (ui >> 32) as u32 & 0x7fff_ffff;
        if hx == 0 {
            return x;
        }
        hx = hx / 3 + B2;
    } else {
        hx = hx / 3 + B1;
    }
    ui &= 1 << 63;
    ui |= (hx as u64) << 32;
    let mut t = f64::from_bits(ui);
    let r = (t * t) * (t / x);
    t *= (P0 + r * (P1 + r * P2)) + ((r * r) * r) * (P3 + r * P4);
    ui = t.to_bits();
    ui = (ui + 0x8000_0000) & 0xffff_ffff_c000_0000;
    t = f64::from_bits(ui);
    let s = t * t;
    let r = x / s;
    let w = t + t;
    let r = (r - t) / (w + r);
    t + t * r
}

impl Scalar for Dual64 {
    #[inline]
    fn cst(v: f64) -> Self {
        Dual64::from_re(v)
    }
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline]
    fn powi(self, n: i32) -> Self {
        num_dual::DualNum::powi(&self, n)
    }
    #[inline]
    fn powf(self, p: f64) -> Self {
        num_dual::DualNum::powf(&self, p)
    }
    #[inline]
    fn sqrt(self) -> Self {
        num_dual::DualNum::sqrt(&self)
    }
    #[inline]
    fn cbrt(self) -> Self {
        num_dual::DualNum::cbrt(&self)
    }
    #[inline]
    fn sin(self) -> Self {
        num_dual::DualNum::sin(&self)
    }
    #[inline]
    fn cos(self) -> Self {
        num_dual::DualNum::cos(&self)
    }
    #[inline]
    fn tan(self) -> Self {
        num_dual::DualNum::tan(&self)
    }
    #[inline]
    fn exp(self) -> Self {
        num_dual::DualNum::exp(&self)
    }
    #[inline]
    fn ln(self) -> Self {
        num_dual::DualNum::ln(&self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same generic expression on f64 and on a dual agrees in value and the
    /// dual's derivative matches a central difference (h = 1e-6: error ~h^2 * f''' ~ 1e-11).
    #[test]
    fn dual_derivative_matches_finite_difference() {
        fn g<S: Scalar>(x: S) -> S {
            x.cbrt() * x.sin() + (x * 2.0).exp() / (x.powi(2) + 1.0) + x.pow_ratio(5, 3)
        }
        for &x0 in &[-2.3, -0.7, 0.4, 1.9] {
            let d = g(Dual64::new(x0, 1.0));
            let h = 1e-6;
            let fd = (g(x0 + h) - g(x0 - h)) / (2.0 * h);
            assert!((d.re - g(x0)).abs() < 1e-14);
            assert!((d.eps - fd).abs() < 1e-7 * (1.0 + fd.abs()), "x0={x0}: {} vs {fd}", d.eps);
        }
    }

    /// The hand-written cube root against std's correctly rounded one: within 1 ulp
    /// (fdlibm's bound is 0.667 ulp) over 40 orders of magnitude, both signs,
    /// subnormals, and exact at perfect cubes, zeros, infinities and NaN.
    #[test]
    fn fast_cbrt_is_within_one_ulp() {
        let mut x = 1e-310_f64;
        while x < 1e300 {
            for v in [x, -x, x * 1.234_567, -x * 7.654_321] {
                let (a, b) = (fast_cbrt(v), v.cbrt());
                let ulp = (b.abs() * f64::EPSILON).max(f64::MIN_POSITIVE);
                assert!((a - b).abs() <= ulp, "cbrt({v}) = {a}, std {b}");
            }
            x *= 1.37;
        }
        assert_eq!(fast_cbrt(27.0), 3.0);
        assert_eq!(fast_cbrt(-8.0), -2.0);
        assert_eq!(fast_cbrt(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(fast_cbrt(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(fast_cbrt(f64::INFINITY), f64::INFINITY);
        assert!(fast_cbrt(f64::NAN).is_nan());
    }

    #[test]
    fn odd_roots_of_negative_numbers_are_real() {
        assert!((Scalar::root(-32.0_f64, 5) + 2.0).abs() < 1e-15);
        assert!((Scalar::pow_ratio(-8.0_f64, 2, 3) - 4.0).abs() < 1e-14);
        assert!((Scalar::pow_ratio(-8.0_f64, 5, 3) + 32.0).abs() < 1e-13);
    }
}
