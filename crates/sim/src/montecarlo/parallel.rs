//! Monte Carlo sweeps: many independent runs, in parallel, delivered in index
//! order so outputs are identical for any thread count, and can be streamed to
//! disk with constant memory.

use std::ops::Range;

/// Runs `f(i)` for every `i` in `indices` on `pool`, `chunk` samples at a time,
/// and hands the results to `sink` strictly in index order. Memory holds two
/// chunks of results (one being written while the next is computed); a `sink`
/// error stops the sweep once the chunk in flight is done.
pub fn run_ordered<R, E, F, S>(indices: Range<u64>, chunk: u64, pool: &rayon::ThreadPool, f: F, sink: S) -> Result<(), E>
where
    R: Send,
    F: Fn(u64) -> R + Sync + Send,
    S: FnMut(u64, R) -> Result<(), E>,
{
    run_ordered_batches(indices, chunk, 1, pool, |r: Range<u64>| r.map(&f).collect(), sink)
}

/// Like [`run_ordered`], but `f` runs a whole batch of consecutive indices (at
/// most `batch`) and returns their results in order: a batched integrator
/// takes several samples at once. Batches of a chunk run in parallel.
pub fn run_ordered_batches<R, E, F, S>(
    indices: Range<u64>,
    chunk: u64,
    batch: u64,
    pool: &rayon::ThreadPool,
    f: F,
    mut sink: S,
) -> Result<(), E>
where
    R: Send,
    F: Fn(Range<u64>) -> Vec<R> + Sync + Send,
    S: FnMut(u64, R) -> Result<(), E>,
{
    use rayon::prelude::*;
    let chunk = chunk.max(1);
    let batch = batch.clamp(1, chunk);
    let run_chunk = |start: u64, end: u64| -> Vec<Vec<R>> {
        let n_batches = (end - start).div_ceil(batch);
        pool.install(|| {
            (0..n_batches)
                .into_par_iter()
                .map(|b| {
                    let lo = start + b * batch;
                    f(lo..(lo + batch).min(end))
                })
                .collect()
        })
    };
    // Pipelined: while the pool computes chunk k + 1, this thread hands chunk k
    // to the sink (formatting and writing rows), so the workers never wait on I/O.
    let mut start = indices.start;
    let mut ready: Option<(u64, Vec<Vec<R>>)> = None;
    loop {
        let end = (start + chunk).min(indices.end);
        let (next, sunk) = std::thread::scope(|scope| {
            let worker = (start < end).then(|| scope.spawn(|| run_chunk(start, end)));
            let sunk = match ready.take() {
                Some((at, results)) => results.into_iter().flatten().enumerate().try_for_each(|(k, r)| sink(at + k as u64, r)),
                None => Ok(()),
            };
            let next = worker.map(|w| w.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
            (next, sunk)
        });
        sunk?;
        match next {
            Some(results) => ready = Some((start, results)),
            None => return Ok(()),
        }
        start = end;
    }
}

/// The Wilson score interval for a binomial proportion $k/n$ at normal quantile
/// $z$ (1.959964 for 95 %):
/// $$\frac{\hat p + \frac{z^2}{2n} \pm z\sqrt{\frac{\hat p(1-\hat p)}{n} + \frac{z^2}{4n^2}}}{1 + \frac{z^2}{n}}.$$
pub fn wilson_interval(k: u64, n: u64, z: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let n_f = n as f64;
    let p = k as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denom;
    let half = z * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The 95 % normal quantile.
pub const Z95: f64 = 1.959_963_984_540_054;

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the textbook case (Wilson 1927; Newcombe 1998, Table I): 81/263 gives
    /// [0.2553, 0.3662]; 0/10 gives [0, 0.2775]; 10/10 gives [0.7225, 1].
    #[test]
    fn wilson_interval_matches_published_values() {
        let (lo, hi) = wilson_interval(81, 263, Z95);
        assert!((lo - 0.2553).abs() < 5e-5 && (hi - 0.3662).abs() < 5e-5, "{lo} {hi}");
        let (lo, hi) = wilson_interval(0, 10, Z95);
        assert!(lo.abs() < 1e-12 && (hi - 0.2775).abs() < 5e-5, "{lo} {hi}");
        let (lo, hi) = wilson_interval(10, 10, Z95);
        assert!((lo - 0.7225).abs() < 5e-5 && (hi - 1.0).abs() < 1e-12, "{lo} {hi}");
    }

    #[test]
    fn results_arrive_in_order_for_any_thread_count() {
        let mut outs = Vec::new();
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut got = Vec::new();
            run_ordered::<_, (), _, _>(
                5..1005,
                64,
                &pool,
                |i| i * i % 97,
                |i, r| {
                    got.push((i, r));
                    Ok(())
                },
            )
            .unwrap();
            assert!(got.windows(2).all(|w| w[0].0 + 1 == w[1].0));
            outs.push(got);
        }
        assert!(outs[0] == outs[1] && outs[1] == outs[2]);
    }
}
