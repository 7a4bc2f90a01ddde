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
//! - [`ldlt_in_place`] and [`ldlt_solve_in_place`] (together
//!   [`solve_spd_in_place`]): $A = LDL^T$ for symmetric positive definite
//!   matrices (mass matrices), without pivoting and without reading a value:
//!   the same operations in the same order on every scalar, so a lane of
//!   [`crate::Batch`] reproduces the `f64` solve bit for bit.
//!
//! ## Stability
//!
//! On symmetric positive definite matrices both $LDL^T$ and Cholesky are
//! backward stable without pivoting. For Cholesky $A = R^TR$ (Higham,
//! *Accuracy and Stability of Numerical Algorithms*, 2nd ed., thm. 10.4):
//! $(A + \Delta A)\hat x = b$ with $|\Delta A| \le \gamma_{3n+1}|R^T||R|$, and
//! each entry of $|R^T||R|$ is at most $\sqrt{a_{ii}a_{jj}}$ (Cauchy–Schwarz
//! on the columns of $R$), so $\|\Delta A\|_2 \le n\gamma_{3n+1}\|A\|_2$ whatever
//! the condition number. $LDL^T$ is Cholesky with the roots taken out
//! ($R = D^{1/2}L^T$) and has the same bound with $|L||D||L^T|$ (Higham
//! §10.4); the tests check the residual against it.
//!
//! ## Why $LDL^T$, not Cholesky
//!
//! - $LDL^T$ divides by the pivots themselves, Cholesky twice by their
//!   roots. Where the matrix decouples (a diagonal $M_1$ or $M_3$, a block
//!   diagonal $M$) $LDL^T$ returns exactly $c_i/a_{ii}$, as the pivoting LU
//!   did; Cholesky returns $(c_i/\sqrt{a_{ii}})/\sqrt{a_{ii}}$, a few ulps off.
//!   Exact values matter downstream: the backstepping paper's rest point
//!   $q_{2,2} = p_7/k_2 = 0.25$ comes out 0.25 (Cholesky: 0.24999999999999992),
//!   and `tests/tests/seed002_triangular.rs` asserts it to the bit.
//! - Where $A$ is *not* positive definite (for a mass matrix: a negative
//!   kinetic energy, which `validate` refuses at sampled configurations but a
//!   trajectory may reach), plain $LDL^T$ carries on with a negative pivot and
//!   returns finite, wrong-sign accelerations. So each pivot is replaced by
//!   $$\tilde d_j = d_j + (\sqrt{d_j} - \sqrt{d_j}),$$
//!   exactly $d_j$ when $d_j \ge 0$ (the root is finite, its difference with
//!   itself is $0$, and $d + 0 = d$), NaN when $d_j < 0$ (or $+\infty$). The NaN
//!   reaches every later entry of $L$ and $D$ and every entry of every
//!   solution (NaN times anything, zero included, is NaN); an exactly zero
//!   pivot divides by zero, giving NaN or $\pm\infty$. No branch, no value
//!   read: the failure shows in the result, and the simulator stops with a
//!   non-finite outcome. The price is one root per pivot, as many as
//!   Cholesky takes, and the roots never enter a solution's rounding.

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

/// $LDL^T$ factorization in place, without pivoting and without reading a
/// value (so it runs on lanes).
///
/// `a` is row-major $n \times n$ and symmetric; only its lower triangle
/// ($j \le i$) is read. On return the strict lower triangle holds the unit
/// lower triangular $L$, the diagonal the (guarded) pivots $D$, the strict
/// upper triangle $U = DL^T$ (the entries before the division, kept for the
/// later columns). Column by column (symmetric Gaussian elimination):
/// $$d_j = a_{jj} - \textstyle\sum_{k<j} l_{jk}u_{kj},\qquad
/// u_{ji} = a_{ij} - \textstyle\sum_{k<j} l_{ik}u_{kj},\quad l_{ij} = u_{ji}/\tilde d_j\quad (i > j),$$
/// $\tilde d_j = d_j + (\sqrt{d_j} - \sqrt{d_j})$: NaN for a negative pivot (module docs).
///
/// Sizes up to 4 run a copy of the loops with $n$ known at compile time
/// (unrolled, no bounds checks): the same operations in the same order, so
/// the same bits as the general loop.
#[inline]
pub fn ldlt_in_place<S: Scalar>(a: &mut [S], n: usize) {
    match n {
        1 => ldlt_body(a, 1),
        2 => ldlt_body(a, 2),
        3 => ldlt_body(a, 3),
        4 => ldlt_body(a, 4),
        _ => ldlt_body(a, n),
    }
}

/// $\tilde d = d + (\sqrt d - \sqrt d)$: $d$ itself for $d \ge 0$, NaN for $d < 0$.
#[inline(always)]
// `r - r` is the point: 0 for a finite root, NaN for the root of a negative pivot
#[allow(clippy::eq_op)]
pub fn guard_pivot<S: Scalar>(d: S) -> S {
    let r = d.sqrt();
    d + (r - r)
}

#[inline(always)]
fn ldlt_body<S: Scalar>(a: &mut [S], n: usize) {
    let a = &mut a[..n * n];
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[k * n + j];
        }
        let d = guard_pivot(d);
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[k * n + j];
            }
            a[j * n + i] = s;
            a[i * n + j] = s / d;
        }
    }
}

/// Solves $LDL^T X = C$ in place for the $k$ columns of row-major $C$
/// ($n \times k$), with the factors of [`ldlt_in_place`] in `f`:
/// [`unit_lower_solve_in_place`], [`diagonal_solve_in_place`],
/// [`unit_lower_transpose_solve_in_place`]. Branch-free; a NaN or zero pivot
/// makes every entry of the solution non-finite.
#[inline]
pub fn ldlt_solve_in_place<S: Scalar>(f: &[S], n: usize, c: &mut [S], k: usize) {
    unit_lower_solve_in_place(f, n, c, k);
    diagonal_solve_in_place(f, n, c, k);
    unit_lower_transpose_solve_in_place(f, n, c, k);
}

/// Dispatches small $n$ (and $k = 1$) to copies of a body with the sizes
/// known at compile time, as in [`ldlt_in_place`].
macro_rules! small_sizes {
    ($body:ident, $f:expr, $n:expr, $c:expr, $k:expr) => {
        match ($n, $k) {
            (1, 1) => $body($f, 1, $c, 1),
            (2, 1) => $body($f, 2, $c, 1),
            (3, 1) => $body($f, 3, $c, 1),
            (4, 1) => $body($f, 4, $c, 1),
            (2, _) => $body($f, 2, $c, $k),
            (3, _) => $body($f, 3, $c, $k),
            (4, _) => $body($f, 4, $c, $k),
            _ => $body($f, $n, $c, $k),
        }
    };
}

/// $LY = C$ in place for the unit lower triangular $L$ in the strict lower
/// triangle of row-major `l` ($n \times n$), $C$ row-major $n \times k$. The
/// factor may be of another type than the right-hand side: `f64` constants
/// applied to lanes or jets (a constant block factored once in `f64`).
#[inline]
pub fn unit_lower_solve_in_place<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    small_sizes!(unit_lower_body, l, n, c, k)
}

#[inline(always)]
fn unit_lower_body<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    let (l, c) = (&l[..n * n], &mut c[..n * k]);
    for i in 1..n {
        for j in 0..i {
            let f = l[i * n + j];
            for col in 0..k {
                let t = c[j * k + col];
                c[i * k + col] -= t * f;
            }
        }
    }
}

/// $DY = C$ in place for the diagonal $D$ of row-major `d` (see
/// [`unit_lower_solve_in_place`]).
#[inline]
pub fn diagonal_solve_in_place<S, T>(d: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    small_sizes!(diagonal_body, d, n, c, k)
}

#[inline(always)]
fn diagonal_body<S, T>(d: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    let (d, c) = (&d[..n * n], &mut c[..n * k]);
    for i in 0..n {
        let p = d[i * n + i];
        for col in 0..k {
            c[i * k + col] = c[i * k + col] / p;
        }
    }
}

/// $L^TY = C$ in place for the unit lower triangular $L$ of `l` (see
/// [`unit_lower_solve_in_place`]).
#[inline]
pub fn unit_lower_transpose_solve_in_place<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
where
    T: Copy,
    S: Scalar + Mul<T, Output = S> + Div<T, Output = S>,
{
    small_sizes!(unit_upper_body, l, n, c, k)
}

#[inline(always)]
fn unit_upper_body<S, T>(l: &[T], n: usize, c: &mut [S], k: usize)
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
    }
}

/// Solves $AX = C$ for symmetric positive definite $A$ (row-major
/// $n \times n$, destroyed: it becomes the $LDL^T$ factors)
/// and the $k$ columns of row-major $C$ ($n \times k$, overwritten by $X$),
/// with $n$ = `c.len() / k`. Branch-free (see the module docs): where $A$ is
/// not positive definite the solution is non-finite instead of an error.
#[inline]
pub fn solve_spd_in_place<S: Scalar>(a: &mut [S], c: &mut [S], k: usize) {
    let n = c.len().checked_div(k).unwrap_or(0);
    ldlt_in_place(a, n);
    ldlt_solve_in_place(a, n, c, k);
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

    /// $LDL^T$ against the pivoting LU on random SPD matrices, n = 1..10,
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
    fn ldlt_matches_pivoting_lu_within_the_condition_bound() {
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
                        assert!(fwd <= fbound, "n {n}, kappa {kappa:e}: |x_ldlt - x_lu| / |x| = {fwd:e} > {fbound:e}");
                        worst = (worst.0.max(rel / u), worst.1.max(fwd / (kappa * u)));
                    }
                }
            }
        }
        // measured: residuals below ~2u, differences below ~2 kappa u
        eprintln!("worst residual / u = {:.2}, worst |x_ldlt - x_lu| / (|x| kappa u) = {:.2}", worst.0, worst.1);
    }

    /// On lanes, each lane of the factorization and solve equals the f64
    /// computation on that lane's matrix bit for bit, a lane whose matrix is
    /// not positive definite included (NaN there, and only there).
    #[test]
    fn ldlt_on_lanes_is_the_f64_ldlt_lane_by_lane() {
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

    /// On duals, $LDL^T$ and the pivoting LU are two routes to the same
    /// derivative of the solution: value and eps parts agree to a few
    /// roundings (O(1) entries, condition ~10: 1e-14).
    #[test]
    fn ldlt_differentiates_like_lu_on_duals() {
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

    /// Where the matrix decouples, the solve is the division by the pivot
    /// itself: on diagonal matrices bit for bit $c_i/a_{ii}$, what the pivoting
    /// LU gives; block diagonal ones (2x2 blocks) agree with LU to roundings.
    #[test]
    fn decoupled_matrices_solve_exactly_like_lu() {
        let mut rng = Rng(0x1357_9BDF_2468_ACE0);
        for n in 1..=8 {
            for blocks in [false, true] {
                let mut a = vec![0.0; n * n];
                for i in 0..n {
                    a[i * n + i] = 1.0 + 9.0 * (rng.next() + 1.0);
                }
                if blocks {
                    for i in (0..n - 1).step_by(2) {
                        let v = 0.5 * rng.next();
                        a[i * n + i + 1] = v;
                        a[(i + 1) * n + i] = v;
                    }
                }
                let c: Vec<f64> = (0..n).map(|_| 10.0 * rng.next()).collect();
                let (mut f, mut x) = (a.clone(), c.clone());
                solve_spd_in_place(&mut f, &mut x, 1);
                let (mut lu, mut xl) = (a.clone(), c.clone());
                assert!(solve_in_place(&mut lu, &mut xl));
                if !blocks {
                    for i in 0..n {
                        assert_eq!(x[i].to_bits(), (c[i] / a[i * n + i]).to_bits(), "n {n}: x[{i}]");
                    }
                }
                // 2x2 blocks: LU's back substitution divides once by the pivot where
                // LDL^T scales first, so they differ by roundings amplified by the
                // condition number: blocks with eigenvalues in [0.5, 20] (|v| <= 0.5),
                // kappa <= 40, a few roundings each: 200 eps of the largest |x|
                let xmax = xl.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                for i in 0..n {
                    assert!((x[i] - xl[i]).abs() <= 200.0 * f64::EPSILON * xmax, "n {n}, blocks {blocks}: x[{i}] {} vs LU {}", x[i], xl[i]);
                }
            }
        }
    }

    /// The pivot guard is the identity on $[0, \infty)$ (subnormals and zero
    /// included) and NaN below, on f64 and on duals and jets (value and
    /// derivative parts unchanged where it passes).
    #[test]
    fn pivot_guard_passes_nonnegative_pivots_unchanged() {
        for d in [0.0, 5e-324, 1e-300, 0.3, 1.0, 7.5e10, f64::MAX] {
            assert_eq!(guard_pivot(d).to_bits(), d.to_bits(), "{d}");
        }
        for d in [-5e-324, -1e-300, -2.0, f64::NEG_INFINITY, f64::INFINITY, f64::NAN] {
            assert!(guard_pivot(d).is_nan(), "{d}");
        }
        let g = guard_pivot(Dual64::new(2.5, -1.25));
        assert_eq!((g.re, g.eps), (2.5, -1.25));
        assert!(guard_pivot(Dual64::new(-2.5, 1.0)).re.is_nan());
        let j = crate::jet::Jet::from_coeffs(&[2.5, -1.0, 0.25, 3.0]);
        assert_eq!(guard_pivot(j).coeffs(), j.coeffs());
        let lanes = guard_pivot(Lanes([1.0, -1.0, 0.0, 2.0, -0.5, 3.0, 4.0, 5.0]));
        for (l, want) in lanes.0.iter().zip([Some(1.0), None, Some(0.0), Some(2.0), None, Some(3.0), Some(4.0), Some(5.0)]) {
            assert!(want.map_or(l.is_nan(), |w| *l == w), "{l}");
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
