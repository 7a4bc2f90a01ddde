//! The hot loop must not allocate: count allocations made by this thread
//! while stepping (after all `new`/`init` calls).
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nrfl_sim::ode::*;

struct Counting;
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, s: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.realloc(p, l, s) }
    }
}
#[global_allocator]
static A: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, COUNT.with(|n| n.get()))
}

#[test]
fn no_allocation_per_step() {
    let sys = FnSystem::new(2, |_t, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = -x[0];
    });
    let guards = FnGuards::new([Direction::Rising], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);

    let mut d = Dopri5::new(2, AdaptiveConfig::default());
    let mut r = Rk4::new(2, 0.01);
    let mut ws = EventWorkspace::new(2, 1);
    d.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    r.init(&sys, 0.0, &[1.0, 0.0]).unwrap();

    let ((), n) = count(|| {
        for _ in 0..1000 {
            d.step(&sys, f64::INFINITY).unwrap();
            r.step(&sys, f64::INFINITY).unwrap();
        }
    });
    assert_eq!(n, 0, "allocations during 2x1000 steps");
    assert_eq!(d.stats().n_accepted, 1000);

    // Event loop: advance, locate, restart, repeatedly.
    d.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let (events, n) = count(|| {
        let mut events = 0;
        let mut buf = [0.0; 2];
        for _ in 0..50 {
            match advance(&mut d, &sys, &guards, 1e6, &mut ws, &mut |_| true) {
                Advance::Event { t, .. } => {
                    buf.copy_from_slice(ws.event_state());
                    d.restart(&sys, t, &buf).unwrap();
                    events += 1;
                }
                other => panic!("{other:?}"),
            }
        }
        events
    });
    assert_eq!(n, 0, "allocations during event location");
    assert_eq!(events, 50);
    // 50 rising crossings of cos: the last at 3π/2 + 49·2π.
    let t_last = 1.5 * std::f64::consts::PI + 49.0 * 2.0 * std::f64::consts::PI;
    assert!((d.t_prev() - t_last).abs() < 1.0);
}

#[test]
fn dop853_no_allocation_per_step() {
    let sys = FnSystem::new(2, |_t, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = -x[0];
    });
    let guards = FnGuards::new([Direction::Rising], |_t, x: &[f64], out: &mut [f64]| out[0] = x[0]);

    // Eager and lazy dense stages, plus on-demand prepare_dense + dense.
    let mut eager = Dop853::new(2, AdaptiveConfig::default());
    let mut lazy = Dop853::new(2, AdaptiveConfig::default());
    lazy.set_eager_dense(false);
    let mut ws = EventWorkspace::new(2, 1);
    eager.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    lazy.init(&sys, 0.0, &[1.0, 0.0]).unwrap();

    let ((), n) = count(|| {
        let mut u = [0.0; 2];
        for _ in 0..1000 {
            eager.step(&sys, f64::INFINITY).unwrap();
            lazy.step(&sys, f64::INFINITY).unwrap();
            lazy.prepare_dense(&sys).unwrap();
            lazy.dense(0.5 * (lazy.t_prev() + lazy.t()), &mut u);
            eager.dense(0.5 * (eager.t_prev() + eager.t()), &mut u);
        }
    });
    assert_eq!(n, 0, "allocations during 2x1000 DOP853 steps");
    assert_eq!(eager.stats().n_accepted, 1000);
    assert_eq!(lazy.stats().n_accepted, 1000);

    // Event loop through `advance`: locate, restart, repeatedly.
    eager.init(&sys, 0.0, &[1.0, 0.0]).unwrap();
    let (events, n) = count(|| {
        let mut events = 0;
        let mut buf = [0.0; 2];
        for _ in 0..50 {
            match advance(&mut eager, &sys, &guards, 1e6, &mut ws, &mut |_| true) {
                Advance::Event { t, .. } => {
                    buf.copy_from_slice(ws.event_state());
                    eager.restart(&sys, t, &buf).unwrap();
                    events += 1;
                }
                other => panic!("{other:?}"),
            }
        }
        events
    });
    assert_eq!(n, 0, "allocations during DOP853 event location");
    assert_eq!(events, 50);
    // 50 rising crossings of cos: the last at 3π/2 + 49·2π, located on the
    // 7th-order interpolant (default tolerances: error ~1e-8·t).
    let t_last = 1.5 * std::f64::consts::PI + 49.0 * 2.0 * std::f64::consts::PI;
    assert!((eager.t() - t_last).abs() < 1e-6, "{} vs {t_last}", eager.t());
}
