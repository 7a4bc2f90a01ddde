//! Real polynomials and exact real-root counting by Sturm sequences.
//!
//! A polynomial is stored with ascending coefficients,
//! $p(t) = \sum_{i=0}^{n} c_i t^i$. The central question this module answers
//! is *whether* $p$ has a real root in an interval, decided algebraically by
//! Sturm's theorem rather than by sampling: sampling misses double roots and
//! close pairs of roots, where $p$ touches zero without changing sign.
//!
//! The controller's set $W$ uses it in the form
//! $z_3(t) = e^{-\lambda t} p(t) \ne 0$ for all $t > 0$
//! $\iff$ `!has_root_in_open_half_line(&p)` (given $p(0) \ne 0$).
//!
//! # Sturm's theorem
//! With $p_0 = p$, $p_1 = p'$, $p_{k+1} = -\operatorname{rem}(p_{k-1}, p_k)$
//! and $V(x)$ the number of sign changes of $p_0(x), p_1(x), \dots$ (zeros
//! skipped), the number of **distinct** real roots in $(a, b]$ is
//! $V(a) - V(b)$. Any positive rescaling of a chain member leaves $V$
//! unchanged, which is what lets every member be normalised.
//!
//! When $p$ has multiple roots the chain ends in $g = \gcd(p, p')$ and every
//! member vanishes at a multiple root, so $V$ is useless exactly there. This
//! module therefore divides $g$ out and counts with the chain of the
//! square-free part $p / g$, which has the same distinct roots, all simple;
//! then the count is right for every $a < b$, also when $a$ or $b$ is a root.
//!
//! # Floating point
//! Coefficients are `f64`, so the chain is computed in floating point. Three
//! measures keep it honest (see [`REM_TOL`]):
//! - exact zero roots ($c_0 = 0$) are stripped exactly (a coefficient shift),
//!   so the question "is $0$ a root" never depends on rounding;
//! - the variable is rescaled by a power of two, $t = 2^e u$ (exact), so that
//!   the roots are of order one;
//! - remainders are formed by positive pseudo-division (no division by a
//!   small leading coefficient, hence no overflow), renormalised by exact powers of two to max-abs
//!   coefficient about $1$, and a remainder coefficient smaller than
//!   [`REM_TOL`] times the magnitude of the terms that produced it is taken to
//!   be $0$ — this is what lets a near-gcd terminate the chain.
//!
//! Consequence: two distinct roots closer than roughly
//! $\sqrt{10^{-12}} \approx 10^{-6}$ (relative to the root scale) may be
//! counted as one double root, and a pair of complex roots that close to the
//! real axis may be counted as a real double root. Both errors err on the side
//! of "there is a root", the safe side for the set $W$.

use std::fmt;

/// Relative tolerance below which a remainder coefficient is treated as zero.
///
/// Each remainder coefficient is a sum of a few products of numbers of
/// magnitude $\lesssim 1$ (chain members are normalised); its rounding error is at
/// most a few units of $\varepsilon \approx 2.2 \cdot 10^{-16}$ times the sum of
/// the magnitudes of those terms (tracked per coefficient as `mag`). A
/// coefficient below $10^{-12} \cdot$ `mag` is therefore indistinguishable
/// from rounding noise, with a margin of $\sim 4500\,\varepsilon$ left for
/// error carried over from earlier chain members (degree $\lesssim 20$).
/// Treating it as zero is a relative backward perturbation of $10^{-12}$, and
/// it is what makes the chain stop at a numerical gcd instead of running on
/// through noise.
pub const REM_TOL: f64 = 1e-12;

/// Errors from constructing or combining polynomials.
#[derive(Debug, Clone, PartialEq)]
pub enum PolyError {
    /// A coefficient (input or result) is NaN or infinite.
    NonFinite { index: usize },
    /// Division by the zero polynomial.
    DivisionByZero,
}

impl fmt::Display for PolyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolyError::NonFinite { index } => {
                write!(f, "polynomial coefficient {index} is not finite")
            }
            PolyError::DivisionByZero => write!(f, "division by the zero polynomial"),
        }
    }
}

impl std::error::Error for PolyError {}

/// A real polynomial $p(t) = \sum_i c_i t^i$ with finite coefficients.
///
/// Trailing (highest-degree) coefficients are trimmed **only when exactly
/// zero**: a tiny leading coefficient is a genuine huge root
/// ($10^{-20} t^2 - t + 1$ has a root near $10^{20}$), and dropping it would
/// silently lose that root. Use [`Poly::trimmed`] for an explicit relative
/// trim. The zero polynomial has no coefficients.
#[derive(Debug, Clone, PartialEq)]
pub struct Poly {
    c: Vec<f64>,
}

fn check_finite(c: &[f64]) -> Result<(), PolyError> {
    match c.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(PolyError::NonFinite { index }),
        None => Ok(()),
    }
}

fn trim_exact(c: &mut Vec<f64>) {
    while c.last() == Some(&0.0) {
        c.pop();
    }
}

impl Poly {
    /// From ascending coefficients; exact trailing zeros are dropped.
    pub fn new(mut c: Vec<f64>) -> Result<Poly, PolyError> {
        check_finite(&c)?;
        trim_exact(&mut c);
        Ok(Poly { c })
    }

    /// The zero polynomial.
    pub fn zero() -> Poly {
        Poly { c: Vec::new() }
    }

    /// $\prod_i (t - r_i)$; the empty product is $1$.
    pub fn from_roots(roots: &[f64]) -> Result<Poly, PolyError> {
        check_finite(roots)?;
        let mut c = vec![1.0];
        for &r in roots {
            // multiply by (t - r)
            c.push(0.0);
            for i in (0..c.len()).rev() {
                let lower = if i > 0 { c[i - 1] } else { 0.0 };
                c[i] = lower - r * c[i];
            }
        }
        Poly::new(c)
    }

    /// Ascending coefficients, no trailing zeros.
    pub fn coeffs(&self) -> &[f64] {
        &self.c
    }

    /// Degree; `None` for the zero polynomial.
    pub fn degree(&self) -> Option<usize> {
        self.c.len().checked_sub(1)
    }

    pub fn is_zero(&self) -> bool {
        self.c.is_empty()
    }

    /// $p(t)$ by Horner's scheme. May overflow to $\pm\infty$ for huge $t$;
    /// NaN only if $t$ is NaN.
    pub fn eval(&self, t: f64) -> f64 {
        self.c.iter().rev().fold(0.0, |acc, &ci| acc * t + ci)
    }

    /// $p'(t)$.
    pub fn derivative(&self) -> Result<Poly, PolyError> {
        let d: Vec<f64> = self.c.iter().enumerate().skip(1).map(|(i, &ci)| ci * i as f64).collect();
        Poly::new(d)
    }

    /// Product $p q$.
    pub fn mul(&self, q: &Poly) -> Result<Poly, PolyError> {
        if self.is_zero() || q.is_zero() {
            return Ok(Poly::zero());
        }
        let mut c = vec![0.0; self.c.len() + q.c.len() - 1];
        for (i, &a) in self.c.iter().enumerate() {
            for (j, &b) in q.c.iter().enumerate() {
                c[i + j] += a * b;
            }
        }
        Poly::new(c)
    }

    /// Euclidean division $p = q d + r$, $\deg r < \deg d$. Plain floating
    /// long division, no tolerance (the Sturm chain uses its own guarded
    /// version).
    pub fn div_rem(&self, d: &Poly) -> Result<(Poly, Poly), PolyError> {
        let m = d.degree().ok_or(PolyError::DivisionByZero)?;
        let (q, r) = long_div(&self.c, &d.c);
        Ok((Poly::new(q)?, Poly::new(r.into_iter().take(m).collect())?))
    }

    /// Remainder of $p / d$.
    pub fn rem(&self, d: &Poly) -> Result<Poly, PolyError> {
        Ok(self.div_rem(d)?.1)
    }

    /// Drop leading coefficients with $|c_n| \le \text{rel} \cdot \max_i |c_i|$.
    ///
    /// Explicit and opt-in: it changes the root set (removes huge roots).
    /// A non-finite or negative `rel` trims exact zeros only.
    pub fn trimmed(&self, rel: f64) -> Poly {
        let rel = if rel.is_finite() && rel > 0.0 { rel } else { 0.0 };
        let scale = max_abs(&self.c);
        let mut c = self.c.clone();
        while let Some(&last) = c.last() {
            if last == 0.0 || last.abs() <= rel * scale {
                c.pop();
            } else {
                break;
            }
        }
        Poly { c }
    }
}

fn max_abs(c: &[f64]) -> f64 {
    c.iter().fold(0.0_f64, |m, x| m.max(x.abs()))
}

/// Long division; the returned remainder vector has the length of `a` (its
/// entries from `deg d` upward are zero). `d` must be nonzero with a nonzero
/// last entry.
fn long_div(a: &[f64], d: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let m = d.len() - 1;
    let mut r = a.to_vec();
    if r.len() <= m {
        return (Vec::new(), r);
    }
    let mut q = vec![0.0; r.len() - m];
    for i in (m..r.len()).rev() {
        let qi = r[i] / d[m];
        q[i - m] = qi;
        for j in 0..=m {
            r[i - m + j] -= qi * d[j];
        }
        r[i] = 0.0;
    }
    (q, r)
}

/// Trim exact trailing zeros, then scale to max-abs coefficient in $[1, 2)$
/// by a power of two (positive and exact, so signs and zeros are kept). Returns `false` for the zero polynomial.
fn normalize(c: &mut Vec<f64>) -> bool {
    trim_exact(c);
    let m = max_abs(c);
    if m == 0.0 {
        c.clear();
        return false;
    }
    scale_pow2(c, m);
    true
}

/// Multiply by the power of two $2^{-e}$, $e = \lfloor \log_2 m \rfloor$, so
/// that the largest entry lands in about $[1, 2]$. Exact (no rounding), which
/// keeps e.g. $p(2) = 0$ exactly zero for an integer polynomial.
fn scale_pow2(c: &mut [f64], m: f64) {
    let e = m.log2().floor() as i32;
    if !(-2000..=2000).contains(&e) {
        return; // m is 0, inf or NaN: nothing sensible to do
    }
    // two factors so that each stays a normal power of two (m may be subnormal)
    let (e1, e2) = (-e / 2, -e - (-e / 2));
    let (f1, f2) = (pow2(e1), pow2(e2));
    for x in c.iter_mut() {
        *x = *x * f1 * f2;
    }
}

/// A positive multiple of $\operatorname{rem}(a, b)$ by pseudo-division, with
/// the [`REM_TOL`] cut-off; normalised, possibly empty (zero).
///
/// Each step replaces $r \leftarrow |b_m| r - \operatorname{sgn}(b_m) r_i t^{i-m} b$,
/// which multiplies $r$ by a positive number instead of dividing by $b_m$,
/// so a small leading coefficient cannot overflow the quotient.
fn pseudo_rem(a: &[f64], b: &[f64]) -> Vec<f64> {
    let m = b.len() - 1;
    let bm = b[m];
    let (sb, abm) = (bm.signum(), bm.abs());
    let mut r = a.to_vec();
    let mut mag: Vec<f64> = a.iter().map(|x| x.abs()).collect();
    for i in (m..r.len()).rev() {
        let ri = r[i];
        if ri.abs() <= REM_TOL * mag[i] {
            // noise: a quotient from it would only propagate rounding error
            r[i] = 0.0;
            mag[i] = 0.0;
            continue;
        }
        for j in 0..i {
            r[j] *= abm;
            mag[j] *= abm;
        }
        for j in 0..m {
            let t = sb * ri * b[j];
            r[i - m + j] -= t;
            mag[i - m + j] += t.abs();
        }
        r[i] = 0.0; // |b_m| r_i - sgn(b_m) r_i b_m = 0 exactly in exact arithmetic
        mag[i] = 0.0;
        // renormalise so repeated |b_m| factors cannot underflow
        let s = max_abs(&mag[..i]);
        if s > 0.0 {
            scale_pow2(&mut r[..i], s);
            scale_pow2(&mut mag[..i], s);
        }
    }
    r.truncate(m);
    for (x, &g) in r.iter_mut().zip(&mag) {
        if x.abs() <= REM_TOL * g {
            *x = 0.0;
        }
    }
    normalize(&mut r);
    r
}

/// Normalised Sturm chain of `p` (empty only for the zero polynomial). Its
/// last member is a numerical $\gcd(p, p')$.
fn build_chain(p: &[f64]) -> Vec<Vec<f64>> {
    let mut p0 = p.to_vec();
    if !normalize(&mut p0) {
        return Vec::new();
    }
    let mut chain = vec![p0];
    if chain[0].len() == 1 {
        return chain;
    }
    let mut p1: Vec<f64> = chain[0].iter().enumerate().skip(1).map(|(i, &c)| c * i as f64).collect();
    normalize(&mut p1);
    chain.push(p1);
    // degrees strictly decrease, so this runs at most deg(p) times
    while chain.last().is_some_and(|l| l.len() > 1) {
        let k = chain.len() - 1;
        let mut r = pseudo_rem(&chain[k - 1], &chain[k]);
        if r.is_empty() {
            break;
        }
        for x in r.iter_mut() {
            *x = -*x;
        }
        chain.push(r);
    }
    chain
}

/// Sign of $p(x)$ for a normalised coefficient vector, robust for huge and
/// infinite $x$: for $|x| > 1$ it evaluates the reversed polynomial at $1/x$,
/// $p(x) = x^n \sum_i c_i x^{i-n}$, which cannot overflow.
fn sign_at(c: &[f64], x: f64) -> f64 {
    if c.is_empty() {
        return 0.0;
    }
    let v = if x.abs() <= 1.0 {
        c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
    } else {
        let y = 1.0 / x;
        let r = c.iter().fold(0.0, |acc, &ci| acc * y + ci);
        let n = c.len() - 1;
        if x < 0.0 && n % 2 == 1 { -r } else { r }
    };
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

fn variations_of(chain: &[Vec<f64>], x: f64) -> usize {
    let mut last = 0.0;
    let mut n = 0;
    for c in chain {
        let s = sign_at(c, x);
        if s != 0.0 {
            if last != 0.0 && s != last {
                n += 1;
            }
            last = s;
        }
    }
    n
}

/// The raw Sturm sequence $p_0 = p, p_1 = p', p_{k+1} = -\operatorname{rem}(p_{k-1}, p_k)$,
/// each member scaled by a power of two to max-abs coefficient in $[1, 2)$, remainders cut off with
/// [`REM_TOL`]. Not divided by the gcd: if $p$ has multiple roots the last
/// member is (a multiple of) $\gcd(p, p')$. Empty for the zero polynomial.
pub fn sturm_sequence(p: &Poly) -> Vec<Poly> {
    build_chain(&p.c).into_iter().map(|c| Poly { c }).collect()
}

/// Sign variations $V(x)$ of a sequence at $x$ (zeros skipped; $x = \pm\infty$
/// uses the leading coefficients). NaN gives $0$.
pub fn sign_variations(seq: &[Poly], x: f64) -> usize {
    if x.is_nan() {
        return 0;
    }
    let mut last = 0.0;
    let mut n = 0;
    for p in seq {
        let s = sign_at(&p.c, x);
        if s != 0.0 {
            if last != 0.0 && s != last {
                n += 1;
            }
            last = s;
        }
    }
    n
}

/// A prepared root counter for one polynomial: the Sturm chain of its
/// square-free part, with the exact zero root split off and the variable
/// rescaled by a power of two. Build once, count many times (bisection).
#[derive(Debug, Clone)]
pub struct SturmChain {
    /// Chain of the square-free, zero-stripped polynomial in $u = t / 2^e$.
    chain: Vec<Vec<f64>>,
    /// Multiplicity of $t = 0$ as an exact root of the input.
    zero_mult: usize,
    /// $t = 2^{e} u$.
    exp: i32,
    /// Input was the zero polynomial (every $t$ is a root).
    zero_poly: bool,
}

impl SturmChain {
    pub fn new(p: &Poly) -> SturmChain {
        if p.is_zero() {
            return SturmChain { chain: Vec::new(), zero_mult: 0, exp: 0, zero_poly: true };
        }
        // exact factor t^k: a coefficient shift, no rounding
        let zero_mult = p.c.iter().position(|&x| x != 0.0).unwrap_or(0);
        let stripped = &p.c[zero_mult..];
        let (scaled, exp) = scale_variable(stripped);
        let mut chain = build_chain(&scaled);
        // divide out the numerical gcd until the chain ends in a constant;
        // each pass lowers the degree, so this terminates
        while chain.last().is_some_and(|g| g.len() > 1) {
            let g = chain.last().cloned().unwrap_or_default();
            let (mut q, _) = long_div(&chain[0], &g);
            if !q.iter().all(|x| x.is_finite()) || !normalize(&mut q) {
                // keep the undivided chain: still correct away from the
                // multiple roots themselves
                break;
            }
            chain = build_chain(&q);
        }
        SturmChain { chain, zero_mult, exp, zero_poly: false }
    }

    /// The input was the zero polynomial.
    pub fn is_zero_poly(&self) -> bool {
        self.zero_poly
    }

    fn to_u(&self, t: f64) -> f64 {
        t * pow2(-self.exp)
    }

    fn to_t(&self, u: f64) -> f64 {
        u * pow2(self.exp)
    }

    fn is_root_u(&self, u: f64) -> bool {
        self.chain.first().is_some_and(|c| sign_at(c, u) == 0.0)
    }

    fn count_u(&self, lo: f64, hi: f64) -> usize {
        variations_of(&self.chain, lo).saturating_sub(variations_of(&self.chain, hi))
    }

    /// Number of distinct real roots in $(a, b]$; $a, b$ may be $\pm\infty$.
    ///
    /// $0$ if $a \ge b$ or either is NaN. For the zero polynomial and
    /// $a < b$: `usize::MAX` (infinitely many).
    pub fn count_in(&self, a: f64, b: f64) -> usize {
        if a.is_nan() || b.is_nan() || a >= b {
            return 0;
        }
        if self.zero_poly {
            return usize::MAX;
        }
        let mut n = self.count_u(self.to_u(a), self.to_u(b));
        if self.zero_mult > 0 && a < 0.0 && 0.0 <= b {
            n += 1;
        }
        n
    }

    /// A strict bound $B$ with every root of the chain's polynomial in
    /// $(-B, B)$ ($u$ variable), from Cauchy's bound $1 + \max_i |c_i / c_n|$.
    fn root_bound_u(&self) -> f64 {
        let Some(c) = self.chain.first() else {
            return 1.0;
        };
        let n = c.len() - 1;
        let lead = c[n].abs();
        let m = c[..n].iter().fold(0.0_f64, |m, x| m.max(x.abs() / lead));
        let b = 2.0 * (1.0 + m); // factor 2: margin for rounding
        if b.is_finite() { b } else { f64::MAX }
    }

    /// Refine the single root in $(lo, hi]$ (u variable) to width `tol_u`
    /// by bisection on Sturm counts (consistent with the counts that isolated
    /// it).
    fn refine(&self, mut lo: f64, mut hi: f64, tol_u: f64) -> f64 {
        let mut vlo = variations_of(&self.chain, lo);
        // ~2100 halvings exhaust the f64 range; the bound just guards the loop
        for _ in 0..2200 {
            let mid = lo / 2.0 + hi / 2.0;
            if !(mid > lo && mid < hi) || hi / 2.0 - lo / 2.0 <= tol_u / 2.0 {
                break;
            }
            let vmid = variations_of(&self.chain, mid);
            if vlo.saturating_sub(vmid) >= 1 {
                hi = mid;
            } else {
                lo = mid;
                vlo = vmid;
            }
        }
        if self.is_root_u(hi) { hi } else { lo / 2.0 + hi / 2.0 }
    }

    /// Distinct roots in $(a, b]$, each to absolute accuracy `tol`, ascending.
    /// See [`real_roots_in`].
    pub fn roots_in(&self, a: f64, b: f64, tol: f64) -> Vec<f64> {
        let mut out = Vec::new();
        if a.is_nan() || b.is_nan() || a >= b || self.zero_poly {
            return out;
        }
        if self.zero_mult > 0 && a < 0.0 && 0.0 <= b {
            out.push(0.0);
        }
        let tol = if tol.is_finite() && tol > 0.0 { tol } else { 0.0 };
        let tol_u = self.to_u(tol);
        let bound = self.root_bound_u();
        let lo = self.to_u(a).max(-bound);
        let hi = self.to_u(b).min(bound);
        if lo < hi {
            let mut stack = vec![(lo, hi)];
            while let Some((lo, hi)) = stack.pop() {
                let k = self.count_u(lo, hi);
                if k == 0 {
                    continue;
                }
                if k == 1 {
                    out.push(self.to_t(self.refine(lo, hi, tol_u)));
                    continue;
                }
                let mid = lo / 2.0 + hi / 2.0;
                if !(mid > lo && mid < hi) || hi / 2.0 - lo / 2.0 <= tol_u / 2.0 {
                    // roots too close to separate at this resolution:
                    // reported once
                    out.push(self.to_t(mid));
                    continue;
                }
                stack.push((mid, hi));
                stack.push((lo, mid));
            }
        }
        // roots beyond the f64 range map to ±inf; they are counted but not listed
        out.retain(|x| x.is_finite());
        out.sort_by(f64::total_cmp);
        out
    }

    /// Smallest root $> a$. See [`first_root_after`].
    pub fn first_root_after(&self, a: f64) -> Option<f64> {
        if a.is_nan() || self.zero_poly {
            return None;
        }
        let zero = (self.zero_mult > 0 && a < 0.0).then_some(0.0_f64);
        let bound = self.root_bound_u();
        let mut lo = self.to_u(a).max(-bound);
        let mut hi = bound;
        let mut other = None;
        if lo < hi && self.count_u(lo, hi) > 0 {
            // keep the leftmost root in (lo, hi] while halving
            for _ in 0..2200 {
                let mid = lo / 2.0 + hi / 2.0;
                if !(mid > lo && mid < hi) {
                    break;
                }
                if self.count_u(lo, mid) > 0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let u = if self.is_root_u(hi) { hi } else { lo / 2.0 + hi / 2.0 };
            let t = self.to_t(u);
            // a root just above `a` can round onto `a`; it is still the answer
            if t.is_finite() {
                other = Some(t.max(a));
            }
        }
        match (zero, other) {
            (Some(z), Some(o)) => Some(z.min(o)),
            (z, o) => z.or(o),
        }
    }
}

/// $2^e$ for $|e| \le 1023$ (exact); saturates outside.
fn pow2(e: i32) -> f64 {
    2.0_f64.powi(e.clamp(-1022, 1023))
}

/// Rescale $t = 2^e u$ so that $|c_0 / c_n|^{1/n}$ (the geometric mean of the
/// root magnitudes) becomes about $1$. Powers of two make this exact, so
/// signs and the root set are unchanged; falls back to $e = 0$ if it would
/// overflow or push a coefficient into the subnormal range.
fn scale_variable(c: &[f64]) -> (Vec<f64>, i32) {
    let n = c.len().saturating_sub(1);
    if n == 0 {
        return (c.to_vec(), 0);
    }
    let g = (c[0].abs().log2() - c[n].abs().log2()) / n as f64;
    let e = g.round().clamp(-1000.0, 1000.0) as i32;
    if e == 0 {
        return (c.to_vec(), 0);
    }
    let f = pow2(e);
    let mut s = Vec::with_capacity(c.len());
    let mut fi = 1.0;
    for &ci in c {
        s.push(ci * fi);
        fi *= f;
    }
    let ok = s.iter().zip(c).all(|(&x, &o)| x.is_finite() && (o == 0.0 || x.abs() >= f64::MIN_POSITIVE));
    // also the bound 2^e itself must be finite and normal for the mapping back
    if ok && f.is_finite() && f >= f64::MIN_POSITIVE { (s, e) } else { (c.to_vec(), 0) }
}

/// Number of distinct real roots of `p` in $(a, b]$ ($a, b$ may be infinite).
///
/// $0$ for an empty interval ($a \ge b$) or NaN bounds; `usize::MAX` for the
/// zero polynomial on a nonempty interval.
pub fn count_roots_in(p: &Poly, a: f64, b: f64) -> usize {
    SturmChain::new(p).count_in(a, b)
}

/// Whether $p$ has a root $t \in (0, \infty)$.
///
/// $t = 0$ itself is excluded (a root exactly at $0$ does not count); the
/// zero polynomial gives `true` (it vanishes everywhere). This is
/// $V(0) - V(+\infty) > 0$; both ends are evaluated exactly from the chain's
/// constant and leading coefficients.
pub fn has_root_in_open_half_line(p: &Poly) -> bool {
    if p.is_zero() {
        return true;
    }
    count_roots_in(p, 0.0, f64::INFINITY) > 0
}

/// The distinct real roots of `p` in $(a, b]$, ascending, each to absolute
/// accuracy about `tol` (a non-positive or non-finite `tol` refines to
/// floating-point resolution).
///
/// Roots are isolated by bisecting with Sturm counts, then refined by
/// bisection. Roots that cannot be separated within `tol` are reported once.
/// Empty for the zero polynomial (its roots are not a finite set), for empty
/// intervals and NaN bounds.
pub fn real_roots_in(p: &Poly, a: f64, b: f64, tol: f64) -> Vec<f64> {
    SturmChain::new(p).roots_in(a, b, tol)
}

/// The smallest real root $t > a$ of `p`, refined to floating-point
/// resolution; `None` if there is none. Also `None` for the zero polynomial
/// (every point is a root, so there is no smallest one $> a$) — check
/// [`Poly::is_zero`] when that matters.
pub fn first_root_after(p: &Poly, a: f64) -> Option<f64> {
    SturmChain::new(p).first_root_after(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pr(roots: &[f64]) -> Poly {
        Poly::from_roots(roots).unwrap()
    }

    /// Independent route: sign changes of `p` on a uniform grid. Only valid
    /// for simple roots separated by more than the grid step.
    fn grid_sign_changes(p: &Poly, a: f64, b: f64, n: usize) -> usize {
        let mut count = 0;
        let mut last = p.eval(a).signum();
        for i in 1..=n {
            let t = a + (b - a) * i as f64 / n as f64;
            let v = p.eval(t);
            if v == 0.0 {
                continue;
            }
            if v.signum() != last {
                count += 1;
            }
            last = v.signum();
        }
        count
    }

    fn assert_roots(found: &[f64], want: &[f64], tol: f64) {
        assert_eq!(found.len(), want.len(), "found {found:?}, want {want:?}");
        for (f, w) in found.iter().zip(want) {
            assert!((f - w).abs() <= tol, "found {found:?}, want {want:?}");
        }
    }

    #[test]
    fn basic_ops() {
        let p = Poly::new(vec![1.0, -3.0, 2.0, 0.0, 0.0]).unwrap();
        assert_eq!(p.degree(), Some(2));
        assert_eq!(p.eval(2.0), 3.0);
        assert_eq!(p.derivative().unwrap().coeffs(), &[-3.0, 4.0]);
        let d = Poly::new(vec![-1.0, 1.0]).unwrap();
        let (q, r) = p.div_rem(&d).unwrap();
        assert_eq!(q.coeffs(), &[-1.0, 2.0]);
        assert!(r.is_zero());
        assert_eq!(p.rem(&Poly::zero()), Err(PolyError::DivisionByZero));
        assert_eq!(Poly::new(vec![1.0, f64::NAN]), Err(PolyError::NonFinite { index: 1 }));
        assert_eq!(pr(&[1.0, 2.0]).coeffs(), &[2.0, -3.0, 1.0]);
        assert_eq!(pr(&[1.0]).mul(&pr(&[2.0])).unwrap(), pr(&[1.0, 2.0]));
        // exact-zero trimming only; relative trim is explicit
        let tiny = Poly::new(vec![1.0, -1.0, 1e-20]).unwrap();
        assert_eq!(tiny.degree(), Some(2));
        assert_eq!(tiny.trimmed(1e-15).degree(), Some(1));
    }

    #[test]
    fn quintic_five_real_roots() {
        let roots = [1.0, 2.0, 3.0, 4.0, 5.0];
        let p = pr(&roots);
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 5);
        assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 5);
        assert_eq!(count_roots_in(&p, 2.5, f64::INFINITY), 3);
        // half-open (a, b]: 2 in, 1 out (exact roots, exact coefficients)
        assert_eq!(count_roots_in(&p, 1.0, 2.0), 1);
        assert_eq!(count_roots_in(&p, 5.0, 6.0), 0);
        assert!(has_root_in_open_half_line(&p));
        assert_eq!(grid_sign_changes(&p, 0.0, 6.0, 6001), 5);
        // tolerance 1e-9: simple roots, well conditioned, refined to 1e-12
        assert_roots(&real_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY, 1e-12), &roots, 1e-9);
        let f = first_root_after(&p, 2.5).unwrap();
        assert!((f - 3.0).abs() < 1e-12);
        assert!((first_root_after(&p, 0.0).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(first_root_after(&p, 5.0), None);
    }

    #[test]
    fn quintic_close_roots() {
        let roots = [1.0, 1.001, 2.0, 3.0, 10.0];
        let p = pr(&roots);
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 5);
        assert_eq!(count_roots_in(&p, 0.9995, 1.0005), 1);
        assert_eq!(count_roots_in(&p, 1.0005, 1.0015), 1);
        // the pair is 1e-3 apart: a grid finer than that sees both
        assert_eq!(grid_sign_changes(&p, 0.0, 11.0, 110_001), 5);
        // 1e-9: root sensitivity of the close pair ~ eps*sum|c_i|/|p'| ~ 1e-11
        assert_roots(&real_roots_in(&p, 0.0, f64::INFINITY, 1e-13), &roots, 1e-9);
        // the cluster is missed by a coarse grid but not by Sturm
        assert_eq!(grid_sign_changes(&p, 0.5, 10.5, 10), 3);
    }

    #[test]
    fn closer_pairs() {
        for gap in [1e-4, 1e-5] {
            let p = pr(&[-1.0, 0.5, 0.5 + gap, 2.0]);
            assert_eq!(count_roots_in(&p, 0.0, 1.0), 2, "gap {gap}");
            let r = real_roots_in(&p, 0.0, 1.0, 1e-14);
            assert_eq!(r.len(), 2, "gap {gap}");
        }
    }

    #[test]
    fn wilkinson_10() {
        let roots: Vec<f64> = (1..=10).map(f64::from).collect();
        let p = pr(&roots);
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 10);
        assert_eq!(count_roots_in(&p, 0.0, 5.5), 5);
        assert_eq!(count_roots_in(&p, 5.5, 10.5), 5);
        assert_eq!(grid_sign_changes(&p, 0.5, 10.5, 10_000), 10);
        // 1e-7: conditioning of the larger roots is ~1e5, times eps ~ 1e-11
        assert_roots(&real_roots_in(&p, 0.0, 11.0, 1e-12), &roots, 1e-7);
    }

    #[test]
    fn multiple_roots() {
        // (t-1)^2 (t+2): two distinct roots, no sign change at 1
        let p = pr(&[1.0, 1.0, -2.0]);
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 2);
        assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 1);
        assert!(has_root_in_open_half_line(&p));
        assert_eq!(grid_sign_changes(&p, 0.0, 3.0, 3001), 0); // sampling misses it
        assert_roots(&real_roots_in(&p, -10.0, 10.0, 1e-12), &[-2.0, 1.0], 1e-8);
        assert!((first_root_after(&p, 0.0).unwrap() - 1.0).abs() < 1e-8);
        // the raw chain ends in gcd(p, p') = t - 1 (up to scale)
        let seq = sturm_sequence(&p);
        let g = seq.last().unwrap();
        assert_eq!(g.degree(), Some(1));
        assert!((g.coeffs()[0] / g.coeffs()[1] + 1.0).abs() < 1e-12);

        // (t-0.5)^3
        let p = pr(&[0.5, 0.5, 0.5]);
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 1);
        assert_eq!(count_roots_in(&p, 0.0, 1.0), 1);
        assert_eq!(count_roots_in(&p, 0.6, 1.0), 0);
        assert_roots(&real_roots_in(&p, 0.0, 1.0, 1e-12), &[0.5], 1e-8);

        // (t-1)^2 (t-2)^2 (t+1): no sign change anywhere in (0, inf)
        let p = pr(&[1.0, 1.0, 2.0, 2.0, -1.0]);
        assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 2);
        assert_eq!(grid_sign_changes(&p, 0.0, 3.0, 3001), 0);
        assert_roots(&real_roots_in(&p, 0.0, 3.0, 1e-12), &[1.0, 2.0], 1e-8);

        // double root and its tolerance story: (t - 1)^2 + 1e-4 has no real
        // roots and must not be merged into a double root
        let p = Poly::new(vec![1.0 + 1e-4, -2.0, 1.0]).unwrap();
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 0);
    }

    #[test]
    fn no_real_roots() {
        let p = Poly::new(vec![1.0, 0.0, 1.0]).unwrap().mul(&Poly::new(vec![3.0, 0.0, 0.0, 0.0, 1.0]).unwrap()).unwrap();
        assert_eq!(p.degree(), Some(6));
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 0);
        assert!(!has_root_in_open_half_line(&p));
        assert!(real_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY, 1e-12).is_empty());
        assert_eq!(first_root_after(&p, f64::NEG_INFINITY), None);
    }

    #[test]
    fn negative_roots_only() {
        let p = pr(&[-1.0, -2.0, -3.0]);
        assert!(!has_root_in_open_half_line(&p));
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, 0.0), 3);
        assert_roots(&real_roots_in(&p, f64::NEG_INFINITY, 0.0, 1e-12), &[-3.0, -2.0, -1.0], 1e-9);
        assert!((first_root_after(&p, f64::NEG_INFINITY).unwrap() + 3.0).abs() < 1e-9);
    }

    #[test]
    fn root_exactly_at_zero() {
        let p = pr(&[0.0, -1.0]); // t (t + 1)
        assert!(!has_root_in_open_half_line(&p));
        assert_eq!(count_roots_in(&p, -0.5, 0.0), 1); // 0 is in (-0.5, 0]
        assert_eq!(count_roots_in(&p, 0.0, 1.0), 0);
        assert_eq!(first_root_after(&p, -0.5), Some(0.0));
        assert_eq!(first_root_after(&p, 0.0), None);
        let p = pr(&[0.0, 0.0, 1.0]); // t^2 (t - 1)
        assert!(has_root_in_open_half_line(&p));
        assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), 2);
        assert_roots(&real_roots_in(&p, -1.0, 2.0, 1e-12), &[0.0, 1.0], 1e-9);
        assert!((first_root_after(&p, 0.0).unwrap() - 1.0).abs() < 1e-12);
    }

    /// $p(t) = \sum a_i t^i$ with $a_i = s_i \lambda^i / i!$, the shape of
    /// $e^{\lambda t} z_3(t)$ for a chain with a repeated pole.
    fn exp_type(lambda: f64, signs: &[f64]) -> Poly {
        let mut c = Vec::new();
        let mut f = 1.0;
        for (i, s) in signs.iter().enumerate() {
            if i > 0 {
                f *= lambda / i as f64;
            }
            c.push(s * f);
        }
        Poly::new(c).unwrap()
    }

    #[test]
    fn exp_type_coefficients() {
        for lambda in [0.3, 1.0, 4.0, 25.0] {
            // all positive: no positive root (Descartes: 0 sign changes)
            let p = exp_type(lambda, &[1.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
            assert!(!has_root_in_open_half_line(&p), "lambda {lambda}");
            // one sign change in coefficients: exactly one positive root
            let p = exp_type(lambda, &[1.0, 2.0, 1.0, 0.5, 0.0, -1.0]);
            assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 1, "lambda {lambda}");
            let r = first_root_after(&p, 0.0).unwrap();
            assert!(p.eval(r * (1.0 - 1e-9)) > 0.0 && p.eval(r * (1.0 + 1e-9)) < 0.0);
            // compare with a grid over a window that covers the root bound
            let hi = 20.0 / lambda;
            assert_eq!(grid_sign_changes(&p, 0.0, hi, 100_000), 1);
            // two sign changes: 1 - t + ... with a dip below zero
            let p = exp_type(lambda, &[1.0, -3.0, 1.0, 0.0, 0.0, 0.1]);
            let n = count_roots_in(&p, 0.0, f64::INFINITY);
            assert_eq!(n, grid_sign_changes(&p, 0.0, 200.0 / lambda, 400_000), "lambda {lambda}");
            assert_eq!(n, 2, "lambda {lambda}");
        }
    }

    /// Deterministic pseudo-random products of real roots and complex pairs,
    /// checked against the construction and a grid scan.
    #[test]
    fn random_constructions() {
        let mut s: u64 = 0x2545_f491_4f6c_dd1d;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200 {
            let nreal = (rnd() * 7.0) as usize;
            let npair = (rnd() * 4.0) as usize;
            // real roots on a grid of spacing 0.25 in [-5, 5]: separated
            let mut roots: Vec<f64> = Vec::new();
            while roots.len() < nreal {
                let r = ((rnd() * 40.0).floor() - 20.0) * 0.25 + 0.1;
                if !roots.contains(&r) {
                    roots.push(r);
                }
            }
            let mut p = pr(&roots);
            for _ in 0..npair {
                let (re, im) = (rnd() * 10.0 - 5.0, 0.2 + rnd() * 3.0);
                p = p.mul(&Poly::new(vec![re * re + im * im, -2.0 * re, 1.0]).unwrap()).unwrap();
            }
            let pos = roots.iter().filter(|&&r| r > 0.0).count();
            assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), pos, "{roots:?} {p:?}");
            assert_eq!(count_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY), nreal);
            assert_eq!(grid_sign_changes(&p, -5.3, 5.3, 21_200), nreal);
            roots.sort_by(f64::total_cmp);
            // 1e-6: up to degree 12 with roots 0.25 apart, conditioning ~1e8
            assert_roots(&real_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY, 1e-12), &roots, 1e-6);
        }
    }

    #[test]
    fn scales() {
        // a genuine huge root from a tiny leading coefficient
        let p = Poly::new(vec![1.0, -1.0, 1e-20]).unwrap();
        assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 2);
        let r = real_roots_in(&p, 0.0, f64::INFINITY, 0.0);
        assert_eq!(r.len(), 2);
        assert!((r[0] - 1.0).abs() < 1e-12 && (r[1] / 1e20 - 1.0).abs() < 1e-9);
        // roots far from 1 in both directions (dynamic range 1e8)
        for roots in [[1e-3, 2e-3, 1e3, 3e3], [1e-4, 2e-4, 1e4, 3e4]] {
            let p = pr(&roots);
            assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 4);
            let r = real_roots_in(&p, 0.0, f64::INFINITY, 0.0);
            assert_eq!(r.len(), 4);
            for (x, w) in r.iter().zip(&roots) {
                assert!((x / w - 1.0).abs() < 1e-9, "{r:?}");
            }
        }
        // Documented limit, not a mathematical fact: 1e-6 and 2e-6 are 1e-12
        // apart relative to the root scale 3e6, below what REM_TOL resolves,
        // so they are merged into one (double) root. The error is on the
        // safe side: a root is still reported.
        let p = pr(&[1e-6, 2e-6, 1e6, 3e6]);
        assert_eq!(count_roots_in(&p, 0.0, f64::INFINITY), 3);
        assert!(has_root_in_open_half_line(&p));
    }

    /// Documents the tolerance: a complex pair within ~1e-7 of the real axis
    /// is numerically a double root and is reported as a real root (safe side
    /// for the set W); at 1e-5 it is resolved correctly.
    #[test]
    fn near_axis_complex_pair() {
        let make = |im: f64| Poly::new(vec![0.25 + im * im, -1.0, 1.0]).unwrap().mul(&pr(&[-1.0, 2.0])).unwrap();
        assert_eq!(count_roots_in(&make(1e-5), 0.0, 1.0), 0);
        assert_eq!(count_roots_in(&make(1e-8), 0.0, 1.0), 1);
        // and a real pair 1e-5 apart is resolved
        assert_eq!(count_roots_in(&pr(&[-1.0, 0.5, 0.5 + 1e-5, 2.0]), 0.0, 1.0), 2);
    }

    #[test]
    fn degenerate_inputs() {
        let z = Poly::zero();
        assert_eq!(count_roots_in(&z, 0.0, 1.0), usize::MAX);
        assert!(has_root_in_open_half_line(&z));
        assert!(real_roots_in(&z, 0.0, 1.0, 1e-9).is_empty());
        assert_eq!(first_root_after(&z, 0.0), None);
        let c = Poly::new(vec![-2.0]).unwrap();
        assert_eq!(count_roots_in(&c, f64::NEG_INFINITY, f64::INFINITY), 0);
        assert!(!has_root_in_open_half_line(&c));
        let p = pr(&[1.0, 2.0]);
        assert_eq!(count_roots_in(&p, f64::NAN, 3.0), 0);
        assert_eq!(count_roots_in(&p, 3.0, 0.0), 0);
        assert!(real_roots_in(&p, 0.0, f64::NAN, 1e-9).is_empty());
        assert_eq!(first_root_after(&p, f64::NAN), None);
        // nonsense tolerance falls back to full resolution
        assert_roots(&real_roots_in(&p, 0.0, 3.0, f64::NAN), &[1.0, 2.0], 1e-12);
        assert_roots(&real_roots_in(&p, 0.0, 3.0, -1.0), &[1.0, 2.0], 1e-12);
        // linear
        let l = Poly::new(vec![-3.0, 2.0]).unwrap();
        assert_eq!(first_root_after(&l, f64::NEG_INFINITY), Some(1.5));
        assert_eq!(sign_variations(&sturm_sequence(&l), f64::NAN), 0);
    }
}
