//! The batched sweep path (`nrfl_sim::batch`) against the scalar run: every
//! sample's summary must be the same bit for bit, whatever the outcome and
//! however samples fall into lanes, so a sweep's CSV cannot depend on batching.
//! Every test runs for both batched methods, DOPRI5 and DOP853.

use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_core::{Controller, LANES, Plant};
use nrfl_models::Chained;
use nrfl_sim::batch::{batchable, simulate_many};
use nrfl_sim::run::check_problem;
use nrfl_sim::{Method, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;

/// The methods with a batched path.
const METHODS: [Method; 2] = [Method::Dopri5, Method::Dop853];

/// The scalar reference: what `nrfl sweep` ran per sample before batching.
fn scalar(plant: &dyn Plant, c: &dyn Controller, x0: &[f64], cfg: &SimConfig) -> String {
    let p = SimProblem { plant, controller: c, x0, t0: 0.0 };
    // Debug prints every f64 with the shortest round-trip digits (and -0.0, NaN
    // distinctly), so equal strings mean equal bits.
    format!("{:?}", check_problem(&p, cfg).and_then(|_| simulate(&p, cfg, &mut |_| {})))
}

fn assert_batch_equals_scalar(x0s: &[Vec<f64>], cfg: &SimConfig, what: &str) -> Vec<String> {
    let plant = Chained::second_order();
    let c = ChainedLinearizing::all_poles_at(1.0).unwrap();
    assert!(batchable(&plant, &c, cfg), "{what}: the chained closed loop must take the batched path");
    let batched = simulate_many(&plant, &c, x0s, 0.0, cfg);
    assert_eq!(batched.len(), x0s.len());
    let mut outcomes = Vec::new();
    for (k, (x0, b)) in x0s.iter().zip(&batched).enumerate() {
        let s = scalar(&plant, &c, x0, cfg);
        assert_eq!(format!("{b:?}"), s, "{what}: sample {k} from {x0:?}");
        outcomes.push(match b {
            Ok(r) => r.outcome.name().to_string(),
            Err(_) => "error".into(),
        });
    }
    outcomes
}

/// The benchmark box (inside W), whole horizon: every run times out at t = 20.
#[test]
fn batch_equals_scalar_on_the_benchmark_box() {
    let mut rng = Rng::new(7);
    // 4 * LANES + 3: lanes refill mid-batch and the last round runs part-empty.
    let x0s: Vec<Vec<f64>> = (0..4 * LANES + 3)
        .map(|_| {
            let d = rng.vec(&[0.05; 6]);
            [5.5, -2.2, -2.2, 0.0, 1.0, 0.0].iter().zip(d).map(|(a, b)| a + b).collect()
        })
        .collect();
    for method in METHODS {
        let cfg = SimConfig { t_end: 20.0, converge_tol: Some(0.0), method, ..SimConfig::default() };
        let outcomes = assert_batch_equals_scalar(&x0s, &cfg, &format!("{method:?}: benchmark box"));
        assert!(outcomes.iter().all(|o| o == "horizon"), "{method:?}: {outcomes:?}");
    }
}

/// Every way a batched run can end, mixed in one batch so lanes end at
/// different rounds: converged, singular surface (x5 -> 0 outside W), left the
/// domain, step budget exhausted, bad input refused before the run.
#[test]
fn batch_equals_scalar_for_every_outcome() {
    let mut rng = Rng::new(11);
    let mut x0s: Vec<Vec<f64>> = (0..24).map(|_| rng.vec(&[3.0, 3.0, 3.0, 3.0, 2.0, 3.0])).collect();
    x0s.push(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0]); // on the singular surface: refused
    x0s.push(vec![1.0, f64::NAN, 0.0, 0.0, 1.0, 0.0]); // not finite: refused
    x0s.push(vec![1.0, 0.0, 0.0]); // wrong length: refused
    for k in 0..6 {
        // Inside W (the benchmark box): these converge.
        x0s.insert(3 * k, vec![5.5, -2.2, -2.2, 0.01 * k as f64, 1.0, 0.0]);
    }
    for method in METHODS {
        let cfg = SimConfig { t_end: 30.0, converge_tol: Some(1e-3), domain_limit: 50.0, method, ..SimConfig::default() };
        let outcomes = assert_batch_equals_scalar(&x0s, &cfg, &format!("{method:?}: mixed outcomes"));
        for must in ["converged", "singular", "left_domain", "error"] {
            assert!(outcomes.iter().any(|o| o == must), "{method:?}: no `{must}` among {outcomes:?}: the test lost its coverage");
        }
        // A step budget that ends runs (`step_limit`), at different rounds.
        let tight = SimConfig { max_steps: 150, ..cfg.clone() };
        let outcomes = assert_batch_equals_scalar(&x0s, &tight, &format!("{method:?}: step budget"));
        assert!(outcomes.iter().any(|o| o == "step_limit"), "{method:?}: {outcomes:?}");
        // A torque limit (`input_limit`): exceeded at the start (1e-6), at a step end or
        // an event point mid-run, or never (quartiles of the free runs' peaks); every
        // run ends as `simulate` ends it.
        let plant = Chained::second_order();
        let c = ChainedLinearizing::all_poles_at(1.0).unwrap();
        let mut peaks: Vec<f64> =
            simulate_many(&plant, &c, &x0s, 0.0, &cfg).iter().filter_map(|r| r.as_ref().ok()).map(|r| r.max_abs_input).collect();
        peaks.sort_by(f64::total_cmp);
        let quartile = |q: usize| peaks[q * (peaks.len() - 1) / 4];
        for limit in [1e-6, quartile(1), quartile(2), quartile(3)] {
            let limited = SimConfig { input_limit: Some(limit), ..cfg.clone() };
            let outcomes = assert_batch_equals_scalar(&x0s, &limited, &format!("{method:?}: input limit {limit}"));
            assert!(outcomes.iter().any(|o| o == "input_limit"), "{method:?}, limit {limit}: {outcomes:?}");
            if limit > 1.0 {
                assert!(outcomes.iter().any(|o| o != "input_limit" && o != "error"), "{method:?}, limit {limit}: {outcomes:?}");
            }
        }
        // Output sampling (`output_dt`): the inputs at its samples count in the peak.
        // DOPRI5 batches it on each lane's dense output, also with a torque limit;
        // DOP853 (which then computes its dense stages at every step) runs one at a time.
        for limit in [None, Some(quartile(2))] {
            let sampled = SimConfig { output_dt: Some(0.07), input_limit: limit, ..cfg.clone() };
            if method == Method::Dop853 {
                assert!(!batchable(&plant, &c, &sampled));
                continue;
            }
            assert_batch_equals_scalar(&x0s, &sampled, &format!("{method:?}: output_dt, limit {limit:?}"));
        }
    }
}

/// The lane grouping does not matter: the same samples in a different order
/// (so in different lanes, next to different neighbours) give the same results.
#[test]
fn batch_results_do_not_depend_on_lane_neighbours() {
    let mut rng = Rng::new(3);
    let x0s: Vec<Vec<f64>> = (0..2 * LANES + 1).map(|_| rng.vec(&[2.0, 2.0, 2.0, 2.0, 1.5, 2.0])).collect();
    let plant = Chained::second_order();
    let c = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let reversed: Vec<Vec<f64>> = x0s.iter().rev().cloned().collect();
    for method in METHODS {
        let cfg = SimConfig { t_end: 15.0, converge_tol: Some(1e-4), method, ..SimConfig::default() };
        assert!(batchable(&plant, &c, &cfg), "{method:?}");
        let forward = simulate_many(&plant, &c, &x0s, 0.0, &cfg);
        let backward = simulate_many(&plant, &c, &reversed, 0.0, &cfg);
        for (k, f) in forward.iter().enumerate() {
            assert_eq!(format!("{f:?}"), format!("{:?}", backward[x0s.len() - 1 - k]), "{method:?}: sample {k}");
        }
    }
}

/// A joint-space PD law on the actuated coordinates, $u_k = -k_p q_{a_k} - k_d\dot q_{a_k}$:
/// generic, branch-free, does not read `t`, so it offers itself on lanes. It
/// exists to drive the mechanical plants through the batched path (the
/// papers' controllers for them do not run on lanes).
#[derive(Debug)]
struct JointPd {
    n_q: usize,
    /// The coordinate each input acts on.
    actuated: Vec<usize>,
    kp: f64,
    kd: f64,
}

impl<S: nrfl_core::Scalar> nrfl_core::Control<S> for JointPd {
    fn control(&self, _t: f64, x: &[S], _mode: &nrfl_core::Mode, u: &mut [S]) {
        for (k, &i) in self.actuated.iter().enumerate() {
            u[k] = -(x[i] * self.kp) - x[self.n_q + i] * self.kd;
        }
    }
}

impl Controller for JointPd {
    fn n_states(&self) -> usize {
        2 * self.n_q
    }
    fn n_inputs(&self) -> usize {
        self.actuated.len()
    }
    fn on_lanes(&self) -> Option<&dyn nrfl_core::Control<nrfl_core::Batch>> {
        Some(self)
    }
}

/// The mechanical plants ($LDL^T$ solve on lanes) through the batched
/// integrator: every sample's summary equals the scalar run's bit for bit, for
/// the backstepping paper's robot, a 3-link arm (the flexjoint3 scenarios' plant type) and the
/// PPR robot (its Cartesian forces act on q2 and q1), with a refused start among them.
#[test]
fn mechanical_plants_batch_equals_scalar() {
    // (name, plant, law, scale of the random starts)
    type Case = (&'static str, Box<dyn Plant>, JointPd, Vec<f64>);
    let plants: Vec<Case> = vec![
        (
            "flexjoint2",
            Box::new(nrfl_models::FlexJoint2::default()),
            JointPd { n_q: 4, actuated: vec![2, 3], kp: 400.0, kd: 40.0 },
            vec![1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0],
        ),
        (
            "flexjoint n=3",
            Box::new(nrfl_tests::planar_arm(3, 9.81)),
            JointPd { n_q: 6, actuated: vec![3, 4, 5], kp: 200.0, kd: 30.0 },
            vec![0.5; 12],
        ),
        (
            "ppr",
            Box::new(nrfl_models::PprRobot::default()),
            JointPd { n_q: 3, actuated: vec![1, 0], kp: 4.0, kd: 4.0 },
            vec![1.0, 1.0, 0.5, 0.5, 0.5, 0.5],
        ),
    ];
    let mut rng = Rng::new(23);
    for (what, plant, c, scale) in &plants {
        let mut x0s: Vec<Vec<f64>> = (0..2 * LANES + 3).map(|_| rng.vec(scale)).collect();
        x0s[5][0] = f64::NAN; // refused before the run
        for method in METHODS {
            let cfg = SimConfig { t_end: 1.5, method, ..SimConfig::default() };
            assert!(batchable(plant.as_ref(), c, &cfg), "{what}: must take the batched path");
            let batched = simulate_many(plant.as_ref(), c, &x0s, 0.0, &cfg);
            for (k, (x0, b)) in x0s.iter().zip(&batched).enumerate() {
                assert_eq!(format!("{b:?}"), scalar(plant.as_ref(), c, x0, &cfg), "{what}, {method:?}: sample {k} from {x0:?}");
            }
            assert!(batched.iter().filter(|r| r.is_ok()).count() == x0s.len() - 1, "{what}, {method:?}: every valid start runs");
        }
    }
}

/// The backstepping paper's robot under its backstepping law, compiled to a tape
/// (`nrfl_controllers::compiled`) and run on lanes: every sample's summary equals
/// the scalar run's bit for bit (both designs; domain 1e3 as the shipped
/// scenarios, so some of these starts leave it), and the sweep engine batches it.
#[test]
fn compiled_backstepping_batch_equals_scalar() {
    use nrfl_controllers::backstepping::{design, flexjoint2::FlexJoint2Backstepping};
    let plant = nrfl_models::FlexJoint2::default();
    let unit = FlexJoint2Backstepping::new(&plant, [4.0; 8]).unwrap();
    let bandwidth = unit.clone().with_bandwidth(None, design::DEFAULT_GAMMA).unwrap();
    let mut rng = Rng::new(31);
    let mut raised = 0;
    for (what, c) in [("c = 4", &unit), ("bandwidth", &bandwidth)] {
        let mut x0s: Vec<Vec<f64>> = (0..2 * LANES + 3).map(|_| rng.vec(&[1.5, 1.0, 1.5, 1.0, 1.0, 1.0, 1.0, 1.0])).collect();
        x0s[0] = c.equilibrium().to_vec();
        x0s[0][1] += 0.3; // the section 4 start's size
        let cfg = SimConfig { t_end: 3.0, domain_limit: 1e3, ..SimConfig::default() };
        // and with a torque budget (`input_limit`) that some of these starts exceed
        let sampled = SimConfig { output_dt: Some(0.05), ..cfg.clone() };
        for cfg in [cfg.clone(), SimConfig { input_limit: Some(500.0), ..cfg }, sampled] {
            assert!(batchable(&plant, c, &cfg), "{what}: must take the batched path");
            let batched = simulate_many(&plant, c, &x0s, 0.0, &cfg);
            for (k, (x0, b)) in x0s.iter().zip(&batched).enumerate() {
                assert_eq!(format!("{b:?}"), scalar(&plant, c, x0, &cfg), "{what}: sample {k} from {x0:?}");
            }
            assert!(batched.iter().all(|r| r.is_ok()), "{what}");
        }
        // Starts at rest at the equilibrium with link velocities: the torque peaks
        // mid-run, between steps, so dense samples raise the peak (the samples are
        // not skipped), and the batched runs still equal the scalar ones.
        let moving: Vec<Vec<f64>> = (0..LANES + 1)
            .map(|k| {
                let mut x = c.equilibrium().to_vec();
                x[4] = 0.2 + 0.05 * k as f64;
                x[6] = -0.1 * k as f64;
                x
            })
            .collect();
        let base = SimConfig { t_end: 3.0, domain_limit: 1e3, ..SimConfig::default() };
        let sampled = SimConfig { output_dt: Some(0.001), ..base.clone() };
        let (with, without) = (simulate_many(&plant, c, &moving, 0.0, &sampled), simulate_many(&plant, c, &moving, 0.0, &base));
        for (k, (x0, b)) in moving.iter().zip(&with).enumerate() {
            assert_eq!(format!("{b:?}"), scalar(&plant, c, x0, &sampled), "{what}: moving start {k}");
        }
        raised += with.iter().zip(&without).filter(|(a, b)| a.as_ref().unwrap().max_abs_input > b.as_ref().unwrap().max_abs_input).count();
    }
    assert!(raised > 0, "output_dt raised no peak: the samples went untested");
}

/// Samples of different models (a parameter sweep: each sample its own robot
/// and the controller built for it) share the lanes when their laws run the
/// same program (`nrfl_sim::batch::simulate_family`): each lane's summary equals
/// its scalar run bit for bit, with the lanes' own rest points (the
/// convergence monitor) and torque budgets, and samples outside the family
/// (another program, another plant) run alone among them.
#[test]
fn family_of_models_batch_equals_scalar() {
    // the robots trace, so law and plant run as one closed-loop tape per lane
    let robot = nrfl_models::FlexJoint2::default();
    assert!(nrfl_core::trace_dynamics(robot.on_symbols().unwrap(), &[0.1; 8], &[0.0; 2]).is_ok());
    family_of(|p| std::sync::Arc::new(p));
}

/// The same with robots that do not offer their dynamics on symbols: each
/// lane's plant is then evaluated lane by lane on `f64`, with the law's tapes in one run.
#[test]
fn family_of_untraced_plants_batch_equals_scalar() {
    family_of(|p| std::sync::Arc::new(Untraced(p)));
}

/// A 2-link robot that keeps its dynamics off symbols (`Plant::on_symbols` is `None`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct Untraced(nrfl_models::FlexJoint2);

impl nrfl_core::Dims for Untraced {
    fn n_states(&self) -> usize {
        self.0.n_states()
    }
    fn n_inputs(&self) -> usize {
        self.0.n_inputs()
    }
}

impl<S: nrfl_core::Scalar> nrfl_core::Dynamics<S> for Untraced {
    fn xdot(&self, t: f64, x: &[S], u: &[S], out: &mut [S]) {
        self.0.xdot(t, x, u, out)
    }
}

#[typetag::serde(name = "test-untraced-flexjoint2")]
impl Plant for Untraced {
    fn state_names(&self) -> Vec<String> {
        self.0.state_names()
    }
    fn input_names(&self) -> Vec<String> {
        self.0.input_names()
    }
    fn on_lanes(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Batch>> {
        Some(self)
    }
}

fn family_of(wrap: fn(nrfl_models::FlexJoint2) -> std::sync::Arc<dyn Plant>) {
    use nrfl_controllers::backstepping::flexjoint2::FlexJoint2Backstepping;
    use nrfl_sim::batch::{Sample, same_family, simulate_family};
    use std::sync::Arc;
    let mut rng = Rng::new(7);
    // the stiffness sweep's robots: k2 and the link inertia p3 vary, c = 4
    let mut models: Vec<(Arc<dyn Plant>, Arc<dyn Controller>)> = (0..2 * LANES + 5)
        .map(|_| {
            let p = nrfl_models::FlexJoint2 { k2: 202.5 + 197.5 * rng.uniform(), p3: 2.0 + 0.5 * rng.uniform(), ..Default::default() };
            let c = FlexJoint2Backstepping::new(&p, [4.0; 8]).unwrap();
            (wrap(p), Arc::new(c) as Arc<dyn Controller>)
        })
        .collect();
    let (p0, c0) = (models[0].0.clone(), models[0].1.clone());
    let cfg = SimConfig { t_end: 3.0, domain_limit: 1e3, ..SimConfig::default() };
    assert!(same_family((p0.as_ref(), c0.as_ref()), (models[1].0.as_ref(), models[1].1.as_ref()), &cfg));
    // outside the family: the 2-link seed 000 robot under its linearizing law.
    // Where both laws trace with their plants, `same_family` leaves the programs
    // to be compared as each lane loads its closed-loop tape, and this sample runs alone then.
    let arm = nrfl_tests::planar_arm(2, 9.81);
    let lin = nrfl_controllers::linearizing::flexjoint::FlexJointLinearizing::all_poles_at(arm.clone(), 4.0).unwrap();
    let traced = wrap(nrfl_models::FlexJoint2::default()).on_symbols().is_some();
    assert_eq!(same_family((p0.as_ref(), c0.as_ref()), (&arm, &lin), &cfg), traced);
    models[5] = (Arc::new(arm), Arc::new(lin));
    let x0s: Vec<Vec<f64>> = models
        .iter()
        .map(|(p, c)| {
            let mut x = c.equilibrium().unwrap_or_else(|| vec![0.0; p.n_states()]);
            for v in x.iter_mut().take(4) {
                *v += 0.8 * rng.uniform();
            }
            x
        })
        .collect();
    // The lanes trace each law with its plant (`Controller::on_symbols`): the
    // controllers' own tapes are not traced (until the scalar runs below).
    let samples: Vec<Sample> =
        models.iter().zip(&x0s).map(|((p, c), x0)| Sample { plant: p.as_ref(), controller: c.as_ref(), x0 }).collect();
    simulate_family(&samples, 0.0, &cfg);
    if wrap(nrfl_models::FlexJoint2::default()).on_symbols().is_some() {
        assert!(format!("{:?}", models[1].1).contains("not traced yet"), "{:?}", models[1].1);
    }
    for method in METHODS {
        let sampled = SimConfig { method, output_dt: Some(0.05), ..cfg.clone() };
        let sampled = (method == Method::Dopri5).then_some(sampled); // DOP853 with output_dt runs one at a time
        for cfg in
            [SimConfig { method, ..cfg.clone() }, SimConfig { method, input_limit: Some(300.0), ..cfg.clone() }].into_iter().chain(sampled)
        {
            let samples: Vec<Sample> =
                models.iter().zip(&x0s).map(|((p, c), x0)| Sample { plant: p.as_ref(), controller: c.as_ref(), x0 }).collect();
            let batched = simulate_family(&samples, 0.0, &cfg);
            let mut outcomes = std::collections::BTreeSet::new();
            for (k, (s, b)) in samples.iter().zip(&batched).enumerate() {
                assert_eq!(format!("{b:?}"), scalar(s.plant, s.controller, s.x0, &cfg), "{method:?}: sample {k}");
                outcomes.insert(b.as_ref().map(|r| r.outcome.name().to_string()).unwrap_or_default());
            }
            // the family runs reach more than one ending (else the lanes' monitors went untested)
            assert!(outcomes.len() >= 2, "{method:?}: {outcomes:?}");
        }
    }
}

/// The linearizing family: 3-link vertical arms of different stiffnesses, each
/// under its automatic design, so the gains (the tape's fixed inputs) and the
/// rest points (the springs carry gravity: $q_2 = q_1 + K^{-1}G$) differ per lane.
#[test]
fn linearizing_family_batch_equals_scalar() {
    use nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec;
    use nrfl_sim::batch::{Sample, simulate_family};
    let mut rng = Rng::new(11);
    let models: Vec<(nrfl_models::FlexJoint, nrfl_controllers::linearizing::flexjoint::FlexJointLinearizing)> = (0..LANES + 3)
        .map(|_| {
            let mut p = nrfl_tests::planar_arm(3, 9.81);
            for k in p.stiffness.iter_mut() {
                *k *= 1.0 + 0.3 * rng.uniform();
            }
            let c = FlexJointLinearizingSpec::default().build_with_design(&p).unwrap().0;
            (p, c)
        })
        .collect();
    let x0s: Vec<Vec<f64>> = models
        .iter()
        .map(|(_, c)| {
            let mut x = c.equilibrium().unwrap();
            for i in 0..3 {
                let d = 0.05 * rng.uniform();
                x[i] += d;
                x[3 + i] += d;
            }
            x
        })
        .collect();
    let cfg = SimConfig { t_end: 15.0, domain_limit: 1e3, ..SimConfig::default() };
    let samples: Vec<Sample> = models.iter().zip(&x0s).map(|((p, c), x0)| Sample { plant: p, controller: c, x0 }).collect();
    let batched = simulate_family(&samples, 0.0, &cfg);
    for (k, (s, b)) in samples.iter().zip(&batched).enumerate() {
        assert_eq!(format!("{b:?}"), scalar(s.plant, s.controller, s.x0, &cfg), "sample {k}");
    }
    assert!(
        batched.iter().any(|r| r.as_ref().is_ok_and(|r| r.outcome.name() == "converged")),
        "some runs converge to their own rest point"
    );
}

/// The generic triangular backstepping on the vertical 3-link arm of
/// `flexjoint3-basin.toml` (its tuned gains, ω = 1.25, γ = 3.5): its whole law
/// is a tape of the plant state (the map to the cascade is a reordering), so a
/// sweep over starts traces law and plant into one closed-loop tape, with the
/// singular surface (the couplings of (20)) monitored on lanes. The couplings
/// on lanes equal the `f64` singular values bit for bit, and every sample's
/// summary equals its scalar run, whatever the outcome.
#[test]
fn triangular_closed_loop_batch_equals_scalar() {
    use nrfl_controllers::backstepping::triangular::{PlantCascade, TriangularBackstepping};
    use nrfl_core::{Batch, Lanes, Mode};
    let plant = nrfl_tests::flexjoint3_scenario_plant(9.81);
    let form = PlantCascade::new(&*plant, "triangular-backstepping").unwrap();
    let c = TriangularBackstepping::new(form, vec![1.0; 12], true).unwrap().with_bandwidth(Some(1.25), 3.5).unwrap();
    assert!(c.straight_line().is_some() && plant.on_symbols().is_some(), "the closed loop must trace");
    let eq = c.equilibrium_state().to_vec();
    let mut rng = Rng::new(77);
    // starts around the rest point: links up to 0.4 rad off, motors at the balance
    let x0s: Vec<Vec<f64>> = (0..3 * LANES + 5)
        .map(|_| {
            let mut x = eq.clone();
            for (xi, d) in x.iter_mut().zip(rng.vec(&[0.4, 0.4, 0.4])) {
                *xi += d;
            }
            x
        })
        .collect();
    let surface = c.singular_surface().expect("couplings");
    for group in x0s.chunks_exact(LANES) {
        let x: Vec<Batch> = (0..eq.len()).map(|i| Lanes(std::array::from_fn(|l| group[l][i]))).collect();
        let lanes = surface.singular_lanes(&x, &Mode::default()).expect("the couplings trace");
        for (l, xl) in group.iter().enumerate() {
            let f = surface.singular(0.0, xl, &Mode::default()).unwrap().value;
            assert_eq!(lanes.0[l].to_bits(), f.to_bits(), "singular value, lane {l}");
        }
    }
    let mut outcomes = std::collections::BTreeSet::new();
    for method in METHODS {
        let base = SimConfig { t_end: 4.0, domain_limit: 1e3, method, ..SimConfig::default() };
        for cfg in [base.clone(), SimConfig { input_limit: Some(300.0), ..base }] {
            assert!(batchable(&*plant, &c, &cfg), "must take the batched path");
            let batched = simulate_many(&*plant, &c, &x0s, 0.0, &cfg);
            for (k, (x0, b)) in x0s.iter().zip(&batched).enumerate() {
                assert_eq!(format!("{b:?}"), scalar(&*plant, &c, x0, &cfg), "{method:?}: sample {k} from {x0:?}");
                outcomes.insert(b.as_ref().map_or("error".to_string(), |r| r.outcome.name().to_string()));
            }
        }
    }
    // the starts must reach more than one outcome, or the monitors went untested
    assert!(outcomes.len() >= 2, "outcomes {outcomes:?}");
}

/// A family of 3-link vertical arms (gravity varied, each with its own
/// `triangular-backstepping` and rest point): the law traces with each plant
/// (`Controller::on_symbols`), the singular surface (the couplings of (20)) is
/// monitored lane by lane, and each sample equals its scalar run bit for bit.
#[test]
fn triangular_family_batch_equals_scalar() {
    use nrfl_controllers::backstepping::triangular::{PlantCascade, TriangularBackstepping};
    use nrfl_sim::batch::{Sample, same_family, simulate_family};
    let mut rng = Rng::new(78);
    let models: Vec<(Box<dyn Plant>, Box<dyn Controller>)> = (0..2 * LANES + 3)
        .map(|_| {
            let plant = nrfl_tests::flexjoint3_scenario_plant(9.81 * (0.5 + 0.5 * rng.uniform().abs()));
            let form = PlantCascade::new(&*plant, "triangular-backstepping").unwrap();
            let c = TriangularBackstepping::new(form, vec![1.0; 12], true).unwrap().with_bandwidth(Some(1.25), 3.5).unwrap();
            (plant, Box::new(c) as Box<dyn Controller>)
        })
        .collect();
    // links off the rest point by up to 0.02 rad (the run goes on) or 0.4 rad (it leaves the domain)
    let x0s: Vec<Vec<f64>> = models
        .iter()
        .enumerate()
        .map(|(k, (_, c))| {
            let mut x = c.equilibrium().unwrap();
            let size = if k % 2 == 0 { 0.02 } else { 0.4 };
            for (xi, d) in x.iter_mut().zip(rng.vec(&[size; 3])) {
                *xi += d;
            }
            x
        })
        .collect();
    let cfg = SimConfig { t_end: 4.0, domain_limit: 1e3, ..SimConfig::default() };
    assert!(models[0].1.on_symbols().is_some() && models[0].1.singular_surface().is_some());
    assert!(same_family((&*models[0].0, &*models[0].1), (&*models[1].0, &*models[1].1), &cfg));
    let mut outcomes = std::collections::BTreeSet::new();
    for method in METHODS {
        let cfg = SimConfig { method, ..cfg.clone() };
        let samples: Vec<Sample> = models.iter().zip(&x0s).map(|((p, c), x0)| Sample { plant: &**p, controller: &**c, x0 }).collect();
        for (k, (s, b)) in samples.iter().zip(simulate_family(&samples, 0.0, &cfg)).enumerate() {
            assert_eq!(format!("{b:?}"), scalar(s.plant, s.controller, s.x0, &cfg), "{method:?}: sample {k}");
            outcomes.insert(b.map_or("error".to_string(), |r| r.outcome.name().to_string()));
        }
    }
    assert!(outcomes.len() >= 2, "outcomes {outcomes:?}");
}

/// `cascade-linearizing` on the 2-link robot: its whole law is a tape of
/// [state, gains] (the map to the cascade is a reordering), so a sweep over
/// starts runs law and plant as one closed-loop tape: every sample as its
/// scalar run, bit for bit.
#[test]
fn cascade_linearizing_closed_loop_batch_equals_scalar() {
    use nrfl_controllers::linearizing::cascade::CascadeLinearizing;
    let plant = nrfl_models::FlexJoint2::default();
    let c = CascadeLinearizing::all_poles_at(plant.clone(), 4.0).unwrap();
    assert!(c.straight_line().is_some() && plant.on_symbols().is_some(), "the closed loop must trace");
    let mut rng = Rng::new(78);
    let x0s: Vec<Vec<f64>> = (0..2 * LANES + 3).map(|_| rng.vec(&[0.6, 0.6, 0.6, 0.6, 0.5, 0.5, 0.5, 0.5])).collect();
    let mut outcomes = std::collections::BTreeSet::new();
    for method in METHODS {
        let base = SimConfig { t_end: 3.0, domain_limit: 1e3, method, ..SimConfig::default() };
        for cfg in [base.clone(), SimConfig { input_limit: Some(200.0), ..base }] {
            assert!(batchable(&plant, &c, &cfg), "must take the batched path");
            let batched = simulate_many(&plant, &c, &x0s, 0.0, &cfg);
            for (k, (x0, b)) in x0s.iter().zip(&batched).enumerate() {
                assert_eq!(format!("{b:?}"), scalar(&plant, &c, x0, &cfg), "{method:?}: sample {k} from {x0:?}");
                outcomes.insert(b.as_ref().map_or("error".to_string(), |r| r.outcome.name().to_string()));
            }
        }
    }
    assert!(outcomes.len() >= 2, "outcomes {outcomes:?}");
}

/// The PPR robot under (25) through its normal form (32)-(33): the whole law
/// traces with the plant (the form's maps on symbols), so one-model sweeps and
/// a family of robots with other d3 (the controller's model fixed: the
/// `ppr-mismatch` scenario) run on lanes, with the singular surfaces (the
/// form's cos q3 = 0 and (25)'s x5 = 0) monitored lane by lane. Each sample
/// equals its scalar run bit for bit, over at least two outcomes.
#[test]
fn ppr_through_its_normal_form_batch_equals_scalar() {
    use nrfl_controllers::via_form::on_chained_form_traced;
    use nrfl_models::PprRobot;
    use nrfl_sim::batch::{Sample, same_family, simulate_family};
    use std::sync::Arc;
    let model = PprRobot::default();
    let law = on_chained_form_traced(&model, ChainedLinearizing::all_poles_at(1.0).unwrap(), "chained-linearizing").unwrap();
    assert!(law.on_symbols().is_some() && law.singular_surface().is_some());
    // the closed loop traces (no branch on a value), so the lanes run its tape
    let closed = nrfl_core::trace::trace(&[1.0, 5.5, -1.2, 0.0, -2.2, 0.0], |x| {
        let mut out = vec![<nrfl_core::Sym as nrfl_core::Scalar>::zero(); 8];
        let (u, dx) = out.split_at_mut(2);
        law.on_symbols().unwrap().control(f64::NAN, x, &nrfl_core::Mode::default(), u);
        model.on_symbols().unwrap().xdot(f64::NAN, x, u, dx);
        out
    });
    assert!(closed.is_ok(), "{:?}", closed.err());
    let mut rng = Rng::new(23);
    // around the start of `ppr-in-w.toml`, q = (1, 5.5, -1.28), dq2 = -2.2
    let x0s: Vec<Vec<f64>> = (0..3 * LANES + 3)
        .map(|_| vec![1.0 + 0.5 * rng.uniform(), 5.5 + rng.uniform(), -1.2765617616837088 + 0.3 * rng.uniform(), 0.0, -2.2, 0.0])
        .collect();
    let robots: Vec<Arc<dyn Plant>> =
        (0..x0s.len()).map(|_| Arc::new(PprRobot { d3: 1.0 + 0.02 * rng.uniform(), ..model }) as Arc<dyn Plant>).collect();
    let cfg = SimConfig { t_end: 15.0, rtol: 1e-9, atol: 1e-12, max_steps: 4000, ..SimConfig::default() };
    assert!(same_family((robots[0].as_ref(), law.as_ref()), (robots[1].as_ref(), law.as_ref()), &cfg));
    for method in METHODS {
        let cfg = SimConfig { method, ..cfg.clone() };
        assert!(batchable(&model, law.as_ref(), &cfg), "{method:?}");
        let mut outcomes = std::collections::BTreeSet::new();
        for (k, (x0, b)) in x0s.iter().zip(simulate_many(&model, law.as_ref(), &x0s, 0.0, &cfg)).enumerate() {
            assert_eq!(format!("{b:?}"), scalar(&model, law.as_ref(), x0, &cfg), "{method:?}: one model, sample {k}");
            outcomes.insert(b.map(|r| r.outcome.name().to_string()).unwrap_or_default());
        }
        let samples: Vec<Sample> =
            robots.iter().zip(&x0s).map(|(p, x0)| Sample { plant: p.as_ref(), controller: law.as_ref(), x0 }).collect();
        for (k, (s, b)) in samples.iter().zip(simulate_family(&samples, 0.0, &cfg)).enumerate() {
            assert_eq!(format!("{b:?}"), scalar(s.plant, s.controller, s.x0, &cfg), "{method:?}: family, sample {k}");
            outcomes.insert(b.map(|r| r.outcome.name().to_string()).unwrap_or_default());
        }
        assert!(outcomes.contains("singular") && outcomes.len() >= 2, "{method:?}: {outcomes:?}");
    }
}
