//! Nonregular feedback linearization of the second-order chained system (16),
//! the chained-form paper's section 3.
//!
//! With $u_1 = \phi(x) = x_5^{1/3}$ (17) and output $h = x_1$, write
//! $s = x_5^{1/3}$. The coordinates (18) are
//! $$z = \Big[x_1,\ x_2,\ s,\ \frac{x_6}{3 s^2},\ \frac{x_3}{3 s} - \frac{2 x_6^2}{9 s^5},\
//! \frac{x_4}{3 s} - \frac{5 x_3 x_6}{9 s^4} + \frac{10 x_6^3}{27 s^8}\Big]$$
//! and $\dot z_6 = v = \alpha(x) + \beta(x) u_2$ (19) with $\beta = \frac{1}{3s}$ and
//! $$\alpha = -\frac{5}{9}\frac{x_3^2}{x_5} + \frac{50}{27}\frac{x_3 x_6^2}{x_5^{7/3}}
//! - \frac{2}{3}\frac{x_4 x_6}{x_5^{4/3}} - \frac{80}{81}\frac{x_6^4}{x_5^{11/3}}$$
//!   (the paper prints $x_5^3$ in the second term: errata E001-3). The linear
//!   feedback $v = -Kz$ (24) gives the closed loop (25). Both maps are
//!   singular on $S_D = \{x_5 = 0\}$ (20); the inverse (21) is polynomial.

use nrfl_core::hurwitz::{gains_all_at, gains_from_poles};
use nrfl_core::{Control, Controller, Error, Jet, Mode, Plant, Scalar, Singular};
use serde::{Deserialize, Serialize};

use crate::certificates::chained::{self as cert, Certificate};
use crate::via_form::on_chained_form_traced;

/// $z = T(x)$, (18).
pub fn transform<S: Scalar>(x: &[S]) -> [S; 6] {
    fused(x).0
}

/// $z = T(x)$ of (18) and $\alpha(x)$ of (19) in one pass: one cube root and one
/// division, every negative power of $s = x_5^{1/3}$ as a product of $1/s$ (the
/// closed loop evaluates this ~2,400 times per trajectory).
#[inline(always)]
fn fused<S: Scalar>(x: &[S]) -> ([S; 6], S, S) {
    let s = x[4].cbrt();
    let ic = s.recip();
    let ic2 = ic * ic;
    let ic3 = ic2 * ic;
    let ic4 = ic2 * ic2;
    let ic7 = ic4 * ic3;
    let (x3, x4, x6) = (x[2], x[3], x[5]);
    let x6s = x6 * x6;
    let z = [
        x[0],
        x[1],
        s,
        x6 * ic2 * (1.0 / 3.0),
        x3 * ic * (1.0 / 3.0) - x6s * ic4 * ic * (2.0 / 9.0),
        x4 * ic * (1.0 / 3.0) - x3 * x6 * ic4 * (5.0 / 9.0) + x6s * x6 * ic4 * ic4 * (10.0 / 27.0),
    ];
    let alpha = -(x3 * x3 * ic3 * (5.0 / 9.0)) + x3 * x6s * ic7 * (50.0 / 27.0)
        - x4 * x6 * ic4 * (2.0 / 3.0)
        - x6s * x6s * ic7 * ic4 * (80.0 / 81.0);
    (z, alpha, ic)
}

/// $x = T^{-1}(z)$, (21): polynomial, defined everywhere.
pub fn inverse_transform<S: Scalar>(z: &[S]) -> [S; 6] {
    [z[0], z[1], z[2] * z[4] * 3.0 + z[3] * z[3] * 6.0, z[2] * z[5] * 3.0 + z[3] * z[4] * 15.0, z[2].powi(3), z[2] * z[2] * z[3] * 3.0]
}

/// The drift $\alpha(x)$ and the decoupling coefficient $\beta(x) = \frac{1}{3 x_5^{1/3}}$ of (19):
/// $\dot z_6 = \alpha + \beta u_2$ along (16) with $u_1 = x_5^{1/3}$.
pub fn v_terms<S: Scalar>(x: &[S]) -> (S, S) {
    let (_, alpha, ic) = fused(x);
    (alpha, ic * (1.0 / 3.0))
}

/// The inputs from $(z, v)$, (22) corrected: $u = [z_3,\ 3 z_3 v + 18 z_4 z_6 + 15 z_5^2]$
/// (the paper prints $45 z_5^2$: errata E001-4).
pub fn inputs_from_z<S: Scalar>(z: &[S], v: S) -> [S; 2] {
    [z[2], z[2] * v * 3.0 + z[3] * z[5] * 18.0 + z[4] * z[4] * 15.0]
}

/// The closed-loop feedback (25) exactly as printed, for the gains (24) $k_1..k_6$.
pub fn feedback_25_as_printed(x: &[f64], k: &[f64; 6]) -> [f64; 2] {
    let (x1, x2, x3, x4, x5, x6) = (x[0], x[1], x[2], x[3], x[4], x[5]);
    let c = |p: f64| x5.abs().powf(p).copysign(1.0); // |x5|^p, sign handled below
    let r = |p: i32, q: u32| Scalar::pow_ratio(x5, p, q); // x5^(p/q), real odd roots
    let _ = c;
    let u2 = -k[4] * x3 - k[5] * x4 - 3.0 * k[0] * x1 * r(1, 3) - 3.0 * k[1] * x2 * r(1, 3) - 3.0 * k[2] * r(2, 3) - k[3] * x6 / r(1, 3)
        + 5.0 / 3.0 * x3 * x3 / r(2, 3)
        + 5.0 / 3.0 * k[5] * x3 * x6 / x5
        + 2.0 * x4 * x6 / x5
        + 2.0 / 3.0 * k[4] * x6 * x6 / r(4, 3)
        - 50.0 / 9.0 * x3 * x6 * x6 / (x5 * x5)
        - 10.0 / 9.0 * k[5] * x6.powi(3) / r(7, 3)
        + 80.0 / 27.0 * x6.powi(4) / r(10, 3);
    [x5.cbrt(), u2]
}

/// The discontinuous linearizing controller (25) for the chained system (16).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainedLinearizing {
    /// $k_1..k_6$ of $v = -\sum k_i z_i$ (24).
    pub gains: [f64; 6],
    /// The repeated pole $-\lambda$, when all poles are at one value (enables D and W).
    pub lambda: Option<f64>,
    /// D and W, for repeated poles.
    cert: Option<Certificate>,
}

impl ChainedLinearizing {
    /// All poles at $-\lambda$, $\lambda > 0$: $k_i = \binom{6}{i-1}\lambda^{7-i}$ (24).
    pub fn all_poles_at(lambda: f64) -> Result<Self, Error> {
        if !(lambda.is_finite() && lambda > 0.0) {
            return Err(Error::invalid("controller.lambda", lambda, "must be positive and finite (all poles at -lambda)"));
        }
        let g = gains_all_at(lambda, 6).map_err(|e| Error::invalid("controller.lambda", lambda, e.to_string()))?;
        Ok(ChainedLinearizing { gains: g.try_into().expect("6 gains"), lambda: Some(lambda), cert: Some(Certificate::new(lambda)) })
    }

    /// Any Hurwitz pole set (complex poles in conjugate pairs).
    pub fn with_poles(poles: &[(f64, f64)]) -> Result<Self, Error> {
        if poles.len() != 6 {
            return Err(Error::Dimension { key: "controller.poles".into(), expected: 6, got: poles.len() });
        }
        let g = gains_from_poles(poles).map_err(|e| Error::invalid("controller.poles", format!("{poles:?}"), e.to_string()))?;
        let same = poles.iter().all(|p| p.1 == 0.0 && p.0 == poles[0].0);
        let lambda = same.then_some(-poles[0].0);
        Ok(ChainedLinearizing { gains: g.try_into().expect("6 gains"), lambda, cert: lambda.map(Certificate::new) })
    }

    /// $v = -Kz$.
    pub fn v<S: Scalar>(&self, z: &[S; 6]) -> S {
        let mut v = S::zero();
        for i in 0..6 {
            v -= z[i] * self.gains[i];
        }
        v
    }

    /// The certificate (D, W) of the closed loop, for repeated poles.
    pub fn d_and_w(&self) -> Option<&Certificate> {
        self.cert.as_ref()
    }
}

impl<S: Scalar> Control<S> for ChainedLinearizing {
    /// $u_1 = x_5^{1/3}$, $u_2 = (v - \alpha)/\beta$ with $v = -K T(x)$.
    /// (`inline(always)`: into the AVX2 build of its lanes, `Vectorized`.)
    #[inline(always)]
    fn control(&self, _t: f64, x: &[S], _mode: &Mode, u: &mut [S]) {
        let (z, alpha, _) = fused(x);
        u[0] = z[2];
        u[1] = (self.v(&z) - alpha) * z[2] * 3.0;
    }
}

impl Controller for ChainedLinearizing {
    fn on_jets(&self) -> Option<&dyn Control<Jet>> {
        Some(self)
    }
    /// (25) is branch-free and time-invariant: batchable.
    fn on_lanes(&self) -> Option<&dyn Control<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    fn n_states(&self) -> usize {
        6
    }
    fn n_inputs(&self) -> usize {
        2
    }
    fn certificate(&self) -> Option<&dyn nrfl_core::Certificate> {
        self.cert.as_ref().map(|c| c as &dyn nrfl_core::Certificate)
    }
    fn singular_surface(&self) -> Option<&dyn nrfl_core::SingularSurface> {
        Some(self)
    }
    fn coordinates(&self) -> Option<&dyn nrfl_core::Coordinates> {
        Some(self)
    }
}

impl nrfl_core::SingularSurface for ChainedLinearizing {
    fn singular(&self, _t: f64, x: &[f64], _mode: &Mode) -> Option<Singular> {
        Some(Singular { value: cert::singular_distance(x), surface: "x5 = 0" })
    }
    fn singular_lanes(&self, x: &[nrfl_core::Batch], _mode: &Mode) -> Option<nrfl_core::Batch> {
        Some(cert::singular_distance_lanes(x))
    }
}

impl nrfl_core::Coordinates for ChainedLinearizing {
    fn names(&self) -> Vec<String> {
        (1..=6).map(|i| format!("z{i}")).collect()
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        out[..6].copy_from_slice(&transform(x));
    }
}

/// Scenario form: `type = "chained-linearizing"`, `lambda` (default 1) or `poles`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChainedLinearizingSpec {
    #[serde(default = "super::default_lambda")]
    pub lambda: f64,
    /// Closed-loop poles as `[re, im]` pairs; overrides `lambda`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poles: Option<Vec<[f64; 2]>>,
}

impl ChainedLinearizingSpec {
    pub fn law(&self) -> Result<ChainedLinearizing, Error> {
        match &self.poles {
            Some(p) => ChainedLinearizing::with_poles(&p.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
            None => ChainedLinearizing::all_poles_at(self.lambda),
        }
    }
}

#[typetag::serde(name = "chained-linearizing")]
impl nrfl_core::ControllerSpec for ChainedLinearizingSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        on_chained_form_traced(plant, self.law()?, "chained-linearizing")
    }
}
