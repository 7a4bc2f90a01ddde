//! The chained-form paper's section 2: Lemma 1 and its proof, (6)-(13), applied to the chained
//! system (16) and checked by Taylor-mode automatic differentiation (errata
//! E001-12 to E001-14).
//!
//! For (16): $f = x_2\partial_1 + x_4\partial_3 + x_6\partial_5$, $g_1 = \partial_2 + x_3\partial_6$,
//! $g_2 = \partial_4$, $n = 6$, $h = x_1$, $\phi = x_5^{1/3}$. By hand, (6) holds with
//! $\mu = 2$, $\kappa = (2, 4)$: $\Delta_0 = \{\partial_4\}$, $\Delta_1 = \Delta_0 + \{\partial_3\}$ ($\mathrm{ad}_f$),
//! $\Delta_2 = \Delta_1 + \{\partial_6\}$ ($\mathrm{ad}_{g_1}$), $\Delta_3 = \Delta_2 + \{\partial_5\}$ ($\mathrm{ad}_f$),
//! $\Delta_4 = \Delta_3 + \{g_1\}$, $\Delta_5 = \Delta_4 + \{\mathrm{ad}_f g_1\} = \mathbb R^6$.

use nrfl_controllers::linearizing::chained::{transform, v_terms};
use nrfl_core::lie::{decoupling, lie_derivatives};
use nrfl_core::{Jet, Scalar};
use nrfl_models::Chained;
use nrfl_tests::Rng;

type Field = fn(&[Jet]) -> [Jet; 6];

fn f(x: &[Jet]) -> [Jet; 6] {
    let o = Jet::constant(0.0);
    [x[1], o, x[3], o, x[5], o]
}
fn g1(x: &[Jet]) -> [Jet; 6] {
    let o = Jet::constant(0.0);
    [o, Jet::constant(1.0), o, o, o, x[2]]
}
fn unit<const I: usize>(_x: &[Jet]) -> [Jet; 6] {
    std::array::from_fn(|i| Jet::constant(if i == I { 1.0 } else { 0.0 }))
}
/// $\mathrm{ad}_f g_1 = [f, g_1]$ by hand: $-\partial_1 - x_3\partial_5 + x_4\partial_6$.
fn ad_f_g1(x: &[Jet]) -> [Jet; 6] {
    let o = Jet::constant(0.0);
    [Jet::constant(-1.0), o, o, o, -x[2], x[3]]
}

fn at(x: &[f64]) -> Vec<Jet> {
    x.iter().map(|&v| Jet::constant(v)).collect()
}

/// $DY(x)\,d$: the first Taylor coefficient of $Y(x + t d)$ (exact, forward mode).
fn jacobian_times(y: Field, x: &[f64], d: &[f64; 6]) -> [f64; 6] {
    let xj: Vec<Jet> = (0..6).map(|i| Jet::from_coeffs(&[x[i], d[i]])).collect();
    y(&xj).map(|c| c.coeff(1))
}

fn value(y: Field, x: &[f64]) -> [f64; 6] {
    y(&at(x)).map(|c| c.re())
}

/// $[X, Y] = DY\,X - DX\,Y$ (the convention of $\mathrm{ad}_X Y$).
fn bracket(xf: Field, yf: Field, x: &[f64]) -> [f64; 6] {
    let a = jacobian_times(yf, x, &value(xf, x));
    let b = jacobian_times(xf, x, &value(yf, x));
    std::array::from_fn(|i| a[i] - b[i])
}

/// Rank by Gaussian elimination with partial pivoting (entries are O(1) here; 1e-9 is
/// far above rounding and far below the smallest nonzero pivot, 1).
fn rank(vs: &[[f64; 6]]) -> usize {
    let mut m: Vec<[f64; 6]> = vs.to_vec();
    let mut r = 0;
    for c in 0..6 {
        let Some(p) = (r..m.len()).max_by(|&a, &b| m[a][c].abs().total_cmp(&m[b][c].abs())) else { break };
        if m[p][c].abs() < 1e-9 {
            continue;
        }
        m.swap(r, p);
        for i in r + 1..m.len() {
            let q = m[i][c] / m[r][c];
            for k in 0..6 {
                m[i][k] -= q * m[r][k];
            }
        }
        r += 1;
    }
    r
}

fn states(n: usize, seed: u64) -> Vec<[f64; 6]> {
    let mut r = Rng::new(seed);
    (0..n)
        .map(|_| {
            let mut x: [f64; 6] = r.vec(&[2.0; 6]).try_into().unwrap();
            x[4] = x[4].signum() * (0.3 + x[4].abs()); // away from x5 = 0
            x
        })
        .collect()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * (1.0 + a.abs().max(b.abs()))
}

/// Lemma 1's hypotheses (6), (i)-(iv) and (7) hold for (16) with kappa = (2, 4),
/// except the normalization of (7): $L_{\mathrm{ad}_f g_1} x_1 = -1$, not 1 (E001-12).
#[test]
fn lemma_1_hypotheses_on_system_16_and_the_sign_of_7() {
    let e = |i: usize| -> [f64; 6] { std::array::from_fn(|k| if k == i { 1.0 } else { 0.0 }) };
    for x in states(50, 31) {
        // the brackets that build (6), by AD against the hand results
        assert_eq!(bracket(f, unit::<3>, &x), e(2).map(|v| -v), "[f, d4] = -d3");
        assert_eq!(bracket(g1, unit::<2>, &x), e(5).map(|v| -v), "[g1, d3] = -d6");
        assert_eq!(bracket(f, unit::<5>, &x), e(4).map(|v| -v), "[f, d6] = -d5");
        let afg = bracket(f, g1, &x);
        assert_eq!(afg, value(ad_f_g1, &x), "[f, g1]");
        let gx = value(g1, &x);
        let d: Vec<Vec<[f64; 6]>> = vec![
            vec![e(3)],
            vec![e(3), e(2)],
            vec![e(3), e(2), e(5)],
            vec![e(3), e(2), e(5), e(4)],
            vec![e(3), e(2), e(5), e(4), gx],
            vec![e(3), e(2), e(5), e(4), gx, afg],
        ];
        let ranks: Vec<usize> = d.iter().map(|di| rank(di)).collect();
        assert_eq!(ranks, [1, 2, 3, 4, 5, 6], "(i), (ii): constant ranks, Delta_5 = R^6");
        let within = |v: [f64; 6], di: &[[f64; 6]]| {
            let mut m = di.to_vec();
            m.push(v);
            rank(&m) == rank(di)
        };
        // (iii): [f, Delta_{kappa_j - 1}] in Delta_{kappa_j - 1}, kappa = (2, 4)
        for (j, fld) in [(1usize, unit::<2> as Field), (1, unit::<3>), (3, unit::<4>), (3, unit::<5>), (3, unit::<2>), (3, unit::<3>)] {
            assert!(within(bracket(f, fld, &x), &d[j]), "(iii) at Delta_{j}");
        }
        // (iv): [g1, Delta_i] in Delta_{i+1}, i = 0..3 (Delta_3 = span{d3..d6})
        for fld in [unit::<2> as Field, unit::<3>, unit::<4>, unit::<5>] {
            assert!(within(bracket(g1, fld, &x), &d[3]), "(iv)");
        }
        assert_eq!(bracket(g1, unit::<3>, &x), [0.0; 6], "[g1, d4] = 0");
        // (7): dphi ⊥ Delta_2, not ⊥ Delta_3; dh ⊥ Delta_4; L_{ad_f g1} h
        // d phi . v by AD: the first Taylor coefficient of phi(x + t v)
        let dphi = |v: [f64; 6]| {
            let xj: Vec<Jet> = (0..6).map(|i| Jet::from_coeffs(&[x[i], v[i]])).collect();
            xj[4].cbrt().coeff(1)
        };
        let dot = |a: [f64; 6], b: [f64; 6]| (0..6).map(|i| a[i] * b[i]).sum::<f64>();
        assert!(d[2].iter().all(|v| dphi(*v) == 0.0) && dphi(e(4)) != 0.0);
        let dh = e(0);
        assert!(d[4].iter().all(|v| dot(dh, *v) == 0.0));
        // printed (7): L_{ad_f^{n - kappa_mu - 1} g1} h = 1 with h = x1 of (15); it is -1
        assert_eq!(dot(dh, afg), -1.0);
        // while the proof's step needs L_{g1} L_f^{n - kappa_mu - 1} h = L_{g1} x2 = 1
        assert_eq!(dot(e(1), gx), 1.0);
    }
}

/// The proof of Lemma 1 along (8) for (16): $d^k h/dt^k = L_{f_0}^k h$ has no $u_2$ for
/// $k \le n - 1 = 5$; $u_2$ enters first at $k = n = 6$. The printed (10) has
/// $L_f^{n-\kappa_\mu} h$ as its $(n - \kappa_\mu + 1)$-th coordinate, which is $L_f^2 x_1 = 0$,
/// while (18) (and the derivative chain) has $L_f^2 h + \phi = x_5^{1/3}$; the last
/// coordinate is $L_{f_0}^{\kappa_\mu - 1}(L_f^{n-\kappa_\mu} h + \phi) = L_{f_0}^3\phi$, and
/// $v$ of (11) is $L_{f_0}^{\kappa_\mu}(\cdot) + (\cdot)u_2$, not $L_{f_0}^{\kappa_{\mu+1}}$ with
/// $\kappa_{\mu+1} = n + 1$ (E001-13).
#[test]
fn lemma_1_proof_indices_against_the_engine() {
    let plant = Chained::second_order();
    let u_phi = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[4].cbrt();
        u[1] = Jet::constant(0.0);
    };
    let f_field = |x: &[Jet], out: &mut [Jet]| out.copy_from_slice(&f(x));
    let h = |x: &[Jet]| x[0];
    let phi = |x: &[Jet]| x[4].cbrt();
    for x in states(100, 32) {
        // along f alone: L_f h = x2, L_f^2 h = 0 (the printed coordinate z_{n - kappa_mu + 1})
        let lf = lie_derivatives(&f_field, &h, &x, 2).unwrap();
        assert_eq!(lf, vec![x[0], x[1], 0.0]);
        let z = transform(&x);
        assert!(z[2] != 0.0 && close(z[2], x[4].cbrt(), 1e-15), "(18): z3 = L_f^2 h + phi = phi");
        // u2 is absent from d^k h / dt^k for k <= 5 and present at k = 6 = n
        for k in 1..=6 {
            let d = decoupling(&plant, &u_phi, 1, &h, &x, k).unwrap();
            if k < 6 {
                assert_eq!(d.coefficient, 0.0, "L_g2 L_f0^{} h", k - 1);
            } else {
                assert!(close(d.coefficient, v_terms(&x).1, 1e-12), "L_g2 L_f0^5 h = beta of (19)");
            }
        }
        // the coordinates above z3 are L_f0^j phi, j = 0..3 = kappa_mu - 1, and the drift
        // of v is L_f0^4 phi = L_f0^{kappa_mu} phi
        let lp = decoupling(&plant, &u_phi, 1, &phi, &x, 4).unwrap();
        for j in 0..4 {
            // a few dozen flops on O(10) magnitudes
            assert!(close(lp.derivatives[j], z[2 + j], 1e-11), "L_f0^{j} phi vs z{}", 3 + j);
        }
        assert!(close(lp.derivatives[4], v_terms(&x).0, 1e-10), "L_f0^4 phi = alpha of (19)");
        assert!(close(lp.coefficient, v_terms(&x).1, 1e-12));
    }
}

/// The decoupling coefficient of (11), (13): printed
/// $L_{g_2}L_f^{\kappa_1-1}L_{g_1}L_f^{\kappa_2-\kappa_1-1}\cdots L_{g_1}\phi$ ends in $L_{g_1}\phi$,
/// which is 0 for (16) (so (13) would divide by 0); the coefficient is
/// $\phi\,L_{g_2}L_f L_{g_1}L_f\phi = 1/(3x_5^{1/3})$, $\beta$ of (19). And (13)'s sign:
/// $u_2 = (v - A - B)/C$, not $(v - A + B)/C$ (E001-14).
#[test]
fn lemma_1_decoupling_coefficient_and_the_sign_in_13() {
    type Fun = fn(&[Jet]) -> Jet;
    let field = |fld: Field| move |x: &[Jet], out: &mut [Jet]| out.copy_from_slice(&fld(x));
    let lie = |fld: Field, fun: Fun, x: &[f64]| lie_derivatives(&field(fld), &fun, x, 1).unwrap()[1];
    // hand-derived chain L_f phi, L_g1 L_f phi, L_f L_g1 L_f phi, each checked by AD of the previous
    let phi: Fun = |x| x[4].cbrt();
    let lf_phi: Fun = |x| x[5] / (x[4].cbrt().powi(2) * 3.0);
    let lg1_lf_phi: Fun = |x| x[2] / (x[4].cbrt().powi(2) * 3.0);
    let lf_lg1_lf_phi: Fun = |x| x[3] / (x[4].cbrt().powi(2) * 3.0) - x[2] * x[5] * 2.0 / (x[4].cbrt().powi(5) * 9.0);
    let plant = Chained::second_order();
    let u_phi = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[4].cbrt();
        u[1] = Jet::constant(0.0);
    };
    for x in states(100, 33) {
        assert_eq!(lie(g1, phi, &x), 0.0, "L_g1 phi = 0: the printed coefficient vanishes");
        assert!(close(lie(f, phi, &x), lf_phi(&at(&x)).re(), 1e-14));
        assert!(close(lie(g1, lf_phi, &x), lg1_lf_phi(&at(&x)).re(), 1e-14));
        assert!(close(lie(f, lg1_lf_phi, &x), lf_lg1_lf_phi(&at(&x)).re(), 1e-13));
        let c = lie(unit::<3>, lf_lg1_lf_phi, &x);
        let (alpha, beta) = v_terms(&x);
        assert!(close(x[4].cbrt() * c, beta, 1e-14), "phi L_g2 L_f L_g1 L_f phi = beta");
        // (13) with the corrected coefficient: printed sign gives d^6h/dt^6 = v + 2 alpha
        let d = decoupling(&plant, &u_phi, 1, &|x: &[Jet]| x[0], &x, 6).unwrap();
        let v = 0.7;
        let printed = (v + alpha) / beta; // (v - L_f0^4 L_f^2 h + L_f0^4 phi)/C, L_f^2 h = 0
        let corrected = (v - alpha) / beta;
        assert!(close(d.derivatives[6] + d.coefficient * corrected, v, 1e-9));
        let off = d.derivatives[6] + d.coefficient * printed - v;
        assert!(close(off, 2.0 * alpha, 1e-9) && alpha.abs() > 1e-6, "printed sign: off by 2 alpha");
    }
}
