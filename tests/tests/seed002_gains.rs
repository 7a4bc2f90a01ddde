//! Gains from the plant for the backstepping controllers of Sun, Ge, Lee,
//! "Stabilization of underactuated mechanical systems: a non-regular backstepping
//! approach" (`backstepping::design`): the bandwidth rule as the default, its
//! linearization checked by a second route, box starts that the former c = 4
//! lost, and the planned path's zero initial error.

use nrfl_controllers::backstepping::design::{self, MODE_PATH};
use nrfl_controllers::backstepping::flexjoint2::{BacksteppingSpec, FlexJoint2Backstepping};
use nrfl_controllers::backstepping::triangular::{Horizon, TriangularBackstepping, TriangularBacksteppingSpec};
use nrfl_core::{Control, Controller, ControllerSpec, Dynamics, Mode};
use nrfl_models::FlexJoint2;
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};

/// The Sobol box run of the issue with the shipped `flexjoint2-stiffness.toml` settings.
fn box_cfg() -> SimConfig {
    SimConfig { t_end: 20.0, rtol: 1e-9, atol: 1e-12, domain_limit: 1e3, max_steps: 50_000, ..Default::default() }
}

fn plant_state(q11: f64, q21: f64, q12: f64, q22: f64, dq11: f64, dq12: f64) -> [f64; 8] {
    [q11, q12, q21, q22, dq11, dq12, 0.0, 0.0]
}

/// The default `backstepping` spec is the bandwidth design:
/// $\omega = (\eta_1\eta_2)^{1/8}$, $c_j = 2\omega$, and step regulation.
#[test]
fn default_spec_is_the_bandwidth_design() {
    let p = FlexJoint2::default();
    let c = BacksteppingSpec::default().build_for(&p).unwrap();
    let w = (100.0f64 * 500.0).powf(1.0 / 8.0);
    assert!((c.omega() - w).abs() < 1e-12 * w);
    assert!(c.gains().iter().all(|g| (g - 2.0 * w).abs() < 1e-12 * w));
    assert!(c.switching().is_none(), "the default regulates from a step");
    // `c` keeps the former design, and mixing the two is refused
    assert_eq!(BacksteppingSpec { c: Some(4.0), ..Default::default() }.build_for(&p).unwrap().omega(), 1.0);
    let e = BacksteppingSpec { c: Some(4.0), omega: Some(3.0), ..Default::default() }.build_for(&p).unwrap_err().to_string();
    assert!(e.contains("omega"), "{e}");
    let e = BacksteppingSpec { horizon: Some(2.0), ..Default::default() }.build_for(&p).unwrap_err().to_string();
    assert!(e.contains("regulation"), "{e}");
}

/// Second route for the design: the closed loop (plant + torque (32)) linearized at
/// the equilibrium by central differences, $J$, and the Jacobian $T = \partial z/\partial x$
/// satisfy $T J = A T$ with $A = \omega(-\gamma I + S)$, $S$ = tridiag(-1, 0, 1): the
/// linearized poles are those of $A$, $\omega(-\gamma \pm 2i\cos\frac{k\pi}{9})$, as intended.
#[test]
fn linearized_closed_loop_is_similar_to_the_intended_error_dynamics() {
    let p = FlexJoint2::default();
    let c = BacksteppingSpec::default().build_for(&p).unwrap();
    let (w, g) = (c.omega(), c.gains()[0] / c.omega());
    let xe = c.equilibrium();
    let n = 8;
    let f = |x: &[f64]| {
        let mut u = [0.0; 2];
        c.control(0.0, x, &Mode::default(), &mut u);
        let mut dx = vec![0.0; n];
        p.xdot(0.0, x, &u, &mut dx);
        dx
    };
    let h = 1e-5;
    let mut jac = vec![vec![0.0; n]; n];
    let mut tz = vec![vec![0.0; n]; n];
    for k in 0..n {
        let (mut xp, mut xm) = (xe, xe);
        xp[k] += h;
        xm[k] -= h;
        let (fp, fm) = (f(&xp), f(&xm));
        let (zp, zm) = (c.z(&xp), c.z(&xm));
        for i in 0..n {
            jac[i][k] = (fp[i] - fm[i]) / (2.0 * h);
            tz[i][k] = (zp[i] - zm[i]) / (2.0 * h);
        }
    }
    let a = |i: usize, j: usize| -> f64 {
        if i == j {
            -g * w
        } else if j == i + 1 {
            w
        } else if i == j + 1 {
            -w
        } else {
            0.0
        }
    };
    let mut err = 0.0f64;
    let mut scale = 0.0f64;
    for i in 0..n {
        for k in 0..n {
            let tj: f64 = (0..n).map(|l| tz[i][l] * jac[l][k]).sum();
            let at: f64 = (0..n).map(|l| a(i, l) * tz[l][k]).sum();
            err = err.max((tj - at).abs());
            scale = scale.max(tj.abs()).max(at.abs());
        }
    }
    // central differences with h = 1e-5 on fields of size ~1e4: truncation ~h^2 times
    // third derivatives and rounding ~1e-16/h relative, both below 1e-6 of the scale
    assert!(err <= 1e-6 * scale, "T J - A T: {err:e} of {scale:e}");
}

/// Box starts that left the domain (10^3) under the former uniform c = 4 (at 0.22 s
/// and 0.35 s) converge under the default design: the basin gain of the rule
/// (188 of 200 box starts against 48, see `backstepping::design`).
#[test]
fn box_starts_lost_by_c4_converge_by_default() {
    let p = FlexJoint2::default();
    let old = FlexJoint2Backstepping::new(&p, [4.0; 8]).unwrap();
    let new = BacksteppingSpec::default().build_for(&p).unwrap();
    for x0 in [
        plant_state(
            0.7091370932757854,
            -2.1467012255452573,
            1.365050870552659,
            1.0536955066025255,
            -1.0806345287710428,
            -0.15864364802837372,
        ),
        plant_state(
            -1.5408629067242146,
            -2.8967012255452573,
            -1.0849491294473408,
            -0.6963044933974742,
            0.4193654712289572,
            0.3413563519716263,
        ),
    ] {
        let run =
            |c: &dyn Controller| simulate(&SimProblem { plant: &p, controller: c, x0: &x0, t0: 0.0 }, &box_cfg(), &mut |_| {}).unwrap();
        let (a, b) = (run(&old), run(&new));
        assert_eq!(a.outcome, Outcome::LeftDomain, "{x0:?}");
        assert_eq!(b.outcome, Outcome::Converged, "{x0:?}");
        // measured 5.2e3 and 5.8e3 N m: the triangulating feedback's rotor accelerations
        // from a loaded joint 1 (see `backstepping::design`), not the gains
        assert!(b.max_abs_input < 1e4, "peak |tau| {}", b.max_abs_input);
    }
}

/// The planned path: from the section 4 start the error starts at 0 and stays at
/// the integration error ($V \le 10^{-12} V_{step}(0)$) while the path brings $q$ to $q_e$
/// (the generic controller on the same robot: the same construction on (20)).
#[test]
fn planned_path_starts_and_stays_at_zero_error() {
    let p = FlexJoint2::default();
    let x0 = [0.0, std::f64::consts::FRAC_PI_4, 0.0, std::f64::consts::FRAC_PI_8, 0.0, 0.0, 0.0, 0.0];
    let f2 =
        BacksteppingSpec { regulation: Some(design::Regulation::Path), horizon: Some(2.0), ..Default::default() }.build_for(&p).unwrap();
    let tri = TriangularBackstepping::new(p.clone(), vec![1.0; 8], true)
        .unwrap()
        .with_bandwidth(None, 2.0)
        .unwrap()
        .with_path(Horizon::Fixed(2.0))
        .unwrap();
    let v_step: f64 = f2.z(&x0).iter().map(|z| z * z).sum::<f64>() * 0.5;
    let m0 = f2.switching().unwrap().initial_mode(0.0, &x0);
    assert_eq!(m0.id, MODE_PATH);
    assert_eq!(tri.start_mode(0.0, &x0).id, MODE_PATH);
    let cfg = SimConfig { t_end: 4.0, rtol: 1e-10, atol: 1e-12, converge_tol: Some(0.0), output_dt: Some(0.05), ..Default::default() };
    let mut vmax = 0.0f64;
    let mut vmax_tri = 0.0f64;
    let summary = simulate(&SimProblem { plant: &p, controller: &f2, x0: &x0, t0: 0.0 }, &cfg, &mut |r| {
        let z = f2.z_and_v_at(r.t, r.x, r.mode).0;
        vmax = vmax.max(0.5 * z.iter().map(|z| z * z).sum::<f64>());
        let zt = tri.z_and_v_at(r.t, r.x, &tri.start_mode(0.0, &x0)).0;
        vmax_tri = vmax_tri.max(0.5 * zt.iter().map(|z| z * z).sum::<f64>());
    })
    .unwrap();
    assert_eq!(summary.outcome, Outcome::Horizon);
    // z(0) = 0 to rounding: the path matches the start's 8 derivatives; along the run
    // V stays at the integrator's error (rtol 1e-10 through z's coefficients ~omega^-k
    // times the chain's derivatives), far below the step's V(0)
    assert!(vmax <= 1e-12 * v_step, "V along the path {vmax:e}, step V(0) {v_step:e}");
    assert!(vmax_tri <= 1e-12 * v_step, "generic: V along the path {vmax_tri:e}");
    let err: f64 = summary.final_state.iter().zip(f2.equilibrium()).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    assert!(err < 1e-6, "final error {err:e}");
}

/// The generic spec's default on the 3-link arm is the bandwidth design too, and
/// the options are checked.
#[test]
fn triangular_spec_defaults_and_errors() {
    let p = nrfl_tests::planar_arm(3, 9.81);
    let c = TriangularBacksteppingSpec::default().build(&p).unwrap();
    assert!(c.switching().is_none());
    let e = TriangularBacksteppingSpec { c: Some(8.0), gamma: Some(2.0), ..Default::default() }.build(&p).unwrap_err().to_string();
    assert!(e.contains("omega") || e.contains("gamma"), "{e}");
    let e = TriangularBacksteppingSpec { scaled: Some(false), ..Default::default() }.build(&p).unwrap_err().to_string();
    assert!(e.contains("scaled"), "{e}");
    let e = TriangularBacksteppingSpec { regulation: Some(design::Regulation::Path), horizon: Some(-1.0), ..Default::default() }
        .build(&p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("horizon"), "{e}");
    let t = TriangularBackstepping::new(p.clone(), vec![1.0; 12], true).unwrap().with_bandwidth(None, 2.0).unwrap();
    let prod: f64 = t.step_couplings().iter().product();
    assert!((t.omega() - prod.abs().powf(1.0 / 12.0)).abs() < 1e-12 * t.omega());
}
