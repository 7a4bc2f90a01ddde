//! Taylor-jet workloads on `Jet<f64>` (generic over its coefficients since issue 9)
//! against the frozen pre-generic `f64` jet (`nrfl_tests::jet_f64_baseline`), in
//! the same run: the generic jet must not be slower.
//!
//!     cargo bench -p nrfl-tests --bench jet_kernel
//!
//! - `chain_*`: an order-8 chain of `sin_cos`, products, `exp` and a quotient
//!   (the shape of the flexible-joint robot's $\rho$ along a Picard sweep);
//! - `flexjoint2_*`: the robot's backstepping law $z, v$ at one state (flow series
//!   to order 7 by Picard iteration, then the $\alpha$ recursion);
//! - `flexjoint2_batch`: the same law on `Jet<Batch>`, 8 states per call (items/s
//!   counts states).
//! - `triangular_*`: the generic Theorem 1 law (`triangular-backstepping`) on the
//!   shipped scenarios' plants behind `dyn Plant` (`flexjoint2-triangular` with
//!   `scaled = false`; the 3-link arm of `flexjoint3-triangular`, its bandwidth
//!   design): the torque by jets, the torque with the chain input $v$ from the
//!   tape (the rest, (19) and the partial feedback, `f64` code), and the tape alone.
//! - `linearizing_*`: the linearization paper's controllers, torque by jets and
//!   with the cascade input $u$ from the tape (the partial feedback `f64` code):
//!   `flexjoint3` = `flexjoint-linearizing` on `flexjoint3-linearizing` (its
//!   automatic design), `cascade2` = `cascade-linearizing` on
//!   `flexjoint2-cascade-linearizing` (lambda = 4), `cascade3` = the same on the
//!   3-link arm (lambda = 2).

use nrfl_controllers::backstepping::design;
use nrfl_controllers::backstepping::flexjoint2::{FlexJoint2Backstepping, step_couplings};
use nrfl_controllers::backstepping::triangular::{PlantCascade, Seed002Plant, TriangularBackstepping};
use nrfl_core::{Batch, Control, Controller, Jet, LANES, Lanes, Mode, Scalar};
use nrfl_models::FlexJoint2;
use nrfl_tests::Rng;
use nrfl_tests::jet_f64_baseline::{BaselineJet, flexjoint2_z_and_v};

fn main() {
    divan::main();
}

fn chain<J: Scalar>(x: J) -> J {
    let mut y = x;
    for _ in 0..4 {
        let (s, c) = y.sin_cos();
        y = s * c * 2.0 + y * (c * c + 0.5) - (y * 0.1).exp() / (s * s + 1.0);
    }
    y
}

fn coefficients() -> Vec<[f64; 8]> {
    let mut r = Rng::new(7);
    (0..64).map(|_| std::array::from_fn(|k| if k == 0 { 0.5 + r.uniform() } else { 0.3 * r.uniform() })).collect()
}

#[divan::bench(sample_size = 200)]
fn chain_generic(bencher: divan::Bencher) {
    let c = coefficients();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % c.len();
        divan::black_box(chain(Jet::from_coeffs(divan::black_box(&c[k]))).coeff(7))
    });
}

#[divan::bench(sample_size = 200)]
fn chain_baseline(bencher: divan::Bencher) {
    let c = coefficients();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % c.len();
        divan::black_box(chain(BaselineJet::from_coeffs(divan::black_box(&c[k]))).coeff(7))
    });
}

fn robot() -> (FlexJoint2, FlexJoint2Backstepping, Vec<Vec<f64>>) {
    let plant = FlexJoint2::default();
    let c = FlexJoint2Backstepping::new(&plant, [1.0; 8]).unwrap().with_bandwidth(None, design::DEFAULT_GAMMA).unwrap();
    let mut r = Rng::new(3);
    let x = (0..64).map(|_| r.vec(&[1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0])).collect();
    (plant, c, x)
}

#[divan::bench(sample_size = 100)]
fn flexjoint2_generic(bencher: divan::Bencher) {
    let (_, c, x) = robot();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        divan::black_box(c.z_and_v(divan::black_box(&x[k])))
    });
}

#[divan::bench(sample_size = 100)]
fn flexjoint2_baseline(bencher: divan::Bencher) {
    let (plant, c, x) = robot();
    let s = design::step_scales(&step_couplings(&plant), c.omega());
    let sigma: [f64; 8] = std::array::from_fn(|i| s[i]);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        divan::black_box(flexjoint2_z_and_v(&plant, c.gains(), &sigma, c.omega(), divan::black_box(&x[k])))
    });
}

#[divan::bench(sample_size = 100)]
fn flexjoint2_batch(bencher: divan::Bencher) {
    let (_, c, x) = robot();
    let mut k = 0;
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + LANES) % (x.len() - LANES);
        let xb: [Batch; 8] = std::array::from_fn(|i| Lanes(std::array::from_fn(|l| x[k + l][i])));
        divan::black_box(c.z_and_v_generic(&divan::black_box(xb)))
    });
}

/// The torque law compiled to a tape (`nrfl_controllers::compiled`), one state per call.
#[divan::bench(sample_size = 100)]
fn flexjoint2_tape(bencher: divan::Bencher) {
    let (_, c, x) = robot();
    let law = c.compiled().expect("the step law traces").clone();
    let mut k = 0;
    let mut u = [0.0; 2];
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        law.eval(divan::black_box(&x[k]), &mut u);
        divan::black_box(u)
    });
}

/// The compiled law on lanes, 8 states per call (items/s counts states).
#[divan::bench(sample_size = 100)]
fn flexjoint2_tape_batch(bencher: divan::Bencher) {
    let (_, c, x) = robot();
    let law = c.compiled().expect("the step law traces").clone();
    let mut k = 0;
    let mut u = [Batch::splat(0.0); 2];
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + LANES) % (x.len() - LANES);
        let xb: [Batch; 8] = std::array::from_fn(|i| Lanes(std::array::from_fn(|l| x[k + l][i])));
        law.eval_lanes(&divan::black_box(xb), &mut u);
        divan::black_box(u)
    });
}

/// 16 trajectories (t in [0, 1], the section 4 start's size) through the sweep's
/// integrator, batched on lanes and one at a time (`--no-batch`).
#[divan::bench(args = [true, false], sample_size = 5, sample_count = 10)]
fn flexjoint2_trajectories(bencher: divan::Bencher, batched: bool) {
    use nrfl_sim::SimConfig;
    let (plant, c, x) = robot();
    let eq = c.equilibrium();
    let x0s: Vec<Vec<f64>> = x[..16].iter().map(|s| s.iter().zip(&eq).map(|(d, e)| e + 0.3 * d).collect()).collect();
    let cfg = SimConfig { t_end: 1.0, domain_limit: 1e3, ..SimConfig::default() };
    bencher.counter(divan::counter::ItemsCount::new(x0s.len())).bench_local(|| {
        if batched {
            divan::black_box(nrfl_sim::batch::simulate_many(&plant, &c, &x0s, 0.0, &cfg));
        } else {
            for x0 in &x0s {
                let p = nrfl_sim::SimProblem { plant: &plant, controller: &c, x0, t0: 0.0 };
                divan::black_box(nrfl_sim::simulate(&p, &cfg, &mut |_| {}).ok());
            }
        }
    });
}

fn triangular(plant: &str) -> (TriangularBackstepping<PlantCascade>, Vec<Vec<f64>>) {
    let (p, c, amp): (Box<dyn nrfl_core::Plant>, _, f64) = match plant {
        "flexjoint2" => (Box::new(FlexJoint2::default()), None, 0.5),
        _ => (nrfl_tests::flexjoint3_scenario_plant(9.81), Some(design::DEFAULT_GAMMA), 0.05),
    };
    let pc = PlantCascade::new(&*p, "triangular-backstepping").unwrap();
    let ns = p.n_states();
    let c = match c {
        None => TriangularBackstepping::new(pc, vec![4.0; ns], false).unwrap(),
        Some(gamma) => TriangularBackstepping::new(pc, vec![1.0; ns], true).unwrap().with_bandwidth(None, gamma).unwrap(),
    };
    let mut r = Rng::new(5);
    let xe = c.equilibrium_state().to_vec();
    let x = (0..64).map(|_| xe.iter().zip(r.vec(&vec![amp; ns])).map(|(e, d)| e + d).collect()).collect();
    (c, x)
}

/// The triangular law's torque by jets (the definition), one state per call.
#[divan::bench(args = ["flexjoint2", "flexjoint3"], sample_size = 20)]
fn triangular_jets(bencher: divan::Bencher, plant: &str) {
    let (c, x) = triangular(plant);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        let s = divan::black_box(&x[k]);
        divan::black_box(c.inputs_for_v(s, c.v_by_jets(s)).1)
    });
}

/// The triangular law's torque as the controller computes it: $v$ from the tape.
#[divan::bench(args = ["flexjoint2", "flexjoint3"], sample_size = 100)]
fn triangular_tape(bencher: divan::Bencher, plant: &str) {
    let (c, x) = triangular(plant);
    let mut u = vec![0.0; c.n_inputs()];
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        Control::<f64>::control(&c, 0.0, divan::black_box(&x[k]), &Mode::default(), &mut u);
        divan::black_box(&u);
    });
}

/// The traced chain input $v$ alone (from the cascade state).
#[divan::bench(args = ["flexjoint2", "flexjoint3"], sample_size = 100)]
fn triangular_v_tape(bencher: divan::Bencher, plant: &str) {
    let (c, x) = triangular(plant);
    let law = c.compiled().expect("the flexible-joint plants trace").clone();
    let w: Vec<Vec<f64>> = x.iter().map(|s| c.cascade_state(s)).collect();
    let mut v = [0.0];
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % w.len();
        law.eval(divan::black_box(&w[k]), &mut v);
        divan::black_box(v)
    });
}

enum Linearizing {
    FlexJoint(nrfl_controllers::linearizing::flexjoint::FlexJointLinearizing),
    Cascade(nrfl_controllers::linearizing::cascade::CascadeLinearizing<PlantCascade>),
}

impl Linearizing {
    fn new(which: &str) -> (Self, Vec<Vec<f64>>) {
        use nrfl_controllers::linearizing::cascade::CascadeLinearizing;
        let arm3 = nrfl_tests::flexjoint3_scenario_plant(0.0);
        let c = match which {
            "flexjoint3" => Linearizing::FlexJoint(
                nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec::default().build_with_design(&*arm3).unwrap().0,
            ),
            "cascade2" => Linearizing::Cascade(
                CascadeLinearizing::all_poles_at(PlantCascade::new(&FlexJoint2::default(), "c").unwrap(), 4.0).unwrap(),
            ),
            _ => Linearizing::Cascade(CascadeLinearizing::all_poles_at(PlantCascade::new(&*arm3, "c").unwrap(), 2.0).unwrap()),
        };
        let ns = c.controller().n_states();
        let mut r = Rng::new(7);
        (c, (0..64).map(|_| r.vec(&vec![0.3; ns])).collect())
    }

    fn controller(&self) -> &dyn Controller {
        match self {
            Linearizing::FlexJoint(c) => c,
            Linearizing::Cascade(c) => c,
        }
    }

    /// The torque by the jet code.
    fn by_jets(&self, x: &[f64], tau: &mut [f64]) {
        let n = tau.len();
        let mut u = vec![0.0; n];
        match self {
            Linearizing::FlexJoint(c) => {
                c.cascade_input(x, &mut u);
                let pf = nrfl_core::mechanics::partial_feedback::<f64, nrfl_models::FlexJoint>(c.plant(), &x[..2 * n], &x[2 * n..]);
                pf.unwrap().torque(&u, tau);
            }
            Linearizing::Cascade(c) => {
                let mut w = vec![0.0; 4 * n];
                c.plant().to_cascade(x, &mut w);
                c.cascade_input(&w, &mut u);
                c.plant().plant_input(x, &u, tau);
            }
        }
    }
}

/// The linearizing torque by jets (the definition), one state per call.
#[divan::bench(args = ["flexjoint3", "cascade2", "cascade3"], sample_size = 20)]
fn linearizing_jets(bencher: divan::Bencher, which: &str) {
    let (c, x) = Linearizing::new(which);
    let mut tau = vec![0.0; c.controller().n_inputs()];
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        c.by_jets(divan::black_box(&x[k]), &mut tau);
        divan::black_box(&tau);
    });
}

/// The linearizing torque as the controller computes it: $u$ from the tape.
#[divan::bench(args = ["flexjoint3", "cascade2", "cascade3"], sample_size = 100)]
fn linearizing_tape(bencher: divan::Bencher, which: &str) {
    let (c, x) = Linearizing::new(which);
    let mut tau = vec![0.0; c.controller().n_inputs()];
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x.len();
        Control::<f64>::control(c.controller(), 0.0, divan::black_box(&x[k]), &Mode::default(), &mut tau);
        divan::black_box(&tau);
    });
}

/// Building a controller (the trace included, once per build).
#[divan::bench(args = ["triangular3", "flexjoint3", "cascade3"], sample_size = 1, sample_count = 10)]
fn build_with_trace(bencher: divan::Bencher, which: &str) {
    bencher.bench_local(|| match which {
        "triangular3" => drop(divan::black_box(triangular("flexjoint3"))),
        w => drop(divan::black_box(Linearizing::new(w))),
    });
}

/// The traced chain input on lanes, 8 states per call (items/s counts states;
/// not used by the sweep, whose torque map from $v$ is `f64` code).
#[divan::bench(args = ["flexjoint2", "flexjoint3"], sample_size = 100)]
fn triangular_v_tape_lanes(bencher: divan::Bencher, plant: &str) {
    let (c, x) = triangular(plant);
    let law = c.compiled().expect("the flexible-joint plants trace").clone();
    let w: Vec<Vec<f64>> = x.iter().map(|s| c.cascade_state(s)).collect();
    let ns = w[0].len();
    let mut v = [Batch::splat(0.0)];
    let mut k = 0;
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + LANES) % (w.len() - LANES);
        let wb: Vec<Batch> = (0..ns).map(|i| Lanes(std::array::from_fn(|l| w[k + l][i]))).collect();
        law.eval_lanes(&divan::black_box(wb), &mut v);
        divan::black_box(v)
    });
}
