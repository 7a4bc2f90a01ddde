//! Tests of the steppers and of event location. Every tolerance carries a
//! comment saying where it comes from.

use super::*;

// ---------- problems ----------

/// $\dot x = -x$, $x(t) = x_0 e^{-t}$.
fn decay() -> FnSystem<impl Fn(f64, &[f64], &mut [f64])> {
    FnSystem::new(1, |_t, x: &[f64], dx: &mut [f64]| dx[0] = -x[0])
}

/// Harmonic oscillator $\ddot q = -q$; from $(1, 0)$: $q = \cos t$, $p = -\sin t$.
fn oscillator() -> FnSystem<impl Fn(f64, &[f64], &mut [f64])> {
    FnSystem::new(2, |_t, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = -x[0];
    })
}

/// Constant acceleration $\ddot x = a$: solutions are quadratics, which every
/// method here integrates and interpolates exactly, so event errors isolate the
/// root finder.
fn constant_accel(a: f64) -> FnSystem<impl Fn(f64, &[f64], &mut [f64])> {
    FnSystem::new(2, move |_t, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = a;
    })
}

/// Restricted three-body problem (Arenstorf orbit), Hairer I §II.0.
fn arenstorf() -> FnSystem<impl Fn(f64, &[f64], &mut [f64])> {
    const MU: f64 = 0.012277471;
    const MU1: f64 = 1.0 - MU;
    FnSystem::new(4, |_t, y: &[f64], dy: &mut [f64]| {
        let d1 = ((y[0] + MU).powi(2) + y[1] * y[1]).powf(1.5);
        let d2 = ((y[0] - MU1).powi(2) + y[1] * y[1]).powf(1.5);
        dy[0] = y[2];
        dy[1] = y[3];
        dy[2] = y[0] + 2.0 * y[3] - MU1 * (y[0] + MU) / d1 - MU * (y[0] - MU1) / d2;
        dy[3] = y[1] - 2.0 * y[2] - MU1 * y[1] / d1 - MU * y[1] / d2;
    })
}
const ARENSTORF_Y0: [f64; 4] = [0.994, 0.0, 0.0, -2.001_585_106_379_082_5];
const ARENSTORF_T: f64 = 17.065_216_560_157_963;

fn ignore(_: &dyn Stepper) -> bool {
    true
}

fn integrate(s: &mut dyn Stepper, sys: &dyn OdeSystem, t0: f64, x0: &[f64], t_end: f64) -> Vec<f64> {
    s.init(sys, t0, x0).unwrap();
    while s.t() < t_end {
        s.step(sys, t_end).unwrap();
    }
    assert_eq!(s.t(), t_end, "last step must land exactly on t_end");
    s.x().to_vec()
}

fn osc_error(x: &[f64], t: f64) -> f64 {
    (x[0] - t.cos()).abs().max((x[1] + t.sin()).abs())
}

/// A config that turns Dopri5 into a fixed-step method: tolerances so loose
/// that every step is accepted, and h_max pinning the step at h.
fn fixed_step(h: f64) -> AdaptiveConfig {
    AdaptiveConfig { rtol: 1e12, atol: 1e12, h0: Some(h), h_max: h, ..AdaptiveConfig::default() }
}

// ---------- convergence ----------

#[test]
fn dopri5_global_error_is_proportional_to_tolerance() {
    // With local extrapolation the propagated solution's local error is
    // O(h^6) while h ~ tol^(1/5) is set by the O(h^5) estimate, so the global
    // error is ~ C·tol. Over 4 decades we require each 100x tolerance cut to
    // cut the error by 30..300x (a factor ~3 of slack for the discrete
    // step-size sequence), and the error itself to be below 100·tol.
    let t_end: f64 = 10.0;
    for (name, sys, x0, exact) in [
        ("decay", &decay() as &dyn OdeSystem, vec![1.0], vec![(-t_end).exp()]),
        ("oscillator", &oscillator(), vec![1.0, 0.0], vec![t_end.cos(), -t_end.sin()]),
    ] {
        let mut errors = vec![];
        for tol in [1e-4, 1e-6, 1e-8, 1e-10] {
            let mut s = Dopri5::new(x0.len(), AdaptiveConfig::with_tol(tol, tol));
            let x = integrate(&mut s, sys, 0.0, &x0, t_end);
            let err = x.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            println!("{name}: tol {tol:e} error {err:.3e} {:?}", s.stats());
            assert!(err < 100.0 * tol, "{name}: error {err:e} at tol {tol:e}");
            errors.push(err);
        }
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            println!("{name}: error ratio per 100x tolerance {ratio:.1}");
            assert!((30.0..300.0).contains(&ratio), "{name}: ratio {ratio}");
        }
    }
}

fn observed_order(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn dopri5_fixed_step_is_fifth_order() {
    // Halving h must divide the global error by 2^5; asymptotically the
    // observed order is 5 + O(h), we allow ±0.3 at h = 0.2 .. 0.025.
    let sys = oscillator();
    let t_end = 10.0;
    let errors: Vec<f64> = [0.2, 0.1, 0.05, 0.025]
        .iter()
        .map(|&h| {
            let mut s = Dopri5::new(2, fixed_step(h));
            let x = integrate(&mut s, &sys, 0.0, &[1.0, 0.0], t_end);
            assert_eq!(s.stats().n_rejected, 0);
            osc_error(&x, t_end)
        })
        .collect();
    let orders = observed_order(&errors);
    println!("dopri5 fixed-step errors {errors:.3?} orders {orders:.3?}");
    assert!(orders.iter().all(|p| (p - 5.0).abs() < 0.3), "{orders:?}");
}

#[test]
fn rk4_is_fourth_order() {
    // Error ratio ~16 per halving: observed order 4 ± 0.1 (the O(h) correction
    // is already small at h = 0.1).
    let sys = oscillator();
    let t_end = 10.0;
    let errors: Vec<f64> = [0.1, 0.05, 0.025, 0.0125]
        .iter()
        .map(|&h| {
            let mut s = Rk4::new(2, h);
            let x = integrate(&mut s, &sys, 0.0, &[1.0, 0.0], t_end);
            osc_error(&x, t_end)
        })
        .collect();
    let orders = observed_order(&errors);
    println!("rk4 errors {errors:.3?} orders {orders:.3?}");
    assert!(orders.iter().all(|p| (p - 4.0).abs() < 0.1), "{orders:?}");
}

#[test]
fn rk4_grid_has_no_drift_and_counts_rhs() {
    // 1000 steps of 0.001 must land on t = 1 exactly with 4 rhs per step + 1 at init.
    let sys = decay();
    let mut s = Rk4::new(1, 1e-3);
    integrate(&mut s, &sys, 0.0, &[1.0], 1.0);
    let st = s.stats();
    assert_eq!(st.n_accepted, 1000);
    assert_eq!(st.n_rhs, 4 * 1000 + 1);
}

#[test]
fn rk4_stops_at_its_step_budget() {
    // h = 1e-6 over [0, 1] would take 10^6 steps: the budget of 1000 ends it there
    let sys = decay();
    let mut s = Rk4::new(1, 1e-6).with_max_steps(1000);
    s.init(&sys, 0.0, &[1.0]).unwrap();
    let mut result = Ok(());
    while s.t() < 1.0 && result.is_ok() {
        result = s.step(&sys, 1.0);
    }
    assert!(matches!(result, Err(StepFailure::TooManySteps { .. })), "{result:?}");
    assert_eq!(s.stats().n_accepted, 1000);
}

// ---------- dense output ----------

#[test]
fn dopri5_dense_output_matches_solution_between_steps() {
    // The interpolant is 4th order: its local error is of the size of the
    // embedded 4th-order solution's error, i.e. ~ tol. Inside each step we
    // compare with the exact solution and require the error to stay within 3x
    // the largest global error at the step ends plus 3·tol (a small multiple of
    // the per-step error, which the controller keeps <= tol).
    let sys = oscillator();
    let tol = 1e-7;
    let mut s = Dopri5::new(2, AdaptiveConfig::with_tol(tol, tol));
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let (mut node_err, mut dense_err) = (0.0f64, 0.0f64);
    let mut u = [0.0; 2];
    while s.t() < 20.0 {
        s.step(&sys, 20.0).unwrap();
        node_err = node_err.max(osc_error(s.x(), s.t()));
        // Ends of the interpolant reproduce the step's end points.
        s.dense(s.t_prev(), &mut u);
        assert!(osc_error(&u, s.t_prev()) <= node_err + 1e-15);
        s.dense(s.t(), &mut u);
        assert!((u[0] - s.x()[0]).abs() < 1e-14 && (u[1] - s.x()[1]).abs() < 1e-14);
        for q in [0.25, 0.5, 0.75] {
            let t = s.t_prev() + q * (s.t() - s.t_prev());
            s.dense(t, &mut u);
            dense_err = dense_err.max(osc_error(&u, t));
        }
    }
    println!("dopri5 dense: node error {node_err:.2e}, interior error {dense_err:.2e}, {:?}", s.stats());
    assert!(dense_err <= 3.0 * node_err + 3.0 * tol, "{dense_err:e} vs {node_err:e}");
}

#[test]
fn rk4_hermite_dense_output_is_accurate() {
    // Cubic Hermite has interpolation error h^4/384 · max|x''''| ≈ 2.6e-7 at
    // h = 0.1 on cos; add the global error at the nodes (≈ 2e-6 at t = 10).
    let sys = oscillator();
    let mut s = Rk4::new(2, 0.1);
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let (mut node_err, mut dense_err) = (0.0f64, 0.0f64);
    let mut u = [0.0; 2];
    while s.t() < 10.0 {
        s.step(&sys, 10.0).unwrap();
        node_err = node_err.max(osc_error(s.x(), s.t()));
        let t = 0.5 * (s.t_prev() + s.t());
        s.dense(t, &mut u);
        dense_err = dense_err.max(osc_error(&u, t));
    }
    println!("rk4 dense: node error {node_err:.2e}, midpoint error {dense_err:.2e}");
    assert!(dense_err <= node_err + 0.1f64.powi(4) / 384.0 * 1.01 + 1e-12);
}

// ---------- step counts ----------

#[test]
fn dopri5_rhs_count_is_exact() {
    // 6 new stages per attempt (FSAL), plus f(t0) and one hinit probe.
    let sys = arenstorf();
    let mut s = Dopri5::new(4, AdaptiveConfig::with_tol(1e-6, 1e-6));
    integrate(&mut s, &sys, 0.0, &ARENSTORF_Y0, ARENSTORF_T);
    let st = s.stats();
    assert!(st.n_rejected > 0, "Arenstorf should provoke rejections");
    assert_eq!(st.n_rhs, 6 * (st.n_accepted + st.n_rejected) + 2);
}

#[test]
fn dopri5_reproduces_hairer_dopri5f_on_arenstorf() {
    // dopri5.f (Hairer's driver dr_dopri5.f settings: rtol = atol = 1e-7,
    // PI exponent beta = 0.04, here with h0 = 1e-4) reports fcn = 1429,
    // 217 accepted, 21 rejected and the end state below; these numbers are
    // the ones the russell_ode test suite checks against dopri5.f. Identical
    // step counts mean identical coefficients and controller logic; the state
    // agrees to the rounding of a different summation order (1e-9 allows for
    // growth of ~1e-16 roundoff through the sensitive orbit).
    let sys = arenstorf();
    let cfg = AdaptiveConfig { h0: Some(1e-4), beta: 0.04, ..AdaptiveConfig::with_tol(1e-7, 1e-7) };
    let mut s = Dopri5::new(4, cfg);
    let y = integrate(&mut s, &sys, 0.0, &ARENSTORF_Y0, ARENSTORF_T);
    let st = s.stats();
    println!("dopri5.f reproduction: {st:?}, y = {y:?}");
    assert_eq!((st.n_accepted, st.n_rejected, st.n_rhs), (217, 21, 1429));
    let reference = [9.940021704030663E-01, 9.040891036151961E-06, 1.459758305600828E-03, -2.001245515834718E+00];
    for (a, b) in y.iter().zip(reference) {
        assert!((a - b).abs() < 1e-9, "{a} vs {b}");
    }
}

#[test]
fn arenstorf_orbit_closes() {
    // Reference problem of Hairer I (Fig. II.0.1 / II.4.2). The orbit is
    // periodic; after one period the state must return to y0. The problem is
    // sensitive (errors amplify ~1e2-1e3 along the orbit; observed closure
    // errors are 1e-4 / 9e-7 / 2e-8 at tol 1e-6 / 1e-8 / 1e-10), so at tol
    // 1e-10 we ask for 1e-6 in position.
    let sys = arenstorf();
    for tol in [1e-6, 1e-8, 1e-10] {
        let mut s = Dopri5::new(4, AdaptiveConfig::with_tol(tol, tol));
        let y = integrate(&mut s, &sys, 0.0, &ARENSTORF_Y0, ARENSTORF_T);
        let err = (y[0] - ARENSTORF_Y0[0]).abs().max((y[1] - ARENSTORF_Y0[1]).abs());
        println!("arenstorf tol {tol:e}: closure error {err:.2e}, {:?}", s.stats());
        if tol == 1e-10 {
            assert!(err < 1e-6, "{err}");
        }
    }
}

// ---------- events ----------

/// Runs `advance` collecting the on_step times; returns (outcome, times).
fn advance_collect(s: &mut dyn Stepper, sys: &dyn OdeSystem, g: &dyn Guards, t_end: f64, ws: &mut EventWorkspace) -> (Advance, Vec<f64>) {
    let mut times = vec![s.t()];
    let out = advance(s, sys, g, t_end, ws, &mut |st: &dyn Stepper| {
        times.push(st.t());
        true
    });
    (out, times)
}

fn loose() -> AdaptiveConfig {
    AdaptiveConfig { rtol: 1e-3, atol: 1e-3, h0: Some(1.0), ..AdaptiveConfig::default() }
}

fn assert_monotone_before(times: &[f64], t_event: f64) {
    assert!(times.windows(2).all(|w| w[0] < w[1]), "output times not increasing: {times:?}");
    assert!(*times.last().unwrap() <= t_event, "output past the event: {times:?} vs {t_event}");
}

#[test]
fn falling_body_hits_ground_at_analytic_time() {
    // x'' = -g from x = 10 at rest: x = 0 at t* = sqrt(20/g). Loose tolerances
    // and h0 = 1 give steps of ~1 s, yet the root must be located to 1e-10:
    // the solution is quadratic, so the dense output is exact up to rounding
    // and only the root finder's 1e-12 bracket (plus ~1e-15 rounding) remains.
    let g = 9.81;
    let t_star = (20.0f64 / g).sqrt();
    let sys = constant_accel(-g);
    let guards = FnGuards::new([Direction::Falling], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);
    let mut s = Dopri5::new(2, loose());
    s.init(&sys, 0.0, &[10.0, 0.0]).unwrap();
    let mut ws = EventWorkspace::new(2, 1);
    let (out, times) = advance_collect(&mut s, &sys, &guards, 10.0, &mut ws);
    let Advance::Event { index: 0, t } = out else { panic!("{out:?}") };
    println!("falling body: t = {t:.15}, error {:.1e}, steps {:?}", t - t_star, times);
    assert!((t - t_star).abs() < 1e-10);
    // State at the event: x ≈ 0 (|x'| t-error ≈ 14 · 1e-12), v = -g t*.
    assert!(ws.event_state()[0].abs() < 1e-10);
    assert!((ws.event_state()[1] + g * t_star).abs() < 1e-9);
    assert_monotone_before(&times, t);
}

#[test]
fn event_inside_a_large_step_is_not_reported_at_the_step_start() {
    // The trap: x' = v, v' = 1 from x0 = -1.3028²/2, v0 = 0, so x = 0 exactly
    // at t = 1.3028. With h0 = 1 and loose tolerances the crossing lies deep
    // inside a long step; a wrong implementation reports the step start.
    let t_star = 1.3028;
    let sys = constant_accel(1.0);
    let guards = FnGuards::new([Direction::Rising], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);
    for stepper in [&mut Dopri5::new(2, loose()) as &mut dyn Stepper, &mut Rk4::new(2, 1.0)] {
        stepper.init(&sys, 0.0, &[-0.5 * t_star * t_star, 0.0]).unwrap();
        let mut ws = EventWorkspace::new(2, 1);
        let (out, times) = advance_collect(stepper, &sys, &guards, 100.0, &mut ws);
        let Advance::Event { index: 0, t } = out else { panic!("{out:?}") };
        let (ta, tb) = (stepper.t_prev(), stepper.t());
        println!("trap: t = {t:.15} (error {:.1e}) inside step [{ta}, {tb}]", t - t_star);
        // Same 1e-10 argument as the falling body (quadratic solution).
        assert!((t - t_star).abs() < 1e-10);
        assert!(tb - ta > 0.5 && ta < t_star - 0.1, "the crossing step should be large");
        assert_monotone_before(&times, t);
    }
}

#[test]
fn direction_filter_skips_the_wrong_crossing() {
    // q = cos t falls through 0 at π/2 and rises at 3π/2. At tol 1e-12 the
    // state error is ~1e-11, so the event time error is ~1e-11 too; we allow 1e-9.
    let sys = oscillator();
    let cfg = AdaptiveConfig::with_tol(1e-12, 1e-12);
    let q = |_t, x: &[f64], out: &mut [f64]| out[0] = x[0];
    for (dir, expected) in [
        (Direction::Rising, 1.5 * std::f64::consts::PI),
        (Direction::Falling, 0.5 * std::f64::consts::PI),
        (Direction::Either, 0.5 * std::f64::consts::PI),
    ] {
        let guards = FnGuards::new([dir], q);
        let mut s = Dopri5::new(2, cfg);
        s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
        let mut ws = EventWorkspace::new(2, 1);
        let out = advance(&mut s, &sys, &guards, 10.0, &mut ws, &mut ignore);
        let Advance::Event { index: 0, t } = out else { panic!("{out:?}") };
        assert!((t - expected).abs() < 1e-9, "{dir:?}: {t} vs {expected}");
    }
}

#[test]
fn earliest_of_two_guards_in_one_step_wins() {
    // x' = 1 is integrated exactly, so Dopri5 takes one step of h0 = 1 that
    // contains both crossings x = 0.3 and x = 0.7; whichever guard index the
    // earlier one has, it must be reported, to the 1e-12 bracket.
    let sys = FnSystem::new(1, |_t, _x: &[f64], dx: &mut [f64]| dx[0] = 1.0);
    for (levels, expected_index) in [([0.7, 0.3], 1), ([0.3, 0.7], 0)] {
        let guards = FnGuards::new([Direction::Rising; 2], move |_t, x: &[f64], out: &mut [f64]| {
            out[0] = x[0] - levels[0];
            out[1] = x[0] - levels[1];
        });
        let mut s = Dopri5::new(1, AdaptiveConfig { h0: Some(1.0), ..AdaptiveConfig::default() });
        s.init(&sys, 0.0, &[0.0]).unwrap();
        let mut ws = EventWorkspace::new(1, 2);
        let out = advance(&mut s, &sys, &guards, 2.0, &mut ws, &mut ignore);
        assert_eq!(s.stats().n_accepted, 1);
        let Advance::Event { index, t } = out else { panic!("{out:?}") };
        assert_eq!(index, expected_index);
        assert!((t - 0.3).abs() < 1e-12);
        assert!((ws.event_state()[0] - 0.3).abs() < 1e-12);
    }
}

#[test]
fn restart_at_event_does_not_retrigger() {
    // Either-direction guard x - 0.5 on x = t: after restarting at the event
    // (with the unchanged state) the integration must run on to t_end.
    let sys = FnSystem::new(1, |_t, _x: &[f64], dx: &mut [f64]| dx[0] = 1.0);
    let guards = FnGuards::new([Direction::Either], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0] - 0.5);
    for s in [&mut Dopri5::new(1, loose()) as &mut dyn Stepper, &mut Rk4::new(1, 0.3)] {
        s.init(&sys, 0.0, &[0.0]).unwrap();
        let mut ws = EventWorkspace::new(1, 1);
        let out = advance(s, &sys, &guards, 2.0, &mut ws, &mut ignore);
        let Advance::Event { t, .. } = out else { panic!("{out:?}") };
        assert!((t - 0.5).abs() < 1e-12);
        // The reported point is on the "after" side (or exactly on zero).
        assert!(ws.event_guards()[0] >= 0.0);
        let x_event = ws.event_state().to_vec();
        s.restart(&sys, t, &x_event).unwrap();
        let out = advance(s, &sys, &guards, 2.0, &mut ws, &mut ignore);
        assert_eq!(out, Advance::Reached { t: 2.0 });
    }
}

#[test]
fn guard_exactly_zero_at_step_end_fires_once() {
    // A time guard g = t - 0.5 with steps pinned to 0.25 is exactly zero at a
    // step end (t = 0.25 + 0.25 is exact; a state guard would carry the
    // rounding of Σ b_i). It must fire at exactly 0.5 and not again after restart.
    let sys = FnSystem::new(1, |_t, _x: &[f64], dx: &mut [f64]| dx[0] = 1.0);
    let guards = FnGuards::new([Direction::Rising], |t, _x: &[f64], out: &mut [f64]| out[0] = t - 0.5);
    let mut s = Dopri5::new(1, fixed_step(0.25));
    s.init(&sys, 0.0, &[0.0]).unwrap();
    let mut ws = EventWorkspace::new(1, 1);
    let out = advance(&mut s, &sys, &guards, 2.0, &mut ws, &mut ignore);
    assert_eq!(out, Advance::Event { index: 0, t: 0.5 });
    assert_eq!(ws.event_guards()[0], 0.0);
    assert_eq!(ws.event_state(), s.x(), "at a step end the exact state is returned");
    let x = s.x().to_vec();
    s.restart(&sys, 0.5, &x).unwrap();
    assert_eq!(advance(&mut s, &sys, &guards, 2.0, &mut ws, &mut ignore), Advance::Reached { t: 2.0 });
}

#[test]
fn bouncing_ball_event_times() {
    // Ball dropped from height 1 (g = 9.81), restitution e = 0.8: first impact
    // at t1 = sqrt(2/g), then flights of 2 v_k / g with v_k = e^k sqrt(2 g).
    // The solution is piecewise quadratic, so impacts are exact to ~1e-12 per
    // event (root bracket) plus rounding; 1e-9 after 8 bounces is generous.
    //
    // h_max is needed: on a quadratic the error estimate vanishes, steps grow
    // 10x per step, and one step would jump over a whole flight (guard out and
    // back within a step is invisible to end-point sign checks). The shortest
    // flight here is 2·0.8^8·sqrt(2g)/g ≈ 0.15 s, so h_max = 0.05 sees them all.
    let g = 9.81;
    let e = 0.8;
    let sys = constant_accel(-g);
    let guards = FnGuards::new([Direction::Falling], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);
    let mut s = Dopri5::new(2, AdaptiveConfig { h_max: 0.05, ..loose() });
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let mut ws = EventWorkspace::new(2, 1);
    let mut t_exact = (2.0 / g).sqrt();
    let mut v = (2.0 * g).sqrt();
    let mut all_times = vec![0.0];
    for _bounce in 0..8 {
        let (out, times) = advance_collect(&mut s, &sys, &guards, 100.0, &mut ws);
        let Advance::Event { t, .. } = out else { panic!("{out:?}") };
        assert!((t - t_exact).abs() < 1e-9, "{t} vs {t_exact}");
        all_times.extend_from_slice(&times[1..]);
        all_times.push(t);
        v *= e;
        t_exact += 2.0 * v / g;
        let vel = -e * ws.event_state()[1];
        s.restart(&sys, t, &[ws.event_state()[0], vel]).unwrap();
    }
    assert!(all_times.windows(2).all(|w| w[0] < w[1]), "{all_times:?}");
}

#[test]
fn on_step_false_stops() {
    let sys = decay();
    let mut s = Dopri5::new(1, AdaptiveConfig::default());
    s.init(&sys, 0.0, &[1.0]).unwrap();
    let mut ws = EventWorkspace::new(1, 0);
    let mut n = 0;
    let out = advance(&mut s, &sys, &NoGuards, 10.0, &mut ws, &mut |_| {
        n += 1;
        n < 3
    });
    assert_eq!(out, Advance::Stopped { t: s.t() });
    assert_eq!(s.stats().n_accepted, 3);
}

// ---------- failures ----------

#[test]
fn blow_up_fails_instead_of_hanging() {
    // x' = x², x(0) = 1 explodes at t = 1: the step size must underflow (or the
    // state overflow) and be reported, with bounded work.
    let sys = FnSystem::new(1, |_t, x: &[f64], dx: &mut [f64]| dx[0] = x[0] * x[0]);
    let mut s = Dopri5::new(1, AdaptiveConfig::default());
    s.init(&sys, 0.0, &[1.0]).unwrap();
    let out = advance(&mut s, &sys, &NoGuards, 2.0, &mut EventWorkspace::new(1, 0), &mut ignore);
    println!("blow-up: {out:?} {:?}", s.stats());
    match out {
        Advance::Failed(StepFailure::StepSizeUnderflow { t, .. } | StepFailure::NonFinite { t }) => {
            assert!((t - 1.0).abs() < 1e-3)
        }
        other => panic!("{other:?}"),
    }
    assert!(s.stats().n_rhs < 100_000);
}

#[test]
fn nan_rhs_is_reported_as_non_finite() {
    // f = NaN for t > 1: every step that reaches past 1 is rejected until h
    // hits the floor; the failure must be NonFinite near t = 1.
    let sys = FnSystem::new(1, |t, _x: &[f64], dx: &mut [f64]| dx[0] = if t > 1.0 { f64::NAN } else { 1.0 });
    let mut s = Dopri5::new(1, AdaptiveConfig::default());
    s.init(&sys, 0.0, &[0.0]).unwrap();
    let out = advance(&mut s, &sys, &NoGuards, 2.0, &mut EventWorkspace::new(1, 0), &mut ignore);
    println!("nan rhs: {out:?} {:?}", s.stats());
    let Advance::Failed(StepFailure::NonFinite { t }) = out else { panic!("{out:?}") };
    assert!(t <= 1.0 && t > 1.0 - 1e-6);
    // The interpolant no longer refers to clobbered stages: it is the constant x.
    let mut u = [f64::NAN];
    s.dense(s.t() - 1e-3, &mut u);
    assert_eq!(u[0], s.x()[0]);
    assert!(s.stats().n_rhs < 100_000);

    let mut r = Rk4::new(1, 0.25);
    r.init(&sys, 0.0, &[0.0]).unwrap();
    let out = advance(&mut r, &sys, &NoGuards, 2.0, &mut EventWorkspace::new(1, 0), &mut ignore);
    assert_eq!(out, Advance::Failed(StepFailure::NonFinite { t: 1.0 }));
    // State untouched by the failed step: still x(1) = 1 (up to the rounding of Σ b_i).
    assert_eq!(r.t(), 1.0);
    assert!((r.x()[0] - 1.0).abs() < 1e-15);
}

#[test]
fn too_many_steps_is_reported() {
    let sys = oscillator();
    let mut s = Dopri5::new(2, AdaptiveConfig { max_steps: 10, ..AdaptiveConfig::default() });
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let out = advance(&mut s, &sys, &NoGuards, 100.0, &mut EventWorkspace::new(2, 0), &mut ignore);
    assert!(matches!(out, Advance::Failed(StepFailure::TooManySteps { .. })), "{out:?}");
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let sys = oscillator();
    let mut s = Dopri5::new(2, AdaptiveConfig::default());
    let invalid = |r: Result<(), StepFailure>| matches!(r, Err(StepFailure::InvalidInput { .. }));
    assert!(invalid(s.step(&sys, 1.0)), "step before init");
    assert!(invalid(s.init(&sys, 0.0, &[1.0])), "short state");
    assert!(invalid(s.init(&decay(), 0.0, &[1.0, 0.0])), "system of other dimension");
    assert!(invalid(s.init(&sys, f64::NAN, &[1.0, 0.0])));
    assert!(invalid(s.init(&sys, 0.0, &[f64::INFINITY, 0.0])));
    let mut bad_cfg = Dopri5::new(2, AdaptiveConfig { rtol: -1.0, ..AdaptiveConfig::default() });
    assert!(invalid(bad_cfg.init(&sys, 0.0, &[1.0, 0.0])));
    assert!(invalid(Rk4::new(2, 0.0).init(&sys, 0.0, &[1.0, 0.0])));
    assert!(Rk4::new(2, 1e-30).init(&sys, 0.0, &[1.0, 0.0]).is_ok());

    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    assert!(invalid(s.step(&sys, f64::NAN)));
    assert_eq!(s.step(&sys, -1.0), Ok(()), "t_max behind t is a no-op");
    assert_eq!(s.t(), 0.0);
    let mut short = [0.0; 1];
    s.dense(0.5, &mut short); // must not panic
    let mut ws = EventWorkspace::new(0, 0); // wrong sizes: resized, not a panic
    let out = advance(&mut s, &sys, &NoGuards, f64::NAN, &mut ws, &mut ignore);
    assert!(matches!(out, Advance::Failed(StepFailure::InvalidInput { .. })));
    assert_eq!(advance(&mut s, &sys, &NoGuards, 1.0, &mut ws, &mut ignore), Advance::Reached { t: 1.0 });

    // A fixed step below the rounding of t cannot make progress: an error, not a hang.
    let mut r = Rk4::new(2, 1e-30);
    r.init(&sys, 1.0, &[1.0, 0.0]).unwrap();
    assert!(matches!(r.step(&sys, 2.0), Err(StepFailure::StepSizeUnderflow { .. })));
}

#[test]
fn zero_dimensional_system_is_harmless() {
    let sys = FnSystem::new(0, |_t, _x: &[f64], _dx: &mut [f64]| {});
    let mut s = Dopri5::new(0, AdaptiveConfig::default());
    integrate(&mut s, &sys, 0.0, &[], 5.0);
}

// ---------- DOP853 ----------

/// Van der Pol in Hairer's scaling $\varepsilon \ddot y - (1 - y^2)\dot y + y = 0$
/// (the problem of Hairer's driver `dr_dop853.f`).
fn van_der_pol(eps: f64) -> FnSystem<impl Fn(f64, &[f64], &mut [f64])> {
    FnSystem::new(2, move |_t, y: &[f64], dy: &mut [f64]| {
        dy[0] = y[1];
        dy[1] = ((1.0 - y[0] * y[0]) * y[1] - y[0]) / eps;
    })
}

fn sci(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.3e}")).collect::<Vec<_>>().join(", ")
}

fn lazy_dop853(dim: usize, cfg: AdaptiveConfig) -> Dop853 {
    let mut s = Dop853::new(dim, cfg);
    s.set_eager_dense(false);
    s
}

#[test]
fn dop853_fixed_step_is_eighth_order() {
    // Halving h must divide the global error by 2^8. With h = 1 .. 0.25 the
    // smallest errors (oscillator ~9e-12 absolute, decay ~1e-11 relative to
    // x(10) = 4.5e-5) stay >= 100x above the accumulated roundoff (~1e-16 per
    // step over <= 40 steps); asymptotically the observed order is 8 + O(h),
    // we allow ±0.3 (observed 8.07..8.17). One wrong digit in any a_ij or b_i
    // breaks an order condition and drops the order to <= 7.
    let t_end = 10.0;
    for (name, sys, x0) in [("oscillator", &oscillator() as &dyn OdeSystem, vec![1.0, 0.0]), ("decay", &decay(), vec![1.0])] {
        let errors: Vec<f64> = [1.0, 0.5, 0.25]
            .iter()
            .map(|&h| {
                let mut s = Dop853::new(x0.len(), fixed_step(h));
                let x = integrate(&mut s, sys, 0.0, &x0, t_end);
                assert_eq!(s.stats().n_rejected, 0);
                assert_eq!(s.stats().n_accepted, (t_end / h).round() as u64);
                if x0.len() == 2 { osc_error(&x, t_end) } else { (x[0] - (-t_end).exp()).abs() }
            })
            .collect();
        let orders = observed_order(&errors);
        println!("dop853 {name} fixed-step errors {} orders {orders:.3?}", sci(&errors));
        assert!(orders.iter().all(|p| (p - 8.0).abs() < 0.3), "{orders:?}");
    }
}

#[test]
fn dop853_local_error_is_ninth_order() {
    // One step of size h from the exact initial value of the oscillator: the
    // local error of an 8th-order method is O(h^9), ratio 2^9 per halving
    // (observed exponents 8.89, 8.98 at h = 0.8 .. 0.2; ±0.3 allowed).
    let sys = oscillator();
    let errs: Vec<f64> = [0.8, 0.4, 0.2]
        .iter()
        .map(|&h| {
            let mut s = Dop853::new(2, fixed_step(h));
            let x = integrate(&mut s, &sys, 0.0, &[1.0, 0.0], h);
            osc_error(&x, h)
        })
        .collect();
    let orders = observed_order(&errs);
    println!("dop853 local errors {} exponents {orders:.3?}", sci(&errs));
    assert!(orders.iter().all(|p| (p - 9.0).abs() < 0.3), "{orders:?}");
}

#[test]
fn dop853_global_error_is_proportional_to_tolerance() {
    // The combined estimate is ~ h^8, so h ~ tol^(1/8) while the propagated
    // (8th-order) solution has local error ~ h^9 ~ tol^(9/8): the global error
    // is ~ C·tol. Over 6 decades each 100x tolerance cut must cut the error by
    // 20..500x (a factor ~5 of slack for the discrete step-size sequence and the
    // few steps at loose tolerances), and the error must stay below 100·tol.
    let t_end: f64 = 10.0;
    for (name, sys, x0, exact) in [
        ("decay", &decay() as &dyn OdeSystem, vec![1.0], vec![(-t_end).exp()]),
        ("oscillator", &oscillator(), vec![1.0, 0.0], vec![t_end.cos(), -t_end.sin()]),
    ] {
        let mut errors = vec![];
        for tol in [1e-6, 1e-8, 1e-10, 1e-12] {
            let mut s = Dop853::new(x0.len(), AdaptiveConfig::with_tol(tol, tol));
            let x = integrate(&mut s, sys, 0.0, &x0, t_end);
            let err = x.iter().zip(&exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            println!("dop853 {name}: tol {tol:e} error {err:.3e} {:?}", s.stats());
            assert!(err < 100.0 * tol, "{name}: error {err:e} at tol {tol:e}");
            errors.push(err);
        }
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            println!("dop853 {name}: error ratio per 100x tolerance {ratio:.1}");
            assert!((20.0..500.0).contains(&ratio), "{name}: ratio {ratio}");
        }
    }
}

#[test]
fn dop853_dense_output_is_seventh_order() {
    // One step of size h from the exact initial value: the continuous extension
    // has order 7, so its local error at interior θ is O(h^8) (ratio 2^8 per
    // halving; ±0.3 in the exponent), while the step end is O(h^9). Without the
    // extra stages (lazy mode before prepare_dense) the cubic Hermite fallback
    // is used: local error O(h^4). A wrong digit in a d_ij or in rows 14..16
    // of the tableau would leave the step end intact but break the first check.
    let sys = oscillator();
    let hs = [0.8, 0.4, 0.2, 0.1];
    let mut full = vec![];
    let mut hermite = vec![];
    for &h in &hs {
        let mut eager = Dop853::new(2, fixed_step(h));
        let mut lazy = lazy_dop853(2, fixed_step(h));
        integrate(&mut eager, &sys, 0.0, &[1.0, 0.0], h);
        integrate(&mut lazy, &sys, 0.0, &[1.0, 0.0], h);
        let (mut e_full, mut e_herm) = (0.0f64, 0.0f64);
        let mut u = [0.0; 2];
        let mut v = [0.0; 2];
        for q in [0.2, 0.37, 0.5, 0.81] {
            let t = q * h;
            assert!(!lazy.has_full_dense());
            lazy.dense(t, &mut v);
            e_herm = e_herm.max(osc_error(&v, t));
            eager.dense(t, &mut u);
            e_full = e_full.max(osc_error(&u, t));
        }
        // Lazy + prepare_dense gives bit-for-bit the eager interpolant.
        let before = lazy.stats().n_rhs;
        lazy.prepare_dense(&sys).unwrap();
        lazy.prepare_dense(&sys).unwrap(); // idempotent
        assert_eq!(lazy.stats().n_rhs, before + 3);
        assert!(lazy.has_full_dense());
        for q in [0.0, 0.3, 0.6, 1.0] {
            eager.dense(q * h, &mut u);
            lazy.dense(q * h, &mut v);
            assert_eq!(u, v);
        }
        full.push(e_full);
        hermite.push(e_herm);
    }
    let (o_full, o_herm) = (observed_order(&full), observed_order(&hermite));
    println!("dop853 dense local errors {} exponents {o_full:.3?}", sci(&full));
    println!("hermite fallback local errors {} exponents {o_herm:.3?}", sci(&hermite));
    assert!(o_full.iter().all(|p| (p - 8.0).abs() < 0.3), "{o_full:?}");
    assert!(o_herm.iter().all(|p| (p - 4.0).abs() < 0.3), "{o_herm:?}");
}

#[test]
fn dop853_dense_output_matches_solution_between_steps() {
    // Adaptive run: the interpolant's local error is O(h^8), the same order as
    // the controlled error estimate (~ tol per step), so inside each step the
    // error must stay within 3x the largest global error at the step ends
    // plus 3·tol, as for Dopri5. End points must be reproduced (the formula
    // gives x_prev at θ = 0 exactly and x up to rounding at θ = 1).
    let sys = oscillator();
    let tol = 1e-9;
    let mut s = Dop853::new(2, AdaptiveConfig::with_tol(tol, tol));
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let (mut node_err, mut dense_err) = (0.0f64, 0.0f64);
    let mut u = [0.0; 2];
    let mut x_prev = [1.0, 0.0];
    while s.t() < 20.0 {
        s.step(&sys, 20.0).unwrap();
        node_err = node_err.max(osc_error(s.x(), s.t()));
        s.dense(s.t_prev(), &mut u);
        assert_eq!(u, x_prev);
        s.dense(s.t(), &mut u);
        assert!((u[0] - s.x()[0]).abs() < 1e-14 && (u[1] - s.x()[1]).abs() < 1e-14);
        for q in [0.25, 0.5, 0.75] {
            let t = s.t_prev() + q * (s.t() - s.t_prev());
            s.dense(t, &mut u);
            dense_err = dense_err.max(osc_error(&u, t));
        }
        x_prev.copy_from_slice(s.x());
    }
    println!("dop853 dense: node error {node_err:.2e}, interior error {dense_err:.2e}, {:?}", s.stats());
    assert!(dense_err <= 3.0 * node_err + 3.0 * tol, "{dense_err:e} vs {node_err:e}");
}

#[test]
fn dop853_reproduces_hairer_dop853f_on_van_der_pol() {
    // dop853.f run of Hairer's driver dr_dop853.f: Van der Pol, ε = 1e-3,
    // y0 = (2, 0) on [0, 2], rtol = atol = 1e-9, its default controller
    // (safety 0.9, fac 0.333..6, beta 0), h = 1e-6 given, hmax = xend - x0.
    // dop853.f reports 1469 steps, 1348 accepted, 121 rejected and
    // y(2) = (1.763234540172087, -0.8356886819301910) (data file
    // fortran_dop853_van_der_pol.txt of the russell_ode test suite). Identical
    // step counts mean identical coefficients, error estimate and controller;
    // the state agrees to the rounding of a different summation order (1e-12:
    // ~1e-16 roundoff amplified through 1469 steps of a stiffish problem).
    //
    // dop853.f's nfcn = 21553 = 2 + 11·1469 + 1348 + 3·1348 (it counts two
    // calls at the start and, with dense output on, 3 stages per accepted
    // step). Ours (lazy dense): 1 + 11·1469 + 1348 = 17508.
    let sys = van_der_pol(1e-3);
    let cfg = AdaptiveConfig { h0: Some(1e-6), h_max: 2.0, ..Dop853::hairer_config(1e-9, 1e-9) };
    let mut s = lazy_dop853(2, cfg);
    let y = integrate(&mut s, &sys, 0.0, &[2.0, 0.0], 2.0);
    let st = s.stats();
    println!("dop853.f reproduction: {st:?}, y = {y:?}");
    assert_eq!((st.n_accepted + st.n_rejected, st.n_accepted, st.n_rejected), (1469, 1348, 121));
    assert_eq!(st.n_rhs, 1 + 11 * 1469 + 1348);
    let reference = [1.763234540172087E+00, -8.35688681930191E-01];
    for (a, b) in y.iter().zip(reference) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    // Eager dense stages change only the count: 3 more per accepted step.
    let mut e = Dop853::new(2, cfg);
    let y_e = integrate(&mut e, &sys, 0.0, &[2.0, 0.0], 2.0);
    assert_eq!(y_e, y);
    assert_eq!(e.stats().n_rhs, st.n_rhs + 3 * 1348);
}

#[test]
fn dop853_rhs_count_is_exact() {
    // 11 new stages per attempt, +1 FSAL derivative per accepted step (+3
    // dense stages per accepted step in eager mode), plus f(t0) and one hinit
    // probe.
    let sys = arenstorf();
    for eager in [true, false] {
        let mut s = Dop853::new(4, AdaptiveConfig::with_tol(1e-6, 1e-6));
        s.set_eager_dense(eager);
        integrate(&mut s, &sys, 0.0, &ARENSTORF_Y0, ARENSTORF_T);
        let st = s.stats();
        assert!(st.n_rejected > 0, "Arenstorf should provoke rejections");
        let per_accepted = if eager { 15 } else { 12 };
        assert_eq!(st.n_rhs, per_accepted * st.n_accepted + 11 * st.n_rejected + 2);
    }
}

#[test]
fn dop853_arenstorf_orbit_closes() {
    // Hairer I, Fig. II.0.1 / II.10: one period of the Arenstorf orbit. The
    // orbit amplifies errors ~1e2-1e3 (see arenstorf_orbit_closes); DOP853's
    // global error is ~tol·C like Dopri5's, so we ask for closure 1e-3 at
    // tol 1e-7 and 1e-6 at 1e-10 (observed values are printed). The counts
    // are reported for both controller settings (our defaults and dop853.f's).
    let sys = arenstorf();
    for tol in [1e-7, 1e-10] {
        for (name, cfg) in
            [("AdaptiveConfig::with_tol", AdaptiveConfig::with_tol(tol, tol)), ("Dop853::hairer_config", Dop853::hairer_config(tol, tol))]
        {
            let mut s = lazy_dop853(4, cfg);
            let y = integrate(&mut s, &sys, 0.0, &ARENSTORF_Y0, ARENSTORF_T);
            let err = (y[0] - ARENSTORF_Y0[0]).abs().max((y[1] - ARENSTORF_Y0[1]).abs());
            let st = s.stats();
            println!(
                "dop853 arenstorf tol {tol:e} ({name}): closure error {err:.2e}, \
                 accepted {} rejected {} rhs {}",
                st.n_accepted, st.n_rejected, st.n_rhs
            );
            assert!(err < if tol == 1e-7 { 1e-3 } else { 1e-6 }, "{err}");
        }
    }
}

#[test]
fn dop853_needs_fewer_rhs_than_dopri5() {
    // At rtol 1e-8 / atol 1e-10 an 8th-order method takes far fewer steps
    // (h ~ tol^(1/8) instead of tol^(1/5)), more than compensating 12 vs 6
    // calls per step. Bounds, with the observed ratios (lazy dense, i.e. pure
    // integration work): oscillator over 50 time units < 0.4 (0.27); Arenstorf
    // < 0.8 (0.71: its close approaches at both ends of the period force
    // short steps and repeated rejections, where the higher order pays less;
    // at equal *accuracy* instead of equal tolerance the ratio is ~0.5). Both
    // methods must meet the accuracy: oscillator error < 1e-6 (100·rtol);
    // Arenstorf closure < 1e-5 (amplification ~1e2-1e3, see above).
    let cfg = AdaptiveConfig::with_tol(1e-8, 1e-10);
    let arenstorf_sys = arenstorf();
    let osc = oscillator();
    // (name, system, x0, t_end, ratio bound, exact end state)
    type Case<'a> = (&'a str, &'a dyn OdeSystem, &'a [f64], f64, f64, &'a [f64]);
    let cases: [Case; 2] = [
        ("oscillator", &osc, &[1.0, 0.0], 50.0, 0.4, &[50f64.cos(), -50f64.sin()]),
        ("arenstorf", &arenstorf_sys, &ARENSTORF_Y0, ARENSTORF_T, 0.8, &ARENSTORF_Y0[..2]),
    ];
    for (name, sys, x0, t_end, bound, exact) in cases {
        let err = |y: &[f64]| y.iter().zip(exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let mut d5 = Dopri5::new(x0.len(), cfg);
        let e5 = err(&integrate(&mut d5, sys, 0.0, x0, t_end));
        let mut d8 = lazy_dop853(x0.len(), cfg);
        let e8 = err(&integrate(&mut d8, sys, 0.0, x0, t_end));
        let mut d8e = Dop853::new(x0.len(), cfg);
        integrate(&mut d8e, sys, 0.0, x0, t_end);
        let (n5, n8, n8e) = (d5.stats().n_rhs, d8.stats().n_rhs, d8e.stats().n_rhs);
        let ratio = n8 as f64 / n5 as f64;
        println!(
            "{name}: dopri5 {:?} error {e5:.1e}; dop853 {:?} error {e8:.1e}; \
             rhs ratio dop853/dopri5 = {ratio:.3} (eager dense: {n8e}, ratio {:.3})",
            d5.stats(),
            d8.stats(),
            n8e as f64 / n5 as f64
        );
        let tol = if name == "oscillator" { 1e-6 } else { 1e-5 };
        assert!(e5 < tol && e8 < tol, "{name}: errors {e5:e} {e8:e}");
        assert!(ratio < bound, "{name}: ratio {ratio}");
    }
}

#[test]
fn dop853_event_location_through_advance() {
    // q = cos t crosses zero at (k + 1/2)π. At tol 1e-12 DOP853 takes steps
    // of ~0.3-0.5 (a crossing lies deep inside a step) and the state error is
    // ~1e-12·t, so the located time is within ~1e-11 of the exact one after
    // 10 events (t ≈ 30); we ask for 1e-10. Restarting at each event must not
    // re-trigger, and each step containing an event must be long, so the root
    // is really found on the 7th-order interpolant.
    let sys = oscillator();
    let guards = FnGuards::new([Direction::Either], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);
    let mut s = Dop853::new(2, AdaptiveConfig::with_tol(1e-12, 1e-12));
    s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let mut ws = EventWorkspace::new(2, 1);
    for k in 0..10 {
        let (out, times) = advance_collect(&mut s, &sys, &guards, 100.0, &mut ws);
        let Advance::Event { index: 0, t } = out else { panic!("{out:?}") };
        let exact = (k as f64 + 0.5) * std::f64::consts::PI;
        assert!((t - exact).abs() < 1e-10, "event {k}: {t} vs {exact}");
        assert!(s.t() - s.t_prev() > 0.1, "step containing the event is short");
        assert_monotone_before(&times, t);
        let x = ws.event_state().to_vec();
        s.restart(&sys, t, &x).unwrap();
    }

    // Quadratic solution (as in falling_body_hits_ground_at_analytic_time):
    // integrated and interpolated exactly, so only the 1e-12 bracket remains.
    let g = 9.81;
    let t_star = (20.0f64 / g).sqrt();
    let sys = constant_accel(-g);
    let mut s = Dop853::new(2, loose());
    s.init(&sys, 0.0, &[10.0, 0.0]).unwrap();
    let out = advance(&mut s, &sys, &guards, 10.0, &mut ws, &mut ignore);
    let Advance::Event { index: 0, t } = out else { panic!("{out:?}") };
    assert!((t - t_star).abs() < 1e-10, "{t} vs {t_star}");
    assert!(s.t_prev() < t_star - 0.1, "the crossing step should be large");
}

#[test]
fn dop853_lazy_dense_locates_events_as_well_as_eager() {
    // `advance` calls `prepare_dense` on steps with a sign change, so lazy mode
    // (12 rhs per step) locates events on the 7th-order interpolant like eager
    // mode (15 rhs per step). Guard q - 1/2 crosses at t = π/3; the Hermite
    // fallback alone would be ~1e-6 off at this step size (h ≈ 0.2).
    let sys = oscillator();
    let guards = FnGuards::new([Direction::Falling], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0] - 0.5);
    let mut errors = vec![];
    let mut rhs = vec![];
    for eager in [true, false] {
        let mut s = Dop853::new(2, AdaptiveConfig::with_tol(1e-12, 1e-12));
        s.set_eager_dense(eager);
        s.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
        let mut ws = EventWorkspace::new(2, 1);
        let out = advance(&mut s, &sys, &guards, 10.0, &mut ws, &mut ignore);
        let Advance::Event { t, .. } = out else { panic!("{out:?}") };
        errors.push((t - std::f64::consts::FRAC_PI_3).abs());
        rhs.push(s.stats().n_rhs);
    }
    assert!(errors[0] < 1e-10 && errors[1] < 1e-10, "{errors:?}");
    assert!(rhs[1] < rhs[0], "lazy mode must save rhs calls: {rhs:?}");
}

#[test]
fn dop853_failures_are_reported() {
    // Same contract as Dopri5 (see the failure tests above).
    let blow_up = FnSystem::new(1, |_t, x: &[f64], dx: &mut [f64]| dx[0] = x[0] * x[0]);
    let mut s = Dop853::new(1, AdaptiveConfig::default());
    s.init(&blow_up, 0.0, &[1.0]).unwrap();
    let out = advance(&mut s, &blow_up, &NoGuards, 2.0, &mut EventWorkspace::new(1, 0), &mut ignore);
    println!("dop853 blow-up: {out:?} {:?}", s.stats());
    match out {
        Advance::Failed(StepFailure::StepSizeUnderflow { t, .. } | StepFailure::NonFinite { t }) => assert!((t - 1.0).abs() < 1e-3),
        other => panic!("{other:?}"),
    }
    assert!(s.stats().n_rhs < 100_000);

    // f = NaN for t > 1: NonFinite just before 1, dense collapsed to x.
    let nan_after_1 = FnSystem::new(1, |t, _x: &[f64], dx: &mut [f64]| dx[0] = if t > 1.0 { f64::NAN } else { 1.0 });
    for eager in [true, false] {
        let mut s = Dop853::new(1, AdaptiveConfig::default());
        s.set_eager_dense(eager);
        s.init(&nan_after_1, 0.0, &[0.0]).unwrap();
        let out = advance(&mut s, &nan_after_1, &NoGuards, 2.0, &mut EventWorkspace::new(1, 0), &mut ignore);
        let Advance::Failed(StepFailure::NonFinite { t }) = out else { panic!("{out:?}") };
        assert!(t <= 1.0 && t > 1.0 - 1e-6, "{t}");
        let mut u = [f64::NAN];
        s.dense(s.t() - 1e-3, &mut u);
        assert_eq!(u[0], s.x()[0]);
        assert!(s.prepare_dense(&nan_after_1).is_ok(), "no-op after collapse");
        assert!(s.stats().n_rhs < 100_000);
    }

    // NaN only at the extra dense stages' times (c14 = 0.1, c15 = 0.2 of a
    // unit step, never a node of the 12 stages): in lazy mode the step
    // succeeds and prepare_dense reports NonFinite, keeping the Hermite
    // fallback; in eager mode the step is rejected and retried smaller.
    let sys = FnSystem::new(1, |t: f64, _x: &[f64], dx: &mut [f64]| dx[0] = if (t - 0.1).abs() < 1e-9 { f64::NAN } else { 1.0 });
    let mut s = lazy_dop853(1, fixed_step(1.0));
    s.init(&sys, 0.0, &[0.0]).unwrap();
    s.step(&sys, 1.0).unwrap();
    assert_eq!(s.prepare_dense(&sys), Err(StepFailure::NonFinite { t: 0.0 }));
    assert!(!s.has_full_dense());
    let mut u = [0.0];
    s.dense(0.5, &mut u);
    assert!((u[0] - 0.5).abs() < 1e-15, "Hermite fallback is exact on x = t");
    let mut s = Dop853::new(1, AdaptiveConfig { h0: Some(1.0), ..AdaptiveConfig::default() });
    s.init(&sys, 0.0, &[0.0]).unwrap();
    s.step(&sys, 1.0).unwrap();
    assert_eq!(s.stats().n_rejected, 1);
    assert!(s.has_full_dense() && s.t() < 1.0);

    // Too many steps, bad input, zero dimension.
    let osc = oscillator();
    let mut s = Dop853::new(2, AdaptiveConfig { max_steps: 10, ..AdaptiveConfig::default() });
    s.init(&osc, 0.0, &[1.0, 0.0]).unwrap();
    let out = advance(&mut s, &osc, &NoGuards, 100.0, &mut EventWorkspace::new(2, 0), &mut ignore);
    assert!(matches!(out, Advance::Failed(StepFailure::TooManySteps { .. })), "{out:?}");
    let invalid = |r: Result<(), StepFailure>| matches!(r, Err(StepFailure::InvalidInput { .. }));
    let mut s = Dop853::new(2, AdaptiveConfig::default());
    assert!(invalid(s.step(&osc, 1.0)), "step before init");
    assert!(invalid(s.init(&osc, 0.0, &[1.0])), "short state");
    assert!(invalid(s.init(&decay(), 0.0, &[1.0, 0.0])));
    assert!(invalid(s.init(&osc, f64::NAN, &[1.0, 0.0])));
    assert!(invalid(s.init(&osc, 0.0, &[f64::INFINITY, 0.0])));
    let mut bad_cfg = Dop853::new(2, AdaptiveConfig { fac_max: 0.5, ..AdaptiveConfig::default() });
    assert!(invalid(bad_cfg.init(&osc, 0.0, &[1.0, 0.0])));
    s.init(&osc, 0.0, &[1.0, 0.0]).unwrap();
    assert!(invalid(s.step(&osc, f64::NAN)));
    assert_eq!(s.step(&osc, -1.0), Ok(()));
    let mut short = [0.0; 1];
    s.dense(0.5, &mut short);
    s.step(&osc, 1.0).unwrap();
    s.set_eager_dense(false);
    s.step(&osc, 2.0).unwrap();
    assert!(invalid(s.prepare_dense(&decay())), "system of other dimension");
    s.dense(1.5, &mut short); // shorter output buffer: no panic
    let zero = FnSystem::new(0, |_t, _x: &[f64], _dx: &mut [f64]| {});
    let mut z = Dop853::new(0, AdaptiveConfig::default());
    integrate(&mut z, &zero, 0.0, &[], 5.0);
}
