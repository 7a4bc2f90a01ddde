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

use nrfl_controllers::backstepping::design;
use nrfl_controllers::backstepping::flexjoint2::{FlexJoint2Backstepping, step_couplings};
use nrfl_core::{Batch, Jet, LANES, Lanes, Scalar};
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
