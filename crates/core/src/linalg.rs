//! Dense linear solves over a generic [`Scalar`].
//!
//! Written by hand because nalgebra's and faer's decompositions require their
//! own field traits (`RealField`, `ComplexField`), which a Taylor jet does not
//! satisfy; the matrices here are small ($n \le 16$).
//!
//! Two solvers:
//! - [`solve_in_place`]: Gaussian elimination with partial pivoting on the
//!   value part, for general square matrices. It branches on values
//!   ([`Scalar::re`]), so it cannot run on [`crate::Lanes`].
//! - [`cholesky_in_place`] and [`cholesky_solve_in_place`] (together
//!   [`solve_spd_in_place`]): $A = LL^T$ for symmetric positive definite
//!   matrices (mass matrices), without pivoting and without reading a value:
//!   the same operations in the same order on every scalar, so a lane of
//!   [`crate::Batch`] reproduces the `f64` solve bit for bit.
//!
//! ## Why Cholesky, not $LDL^T$
//!
//! Both are backward stable on symmetric positive definite matrices without
//! pivoting. For Cholesky (Higham, *Accuracy and Stability of Numerical
//! Algorithms*, 2nd ed., thm. 10.4): $(A + \Delta A)\hat x = b$ with
//! $|\Delta A| \le \gamma_{3n+1}|L||L^T|$, and each entry of $|L||L^T|$ is at
//! most $\sqrt{a_{ii}a_{jj}}$ (Cauchy–Schwarz on the rows of $L$), so
//! $\|\Delta A\|_2 \le n\gamma_{3n+1}\|A\|_2$ whatever the condition number. They differ where
//! $A$ is *not* positive definite, which for a mass matrix means a negative
//! kinetic energy: the physics is wrong and the run must stop. Cholesky's
//! pivot $l_{jj} = \sqrt{d_j}$ is NaN for $d_j < 0$ and makes every later
//! entry of $L$ and every entry of every solution NaN (a NaN times anything,
//! zero included, is NaN); an exactly zero pivot divides by zero, giving
//! NaN or $\pm\infty$. So the failure shows in the result with no branch and
//! no extra operation. $LDL^T$ would carry on with $d_j < 0$ and return finite,
//! wrong-sign accelerations; catching that without a branch needs an
//! arithmetic indicator per pivot (e.g. $\sqrt{d_j}/\sqrt{d_j}$, one root and
//! one division), more work than Cholesky's roots. The roots are few ($n$ per
//! factorization, against $n^3/6$ multiply-adds) and correctly rounded on
//! every lane.

use std::ops::{Div, Mul};

use crate::scalar::Scalar;

/// Solves $A x = b$ in place for one right-hand side: `a` is row-major
/// $n \times n$ and is destroyed, `b` becomes $x$. Returns `false` if a pivot's
/// value part is zero or not finite (singular to working precision).
pub fn solve_in_place<S: Scalar>(a: &mut [S], b: &mut [S]) -> bool {
    let n = b.len();
    if a.len() != n * n {
        return false;
    }
    for col in 0..n {
        let mut piv = col;
        let mut best = a[col * n + col].re().abs();
        for row in col + 1..n {
            let v = a[row * n + col].re().abs();
            if v > best {
                best = v;
                piv = row;
            }
        }
        if !(best > 0.0 && best.is_finite()) {
            return false;
        }
        if piv != col {
            for k in 0..n {
                a.swap(col * n + k, piv * n + k);
            }
            b.swap(col, piv);
        }
        let d = a[col * n + col];
        for row in col + 1..n {
            let f = a[row * n + col] / d;
            if f.re() == 0.0 {
                continue;
            }
            for k in col..n {
                let t = a[col * n + k];
                a[row * n + k] -= f * t;
            }
            let t = b[col];
            b[row] -= f * t;
        }
    }
    for col in (0..n).rev() {
        let mut s = b[col];
        for k in col + 1..n {
            s -= a[col * n + k] * b[k];
        }
        b[col] = s / a[col * n + col];
    }
    true
}

/// Cholesky factorization $A = LL^T$ in place, without pivoting and without
/// reading a value (so it runs on lanes).
///
/// `a` is row-major $n \times n$ and symmetric; only its lower triangle
/// ($j \le i$) is read, and it is overwritten with $L$ (the strict upper
/// triangle is left as it was). Column by column:
/// $$l_{jj} = \sqrt{a_{jj} - \textstyle\sum_{k<j} l_{jk}^2},\qquad
/// l_{ij} = \big(a_{ij} - \textstyle\sum_{k<j} l_{ik}l_{jk}\big)/l_{jj}\quad (i > j).$$
/// Where $A$ is not positive definite the first pivot under the root that is
/// $\le 0$ yields $l_{jj}$ NaN (negative) or zero (and then divisions by zero):
/// see the module docs for how that reaches the solution.
/// Sizes up to 4 run a copy of the loops with $n$ known at compile time
/// (unrolled, no bounds checks): the same operations in the same order, so
/// the same bits as the general loop.
#[inline]
pub fn cholesky_in_place<S: Scalar>(a: &mut [S], n: usize) {
    match n {
        1 => cholesky_body(a, 1),
        2 => cholesky_body(a, 2),
        3 => cholesky_body(a, 3),
        4 => cholesky_body(a, 4),
        _ => cholesky_body(a, n),
    }
}

#[inline(always)]
fn cholesky_body<S: Scalar>(a: &mut [S], n: usize) {
    let a = &mut a[..n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let l = d.sqrt();
        a[j * n + j] = l;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / l;
        }
    }
}

/// Solves $LL^T X = C$ in place for the $k$ columns of row-major $C$
/// ($n \times k$), with $L$ the lower triangle of `l` from
/// [`cholesky_in_place`]: [`lower_solve_in_place`], then
/// [`lower_transpose_solve_in_place`]. Branch-free; a NaN or zero pivot of
/// $L$ makes every entry of the solution non-finite.
#[inline]
pub fn cholesky_solve_in_place<S: Scalar>(l: &[S], n: usize, c: &mut [S], k: usize) {
    lower_solve_in_place(l, n, c, k);
    lower_transpose_solve_in_place(l, n, c, k);
}

/// Forward substitution $LY = C$ in place, $L$ the lower triangle of
/// row-major `l` ($n \times n$), $C$ row-major $n \times k$. The factor may be
/// of another type than the right-hand side (`f64` constants applied to
/// lanes or jets: a constant block factored once in `f64`).
/// Small $n$ (and $k = 1$) are unrolled as in [`cholesky_in_place`].
#[inline]
pub fn lower_solve_in_place<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    match (n, k) {
        (1, 1) => lower_body(l, 1, c, 1),
        (2, 1) => lower_body(l, 2, c, 1),
        (3, 1) => lower_body(l, 3, c, 1),
        (4, 1) => lower_body(l, 4, c, 1),
        (2, _) => lower_body(l, 2, c, k),
        (3, _) => lower_body(l, 3, c, k),
        (4, _) => lower_body(l, 4, c, k),
        _ => lower_body(l, n, c, k),
    }
}

#[inline(always)]
fn lower_body<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    let (l, c) = (&l[..n * n], &mut c[..n * k]);
    for i in 0..n {
        for j in 0..i {
            let f = l[i * n + j];
            for col in 0..k {
                let t = c[j * k + col];
                c[i * k + col] -= t * f;
            }
        }
        let d = l[i * n + i];
        for col in 0..k {
            c[i * k + col] = c[i * k + col] / d;
        }
    }
}

/// Back substitution $L^T X = C$ in place (see [`lower_solve_in_place`]).
#[inline]
pub fn lower_transpose_solve_in_place<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    match (n, k) {
        (1, 1) => upper_body(l, 1, c, 1),
        (2, 1) => upper_body(l, 2, c, 1),
        (3, 1) => upper_body(l, 3, c, 1),
        (4, 1) => upper_body(l, 4, c, 1),
        (2, _) => upper_body(l, 2, c, k),
        (3, _) => upper_body(l, 3, c, k),
        (4, _) => upper_body(l, 4, c, k),
        _ => upper_body(l, n, c, k),
    }
}

#[inline(always)]
fn upper_body<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    let (l, c) = (&l[..n * n], &mut c[..n * k]);
    for i in (0..n).rev() {
        for j in i + 1..n {
            let f = l[j * n + i];
            for col in 0..k {
                let t = c[j * k + col];
                c[i * k + col] -= t * f;
            }
        }
        let d = l[i * n + i];
        for col in 0..k {
            c[i * k + col] = c[i * k + col] / d;
        }
    }
}

/// Solves $AX = C$ for symmetric positive definite $A$ (row-major
/// $n \times n$, destroyed: its lower triangle becomes the Cholesky factor)
/// and the $k$ columns of row-major $C$ ($n \times k$, overwritten by $X$),
/// with $n$ = `c.len() / k`. Branch-free (see the module docs): where $A$ is
/// not positive definite the solution is non-finite instead of an error.
#[inline]
pub fn solve_spd_in_place<S: Scalar>(a: &mut [S], c: &mut [S], k: usize) {
    let n = c.len().checked_div(k).unwrap_or(0);
    cholesky_in_place(a, n);
    cholesky_solve_in_place(a, n, c, k);
}

/// Runs `f` on a zeroed scratch slice of `len` scalars: on the stack up to 64
/// (16 when that suffices, so small systems do not clear a large array), on
/// the heap beyond. The right-hand sides of the mechanical plants use it for
/// their matrices ($n_q \le 8$ fits), so a step allocates nothing.
#[inline]
pub fn with_scratch<S: Scalar, R>(len: usize, f: impl FnOnce(&mut [S]) -> R) -> R {
    if len <= 16 {
        let mut a = [S::zero(); 16];
        f(&mut a[..len])
    } else if len <= 64 {
        let mut a = [S::zero(); 64];
        f(&mut a[..len])
    } else {
        f(&mut vec![S::zero(); len])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::{Batch, LANES, Lanes};
    use crate::scalar::Dual64;

    /// xorshift64: deterministic samples in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        }
    }

    /// A random symmetric positive definite $A = Q\,\mathrm{diag}(\lambda)\,Q^T$
    /// with eigenvalues log-spaced in $[1, \kappa]$ (the extremes included), $Q$
    /// orthonormalized (modified Gram-Schmidt, twice) from a random matrix.
    /// Returns $A$ and $\lambda_{\max} = \kappa$ (exact up to the rounding of forming $A$).
    fn random_spd(n: usize, kappa: f64, rng: &mut Rng) -> Vec<f64> {
        let mut q: Vec<f64> = (0..n * n).map(|_| rng.next()).collect(); // columns q[.. * n + j]
        for _ in 0..2 {
            for j in 0..n {
                for p in 0..j {
                    let d: f64 = (0..n).map(|i| q[i * n + j] * q[i * n + p]).sum();
                    for i in 0..n {
                        q[i * n + j] -= d * q[i * n + p];
                    }
                }
                let norm = (0..n).map(|i| q[i * n + j] * q[i * n + j]).sum::<f64>().sqrt();
                for i in 0..n {
                    q[i * n + j] /= norm;
                }
            }
        }
        let lambda: Vec<f64> = (0..n).map(|j| if n == 1 { 1.0 } else { kappa.powf(j as f64 / (n - 1) as f64) }).collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let v: f64 = (0..n).map(|k| q[i * n + k] * lambda[k] * q[j * n + k]).sum();
                a[i * n + j] = v;
                a[j * n + i] = v;
            }
        }
        a
    }

    fn norm2(v: &[f64]) -> f64 {
        v.iter().map(|x| x * x).sum::<f64>().sqrt()
    }

    /// Cholesky against the pivoting LU on random SPD matrices, n = 1..10,
    /// condition numbers 1 to 1e8, one and three right-hand sides.
    ///
    /// - Residual: backward stability (module docs) bounds
    ///   $\|A\hat x - b\|_2 \le n\gamma_{3n+1}\|A\|_2\|\hat x\|_2$, whatever $\kappa$;
    ///   forming the residual in f64 adds $\le (n+1)u\|A\|_2\|\hat x\|_2$ (the
    ///   rounding of $A$ itself is part of the matrix both solvers see). Bound:
    ///   $(n(3n+1) + n + 1)\,u\,\|A\|_2\|\hat x\|_2$, with $\|A\|_2 = \kappa$ to rounding
    ///   (a factor 2 covers that).
    /// - Against LU: both solutions are exact for matrices within their
    ///   backward errors, so they differ by at most $\kappa$ times the sum of the
    ///   backward errors, relative to $\|x\|$. LU's carries the growth factor,
    ///   at most $2^{n-1}$ with partial pivoting: bound
    ///   $2\kappa\,u\,(1 + 2^{n-1})\,n(3n+1)$ (to first order; the factor 2 for
    ///   the second-order terms and $\|A\|_2$'s rounding).
    #[test]
    fn cholesky_matches_pivoting_lu_within_the_condition_bound() {
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        let u = f64::EPSILON / 2.0;
        let mut worst = (0.0f64, 0.0f64);
        for n in 1..=10 {
            for kappa in [1.0, 1e2, 1e4, 1e8] {
                for k in [1, 3] {
                    let a = random_spd(n, kappa, &mut rng);
                    let c: Vec<f64> = (0..n * k).map(|_| rng.next()).collect();
                    let mut x = c.clone();
                    let mut l = a.clone();
                    solve_spd_in_place(&mut l, &mut x, k);
                    let nf = n as f64;
                    for col in 0..k {
                        let xc: Vec<f64> = (0..n).map(|i| x[i * k + col]).collect();
                        let bc: Vec<f64> = (0..n).map(|i| c[i * k + col]).collect();
                        let r: Vec<f64> = (0..n).map(|i| (0..n).map(|j| a[i * n + j] * xc[j]).sum::<f64>() - bc[i]).collect();
                        let rel = norm2(&r) / (kappa * norm2(&xc));
                        let bound = 2.0 * (nf * (3.0 * nf + 1.0) + nf + 1.0) * u;
                        assert!(rel <= bound, "n {n}, kappa {kappa:e}: residual {rel:e} > {bound:e}");
                        let mut lu = a.clone();
                        let mut xl = bc.clone();
                        assert!(solve_in_place(&mut lu, &mut xl));
                        let d: Vec<f64> = (0..n).map(|i| xc[i] - xl[i]).collect();
                        let fwd = norm2(&d) / norm2(&xl);
                        let fbound = 2.0 * kappa * u * (1.0 + 2f64.powi(n as i32 - 1)) * nf * (3.0 * nf + 1.0);
                        assert!(fwd <= fbound, "n {n}, kappa {kappa:e}: |x_chol - x_lu| / |x| = {fwd:e} > {fbound:e}");
                        worst = (worst.0.max(rel / u), worst.1.max(fwd / (kappa * u)));
                    }
                }
            }
        }
        // measured: residuals below ~2u, differences below ~10 kappa u
        eprintln!("worst residual / u = {:.2}, worst |x_chol - x_lu| / (|x| kappa u) = {:.2}", worst.0, worst.1);
    }

    /// On lanes, each lane of the factorization and solve equals the f64
    /// computation on that lane's matrix bit for bit, a lane whose matrix is
    /// not positive definite included (NaN there, and only there).
    #[test]
    fn cholesky_on_lanes_is_the_f64_cholesky_lane_by_lane() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        for n in [1, 2, 3, 4, 6, 8] {
            let k = 2;
            let mats: Vec<Vec<f64>> = (0..LANES)
                .map(|l| {
                    let mut a = random_spd(n, 1e3, &mut rng);
                    if l == 3 {
                        a[(n - 1) * n + n - 1] -= 2e3; // not positive definite: the last pivot is < 0
                    }
                    a
                })
                .collect();
            let rhs: Vec<Vec<f64>> = (0..LANES).map(|_| (0..n * k).map(|_| rng.next()).collect()).collect();
            let mut a: Vec<Batch> = (0..n * n).map(|e| Lanes(std::array::from_fn(|l| mats[l][e]))).collect();
            let mut c: Vec<Batch> = (0..n * k).map(|e| Lanes(std::array::from_fn(|l| rhs[l][e]))).collect();
            solve_spd_in_place(&mut a, &mut c, k);
            for l in 0..LANES {
                let (mut al, mut cl) = (mats[l].clone(), rhs[l].clone());
                solve_spd_in_place(&mut al, &mut cl, k);
                for e in 0..n * k {
                    assert_eq!(c[e].0[l].to_bits(), cl[e].to_bits(), "n {n}, lane {l}, entry {e}");
                }
                for i in 0..n {
                    for j in 0..=i {
                        assert_eq!(a[i * n + j].0[l].to_bits(), al[i * n + j].to_bits(), "n {n}, lane {l}, L[{i}][{j}]");
                    }
                }
                assert_eq!(cl.iter().all(|v| v.is_nan()), l == 3, "n {n}, lane {l}: NaN exactly where M is not positive definite");
            }
        }
    }

    /// Not positive definite: no panic, and a solution that cannot pass for
    /// accelerations: all NaN after a negative pivot (first, middle or last),
    /// all non-finite after an exactly zero one.
    #[test]
    fn non_positive_pivots_give_non_finite_solutions() {
        // indefinite, negative pivot at position 0, 1 or 2
        for a0 in [
            [-1.0, 0.5, 0.0, 0.5, 2.0, 0.1, 0.0, 0.1, 3.0],
            [1.0, 2.0, 0.0, 2.0, 1.0, 0.1, 0.0, 0.1, 3.0],
            [2.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.25],
        ] {
            let mut a = a0;
            let mut c = [1.0, -2.0, 0.5];
            solve_spd_in_place(&mut a, &mut c, 1);
            assert!(c.iter().all(|v| v.is_nan()), "{a0:?}: {c:?}");
        }
        // positive semidefinite, singular: zero pivot first, in the middle, last
        for a0 in [
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            [1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 2.0],
            [1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0],
        ] {
            for rhs in [[1.0, -2.0, 0.5], [0.0, 0.0, 0.0]] {
                let mut a = a0;
                let mut c = rhs;
                solve_spd_in_place(&mut a, &mut c, 1);
                assert!(c.iter().all(|v| !v.is_finite()), "{a0:?}, {rhs:?}: {c:?}");
            }
        }
    }

    /// On duals, Cholesky and the pivoting LU are two routes to the same
    /// derivative of the solution: value and eps parts agree to a few
    /// roundings (O(1) entries, condition ~10: 1e-14).
    #[test]
    fn cholesky_differentiates_like_lu_on_duals() {
        let p = Dual64::new(0.3, 1.0);
        let a0 = [p + 4.0, p * 0.5, Dual64::from_re(1.0), p * 0.5, p * p + 3.0, -p, Dual64::from_re(1.0), -p, Dual64::from_re(2.5)];
        let b0 = [Dual64::from_re(1.0), p, Dual64::from_re(-2.0)];
        let (mut a, mut b) = (a0, b0);
        solve_spd_in_place(&mut a, &mut b, 1);
        let (mut a, mut bl) = (a0, b0);
        assert!(solve_in_place(&mut a, &mut bl));
        for i in 0..3 {
            assert!((b[i].re - bl[i].re).abs() < 1e-14 && (b[i].eps - bl[i].eps).abs() < 1e-14, "{:?} vs {:?}", b[i], bl[i]);
        }
    }

    #[test]
    fn scratch_is_zeroed_and_sized() {
        for len in [0, 1, 16, 17, 64, 65, 300] {
            with_scratch::<f64, _>(len, |s| {
                assert_eq!(s.len(), len);
                assert!(s.iter().all(|&v| v == 0.0));
            });
        }
    }

    #[test]
    fn solves_and_reproduces_right_hand_side() {
        let a0 = [4.0, 1.0, 0.5, 1.0, 3.0, -1.0, 0.5, -1.0, 2.0];
        let x_true = [1.0, -2.0, 0.25];
        let b0: Vec<f64> = (0..3).map(|i| (0..3).map(|j| a0[i * 3 + j] * x_true[j]).sum()).collect();
        let (mut a, mut b) = (a0, b0.clone());
        assert!(solve_in_place(&mut a, &mut b));
        for i in 0..3 {
            assert!((b[i] - x_true[i]).abs() < 1e-14);
        }
        // needs pivoting: zero leading entry
        let mut a = [0.0, 1.0, 1.0, 0.0];
        let mut b = [2.0, 3.0];
        assert!(solve_in_place(&mut a, &mut b));
        assert_eq!(b, [3.0, 2.0]);
        let mut a = [1.0, 2.0, 2.0, 4.0];
        let mut b = [1.0, 1.0];
        assert!(!solve_in_place(&mut a, &mut b));
    }

    /// d/dp of the solution of A(p) x = b equals -A^{-1} A' x (implicit differentiation).
    #[test]
    fn dual_solution_derivative_matches_implicit_differentiation() {
        let p = Dual64::new(0.3, 1.0);
        let mut a = [p + 2.0, p * 0.5, Dual64::from_re(1.0), Dual64::from_re(3.0)];
        let mut b = [Dual64::from_re(1.0), Dual64::from_re(2.0)];
        assert!(solve_in_place(&mut a, &mut b));
        // finite-difference reference, h=1e-7: O(h) error ~1e-7 on O(1) derivatives
        let solve = |p: f64| {
            let mut a = [p + 2.0, 0.5 * p, 1.0, 3.0];
            let mut b = [1.0, 2.0];
            solve_in_place(&mut a, &mut b);
            b
        };
        let (xp, xm) = (solve(0.3 + 1e-7), solve(0.3 - 1e-7));
        for i in 0..2 {
            assert!((b[i].eps - (xp[i] - xm[i]) / 2e-7).abs() < 1e-6);
        }
    }
}
