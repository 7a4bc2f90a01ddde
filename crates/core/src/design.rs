//! Automatic pole design for a Brunovsky chain from the plant's spectrum.
//!
//! A nonregular linearizing controller (Ge, Sun, Lee, "Nonregular feedback
//! linearization for a class of second-order nonlinear systems", (10)-(12) and
//! (22)-(26)) turns the closed loop into the chain $z^{(r)} = v$ with
//! $z = [h, L_X h, \dots, L_X^{r-1} h]$ and $v = -\sum_i l_i z_i$. Linearized at
//! the equilibrium, the field $X$ (the closed loop with $u_1 = 0$) is
//! $\dot x = A x$ and, since $z = T x$ with the observability matrix $T$ of
//! $(A, \partial h)$, $L_X^r h = -\sum_i a_i z_i$ where
//! $s^r + a_r s^{r-1} + \dots + a_1 = \det(sI - A)$. The input then has to supply
//! $$\gamma_1 u_1 = v - L_X^r h = -\sum_i (l_i - a_i) z_i:$$
//! the difference between the desired and the open-loop characteristic
//! polynomials, weighted by $z$. A spring-loaded start has
//! $z_k(0) \sim \omega^{k-1}\delta$ for a spring mode $\omega$ and a deflection
//! $\delta$ (seed-000 errata), so poles far from $\operatorname{spec} A$ (e.g.
//! all at one $-\lambda$) multiply these huge $z_k$ by large $l_k - a_k$: the
//! transient peaks. Poles *at* the spectrum cost nothing, but the spectrum of a
//! conservative arm lies on or mirrored about the imaginary axis.
//!
//! **The rule** ([`place_from_spectrum`]): every open-loop mode $\mu$ of $A$ keeps
//! its frequency $\operatorname{Im}\mu$ and gets the decay rate
//! $$\sigma(\mu) = \max\big(|\operatorname{Re}\mu|,\ \zeta|\mu|,\ \sigma_{\min}\big),\qquad p = -\sigma(\mu) + i\operatorname{Im}\mu:$$
//! unstable modes are mirrored into the left half-plane (same $|\mu|$ when
//! $|\operatorname{Re}\mu|$ wins), undamped spring modes get the damping ratio
//! about $\zeta$, and slow or rigid modes (the double zero of a horizontal arm)
//! decay at least at $\sigma_{\min}$. The characteristic polynomial then differs
//! from the open loop's only by the added damping, so $l_k - a_k$ stays of the
//! order of the spring modes' own coefficients.
//!
//! The eigenvalues come from faer's dense eigendecomposition ([`eigenvalues`]).
//!
//! **The LQR alternative** ([`LqrProblem`]): the poles of the linear-quadratic
//! regulator of the chain's free input, with a prescribed degree of stability,
//! from the stable eigenvalues of the Hamiltonian matrix. The linearizing
//! controllers offer it as `design = "lqr"`, with Bryson weights on the angles,
//! the rates and every motor torque. It damps the spring modes that the rule above
//! leaves alone, and it keeps the torques of the slaved inputs in the cost. It
//! wins from spring-loaded starts and loses from starts with the springs at rest
//! (`docs/pole-design.md`).

use crate::jet::Jet;

/// How a controller's gains were chosen, for reports: offered by
/// [`crate::Controller::gain_design`] and printed by `nrfl check`, which checks
/// [`GainDesign::poles`] against the closed loop linearized at rest by finite
/// differences of the real plant and controller (a second route to the design).
#[derive(Debug, Clone, PartialEq)]
pub struct GainDesign {
    /// The rule in words, with its parameters (e.g. the bandwidth and damping factor).
    pub rule: String,
    /// The gains as the controller uses them.
    pub gains: Vec<f64>,
    /// The poles of the closed loop linearized at its equilibrium that the design
    /// predicts, both members of each conjugate pair, sorted by [`sort_poles`].
    pub poles: Vec<(f64, f64)>,
}

/// Damping floor $\zeta$ of the default rule: none. The decay floor alone
/// damps an undamped spring mode $\pm i\omega$ to $-\sigma_{\min} \pm i\omega$
/// (ratio $\sigma_{\min}/\omega \approx 0.05$ at 40 rad/s), adding only
/// $2\sigma_{\min} s$ to its factor $s^2 + \omega^2$. Measured on the 4-link
/// arm from a start with all links ~0.2 rad off their motors, the linearized
/// closed loop's peak torque grows with $\zeta$: 446 N m at $\zeta \le 0.05$,
/// 840 at 0.1, 1660 at 0.2, 3760 at 0.4 (`nrfl check --set controller.damping=...`).
pub const DEFAULT_DAMPING: f64 = 0.0;

/// Decay floor $\sigma_{\min}$ (1/s) of the default rule: the slowest mode
/// settles in about $4/\sigma_{\min} = 2$ s; the unit couplings
/// $\ddot q_{1,i} = q_{1,i+1}$ of (8) set a time scale of about 1 s, and a
/// smaller floor trades torque for time (4-link arm, same start: 220 N m at 1/s,
/// 446 at 2, 685 at 3).
pub const DEFAULT_MIN_DECAY: f64 = 2.0;

/// Parameters of [`place_from_spectrum`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoleRule {
    /// $\zeta$, in $[0, 1)$.
    pub damping: f64,
    /// $\sigma_{\min} > 0$.
    pub min_decay: f64,
}

impl Default for PoleRule {
    fn default() -> Self {
        PoleRule { damping: DEFAULT_DAMPING, min_decay: DEFAULT_MIN_DECAY }
    }
}

impl PoleRule {
    /// Checks $0 \le \zeta < 1$ and $\sigma_{\min} > 0$ (finite).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.damping >= 0.0 && self.damping < 1.0) {
            return Err(format!("damping = {} must be in [0, 1)", self.damping));
        }
        if !(self.min_decay > 0.0 && self.min_decay.is_finite()) {
            return Err(format!("min_decay = {} must be positive and finite", self.min_decay));
        }
        Ok(())
    }
}

/// Relative size below which an eigenvalue's imaginary part is rounding
/// (a real eigenvalue of a 16x16 matrix with entries ~1e3 comes out with
/// $|\operatorname{Im}| \lesssim 10^{-12}|\mu|$; a repeated one with
/// $\sqrt{\epsilon}$-size splitting, still far below this).
const REAL_TOL: f64 = 1e-6;

/// The eigenvalues $(\operatorname{Re}, \operatorname{Im})$ of the row-major
/// $n \times n$ matrix `a`, by faer's dense eigendecomposition, sorted by
/// decreasing modulus (then real part, then imaginary part). Complex ones come
/// in exact conjugate pairs. Errors on a wrong length, non-finite entries or a
/// failed iteration.
pub fn eigenvalues(a: &[f64], n: usize) -> Result<Vec<(f64, f64)>, String> {
    if a.len() != n * n || n == 0 {
        return Err(format!("eigenvalues: a {n}x{n} matrix needs {} entries, got {}", n * n, a.len()));
    }
    if let Some(i) = a.iter().position(|v| !v.is_finite()) {
        return Err(format!("eigenvalues: entry ({}, {}) = {} is not finite", i / n + 1, i % n + 1, a[i]));
    }
    // balanced first: faer's routine does not balance, and misses badly scaled spectra (see `balance`)
    let mut b = a.to_vec();
    balance(&mut b, n);
    let m = faer::Mat::<f64>::from_fn(n, n, |i, j| b[i * n + j]);
    let ev = m.eigenvalues().map_err(|e| format!("eigenvalues: the QR iteration did not converge ({e:?})"))?;
    // Make conjugates exact and real ones real: pair each Im > 0 with its partner.
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(n);
    let mut upper: Vec<(f64, f64)> = Vec::new();
    for c in &ev {
        let (re, im) = (c.re, c.im);
        if im.abs() <= REAL_TOL * re.hypot(im) {
            out.push((re, 0.0));
        } else if im > 0.0 {
            upper.push((re, im));
        }
    }
    if out.len() + 2 * upper.len() != n {
        return Err(format!("eigenvalues: the {n} eigenvalues do not form conjugate pairs: {ev:?}"));
    }
    for (re, im) in upper {
        out.push((re, im));
        out.push((re, -im));
    }
    sort_poles(&mut out);
    Ok(out)
}

/// Sorts by decreasing modulus, then by real part and imaginary part (a fixed order for printing and comparing).
pub fn sort_poles(p: &mut [(f64, f64)]) {
    p.sort_by(|a, b| {
        let (ma, mb) = (a.0.hypot(a.1), b.0.hypot(b.1));
        mb.total_cmp(&ma).then(a.0.total_cmp(&b.0)).then(b.1.total_cmp(&a.1))
    });
}

/// The poles of the rule in the module doc: $p = -\max(|\operatorname{Re}\mu|, \zeta|\mu|, \sigma_{\min}) + i\operatorname{Im}\mu$
/// for each $\mu$ of `spectrum` (conjugate pairs stay pairs).
pub fn place_from_spectrum(spectrum: &[(f64, f64)], rule: &PoleRule) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = spectrum
        .iter()
        .map(|&(re, im)| {
            let sigma = re.abs().max(rule.damping * re.hypot(im)).max(rule.min_decay);
            (-sigma, im)
        })
        .collect();
    sort_poles(&mut p);
    p
}

/// A linear-quadratic regulator problem: $\dot x = Ax + Bu$ ($n$ states, $m$
/// inputs, row-major matrices) with the cost
/// $$J = \int_0^\infty x^T Q x + 2x^T S u + u^T R u\,dt,$$
/// $Q \succeq 0$ ($n \times n$), $S$ ($n \times m$), $R \succ 0$ ($m \times m$) and
/// $Q - SR^{-1}S^T \succeq 0$. A torque cost $\tau^T W \tau$ with $\tau = Cx + Du$
/// gives $Q \mathrel{+}= C^TWC$, $S = C^TWD$, $R = D^TWD$ ([`LqrProblem::add_output_cost`]).
///
/// The double integrator $\ddot y = u$ with Bryson scales (1 for $y$ and $\dot y$,
/// 1 for $u$): its optimal poles are the roots of $s^2 + \sqrt3\,s + 1$.
/// ```
/// use nrfl_core::design::LqrProblem;
/// let mut p = LqrProblem::with_state_scales(vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 1.0], 2, 1, &[1.0, 1.0]);
/// p.add_output_cost(&[0.0, 0.0], &[1.0], &[1.0]); // the input itself, scale 1
/// let poles = p.closed_loop_poles(0.0).unwrap();
/// for (re, im) in poles {
///     assert!((re + 3f64.sqrt() / 2.0).abs() < 1e-12 && (im.abs() - 0.5).abs() < 1e-12);
/// }
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct LqrProblem {
    pub n: usize,
    pub m: usize,
    pub a: Vec<f64>,
    pub b: Vec<f64>,
    pub q: Vec<f64>,
    pub s: Vec<f64>,
    pub r: Vec<f64>,
}

impl LqrProblem {
    /// $\dot x = Ax + Bu$ with the state cost $Q = \operatorname{diag}(1/x_{\max,i}^2)$
    /// and no input cost yet (Bryson's rule: each state costs 1 at its scale).
    pub fn with_state_scales(a: Vec<f64>, b: Vec<f64>, n: usize, m: usize, scales: &[f64]) -> Self {
        let mut q = vec![0.0; n * n];
        for (i, x) in scales.iter().enumerate().take(n) {
            q[i * n + i] = 1.0 / (x * x);
        }
        LqrProblem { n, m, a, b, q, s: vec![0.0; n * m], r: vec![0.0; m * m] }
    }

    /// Adds the cost $\sum_k (y_k/y_{\max,k})^2$ of outputs $y = Cx + Du$ ($p$
    /// of them, $C$ row-major $p \times n$, $D$ $p \times m$): $W = \operatorname{diag}(1/y_{\max}^2)$.
    pub fn add_output_cost(&mut self, c: &[f64], d: &[f64], scales: &[f64]) {
        let (n, m) = (self.n, self.m);
        for (k, y) in scales.iter().enumerate() {
            let w = 1.0 / (y * y);
            let (ck, dk) = (&c[k * n..(k + 1) * n], &d[k * m..(k + 1) * m]);
            for i in 0..n {
                for j in 0..n {
                    self.q[i * n + j] += w * ck[i] * ck[j];
                }
                for j in 0..m {
                    self.s[i * m + j] += w * ck[i] * dk[j];
                }
            }
            for i in 0..m {
                for j in 0..m {
                    self.r[i * m + j] += w * dk[i] * dk[j];
                }
            }
        }
    }

    /// The poles of the optimal closed loop $\dot x = (A - BK)x$ with a
    /// prescribed degree of stability $\alpha \ge 0$: the regulator of the
    /// cost $\int e^{2\alpha t}(\dots)\,dt$, i.e. of $A + \alpha I$, whose poles all
    /// lie left of $-\alpha$ (Anderson & Moore, *Optimal Control: Linear
    /// Quadratic Methods*, sec. 3.5).
    ///
    /// They are the $n$ stable eigenvalues of the Hamiltonian
    /// $$H = \begin{bmatrix} \bar A & -BR^{-1}B^T \\ -\bar Q & -\bar A^T \end{bmatrix},\qquad
    /// \bar A = A + \alpha I - BR^{-1}S^T,\quad \bar Q = Q - SR^{-1}S^T,$$
    /// (whose spectrum is symmetric about the imaginary axis), shifted back by $-\alpha$;
    /// no Riccati solve is needed when only the poles are wanted. Errors when $R$ is
    /// singular or $H$ has eigenvalues on the imaginary axis (a mode there neither
    /// controllable nor seen by the cost: no stabilizing solution).
    pub fn closed_loop_poles(&self, alpha: f64) -> Result<Vec<(f64, f64)>, String> {
        let (n, m) = (self.n, self.m);
        if self.a.len() != n * n || self.b.len() != n * m || self.q.len() != n * n || self.s.len() != n * m || self.r.len() != m * m {
            return Err(format!("lqr: matrix sizes do not fit n = {n}, m = {m}"));
        }
        if !(alpha >= 0.0 && alpha.is_finite()) {
            return Err(format!("lqr: the degree of stability {alpha} must be >= 0 and finite"));
        }
        // R^-1 B^T (m x n) and R^-1 S^T (m x n), column by column
        let solve_r = |rhs: &dyn Fn(usize, usize) -> f64| -> Result<Vec<f64>, String> {
            let mut out = vec![0.0; m * n];
            for j in 0..n {
                let mut r = self.r.clone();
                let mut col: Vec<f64> = (0..m).map(|i| rhs(i, j)).collect();
                if !crate::linalg::solve_in_place(&mut r, &mut col) {
                    return Err("lqr: the input weight R is singular (no cost on some input)".into());
                }
                for i in 0..m {
                    out[i * n + j] = col[i];
                }
            }
            Ok(out)
        };
        let rib = solve_r(&|i, j| self.b[j * m + i])?;
        let ris = solve_r(&|i, j| self.s[j * m + i])?;
        let nn = 2 * n;
        let mut h = vec![0.0; nn * nn];
        for i in 0..n {
            for j in 0..n {
                let bs: f64 = (0..m).map(|k| self.b[i * m + k] * ris[k * n + j]).sum();
                let abar = self.a[i * n + j] + if i == j { alpha } else { 0.0 } - bs;
                let g: f64 = (0..m).map(|k| self.b[i * m + k] * rib[k * n + j]).sum();
                let ss: f64 = (0..m).map(|k| self.s[i * m + k] * ris[k * n + j]).sum();
                h[i * nn + j] = abar;
                h[i * nn + n + j] = -g;
                h[(n + i) * nn + j] = -(self.q[i * n + j] - ss);
                h[(n + j) * nn + n + i] = -abar;
            }
        }
        let ev = eigenvalues(&h, nn)?;
        let scale = ev.iter().map(|p| p.0.hypot(p.1)).fold(1.0, f64::max);
        let mut stable: Vec<(f64, f64)> = ev.iter().filter(|p| p.0 < -1e-9 * scale).map(|&(re, im)| (re - alpha, im)).collect();
        if stable.len() != n {
            return Err(format!(
                "lqr: {} of the Hamiltonian's {nn} eigenvalues are stable, not {n}: a mode on the imaginary axis is \
                 not controllable or not seen by the cost, or the weights span too many orders of magnitude",
                stable.len()
            ));
        }
        sort_poles(&mut stable);
        Ok(stable)
    }
}

/// Balances the row-major $n \times n$ matrix `a` in place by a diagonal similarity
/// $D^{-1}AD$ with powers of two (exact in floating point, the eigenvalues are
/// unchanged), until each row and column have about the same norm (Parlett and
/// Reinsch, "Balancing a matrix for calculation of eigenvalues and eigenvectors",
/// Numer. Math. 13, 1969; LAPACK's `dgebal` without permutations).
///
/// Why by hand: faer 0.24's `eigenvalues` does not balance (LAPACK's `dgeev`
/// does), and the error of an unbalanced QR iteration, $\varepsilon\lVert A\rVert$ times the
/// eigenvalues' condition, reaches $O(1)$ on badly scaled matrices: a 3x3 matrix scaled by
/// $\operatorname{diag}(1, 10^6, 10^{-4})$ came out with eigenvalues $-10.6, 7.0, -1.41$ for
/// $-3.08, -0.96 \pm 2.00i$, and an LQR Hamiltonian with a torque weight of $10^6$
/// (blocks from $10^{-5}$ to $10^{10}$) with a pole at $\pm117i$ that SciPy's
/// `solve_continuous_are` does not have. [`eigenvalues`] balances first (tests
/// `balancing_equalizes_norms_and_keeps_eigenvalues`, `lqr_poles_minimize_the_closed_loop_cost`).
fn balance(a: &mut [f64], n: usize) {
    const RADIX: f64 = 2.0;
    for _sweep in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0f64, 0.0f64);
            for j in (0..n).filter(|&j| j != i) {
                c += a[j * n + i].abs();
                r += a[i * n + j].abs();
            }
            if c == 0.0 || r == 0.0 || !(c + r).is_finite() {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let (lo, hi) = (r / RADIX, r * RADIX);
            while c < lo {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            while c > hi {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            // c is now f^2 times the column norm: (c + r)/f is the new c + r
            if (c + r) / f < 0.95 * s {
                done = false;
                for j in 0..n {
                    a[i * n + j] /= f;
                    a[j * n + i] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
}

/// The row-major $p \times n$ Jacobian at `x` of a map to `p` outputs written over a
/// generic scalar, by first-order jets (as [`jacobian`], not square).
pub fn jacobian_of_map(map: impl Fn(&[Jet], &mut [Jet]), x: &[f64], p: usize) -> Vec<f64> {
    let n = x.len();
    let mut a = vec![0.0; p * n];
    let mut xj: Vec<Jet> = x.iter().map(|&v| Jet::from_coeffs(&[v, 0.0])).collect();
    let mut out = vec![Jet::constant(0.0); p];
    for j in 0..n {
        xj[j] = Jet::from_coeffs(&[x[j], 1.0]);
        map(&xj, &mut out);
        for i in 0..p {
            a[i * n + j] = out[i].coeff(1);
        }
        xj[j] = Jet::from_coeffs(&[x[j], 0.0]);
    }
    a
}

/// The row-major Jacobian $\partial F/\partial x$ at `x` of a field written over
/// a generic scalar, by first-order Taylor jets $x + t e_j$ (one column per
/// pass, exact to rounding; jets because every plant and cascade form offers
/// them, duals not always).
pub fn jacobian(field: impl Fn(&[Jet], &mut [Jet]), x: &[f64]) -> Vec<f64> {
    jacobian_of_map(field, x, x.len())
}

/// The largest distance from a pole of `a` to its partner in `b`, relative to
/// $\max(1, |p|)$, where a pole of multiplicity $m$ in `a` is compared with the
/// centroid of its $m$ partners (greedy nearest matching in `a`'s order; `a` and
/// `b` of equal length). For comparing designed and achieved spectra.
///
/// Why centroids: a perturbation $\varepsilon$ of a matrix splits an eigenvalue of
/// multiplicity $m$ into $m$ eigenvalues $\sim\varepsilon^{1/m}$ apart, while their mean
/// moves by $O(\varepsilon)$ only (Kato, *Perturbation Theory for Linear Operators*,
/// II.2). Designed poles are often repeated (all at $-\lambda$, or decays clamped
/// to the same minimum), and a finite-difference linearization has errors of
/// $\sim10^{-8}$: per-root distances would report $10^{-4}$ for a design that holds.
pub fn spectrum_distance(a: &[(f64, f64)], b: &[(f64, f64)]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    let mut partner = vec![usize::MAX; a.len()];
    let mut used = vec![false; b.len()];
    for (i, &(ra, ia)) in a.iter().enumerate() {
        let mut best: Option<(usize, f64)> = None;
        for (j, &(rb, ib)) in b.iter().enumerate() {
            if !used[j] {
                let d = (ra - rb).hypot(ia - ib);
                if best.is_none_or(|(_, bd)| d < bd) {
                    best = Some((j, d));
                }
            }
        }
        let Some((j, _)) = best else { return f64::INFINITY };
        used[j] = true;
        partner[i] = j;
    }
    // groups of equal poles of `a` (to rounding of the design: 1e-9 relative)
    let mut worst = 0.0f64;
    let mut grouped = vec![false; a.len()];
    for i in 0..a.len() {
        if grouped[i] {
            continue;
        }
        let (ra, ia) = a[i];
        let scale = ra.hypot(ia).max(1.0);
        let (mut sr, mut si, mut m) = (0.0, 0.0, 0.0);
        for k in i..a.len() {
            if !grouped[k] && (a[k].0 - ra).hypot(a[k].1 - ia) <= 1e-9 * scale {
                grouped[k] = true;
                sr += b[partner[k]].0;
                si += b[partner[k]].1;
                m += 1.0;
            }
        }
        worst = worst.max((sr / m - ra).hypot(si / m - ia) / scale);
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scalar::Scalar;

    #[test]
    fn eigenvalues_of_known_matrices() {
        // rotation generator with decay: -1 +- 2i, and a real -3
        let a = [-1.0, 2.0, 0.0, -2.0, -1.0, 0.0, 0.0, 0.0, -3.0];
        let e = eigenvalues(&a, 3).unwrap();
        assert_eq!(e.len(), 3);
        // 1e-12: a 3x3 well-conditioned problem, QR to rounding
        assert!(spectrum_distance(&e, &[(-1.0, 2.0), (-1.0, -2.0), (-3.0, 0.0)]) < 1e-12, "{e:?}");
        // a companion matrix of (s + 1)(s + 2)(s^2 + 4): s^4 + 3 s^3 + 6 s^2 + 12 s + 8
        let c = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, -8.0, -12.0, -6.0, -3.0];
        let e = eigenvalues(&c, 4).unwrap();
        assert!(spectrum_distance(&e, &[(0.0, 2.0), (0.0, -2.0), (-1.0, 0.0), (-2.0, 0.0)]) < 1e-10, "{e:?}");
        assert!(eigenvalues(&[1.0, f64::NAN, 0.0, 1.0], 2).is_err());
        // (s + 2)^2 with its constant term perturbed by 1e-10: the double root
        // splits to -2 +- 1e-5 i, their mean stays at -2 (to rounding, ~1e-15):
        // the distance is that of the centroid, far below the 1e-5 split
        let j = [0.0, 1.0, -4.0 - 1e-10, -4.0];
        let e = eigenvalues(&j, 2).unwrap();
        let split = (e[0].0 - e[1].0).hypot(e[0].1 - e[1].1);
        assert!(split > 1e-6, "{e:?}");
        assert!(spectrum_distance(&[(-2.0, 0.0), (-2.0, 0.0)], &e) < 1e-12, "{e:?}");
        // a real mismatch of a repeated pole is still seen
        assert!(spectrum_distance(&[(-2.0, 0.0), (-2.0, 0.0)], &[(-2.1, 0.0), (-2.1, 0.0)]) > 0.04);
        assert!(eigenvalues(&[1.0; 3], 2).is_err());
    }

    #[test]
    fn rule_mirrors_damps_and_floors() {
        let r = PoleRule { damping: 0.2, min_decay: 2.0 };
        let spec = [(5.0, 19.0), (5.0, -19.0), (0.0, 39.0), (0.0, -39.0), (0.0, 0.0), (-0.5, 0.0), (-30.0, 0.0)];
        let p = place_from_spectrum(&spec, &r);
        let want = [(-30.0, 0.0), (-7.8, 39.0), (-7.8, -39.0), (-5.0, 19.0), (-5.0, -19.0), (-2.0, 0.0), (-2.0, 0.0)];
        assert!(spectrum_distance(&p, &want) < 1e-12, "{p:?}");
        assert!(p.iter().all(|q| q.0 < 0.0));
        assert!(PoleRule { damping: 1.0, min_decay: 1.0 }.validate().is_err());
        assert!(PoleRule { damping: 0.2, min_decay: 0.0 }.validate().is_err());
    }

    /// Double integrator $\dot x_1 = x_2$, $\dot x_2 = u$, $Q = \operatorname{diag}(q_1, q_2)$,
    /// $R = 1$: the Riccati equation solves by hand to $K = [\sqrt{q_1}, \sqrt{q_2 + 2\sqrt{q_1}}]$,
    /// so the poles are the roots of $s^2 + \sqrt{q_2 + 2\sqrt{q_1}}\,s + \sqrt{q_1}$.
    #[test]
    fn lqr_poles_of_the_double_integrator_by_hand() {
        for (q1, q2) in [(1.0, 1.0), (4.0, 0.0), (100.0, 3.0)] {
            let mut p = LqrProblem::with_state_scales(vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 1.0], 2, 1, &[1.0 / q1.sqrt(), 1.0 / q2.sqrt()]);
            p.add_output_cost(&[0.0, 0.0], &[1.0], &[1.0]);
            let got = p.closed_loop_poles(0.0).unwrap();
            let (b, c) = ((q2 + 2.0 * q1.sqrt()).sqrt(), q1.sqrt());
            let disc = b * b - 4.0 * c;
            let want = if disc >= 0.0 {
                vec![(-0.5 * b - 0.5 * disc.sqrt(), 0.0), (-0.5 * b + 0.5 * disc.sqrt(), 0.0)]
            } else {
                vec![(-0.5 * b, 0.5 * (-disc).sqrt()), (-0.5 * b, -0.5 * (-disc).sqrt())]
            };
            // 1e-7: (q1, q2) = (4, 0) has the double root -sqrt2 (disc = 0), which
            // the eigensolver splits by ~sqrt(eps); the others agree to ~1e-14
            assert!(spectrum_distance(&want, &got) < 1e-7, "{q1} {q2}: {got:?} vs {want:?}");
        }
        // the double integrator with no cost on x1: its pole at 0 has no stabilizing solution
        let mut p = LqrProblem::with_state_scales(vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 1.0], 2, 1, &[f64::INFINITY, 1.0]);
        p.add_output_cost(&[0.0, 0.0], &[1.0], &[1.0]);
        assert!(p.closed_loop_poles(0.0).is_err());
        // no input cost: R singular
        let p = LqrProblem::with_state_scales(vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 1.0], 2, 1, &[1.0, 1.0]);
        assert!(p.closed_loop_poles(0.0).unwrap_err().contains("singular"));
    }

    /// Second route: Kleinman's Newton iteration on the Riccati equation (each step a
    /// Lyapunov equation, solved here by its Kronecker form), from the zero gain of a
    /// stable open loop, with a cross term and a degree of stability; its gain's
    /// closed-loop eigenvalues must be the Hamiltonian's stable ones.
    #[test]
    fn lqr_poles_agree_with_kleinmans_iteration() {
        let (n, m) = (4, 2);
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut a: Vec<f64> = (0..n * n).map(|_| rnd()).collect();
        let b: Vec<f64> = (0..n * m).map(|_| rnd()).collect();
        let c: Vec<f64> = (0..m * n).map(|_| rnd()).collect();
        let d = vec![1.0, 0.3, -0.2, 0.8];
        for i in 0..n {
            a[i * n + i] -= 4.0; // a stable open loop, so K = 0 starts the iteration
        }
        let alpha = 0.5;
        let mut p = LqrProblem::with_state_scales(a.clone(), b.clone(), n, m, &[1.0, 2.0, 0.5, 1.0]);
        p.add_output_cost(&c, &d, &[0.7, 1.5]);
        let got = p.closed_loop_poles(alpha).unwrap();

        // the cross term removed: Abar = A + alpha I - B R^-1 S^T, Qbar = Q - S R^-1 S^T
        let inv_r = {
            let det = p.r[0] * p.r[3] - p.r[1] * p.r[2];
            [p.r[3] / det, -p.r[1] / det, -p.r[2] / det, p.r[0] / det]
        };
        let mat = |x: &[f64], y: &[f64], r: usize, k: usize, c: usize| -> Vec<f64> {
            (0..r * c).map(|ij| (0..k).map(|l| x[(ij / c) * k + l] * y[l * c + ij % c]).sum()).collect()
        };
        let tr = |x: &[f64], r: usize, c: usize| -> Vec<f64> { (0..r * c).map(|ij| x[(ij % r) * c + ij / r]).collect() };
        let ris = mat(&inv_r, &tr(&p.s, n, m), m, m, n);
        let bris = mat(&b, &ris, n, m, n);
        let sris = mat(&p.s, &ris, n, m, n);
        let abar: Vec<f64> = (0..n * n).map(|ij| a[ij] - bris[ij] + if ij / n == ij % n { alpha } else { 0.0 }).collect();
        let qbar: Vec<f64> = (0..n * n).map(|ij| p.q[ij] - sris[ij]).collect();
        let mut k = vec![0.0; m * n];
        for _ in 0..40 {
            let bk = mat(&b, &k, n, m, n);
            let f: Vec<f64> = (0..n * n).map(|ij| abar[ij] - bk[ij]).collect();
            let rk = mat(&p.r, &k, m, m, n);
            let krk = mat(&tr(&k, m, n), &rk, n, m, n);
            // F^T P + P F = -(Qbar + K^T R K), row-major vec(P)
            let mut big = vec![0.0; n * n * n * n];
            let mut rhs: Vec<f64> = (0..n * n).map(|ij| -(qbar[ij] + krk[ij])).collect();
            for i in 0..n {
                for j in 0..n {
                    for l in 0..n {
                        big[(i * n + j) * n * n + l * n + j] += f[l * n + i];
                        big[(i * n + j) * n * n + i * n + l] += f[l * n + j];
                    }
                }
            }
            assert!(crate::linalg::solve_in_place(&mut big, &mut rhs));
            k = mat(&inv_r, &mat(&tr(&b, n, m), &rhs, m, n, n), m, m, n);
        }
        let bk = mat(&b, &k, n, m, n);
        let closed: Vec<f64> = (0..n * n).map(|ij| abar[ij] - bk[ij] - if ij / n == ij % n { alpha } else { 0.0 }).collect();
        let want = eigenvalues(&closed, n).unwrap();
        // 1e-10: both routes are backward stable on a well-conditioned 4x4 problem
        assert!(spectrum_distance(&want, &got) < 1e-10, "{got:?} vs {want:?}");
        assert!(got.iter().all(|q| q.0 < -alpha), "{got:?}");
    }

    /// Balancing a badly scaled similarity of a known matrix: row and column norms
    /// end within a factor 2^2 of each other (the radix squared), only powers of two
    /// are applied (the diagonal is untouched), and the eigenvalues are the original's.
    #[test]
    fn balancing_equalizes_norms_and_keeps_eigenvalues() {
        let a0 = [-1.0, 2.0, 0.5, -2.0, -1.0, 0.3, 0.1, 0.4, -3.0];
        let d = [1.0, 1e6, 1e-4];
        let mut a: Vec<f64> = (0..9).map(|ij| a0[ij] * d[ij % 3] / d[ij / 3]).collect();
        // eigenvalues() balances: the scaled matrix has the original's spectrum
        // (unbalanced, faer gave -10.6, 7.0, -1.41 here)
        let scaled = eigenvalues(&a, 3).unwrap();
        let truth = eigenvalues(&a0, 3).unwrap();
        // 1e-12: a similarity by powers of two is exact; only the QR iteration's rounding differs
        assert!(spectrum_distance(&truth, &scaled) < 1e-12, "{scaled:?} vs {truth:?}");
        // the truth by a second route: each root of det(sI - A0) = s^3 - t s^2 + m s - d
        let at = |i: usize, j: usize| a0[i * 3 + j];
        let t = at(0, 0) + at(1, 1) + at(2, 2);
        let m = at(0, 0) * at(1, 1) - at(0, 1) * at(1, 0) + at(0, 0) * at(2, 2) - at(0, 2) * at(2, 0) + at(1, 1) * at(2, 2)
            - at(1, 2) * at(2, 1);
        let det = at(0, 0) * (at(1, 1) * at(2, 2) - at(1, 2) * at(2, 1)) - at(0, 1) * (at(1, 0) * at(2, 2) - at(1, 2) * at(2, 0))
            + at(0, 2) * (at(1, 0) * at(2, 1) - at(1, 1) * at(2, 0));
        for &(re, im) in &truth {
            let mul = |(a, b): (f64, f64), (c, d): (f64, f64)| (a * c - b * d, a * d + b * c);
            let l = (re, im);
            let (l2, l3) = (mul(l, l), mul(mul(l, l), l));
            let p = (l3.0 - t * l2.0 + m * l.0 - det, l3.1 - t * l2.1 + m * l.1);
            // 1e-12: the polynomial's coefficients are O(10), its roots O(3)
            assert!(p.0.hypot(p.1) < 1e-12, "{l:?} is no root: {p:?}");
        }
        balance(&mut a, 3);
        for i in 0..3 {
            assert_eq!(a[i * 3 + i], a0[i * 3 + i]);
            let c: f64 = (0..3).filter(|&j| j != i).map(|j| a[j * 3 + i].abs()).sum();
            let r: f64 = (0..3).filter(|&j| j != i).map(|j| a[i * 3 + j].abs()).sum();
            assert!(c / r < 8.0 && r / c < 8.0, "row {i}: column {c}, row {r}: {a:?}");
        }
        let after = eigenvalues(&a, 3).unwrap();
        assert!(spectrum_distance(&truth, &after) < 1e-12, "{after:?} vs {truth:?}");
    }

    #[test]
    fn jacobian_by_jets() {
        let f = |x: &[Jet], out: &mut [Jet]| {
            out[0] = x[1];
            out[1] = -x[0].sin() * x[1];
        };
        let a = jacobian(f, &[0.5, 2.0]);
        let want = [0.0, 1.0, -0.5f64.cos() * 2.0, -0.5f64.sin()];
        for (x, y) in a.iter().zip(want) {
            assert!((x - y).abs() < 1e-15);
        }
    }
}
