//! Dense linear solves over a generic [`Scalar`].
//!
//! Written by hand because nalgebra's and faer's decompositions require their
//! own field traits (`RealField`, `ComplexField`), which a Taylor jet does not
//! satisfy; mass matrices here are small ($n \le 10$), so Gaussian elimination
//! with partial pivoting (on the value part) is the right tool.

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::Dual64;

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
