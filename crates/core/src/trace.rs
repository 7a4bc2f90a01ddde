//! Tracing: a generic function of the [`Scalar`] run once on [`Sym`] records
//! a hash-consed expression graph, which is compiled to a register [`Tape`]
//! and then evaluated on any scalar (`f64`, [`crate::Batch`], [`crate::Dual64`], even [`Sym`]).
//!
//! The idea is CasADi's `SX` (Andersson, Gillis, Horn, Rawlings, Diehl,
//! *CasADi: a software framework for nonlinear optimization and optimal
//! control*, Math. Prog. Comp. 11, 2019): operator overloading records a
//! straight-line program as an expression DAG in which structurally identical
//! subexpressions are one node (hash-consing, as in Ershov's value numbering),
//! and the DAG is lowered to a linear register-machine tape. Once a plant and a
//! controller's gains are fixed, a feedback law is such a program of the state:
//! the Taylor jets and Picard iterations recomputed at every right-hand side
//! (`nrfl_controllers::backstepping`) collapse to the operations that reach
//! the output, each done once.
//!
//! ```
//! use nrfl_core::{Scalar, trace::{Scratch, trace}};
//!
//! fn law<S: Scalar>(x: &[S]) -> S {
//!     let (s, c) = x[0].sin_cos();
//!     (s * c * 2.0 + x[1] * x[1]) / (x[1] * x[1] + 1.0) // `x[1] * x[1]` is recorded once
//! }
//!
//! let tape = trace(&[0.3, -1.2], |x| [law(x)]).unwrap();
//! let mut scratch = Scratch::new();
//! let mut u = [0.0];
//! tape.eval(&[0.7, 2.5], &mut u, &mut scratch).unwrap();
//! assert_eq!(u[0], law(&[0.7, 2.5])); // the same f64 operations in the same order
//! ```
//!
//! ## What is traced
//!
//! Every [`Scalar`] operation on a [`Sym`]: `+ - * /` (also with an `f64` on
//! the right), negation, `powi` (expanded into the multiplications of the
//! binary method that `f64::powi` performs, see [`Sym`]), `powf` with its
//! constant exponent, `sqrt`, `cbrt` ([`crate::scalar::fast_cbrt`]), `sin`, `cos`,
//! `tan`, `exp`, `ln`, `sin_cos` (a `sin` and a `cos` node, fused back into one
//! instruction on the tape), and `root(n)` for $n \ne 1, 2, 3$ (one node
//! evaluated by the scalar's own `root`, because the default branches on the
//! sign). Control flow, loop counts and `f64` parameters are fixed at trace
//! time: the tape is the program *at those parameters*, valid for every input value.
//!
//! ## The fallback contract
//!
//! [`Scalar::re`] on a [`Sym`] answers with the value at the trace point (each
//! node carries its `f64` value, the inputs' given in `x0`), but reading the
//! value of anything that depends on an input marks the trace as
//! value-dependent, and [`trace`] then returns [`TraceError::ValueDependent`]:
//! code that branches on values is not one straight-line program. The caller
//! keeps the untraced path for such code. Reading a constant is harmless and
//! allowed (every input-free expression is folded to a constant node). Other
//! misuse is an error too, never a panic: a trace inside a trace on the same
//! thread ([`TraceError::Nested`]; the closure API makes other overlaps on one
//! thread impossible), a [`Sym`] kept from another trace or made outside one
//! ([`TraceError::ForeignSym`]), a tape too large for its 16-bit register
//! numbers ([`TraceError::TooLarge`]), and, at evaluation, slices of the wrong
//! length ([`Error::Dimension`]). A panic in the closure propagates, and
//! leaves no trace under way behind.
//!
//! ## Simplifications, and why they are exact
//!
//! As each node is built (never by re-association, so every surviving
//! operation is one the direct `f64` code performs, or one that rounds the same
//! real number, on the same operands):
//!
//! - **hash-consing**: the same operation on the same operand nodes is the same
//!   node; `a + b` and `b + a` (also `*`) are one node, since IEEE addition
//!   and multiplication are commutative; constants are interned by their bits.
//! - **constant folding**: an operation on constants only is computed at trace
//!   time with the very `f64` function the interpreter calls (`fast_cbrt` for
//!   `cbrt`, the default `Scalar::root` for `root`), so the same bits.
//! - **identities**: $x + 0 = 0 + x = x - 0 = x$, $x \cdot 1 = 1 \cdot x = x / 1 = x$,
//!   $-(-x) = x$, $0 - x = -x$, $x \cdot (-1) = (-1) \cdot x = -x$: exact in IEEE
//!   arithmetic except for the sign of a zero ($(-0) + 0 = +0$ but the tape
//!   gives $-0$; $0 - 0 = +0$ but $-(0) = -0$), and NaN payloads.
//! - **annihilation**: $x \cdot 0 = 0 \cdot x = 0$. This assumes $x$ finite (for
//!   $x = \pm\infty$ or NaN the direct code gives NaN, the tape $0$); the sign
//!   of the zero may differ, too.
//! - **exact rewrites**, bit for bit for every input including zeros and
//!   infinities: $x + (-y) = (-y) + x = x - y$ and $x - (-y) = x + y$ (IEEE
//!   defines $x - y$ as $x + (-y)$); $(-x)y = x(-y)$, $(-x)/c = x/(-c)$,
//!   $c/(-y) = (-c)/y$, $(-x)(-y) = xy$ for constants $c$ (round-to-nearest is
//!   symmetric under negation); $x / 2^k = x \cdot 2^{-k}$ when $2^{-k}$ is a
//!   normal number (both round the same real number). They remove the negations
//!   of recurrences like $c_k = -\frac1k\sum_j \dots$ and turn divisions into
//!   products that the tape fuses.
//!
//! So a tape's results equal the direct `f64` code's up to the sign of zero
//! (compare with `==`, which identifies $\pm 0$), for finite intermediate values.
//! A sign of zero matters further only through a division by zero or a
//! function with a branch cut at zero, which feedback laws avoid.
//!
//! ## The tape
//!
//! Dead code is eliminated from the outputs back. The live nodes become
//! instructions: a `sin` and a `cos` of one operand become one `sin_cos`, and a
//! product read only by one sum or difference is fused into it (`mul_add`
//! $ab + c$, `mul_sub` $ab - c$, `sub_mul` $c - ab$: the same two roundings
//! in one instruction, not an FMA). The instructions are then scheduled into
//! runs of one opcode (greedy list scheduling, see `schedule`), and the
//! interpreter dispatches once per run and loops over the run's operands
//! (eight bytes: four 16-bit register numbers). Measured on the Taylor
//! recurrence of `tests/benches/tape.rs` (884 instructions unfused): in the
//! order built, nearly every instruction changes opcode (715 runs) and the
//! dispatch is an indirect branch that mispredicts, 3.1 ns per instruction;
//! in 66 runs, 1.35 ns; fused into 566 instructions, 1.5 ns each but 0.84 µs
//! in all, against 2.7 µs at first.
//!
//! The register file is laid out as `[constants | inputs | temporaries]`:
//! constants are loaded once per [`Scratch`], inputs are copied in at each
//! call, temporaries are allocated by liveness (a register is reused as soon
//! as its value's last reader has run, last freed first), which keeps the file
//! to a few hundred registers for thousands of instructions (162 for the
//! benchmark: 10 KB on [`crate::Batch`]). The file has a power-of-two length, so
//! that masked register numbers need no bounds checks. [`Tape::eval`] runs the
//! tape with the [`Scalar`] operations of any scalar; on [`crate::Lanes`] every
//! lane therefore performs exactly the `f64` operations of the scalar run, bit
//! for bit.
//!
//! ## Lane code
//!
//! On [`Batch`] lanes, where the CPU has AVX, a tape's program is compiled
//! once (at its first run on lanes) to straight-line machine code and run as
//! such: no dispatch, no operand decoding, 32-byte operations
//! (`trace/lane_code.rs`). Only correctly rounded IEEE operations are emitted
//! inline, every other opcode calls the interpreter's own `Batch` operation,
//! so the results are the interpreter's bit for bit (tested on every opcode).
//! Measured on the robot sweep `flexjoint2-stiffness` (1 thread, 400 samples,
//! one command): 705-733 traj/s interpreted, 957-1,053 compiled. `NRFL_JIT=0`
//! turns it off.

use std::cell::RefCell;
use std::fmt;
use std::hash::{BuildHasherDefault, Hasher};
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};

use crate::Batch;
use crate::error::Error;

#[cfg(target_arch = "x86_64")]
mod lane_code;
use crate::scalar::Scalar;

// ---------------------------------------------------------------------------
// Operations

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
enum Un {
    Neg,
    Sqrt,
    Cbrt,
    /// [`Scalar::cbrt_correctly_rounded`] (the value part of a jet's `cbrt`).
    CbrtCr,
    Sin,
    Cos,
    Tan,
    Exp,
    Ln,
}

impl Un {
    /// The operation on any scalar: the single definition used for the trace
    /// point's values and for constant folding (the interpreter performs the
    /// same `Scalar` calls).
    #[inline(always)]
    fn apply<S: Scalar>(self, x: S) -> S {
        match self {
            Un::Neg => -x,
            Un::Sqrt => x.sqrt(),
            Un::Cbrt => x.cbrt(),
            Un::CbrtCr => x.cbrt_correctly_rounded(),
            Un::Sin => x.sin(),
            Un::Cos => x.cos(),
            Un::Tan => x.tan(),
            Un::Exp => x.exp(),
            Un::Ln => x.ln(),
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
}

impl Bin {
    #[inline(always)]
    fn apply<S: Scalar>(self, a: S, b: S) -> S {
        match self {
            Bin::Add => a + b,
            Bin::Sub => a - b,
            Bin::Mul => a * b,
            Bin::Div => a / b,
        }
    }
}

/// A node of the graph: an operation on earlier nodes (by index).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Op {
    Input(u32),
    /// The bits of the constant (so `-0.0` and each NaN are their own constants).
    Const(u64),
    Un(Un, u32),
    Bin(Bin, u32, u32),
    /// `x.powf(p)` with the bits of `p`.
    Powf(u32, u64),
    /// [`root_node`]`(x, n)`, `n` not 1, 2 or 3.
    Root(u32, u32),
}

/// Two words per node (an injective packing, so equal keys are equal ops):
/// the derived `Hash` fed the hasher four times for a binary node.
impl std::hash::Hash for Op {
    #[inline]
    fn hash<H: Hasher>(&self, h: &mut H) {
        let (tag, a, b) = match *self {
            Op::Input(i) => (0, i as u64, 0),
            Op::Const(bits) => (1, 0, bits),
            Op::Un(u, x) => (2 | (u as u64) << 3, x as u64, 0),
            Op::Bin(op, x, y) => (3 | (op as u64) << 3, x as u64, y as u64),
            Op::Powf(x, p) => (4, x as u64, p),
            Op::Root(x, n) => (5, x as u64, n as u64),
        };
        h.write_u64(tag | a << 8);
        h.write_u64(b);
    }
}

impl Op {
    fn operands(self) -> ([u32; 2], usize) {
        match self {
            Op::Input(_) | Op::Const(_) => ([0, 0], 0),
            Op::Un(_, a) | Op::Powf(a, _) | Op::Root(a, _) => ([a, 0], 1),
            Op::Bin(_, a, b) => ([a, b], 2),
        }
    }
}

/// FxHash (rustc's hasher) with a finalizer: the keys are a few small
/// integers, for which SipHash's DoS resistance buys nothing. A few lines, so no crate.
#[derive(Default)]
struct Fx(u64);

impl Hasher for Fx {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    #[inline]
    fn write_u32(&mut self, v: u32) {
        self.write_u64(v as u64);
    }
    #[inline]
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
    #[inline]
    fn write_isize(&mut self, v: isize) {
        self.write_u64(v as u64);
    }
    /// With murmur3's finalizer: the table indexes by the low bits, and a
    /// product alone leaves them zero for constants with trailing zero bits
    /// (`k + 0.5`), which made tracing quadratic.
    #[inline]
    fn finish(&self) -> u64 {
        let mut h = self.0;
        h ^= h >> 33;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 33;
        h = h.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
        h ^ (h >> 33)
    }
}

#[inline]
fn op_hash(op: &Op) -> u64 {
    use std::hash::BuildHasher;
    BuildHasherDefault::<Fx>::default().hash_one(op)
}

// ---------------------------------------------------------------------------
// The graph under construction

/// Trace ids: 0 marks a `Sym` made outside any trace.
static NEXT_TRACE: AtomicU32 = AtomicU32::new(1);
/// Tape ids, which bind a [`Scratch`] to the tape whose constants it holds.
static NEXT_TAPE: AtomicU64 = AtomicU64::new(1);

struct Graph {
    trace: u32,
    n_inputs: usize,
    ops: Vec<Op>,
    /// The value of each node at the trace point.
    values: Vec<f64>,
    /// The node ids, hashed by their operation (hash-consing): the table
    /// holds 4-byte ids and compares through `ops`.
    index: hashbrown::HashTable<u32>,
    /// Operations the traced code asked for (constants not counted) ...
    requested: usize,
    /// ... answered by an existing node ...
    merged: usize,
    /// ... or by folding or an identity.
    simplified: usize,
    value_reads: usize,
    first_read: Option<u32>,
    foreign: usize,
    full: bool,
}

/// A finished graph's buffers, cleared, for the next trace on this thread: a
/// parameter sweep traces a closed loop per sample, and growing a fresh table
/// and fresh vectors each time was a fifth of such a small trace (perf).
type Buffers = (Vec<Op>, Vec<f64>, hashbrown::HashTable<u32>);

thread_local! {
    static SPARE: RefCell<Option<Buffers>> = const { RefCell::new(None) };
}

impl Graph {
    fn new(trace: u32, x0: &[f64]) -> Self {
        let (ops, values, index) = SPARE.with(|s| s.borrow_mut().take()).unwrap_or_default();
        let mut g = Graph {
            trace,
            n_inputs: x0.len(),
            ops,
            values,
            index,
            requested: 0,
            merged: 0,
            simplified: 0,
            value_reads: 0,
            first_read: None,
            foreign: 0,
            full: false,
        };
        for (i, &v) in x0.iter().enumerate() {
            g.push(Op::Input(i as u32), v);
        }
        g
    }

    /// Returns the buffers (cleared) for the next trace on this thread.
    fn recycle(mut self) {
        self.ops.clear();
        self.values.clear();
        self.index.clear();
        SPARE.with(|s| *s.borrow_mut() = Some((self.ops, self.values, self.index)));
    }

    fn push(&mut self, op: Op, value: f64) -> u32 {
        if self.ops.len() >= u32::MAX as usize {
            self.full = true; // reported by `trace`; any existing node keeps the code running
            return 0;
        }
        let id = self.ops.len() as u32;
        self.ops.push(op);
        self.values.push(value);
        let ops = &self.ops;
        self.index.insert_unique(op_hash(&op), id, |&k| op_hash(&ops[k as usize]));
        id
    }

    /// The node of `op`, if there is one.
    #[inline]
    fn find(&self, op: Op) -> Option<u32> {
        self.index.find(op_hash(&op), |&k| self.ops[k as usize] == op).copied()
    }

    /// The node of `op` (whose operands are canonical already), made if new.
    fn intern(&mut self, op: Op) -> u32 {
        let hash = op_hash(&op);
        let ops = &self.ops;
        let slot = match self.index.entry(hash, |&k| ops[k as usize] == op, |&k| op_hash(&ops[k as usize])) {
            hashbrown::hash_table::Entry::Occupied(e) => {
                if !matches!(op, Op::Const(_)) {
                    self.merged += 1;
                }
                return *e.get();
            }
            hashbrown::hash_table::Entry::Vacant(e) => e,
        };
        if self.ops.len() >= u32::MAX as usize {
            self.full = true; // reported by `trace`; any existing node keeps the code running
            return 0;
        }
        let v = |k: u32| self.values[k as usize];
        let value = match op {
            Op::Input(i) => v(i), // inputs are made by `new`, so never reached
            Op::Const(b) => f64::from_bits(b),
            Op::Un(u, a) => u.apply(v(a)),
            Op::Bin(b, x, y) => b.apply(v(x), v(y)),
            Op::Powf(a, p) => v(a).powf(f64::from_bits(p)),
            Op::Root(a, n) => root_node(v(a), n),
        };
        let id = self.ops.len() as u32;
        slot.insert(id);
        self.ops.push(op);
        self.values.push(value);
        id
    }

    fn constant(&mut self, v: f64) -> u32 {
        self.intern(Op::Const(v.to_bits()))
    }

    fn konst(&self, id: u32) -> Option<f64> {
        match self.ops[id as usize] {
            Op::Const(b) => Some(f64::from_bits(b)),
            _ => None,
        }
    }

    /// The node id of `s`, or `None` (counted) if `s` belongs to no or another trace.
    fn arg(&mut self, s: Sym) -> Option<u32> {
        if s.trace == self.trace && (s.id as usize) < self.ops.len() {
            Some(s.id)
        } else {
            self.foreign += 1;
            None
        }
    }

    fn sym(&self, id: u32) -> Sym {
        Sym { id, trace: self.trace }
    }

    fn unary(&mut self, u: Un, a: u32) -> u32 {
        self.requested += 1;
        if let Some(x) = self.konst(a) {
            self.simplified += 1;
            return self.constant(u.apply(x));
        }
        if let (Un::Neg, Op::Un(Un::Neg, inner)) = (u, self.ops[a as usize]) {
            self.simplified += 1;
            return inner; // -(-x) = x
        }
        self.intern(Op::Un(u, a))
    }

    /// `-a` for an identity (`0 - a`, `a * -1`; `a` is not a constant), counted as that identity.
    fn neg_of(&mut self, a: u32) -> u32 {
        match self.ops[a as usize] {
            Op::Un(Un::Neg, inner) => inner,
            _ => match self.find(Op::Un(Un::Neg, a)) {
                Some(id) => id,
                None => self.intern(Op::Un(Un::Neg, a)),
            },
        }
    }

    fn binary(&mut self, b: Bin, x: u32, y: u32) -> u32 {
        self.requested += 1;
        let (cx, cy) = (self.konst(x), self.konst(y));
        if let (Some(p), Some(q)) = (cx, cy) {
            self.simplified += 1;
            return self.constant(b.apply(p, q));
        }
        let (b, x, y) = self.rewrite(b, x, y);
        let (cx, cy) = (self.konst(x), self.konst(y));
        // `== 0.0` accepts both zeros: `x + (-0) = x` exactly, `x + (+0)` up to the sign of a zero result.
        let identity = match b {
            Bin::Add if cy == Some(0.0) => Some(x),
            Bin::Add if cx == Some(0.0) => Some(y),
            Bin::Sub if cy == Some(0.0) => Some(x),
            Bin::Sub if cx == Some(0.0) => Some(self.neg_of(y)),
            Bin::Mul if cy == Some(1.0) => Some(x),
            Bin::Mul if cx == Some(1.0) => Some(y),
            Bin::Mul if cy == Some(0.0) => Some(y), // x * 0 = 0 for finite x
            Bin::Mul if cx == Some(0.0) => Some(x),
            Bin::Mul if cy == Some(-1.0) => Some(self.neg_of(x)),
            Bin::Mul if cx == Some(-1.0) => Some(self.neg_of(y)),
            Bin::Div if cy == Some(1.0) => Some(x),
            _ => None,
        };
        if let Some(id) = identity {
            self.simplified += 1;
            return id;
        }
        let (x, y) = if matches!(b, Bin::Add | Bin::Mul) && y < x { (y, x) } else { (x, y) };
        self.intern(Op::Bin(b, x, y))
    }

    /// Rewrites that are exact for every input (see the module documentation):
    /// negations moved into a sum's sign or a constant, and division by a power of two.
    fn rewrite(&mut self, b: Bin, x: u32, y: u32) -> (Bin, u32, u32) {
        let neg = |g: &Self, id: u32| match g.ops[id as usize] {
            Op::Un(Un::Neg, inner) => Some(inner),
            _ => None,
        };
        let (b, x, y) = match (b, neg(self, x), neg(self, y), self.konst(x), self.konst(y)) {
            (Bin::Add, _, Some(y0), ..) => (Bin::Sub, x, y0),             // x + (-y) = x - y
            (Bin::Add, Some(x0), ..) => (Bin::Sub, y, x0),                // (-x) + y = y - x
            (Bin::Sub, _, Some(y0), ..) => (Bin::Add, x, y0),             // x - (-y) = x + y
            (Bin::Mul | Bin::Div, Some(x0), Some(y0), ..) => (b, x0, y0), // (-x)(-y) = xy, also for /
            (Bin::Mul | Bin::Div, Some(x0), _, _, Some(c)) => (b, x0, self.constant(-c)), // (-x)c = x(-c)
            (Bin::Mul | Bin::Div, _, Some(y0), Some(c), _) => (b, self.constant(-c), y0), // c(-y) = (-c)y
            _ => (b, x, y),
        };
        match (b, self.konst(y).and_then(exact_reciprocal)) {
            (Bin::Div, Some(r)) => (Bin::Mul, x, self.constant(r)), // x / 2^k = x * 2^-k
            _ => (b, x, y),
        }
    }
}

/// `1 / c` if `c` is a power of two (up to sign) whose reciprocal is a normal
/// number: then `x / c` and `x * (1 / c)` round the same real number.
fn exact_reciprocal(c: f64) -> Option<f64> {
    const MANTISSA: u64 = (1 << 52) - 1;
    let r = 1.0 / c;
    (c.is_normal() && r.is_normal() && c.to_bits() & MANTISSA == 0 && r.to_bits() & MANTISSA == 0).then_some(r)
}

thread_local! {
    static GRAPH: RefCell<Option<Graph>> = const { RefCell::new(None) };
}

/// Runs `f` on this thread's graph, if a trace is under way.
#[inline]
fn with_graph<R>(f: impl FnOnce(Option<&mut Graph>) -> R) -> R {
    GRAPH.with(|g| f(g.borrow_mut().as_mut()))
}

// ---------------------------------------------------------------------------
// The traced scalar

/// A traced scalar: a handle to a node of the graph that [`trace`] records on
/// this thread.
///
/// `Copy`, eight bytes: the node id and the id of its trace, so a handle kept
/// beyond its trace (or made by [`Scalar::cst`] outside any) is caught as
/// [`TraceError::ForeignSym`] instead of naming a node of another graph.
///
/// `powi` is expanded into multiplications: `f64::powi` is LLVM's `powi`, which
/// is compiler-builtins' binary method (`r *= a` for each set bit, `a *= a`
/// between bits, `1 / r` for a negative exponent) or, for a constant exponent,
/// the same multiplication tree inlined; the expansion performs exactly these
/// products, and the squares are shared with the rest of the graph.
#[derive(Clone, Copy)]
pub struct Sym {
    id: u32,
    trace: u32,
}

impl fmt::Debug for Sym {
    /// The node id only: formatting must not read values.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Sym(#{})", self.id)
    }
}

impl Sym {
    /// The handle of a `Sym` made outside any trace.
    const DETACHED: Sym = Sym { id: 0, trace: 0 };

    /// Builds a node from the operands' ids; a foreign operand gives a NaN
    /// constant (the trace is failed already, the closure just runs on).
    #[inline]
    fn build<const N: usize>(args: [Sym; N], f: impl FnOnce(&mut Graph, [u32; N]) -> u32) -> Sym {
        with_graph(|g| match g {
            None => Sym::DETACHED,
            Some(g) => {
                let mut ids = [0; N];
                for (id, s) in ids.iter_mut().zip(args) {
                    match g.arg(s) {
                        Some(k) => *id = k,
                        None => {
                            let nan = g.constant(f64::NAN);
                            return g.sym(nan);
                        }
                    }
                }
                let id = f(g, ids);
                g.sym(id)
            }
        })
    }

    fn un(self, u: Un) -> Sym {
        Sym::build([self], |g, [a]| g.unary(u, a))
    }

    fn bin(self, b: Bin, rhs: Sym) -> Sym {
        Sym::build([self, rhs], |g, [x, y]| g.binary(b, x, y))
    }

    fn bin_f64(self, b: Bin, rhs: f64) -> Sym {
        Sym::build([self], |g, [x]| {
            let y = g.constant(rhs);
            g.binary(b, x, y)
        })
    }
}

macro_rules! sym_binop {
    ($tr:ident, $f:ident, $tra:ident, $fa:ident, $op:expr) => {
        impl $tr for Sym {
            type Output = Sym;
            #[inline]
            fn $f(self, rhs: Sym) -> Sym {
                self.bin($op, rhs)
            }
        }
        impl $tr<f64> for Sym {
            type Output = Sym;
            #[inline]
            fn $f(self, rhs: f64) -> Sym {
                self.bin_f64($op, rhs)
            }
        }
        impl $tra for Sym {
            #[inline]
            fn $fa(&mut self, rhs: Sym) {
                *self = self.bin($op, rhs);
            }
        }
    };
}

sym_binop!(Add, add, AddAssign, add_assign, Bin::Add);
sym_binop!(Sub, sub, SubAssign, sub_assign, Bin::Sub);
sym_binop!(Mul, mul, MulAssign, mul_assign, Bin::Mul);
sym_binop!(Div, div, DivAssign, div_assign, Bin::Div);

impl Neg for Sym {
    type Output = Sym;
    #[inline]
    fn neg(self) -> Sym {
        self.un(Un::Neg)
    }
}

impl Scalar for Sym {
    fn cst(v: f64) -> Self {
        with_graph(|g| match g {
            None => Sym::DETACHED,
            Some(g) => {
                let id = g.constant(v);
                g.sym(id)
            }
        })
    }
    /// The value at the trace point; reading a non-constant marks the trace
    /// value-dependent (see the module documentation). NaN for a foreign handle.
    fn re(&self) -> f64 {
        with_graph(|g| match g {
            None => f64::NAN,
            Some(g) => match g.arg(*self) {
                None => f64::NAN,
                Some(a) => {
                    if g.konst(a).is_none() {
                        g.value_reads += 1;
                        g.first_read.get_or_insert(a);
                    }
                    g.values[a as usize]
                }
            },
        })
    }
    fn powi(self, n: i32) -> Self {
        // compiler-builtins' `__powidf2`, operation for operation (see the type's doc)
        let mut base = self;
        let mut acc = Sym::one();
        let mut p = n.unsigned_abs();
        loop {
            if p & 1 != 0 {
                acc *= base; // the first product is `1 * base = base`: folded away
            }
            p >>= 1;
            if p == 0 {
                break;
            }
            base *= base;
        }
        if n < 0 { Sym::one() / acc } else { acc }
    }
    fn powf(self, p: f64) -> Self {
        Sym::build([self], |g, [a]| {
            g.requested += 1;
            match g.konst(a) {
                Some(x) => {
                    g.simplified += 1;
                    g.constant(x.powf(p))
                }
                None => g.intern(Op::Powf(a, p.to_bits())),
            }
        })
    }
    fn sqrt(self) -> Self {
        self.un(Un::Sqrt)
    }
    /// [`crate::scalar::fast_cbrt`], as on `f64`.
    fn cbrt(self) -> Self {
        self.un(Un::Cbrt)
    }
    fn sin(self) -> Self {
        self.un(Un::Sin)
    }
    fn cos(self) -> Self {
        self.un(Un::Cos)
    }
    fn tan(self) -> Self {
        self.un(Un::Tan)
    }
    fn exp(self) -> Self {
        self.un(Un::Exp)
    }
    fn ln(self) -> Self {
        self.un(Un::Ln)
    }
    /// One node (the default branches on the sign of the value): the tape
    /// calls the evaluating scalar's `root`, lane-wise on [`crate::Lanes`].
    fn root(self, n: u32) -> Self {
        match n {
            1 => self,
            2 => self.sqrt(),
            3 => self.cbrt(),
            _ => self.root_node(n),
        }
    }
    /// One node, as [`Sym::root`] (the default reads the sign): a jet's `root(n)`
    /// value part, `powf(1/n)` with the odd sign rule, for every `n`.
    fn root_powf(self, n: u32) -> Self {
        self.root_node(n | ROOT_POWF)
    }
    /// Its own operation, so a tape of jet code keeps `Jet<f64>`'s bits.
    fn cbrt_correctly_rounded(self) -> Self {
        self.un(Un::CbrtCr)
    }
}

// ---------------------------------------------------------------------------
// Tracing

/// Why a function could not be traced. The caller evaluates it untraced instead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TraceError {
    #[error("a trace is already under way on this thread: traces cannot be nested")]
    Nested,
    #[error(
        "the traced code read the value of a traced quantity {reads} time(s) (first: node #{first_node}, {first_op}): \
         it depends on values (branches, value-based choices), so it is not one straight-line program; evaluate it untraced"
    )]
    ValueDependent { reads: usize, first_node: u32, first_op: String },
    #[error(
        "{uses} use(s) of a `Sym` that is not of this trace (kept from an earlier trace, or made outside one): \
         symbols are valid only inside the closure of the trace that made them"
    )]
    ForeignSym { uses: usize },
    #[error("the trace is too large for a tape: {0}")]
    TooLarge(String),
}

impl From<TraceError> for Error {
    fn from(e: TraceError) -> Self {
        Error::NotApplicable(e.to_string())
    }
}

/// Clears this thread's graph when the trace ends, also by a panic of the closure.
struct ActiveTrace;

impl Drop for ActiveTrace {
    fn drop(&mut self) {
        GRAPH.with(|g| *g.borrow_mut() = None);
    }
}

/// Traces `f` at the point `x0` and compiles its outputs to a [`Tape`].
///
/// `f` receives one [`Sym`] per entry of `x0` and returns the outputs (a
/// `Vec`, an array, a slice). Only the closure's own trace may be used in it;
/// see the module documentation for what fails and why.
pub fn trace<O: AsRef<[Sym]>>(x0: &[f64], f: impl FnOnce(&[Sym]) -> O) -> Result<Tape, TraceError> {
    trace_with(x0, TapeOptions::default(), f)
}

/// [`trace`] with the compilation steps chosen (for measurements).
pub fn trace_with<O: AsRef<[Sym]>>(x0: &[f64], options: TapeOptions, f: impl FnOnce(&[Sym]) -> O) -> Result<Tape, TraceError> {
    if x0.len() > u16::MAX as usize {
        return Err(TraceError::TooLarge(format!("{} inputs (at most {})", x0.len(), u16::MAX)));
    }
    let mut id = NEXT_TRACE.fetch_add(1, Ordering::Relaxed);
    if id == 0 {
        id = NEXT_TRACE.fetch_add(1, Ordering::Relaxed); // after 2^32 traces: 0 stays "no trace"
    }
    GRAPH.with(|g| {
        let mut g = g.borrow_mut();
        if g.is_some() {
            return Err(TraceError::Nested);
        }
        *g = Some(Graph::new(id, x0));
        Ok(())
    })?;
    let _active = ActiveTrace;
    let inputs: Vec<Sym> = (0..x0.len() as u32).map(|i| Sym { id: i, trace: id }).collect();
    let out = f(&inputs);
    let Some(mut g) = GRAPH.with(|g| g.borrow_mut().take()) else {
        return Err(TraceError::Nested); // unreachable: only `ActiveTrace` clears the graph
    };
    let outputs: Vec<u32> = out.as_ref().iter().filter_map(|&s| g.arg(s)).collect();
    if g.value_reads > 0 {
        let first = g.first_read.unwrap_or(0);
        return Err(TraceError::ValueDependent {
            reads: g.value_reads,
            first_node: first,
            first_op: format!("{:?}", g.ops[first as usize]),
        });
    }
    if g.foreign > 0 {
        return Err(TraceError::ForeignSym { uses: g.foreign });
    }
    if g.full {
        return Err(TraceError::TooLarge(format!("more than {} nodes", u32::MAX)));
    }
    let tape = compile(&g, &outputs, options);
    g.recycle();
    tape
}

/// A plant's field $\dot x = f(x, u)$ traced at $(x_0, u_0)$ into a tape whose
/// inputs are $[x, u]$ and whose outputs are $\dot x$ (`t` is NaN: only
/// time-invariant plants are traced, see [`crate::Plant::on_symbols`]).
pub fn trace_dynamics(f: &dyn crate::Dynamics<Sym>, x0: &[f64], u0: &[f64]) -> Result<Tape, TraceError> {
    let n = x0.len();
    let xu: Vec<f64> = x0.iter().chain(u0).copied().collect();
    trace(&xu, |s| {
        let mut out = vec![Sym::cst(f64::NAN); n];
        f.xdot(f64::NAN, &s[..n], &s[n..], &mut out);
        out
    })
}

// ---------------------------------------------------------------------------
// The tape

/// Flag on a `root` node's `n`: the node is [`Scalar::root_powf`]`(n)`, not [`Scalar::root`]`(n)`
/// (they differ for `n = 3`: `cbrt` against `powf(1/3)`).
const ROOT_POWF: u32 = 1 << 31;

/// What a `root` node computes, on any scalar: the one definition for the
/// trace point's values, constant folding and the interpreter.
#[inline(always)]
fn root_node<S: Scalar>(x: S, n: u32) -> S {
    if n & ROOT_POWF != 0 { x.root_powf(n & !ROOT_POWF) } else { x.root(n) }
}

impl Sym {
    /// A `root` node for `n` (with or without [`ROOT_POWF`]), folded on a constant.
    fn root_node(self, n: u32) -> Self {
        Sym::build([self], |g, [a]| {
            g.requested += 1;
            match g.konst(a) {
                Some(x) => {
                    g.simplified += 1;
                    g.constant(root_node(x, n))
                }
                None => g.intern(Op::Root(a, n)),
            }
        })
    }
}

/// An opcode of the tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
enum Code {
    Add,
    Sub,
    Mul,
    Div,
    Neg,
    Sqrt,
    Cbrt,
    CbrtCr,
    Sin,
    Cos,
    Tan,
    Exp,
    Ln,
    /// `r[d] = sin r[a]`, `r[b] = cos r[a]`.
    SinCos,
    /// `r[d] = r[a].powf(exps[b])`
    Powf,
    /// `r[d] = r[a].root(roots[b])`
    Root,
    /// `r[d] = r[a] * r[b] + r[c]`: two roundings, the product's then the sum's.
    MulAdd,
    /// `r[d] = r[a] * r[b] - r[c]`
    MulSub,
    /// `r[d] = r[c] - r[a] * r[b]`
    SubMul,
}

const N_CODES: usize = 19;

/// The names reported by [`TapeStats`], in the order of [`Code`].
const CODE_NAMES: [&str; N_CODES] = [
    "add", "sub", "mul", "div", "neg", "sqrt", "cbrt", "cbrt_cr", "sin", "cos", "tan", "exp", "ln", "sin_cos", "powf", "root", "mul_add",
    "mul_sub", "sub_mul",
];

impl Code {
    /// The opcode of a graph node, `None` for inputs and constants (which are registers).
    fn of(op: Op) -> Option<Code> {
        Some(match op {
            Op::Bin(Bin::Add, ..) => Code::Add,
            Op::Bin(Bin::Sub, ..) => Code::Sub,
            Op::Bin(Bin::Mul, ..) => Code::Mul,
            Op::Bin(Bin::Div, ..) => Code::Div,
            Op::Un(Un::Neg, _) => Code::Neg,
            Op::Un(Un::Sqrt, _) => Code::Sqrt,
            Op::Un(Un::Cbrt, _) => Code::Cbrt,
            Op::Un(Un::CbrtCr, _) => Code::CbrtCr,
            Op::Un(Un::Sin, _) => Code::Sin,
            Op::Un(Un::Cos, _) => Code::Cos,
            Op::Un(Un::Tan, _) => Code::Tan,
            Op::Un(Un::Exp, _) => Code::Exp,
            Op::Un(Un::Ln, _) => Code::Ln,
            Op::Powf(..) => Code::Powf,
            Op::Root(..) => Code::Root,
            Op::Input(_) | Op::Const(_) => return None,
        })
    }
}

/// The operands of one instruction, eight bytes: `r[d] = op(r[a], r[b], r[c])`
/// (unused ones 0; `b` is a table index for `Powf` and `Root`, the second
/// destination for `SinCos`). The opcode is its run's.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
struct Instr {
    d: u16,
    a: u16,
    b: u16,
    c: u16,
}

/// How [`trace_with`] compiles a trace; [`trace`] takes the default, all on.
/// The switches let the benchmark (`tests/benches/tape.rs`) measure what each buys.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TapeOptions {
    /// Reorder the instructions into runs of one opcode (see the module documentation).
    pub group_runs: bool,
    /// Fuse a product that only a sum or difference reads into it (`mul_add`,
    /// `mul_sub`, `sub_mul`: the same two roundings, one instruction).
    pub fuse_mul_add: bool,
}

impl Default for TapeOptions {
    fn default() -> Self {
        TapeOptions { group_runs: true, fuse_mul_add: true }
    }
}

/// A compiled straight-line program: see the module documentation.
#[derive(Clone, Debug)]
pub struct Tape {
    id: u64,
    n_inputs: usize,
    /// Registers `0..consts.len()`.
    consts: Vec<f64>,
    /// Consecutive instructions of one opcode: `(opcode, count)`.
    runs: Vec<(Code, u32)>,
    code: Vec<Instr>,
    exps: Vec<f64>,
    roots: Vec<u32>,
    outputs: Vec<u16>,
    n_regs: usize,
    stats: TapeStats,
    /// The program as machine code for [`Batch`] lanes, compiled at the first
    /// run on lanes ([`lane_code`]; `None` where it cannot be had).
    #[cfg(target_arch = "x86_64")]
    lane_code: std::sync::OnceLock<Option<std::sync::Arc<lane_code::LaneCode>>>,
}

/// Sizes of a tape and of the trace it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct TapeStats {
    pub inputs: usize,
    pub outputs: usize,
    pub instructions: usize,
    /// Instruction counts by kind (`"add"`, ..., `"sin_cos"`, `"powf"`, `"root"`,
    /// `"mul_add"`, `"mul_sub"`, `"sub_mul"`), zero counts left out.
    pub by_kind: Vec<(&'static str, usize)>,
    /// Runs of one opcode (the interpreter dispatches once per run).
    pub runs: usize,
    /// Registers used, constants and inputs included.
    pub registers: usize,
    pub constants: usize,
    /// Operations the traced code performed on [`Sym`]s (constants not counted) ...
    pub ops_requested: usize,
    /// ... of which answered by an existing node ...
    pub ops_merged: usize,
    /// ... or by constant folding or an identity.
    pub ops_simplified: usize,
    /// Nodes of the graph (inputs and constants included) ...
    pub nodes: usize,
    /// ... of which reach an output.
    pub nodes_live: usize,
}

impl TapeStats {
    /// The count of one instruction kind (0 if absent or unknown).
    pub fn count(&self, kind: &str) -> usize {
        self.by_kind.iter().find(|(k, _)| *k == kind).map_or(0, |&(_, n)| n)
    }
}

impl fmt::Display for TapeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "tape: {} inputs -> {} outputs, {} instructions in {} runs on {} registers ({} constants)\n\
             trace: {} operations, {} merged by hash-consing, {} simplified; {} nodes, {} live\n\
             instructions:",
            self.inputs,
            self.outputs,
            self.instructions,
            self.runs,
            self.registers,
            self.constants,
            self.ops_requested,
            self.ops_merged,
            self.ops_simplified,
            self.nodes,
            self.nodes_live
        )?;
        for (k, n) in &self.by_kind {
            write!(f, " {k} {n}")?;
        }
        Ok(())
    }
}

/// One instruction before register allocation: its node (or a sin and a cos
/// of one operand, `dst` both), opcode and operand nodes.
struct Step {
    node: Op,
    code: Code,
    dst: [u32; 2],
    args: [u32; 3],
    n_args: usize,
}

impl Step {
    fn args(&self) -> &[u32] {
        &self.args[..self.n_args]
    }

    fn dsts(&self) -> impl Iterator<Item = u32> + '_ {
        self.dst.iter().copied().filter(|&d| d != u32::MAX)
    }
}

/// The live computed nodes in the order built (topological), with a sin and
/// a cos of one operand fused into one step at the first of the two, and (if
/// asked) a product read only by a sum or difference fused into that.
fn steps(g: &Graph, live: &[bool], outputs: &[u32], fuse_mul_add: bool) -> Vec<Step> {
    let n = g.ops.len();
    let mut uses = vec![0u32; n];
    for i in (0..n).filter(|&i| live[i]) {
        let (args, m) = g.ops[i].operands();
        for &a in &args[..m] {
            uses[a as usize] += 1;
        }
    }
    for &o in outputs {
        uses[o as usize] += 2; // an output is never fused away
    }
    let lone_product = |x: u32| match g.ops[x as usize] {
        Op::Bin(Bin::Mul, a, b) if fuse_mul_add && uses[x as usize] == 1 => Some([a, b]),
        _ => None,
    };
    let mut fused = vec![false; n];
    let mut steps = Vec::new();
    for i in 0..n {
        let op = g.ops[i];
        let Some(code) = Code::of(op) else { continue };
        if !live[i] || fused[i] {
            continue;
        }
        let (args, m) = op.operands();
        let step = |code: Code, args: [u32; 3], n_args: usize| Step { node: op, code, dst: [i as u32, u32::MAX], args, n_args };
        let partner = match op {
            Op::Un(Un::Sin, a) => g.find(Op::Un(Un::Cos, a)).map(|c| (i as u32, c, a)),
            Op::Un(Un::Cos, a) => g.find(Op::Un(Un::Sin, a)).map(|s| (s, i as u32, a)),
            _ => None,
        };
        if let Some((s, c, a)) = partner.filter(|&(s, c, _)| live[s as usize] && live[c as usize]) {
            fused[s as usize] = true;
            fused[c as usize] = true;
            steps.push(Step { node: op, code: Code::SinCos, dst: [s, c], args: [a, 0, 0], n_args: 1 });
            continue;
        }
        // (product, other operand, opcode); `x + a*b` is `a*b + x`, the sum being commutative
        let fusion = match op {
            Op::Bin(Bin::Add, x, y) => {
                lone_product(x).map(|p| (x, p, y, Code::MulAdd)).or(lone_product(y).map(|p| (y, p, x, Code::MulAdd)))
            }
            Op::Bin(Bin::Sub, x, y) => {
                lone_product(x).map(|p| (x, p, y, Code::MulSub)).or(lone_product(y).map(|p| (y, p, x, Code::SubMul)))
            }
            _ => None,
        };
        match fusion {
            Some((product, [a, b], c, code)) => {
                fused[product as usize] = true; // built earlier: its step is dropped below
                steps.push(step(code, [a, b, c], 3));
            }
            None => steps.push(step(code, [args[0], args[1], 0], m)),
        }
    }
    steps.retain(|st| st.code != Code::Mul || !fused[st.dst[0] as usize]);
    steps
}

/// Reorders the steps (a topological order still) into long runs of one
/// opcode: greedy list scheduling that keeps to the current opcode while one
/// of its steps is ready, taking them in the order they became ready (which
/// interleaves independent chains: 5-8% faster than in the order built), and
/// otherwise switches to the opcode with the most ready steps (about as fast
/// as the earliest one's, with fewer registers).
fn schedule(n_nodes: usize, steps: Vec<Step>) -> Vec<Step> {
    use std::collections::VecDeque;
    let mut producer = vec![usize::MAX; n_nodes];
    for (k, st) in steps.iter().enumerate() {
        for d in st.dsts() {
            producer[d as usize] = k;
        }
    }
    // Each step's distinct producers, and the consumers of each step in one
    // flat array (`consumer_list[first[p]..first[p + 1]]`): a vector per step
    // was most of the allocations of a small trace.
    let mut waiting = vec![0usize; steps.len()];
    let mut producers = vec![[usize::MAX; 3]; steps.len()];
    let mut first = vec![0usize; steps.len() + 1];
    for (k, st) in steps.iter().enumerate() {
        for (j, &x) in st.args().iter().enumerate() {
            let p = producer[x as usize];
            if p != usize::MAX && !producers[k].contains(&p) {
                producers[k][j] = p;
                waiting[k] += 1;
                first[p + 1] += 1;
            }
        }
    }
    for p in 0..steps.len() {
        first[p + 1] += first[p];
    }
    let mut fill = first.clone();
    let mut consumer_list = vec![0usize; first[steps.len()]];
    for (k, ps) in producers.iter().enumerate() {
        for &p in ps.iter().filter(|&&p| p != usize::MAX) {
            consumer_list[fill[p]] = k;
            fill[p] += 1;
        }
    }
    let consumers = |p: usize| &consumer_list[first[p]..first[p + 1]];
    let mut ready: Vec<VecDeque<usize>> = vec![VecDeque::new(); N_CODES];
    for (k, st) in steps.iter().enumerate() {
        if waiting[k] == 0 {
            ready[st.code as usize].push_back(k);
        }
    }
    let mut order = Vec::with_capacity(steps.len());
    let mut cur = 0;
    while let Some(k) = ready[cur].pop_front().or_else(|| {
        cur = (0..N_CODES).max_by_key(|&q| ready[q].len())?;
        ready[cur].pop_front()
    }) {
        order.push(k);
        for &c in consumers(k) {
            waiting[c] -= 1;
            if waiting[c] == 0 {
                ready[steps[c].code as usize].push_back(c);
            }
        }
    }
    debug_assert_eq!(order.len(), steps.len(), "the steps are topologically sorted");
    let mut steps: Vec<Option<Step>> = steps.into_iter().map(Some).collect();
    order.into_iter().filter_map(|k| steps[k].take()).collect()
}

const NO_USE: usize = usize::MAX;
const FOREVER: usize = usize::MAX - 1;

/// Dead-code elimination, fusion, scheduling, and register allocation by liveness.
fn compile(g: &Graph, outputs: &[u32], options: TapeOptions) -> Result<Tape, TraceError> {
    let n = g.ops.len();
    let mut live = vec![false; n];
    for &o in outputs {
        live[o as usize] = true;
    }
    for i in (0..n).rev() {
        if live[i] {
            let (args, k) = g.ops[i].operands();
            for &a in &args[..k] {
                live[a as usize] = true;
            }
        }
    }
    let mut steps = steps(g, &live, outputs, options.fuse_mul_add);
    if options.group_runs {
        steps = schedule(n, steps);
    }

    let mut last = vec![NO_USE; n];
    for (k, st) in steps.iter().enumerate() {
        for &a in st.args() {
            last[a as usize] = k;
        }
    }
    for &o in outputs {
        last[o as usize] = FOREVER;
    }

    // Registers: constants, then inputs, then temporaries.
    let mut reg = vec![u32::MAX; n];
    let mut consts = Vec::new();
    for i in 0..n {
        if let (true, Op::Const(b)) = (live[i], g.ops[i]) {
            reg[i] = consts.len() as u32;
            consts.push(f64::from_bits(b));
        }
    }
    let nc = consts.len();
    let mut free: Vec<u32> = Vec::new();
    for i in 0..g.n_inputs {
        reg[i] = (nc + i) as u32;
        if last[i] == NO_USE {
            free.push(reg[i]); // an unused input's register is free from the start
        }
    }
    free.reverse(); // lowest first
    let mut n_regs = nc + g.n_inputs;
    let mut exps: Vec<f64> = Vec::new();
    let mut roots: Vec<u32> = Vec::new();
    let mut code = Vec::with_capacity(steps.len());
    let mut runs: Vec<(Code, u32)> = Vec::new();
    for (k, st) in steps.iter().enumerate() {
        let args = st.args();
        let mut a = [0u16; 3];
        for (j, &x) in args.iter().enumerate() {
            a[j] = reg[x as usize] as u16; // < n_regs <= 65536, checked below
        }
        // Operands whose last reader is this step free their registers before the
        // destinations are allocated: the interpreter reads before it writes.
        for (j, &x) in args.iter().enumerate() {
            if last[x as usize] == k && !matches!(g.ops[x as usize], Op::Const(_)) && !args[..j].contains(&x) {
                free.push(reg[x as usize]);
            }
        }
        for d in st.dsts() {
            reg[d as usize] = free.pop().unwrap_or_else(|| {
                n_regs += 1;
                (n_regs - 1) as u32
            });
        }
        let b = match (st.code, st.node) {
            (Code::SinCos, _) => reg[st.dst[1] as usize] as u16,
            (Code::Powf, Op::Powf(_, p)) => {
                exps.push(f64::from_bits(p));
                (exps.len() - 1) as u16
            }
            (Code::Root, Op::Root(_, r)) => {
                roots.push(r);
                (roots.len() - 1) as u16
            }
            _ => a[1],
        };
        code.push(Instr { d: reg[st.dst[0] as usize] as u16, a: a[0], b, c: a[2] });
        match runs.last_mut() {
            Some((c, len)) if *c == st.code => *len += 1,
            _ => runs.push((st.code, 1)),
        }
    }
    if n_regs > MAX_FILE {
        return Err(TraceError::TooLarge(format!("{n_regs} registers (at most {MAX_FILE})")));
    }
    if exps.len() > 1 << 16 || roots.len() > 1 << 16 {
        return Err(TraceError::TooLarge(format!("{} powf and {} root instructions (at most 65536 each)", exps.len(), roots.len())));
    }

    let mut counts = [0usize; N_CODES];
    for &(c, len) in &runs {
        counts[c as usize] += len as usize;
    }
    let mut by_kind = Vec::new();
    for (k, &c) in counts.iter().enumerate() {
        if c > 0 {
            by_kind.push((CODE_NAMES[k], c));
        }
    }
    let stats = TapeStats {
        inputs: g.n_inputs,
        outputs: outputs.len(),
        instructions: code.len(),
        by_kind,
        runs: runs.len(),
        registers: n_regs,
        constants: nc,
        ops_requested: g.requested,
        ops_merged: g.merged,
        ops_simplified: g.simplified,
        nodes: n,
        nodes_live: live.iter().filter(|&&l| l).count(),
    };
    Ok(Tape {
        id: NEXT_TAPE.fetch_add(1, Ordering::Relaxed),
        n_inputs: g.n_inputs,
        consts,
        runs,
        code,
        exps,
        roots,
        outputs: outputs.iter().map(|&o| reg[o as usize] as u16).collect(),
        n_regs,
        stats,
        #[cfg(target_arch = "x86_64")]
        lane_code: std::sync::OnceLock::new(),
    })
}

/// The largest register file: register numbers are 16 bits.
const MAX_FILE: usize = 1 << 16;

/// The register file of one scalar type, reusable across calls (and tapes:
/// it is rebound, reallocating, when handed a different tape).
#[derive(Clone, Debug)]
pub struct Scratch<S> {
    tape: u64,
    regs: Vec<S>,
}

impl<S: Scalar> Default for Scratch<S> {
    fn default() -> Self {
        Scratch { tape: 0, regs: Vec::new() }
    }
}

impl<S: Scalar> Scratch<S> {
    pub fn new() -> Self {
        Self::default()
    }

    /// The register file for `tape`, its constants loaded.
    #[inline]
    fn bind(&mut self, tape: &Tape) -> &mut [S] {
        if self.tape != tape.id {
            self.regs.clear();
            self.regs.extend(tape.consts.iter().map(|&c| S::cst(c)));
            self.regs.resize(tape.file_len(), S::zero());
            self.tape = tape.id;
        }
        &mut self.regs
    }
}

/// A register file on [`Batch`] lanes for a family of tapes with the same
/// program ([`Tape::same_program`]): lane `l` holds tape `l`'s constants and its
/// own trailing inputs (per-model values such as gains), so one run of the
/// program evaluates every lane's own tape, bit for bit as [`Tape::eval`] of
/// that tape would.
pub struct LaneFile {
    tape: std::sync::Arc<Tape>,
    regs: Vec<Batch>,
    /// The trailing inputs of every lane (copied in at each run: the
    /// program may reuse an input's register once the input is read).
    fixed: Vec<Batch>,
}

impl LaneFile {
    /// A file for `tape`'s program whose last `n_fixed` inputs are per-lane
    /// values ([`LaneFile::load_lane`]), every lane loaded with `tape`'s
    /// constants and NaN fixed inputs.
    pub fn new(tape: std::sync::Arc<Tape>, n_fixed: usize) -> Self {
        let mut regs: Vec<Batch> = tape.consts.iter().map(|&c| Batch::splat(c)).collect();
        regs.resize(tape.file_len(), Batch::splat(0.0));
        let fixed = vec![Batch::splat(f64::NAN); n_fixed.min(tape.n_inputs)];
        LaneFile { tape, regs, fixed }
    }

    pub fn tape(&self) -> &Tape {
        &self.tape
    }

    /// Loads lane `l` with `tape`'s constants and the trailing inputs `fixed`
    /// (inputs `n_inputs - fixed.len()..`). `false` (lane unchanged) unless
    /// `tape` runs this file's program with as many fixed inputs.
    pub fn load_lane(&mut self, l: usize, tape: &Tape, fixed: &[f64]) -> bool {
        if !self.tape.same_program(tape) || fixed.len() != self.fixed.len() {
            return false;
        }
        for (r, &c) in self.regs.iter_mut().zip(&tape.consts) {
            r.0[l] = c;
        }
        for (r, &v) in self.fixed.iter_mut().zip(fixed) {
            r.0[l] = v;
        }
        true
    }

    /// Runs the program with the leading inputs `x` (the trailing ones as
    /// loaded) into `out`; NaN outputs on a dimension mismatch (`x` and the
    /// loaded inputs not the tape's inputs).
    pub fn eval(&mut self, x: &[Batch], out: &mut [Batch]) {
        self.eval_split(x, out, &mut []);
    }

    /// [`LaneFile::eval`] with the outputs written to `head` and then `tail`
    /// (e.g. a closed loop's inputs $u$ and field $\dot x$), without a buffer between.
    pub fn eval_split(&mut self, x: &[Batch], head: &mut [Batch], tail: &mut [Batch]) {
        let t = &*self.tape;
        if x.len() + self.fixed.len() != t.n_inputs || head.len() + tail.len() != t.outputs.len() {
            head.fill(Batch::splat(f64::NAN));
            tail.fill(Batch::splat(f64::NAN));
            return;
        }
        let nc = t.consts.len();
        self.regs[nc..nc + x.len()].copy_from_slice(x);
        self.regs[nc + x.len()..nc + t.n_inputs].copy_from_slice(&self.fixed);
        t.run(&mut self.regs);
        for (o, &k) in head.iter_mut().chain(tail.iter_mut()).zip(&t.outputs) {
            *o = self.regs[k as usize];
        }
    }
}

impl Tape {
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    pub fn stats(&self) -> &TapeStats {
        &self.stats
    }

    /// The tape's constants (registers `0..n`, in order).
    pub fn constants(&self) -> &[f64] {
        &self.consts
    }

    /// Whether `other` runs the same program: the same instructions on the same
    /// registers, inputs and outputs, with as many constants, whose values may
    /// differ. Two models of one family traced by the same code (a robot with
    /// another stiffness) give such tapes, unless a parameter's value changed
    /// what the tracer simplified (a zero or a one, two equal constants merged).
    /// Then [`LaneFile`] evaluates them together, each lane with its own constants.
    pub fn same_program(&self, other: &Tape) -> bool {
        self.n_inputs == other.n_inputs
            && self.consts.len() == other.consts.len()
            && self.n_regs == other.n_regs
            && self.runs == other.runs
            && self.code == other.code
            && self.exps.iter().map(|e| e.to_bits()).eq(other.exps.iter().map(|e| e.to_bits()))
            && self.roots == other.roots
            && self.outputs == other.outputs
    }

    /// A scratch bound to this tape (the first [`Tape::eval`] would bind it otherwise).
    pub fn scratch<S: Scalar>(&self) -> Scratch<S> {
        let mut s = Scratch::new();
        s.bind(self);
        s
    }

    /// Evaluates the tape at `x` into `out` with the operations of `S`; no
    /// allocation once `scratch` is bound to this tape.
    pub fn eval<S: Scalar>(&self, x: &[S], out: &mut [S], scratch: &mut Scratch<S>) -> Result<(), Error> {
        self.eval_by(x, out, scratch, Self::run)
    }

    /// [`Tape::eval`] by the interpreter on every scalar, [`Batch`] included
    /// (which [`Tape::eval`] runs as lane code where it can): the baseline of
    /// the lane code's benchmark, with the same results.
    pub fn eval_interpreted<S: Scalar>(&self, x: &[S], out: &mut [S], scratch: &mut Scratch<S>) -> Result<(), Error> {
        self.eval_by(x, out, scratch, Self::interpret)
    }

    /// Inputs in, `run` on the register file, outputs out.
    fn eval_by<S: Scalar>(&self, x: &[S], out: &mut [S], scratch: &mut Scratch<S>, run: fn(&Self, &mut [S])) -> Result<(), Error> {
        self.check_dims(x.len(), out.len())?;
        let r = scratch.bind(self);
        let nc = self.consts.len();
        r[nc..nc + self.n_inputs].copy_from_slice(x);
        run(self, r);
        for (o, &k) in out.iter_mut().zip(&self.outputs) {
            *o = r[k as usize];
        }
        Ok(())
    }

    fn check_dims(&self, n_x: usize, n_out: usize) -> Result<(), Error> {
        if n_x != self.n_inputs {
            return Err(Error::Dimension { key: "tape input".into(), expected: self.n_inputs, got: n_x });
        }
        if n_out != self.outputs.len() {
            return Err(Error::Dimension { key: "tape output".into(), expected: self.outputs.len(), got: n_out });
        }
        Ok(())
    }

    /// [`Tape::eval`] on `f64` into a new vector (allocates: for tests and one-off use).
    pub fn eval_f64(&self, x: &[f64]) -> Result<Vec<f64>, Error> {
        let mut out = vec![0.0; self.outputs.len()];
        self.eval(x, &mut out, &mut Scratch::new())?;
        Ok(out)
    }

    /// The register file's length: a power of two of at least 256, so that
    /// the interpreter's register numbers, masked to it, need no bounds checks.
    fn file_len(&self) -> usize {
        FILE_LENS.into_iter().find(|&n| n >= self.n_regs).unwrap_or(MAX_FILE)
    }

    /// Runs the code on a register file of [`Tape::file_len`] entries: on
    /// [`Batch`] lanes as machine code where the CPU allows ([`lane_code`]),
    /// else (and on every other scalar) by the interpreter.
    fn run<S: Scalar>(&self, r: &mut [S]) {
        #[cfg(target_arch = "x86_64")]
        if std::any::TypeId::of::<S>() == std::any::TypeId::of::<Batch>() && lane_code::enabled() {
            // SAFETY: `S` is `Batch` (same type id), so the slice is one of `Batch`.
            let lanes = unsafe { &mut *(r as *mut [S] as *mut [Batch]) };
            if let Some(code) = self.lane_code.get_or_init(|| lane_code::for_program(self))
                && code.run(lanes)
            {
                return;
            }
        }
        self.interpret(r);
    }

    /// [`Tape::run`] by the interpreter.
    fn interpret<S: Scalar>(&self, r: &mut [S]) {
        macro_rules! sized {
            ($($n:literal)*) => {
                match r.len() {
                    $($n => if let Ok(r) = <&mut [S; $n]>::try_from(&mut *r) { return self.run_on(r) },)*
                    _ => {}
                }
            };
        }
        sized!(256 1024 4096 16384 65536); // FILE_LENS
        unreachable!("`Scratch::bind` makes files of `FILE_LENS` entries");
    }

    /// The interpreter: one dispatch per run, then a tight loop over its
    /// instructions. Masking with `N - 1` changes no register number (all are
    /// below `n_regs <= N`) and lets the compiler drop the bounds checks
    /// (measured: 8% of the time on `f64`, 14% on `Batch`, for the benchmark's recurrence).
    #[inline]
    fn run_on<S: Scalar, const N: usize>(&self, r: &mut [S; N]) {
        let mut code = &self.code[..];
        for &(op, len) in &self.runs {
            let (seg, rest) = code.split_at(len as usize);
            code = rest;
            macro_rules! each {
                (|$a:ident, $b:ident, $c:ident| $e:expr) => {
                    for &Instr { d, a, b, c } in seg {
                        let ($a, $b, $c) = (a as usize & (N - 1), b as usize & (N - 1), c as usize & (N - 1));
                        r[d as usize & (N - 1)] = $e;
                    }
                };
            }
            match op {
                Code::Add => each!(|a, b, _c| r[a] + r[b]),
                Code::Sub => each!(|a, b, _c| r[a] - r[b]),
                Code::Mul => each!(|a, b, _c| r[a] * r[b]),
                Code::Div => each!(|a, b, _c| r[a] / r[b]),
                Code::Neg => each!(|a, _b, _c| -r[a]),
                Code::Sqrt => each!(|a, _b, _c| r[a].sqrt()),
                Code::Cbrt => each!(|a, _b, _c| r[a].cbrt()),
                Code::CbrtCr => each!(|a, _b, _c| r[a].cbrt_correctly_rounded()),
                Code::Sin => each!(|a, _b, _c| r[a].sin()),
                Code::Cos => each!(|a, _b, _c| r[a].cos()),
                Code::Tan => each!(|a, _b, _c| r[a].tan()),
                Code::Exp => each!(|a, _b, _c| r[a].exp()),
                Code::Ln => each!(|a, _b, _c| r[a].ln()),
                Code::SinCos => each!(|a, b, _c| {
                    let (s, c) = r[a].sin_cos();
                    r[b] = c;
                    s
                }),
                Code::Powf => {
                    for &Instr { d, a, b, .. } in seg {
                        r[d as usize & (N - 1)] = r[a as usize & (N - 1)].powf(self.exps[b as usize]);
                    }
                }
                Code::Root => {
                    for &Instr { d, a, b, .. } in seg {
                        r[d as usize & (N - 1)] = root_node(r[a as usize & (N - 1)], self.roots[b as usize]);
                    }
                }
                Code::MulAdd => each!(|a, b, c| r[a] * r[b] + r[c]),
                Code::MulSub => each!(|a, b, c| r[a] * r[b] - r[c]),
                Code::SubMul => each!(|a, b, c| r[c] - r[a] * r[b]),
            }
        }
    }
}

const FILE_LENS: [usize; 5] = [256, 1024, 4096, 16384, MAX_FILE];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Batch, Dual64, LANES, Lanes};

    /// xorshift64*: uniform in [-1, 1).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        fn point(&mut self, n: usize, scale: f64) -> Vec<f64> {
            (0..n).map(|_| scale * self.next()).collect()
        }
    }

    /// Equal as the module promises: `==` (so up to the sign of zero), or both NaN.
    fn same(a: f64, b: f64) -> bool {
        a == b || (a.is_nan() && b.is_nan())
    }

    /// Traces `f` at `x0`, then checks the tape against `f` on `f64` at `x0` and at `n` random points.
    fn check_traced<const M: usize>(
        name: &str,
        n_in: usize,
        scale: f64,
        n: usize,
        f: impl Fn(&[Sym]) -> [Sym; M],
        g: impl Fn(&[f64]) -> [f64; M],
    ) -> Tape {
        let mut rng = Rng(0x1234_5678 ^ n_in as u64);
        let x0 = rng.point(n_in, scale);
        let tape = trace(&x0, |x| f(x)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let mut scratch = Scratch::new();
        let mut out = [0.0; M];
        for k in 0..=n {
            let x = if k == 0 { x0.clone() } else { rng.point(n_in, scale) };
            tape.eval(&x, &mut out, &mut scratch).unwrap();
            let want = g(&x);
            for j in 0..M {
                assert!(same(out[j], want[j]), "{name}: output {j} at {x:?}: tape {} direct {}", out[j], want[j]);
            }
        }
        tape
    }

    fn rational<S: Scalar>(x: &[S]) -> [S; 2] {
        let (a, b, c) = (x[0], x[1], x[2]);
        let p = a * b - c * 3.0 + (a - b) / (c * c + 1.0);
        let q = -(-p) * 2.5 - S::cst(1.0) / (a * a + b * b + 0.5);
        [p * q + a.powi(3) - b.powi(-2) + c.powi(0) + a.powi(7) * b.powi(12), (q - p).recip()]
    }

    fn transcendental<S: Scalar>(x: &[S]) -> [S; 3] {
        let (a, b) = (x[0], x[1]);
        let (s, c) = (a * 2.0).sin_cos();
        let r = (b * b + 1.0).sqrt() + (a - b).cbrt() + b.tan() * 0.1 + (a * 0.5).exp() - (b * b + 0.25).ln();
        let roots = a.root(5) + b.root(4).exp() + a.pow_ratio(2, 3) - b.pow_ratio(5, 3) + (b * b + 1.0).powf(0.37);
        [s * c + r, s.sin() + c.cos() + roots, a.sin() * a.cos() + (a * 2.0).cos()]
    }

    /// Taylor coefficients $x_0..x_{K-1}$ of the flow of a chain of $N$ pendula,
    /// $\ddot q_i = -\sin q_i + \kappa(q_{i-1} - 2q_i + q_{i+1}) - d\,\dot q_i\cos q_i$,
    /// by the recurrences for products and for $\sin$/$\cos$ of a series
    /// ($s_k = \frac1k\sum_j j u_j c_{k-j}$, $c_k = -\frac1k\sum_j j u_j s_{k-j}$), with
    /// `picard` > 0 Picard sweeps over whole series instead (recomputing the converged
    /// coefficients, as a Picard iteration on jets does: hash-consing merges them).
    /// Inputs $(q, \dot q)$ ($2N$), outputs a combination of the coefficients and a nonlinear one.
    pub(crate) fn pendula<S: Scalar, const N: usize, const K: usize>(x: &[S], picard: usize) -> [S; 2] {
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

    #[test]
    fn traced_equals_direct_on_rational_code() {
        let t = check_traced("rational", 3, 2.0, 200, rational::<Sym>, rational::<f64>);
        // `-(-p)` and `c.powi(0)` (= 1, a constant) cost nothing; `a.powi(7)`'s squares are shared
        assert_eq!(t.stats().count("neg"), 0, "{}", t.stats());
    }

    #[test]
    fn traced_equals_direct_on_transcendental_code() {
        let t = check_traced("transcendental", 2, 3.0, 500, transcendental::<Sym>, transcendental::<f64>);
        // `(2a).sin_cos()` and `a.sin()` with `a.cos()` fuse; `(2a).cos()` is the fused cos
        assert_eq!(t.stats().count("sin_cos"), 2, "{}", t.stats());
        assert_eq!(t.stats().count("root"), 2, "{}", t.stats()); // root(5) and root(4); pow_ratio(_, 3) is cbrt
    }

    /// Jet code on `Jet<Sym>` reproduces `Jet<f64>` bit for bit, including the
    /// value parts a jet computes by `cbrt_correctly_rounded` (its `cbrt`) and by
    /// `root_powf` (its `root(3)`, `root(5)`, with the odd sign rule): each is its
    /// own operation on the tape, not the scalar's `cbrt`/`root`, and neither reads a value.
    #[test]
    fn jets_of_symbols_reproduce_jets_of_f64() {
        use crate::Jet;
        fn jet_code<S: Scalar>(x: &[S]) -> [S; 6] {
            // a(0) in [2, 8] (cbrt of a positive series), b(0) in [-7, -1] (odd roots of a negative one)
            let mut a = Jet::from_coeffs(&[x[0] + 5.0, x[1], S::zero(), S::zero(), S::zero(), S::zero()]);
            a.set_coeff(2, x[1] * 0.5);
            let b = Jet::from_coeffs(&[x[1] - 4.0, x[0], x[0] * x[1], S::zero(), S::zero(), S::zero()]);
            let y = a.cbrt() * b.root(5) + (a * b).root(3) - b.sin() * a.exp();
            std::array::from_fn(|k| y.coeff(k))
        }
        let t = check_traced("jet roots", 2, 3.0, 300, jet_code::<Sym>, jet_code::<f64>);
        assert_eq!(t.stats().count("cbrt_cr"), 1, "{}", t.stats());
        assert_eq!(t.stats().count("cbrt"), 0, "{}", t.stats());
        assert_eq!(t.stats().count("root"), 2, "{}", t.stats());
        let r = crate::trace::trace(&[1.0], |x| [x[0].root_powf(3), x[0].cbrt_correctly_rounded()]).unwrap();
        for v in [-27.5, -1e-300, 0.3, 8.0, 1e10] {
            let out = r.eval_f64(&[v]).unwrap();
            assert_eq!(out[0].to_bits(), v.root_powf(3).to_bits(), "root_powf(3) of {v}");
            assert_eq!(out[1].to_bits(), f64::cbrt(v).to_bits(), "cbrt_correctly_rounded of {v}");
        }
    }

    #[test]
    fn traced_equals_direct_on_a_taylor_recurrence() {
        let t = check_traced("pendula", 8, 1.0, 100, |x| pendula::<Sym, 4, 8>(x, 0), |x| pendula::<f64, 4, 8>(x, 0));
        assert!(t.stats().instructions > 500, "{}", t.stats());
        assert_eq!(t.stats().count("sin_cos"), 4, "{}", t.stats());
    }

    /// A Picard iteration recomputes converged coefficients: the direct code
    /// does 8 sweeps, the tape the work of one (all but the last sweep's new
    /// coefficient are merged), and gives the direct code's bits.
    #[test]
    fn hash_consing_merges_the_repeated_picard_sweeps() {
        let one = check_traced("series", 8, 1.0, 20, |x| pendula::<Sym, 4, 8>(x, 0), |x| pendula::<f64, 4, 8>(x, 0));
        let sweeps = check_traced("picard", 8, 1.0, 20, |x| pendula::<Sym, 4, 8>(x, 8), |x| pendula::<f64, 4, 8>(x, 8));
        let (a, b) = (one.stats(), sweeps.stats());
        // (not 8x: the early sweeps multiply by zero coefficients, which is folded)
        assert!(b.ops_requested > 3 * a.ops_requested, "{a}\n{b}");
        // the same live program: sweep m makes coefficient m + 1 exact and the
        // later ones of sweep 8 are the recurrence's, node for node
        assert_eq!(a.instructions, b.instructions, "{a}\n{b}");
        assert!(b.ops_merged + b.ops_simplified > b.ops_requested / 2, "{b}");
    }

    /// Hundreds of operations, most repeated: the node count is that of the distinct ones.
    #[test]
    fn hash_consing_counts_distinct_nodes() {
        fn f<S: Scalar>(x: &[S]) -> S {
            let mut acc = S::zero();
            for k in 0..100 {
                let a = x[0] * x[1]; // 100 requests, 1 node
                let b = (x[1] * x[0]).sin(); // commuted: the same product; 1 sin node
                let w = (k % 10) as f64 + 2.0; // 10 distinct constants 2..11
                acc += b * w + a; // b * w and b * w + a: 10 distinct nodes each; the accumulations all distinct
            }
            acc
        }
        let t = check_traced("repeated", 2, 1.0, 50, |x| [f(x)], |x| [f(x)]);
        let s = t.stats();
        assert_eq!(s.ops_requested, 100 * 6, "{s}");
        // nodes: 2 inputs, the zero, 10 constants, x0*x1, its sin, 10 products b*w, 10 sums
        // b*w + a, 100 accumulations less the first (0 + _, simplified away)
        assert_eq!(s.nodes, 2 + 1 + 10 + 1 + 1 + 10 + 10 + 99, "{s}");
        assert_eq!(s.ops_simplified, 1, "{s}");
        assert_eq!(s.ops_merged, 99 + 100 + 99 + 90 + 90, "{s}"); // x1*x0 merges with x0*x1 from the first iteration on
        // x0*x1, sin, the 10 products b*w fused into their sums b*w + a, the 99 accumulations
        assert_eq!(s.instructions, 1 + 1 + 10 + 99, "{s}");
        assert_eq!(s.count("mul_add"), 10, "{s}");
        assert_eq!(s.constants, 10, "{s}"); // the zero is dead
        // a chain: a handful of registers, however long the program
        assert!(s.registers <= 10 + 2 + 14, "{s}");
    }

    #[test]
    #[allow(clippy::neg_multiply)] // the direct code must perform the multiplication by -1 the rule removes
    fn each_simplification_rule() {
        // (rule, traced, direct, instructions left) on one input
        type Case = (&'static str, fn(Sym) -> Sym, fn(f64) -> f64, usize);
        let cases: [Case; 16] = [
            ("x + 0", |x| x + 0.0, |x| x + 0.0, 0),
            ("0 + x", |x| Sym::zero() + x, |x| 0.0 + x, 0),
            ("x + (-0)", |x| x + -0.0, |x| x + -0.0, 0),
            ("x - 0", |x| x - 0.0, |x| x - 0.0, 0),
            ("x * 1", |x| x * 1.0, |x| x * 1.0, 0),
            ("1 * x", |x| Sym::one() * x, |x| 1.0 * x, 0),
            ("x / 1", |x| x / 1.0, |x| x / 1.0, 0),
            ("-(-x)", |x| -(-x), |x| -(-x), 0),
            ("x * 0", |x| x * 0.0, |x| x * 0.0, 0),
            ("0 * x", |x| Sym::zero() * x, |x| 0.0 * x, 0),
            ("0 - x", |x| Sym::zero() - x, |x| 0.0 - x, 1),
            ("x * -1", |x| x * -1.0, |x| x * -1.0, 1),
            ("-1 * x", |x| Sym::cst(-1.0) * x, |x| -1.0 * x, 1),
            ("0 - (-x)", |x| Sym::zero() - (-x), |x| 0.0 - (-x), 0), // -(-x) = x; the -x built on the way is dead
            ("x * 2 (no rule)", |x| x * 2.0, |x| x * 2.0, 1),
            ("x / -1", |x| x / -1.0, |x| x / -1.0, 1), // x * -1 (a power of two), then -x
        ];
        for (rule, f, g, left) in cases {
            let tape = trace(&[0.75], |x| [f(x[0])]).unwrap();
            assert_eq!(tape.stats().instructions, left, "{rule}: {}", tape.stats());
            for x in [0.75, -3.5, 1e-300, 2.0, -0.0, 0.0] {
                let got = tape.eval_f64(&[x]).unwrap()[0];
                assert!(got == g(x), "{rule} at {x}: {got} vs {}", g(x)); // `==`: up to the sign of zero
            }
        }
        // `0 - (-x)`: the negation built for it is the `-x` already there
        let tape = trace(&[0.5], |x| [Sym::zero() - (-x[0]), -x[0]]).unwrap();
        assert_eq!(tape.stats().instructions, 1, "{}", tape.stats());
    }

    /// The rewrites are exact for every input, bit for bit (zeros' signs,
    /// infinities, subnormals, overflow; NaN is only required to stay NaN).
    #[test]
    fn each_rewrite_is_exact_bit_for_bit() {
        // (rule, traced, direct, instructions left, one of them `kind`) on two inputs
        type Case = (&'static str, fn(Sym, Sym) -> Sym, fn(f64, f64) -> f64, usize, &'static str);
        let cases: [Case; 12] = [
            ("x + (-y) = x - y", |x, y| x + (-y), |x, y| x + (-y), 1, "sub"),
            ("(-x) + y = y - x", |x, y| -x + y, |x, y| -x + y, 1, "sub"),
            ("x - (-y) = x + y", |x, y| x - (-y), |x, y| x - (-y), 1, "add"),
            ("(-x)(-y) = xy", |x, y| -x * -y, |x, y| -x * -y, 1, "mul"),
            ("(-x)/(-y) = x/y", |x, y| -x / -y, |x, y| -x / -y, 1, "div"),
            ("(-x) 3 = x (-3)", |x, _| -x * 3.0, |x, _| -x * 3.0, 1, "mul"),
            ("3 (-y) = (-3) y", |_, y| Sym::cst(3.0) * -y, |_, y| 3.0 * -y, 1, "mul"),
            ("(-x) / 3 = x / (-3)", |x, _| -x / 3.0, |x, _| -x / 3.0, 1, "div"),
            ("3 / (-y) = (-3) / y", |_, y| Sym::cst(3.0) / -y, |_, y| 3.0 / -y, 1, "div"),
            ("x / 4 = x * 0.25", |x, _| x / 4.0, |x, _| x / 4.0, 1, "mul"),
            ("x / 2^-1000 = x * 2^1000", |x, _| x / 2f64.powi(-1000), |x, _| x / 2f64.powi(-1000), 1, "mul"),
            ("x / 2^1023 (reciprocal subnormal: kept)", |x, _| x / 2f64.powi(1023), |x, _| x / 2f64.powi(1023), 1, "div"),
        ];
        let special =
            [0.0, -0.0, 1.0, -2.5, 3.0, 1e-310, -5e-324, 1e308, -1e308, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, f64::MIN_POSITIVE];
        for (rule, f, g, left, kind) in cases {
            let tape = trace(&[0.75, 1.5], |x| [f(x[0], x[1])]).unwrap();
            let st = tape.stats();
            assert!(st.instructions == left && st.count(kind) == 1, "{rule}: {st}");
            for x in special {
                for y in special {
                    let (got, want) = (tape.eval_f64(&[x, y]).unwrap()[0], g(x, y));
                    assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "{rule} at ({x}, {y}): {got} vs {want}");
                }
            }
        }
    }

    /// Scheduling and fusion change neither the results (bit for bit) nor the
    /// meaning: the same Taylor recurrence through every combination of options.
    #[test]
    fn options_do_not_change_the_bits() {
        let f = |x: &[Sym]| pendula::<Sym, 4, 8>(x, 0);
        let all = [(false, false), (false, true), (true, false), (true, true)]
            .map(|(group_runs, fuse_mul_add)| trace_with(&[0.2; 8], TapeOptions { group_runs, fuse_mul_add }, f).unwrap());
        let (plain, best) = (all[0].stats(), all[3].stats());
        assert!(best.runs * 5 < plain.runs && best.instructions < plain.instructions, "{plain}\n{best}");
        assert_eq!(plain.count("mul_add"), 0);
        let mut rng = Rng(5);
        for _ in 0..100 {
            let x = rng.point(8, 2.0);
            let want = all[0].eval_f64(&x).unwrap();
            for t in &all[1..] {
                let got = t.eval_f64(&x).unwrap();
                assert!(got.iter().zip(&want).all(|(a, b)| a.to_bits() == b.to_bits()), "{got:?} vs {want:?}");
            }
        }
    }

    /// Register numbers are 16 bits: a tape that needs more registers is refused, one at the limit runs.
    #[test]
    fn register_file_limit() {
        let wide = |n: usize| move |x: &[Sym]| [(0..n).fold(x[0], |acc, k| acc + (k as f64 + 0.5))]; // n constants
        assert!(matches!(trace(&[1.0], wide(70_000)), Err(TraceError::TooLarge(_))));
        let tape = trace(&[1.0], wide(65_000)).unwrap();
        assert!(tape.stats().registers > 65_000);
        assert_eq!(tape.eval_f64(&[1.0]).unwrap(), [wide_f64(1.0, 65_000)]);
        fn wide_f64(x: f64, n: usize) -> f64 {
            (0..n).fold(x, |acc, k| acc + (k as f64 + 0.5))
        }
    }

    /// Constant folding uses the interpreter's functions, bit for bit (`fast_cbrt`, `root`, `powi`).
    #[test]
    fn constants_fold_to_the_f64_bits() {
        fn f<S: Scalar>(x: S) -> S {
            let c = S::cst(2.7);
            x * ((c.sin() * c.exp() - c.ln()).cbrt() + c.root(5) + S::cst(-3.3).root(7) + c.powi(-3) + c.powf(1.3) + c.tan().sqrt())
        }
        let tape = trace(&[1.0], |x| [f(x[0])]).unwrap();
        assert_eq!(tape.stats().instructions, 1, "{}", tape.stats()); // the product with x
        assert_eq!(tape.stats().constants, 1, "{}", tape.stats());
        assert_eq!(tape.eval_f64(&[1.0]).unwrap()[0].to_bits(), f(1.0f64).to_bits());
        // x * 0 is 0 only when folded from constants: x * (c - c) with x = inf is 0, as documented
        let tape = trace(&[1.0], |x| [x[0] * (Sym::cst(2.0) - 2.0)]).unwrap();
        assert_eq!(tape.eval_f64(&[f64::INFINITY]).unwrap()[0], 0.0);
    }

    #[test]
    fn commuted_operands_are_one_node_and_subtraction_is_not() {
        let tape = trace(&[1.0, 2.0], |x| [x[0] * x[1] + x[1] * x[0], (x[0] + x[1]) * (x[1] + x[0]), x[0] - x[1], x[1] - x[0]]).unwrap();
        // x0*x1 (1), the sum of it with itself (1), x0+x1 (1), its square (1), two differences
        assert_eq!(tape.stats().instructions, 6, "{}", tape.stats());
    }

    #[test]
    fn value_dependent_code_is_rejected() {
        let branchy = |x: &[Sym]| [if x[0].re() > 0.0 { x[0] } else { -x[0] }];
        match trace(&[0.5], branchy) {
            Err(TraceError::ValueDependent { reads: 1, first_node: 0, .. }) => {}
            other => panic!("{other:?}"),
        }
        // The default `root` would branch on the sign: `Sym` overrides it, so odd roots trace.
        assert!(trace(&[-2.0], |x| [x[0].root(5)]).is_ok());
        // Reading a constant is not value-dependent (constants are folded, input-free).
        let tape = trace(&[0.5], |x| {
            let k = Sym::cst(3.0) * 2.0;
            [if k.re() > 1.0 { x[0] * k } else { x[0] }]
        })
        .unwrap();
        assert_eq!(tape.eval_f64(&[2.0]).unwrap(), [12.0]);
        // The values at the trace point are the f64 ones.
        let _ = trace(&[0.5, 2.0], |x| {
            let y = (x[0] * x[1]).sin().cbrt();
            assert_eq!(y.re(), crate::scalar::fast_cbrt((0.5f64 * 2.0).sin()));
            [y]
        });
    }

    #[test]
    fn misuse_is_an_error_not_a_panic() {
        let tape = trace(&[1.0, 2.0], |x| [x[0] + x[1]]).unwrap();
        let mut s = Scratch::new();
        assert!(matches!(tape.eval(&[1.0], &mut [0.0], &mut s), Err(Error::Dimension { expected: 2, got: 1, .. })));
        assert!(matches!(tape.eval(&[1.0, 2.0], &mut [0.0; 2], &mut s), Err(Error::Dimension { expected: 1, got: 2, .. })));

        // nested: the inner trace fails, the outer one is unharmed
        let outer = trace(&[1.0], |x| {
            assert_eq!(trace(&[2.0], |y| [y[0]]).unwrap_err(), TraceError::Nested);
            [x[0] * 3.0]
        });
        assert_eq!(outer.unwrap().eval_f64(&[2.0]).unwrap(), [6.0]);

        // a Sym kept from an earlier trace, or made outside any
        let mut kept = Sym::DETACHED;
        let _ = trace(&[1.0], |x| {
            kept = x[0] * 2.0;
            [kept]
        });
        assert!(matches!(trace(&[1.0], |x| [x[0] + kept]), Err(TraceError::ForeignSym { uses: 1 })));
        assert!(matches!(trace(&[1.0], |_| [kept]), Err(TraceError::ForeignSym { uses: 1 })));
        let outside = Sym::cst(2.0) * 3.0;
        assert!(outside.re().is_nan());
        assert!(matches!(trace(&[1.0], |x| [x[0] * outside]), Err(TraceError::ForeignSym { .. })));

        // a panicking closure leaves no trace behind
        assert!(std::panic::catch_unwind(|| trace(&[1.0], |_| -> [Sym; 1] { panic!("inside the trace") })).is_err());
        assert!(trace(&[1.0], |x| [x[0]]).is_ok());

        // the error converts to the crate's error for callers that report it
        let e: Error = TraceError::Nested.into();
        assert!(e.to_string().contains("nested"));
    }

    /// A tape is shared by the threads of a sweep; each keeps its own scratch.
    #[test]
    fn tape_is_send_and_sync() {
        fn shareable<T: Send + Sync>() {}
        shareable::<Tape>();
        shareable::<Scratch<Batch>>();
        let tape = trace(&[0.5], |x| [x[0].sin() * 2.0]).unwrap();
        let from_thread = std::thread::scope(|s| s.spawn(|| tape.eval_f64(&[0.25]).unwrap()).join().unwrap());
        assert_eq!(from_thread, [0.25f64.sin() * 2.0]);
    }

    #[test]
    fn trivial_tapes() {
        // no inputs, constant outputs, inputs passed through, duplicated outputs, no outputs
        let t = trace(&[], |_| [Sym::cst(4.0).sqrt()]).unwrap();
        assert_eq!(t.eval_f64(&[]).unwrap(), [2.0]);
        let t = trace(&[1.0, 2.0], |x| [x[1], x[0], x[1]]).unwrap();
        assert_eq!(t.stats().instructions, 0);
        assert_eq!(t.eval_f64(&[5.0, 6.0]).unwrap(), [6.0, 5.0, 6.0]);
        let t = trace(&[1.0], |_| Vec::new()).unwrap();
        assert_eq!(t.eval_f64(&[3.0]).unwrap(), Vec::<f64>::new());
    }

    /// Lanes run the tape with the f64 operations of each lane: bit for bit
    /// the scalar tape (and `==` the direct code), on random inputs.
    #[test]
    fn lanes_equal_scalar_bit_for_bit() {
        let tape = trace(&[0.1; 8], |x| pendula::<Sym, 4, 8>(x, 0)).unwrap();
        let tr = trace(&[0.4, 0.9], transcendental).unwrap();
        let mut rng = Rng(99);
        let (mut sb, mut sf) = (Scratch::<Batch>::new(), Scratch::<f64>::new());
        for _ in 0..50 {
            for (t, n_in, scale) in [(&tape, 8, 1.5), (&tr, 2, 4.0)] {
                let pts: Vec<Vec<f64>> = (0..LANES).map(|_| rng.point(n_in, scale)).collect();
                let xb: Vec<Batch> = (0..n_in).map(|i| Lanes(std::array::from_fn(|l| pts[l][i]))).collect();
                let mut ob = vec![Batch::zero(); t.n_outputs()];
                t.eval(&xb, &mut ob, &mut sb).unwrap();
                for (l, p) in pts.iter().enumerate() {
                    let mut of = vec![0.0; t.n_outputs()];
                    t.eval(p, &mut of, &mut sf).unwrap();
                    for j in 0..of.len() {
                        let (a, b) = (ob[j].0[l], of[j]);
                        assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "lane {l} output {j}: {a} vs {b}");
                    }
                }
            }
        }
    }

    /// A family of tapes: one code traced with different parameters runs one
    /// program; a [`LaneFile`] evaluates every lane's own tape (its constants,
    /// its fixed trailing inputs) bit for bit, also on repeated runs (the
    /// program may reuse input registers), and refuses another program.
    #[test]
    fn lane_file_runs_each_lanes_own_tape() {
        // y = k1 sin(x0) + x1 g / k2 + x0 x1 g, k1 and k2 constants, g a fixed input (no
        // k of 1 or a power of two: the tracer simplifies x * 1 and x / 2^k, another program)
        let law = |k1: f64, k2: f64| {
            move |x: &[Sym]| {
                let g = x[2];
                vec![x[0].sin() * k1 + x[1] * g / k2 + x[0] * x[1] * g, (x[0] - k2).sqrt()]
            }
        };
        let params: Vec<(f64, f64, f64)> = (0..LANES).map(|l| (1.1 + 0.3 * l as f64, 2.1 + 0.7 * l as f64, 9.81 - l as f64)).collect();
        let tapes: Vec<Tape> = params.iter().map(|&(k1, k2, g)| trace(&[0.3, 0.4, g], law(k1, k2)).unwrap()).collect();
        assert!(tapes.iter().all(|t| t.same_program(&tapes[0])));
        let mut file = LaneFile::new(std::sync::Arc::new(tapes[0].clone()), 1);
        for (l, t) in tapes.iter().enumerate() {
            assert!(file.load_lane(l, t, &[params[l].2]));
        }
        // another program (no sine) and a wrong count of fixed inputs are refused
        let other = trace(&[0.3, 0.4, 1.0], |x: &[Sym]| vec![x[0] * x[2] + x[1], x[0].sqrt()]).unwrap();
        assert!(!tapes[0].same_program(&other) && !file.load_lane(0, &other, &[1.0]));
        assert!(!file.load_lane(0, &tapes[0], &[]));
        let mut rng = Rng(5);
        for _ in 0..3 {
            let pts: Vec<[f64; 2]> = (0..LANES).map(|_| [3.0 * rng.next(), rng.next()]).collect();
            let xb: Vec<Batch> = (0..2).map(|i| Lanes(std::array::from_fn(|l| pts[l][i]))).collect();
            let mut out = [Batch::zero(); 2];
            file.eval(&xb, &mut out);
            for l in 0..LANES {
                let own = tapes[l].eval_f64(&[pts[l][0], pts[l][1], params[l].2]).unwrap();
                for j in 0..2 {
                    let (a, b) = (out[j].0[l], own[j]);
                    assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "lane {l} output {j}: {a} vs {b}");
                }
            }
        }
    }

    /// The tape is generic: on duals it differentiates (and agrees with the
    /// direct dual code), and replayed inside a trace it rebuilds the same graph.
    #[test]
    fn tape_runs_on_other_scalars() {
        let tape = trace(&[0.3, 0.8], transcendental).unwrap();
        let x = [Dual64::new(-0.6, 1.0), Dual64::from_re(0.4)]; // b > 0: b.root(4) is real
        let mut out = [Dual64::from_re(0.0); 3];
        tape.eval(&x, &mut out, &mut Scratch::new()).unwrap();
        let want = transcendental(&x);
        for j in 0..3 {
            assert!(out[j].re == want[j].re && out[j].eps == want[j].eps, "{j}: {:?} vs {:?}", out[j], want[j]);
        }
        let again = trace(&[0.3, 0.8], |x| {
            let mut o = [Sym::zero(); 3];
            tape.eval(x, &mut o, &mut Scratch::new()).unwrap();
            o
        })
        .unwrap();
        assert_eq!(again.stats().instructions, tape.stats().instructions);
        assert_eq!(again.stats().registers, tape.stats().registers);
    }

    /// One scratch serves several tapes (it is rebound), and results do not depend on its history.
    #[test]
    fn scratch_is_rebound_between_tapes() {
        let a = trace(&[1.0], |x| [x[0] * 3.0 + 1.0]).unwrap();
        let b = trace(&[1.0], |x| [x[0] * 5.0 - 7.0]).unwrap();
        let mut s = Scratch::new();
        let mut o = [0.0];
        for _ in 0..2 {
            a.eval(&[2.0], &mut o, &mut s).unwrap();
            assert_eq!(o, [7.0]);
            b.eval(&[2.0], &mut o, &mut s).unwrap();
            assert_eq!(o, [3.0]);
        }
    }

    #[test]
    fn stats_display_names_the_counts() {
        let tape = trace(&[0.2, 0.4], transcendental).unwrap();
        let s = tape.stats();
        let text = s.to_string();
        assert!(text.contains(&format!("{} instructions", s.instructions)) && text.contains("sin_cos 2"), "{text}");
        assert_eq!(s.by_kind.iter().map(|k| k.1).sum::<usize>(), s.instructions);
        assert!(s.nodes_live <= s.nodes && s.inputs == 2 && s.outputs == 3);
    }
}
