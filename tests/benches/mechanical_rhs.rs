//! One right-hand side of the mechanical plants (issue 9): the backstepping
//! paper's robot `flexjoint2`, the 3-link arm of the `flexjoint3-*` scenarios
//! (`flexjoint` type; `nrfl_tests::planar_arm(3, 0.0)` is that scenario's
//! plant) and the PPR robot, on `f64` and per lane on `Batch`.
//!
//!     cargo bench -p nrfl-tests --bench mechanical_rhs
//!
//! `*_f64` is the plant's field now ($LDL^T$, motor-first blocks for the
//! flexible joints, no heap); `*_f64_lu` is the field as `lagrangian_xdot`
//! computed it before (assembled $M$, $B$, $N$ in fresh `Vec`s, pivoting LU),
//! from the same plant terms; `*_whole_ldlt` assembles $M$ and solves
//! by the generic $LDL^T$ (the trait's default `solve_mass`), to separate
//! the solver from the block structure; `*_lanes` is one call on all
//! [`LANES`] lanes (divan's items/s counts lanes: time per lane = time / LANES).
//! Compare within one command: the machine is noisy.

use nrfl_core::linalg::{solve_in_place, solve_spd_in_place};
use nrfl_core::mechanics::MechanicsOf;
use nrfl_core::{Batch, Dynamics, LANES, Lanes, Plant, Scalar};
use nrfl_models::{FlexJoint, FlexJoint2, PprRobot};
use nrfl_tests::Rng;

fn main() {
    divan::main();
}

/// 64 states (angles in [-1, 1] rad, velocities in [-2, 2] rad/s) and inputs.
fn states(plant: &dyn Plant) -> Vec<(Vec<f64>, Vec<f64>)> {
    let (ns, nu) = (plant.n_states(), plant.n_inputs());
    let mut r = Rng::new(9);
    (0..64).map(|_| ((0..ns).map(|i| if i < ns / 2 { 1.0 } else { 2.0 } * r.uniform()).collect(), r.vec(&vec![10.0; nu]))).collect()
}

/// The field as the old `lagrangian_xdot` computed it: fresh `Vec`s for $M$,
/// $B$, $N$, then $M^{-1}(Bu - N)$ by the pivoting LU.
fn lu_xdot<P: MechanicsOf<f64>>(p: &P, x: &[f64], u: &[f64], out: &mut [f64]) {
    let (n, m) = (p.n_q(), p.n_u());
    let (q, qd) = x.split_at(n);
    out[..n].copy_from_slice(qd);
    let mut mass = vec![0.0; n * n];
    let mut b = vec![0.0; n * m];
    let mut bias = vec![0.0; n];
    p.mass_matrix(q, &mut mass);
    p.input_map(q, &mut b);
    p.bias(q, qd, &mut bias);
    for i in 0..n {
        let mut s = 0.0;
        for j in 0..m {
            s += b[i * m + j] * u[j];
        }
        out[n + i] = s - bias[i];
    }
    if !solve_in_place(&mut mass, &mut out[n..2 * n]) {
        out[n..2 * n].fill(f64::NAN);
    }
}

/// The same terms, $M$ solved by the generic $LDL^T$ of the assembled matrix
/// (stack arrays; the trait's default `solve_mass`), on any scalar.
fn whole_ldlt_xdot<S: Scalar, P: MechanicsOf<S>>(p: &P, x: &[S], u: &[S], out: &mut [S]) {
    let (n, m) = (p.n_q(), p.n_u());
    let (q, qd) = x.split_at(n);
    out[..n].copy_from_slice(qd);
    let (mut mass, mut b, mut bias) = ([S::zero(); 36], [S::zero(); 18], [S::zero(); 6]);
    p.mass_matrix(q, &mut mass[..n * n]);
    p.input_map(q, &mut b[..n * m]);
    p.bias(q, qd, &mut bias[..n]);
    for i in 0..n {
        let mut s = S::zero();
        for j in 0..m {
            s += b[i * m + j] * u[j];
        }
        out[n + i] = s - bias[i];
    }
    solve_spd_in_place(&mut mass[..n * n], &mut out[n..2 * n], 1);
}

fn bench_f64(bencher: divan::Bencher, plant: &dyn Plant, f: impl Fn(&[f64], &[f64], &mut [f64])) {
    let xs = states(plant);
    let ns = plant.n_states();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % xs.len();
        let (x, u) = divan::black_box(&xs[k]);
        let mut dx = [0.0; 16];
        f(x, u, &mut dx[..ns]);
        divan::black_box(dx);
    });
}

fn bench_lanes(bencher: divan::Bencher, plant: &dyn Plant, lanes: &dyn Dynamics<Batch>) {
    let xs = states(plant);
    let (ns, nu) = (plant.n_states(), plant.n_inputs());
    // the lane inputs, gathered outside the timed loop
    let batches: Vec<([Batch; 16], [Batch; 4])> = (0..xs.len() / LANES)
        .map(|b| {
            let at = |l: usize| &xs[b * LANES + l];
            (
                std::array::from_fn(|i| Lanes(std::array::from_fn(|l| at(l).0.get(i).copied().unwrap_or(0.0)))),
                std::array::from_fn(|i| Lanes(std::array::from_fn(|l| at(l).1.get(i).copied().unwrap_or(0.0)))),
            )
        })
        .collect();
    let mut k = 0;
    let mut dx = [Batch::splat(0.0); 16];
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + 1) % batches.len();
        let (x, u) = divan::black_box(&batches[k]);
        lanes.xdot(f64::NAN, &x[..ns], &u[..nu], &mut dx[..ns]);
        divan::black_box(&dx);
    });
}

fn three_link() -> FlexJoint {
    nrfl_tests::planar_arm(3, 0.0)
}

#[divan::bench(sample_size = 1000)]
fn flexjoint2_f64(bencher: divan::Bencher) {
    let p = FlexJoint2::default();
    bench_f64(bencher, &p, |x, u, o| p.xdot(0.0, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint2_f64_lu(bencher: divan::Bencher) {
    let p = FlexJoint2::default();
    bench_f64(bencher, &p, |x, u, o| lu_xdot(&p, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint2_f64_whole_ldlt(bencher: divan::Bencher) {
    let p = FlexJoint2::default();
    bench_f64(bencher, &p, |x, u, o| whole_ldlt_xdot::<f64, _>(&p, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint2_lanes(bencher: divan::Bencher) {
    let p = FlexJoint2::default();
    bench_lanes(bencher, &p, p.on_lanes().unwrap());
}

#[divan::bench(sample_size = 1000)]
fn flexjoint3_f64(bencher: divan::Bencher) {
    let p = three_link();
    bench_f64(bencher, &p, |x, u, o| p.xdot(0.0, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint3_f64_lu(bencher: divan::Bencher) {
    let p = three_link();
    bench_f64(bencher, &p, |x, u, o| lu_xdot(&p, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint3_f64_whole_ldlt(bencher: divan::Bencher) {
    let p = three_link();
    bench_f64(bencher, &p, |x, u, o| whole_ldlt_xdot::<f64, _>(&p, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint3_lanes(bencher: divan::Bencher) {
    let p = three_link();
    bench_lanes(bencher, &p, p.on_lanes().unwrap());
}

#[divan::bench(sample_size = 1000)]
fn ppr_f64(bencher: divan::Bencher) {
    let p = PprRobot::default();
    bench_f64(bencher, &p, |x, u, o| p.xdot(0.0, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn ppr_f64_lu(bencher: divan::Bencher) {
    let p = PprRobot::default();
    bench_f64(bencher, &p, |x, u, o| lu_xdot(&p, x, u, o));
}

#[divan::bench(sample_size = 1000)]
fn ppr_lanes(bencher: divan::Bencher) {
    let p = PprRobot::default();
    bench_lanes(bencher, &p, p.on_lanes().unwrap());
}

/// A field on lanes from a closure (the whole-matrix $LDL^T$ variants).
struct LaneField<F>(F);
impl<F: Fn(&[Batch], &[Batch], &mut [Batch])> Dynamics<Batch> for LaneField<F> {
    fn xdot(&self, _t: f64, x: &[Batch], u: &[Batch], out: &mut [Batch]) {
        (self.0)(x, u, out)
    }
}

#[divan::bench(sample_size = 1000)]
fn flexjoint2_lanes_whole_ldlt(bencher: divan::Bencher) {
    let p = FlexJoint2::default();
    bench_lanes(bencher, &p, &LaneField(|x: &[Batch], u: &[Batch], o: &mut [Batch]| whole_ldlt_xdot(&p, x, u, o)));
}

#[divan::bench(sample_size = 1000)]
fn flexjoint3_lanes_whole_ldlt(bencher: divan::Bencher) {
    let p = three_link();
    bench_lanes(bencher, &p, &LaneField(|x: &[Batch], u: &[Batch], o: &mut [Batch]| whole_ldlt_xdot(&p, x, u, o)));
}
