//! The linearization paper's Theorem 1 / Remark 1, the generic construction
//! (`nrfl_controllers::linearizing::cascade`): on a user cascade (4) it
//! linearizes (z(t) is the Brunovsky chain's solution), on the flexible-joint
//! robot it reproduces the robot's own controller (27), and plants outside the
//! class are refused.

use nrfl_controllers::linearizing::cascade::CascadeLinearizing;
use nrfl_controllers::linearizing::flexjoint::FlexJointLinearizing;
use nrfl_core::{Control, Controller, Dims, Dynamics, Mode, Plant, Scalar};
use nrfl_models::FlexJoint;
use nrfl_models::cascade::{Assumption1Of, Cascade, CascadeDims, CascadeOf};
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::{Rng, brunovsky_solution};
use serde::{Deserialize, Serialize};

/// A 2-link cascade in the class of Assumptions 1-2 ($M = I$): $p$ upper
/// triangular and nonsingular, $g$ strictly upper triangular with $g_{12} \ne 0$.
/// `p21` and `g12` break the structure on purpose.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Toy {
    p21: f64,
    g12: f64,
}

const GOOD: Toy = Toy { p21: 0.0, g12: 1.0 };

impl CascadeDims for Toy {
    fn n_x(&self) -> usize {
        2
    }
    fn n_y(&self) -> usize {
        2
    }
}

impl<S: Scalar> CascadeOf<S> for Toy {
    fn drift(&self, x: &[S], xd: &[S], out: &mut [S]) {
        out[0] = -(x[0].sin() * 0.5) - xd[0] * 0.2;
        out[1] = -(x[1].sin() * 0.3) - xd[1] * 0.1 + xd[0] * xd[0] * 0.05;
    }
    fn coupling(&self, x: &[S], _xd: &[S], out: &mut [S]) {
        out[0] = x[0].cos() * 0.1 + 1.0;
        out[1] = x[1].sin() * 0.2;
        out[2] = S::cst(self.p21);
        out[3] = x[1].cos() * 0.3 + 2.0;
    }
    fn input_gain(&self, x: &[S], _xd: &[S], out: &mut [S]) {
        out[0] = S::zero();
        out[1] = -(x[0].cos() * 0.2 + 1.0) * self.g12;
        out[2] = S::zero();
        out[3] = S::zero();
    }
}

impl<S: Scalar> Assumption1Of<S> for Toy {}

impl Dims for Toy {
    fn n_states(&self) -> usize {
        8
    }
    fn n_inputs(&self) -> usize {
        2
    }
}

impl<S: Scalar> Dynamics<S> for Toy {
    fn xdot(&self, t: f64, x: &[S], u: &[S], out: &mut [S]) {
        Cascade(self.clone()).xdot(t, x, u, out);
    }
}

#[typetag::serde(name = "test-seed000-toy")]
impl Plant for Toy {
    fn state_names(&self) -> Vec<String> {
        ["x1", "x2", "dx1", "dx2", "y1", "y2", "dy1", "dy2"].map(String::from).to_vec()
    }
    fn input_names(&self) -> Vec<String> {
        vec!["u1".into(), "u2".into()]
    }
}

fn arm(n: usize, gravity: f64) -> FlexJoint {
    nrfl_tests::planar_arm(n, gravity)
}

/// (27) is the generic construction on the robot's cascade form (21): the
/// generic controller (drift, M1, Ke, -M2 from the cascade factor; backward
/// rows in M1-weighted form) and the robot's own (mass matrix and bias, its
/// (23)) give the same torque.
#[test]
fn flexjoint_controller_27_follows_from_the_generic_construction() {
    for n in [2, 3] {
        let p = arm(n, 9.81);
        let generic = CascadeLinearizing::all_poles_at(p.clone(), 6.0).unwrap();
        let own = FlexJointLinearizing::all_poles_at(p.clone(), 6.0).unwrap();
        let mut r = Rng::new(90 + n as u64);
        let mut worst = 0.0f64;
        for _ in 0..40 {
            let x = r.vec(&vec![0.5; 4 * n]);
            let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
            generic.control(0.0, &x, &Mode::default(), &mut a);
            own.control(0.0, &x, &Mode::default(), &mut b);
            let scale = b.iter().fold(1.0f64, |s, v| s.max(v.abs()));
            for (ta, tb) in a.iter().zip(&b) {
                worst = worst.max((ta - tb).abs() / scale);
            }
            // z of both: the same 4n derivatives of q1_1
            let (za, zb) = (generic.z(&x), own.linearization(&x).z);
            for (k, (p, q)) in za.iter().zip(&zb).enumerate() {
                assert!((p - q).abs() <= 1e-9 * (1.0 + q.abs()), "n = {n}: z{} {p} vs {q}", k + 1);
            }
        }
        // The torque is u1 = (v - L^4n h)/gamma_1 through the partial feedback: a
        // quotient of order-4n jet coefficients computed along two rounding paths
        // (measured: 2.5e-13 for n = 2, 1.4e-11 for n = 3); 1e-9 leaves ~70x margin.
        assert!(worst < 1e-9, "n = {n}: generic vs (27) torque differ by {worst:e} of the scale");
    }
}

/// On the toy cascade the closed loop is the Brunovsky chain: from random
/// starts, z(t) follows the exact solution of the linear closed loop (all
/// poles at -lambda) and the run converges.
#[test]
fn toy_cascade_is_linearized_and_converges() {
    let lambda = 2.0;
    let c = CascadeLinearizing::all_poles_at(Cascade(GOOD), lambda).unwrap();
    let plant = GOOD;
    let mut r = Rng::new(5);
    for run in 0..3 {
        let x0 = r.vec(&[0.1; 8]);
        let z0 = c.z(&x0);
        let z0n = z0.iter().map(|v| v * v).sum::<f64>().sqrt();
        let cfg = SimConfig { t_end: 25.0, rtol: 1e-11, atol: 1e-13, converge_tol: Some(1e-8), ..SimConfig::default() };
        let mut worst = 0.0f64;
        let mut obs = |rec: &nrfl_sim::Record| {
            let z = c.z(rec.x);
            let exact = brunovsky_solution(&z0, lambda, rec.t);
            for (a, b) in z.iter().zip(&exact) {
                worst = worst.max((a - b).abs() / z0n);
            }
        };
        let s = simulate(&SimProblem { plant: &plant, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut obs).unwrap();
        assert_eq!(s.outcome, Outcome::Converged, "run {run}: {s:?}");
        // rtol 1e-11 on an 8-state loop (measured: 1.2e-10 - 3.3e-10); 1e-6 is the
        // issue's bar.
        assert!(worst < 1e-6, "run {run}: z(t) leaves the Brunovsky solution by {worst:e} relative");
        assert!(c.n_inputs() == 2 && c.n_states() == 8);
    }
}

/// Outside the class: p not upper triangular, g_{12} = 0 (rank n - 1 fails).
#[test]
fn cascades_outside_the_class_are_refused() {
    let e = CascadeLinearizing::all_poles_at(Cascade(Toy { p21: 0.4, g12: 1.0 }), 1.0).unwrap_err().to_string();
    assert!(e.contains("Assumption 1") && e.contains("(Mp)[2][1]"), "{e}");
    let e = CascadeLinearizing::all_poles_at(Cascade(Toy { p21: 0.0, g12: 0.0 }), 1.0).unwrap_err().to_string();
    assert!(e.contains("Assumption 2") && e.contains("(Mg)[1][2]"), "{e}");
    let e = CascadeLinearizing::new(Cascade(GOOD), vec![1.0; 5]).unwrap_err().to_string();
    assert!(e.contains("8"), "{e}");
}

/// The scenario form on both robots: the rest point is the paper's (the backstepping paper:
/// q_e = [0, 0, 0, p7/k2]; the linearization paper's robot: the same as its own controller's,
/// springs holding gravity), the torque there holds the robot still, and seed
/// 002's robot converges from the backstepping paper's start under the linearization paper's controller.
#[test]
fn cascade_linearizing_spec_drives_both_robots_to_their_rest_points() {
    use nrfl_controllers::linearizing::cascade::CascadeLinearizingSpec;
    use nrfl_core::ControllerSpec;
    use nrfl_models::FlexJoint2;
    let spec = CascadeLinearizingSpec { lambda: Some(4.0), ..Default::default() };

    let robot = FlexJoint2::default();
    let c = spec.build(&robot).unwrap();
    let xe = c.equilibrium().unwrap();
    let expected = [0.0, 0.0, 0.0, robot.p7 / robot.k2, 0.0, 0.0, 0.0, 0.0];
    for (a, b) in xe.iter().zip(expected) {
        assert!((a - b).abs() < 1e-14, "{xe:?} vs {expected:?}");
    }
    let mut tau = [0.0; 2];
    c.control(0.0, &xe, &Mode::default(), &mut tau);
    let mut xd = [0.0; 8];
    robot.xdot(0.0, &xe, &tau, &mut xd);
    // at rest the torque only holds spring 2 against gravity: tau = [0, p7], xdot = 0
    assert!((tau[0]).abs() < 1e-9 && (tau[1] - robot.p7).abs() < 1e-9, "{tau:?}");
    assert!(xd.iter().all(|v| v.abs() < 1e-9), "{xd:?}");
    let x0 = [0.0, std::f64::consts::FRAC_PI_4, 0.0, std::f64::consts::FRAC_PI_8, 0.0, 0.0, 0.0, 0.0];
    let cfg = SimConfig { t_end: 30.0, rtol: 1e-10, atol: 1e-12, converge_tol: Some(1e-6), ..SimConfig::default() };
    let s = simulate(&SimProblem { plant: &robot, controller: c.as_ref(), x0: &x0, t0: 0.0 }, &cfg, &mut |_| {}).unwrap();
    assert_eq!(s.outcome, Outcome::Converged, "{s:?}");
    // lambda = 4: converged at 8.1 s with a peak of 114 N m (cf. the backstepping paper's backstepping: 120 N m)
    assert!(s.max_abs_input < 200.0, "peak torque {}", s.max_abs_input);

    let arm2 = arm(2, 9.81);
    let generic = spec.build(&arm2).unwrap();
    let own = FlexJointLinearizing::all_poles_at(arm2.clone(), 4.0).unwrap();
    let (a, b) = (generic.equilibrium().unwrap(), own.equilibrium().unwrap());
    for (p, q) in a.iter().zip(&b) {
        assert!((p - q).abs() < 1e-12 * (1.0 + q.abs()), "{a:?} vs {b:?}");
    }
    // a plant outside the class is refused by name
    let e = spec.build(&nrfl_models::Chained::second_order()).unwrap_err().to_string();
    assert!(e.contains("cascade-linearizing"), "{e}");
}

/// The compiled cascade input (traced once from the jet code through the
/// plant's form on symbols, the gains as tape inputs) equals the jet code at
/// random states, `==` (same `f64` operations on the same operands in the same
/// order; only signs of zeros may differ, which `==` identifies), and the
/// controller's plant input is the one of the jet code's $u$: the robot of
/// `flexjoint2-cascade-linearizing` (lambda = 4) concrete and behind
/// `dyn Plant`, and the 3-link arm of `flexjoint3-linearizing`, with the gains
/// changed after building. A user cascade ([`Cascade`]) does not trace
/// (`on_symbols` is `None`) and keeps its jet law.
#[test]
fn compiled_cascade_input_is_the_jet_law() {
    fn check<P: nrfl_controllers::backstepping::triangular::Seed002Plant>(what: &str, c: &CascadeLinearizing<P>, amp: f64, r: &mut Rng) {
        let n = c.plant().form().n_x();
        let law = c.compiled().unwrap_or_else(|| panic!("{what}: the law is straight-line code, it traces"));
        assert_eq!((law.n_inputs(), law.n_outputs()), (8 * n, n));
        println!("{what}: {}", law.stats());
        // the whole law (the flexible-joint input map traces too) runs on lanes
        let whole = c.compiled_torque().unwrap_or_else(|| panic!("{what}: the input map traces"));
        println!("{what}, whole law: {}", whole.stats());
        // and the map to the cascade (a reordering): a program of [x, gains]
        let line = c.straight_line().unwrap_or_else(|| panic!("{what}: the whole law is a program of the state"));
        assert_eq!((line.tape.n_inputs(), line.fixed), (4 * n + c.gains.len(), &c.gains[..]), "{what}");
        let mut states = Vec::new();
        for round in 0..20 {
            let s = if round == 0 { vec![0.0; 4 * n] } else { r.vec(&vec![amp; 4 * n]) };
            let mut w = vec![0.0; 4 * n];
            c.plant().to_cascade(&s, &mut w);
            let mut jets = vec![0.0; n];
            c.cascade_input(&w, &mut jets);
            assert!(jets.iter().all(|v| v.is_finite()), "{what}, {s:?}: {jets:?}");
            let wl: Vec<f64> = w.iter().chain(&c.gains).copied().collect();
            let mut u = vec![f64::NAN; n];
            law.eval(&wl, &mut u);
            assert_eq!(u, jets, "{what}, state {s:?}");
            let mut tau = vec![f64::NAN; n];
            c.control(0.0, &s, &Mode::default(), &mut tau);
            let mut want = vec![f64::NAN; n];
            assert!(c.plant().plant_input(&s, &jets, &mut want));
            assert_eq!(tau, want, "{what}, state {s:?}");
            states.push(s);
        }
        // each lane of the whole law is its f64 value, bit for bit
        nrfl_tests::assert_lanes_match_f64(what, c, &states);
    }
    let mut r = Rng::new(4242);
    let fj2 = nrfl_models::FlexJoint2::default();
    check("flexjoint2", &CascadeLinearizing::all_poles_at(fj2.clone(), 4.0).unwrap(), 0.5, &mut r);
    let dynamic = nrfl_controllers::backstepping::triangular::PlantCascade::new(&fj2, "cascade-linearizing").unwrap();
    check("dyn flexjoint2", &CascadeLinearizing::all_poles_at(dynamic, 4.0).unwrap(), 0.5, &mut r);
    let fj3 = nrfl_controllers::backstepping::triangular::PlantCascade::new(&*nrfl_tests::flexjoint3_scenario_plant(0.0), "c").unwrap();
    let mut c3 = CascadeLinearizing::all_poles_at(fj3, 2.0).unwrap();
    c3.gains.iter_mut().enumerate().for_each(|(i, g)| *g *= 1.0 + 0.01 * i as f64);
    check("dyn flexjoint3", &c3, 0.5, &mut r);
    let user = CascadeLinearizing::all_poles_at(Cascade(GOOD), 1.0).unwrap();
    assert!(user.compiled().is_none() && user.compiled_torque().is_none() && user.on_lanes().is_none() && user.straight_line().is_none());
}
