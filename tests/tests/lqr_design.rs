//! The LQR design of the linearizing controllers (`design = "lqr"`), checked by
//! routes other than the Hamiltonian that computes it: the closed loop
//! linearized by finite differences of the real plant and torque has the
//! designed poles; the generic cascade controller (plant maps by finite
//! differences) designs the same poles as the robot's own (maps by jets); and
//! the quadratic cost of the linearized closed loop, by a Lyapunov equation,
//! is smallest at the LQR poles.

use nrfl_controllers::linearizing::cascade::CascadeLinearizingSpec;
use nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec;
use nrfl_controllers::linearizing::{AutoRule, DEFAULT_LQR_SCALES, predict};
use nrfl_core::design::spectrum_distance;
use nrfl_core::linalg::solve_in_place;
use nrfl_core::{Controller, ControllerSpec, Dynamics, Mode, Plant};

fn lqr_spec() -> FlexJointLinearizingSpec {
    FlexJointLinearizingSpec { design: Some(AutoRule::Lqr), ..Default::default() }
}

/// Five-point central differences of `f` (`m` outputs) at `x`, row-major $m \times n$.
fn jacobian(f: impl Fn(&[f64], &mut [f64]), x: &[f64], m: usize) -> Vec<f64> {
    let n = x.len();
    let mut jac = vec![0.0; m * n];
    let mut out = vec![0.0; m];
    let h = 1e-4;
    for j in 0..n {
        let mut y = x.to_vec();
        for (k, w) in [(2.0, -1.0), (1.0, 8.0), (-1.0, -8.0), (-2.0, 1.0)] {
            y[j] = x[j] + k * h;
            f(&y, &mut out);
            for i in 0..m {
                jac[i * n + j] += w * out[i] / (12.0 * h);
            }
        }
    }
    jac
}

/// The cost matrix $P$ of the closed loop linearized at rest, $x^T P x = \int_0^\infty e^{2\alpha t}
/// (x^T Q x + \tau^T W \tau)\,dt$ with Bryson's weights of the default scales (all 1):
/// $Q = I$ (angle and rate scales 1), $W = w I$ ($w = 1/\tau_{\max}^2$). $A_{cl}$ and
/// $\partial\tau/\partial x$ by central differences of the plant under the controller, $P$
/// from $(A_{cl} + \alpha I)^T P + P(A_{cl} + \alpha I) = -(Q + K^T W K)$ by its Kronecker form.
/// `None` if the shifted loop is not stable (no finite cost).
fn closed_loop_cost(plant: &dyn Plant, c: &dyn Controller, alpha: f64, w: f64) -> Option<Vec<f64>> {
    let (n, m) = (plant.n_states(), plant.n_inputs());
    let xe = c.equilibrium().unwrap_or_else(|| vec![0.0; n]);
    let torque = |x: &[f64], u: &mut [f64]| c.control(0.0, x, &Mode::default(), u);
    let field = |x: &[f64], out: &mut [f64]| {
        let mut u = vec![0.0; m];
        torque(x, &mut u);
        Dynamics::<f64>::xdot(plant, 0.0, x, &u, out);
    };
    let mut a = jacobian(field, &xe, n);
    let k = jacobian(torque, &xe, m);
    for i in 0..n {
        a[i * n + i] += alpha;
    }
    let shifted = nrfl_core::design::eigenvalues(&a, n).ok()?;
    if shifted.iter().any(|p| p.0 >= 0.0) {
        return None;
    }
    let mut big = vec![0.0; n * n * n * n];
    let mut rhs = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let ktk: f64 = (0..m).map(|l| k[l * n + i] * k[l * n + j]).sum();
            rhs[i * n + j] = -(if i == j { 1.0 } else { 0.0 } + w * ktk);
            for l in 0..n {
                big[(i * n + j) * n * n + l * n + j] += a[l * n + i];
                big[(i * n + j) * n * n + i * n + l] += a[l * n + j];
            }
        }
    }
    solve_in_place(&mut big, &mut rhs).then_some(rhs)
}

fn quad(p: &[f64], x: &[f64]) -> f64 {
    let n = x.len();
    (0..n).map(|i| (0..n).map(|j| x[i] * p[i * n + j] * x[j]).sum::<f64>()).sum()
}

/// On the 3-link arm of `scenarios/flexjoint3-linearizing.toml`: the designed poles
/// lie left of $-\alpha$, are those of the closed loop linearized by differences, and
/// the generic cascade controller designs the same ones.
#[test]
fn lqr_poles_are_the_closed_loop_and_the_same_through_the_generic_cascade() {
    let plant = nrfl_tests::flexjoint3_scenario_plant(0.0);
    let (c, d) = lqr_spec().build_with_design(&*plant).unwrap();
    assert!(d.rule.starts_with("auto lqr"), "{}", d.rule);
    let alpha = DEFAULT_LQR_SCALES.alpha;
    assert!(d.poles.iter().all(|p| p.0 < -alpha), "{:?}", d.poles);
    let x0 = vec![0.0; 12];
    let pred = predict(&*plant, &c, &d, &x0).unwrap();
    // 1e-6: the five-point differences of a relative-degree-12 law are good to
    // ~1e-9 here (the spectrum rule's designs match to 1e-7-1e-10, `nrfl check`)
    assert!(pred.mismatch < 1e-6, "designed {:?}, achieved {:?}", d.poles, pred.achieved);
    let generic = CascadeLinearizingSpec { design: Some(AutoRule::Lqr), ..Default::default() };
    let (_, dg) = generic.build_with_design(&*plant).unwrap();
    // 1e-6: the cascade controller's torque map is differenced (step 1e-4, error
    // ~1e-10 of the weights), the robot's is exact by jets
    assert!(spectrum_distance(&d.poles, &dg.poles) < 1e-6, "{:?} vs {:?}", d.poles, dg.poles);
    // a spectrum-rule key with the LQR is refused by name
    let bad = FlexJointLinearizingSpec { damping: Some(0.1), ..lqr_spec() };
    assert!(bad.build_with_design(&*plant).unwrap_err().to_string().contains("damping"));
    let bad = FlexJointLinearizingSpec { torque_scale: Some(1.0), ..Default::default() };
    assert!(bad.build_with_design(&*plant).unwrap_err().to_string().contains("torque_scale"));
    for v in [-1.0, 0.0, 1e-300, 1e300, f64::NAN] {
        // 1e-300: its weight 1/v^2 overflows to infinity; refused by name, not by the eigensolver
        let bad = FlexJointLinearizingSpec { torque_scale: Some(v), ..lqr_spec() };
        assert!(bad.build_with_design(&*plant).unwrap_err().to_string().contains("torque_scale"), "{v}");
    }
}

/// Optimality by a second route: the cost $x_0^T P x_0$ of the closed loop linearized
/// by differences (plant and torque), with the LQR's weights, is lower at the LQR
/// poles than with any of them moved (each pair in turn, 5 % in decay or frequency)
/// and than under the spectrum rule or all poles at $-3$, from random starts. At the
/// default torque scale and at $10^{-3}$ N m (weight $10^6$): unbalanced, that
/// Hamiltonian gave a pole at $\pm117i$ and this test failed.
#[test]
fn lqr_poles_minimize_the_closed_loop_cost() {
    let plant = nrfl_tests::flexjoint3_scenario_plant(0.0);
    let alpha = DEFAULT_LQR_SCALES.alpha;
    for torque_scale in [1.0, 1e-3] {
        let w = 1.0 / (torque_scale * torque_scale);
        let spec = FlexJointLinearizingSpec { torque_scale: Some(torque_scale), ..lqr_spec() };
        let (c, d) = spec.build_with_design(&*plant).unwrap();
        let best = closed_loop_cost(&*plant, &c, alpha, w).expect("the LQR loop decays faster than alpha");
        let mut r = nrfl_tests::Rng::new(77);
        let starts: Vec<Vec<f64>> = (0..8).map(|_| r.vec(&[1.0; 12])).collect();
        let mut others = Vec::new();
        for (i, p) in d.poles.iter().enumerate() {
            if p.1 < 0.0 {
                continue; // move the pair through its upper member
            }
            for (dre, dim) in [(1.05, 1.0), (0.95, 1.0), (1.0, 1.05), (1.0, 0.95)] {
                if p.1 == 0.0 && dim != 1.0 {
                    continue;
                }
                let mut poles = d.poles.clone();
                poles[i] = (p.0 * dre, p.1 * dim);
                if p.1 > 0.0 {
                    let j = (0..poles.len()).find(|&j| j != i && poles[j] == (p.0, -p.1)).unwrap();
                    poles[j] = (p.0 * dre, -p.1 * dim);
                }
                others.push((format!("pole {i} moved by ({dre}, {dim})"), poles));
            }
        }
        let spectrum = FlexJointLinearizingSpec::default().build_with_design(&*plant).unwrap().1.poles;
        others.push(("spectrum rule".into(), spectrum));
        others.push(("all at -3".into(), vec![(-3.0, 0.0); 12]));
        for (what, poles) in others {
            let spec = FlexJointLinearizingSpec { poles: Some(poles.iter().map(|p| [p.0, p.1]).collect()), ..Default::default() };
            let other = spec.build(&*plant).unwrap();
            let Some(p) = closed_loop_cost(&*plant, &*other, alpha, w) else { continue };
            for x0 in &starts {
                let (jo, jb) = (quad(&p, x0), quad(&best, x0));
                // 1e-6 relative: the differenced loops carry ~1e-9 errors; a 5 % move
                // raises the cost by ~1e-3 relative or more
                assert!(jo >= jb * (1.0 - 1e-6), "torque scale {torque_scale}, {what}: cost {jo} below the LQR's {jb} from {x0:?}");
            }
        }
    }
}
