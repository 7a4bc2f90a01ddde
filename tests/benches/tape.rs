//! The tracing tape of `nrfl_core::trace` against direct evaluation (issue 9):
//! one generic function of the state evaluated directly on `f64`, on the tape
//! on `f64`, and on the tape on `Batch` (8 lanes per call: divide by 8 for the
//! cost per evaluation), plus direct evaluation on `Batch` for reference.
//!
//!     cargo bench -p nrfl-tests --bench tape
//!
//! Two workloads of the shape of the backstepping law (8 inputs, 2 outputs,
//! `sin_cos`, Taylor recurrences): `series`, the Taylor coefficients of a chain
//! of four pendula to order 7 by the recurrences (~950 operations, no
//! redundancy beyond the recomputed low orders: mostly the tape's interpretive
//! overhead), and `picard`, the same coefficients by 8 Picard sweeps over whole
//! series, as the law computes its jets (~9900 operations, of which the tape
//! keeps the same ~570 instructions: hash-consing merges the recomputed
//! coefficients). Also the tape without its scheduling and fusion, the tape
//! on lanes interpreted against its machine code (the default where the CPU
//! has AVX), and the cost of tracing and compiling.

use nrfl_core::trace::{Sym, Tape, TapeOptions, trace_with};
use nrfl_core::{Batch, LANES, Lanes, Scalar};
use nrfl_tests::Rng;

fn main() {
    divan::main();
}

const N: usize = 4;
const K: usize = 8;

/// Taylor coefficients $x_0..x_{K-1}$ of the flow of a chain of $N$ pendula,
/// $\ddot q_i = -\sin q_i + \kappa(q_{i-1} - 2q_i + q_{i+1}) - d\,\dot q_i\cos q_i$,
/// by the recurrences for products and for $\sin$/$\cos$ of a series, or by
/// `picard` sweeps over whole series; a copy of the test function of
/// `nrfl_core::trace` (which is private to the crate's tests).
fn pendula<S: Scalar>(x: &[S], picard: usize) -> [S; 2] {
    let (kappa, damp) = (0.7, 0.3);
    let z = S::zero();
    let mut q = [[z; K]; N];
    let mut p = [[z; K]; N];
    for i in 0..N {
        q[i][0] = x[i];
        p[i][0] = x[N + i];
    }
    let field = |q: &[[S; K]; N], p: &[[S; K]; N], upto: usize, fq: &mut [[S; K]; N], fp: &mut [[S; K]; N]| {
        for i in 0..N {
            let (mut s, mut c) = ([z; K], [z; K]);
            (s[0], c[0]) = q[i][0].sin_cos();
            for k in 1..upto {
                let (mut as_, mut ac) = (q[i][1] * c[k - 1], q[i][1] * s[k - 1]);
                for j in 2..=k {
                    as_ += q[i][j] * (j as f64) * c[k - j];
                    ac += q[i][j] * (j as f64) * s[k - j];
                }
                s[k] = as_ / k as f64;
                c[k] = -ac / k as f64;
            }
            for k in 0..upto {
                let mut pc = p[i][0] * c[k];
                for j in 1..=k {
                    pc += p[i][j] * c[k - j];
                }
                let left = if i > 0 { q[i - 1][k] } else { z };
                let right = if i + 1 < N { q[i + 1][k] } else { z };
                fq[i][k] = p[i][k];
                fp[i][k] = -s[k] + (left - q[i][k] * 2.0 + right) * kappa - pc * damp;
            }
        }
    };
    let (mut fq, mut fp) = ([[z; K]; N], [[z; K]; N]);
    if picard == 0 {
        for k in 0..K - 1 {
            field(&q, &p, k + 1, &mut fq, &mut fp);
            for i in 0..N {
                q[i][k + 1] = fq[i][k] / (k + 1) as f64;
                p[i][k + 1] = fp[i][k] / (k + 1) as f64;
            }
        }
    } else {
        for _ in 0..picard {
            field(&q, &p, K, &mut fq, &mut fp);
            for i in 0..N {
                for k in 0..K - 1 {
                    q[i][k + 1] = fq[i][k] / (k + 1) as f64;
                    p[i][k + 1] = fp[i][k] / (k + 1) as f64;
                }
            }
        }
    }
    let mut u = z;
    for i in 0..N {
        for k in 0..K {
            u += q[i][k] * (1.0 / (1 + i + k) as f64) - p[i][k] * (0.5 / (2 + i * k) as f64);
        }
    }
    [u, (u * u + 1.0).sqrt() * q[0][K - 1] + p[N - 1][K - 1].sin()]
}

const SERIES: usize = 0;
const PICARD: usize = 8;

fn points() -> Vec<[f64; 8]> {
    let mut r = Rng::new(7);
    (0..64).map(|_| std::array::from_fn(|_| r.uniform())).collect()
}

fn tape(picard: usize) -> Tape {
    tape_with(picard, TapeOptions::default())
}

fn tape_with(picard: usize, options: TapeOptions) -> Tape {
    let t = trace_with(&[0.1; 8], options, |x| pendula::<Sym>(x, picard)).unwrap();
    // the tape is the direct code: check before timing it
    for x in points() {
        assert_eq!(t.eval_f64(&x).unwrap(), pendula::<f64>(&x, picard));
    }
    eprintln!("picard = {picard}, {options:?}:\n{}", t.stats());
    t
}

fn direct_f64(bencher: divan::Bencher, picard: usize) {
    let xs = points();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % xs.len();
        pendula::<f64>(divan::black_box(&xs[k]), picard)
    });
}

fn tape_f64(bencher: divan::Bencher, picard: usize) {
    tape_f64_with(bencher, tape(picard));
}

fn tape_f64_with(bencher: divan::Bencher, t: Tape) {
    let xs = points();
    let mut s = t.scratch::<f64>();
    let mut k = 0;
    bencher.bench_local(|| {
        k = (k + 1) % xs.len();
        let mut out = [0.0; 2];
        t.eval(divan::black_box(&xs[k]), &mut out, &mut s).unwrap();
        out
    });
}

fn batches() -> Vec<[Batch; 8]> {
    let xs = points();
    xs.chunks(LANES).map(|c| std::array::from_fn(|i| Lanes(std::array::from_fn(|l| c[l][i])))).collect()
}

/// The tape on lanes: as machine code where the CPU has AVX (the default), or `interpreted`.
fn tape_batch(bencher: divan::Bencher, picard: usize, interpreted: bool) {
    let (t, xs) = (tape(picard), batches());
    let mut s = t.scratch::<Batch>();
    let mut k = 0;
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + 1) % xs.len();
        let mut out = [Batch::zero(); 2];
        let x = divan::black_box(&xs[k]);
        if interpreted { t.eval_interpreted(x, &mut out, &mut s) } else { t.eval(x, &mut out, &mut s) }.unwrap();
        out
    });
}

fn direct_batch(bencher: divan::Bencher, picard: usize) {
    let xs = batches();
    let mut k = 0;
    bencher.counter(divan::counter::ItemsCount::new(LANES)).bench_local(|| {
        k = (k + 1) % xs.len();
        pendula::<Batch>(divan::black_box(&xs[k]), picard)
    });
}

#[divan::bench]
fn series_direct_f64(b: divan::Bencher) {
    direct_f64(b, SERIES);
}
#[divan::bench]
fn series_tape_f64(b: divan::Bencher) {
    tape_f64(b, SERIES);
}
/// The tape without its two measured optimizations: instructions in the order
/// built (the dispatch branch mispredicts) and products not fused into sums.
#[divan::bench]
fn series_tape_f64_unscheduled_unfused(b: divan::Bencher) {
    tape_f64_with(b, tape_with(SERIES, TapeOptions { group_runs: false, fuse_mul_add: false }));
}
#[divan::bench]
fn series_tape_f64_unfused(b: divan::Bencher) {
    tape_f64_with(b, tape_with(SERIES, TapeOptions { group_runs: true, fuse_mul_add: false }));
}
#[divan::bench]
fn series_tape_batch(b: divan::Bencher) {
    tape_batch(b, SERIES, false);
}
#[divan::bench]
fn series_direct_batch(b: divan::Bencher) {
    direct_batch(b, SERIES);
}
#[divan::bench]
fn picard_direct_f64(b: divan::Bencher) {
    direct_f64(b, PICARD);
}
#[divan::bench]
fn picard_tape_f64(b: divan::Bencher) {
    tape_f64(b, PICARD);
}
#[divan::bench]
fn picard_tape_batch(b: divan::Bencher) {
    tape_batch(b, PICARD, false);
}
#[divan::bench]
fn picard_tape_batch_interpreted(b: divan::Bencher) {
    tape_batch(b, PICARD, true);
}
#[divan::bench]
fn series_tape_batch_interpreted(b: divan::Bencher) {
    tape_batch(b, SERIES, true);
}
#[divan::bench]
fn picard_direct_batch(b: divan::Bencher) {
    direct_batch(b, PICARD);
}

/// Tracing and compiling the Picard workload once (the one-time cost a sweep pays per controller).
#[divan::bench(sample_count = 20)]
fn picard_trace_and_compile() -> Tape {
    trace_with(&[0.1; 8], TapeOptions::default(), |x| pendula::<Sym>(x, PICARD)).unwrap()
}
