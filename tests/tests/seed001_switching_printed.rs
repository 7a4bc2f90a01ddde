//! The chained-form paper's section 3: the switching strategy (27) as printed, phase by phase,
//! integrated literally (errata E001-7, E001-15 to E001-18). nrfl's controller is
//! the repaired strategy of `crates/controllers/src/switching/chained.rs`; these
//! tests run the paper's laws on (16) directly.

use nrfl_controllers::certificates::chained::Certificate;
use nrfl_controllers::linearizing::chained::{ChainedLinearizing, feedback_25_as_printed, transform};
use nrfl_core::hurwitz::{char_poly_from_gains, gains_all_at, is_hurwitz};
use nrfl_models::Chained;
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};

const PRINTED_X0_2: [f64; 6] = [0.029, 0.0, 0.714, 0.0, 4.949, 0.0];

/// sgn with sgn(0) = 0.
fn sgn(v: f64) -> f64 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// (16) under the input u.
fn xdot(x: &[f64; 6], u: [f64; 2]) -> [f64; 6] {
    [x[1], u[0], x[3], u[1], x[5], x[2] * u[0]]
}

type Law<'a> = &'a dyn Fn(&[f64; 6]) -> [f64; 2];

/// Classical RK4 with a fixed step (the printed laws are discontinuous: error control
/// would only chase the switching surfaces); `visit` sees every step and may stop the run.
fn rk4(x0: [f64; 6], law: Law, h: f64, t_end: f64, visit: &mut dyn FnMut(f64, &[f64; 6]) -> bool) -> (f64, [f64; 6]) {
    let mut x = x0;
    let mut t = 0.0;
    let add = |x: &[f64; 6], k: &[f64; 6], c: f64| -> [f64; 6] { std::array::from_fn(|i| x[i] + c * k[i]) };
    while t < t_end {
        if visit(t, &x) {
            return (t, x);
        }
        let k1 = xdot(&x, law(&x));
        let x2 = add(&x, &k1, h / 2.0);
        let k2 = xdot(&x2, law(&x2));
        let x3 = add(&x, &k2, h / 2.0);
        let k3 = xdot(&x3, law(&x3));
        let x4 = add(&x, &k3, h);
        let k4 = xdot(&x4, law(&x4));
        x = std::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        t += h;
    }
    (t, x)
}

/// The text's $u^4$: $u_1 = -k_4\,\mathrm{sgn}(x_1 - \frac{21}{\lambda^2}x_5^{1/3}) - k_5\,\mathrm{sgn}(x_2 + \frac{6}{\lambda}x_5^{1/3})$, $u_2 = 0$.
fn u4_text(lambda: f64, k4: f64, k5: f64) -> impl Fn(&[f64; 6]) -> [f64; 2] {
    move |x| {
        let s = x[4].cbrt();
        [-k4 * sgn(x[0] - 21.0 / (lambda * lambda) * s) - k5 * sgn(x[1] + 6.0 / lambda * s), 0.0]
    }
}

/// What one run of the text's $u^4$ did.
#[derive(Debug)]
struct U4Run {
    /// first time in D, and the state of largest D margin during that first stay
    entered: Option<(f64, [f64; 6])>,
    min_abs_x5: f64,
    x2_sign_changes_late: usize,
    end: [f64; 6],
}

fn run_u4(x0: [f64; 6], lambda: f64, k4: f64, k5: f64, h: f64, t_end: f64) -> U4Run {
    let cert = Certificate::new(lambda);
    let law = u4_text(lambda, k4, k5);
    let (mut entered, mut best, mut inside) = (None::<f64>, (f64::NEG_INFINITY, x0), false);
    let (mut min_abs_x5, mut changes, mut last_x2) = (f64::INFINITY, 0, 0.0);
    let (i6, i5) = (x0[5] - x0[2] * x0[1], x0[4] - x0[2] * x0[0]);
    let (_, end) = rk4(x0, &law, h, t_end, &mut |t, x| {
        // u2 = 0 keeps x3, x4 constant; with x4 = 0, x6 - x3 x2 and x5 - x3 x1 are
        // invariant (RK4 keeps them to rounding: its stages satisfy them too), so the
        // motion is planar in (x1, x2)
        assert!(x[3] == x0[3] && x[2] == x0[2]);
        if x0[3] == 0.0 {
            let scale = 1.0 + x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            assert!((x[5] - x[2] * x[1] - i6).abs() < 1e-10 * scale && (x[4] - x[2] * x[0] - i5).abs() < 1e-10 * scale);
        }
        min_abs_x5 = min_abs_x5.min(x[4].abs());
        if t > 0.6 * t_end {
            if last_x2 * x[1] < 0.0 {
                changes += 1;
            }
            last_x2 = x[1];
        }
        let m = cert.d_margin(x);
        if m > 0.0 && entered.is_none() {
            entered = Some(t);
            inside = true;
        }
        if inside {
            if m > best.0 {
                best = (m, *x);
            }
            inside = m > 0.0;
        }
        false
    });
    U4Run { entered: entered.map(|t| (t, best.1)), min_abs_x5, x2_sign_changes_late: changes, end }
}

/// E001-7 said the text's $u^4$ "settles where $x_2 = 0$ and never enters D". Integrated
/// literally from the second printed start ($\lambda = 1$): it never settles. For
/// $k_4 > k_5$ it oscillates about $x_1 = \frac{21}{\lambda^2}x_5^{1/3}$ and enters D for
/// (3, 1), (10, 1) and (20, 15) (the $k_4, k_5$ of (24)); for $k_5 > k_4$ it slides on
/// $x_2 = -\frac{6}{\lambda}x_5^{1/3}$, which (with $x_6 = x_3 x_2$) carries $x_5$ to the singular
/// surface; $k_4 = k_5$ gives $u_1 \equiv 0$ at the start, which is then a rest point.
#[test]
fn text_u4_from_the_second_printed_start() {
    let (lambda, t_end) = (1.0, 40.0);
    // h = 1e-3: the D wedge is O(1) wide in x1 and x2 while the chattering is O(h k)
    let h = 1e-3;
    let enters = [(3.0, 1.0, 22.7), (10.0, 1.0, 10.5), (20.0, 15.0, 7.3)];
    let k24 = gains_all_at(lambda, 6).unwrap();
    assert_eq!((k24[3], k24[4]), (20.0, 15.0));
    for (k4, k5, t_in) in enters {
        let r = run_u4(PRINTED_X0_2, lambda, k4, k5, h, t_end);
        let (t, x) = r.entered.unwrap_or_else(|| panic!("({k4}, {k5}) never entered D: {r:?}"));
        // step-size independence: half the step enters at the same time
        let r2 = run_u4(PRINTED_X0_2, lambda, k4, k5, h / 2.0, t_end);
        let t2 = r2.entered.unwrap().0;
        assert!((t - t_in).abs() < 0.05 && (t2 - t).abs() < 0.01, "({k4}, {k5}): entered at {t} ({t2} with h/2)");
        // second route: from the deepest state of that stay, (25) never reaches x5 = 0
        // and converges (D is inside W), as the printed strategy's switch to u^5 requires
        let law = ChainedLinearizing::all_poles_at(lambda).unwrap();
        let cfg = SimConfig { t_end: 80.0, rtol: 1e-9, atol: 1e-12, converge_tol: Some(1e-6), ..Default::default() };
        let s = simulate(&SimProblem { plant: &Chained::second_order(), controller: &law, x0: &x, t0: 0.0 }, &cfg, &mut |_| {}).unwrap();
        assert_eq!(s.outcome, Outcome::Converged, "({k4}, {k5}) from {x:?}");
        assert!(r.x2_sign_changes_late > 0, "({k4}, {k5}) keeps oscillating: {r:?}");
        eprintln!("text u^4 ({k4}, {k5}): in D at t = {t:.3} ({t2:.3} with h/2); (25) from there converges");
    }
    // k4 > k5 but too little energy for the wedge of D: a periodic orbit, no settling
    for (k4, k5) in [(2.0, 1.0), (1.0, 0.5)] {
        let r = run_u4(PRINTED_X0_2, lambda, k4, k5, h, t_end);
        assert!(r.entered.is_none() && r.x2_sign_changes_late >= 1, "({k4}, {k5}): {r:?}");
    }
    // k5 > k4: sliding on x2 = -6 x5^{1/3}: x5 is driven to the singular surface
    for (k4, k5) in [(1.0, 2.0), (1.0, 3.0), (6.0, 15.0)] {
        let r = run_u4(PRINTED_X0_2, lambda, k4, k5, h, t_end);
        // x5 = x5(0) + x3 (x1 - x1(0)) = 0 at x1 = -6.902
        assert!(r.entered.is_none() && r.min_abs_x5 < 0.02, "({k4}, {k5}): {r:?}");
    }
    // k4 = k5: u1 = k4 - k5 = 0 at the start (x1 < target, x2 > target): nothing moves
    let r = run_u4(PRINTED_X0_2, lambda, 1.0, 1.0, h, t_end);
    assert!(r.entered.is_none() && r.end == PRINTED_X0_2, "{r:?}");
}

/// The text's $u^4$ where it is meant to act, after $u^3$: $x_3 = x_4 = x_6 = 0$ ($x_1, x_2, x_5$
/// of the second printed start), so the targets are fixed, $p = 21 s/\lambda^2$, $w = -6s/\lambda$.
/// $k_5 > k_4$: sliding on $x_2 = w$, $x_1 \to -\infty$ past nothing (D's wedge is at
/// $x_1 \approx p > x_1(0)$). $k_4 > k_5$: while $x_2 > w$, $E = k_4|x_1 - p| + k_5 x_1 + x_2^2/2$ is
/// conserved and $\dot E = 2k_5 x_2 < 0$ below $w$: the orbit shrinks onto the one whose
/// fastest point is $(p, w) = x^*$, never settles, and enters D if it ever reaches below $w$.
#[test]
fn text_u4_after_u3() {
    let x0 = [PRINTED_X0_2[0], PRINTED_X0_2[1], 0.0, 0.0, PRINTED_X0_2[4], 0.0];
    let (lambda, h, t_end) = (1.0, 1e-3, 40.0);
    let s = x0[4].cbrt();
    let (p, w) = (21.0 * s / (lambda * lambda), -6.0 * s / lambda);
    for (k4, k5) in [(1.0, 2.0), (6.0, 15.0)] {
        let r = run_u4(x0, lambda, k4, k5, h, t_end);
        // sliding: x2 held at w to the chattering size h (k4 + k5), x1 = x1(0) + w t roughly
        assert!(r.entered.is_none() && (r.end[1] - w).abs() < 2.0 * h * (k4 + k5) && r.end[0] < x0[0] + 0.5 * w * t_end, "{r:?}");
    }
    for (k4, k5, enters) in [(3.0, 1.0, true), (20.0, 15.0, true), (2.0, 1.0, false)] {
        let r = run_u4(x0, lambda, k4, k5, h, t_end);
        assert_eq!(r.entered.is_some(), enters, "({k4}, {k5}): {r:?}");
        // fastest leftward speed at p on the first return: 2 (k4 - k5)(p - x1(0)) by E
        let w0 = -(2.0 * (k4 - k5) * (p - x0[0])).sqrt();
        assert_eq!(w0 < w, enters, "({k4}, {k5}): first return at {w0} vs w = {w}");
        // energy at the end: on the limiting orbit (fastest point at or above w) or the initial one
        let e = |x: &[f64; 6]| k4 * (x[0] - p).abs() + k5 * x[0] + x[1] * x[1] / 2.0;
        let e_lim = k5 * p + w * w / 2.0;
        let e_end = e(&r.end);
        if enters {
            // chattering while sliding costs O(h) energy per unit time
            // energy was lost (below w) and approaches the limit orbit's from above; each
            // crossing of a switching line costs RK4 O(h k |x2|) of energy: 5e-3 relative
            assert!(e_end > e_lim * (1.0 - 5e-3) && e_end < e(&x0) - 1.0, "({k4}, {k5}): E {e_end}, limit {e_lim}, start {}", e(&x0));
        } else {
            assert!((e_end - e(&x0)).abs() < 1e-3 * e(&x0), "({k4}, {k5}): E conserved {e_end} vs {}", e(&x0));
        }
        assert!(r.x2_sign_changes_late >= 1, "never settles: {r:?}");
    }
}

/// Remark 4's $\epsilon = 1/(6\max\{\lambda^{1/2}, \lambda^{3/2}\}\max\{|x_5|^{1/2}, |x_5|^{1/3}\})$
/// does not keep $x^*$ in D (nor satisfy Remark 4's own condition): it grows as $|x_5| \to 0$,
/// where the condition needs $|x_6| < |x_5|/(6\lambda)$. The $\epsilon$ that the condition
/// gives, $(6\lambda/|x_5| + (5\lambda^2 + 2\lambda^3)/|x_5|^{2/3})^{-2}$, keeps $x^*$ in D for
/// $\lambda \ge 1$ (E001-15).
#[test]
fn remark_4_epsilon_does_not_keep_x_star_in_d() {
    // points of the sphere x3^2 + x4^2 + x6^2 = (0.999 r)^2
    let sphere = |r: f64| {
        (0..40).flat_map(move |i| {
            (0..40).map(move |j| {
                let (th, ph) = (i as f64 * std::f64::consts::PI / 39.0, j as f64 * std::f64::consts::TAU / 40.0);
                [0.999 * r * th.sin() * ph.cos(), 0.999 * r * th.sin() * ph.sin(), 0.999 * r * th.cos()]
            })
        })
    };
    let x_star = |l: f64, x5: f64, p: [f64; 3]| {
        let s = x5.cbrt();
        [21.0 / (l * l) * s, -6.0 / l * s, p[0], p[1], x5, p[2]]
    };
    let condition = |l: f64, x: &[f64; 6]| {
        6.0 * l * x[5].abs() / x[4].abs() + (5.0 * l * l * x[2].abs() + 2.0 * l.powi(3) * x[3].abs()) / x[4].abs().powf(2.0 / 3.0)
    };
    let printed_eps = |l: f64, x5: f64| 1.0 / (6.0 * l.sqrt().max(l.powf(1.5)) * x5.abs().sqrt().max(x5.abs().cbrt()));
    let derived_eps = |l: f64, x5: f64| (6.0 * l / x5.abs() + (5.0 * l * l + 2.0 * l.powi(3)) / x5.abs().powf(2.0 / 3.0)).powi(-2);
    // printed epsilon, lambda = 1: outside D for most of the sphere at x5 = 1, all of it at x5 = 0.01
    for (x5, at_least) in [(1.0, 0.5), (0.01, 1.0)] {
        let cert = Certificate::new(1.0);
        let pts: Vec<_> = sphere(printed_eps(1.0, x5).sqrt()).map(|p| x_star(1.0, x5, p)).collect();
        let out = pts.iter().filter(|x| !cert.classify(&x[..]).in_d).count();
        let over = pts.iter().filter(|x| condition(1.0, x) >= 1.0).count();
        assert!(out as f64 >= at_least * pts.len() as f64, "x5 = {x5}: {out} of {} outside D", pts.len());
        assert!(over > 0, "x5 = {x5}: the printed epsilon never violates Remark 4's condition");
    }
    // an explicit case: lambda = 1, x5 = 1, epsilon = 1/6; x6 = 0.35 (x6^2 = 0.1225)
    let x = [21.0, -6.0, 0.0, 0.0, 1.0, 0.35];
    assert!((printed_eps(1.0, 1.0) - 1.0 / 6.0).abs() < 1e-15 && !Certificate::new(1.0).classify(&x).in_d);
    // the derived epsilon keeps every sampled x* in D for lambda >= 1
    for l in [1.0, 2.0, 4.0] {
        let cert = Certificate::new(l);
        for x5 in [-1e4, 0.01, 0.1, 1.0, 8.0, 100.0, 1e4] {
            for p in sphere(derived_eps(l, x5).sqrt()) {
                let x = x_star(l, x5, p);
                assert!(condition(l, &x) < 1.0 && cert.classify(&x).in_d, "lambda {l}: {x:?}");
            }
        }
    }
}

/// Step 2 of (27): with $x_4 = 0$ (so $x_3 = c$ stays constant) $u_1 = -k_2\,\mathrm{sgn}(x_3 x_6)$
/// gives $\dot x_6 = -k_2|c|\,\mathrm{sgn}(x_6)$: $x_6$ reaches 0 after $|x_6|/(k_2|c|)$ (printed:
/// $|x_3 x_6|/k_2$) with $x_5(t_2) = x_5 + x_6|x_6|/(2k_2|c|)$, which is 0 for
/// $k_2 = -\mathrm{sgn}(x_6)x_6^2/(2|c|x_5)$ (printed: $\mathrm{sgn}(x_3x_6)x_3x_6^2/(2x_5)$) (E001-16).
#[test]
fn step_2_duration_and_excluded_gain() {
    let h = 1e-4;
    // until x6 reaches 0; RK4 is exact on the constant-input segment (x5 is quadratic)
    let run = |x0: [f64; 6], k2: f64| {
        let law = move |x: &[f64; 6]| [-k2 * sgn(x[2] * x[5]), 0.0];
        let s0 = sgn(x0[5]);
        // RK4 may settle onto x6 = 0 from one side (its stages see both signs): stop within
        // one step's change of x6 of zero
        let (t, x) = rk4(x0, &law, h, 100.0, &mut |_, x| sgn(x[5]) != s0 || x[5].abs() <= h * k2 * x0[2].abs());
        (t, x)
    };
    for (c, x6, k2) in [(2.0, 1.5, 1.0), (-0.5, 1.0, 3.0), (3.0, -2.0, 0.5)] {
        let x0 = [0.0, 0.0, c, 0.0, 1.0, x6];
        let (t2, x) = run(x0, k2);
        let derived = x6.abs() / (k2 * c.abs());
        let printed = (c * x6).abs() / k2;
        assert!((t2 - derived).abs() <= 2.0 * h && (printed - derived).abs() > 0.1, "t2 {t2}: derived {derived}, printed {printed}");
        assert!((x[4] - (1.0 + x6 * x6.abs() / (2.0 * k2 * c.abs()))).abs() < 2.0 * h * x6.abs());
        // the gain that ends the phase on the singular surface
        let x5 = -x6 * x6.abs() / (2.0 * k2 * c.abs());
        let (_, x) = run([0.0, 0.0, c, 0.0, x5, x6], k2);
        assert!(x[4].abs() < 2.0 * h * x6.abs(), "x5(t2) = {}", x[4]);
        // the printed condition does not exclude this k2 (its excluded value is different)
        let printed_excluded = sgn(c * x6) * c * x6 * x6 / (2.0 * x5);
        assert!((printed_excluded - k2).abs() > 0.5, "printed excluded {printed_excluded}");
    }
}

/// (27) read literally: which law applies at x.
fn printed_27_mode(cert: &Certificate, x: &[f64; 6]) -> u32 {
    let (x3, x4, x5, x6) = (x[2], x[3], x[4], x[5]);
    if cert.classify(x).in_d {
        5
    } else if x3 * x3 + x4 * x4 + x6 * x6 == 0.0 && x5 != 0.0 {
        4
    } else if (x3 * x3 + x4 * x4) * x5 != 0.0 && x6 == 0.0 {
        3
    } else if x3 != 0.0 && (x6 != 0.0 || x5 == 0.0) {
        2
    } else {
        1
    }
}

/// At $x_5 = x_6 = 0$, $x_3 \ne 0$, (27) applies $u^2$, whose $u_1 = -k_2\,\mathrm{sgn}(x_3 x_6) = 0$:
/// with $x_4 = 0$ the state is a rest point and (27) never switches. With $\mathrm{sgn}(0) = \pm 1$
/// instead, $u_1 = \mp k_2$ starts $x_6$, which $u^2$ then drives back to 0 (sliding): $x_5$ stays
/// at the size of the chattering, nowhere near the "$x_5(t_2) \ne 0$" that $u^3$, $u^4$ need
/// (their targets are multiples of $x_5^{1/3}$) (E001-17).
#[test]
fn u2_cannot_leave_x5_equal_x6_equal_zero() {
    let cert = Certificate::new(1.0);
    let x0 = [1.0, 0.5, 2.0, 0.0, 0.0, 0.0];
    assert_eq!(printed_27_mode(&cert, &x0), 2);
    let k2 = 1.0;
    let law = move |x: &[f64; 6]| [-k2 * sgn(x[2] * x[5]), 0.0];
    let mut modes = std::collections::BTreeSet::new();
    let (_, x) = rk4(x0, &law, 1e-3, 20.0, &mut |_, x| {
        modes.insert(printed_27_mode(&cert, x));
        false
    });
    assert_eq!(x[2..], x0[2..], "x3..x6 frozen");
    assert_eq!(modes.into_iter().collect::<Vec<_>>(), [2], "never leaves u^2");
    // sgn(0) = +1 (f64::signum): x6 chatters about 0 and x5 drifts by an O(h) artefact of
    // the fixed step (halving h halves it); the Filippov solution keeps x5 = x6 = 0
    let drift = |h: f64| {
        let law = move |x: &[f64; 6]| [-k2 * (x[2] * x[5]).signum(), 0.0];
        let mut max_x5 = 0.0f64;
        rk4(x0, &law, h, 20.0, &mut |_, x| {
            max_x5 = max_x5.max(x[4].abs());
            false
        });
        max_x5
    };
    let (d1, d2) = (drift(1e-3), drift(5e-4));
    assert!(d1 < 1e-2 && (d2 / d1 - 0.5).abs() < 0.1, "max |x5|: {d1} (h = 1e-3), {d2} (h = 5e-4)");
}

/// (27) names its phase gains $k_1..k_5$, "positive numbers which can be assigned freely",
/// and lists $u^5$ with $k_1..k_6$: (25) is stable only with the gains (24). With free positive
/// gains, e.g. all 1, the characteristic polynomial of (23)-(24) is $(s^7 - 1)/(s - 1)$, with
/// roots $e^{\pm 2\pi i/7}$ in the right half-plane, and $u^5$ from $x^*$ (in D for $\lambda = 1$)
/// reaches $x_5 = 0$ (E001-18).
#[test]
fn strategy_gains_assigned_freely_break_u5() {
    let ones = [1.0; 6];
    assert!(!is_hurwitz(&char_poly_from_gains(&ones)));
    assert!(is_hurwitz(&char_poly_from_gains(&gains_all_at(1.0, 6).unwrap())));
    // root e^{2 pi i / 7} of 1 + s + ... + s^6, real part cos(2 pi / 7) = 0.62
    let (c, s) = ((std::f64::consts::TAU / 7.0).cos(), (std::f64::consts::TAU / 7.0).sin());
    let (mut re, mut im, mut pr, mut pi) = (0.0, 0.0, 1.0, 0.0);
    for _ in 0..7 {
        re += pr;
        im += pi;
        (pr, pi) = (pr * c - pi * s, pr * s + pi * c);
    }
    assert!(re.abs() < 1e-14 && im.abs() < 1e-14 && c > 0.6);
    // u^5 as listed with k = ones from x* of Remark 4 (lambda = 1)
    let x_star = [21.0, -6.0, 0.0, 0.0, 1.0, 0.0];
    assert!(Certificate::new(1.0).classify(&x_star).in_d);
    let law = |x: &[f64; 6]| feedback_25_as_printed(x, &ones);
    let (t_hit, _) = rk4(x_star, &law, 1e-4, 30.0, &mut |_, x| x[4] <= 0.0 || !x.iter().all(|v| v.is_finite()));
    // second route: z3(t) of the linear chain z^(6) = -sum z_i from T(x*), integrated alone
    let chain = |z: &[f64; 6]| -> [f64; 6] { [z[1], z[2], z[3], z[4], z[5], -z.iter().sum::<f64>()] };
    let mut z = transform(&x_star);
    let (mut t, hz) = (0.0, 1e-4);
    while z[2] > 0.0 {
        let add = |z: &[f64; 6], k: &[f64; 6], a: f64| -> [f64; 6] { std::array::from_fn(|i| z[i] + a * k[i]) };
        let k1 = chain(&z);
        let k2 = chain(&add(&z, &k1, hz / 2.0));
        let k3 = chain(&add(&z, &k2, hz / 2.0));
        let k4 = chain(&add(&z, &k3, hz));
        z = std::array::from_fn(|i| z[i] + hz / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
        t += hz;
        assert!(t < 30.0, "z3 never reaches 0");
    }
    // near x5 = 0 the x-space run is stiff (x5^{-10/3} terms); 0.05 s covers it
    assert!(t_hit < 30.0 && (t_hit - t).abs() < 0.05, "x5 = 0 at {t_hit}, z3 = 0 at {t}");
    eprintln!("u^5 with k = 1: x5 = 0 at t = {t_hit:.3} (linear chain: z3 = 0 at {t:.3})");
}

/// Step 3 (Bhat-Bernstein) with the free gain $k_3$: finite-time convergence of $(x_3, x_4)$
/// for every tested $k_3$ (the printed claim holds; the law is non-Lipschitz at the target,
/// E001-7).
#[test]
fn step_3_converges_for_any_k3() {
    let odd = |v: f64, p: f64| v.signum() * v.abs().powf(p);
    for k3 in [0.2, 1.0, 5.0, 30.0] {
        let law = move |x: &[f64; 6]| [0.0, -k3 * (x[3].cbrt() + odd(x[2] + 0.6 * odd(x[3], 5.0 / 3.0), 0.2))];
        for (x3, x4) in [(1.0, 0.0), (0.0, 1.0), (-2.0, 3.0), (5.0, -5.0)] {
            let mut reached = None;
            rk4([0.0, 0.0, x3, x4, 1.0, 0.0], &law, 1e-4, 60.0, &mut |t, x| {
                // 1e-4: above the fixed-step chattering (~1e-5 for k3 = 30), far below the start
                if x[2].abs() + x[3].abs() < 1e-4 {
                    reached = Some(t);
                }
                reached.is_some()
            });
            assert!(reached.is_some(), "k3 = {k3} from ({x3}, {x4})");
        }
    }
}
