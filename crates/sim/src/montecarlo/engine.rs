//! [`MonteCarlo`]: a factory, a space and the parallel, ordered runner.

use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use super::SweepError;
use super::case::{Case, CaseFactory};
use super::parallel::run_ordered_batches;
use super::row::{self, Row};
use super::space::Space;
use super::summary::{Summary, SummaryBuilder};
use crate::run::{SimProblem, check_problem, simulate};
use crate::sampling::UnitCube;

/// Most samples per parallel task: enough to keep the 8 SIMD lanes of a
/// batched run full and the per-task overhead small ([`task_size`]).
const TASK: u64 = 64;

/// Samples per parallel task for `len` samples on `threads` threads: about four
/// tasks per thread (so a slow robot sweep of 16 or 64 starts still uses every
/// core; a fixed 64 ran such sweeps on one), a multiple of
/// [`nrfl_core::LANES`] (full lanes) between `LANES` and [`TASK`]. Rows do not
/// depend on it: a batched run equals the scalar runs bit for bit.
pub fn task_size(len: u64, threads: usize) -> u64 {
    let lanes = nrfl_core::LANES as u64;
    len.div_ceil(4 * threads.max(1) as u64).next_multiple_of(lanes).clamp(lanes, TASK)
}

/// Most worker threads a sweep accepts (a typo like 100000 must not spawn them).
pub const MAX_THREADS: usize = 1024;

/// A sweep ready to run: sample $i$'s row depends only on (space, factory, $i$),
/// so results are the same for any thread count, chunk size, batching or shard split.
pub struct MonteCarlo<F> {
    factory: F,
    space: Space,
    cube: UnitCube,
    sets: Vec<String>,
    threads: usize,
    chunk: u64,
    batched: bool,
    progress: Option<Arc<dyn Fn(u64) + Send + Sync>>,
    cancel: Option<Arc<AtomicBool>>,
}

impl<F: CaseFactory> MonteCarlo<F> {
    /// Checks the space, binds the factory to its axes, and reads the names of
    /// the certified sets from the first buildable sample's controller (the CSV
    /// columns `in_<set>`).
    pub fn new(mut factory: F, space: Space) -> Result<Self, SweepError> {
        let cube = space.bind()?;
        factory.bind(&space.names).map_err(SweepError::Invalid)?;
        // the set names from the first sample (of the first 64) whose case builds
        let sets = (0..space.n.min(64))
            .find_map(|i| factory.case(&space.values(&cube, i)).ok())
            .and_then(|c| c.controller.certificate().map(|c| c.sets()))
            .unwrap_or_default();
        let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        Ok(MonteCarlo { factory, space, cube, sets, threads, chunk: 2048, batched: true, progress: None, cancel: None })
    }

    /// Worker threads (default: all cores; clamped to 1..=[`MAX_THREADS`]).
    pub fn threads(mut self, n: usize) -> Self {
        self.threads = n.clamp(1, MAX_THREADS);
        self
    }

    /// Samples per parallel chunk: rows reach a sink chunk by chunk (default 2048).
    pub fn chunk(mut self, n: u64) -> Self {
        self.chunk = n.max(1);
        self
    }

    /// Whether samples that share a model run on SIMD lanes (default true; the rows are the same bit for bit).
    pub fn batched(mut self, on: bool) -> Self {
        self.batched = on;
        self
    }

    /// Called with the number of rows delivered so far, after every chunk.
    pub fn on_progress(mut self, f: impl Fn(u64) + Send + Sync + 'static) -> Self {
        self.progress = Some(Arc::new(f));
        self
    }

    /// Stops the sweep once `flag` is set (e.g. from a Ctrl-C handler): the
    /// rows delivered so far stay delivered (a CSV keeps its finished chunks
    /// and can be resumed), samples not yet started are skipped, and the run
    /// returns [`SweepError::Interrupted`].
    pub fn cancel_on(mut self, flag: Arc<AtomicBool>) -> Self {
        self.cancel = Some(flag);
        self
    }

    /// Whether the cancel flag of [`MonteCarlo::cancel_on`] is set.
    pub fn cancelled(&self) -> bool {
        self.cancel.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }

    pub fn space(&self) -> &Space {
        &self.space
    }
    pub fn factory(&self) -> &F {
        &self.factory
    }
    pub fn n_threads(&self) -> usize {
        self.threads
    }
    pub fn chunk_size(&self) -> u64 {
        self.chunk
    }
    /// The names of the certified sets, in column order.
    pub fn set_names(&self) -> &[String] {
        &self.sets
    }

    /// The varied values of sample `i`.
    pub fn values(&self, i: u64) -> Vec<f64> {
        self.space.values(&self.cube, i)
    }

    /// The case of sample `i` (for a replay).
    pub fn case(&self, i: u64) -> Result<Case, String> {
        if i >= self.space.n {
            return Err(format!("sample {i} is outside the sweep (n = {})", self.space.n));
        }
        self.factory.case(&self.values(i))
    }

    /// The CSV header of this sweep.
    pub fn header(&self) -> String {
        row::header(&self.space.names, &self.sets)
    }

    /// A row as a CSV line.
    pub fn line(&self, r: &Row) -> String {
        row::line(r, self.sets.len())
    }

    pub(crate) fn parse_line(&self, line: &str) -> Option<Row> {
        row::parse_line(line, self.space.names.len(), self.sets.len())
    }

    fn certified(&self, case: &Case) -> Vec<bool> {
        match case.controller.certificate() {
            Some(c) if !self.sets.is_empty() => {
                let mut out = vec![false; self.sets.len()];
                c.contains(&case.x0, &mut out);
                out
            }
            _ => Vec::new(),
        }
    }

    /// Runs sample `i` alone (no lanes).
    pub fn run_sample(&self, i: u64) -> Row {
        let values = self.values(i);
        match self.factory.case(&values) {
            Err(_) => Row::invalid(i, values),
            Ok(c) => {
                let p = SimProblem { plant: c.plant.as_ref(), controller: c.controller.as_ref(), x0: &c.x0, t0: 0.0 };
                let result = check_problem(&p, &c.sim).and_then(|_| simulate(&p, &c.sim, &mut |_| {}));
                Row::from_run(i, values, &c.x0, self.certified(&c), result)
            }
        }
    }

    /// Runs the samples `indices` (in this order) to their rows: consecutive
    /// samples that share their model run together on SIMD lanes when it is
    /// batchable ([`crate::batch::simulate_many`]), consecutive samples of one
    /// family of models (a parameter sweep under a straight-line law) too
    /// ([`crate::batch::simulate_family`]), the rest one at a time.
    pub fn run_indices(&self, indices: &[u64]) -> Vec<Row> {
        if self.cancelled() {
            // placeholders: never delivered, the sink stops at the flag first
            return indices.iter().map(|&i| Row::invalid(i, Vec::new())).collect();
        }
        if !self.batched {
            return indices.iter().map(|&i| self.run_sample(i)).collect();
        }
        let values: Vec<Vec<f64>> = indices.iter().map(|&i| self.values(i)).collect();
        let cases: Vec<Result<Case, String>> = values.iter().map(|v| self.factory.case(v)).collect();
        self.run_cases(indices, &values, &cases)
    }

    /// [`MonteCarlo::run_indices`] with the samples' values and cases made.
    fn run_cases(&self, indices: &[u64], values: &[Vec<f64>], cases: &[Result<Case, String>]) -> Vec<Row> {
        let mut rows = Vec::with_capacity(indices.len());
        let mut k = 0;
        while k < indices.len() {
            let Ok(first) = &cases[k] else {
                rows.push(Row::invalid(indices[k], values[k].clone()));
                k += 1;
                continue;
            };
            let run_while = |same: &dyn Fn(&Case) -> bool| {
                let mut end = k + 1;
                while end < indices.len() && cases[end].as_ref().is_ok_and(same) {
                    end += 1;
                }
                end
            };
            let mut end = run_while(&|c| c.same_model(first));
            // too few samples of one model to fill lanes (a sweep over a model
            // parameter): samples of one family of models share the lanes instead
            let mut family = false;
            if end - k < crate::batch::MIN_BATCH {
                let fam = run_while(&|c| c.same_family(first));
                (family, end) = if fam > end { (true, fam) } else { (false, end) };
            }
            let group = cases[k..end].iter().map(|c| c.as_ref().expect("grouped cases are Ok"));
            let results = if family {
                let samples: Vec<crate::batch::Sample> =
                    group.map(|c| crate::batch::Sample { plant: c.plant.as_ref(), controller: c.controller.as_ref(), x0: &c.x0 }).collect();
                crate::batch::simulate_family(&samples, 0.0, &first.sim)
            } else {
                let x0s: Vec<Vec<f64>> = group.map(|c| c.x0.clone()).collect();
                crate::batch::simulate_many(first.plant.as_ref(), first.controller.as_ref(), &x0s, 0.0, &first.sim)
            };
            for (j, r) in (k..end).zip(results) {
                let c = cases[j].as_ref().expect("grouped cases are Ok");
                rows.push(Row::from_run(indices[j], values[j].clone(), &c.x0, self.certified(c), r));
            }
            k = end;
        }
        rows
    }

    pub(crate) fn pool(&self) -> Result<rayon::ThreadPool, SweepError> {
        rayon::ThreadPoolBuilder::new().num_threads(self.threads).build().map_err(|e| SweepError::Invalid(format!("thread pool: {e}")))
    }

    /// Runs the samples `range` in parallel and hands their rows to `sink` in
    /// index order, chunk by chunk (memory: two chunks of rows). A sink error
    /// stops the sweep once the chunk in flight is done.
    pub fn for_each<E: From<SweepError>>(&self, range: Range<u64>, mut sink: impl FnMut(Row) -> Result<(), E>) -> Result<(), E> {
        if range.end > self.space.n {
            return Err(SweepError::Invalid(format!("samples {range:?} exceed the sweep (n = {})", self.space.n)).into());
        }
        let pool = self.pool()?;
        let mut delivered = 0u64;
        let total = range.end.saturating_sub(range.start);
        let threads = pool.current_num_threads();
        let task = task_size(total.min(self.chunk), threads);
        let run = |r: Range<u64>| self.run_chunk(r, task, threads);
        // one batch per chunk: `run_chunk` spreads it over the pool
        run_ordered_batches(range, self.chunk, self.chunk, &pool, run, |_, row| {
            if self.cancelled() {
                return Err(SweepError::Interrupted.into());
            }
            sink(row)?;
            delivered += 1;
            if let Some(p) = &self.progress
                && (delivered.is_multiple_of(self.chunk) || delivered == total)
            {
                p(delivered);
            }
            Ok(())
        })
    }

    /// One chunk's rows, computed on the pool (`threads` of them): the cases
    /// are made in parallel; a chunk whose samples are all of one model, or
    /// all of one family, is then shared by one lane run per thread, each
    /// taking the next sample when a lane falls idle
    /// ([`crate::batch::simulate_shared`]); any other chunk runs in tasks of
    /// `task` consecutive samples ([`MonteCarlo::run_indices`]).
    fn run_chunk(&self, range: Range<u64>, task: u64, threads: usize) -> Vec<Row> {
        use crate::batch::{Kinship, Sample, SharedFeed, simulate_shared};
        use rayon::prelude::*;
        let indices: Vec<u64> = range.collect();
        let task = task.max(1) as usize;
        let in_tasks = |indices: &[u64]| -> Vec<Row> { indices.par_chunks(task).map(|t| self.run_indices(t)).collect::<Vec<_>>().concat() };
        if self.cancelled() || !self.batched {
            return in_tasks(&indices);
        }
        let values: Vec<Vec<f64>> = indices.par_iter().map(|&i| self.values(i)).collect();
        let cases: Vec<Result<Case, String>> = values.par_iter().with_max_len(4).map(|v| self.factory.case(v)).collect();
        let ok = || cases.iter().filter_map(|c| c.as_ref().ok());
        let first = ok().next();
        let kinship = first.and_then(|f| {
            if ok().all(|c| c.same_model(f)) {
                Some(Kinship::OneModel)
            } else if ok().all(|c| c.same_family(f)) {
                Some(Kinship::Family)
            } else {
                None
            }
        });
        let (Some(first), Some(kinship)) = (first, kinship) else {
            let chunks = indices.par_chunks(task).zip(values.par_chunks(task)).zip(cases.par_chunks(task));
            return chunks.map(|((i, v), c)| self.run_cases(i, v, c)).collect::<Vec<_>>().concat();
        };
        let samples: Vec<Sample> = ok().map(|c| Sample { plant: c.plant.as_ref(), controller: c.controller.as_ref(), x0: &c.x0 }).collect();
        let stop = || self.cancelled();
        let feed = SharedFeed::new(samples.len(), &stop);
        (0..threads).into_par_iter().for_each(|_| simulate_shared(&samples, kinship, 0.0, &first.sim, &feed));
        let mut results = feed.results().into_iter();
        let mut rows = Vec::with_capacity(indices.len());
        for (k, case) in cases.iter().enumerate() {
            let (i, v) = (indices[k], values[k].clone());
            rows.push(match (case, case.is_ok().then(|| results.next()).flatten().flatten()) {
                (Ok(c), Some(r)) => Row::from_run(i, v, &c.x0, self.certified(c), r),
                // invalid, or never started (cancelled: a placeholder the sink never delivers)
                _ => Row::invalid(i, v),
            });
        }
        rows
    }

    /// Every row, in index order.
    pub fn collect(&self) -> Result<Vec<Row>, SweepError> {
        self.collect_range(0..self.space.n)
    }

    /// The rows of `range`, in index order.
    pub fn collect_range(&self, range: Range<u64>) -> Result<Vec<Row>, SweepError> {
        let mut rows = Vec::with_capacity(range.end.saturating_sub(range.start).min(1 << 20) as usize);
        self.for_each(range, |r| -> Result<(), SweepError> {
            rows.push(r);
            Ok(())
        })?;
        Ok(rows)
    }

    /// The summary of the whole sweep, computed as rows arrive (constant memory).
    pub fn summary(&self) -> Result<Summary, SweepError> {
        let t0 = std::time::Instant::now();
        let mut b = SummaryBuilder::new(&self.sets);
        self.for_each(0..self.space.n, |r| -> Result<(), SweepError> {
            b.add(&r);
            Ok(())
        })?;
        let mut s = b.finish();
        s.timing(s.n, t0.elapsed().as_secs_f64(), self.threads);
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::task_size;

    #[test]
    fn small_sweeps_split_over_the_threads_in_full_lanes() {
        let lanes = nrfl_core::LANES as u64;
        for threads in [1usize, 2, 3, 8, 64] {
            for len in [1u64, 7, 8, 16, 33, 64, 100, 2048, 1 << 20] {
                let t = task_size(len, threads);
                assert!(t.is_multiple_of(lanes) && (lanes..=super::TASK).contains(&t), "len {len}, {threads} threads: {t}");
                // every thread gets a task whenever there are lanes enough for it
                if len >= lanes * threads as u64 {
                    assert!(len.div_ceil(t) >= threads as u64, "len {len}, {threads} threads: task {t}");
                }
            }
        }
        // the former fixed size where the chunk is large
        assert_eq!(task_size(2048, 2), super::TASK);
    }
}
