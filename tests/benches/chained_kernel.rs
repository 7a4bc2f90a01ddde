//! The sweep benchmark's kernel (issue 4): one trajectory of the chained system
//! (16) under (25), lambda = 1, t in [0, 20], rtol 1e-8, atol 1e-10, from the
//! benchmark box, for DOPRI5 and DOP853; and the closed-loop right-hand side alone.
//!
//!     cargo bench -p nrfl-tests --bench chained_kernel
//!
//! Compare with the scalar C reference in the same command
//! (`python3 bench/run_chained.py --nrfl target/release/nrfl`, bench/README.md): the machine is noisy.

use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_core::{Control, Dynamics, LANES, Mode};
use nrfl_models::Chained;
use nrfl_sim::{Method, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;

fn main() {
    divan::main();
}

fn starts(n: usize) -> Vec<Vec<f64>> {
    let nominal = [5.5, -2.2, -2.2, 0.0, 1.0, 0.0];
    let mut r = Rng::new(12345);
    (0..n).map(|_| nominal.iter().map(|c| c + 0.05 * r.uniform()).collect()).collect()
}

fn trajectory(method: Method, bencher: divan::Bencher) {
    let plant = Chained::second_order();
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let cfg = SimConfig { method, ..Default::default() }; // t_end 20, rtol 1e-8, atol 1e-10
    let x0 = starts(64);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x0.len();
        let p = SimProblem { plant: &plant, controller: &law, x0: &x0[k], t0: 0.0 };
        let s = simulate(&p, &cfg, &mut |_| {}).unwrap();
        divan::black_box((s.final_state[0], s.max_abs_input))
    });
}

#[divan::bench]
fn trajectory_dopri5(bencher: divan::Bencher) {
    trajectory(Method::Dopri5, bencher);
}

#[divan::bench]
fn trajectory_dop853(bencher: divan::Bencher) {
    trajectory(Method::Dop853, bencher);
}

/// One evaluation of the closed-loop field (the C reference's `rhs`: ~29 ns).
#[divan::bench(sample_size = 1000)]
fn closed_loop_rhs(bencher: divan::Bencher) {
    let plant = Chained::second_order();
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let x0 = starts(64);
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % x0.len();
        let x = divan::black_box(&x0[k]);
        let mut u = [0.0; 2];
        law.control(0.0, x, &Mode::default(), &mut u);
        let mut dx = [0.0; 6];
        plant.xdot(0.0, x, &u, &mut dx);
        divan::black_box(dx)
    });
}

/// A batch of trajectories through the batched path (`nrfl_sim::batch`), per
/// trajectory: compare with `trajectory_dopri5` / `trajectory_dop853` (the
/// same runs one at a time).
fn trajectories_batched(method: Method, bencher: divan::Bencher, n: usize) {
    let plant = Chained::second_order();
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let cfg = SimConfig { method, ..Default::default() };
    assert!(nrfl_sim::batch::batchable(&plant, &law, &cfg));
    let x0 = starts(n);
    bencher.counter(divan::counter::ItemsCount::new(n)).bench_local(|| {
        let r = nrfl_sim::batch::simulate_many(&plant, &law, &x0, 0.0, &cfg);
        divan::black_box(r.len())
    });
}

#[divan::bench(args = [64])]
fn trajectories_batched_dopri5(bencher: divan::Bencher, n: usize) {
    trajectories_batched(Method::Dopri5, bencher, n);
}

#[divan::bench(args = [64])]
fn trajectories_batched_dop853(bencher: divan::Bencher, n: usize) {
    trajectories_batched(Method::Dop853, bencher, n);
}

/// The closed-loop field on all [`LANES`] lanes at once (per call: divide by
/// LANES for the cost per trajectory and evaluation).
#[divan::bench(sample_size = 1000)]
fn closed_loop_rhs_lanes(bencher: divan::Bencher) {
    use nrfl_core::{Batch, Lanes};
    let plant = Chained::second_order();
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let x0 = starts(64);
    let mut k = 0;
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + LANES) % (x0.len() - LANES);
        let x: [Batch; 6] = std::array::from_fn(|i| Lanes(std::array::from_fn(|l| x0[k + l][i])));
        let x = divan::black_box(x);
        let mut u = [Batch::splat(0.0); 2];
        law.control(f64::NAN, &x, &Mode::default(), &mut u);
        let mut dx = [Batch::splat(0.0); 6];
        plant.xdot(f64::NAN, &x, &u, &mut dx);
        divan::black_box(dx)
    });
}
