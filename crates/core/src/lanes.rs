//! [`Lanes`]: `L` independent `f64` values evaluated together, so one
//! generic right-hand side integrates `L` trajectories at once (the sweep's
//! batched path, `nrfl_sim::batch`).
//!
//! Every operation is lane-wise and performs, in each lane, exactly the `f64`
//! operation the scalar code performs (same functions, same order; Rust never
//! contracts `a * b + c` into an FMA), so a lane reproduces the scalar run bit
//! for bit. The plain array loops let LLVM use packed SSE2/AVX instructions for
//! `+ - * /` and `sqrt`; the cube root runs lane by lane, which still hides its
//! latency behind the other lanes' work.
//!
//! Written by hand rather than with a SIMD crate (`wide`, `std::simd`): those
//! provide their own `cbrt`/`powf` approximations, which would break the
//! bit-for-bit agreement with the scalar path that the sweep relies on
//! (samples.csv must not depend on how samples are grouped into lanes).

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::scalar::{Scalar, fast_cbrt};

/// The lane count of the batched simulator: 8 doubles fill two AVX registers
/// (four SSE2 registers, one AVX-512 register) and keep 8 independent
/// dependency chains in flight, which hides the latency of the divisions and
/// cube roots of the closed loops.
pub const LANES: usize = 8;

/// The batched scalar of the simulator.
pub type Batch = Lanes<LANES>;

/// Whether lane code may run its AVX2 build ([`Vectorized`]): the CPU has
/// AVX2 (detected once per process by `std`).
///
/// A baseline x86-64 build emits the lane loops as 128-bit SSE2, two lanes per
/// instruction; compiled with AVX2 the same loops run four. So the hot lane
/// code is compiled twice, the second time inside a
/// `#[target_feature(enable = "avx2")]` function into which it is
/// `#[inline(always)]`, and this picks one at run time: one portable binary
/// gets the wide vectors without `-C target-cpu`. The results are the same bits:
/// AVX2 has the same IEEE operations, and `fma` is not enabled (nor does Rust
/// ever contract `a * b + c`), so nothing fuses. On the chained benchmark sweep
/// (`scenarios/bench-chained.toml`, one thread) a build with AVX2 everywhere
/// ran 1.27x the baseline build, with identical rows.
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A lane implementation offered behind a trait object (`Plant::on_lanes`,
/// `Controller::on_lanes`) that runs its AVX2 build where the CPU has it
/// ([`has_avx2`]): return `Some(Vectorized::of(self))` instead of `Some(self)`,
/// same results. The wrapped `xdot`/`control` should be `#[inline(always)]`
/// (a call that is not inlined runs the baseline code).
#[repr(transparent)]
pub struct Vectorized<T>(pub T);

impl<T> Vectorized<T> {
    /// `t` seen as a `Vectorized<T>` (no copy).
    pub fn of(t: &T) -> &Self {
        // SAFETY: `Vectorized<T>` is `repr(transparent)` over `T`: same layout,
        // so a `&T` is a valid `&Vectorized<T>` for the same lifetime.
        unsafe { &*(t as *const T as *const Self) }
    }
}

impl<T: crate::system::Dynamics<Batch>> crate::system::Dynamics<Batch> for Vectorized<T> {
    fn xdot(&self, t: f64, x: &[Batch], u: &[Batch], out: &mut [Batch]) {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn wide<T: crate::system::Dynamics<Batch>>(p: &T, t: f64, x: &[Batch], u: &[Batch], out: &mut [Batch]) {
                p.xdot(t, x, u, out)
            }
            if has_avx2() {
                // SAFETY: the CPU has AVX2.
                return unsafe { wide(&self.0, t, x, u, out) };
            }
        }
        self.0.xdot(t, x, u, out)
    }
}

impl<T: crate::system::Control<Batch>> crate::system::Control<Batch> for Vectorized<T> {
    fn control(&self, t: f64, x: &[Batch], mode: &crate::system::Mode, u: &mut [Batch]) {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            fn wide<T: crate::system::Control<Batch>>(c: &T, t: f64, x: &[Batch], mode: &crate::system::Mode, u: &mut [Batch]) {
                c.control(t, x, mode, u)
            }
            if has_avx2() {
                // SAFETY: the CPU has AVX2.
                return unsafe { wide(&self.0, t, x, mode, u) };
            }
        }
        self.0.control(t, x, mode, u)
    }
}

/// `L` lanes of `f64`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Lanes<L> {
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Lanes([v; L])
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut o = self.0;
        for v in &mut o {
            *v = f(*v);
        }
        Lanes(o)
    }
    #[inline(always)]
    fn zip(self, b: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut o = self.0;
        for (v, w) in o.iter_mut().zip(b.0) {
            *v = f(*v, w);
        }
        Lanes(o)
    }
}

macro_rules! lane_binop {
    ($tr:ident, $f:ident, $tra:ident, $fa:ident, $op:tt) => {
        impl<const L: usize> $tr for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: Self) -> Self {
                self.zip(b, |x, y| x $op y)
            }
        }
        impl<const L: usize> $tr<f64> for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, b: f64) -> Self {
                self.map(|x| x $op b)
            }
        }
        impl<const L: usize> $tra for Lanes<L> {
            #[inline(always)]
            fn $fa(&mut self, b: Self) {
                *self = *self $op b;
            }
        }
    };
}

lane_binop!(Add, add, AddAssign, add_assign, +);
lane_binop!(Sub, sub, SubAssign, sub_assign, -);
lane_binop!(Mul, mul, MulAssign, mul_assign, *);
lane_binop!(Div, div, DivAssign, div_assign, /);

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|x| -x)
    }
}

impl<const L: usize> Scalar for Lanes<L> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Self::splat(v)
    }
    /// Lane 0. Code that branches on `re()` cannot be batched: a controller or
    /// plant offers itself on lanes only if it does not (see `Plant::on_lanes`).
    #[inline(always)]
    fn re(&self) -> f64 {
        self.0[0]
    }
    #[inline(always)]
    fn powi(self, n: i32) -> Self {
        self.map(|x| x.powi(n))
    }
    #[inline(always)]
    fn powf(self, p: f64) -> Self {
        self.map(|x| x.powf(p))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn cbrt(self) -> Self {
        cbrt_lanes(self)
    }
    #[inline(always)]
    fn sin(self) -> Self {
        self.map(f64::sin)
    }
    #[inline(always)]
    fn cos(self) -> Self {
        self.map(f64::cos)
    }
    #[inline(always)]
    fn tan(self) -> Self {
        self.map(f64::tan)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        self.map(f64::exp)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        self.map(f64::ln)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        self.map(|x| 1.0 / x)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (mut s, mut c) = (self.0, self.0);
        for (k, &x) in self.0.iter().enumerate() {
            (s[k], c[k]) = f64::sin_cos(x);
        }
        (Lanes(s), Lanes(c))
    }
    /// Lane-wise (the default branches on `re()`).
    #[inline(always)]
    fn root(self, n: u32) -> Self {
        self.map(|x| Scalar::root(x, n))
    }
    /// Lane-wise (the default branches on `re()`).
    #[inline(always)]
    fn root_powf(self, n: u32) -> Self {
        self.map(|x| Scalar::root_powf(x, n))
    }
    #[inline(always)]
    fn cbrt_correctly_rounded(self) -> Self {
        self.map(f64::cbrt)
    }
}

/// [`fast_cbrt`] on every lane, written so the lanes vectorize: the bit-level
/// estimate, polynomial and Newton step run branch-free on all lanes (the same
/// operations as the scalar function, so the same bits), and only lanes that
/// hold zero, a subnormal, an infinity or NaN are redone by the scalar code.
#[inline(always)]
fn cbrt_lanes<const L: usize>(x: Lanes<L>) -> Lanes<L> {
    use crate::scalar::cbrt_consts::{B1, P0, P1, P2, P3, P4};
    let x = x.0;
    let mut special = false;
    let mut t = [0.0; L];
    for (t, &x) in t.iter_mut().zip(&x) {
        let ui = x.to_bits();
        let hx = (ui >> 32) as u32 & 0x7fff_ffff;
        special |= !(0x0010_0000..0x7ff0_0000).contains(&hx);
        *t = f64::from_bits((ui & (1 << 63)) | (((hx / 3 + B1) as u64) << 32));
    }
    // Separate simple loops (float, integer, float) so each one vectorizes.
    let mut r = [0.0; L];
    for k in 0..L {
        r[k] = (t[k] * t[k]) * (t[k] / x[k]);
    }
    for k in 0..L {
        t[k] *= (P0 + r[k] * (P1 + r[k] * P2)) + ((r[k] * r[k]) * r[k]) * (P3 + r[k] * P4);
    }
    let mut bits = [0u64; L];
    for k in 0..L {
        bits[k] = (t[k].to_bits() + 0x8000_0000) & 0xffff_ffff_c000_0000;
    }
    for k in 0..L {
        t[k] = f64::from_bits(bits[k]);
    }
    let mut out = [0.0; L];
    for k in 0..L {
        let s = t[k] * t[k];
        let r = x[k] / s;
        let w = t[k] + t[k];
        let r = (r - t[k]) / (w + r);
        out[k] = t[k] + t[k] * r;
    }
    if special {
        for (o, &x) in out.iter_mut().zip(&x) {
            let hx = (x.to_bits() >> 32) as u32 & 0x7fff_ffff;
            if !(0x0010_0000..0x7ff0_0000).contains(&hx) {
                *o = fast_cbrt(x);
            }
        }
    }
    Lanes(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A generic expression evaluated on lanes equals, bit for bit, the same
    /// expression on each lane's `f64` (the property the batched sweep needs).
    #[test]
    fn lanes_reproduce_scalar_bits() {
        fn g<S: Scalar>(x: S, y: S) -> S {
            let c = x.cbrt();
            let ic = c.recip();
            (y * ic * ic - x * 3.0) / (y.powi(3) + 2.0) + x.root(5) * y.sin() - (y * 0.5).exp().sqrt() + x.pow_ratio(2, 3)
        }
        let xs = [-2.7, 0.31, 1e-300, 5.5];
        let ys = [1.5, -0.2, 3.0, -4.4];
        let out = g(Lanes(xs), Lanes(ys));
        for k in 0..4 {
            assert_eq!(out.0[k].to_bits(), g(xs[k], ys[k]).to_bits(), "lane {k}");
        }
    }

    /// The vectorized cube root equals the scalar one bit for bit, including the
    /// lanes it hands back to the scalar code (zeros, subnormals, inf, NaN) mixed
    /// with ordinary lanes.
    #[test]
    fn lane_cbrt_is_the_scalar_cbrt() {
        let mut v = 1e-310_f64;
        let mut xs = Vec::new();
        while v < 1e300 {
            xs.extend([v, -v * 1.7, v * 0.3]);
            v *= 3.1;
        }
        xs.extend([0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, f64::MIN_POSITIVE, 5e-324, 27.0, -8.0]);
        for chunk in xs.chunks(8) {
            let mut lane = [1.0; 8];
            lane[..chunk.len()].copy_from_slice(chunk);
            let out = Lanes(lane).cbrt();
            for (o, x) in out.0.iter().zip(lane) {
                assert!(o.to_bits() == fast_cbrt(x).to_bits() || (o.is_nan() && x.is_nan()), "cbrt({x}) = {o}");
            }
        }
    }

    /// A lane implementation run through [`Vectorized`] (its AVX2 build where
    /// the CPU has it) gives the bits of the same code on each lane's `f64`:
    /// the wide build must not fuse or reorder anything.
    #[test]
    fn vectorized_lanes_are_the_scalar_bits() {
        use crate::system::{Control, Dynamics, Mode};
        #[derive(Clone, Copy)]
        struct Field;
        impl<S: Scalar> Dynamics<S> for Field {
            #[inline(always)]
            fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
                let c = x[0].cbrt();
                out[0] = x[1] * c + u[0] * 0.1;
                out[1] = (x[0] * x[1] - 3.0) / (c * c + 2.0) + (x[1] * x[1] + 1.0).sqrt() * u[0];
            }
        }
        impl<S: Scalar> Control<S> for Field {
            #[inline(always)]
            fn control(&self, _t: f64, x: &[S], _mode: &Mode, u: &mut [S]) {
                u[0] = -(x[0] * 2.0 + x[1] * 3.0) / (x[1] * x[1] + 0.5) + x[0].cbrt() * x[1];
            }
        }
        let wide = Vectorized::of(&Field);
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0
        };
        for _ in 0..64 {
            let x: [Batch; 2] = [Lanes(std::array::from_fn(|_| next())), Lanes(std::array::from_fn(|_| next()))];
            let (mut u, mut dx) = ([Batch::splat(0.0)], [Batch::splat(0.0); 2]);
            Control::<Batch>::control(wide, 0.0, &x, &Mode::default(), &mut u);
            Dynamics::<Batch>::xdot(wide, 0.0, &x, &u, &mut dx);
            for l in 0..LANES {
                let xl = [x[0].0[l], x[1].0[l]];
                let (mut ul, mut dl) = ([0.0], [0.0; 2]);
                Control::<f64>::control(&Field, 0.0, &xl, &Mode::default(), &mut ul);
                Dynamics::<f64>::xdot(&Field, 0.0, &xl, &ul, &mut dl);
                assert_eq!(u[0].0[l].to_bits(), ul[0].to_bits(), "u, lane {l}");
                assert_eq!([dx[0].0[l].to_bits(), dx[1].0[l].to_bits()], [dl[0].to_bits(), dl[1].to_bits()], "xdot, lane {l}");
            }
        }
    }
}
