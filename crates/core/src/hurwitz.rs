//! Gains of a Brunovsky chain from desired closed-loop poles.
//!
//! For the chain $\dot z_1 = z_2, \dots, \dot z_n = v$ with
//! $v = -\sum_{i=1}^{n} k_i z_i$, the closed-loop characteristic polynomial is
//! $$s^n + k_n s^{n-1} + \dots + k_2 s + k_1,$$
//! so the gains for desired poles $p_1, \dots, p_n$ are the coefficients of
//! $\prod_i (s - p_i)$: $k_i$ is the coefficient of $s^{i-1}$, and
//! $k_1 = \prod_i (-p_i)$.
//!
//! Gains are returned as `Vec<f64>` in the order $k_1, \dots, k_n$, which is
//! also the ascending coefficient order of the characteristic polynomial
//! without its leading $1$.

use std::fmt;

/// Relative tolerance for conjugate pairing and for "imaginary part is zero":
/// poles usually come from arithmetic (e.g. $\lambda e^{\pm i\theta}$), so
/// exact equality of conjugates cannot be expected, but a mismatch above
/// $10^{-9}$ of the pole magnitude is a real input error, not rounding.
pub const PAIR_TOL: f64 = 1e-9;

/// Why a pole set cannot be turned into real stabilising gains.
#[derive(Debug, Clone, PartialEq)]
pub enum HurwitzError {
    /// No poles given ($n = 0$).
    Empty,
    /// Pole `index` has a NaN or infinite part (or a non-finite $\lambda$).
    NonFinite { index: usize },
    /// Pole `index` has $\operatorname{Re} \ge 0$: the chain would not be
    /// asymptotically stable.
    Unstable { index: usize, re: f64, im: f64 },
    /// Complex pole `index` has no unused conjugate partner within
    /// [`PAIR_TOL`], so the gains would not be real.
    Unpaired { index: usize, re: f64, im: f64 },
    /// The gains overflow `f64`.
    Overflow,
}

impl fmt::Display for HurwitzError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HurwitzError::Empty => write!(f, "empty pole set"),
            HurwitzError::NonFinite { index } => write!(f, "pole {index} is not finite"),
            HurwitzError::Unstable { index, re, im } => {
                write!(f, "pole {index} = {re} + {im}i has Re >= 0")
            }
            HurwitzError::Unpaired { index, re, im } => {
                write!(f, "complex pole {index} = {re} + {im}i has no conjugate partner")
            }
            HurwitzError::Overflow => write!(f, "gains overflow f64"),
        }
    }
}

impl std::error::Error for HurwitzError {}

fn is_real(re: f64, im: f64) -> bool {
    im.abs() <= PAIR_TOL * re.hypot(im)
}

/// Gains $k_1, \dots, k_n$ placing the poles of the chain at `poles`,
/// given as $(\operatorname{Re}, \operatorname{Im})$ pairs.
///
/// Complex poles must come in conjugate pairs (any order, matched within
/// [`PAIR_TOL`] relative to the pole magnitude); a pole whose imaginary part
/// is below that tolerance is taken as real. Each pair contributes the real
/// factor $s^2 - 2\,\mathrm{Re}\, s + |p|^2$, so no complex arithmetic is
/// needed and the gains are real by construction.
pub fn gains_from_poles(poles: &[(f64, f64)]) -> Result<Vec<f64>, HurwitzError> {
    if poles.is_empty() {
        return Err(HurwitzError::Empty);
    }
    for (index, &(re, im)) in poles.iter().enumerate() {
        if !re.is_finite() || !im.is_finite() {
            return Err(HurwitzError::NonFinite { index });
        }
    }
    for (index, &(re, im)) in poles.iter().enumerate() {
        if re >= 0.0 {
            return Err(HurwitzError::Unstable { index, re, im });
        }
    }
    // ascending coefficients of the monic product so far
    let mut c = vec![1.0];
    let mut used = vec![false; poles.len()];
    for i in 0..poles.len() {
        if used[i] {
            continue;
        }
        used[i] = true;
        let (re, im) = poles[i];
        if is_real(re, im) {
            c = mul_factor(&c, &[-re, 1.0]);
            continue;
        }
        // closest unused conjugate candidate
        let mut best: Option<(usize, f64)> = None;
        for (j, &(rj, ij)) in poles.iter().enumerate() {
            if used[j] || is_real(rj, ij) || ij.signum() == im.signum() {
                continue;
            }
            let d = (rj - re).hypot(ij + im);
            let scale = re.hypot(im).max(rj.hypot(ij));
            if d <= PAIR_TOL * scale && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        let Some((j, _)) = best else {
            return Err(HurwitzError::Unpaired { index: i, re, im });
        };
        used[j] = true;
        let (rj, ij) = poles[j];
        let (r, m) = ((re + rj) / 2.0, (im.abs() + ij.abs()) / 2.0);
        c = mul_factor(&c, &[r * r + m * m, -2.0 * r, 1.0]);
    }
    if !c.iter().all(|x| x.is_finite()) {
        return Err(HurwitzError::Overflow);
    }
    c.pop(); // the leading 1
    Ok(c)
}

fn mul_factor(a: &[f64], f: &[f64]) -> Vec<f64> {
    let mut c = vec![0.0; a.len() + f.len() - 1];
    for (i, &x) in a.iter().enumerate() {
        for (j, &y) in f.iter().enumerate() {
            c[i + j] += x * y;
        }
    }
    c
}

/// Gains for all $n$ poles at $-\lambda$: $(s + \lambda)^n$, i.e.
/// $k_i = \binom{n}{i-1} \lambda^{\,n-i+1}$.
///
/// For $n = 6$: $k_1 = \lambda^6$, $k_2 = 6\lambda^5$, $k_3 = 15\lambda^4$,
/// $k_4 = 20\lambda^3$, $k_5 = 15\lambda^2$, $k_6 = 6\lambda$.
/// Errors: $n = 0$, non-finite $\lambda$, $\lambda \le 0$ (pole at
/// $-\lambda$ not in the open left half plane, reported as pole $0$).
pub fn gains_all_at(lambda: f64, n: usize) -> Result<Vec<f64>, HurwitzError> {
    if n == 0 {
        return Err(HurwitzError::Empty);
    }
    if !lambda.is_finite() {
        return Err(HurwitzError::NonFinite { index: 0 });
    }
    if lambda <= 0.0 {
        return Err(HurwitzError::Unstable { index: 0, re: -lambda, im: 0.0 });
    }
    let mut k = Vec::with_capacity(n);
    let mut binom = 1.0_f64; // C(n, j), exact while below 2^53
    for j in 0..n {
        // k_{j+1} = C(n, j) lambda^(n - j)
        k.push(binom * lambda.powi((n - j) as i32));
        binom = binom * (n - j) as f64 / (j + 1) as f64;
    }
    if !k.iter().all(|x| x.is_finite()) {
        return Err(HurwitzError::Overflow);
    }
    Ok(k)
}

/// Characteristic polynomial $k_1 + k_2 s + \dots + k_n s^{n-1} + s^n$ as
/// ascending coefficients (the gains with a $1$ appended).
pub fn char_poly_from_gains(gains: &[f64]) -> Vec<f64> {
    let mut c = gains.to_vec();
    c.push(1.0);
    c
}

/// Routh–Hurwitz test: are all roots of $\sum_i a_i s^i$ (ascending
/// coefficients `coeffs`) in the open left half plane?
///
/// Independent of any pole computation. Exact trailing zeros are dropped.
/// `false` for the zero polynomial, for non-finite coefficients and for any
/// zero in the first column of the Routh array (marginal or indeterminate
/// cases are not Hurwitz). A nonzero constant has no roots and is `true`.
pub fn is_hurwitz(coeffs: &[f64]) -> bool {
    if !coeffs.iter().all(|x| x.is_finite()) {
        return false;
    }
    let mut a = coeffs.to_vec();
    while a.last() == Some(&0.0) {
        a.pop();
    }
    let Some(&lead) = a.last() else {
        return false;
    };
    let n = a.len() - 1;
    // make monic: positive scaling keeps the root set, avoids sign bookkeeping
    for x in a.iter_mut() {
        *x /= lead;
    }
    if n == 0 {
        return true;
    }
    // necessary condition, and it catches a_0 = 0 (root at 0) cheaply
    if a.iter().any(|&x| x <= 0.0) {
        return false;
    }
    // rows of the Routh array, highest power first
    let width = n / 2 + 1;
    let row = |start: usize| -> Vec<f64> {
        (0..width)
            .map(|j| {
                let p = n as isize - start as isize - 2 * j as isize;
                if p >= 0 { a[p as usize] } else { 0.0 }
            })
            .collect()
    };
    let mut prev = row(0);
    let mut cur = row(1);
    for _ in 1..n {
        if cur[0].is_nan() || cur[0] <= 0.0 {
            return false;
        }
        let next: Vec<f64> = (0..width)
            .map(|j| {
                let up = prev.get(j + 1).copied().unwrap_or(0.0);
                let here = cur.get(j + 1).copied().unwrap_or(0.0);
                (cur[0] * up - prev[0] * here) / cur[0]
            })
            .collect();
        prev = cur;
        cur = next;
    }
    cur[0] > 0.0 && cur[0].is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::poly::{Poly, real_roots_in};

    /// $|p(z)|$ for complex $z = x + iy$ (Horner in complex arithmetic).
    fn eval_complex(c: &[f64], x: f64, y: f64) -> f64 {
        let (mut re, mut im) = (0.0, 0.0);
        for &ci in c.iter().rev() {
            let (r, i) = (re * x - im * y + ci, re * y + im * x);
            re = r;
            im = i;
        }
        re.hypot(im)
    }

    /// Scale for a residual: $\sum_i |c_i| |z|^i$, the size of the terms.
    fn eval_scale(c: &[f64], x: f64, y: f64) -> f64 {
        let r = x.hypot(y);
        c.iter().rev().fold(0.0, |acc, &ci| acc * r + ci.abs())
    }

    #[test]
    fn all_at_lambda_n6() {
        for lambda in [0.5, 1.0, 2.0, 7.5] {
            let k = gains_all_at(lambda, 6).unwrap();
            let l = lambda;
            let want = [l.powi(6), 6.0 * l.powi(5), 15.0 * l.powi(4), 20.0 * l.powi(3), 15.0 * l * l, 6.0 * l];
            for (a, b) in k.iter().zip(&want) {
                assert!((a - b).abs() <= 1e-14 * b.abs(), "{k:?} {want:?}");
            }
            // the pole route agrees: six poles at -lambda
            let kp = gains_from_poles(&[(-lambda, 0.0); 6]).unwrap();
            for (a, b) in k.iter().zip(&kp) {
                assert!((a - b).abs() <= 1e-13 * b.abs());
            }
            assert!(is_hurwitz(&char_poly_from_gains(&k)));
        }
        assert_eq!(gains_all_at(3.0, 1).unwrap(), vec![3.0]);
    }

    #[test]
    fn complex_pair_and_real() {
        // (s^2 + 2s + 5)(s + 3) = s^3 + 5 s^2 + 11 s + 15
        let k = gains_from_poles(&[(-1.0, 2.0), (-3.0, 0.0), (-1.0, -2.0)]).unwrap();
        assert_eq!(k, vec![15.0, 11.0, 5.0]);
        assert!(is_hurwitz(&char_poly_from_gains(&k)));
        // a conjugate off by rounding still pairs
        let k2 = gains_from_poles(&[(-1.0, 2.0), (-1.0 + 1e-13, -2.0 - 1e-13), (-3.0, 0.0)]).unwrap();
        for (a, b) in k.iter().zip(&k2) {
            assert!((a - b).abs() < 1e-11);
        }
    }

    #[test]
    fn round_trip_real_poles() {
        let poles = [-5.0, -3.5, -2.0, -1.0, -0.5]; // ascending, as returned
        let k = gains_from_poles(&poles.map(|p| (p, 0.0))).unwrap();
        let p = Poly::new(char_poly_from_gains(&k)).unwrap();
        let roots = real_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY, 1e-13);
        assert_eq!(roots.len(), 5);
        // 1e-9: simple, well-separated roots of a degree-5 polynomial
        for (r, w) in roots.iter().zip(&poles) {
            assert!((r - w).abs() < 1e-9, "{roots:?}");
        }
    }

    #[test]
    fn round_trip_complex_poles() {
        let poles = [(-1.0, 2.0), (-1.0, -2.0), (-0.3, 4.0), (-0.3, -4.0), (-2.0, 0.0), (-6.0, 0.0)];
        let k = gains_from_poles(&poles).unwrap();
        let c = char_poly_from_gains(&k);
        assert_eq!(c.len(), 7);
        for &(x, y) in &poles {
            // residual relative to the term size: a few eps per term
            let res = eval_complex(&c, x, y) / eval_scale(&c, x, y);
            assert!(res < 1e-14, "pole ({x}, {y}) residual {res}");
        }
        // the only real roots are the two real poles
        let p = Poly::new(c.clone()).unwrap();
        let roots = real_roots_in(&p, f64::NEG_INFINITY, f64::INFINITY, 1e-13);
        assert_eq!(roots.len(), 2);
        assert!((roots[0] + 6.0).abs() < 1e-9 && (roots[1] + 2.0).abs() < 1e-9);
        assert!(is_hurwitz(&c));
    }

    #[test]
    fn routh_against_known_cases() {
        // s^3 + 2 s^2 + 3 s + 1: 2*3 > 1, Hurwitz
        assert!(is_hurwitz(&[1.0, 3.0, 2.0, 1.0]));
        // s^3 + s^2 + 2 s + 8: 1*2 < 8, not
        assert!(!is_hurwitz(&[8.0, 2.0, 1.0, 1.0]));
        // s^3 + s^2 + s + 1 = (s+1)(s^2+1): marginal, not
        assert!(!is_hurwitz(&[1.0, 1.0, 1.0, 1.0]));
        // negative leading coefficient, same roots
        assert!(is_hurwitz(&[-1.0, -3.0, -2.0, -1.0]));
        // root at 0
        assert!(!is_hurwitz(&[0.0, 1.0, 1.0]));
        assert!(is_hurwitz(&[2.0]));
        assert!(!is_hurwitz(&[]));
        assert!(!is_hurwitz(&[0.0, 0.0]));
        assert!(!is_hurwitz(&[1.0, f64::NAN, 1.0]));
    }

    #[test]
    fn routh_rejects_perturbed_unstable_sets() {
        // stable set, then one real pole moved to +0.1
        let stable = Poly::from_roots(&[-1.0, -2.0, -3.0, -4.0]).unwrap();
        assert!(is_hurwitz(stable.coeffs()));
        let unstable = Poly::from_roots(&[-1.0, -2.0, 0.1, -4.0]).unwrap();
        assert!(!is_hurwitz(unstable.coeffs()));
        // a complex pair pushed across the axis: (s^2 - 0.2 s + 4.01)(s + 3)(s + 1);
        // its coefficients are still all positive, so only the Routh rows catch it
        let k = gains_from_poles(&[(-1.0, 2.0), (-1.0, -2.0), (-3.0, 0.0), (-1.0, 0.0)]).unwrap();
        assert!(is_hurwitz(&char_poly_from_gains(&k)));
        let bad = Poly::new(vec![4.01, -0.2, 1.0]).unwrap().mul(&Poly::from_roots(&[-3.0, -1.0]).unwrap()).unwrap();
        assert!(bad.coeffs().iter().all(|&x| x > 0.0));
        assert!(!is_hurwitz(bad.coeffs()));
        // every gain vector from random stable poles passes
        let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut rnd = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..100 {
            let mut poles = Vec::new();
            for _ in 0..(1 + (rnd() * 3.0) as usize) {
                let (re, im) = (-0.1 - 3.0 * rnd(), 3.0 * rnd());
                poles.push((re, im));
                poles.push((re, -im));
            }
            let k = gains_from_poles(&poles).unwrap();
            assert!(is_hurwitz(&char_poly_from_gains(&k)), "{poles:?}");
        }
    }

    #[test]
    fn errors() {
        assert_eq!(gains_from_poles(&[]), Err(HurwitzError::Empty));
        assert_eq!(gains_from_poles(&[(-1.0, 0.0), (f64::NAN, 0.0)]), Err(HurwitzError::NonFinite { index: 1 }));
        assert_eq!(gains_from_poles(&[(-1.0, 0.0), (-1.0, f64::INFINITY)]), Err(HurwitzError::NonFinite { index: 1 }));
        assert_eq!(gains_from_poles(&[(-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]), Err(HurwitzError::Unstable { index: 1, re: 0.0, im: 1.0 }));
        assert_eq!(gains_from_poles(&[(-1.0, 0.0), (0.2, 0.0)]), Err(HurwitzError::Unstable { index: 1, re: 0.2, im: 0.0 }));
        assert_eq!(gains_from_poles(&[(-2.0, 0.0), (-1.0, 1.0)]), Err(HurwitzError::Unpaired { index: 1, re: -1.0, im: 1.0 }));
        // partner exists but with the wrong real part
        assert_eq!(gains_from_poles(&[(-1.0, 1.0), (-1.1, -1.0)]), Err(HurwitzError::Unpaired { index: 0, re: -1.0, im: 1.0 }));
        // two poles with the same sign of Im cannot pair with each other
        assert_eq!(gains_from_poles(&[(-1.0, 1.0), (-1.0, 1.0)]), Err(HurwitzError::Unpaired { index: 0, re: -1.0, im: 1.0 }));
        assert_eq!(gains_all_at(1.0, 0), Err(HurwitzError::Empty));
        assert_eq!(gains_all_at(f64::NAN, 3), Err(HurwitzError::NonFinite { index: 0 }));
        assert!(matches!(gains_all_at(0.0, 3), Err(HurwitzError::Unstable { .. })));
        assert!(matches!(gains_all_at(-1.0, 3), Err(HurwitzError::Unstable { .. })));
        assert_eq!(gains_all_at(1e300, 3), Err(HurwitzError::Overflow));
        assert_eq!(gains_from_poles(&[(-1e200, 0.0), (-1e200, 0.0)]), Err(HurwitzError::Overflow));
        assert!(!HurwitzError::Unpaired { index: 3, re: -1.0, im: 2.0 }.to_string().is_empty());
    }
}
