//! A bound tape evaluates without allocating (the sweep calls it at every
//! right-hand side): count this thread's allocations around the calls.
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nrfl_core::trace::{Scratch, trace};
use nrfl_core::{Batch, Scalar};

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

fn law<S: Scalar>(x: &[S]) -> [S; 2] {
    let (s, c) = x[0].sin_cos();
    let r = (x[1] * x[1] + 1.0).sqrt();
    [s * r - c * x[2] + x[1].powf(1.5), (x[2] * 0.5).exp() / r + x[0].cbrt() * x[1].root(5)]
}

#[test]
fn bound_tape_evaluates_without_allocating() {
    let tape = trace(&[0.3, 1.2, -0.4], law).unwrap();
    let mut s64 = tape.scratch::<f64>();
    let mut sb = Scratch::<Batch>::new();
    let mut ob = [Batch::zero(); 2];
    let xb = [Batch::splat(0.3), Batch::splat(1.2), Batch::splat(-0.4)];
    tape.eval(&xb, &mut ob, &mut sb).unwrap(); // binds (allocates) once
    let ((), n) = count(|| {
        let mut o = [0.0; 2];
        for k in 0..1000 {
            tape.eval(&[0.3, 1.2 + k as f64 * 1e-3, -0.4], &mut o, &mut s64).unwrap();
            tape.eval(&xb, &mut ob, &mut sb).unwrap();
        }
        assert_eq!(o, law(&[0.3, 1.2 + 999.0 * 1e-3, -0.4]));
    });
    assert_eq!(n, 0, "allocations in 2000 evaluations of a bound tape");
}
