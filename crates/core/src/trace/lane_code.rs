//! A tape compiled to x86-64 AVX machine code for [`Batch`] lanes: the
//! interpreter's work without the interpreter.
//!
//! On lanes the interpreter ([`Tape::run`](super::Tape)) spends most of its
//! time not in arithmetic but around it: the dispatch on each run's opcode (an
//! indirect branch), the decoding of four register numbers per instruction,
//! and SSE2's 16-byte operations, four per 8-lane value (perf on the robot
//! sweep `flexjoint2-stiffness`: the run loop's header and the index loads
//! held about half of the interpreter's samples). Since a tape is one fixed
//! straight-line program, it can be emitted once as straight-line code whose
//! register numbers are immediate displacements: an instruction `r[d] = r[a] +
//! r[b]` becomes, for each 32-byte half of the lanes,
//!
//! ```text
//! vmovupd ymm0, [rbx + 64a]      ; rbx: the register file
//! vaddpd  ymm0, ymm0, [rbx + 64b]
//! vmovupd [rbx + 64d], ymm0
//! ```
//!
//! **Bit for bit the interpreter.** Only IEEE operations that are correctly
//! rounded (or exact) are emitted inline: `+ - * /`, `sqrt`, and negation as a
//! sign-bit `xor` (what `-x` compiles to). The fused instructions keep their
//! two roundings (`vmulpd` then `vaddpd`, never an FMA). Every other opcode
//! (`sin`, `cos`, `sin_cos`, `tan`, `exp`, `ln`, `cbrt`, `powf`, `root`)
//! calls a Rust function that performs the interpreter's own [`Scalar`]
//! operation on the instruction's [`Batch`] registers, so the same libm
//! function runs on the same value. Tested against the interpreter on every
//! opcode and on random, zero, infinite and NaN inputs (`tests` below; NaN
//! payloads aside, as everywhere in Rust), and by every batched sweep test,
//! which compares rows with the scalar run.
//!
//! Written by hand rather than with Cranelift (the JIT that the project's
//! dependency notes name): Cranelift's x86 backend has only 128-bit vectors,
//! i.e. the SSE2 width the interpreter already has, and costs two minutes of
//! build on this two-core machine; what is needed here is six instruction
//! forms of one encoding (VEX, 256 bits, `[rbx + disp32]` or `[rip + disp32]`
//! operands), a dozen lines. Executable memory comes from `memmap2`.
//!
//! Used when the CPU has AVX (checked at run time) and `NRFL_JIT` is not `0`
//! (the interpreter then runs, e.g. to measure the difference). 512-bit EVEX
//! code (one instruction per 8-lane value, the file aligned to 64 bytes) was
//! tried on this AVX-512 machine and was slower: 1.84-2.21 s of CPU against
//! 1.73-1.93 s for a 2,000-sample `flexjoint2-stiffness` sweep, 5 alternating runs.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use memmap2::Mmap;

use super::{Code, Instr, Tape, root_node};
use crate::{Batch, Scalar};

/// Machine code for one tape's program on [`Batch`] register files.
pub(crate) struct LaneCode {
    _mem: Mmap,
    entry: unsafe extern "sysv64" fn(*mut Batch),
    /// The register file length the code addresses at most (its highest register + 1).
    n_regs: usize,
}

impl std::fmt::Debug for LaneCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LaneCode({} registers)", self.n_regs)
    }
}

impl LaneCode {
    /// Runs the program on `r`, or returns `false` (nothing done) if `r` is
    /// shorter than the registers the code addresses.
    pub(crate) fn run(&self, r: &mut [Batch]) -> bool {
        if r.len() < self.n_regs {
            return false;
        }
        // SAFETY: the code reads and writes only registers below `n_regs`
        // (their displacements are the tape's register numbers, all below
        // `n_regs`), inside `r`; it follows the System V ABI (rbx saved and
        // restored, the stack 16-byte aligned at every call) and calls only
        // the `extern "sysv64"` helpers below with the file pointer.
        unsafe { (self.entry)(r.as_mut_ptr()) };
        true
    }
}

/// Whether compiled lane code is used: the CPU has AVX and `NRFL_JIT` is not `0`.
pub(crate) fn enabled() -> bool {
    static ON: OnceLock<bool> = OnceLock::new();
    *ON.get_or_init(|| std::env::var("NRFL_JIT").map_or(true, |v| v != "0") && std::arch::is_x86_feature_detected!("avx"))
}

/// What the machine code depends on: the program, not its constants (which
/// are registers) nor where its inputs and outputs are.
#[derive(PartialEq, Eq, Hash)]
struct Program {
    runs: Vec<(Code, u32)>,
    code: Vec<Instr>,
    exps: Vec<u64>,
    roots: Vec<u32>,
    n_regs: usize,
}

/// At most this many programs keep their code for the process (a sweep runs
/// a handful; past it, tapes compile their own).
const CACHED_PROGRAMS: usize = 64;

/// The code of `tape`'s program, compiled once per process: a parameter
/// sweep traces a tape per sample, all with one program, and compiling each
/// (executable pages mapped and unmapped, whose TLB shootdowns stall the
/// other threads) cost its 2-thread efficiency.
pub(crate) fn for_program(tape: &Tape) -> Option<Arc<LaneCode>> {
    static CACHE: OnceLock<Mutex<HashMap<Program, Arc<LaneCode>>>> = OnceLock::new();
    let key = Program {
        runs: tape.runs.clone(),
        code: tape.code.clone(),
        exps: tape.exps.iter().map(|e| e.to_bits()).collect(),
        roots: tape.roots.clone(),
        n_regs: tape.n_regs,
    };
    let cache = CACHE.get_or_init(Default::default);
    if let Some(code) = cache.lock().ok()?.get(&key) {
        return Some(code.clone());
    }
    let code = Arc::new(compile(tape)?);
    let mut cache = cache.lock().ok()?;
    if cache.len() < CACHED_PROGRAMS {
        cache.entry(key).or_insert_with(|| code.clone());
    }
    Some(code)
}

/// Compiles `tape`'s program (`None` if the executable memory cannot be had).
pub(crate) fn compile(tape: &Tape) -> Option<LaneCode> {
    let mut asm = Asm::default();
    // The sign mask for negation at offset 0 (32 bytes), the code from 32.
    for _ in 0..4 {
        asm.bytes(&(1u64 << 63).to_le_bytes());
    }
    asm.bytes(&[0x53]); // push rbx: the stack is now 16-byte aligned for calls
    asm.bytes(&[0x48, 0x89, 0xFB]); // mov rbx, rdi
    let mut code = &tape.code[..];
    for &(op, len) in &tape.runs {
        let (seg, rest) = code.split_at(len as usize);
        code = rest;
        for &i in seg {
            asm.instr(op, i, tape);
        }
    }
    asm.bytes(&[0xC5, 0xF8, 0x77]); // vzeroupper
    asm.bytes(&[0x5B, 0xC3]); // pop rbx; ret
    let mut mem = memmap2::MmapMut::map_anon(asm.buf.len()).ok()?;
    mem.copy_from_slice(&asm.buf);
    let mem = mem.make_exec().ok()?;
    // SAFETY: `mem` holds the function just assembled, from offset 32, and
    // lives (in `LaneCode`) as long as the pointer.
    let entry = unsafe { std::mem::transmute::<*const u8, unsafe extern "sysv64" fn(*mut Batch)>(mem.as_ptr().add(32)) };
    Some(LaneCode { _mem: mem, entry, n_regs: tape.n_regs })
}

/// The AVX opcodes (map 0F, prefix 66) emitted inline.
const ADD: u8 = 0x58;
const MUL: u8 = 0x59;
const SUB: u8 = 0x5C;
const DIV: u8 = 0x5E;
const SQRT: u8 = 0x51;
const XOR: u8 = 0x57;
const LOAD: u8 = 0x10; // vmovupd ymm, m256
const STORE: u8 = 0x11; // vmovupd m256, ymm

#[derive(Default)]
struct Asm {
    buf: Vec<u8>,
}

impl Asm {
    fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }

    /// `op ymm{dst}, ymm{src1}, [rbx + disp]` (VEX.256.66.0F, two-byte form:
    /// registers below 8). Loads and stores and `sqrt` take `src1 = 0`, encoded
    /// as the unused `vvvv = 1111`.
    fn mem(&mut self, op: u8, dst: u8, src1: Option<u8>, disp: usize) {
        let vvvv = src1.map_or(0b1111, |s| !s & 0b1111);
        let disp = u32::try_from(disp).expect("register files are at most 4 MiB");
        self.bytes(&[0xC5, 0x80 | (vvvv << 3) | 0b101, op, 0x80 | (dst << 3) | 0b011]);
        self.bytes(&disp.to_le_bytes());
    }

    /// `op ymm{dst}, ymm{src1}, ymm{src2}`.
    fn reg(&mut self, op: u8, dst: u8, src1: u8, src2: u8) {
        self.bytes(&[0xC5, 0x80 | ((!src1 & 0b1111) << 3) | 0b101, op, 0xC0 | (dst << 3) | src2]);
    }

    /// `vxorpd ymm{dst}, ymm{dst}, [rip + (mask at offset 0)]`.
    fn xor_sign(&mut self, dst: u8) {
        let vvvv = !dst & 0b1111;
        self.bytes(&[0xC5, 0x80 | (vvvv << 3) | 0b101, XOR, (dst << 3) | 0b101]);
        let next = self.buf.len() + 4;
        self.bytes(&(-(next as i64) as i32).to_le_bytes());
    }

    /// A call of `helper(file, packed operands, extra)`.
    fn call(&mut self, helper: unsafe extern "sysv64" fn(*mut Batch, u64, u64), i: Instr, extra: u64) {
        let packed = i.d as u64 | (i.a as u64) << 16 | (i.b as u64) << 32 | (i.c as u64) << 48;
        self.bytes(&[0x48, 0x89, 0xDF]); // mov rdi, rbx
        self.bytes(&[0x48, 0xBE]); // mov rsi, imm64
        self.bytes(&packed.to_le_bytes());
        self.bytes(&[0x48, 0xBA]); // mov rdx, imm64
        self.bytes(&extra.to_le_bytes());
        self.bytes(&[0x48, 0xB8]); // mov rax, imm64
        self.bytes(&(helper as usize as u64).to_le_bytes());
        self.bytes(&[0xC5, 0xF8, 0x77]); // vzeroupper (the helper is SSE code)
        self.bytes(&[0xFF, 0xD0]); // call rax
    }

    fn instr(&mut self, op: Code, i: Instr, tape: &Tape) {
        let at = |k: u16, half: usize| k as usize * size_of::<Batch>() + 32 * half;
        let (d, a, b, c) = (i.d, i.a, i.b, i.c);
        let binary = |s: &mut Self, code: u8| {
            for h in 0..2 {
                s.mem(LOAD, 0, None, at(a, h));
                s.mem(code, 0, Some(0), at(b, h));
                s.mem(STORE, 0, None, at(d, h));
            }
        };
        match op {
            Code::Add => binary(self, ADD),
            Code::Sub => binary(self, SUB),
            Code::Mul => binary(self, MUL),
            Code::Div => binary(self, DIV),
            Code::Neg => {
                for h in 0..2 {
                    self.mem(LOAD, 0, None, at(a, h));
                    self.xor_sign(0);
                    self.mem(STORE, 0, None, at(d, h));
                }
            }
            Code::Sqrt => {
                for h in 0..2 {
                    self.mem(SQRT, 0, None, at(a, h));
                    self.mem(STORE, 0, None, at(d, h));
                }
            }
            Code::MulAdd | Code::MulSub => {
                let code = if op == Code::MulAdd { ADD } else { SUB };
                for h in 0..2 {
                    self.mem(LOAD, 0, None, at(a, h));
                    self.mem(MUL, 0, Some(0), at(b, h));
                    self.mem(code, 0, Some(0), at(c, h)); // a * b + c, a * b - c
                    self.mem(STORE, 0, None, at(d, h));
                }
            }
            Code::SubMul => {
                for h in 0..2 {
                    self.mem(LOAD, 0, None, at(a, h));
                    self.mem(MUL, 0, Some(0), at(b, h));
                    self.mem(LOAD, 1, None, at(c, h));
                    self.reg(SUB, 1, 1, 0); // c - a * b
                    self.mem(STORE, 1, None, at(d, h));
                }
            }
            Code::Cbrt => self.call(h_cbrt, i, 0),
            Code::CbrtCr => self.call(h_cbrt_cr, i, 0),
            Code::Sin => self.call(h_sin, i, 0),
            Code::Cos => self.call(h_cos, i, 0),
            Code::Tan => self.call(h_tan, i, 0),
            Code::Exp => self.call(h_exp, i, 0),
            Code::Ln => self.call(h_ln, i, 0),
            Code::SinCos => self.call(h_sin_cos, i, 0),
            Code::Powf => self.call(h_powf, i, tape.exps[b as usize].to_bits()),
            Code::Root => self.call(h_root, i, tape.roots[b as usize] as u64),
        }
    }
}

/// The helpers: the interpreter's operation on the instruction's registers
/// (`packed`: `d | a << 16 | b << 32 | c << 48`).
macro_rules! helpers {
    ($($name:ident => |$x:ident, $extra:ident| $e:expr;)*) => {$(
        /// # Safety
        /// `r` is a register file holding the packed registers.
        unsafe extern "sysv64" fn $name(r: *mut Batch, packed: u64, $extra: u64) {
            let reg = |k: u64| (packed >> (16 * k)) as u16 as usize;
            // SAFETY: the emitted code passes its file and its own registers.
            unsafe {
                let $x = *r.add(reg(1));
                *r.add(reg(0)) = $e;
            }
        }
    )*};
}

helpers! {
    h_cbrt => |x, _e| x.cbrt();
    h_cbrt_cr => |x, _e| x.cbrt_correctly_rounded();
    h_sin => |x, _e| x.sin();
    h_cos => |x, _e| x.cos();
    h_tan => |x, _e| x.tan();
    h_exp => |x, _e| x.exp();
    h_ln => |x, _e| x.ln();
    h_powf => |x, e| x.powf(f64::from_bits(e));
    h_root => |x, n| root_node(x, n as u32);
}

/// `r[d] = sin r[a]`, `r[b] = cos r[a]`, as the interpreter's `SinCos`.
unsafe extern "sysv64" fn h_sin_cos(r: *mut Batch, packed: u64, _extra: u64) {
    let reg = |k: u64| (packed >> (16 * k)) as u16 as usize;
    // SAFETY: as in the other helpers.
    unsafe {
        let (s, c) = (*r.add(reg(1))).sin_cos();
        *r.add(reg(2)) = c;
        *r.add(reg(0)) = s;
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Scratch, trace};
    use super::*;
    use crate::{LANES, Lanes};

    /// Bit for bit (the sign of a zero included), or both NaN: which NaN an
    /// operation on two NaNs returns depends on the order of its operands in
    /// the machine instruction, which Rust leaves to the compiler (a debug
    /// build of the interpreter returned `+NaN` where the code returned `-NaN`).
    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// Every opcode, fused forms and register reuse included.
    fn every_op<S: Scalar>(x: &[S]) -> Vec<S> {
        let (a, b, c) = (x[0], x[1], x[2]);
        let (s, co) = a.sin_cos();
        let p = a * b + c; // mul_add
        let q = a * b - c * 1.5; // mul_sub
        let r = c - a * b * 0.25; // sub_mul
        let t = (a / (b * b + 1.0)).sqrt() - (-c).exp() + (b * b + 2.0).ln();
        let u = a.cbrt() + a.cbrt_correctly_rounded() + (c * 0.1).tan() + (b * b + 0.5).powf(1.7) + a.root(5) + b.sin() * c.cos();
        vec![s * co + p, q * r - t, -u, p / q, s, co, -(a * c)]
    }

    fn points() -> Vec<Vec<Batch>> {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 6.0 - 3.0
        };
        let special = [0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 1e-310, -1e300, 2.0];
        (0..40)
            .map(|k| {
                (0..3)
                    .map(|i| {
                        Lanes(std::array::from_fn(|l| {
                            if k == 0 && i == l % 3 {
                                special[l]
                            } else if k == 1 {
                                special[(l + i) % LANES]
                            } else {
                                next()
                            }
                        }))
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn lane_code_is_the_interpreter_bit_for_bit() {
        if !enabled() {
            eprintln!("no AVX (or NRFL_JIT=0): nothing to compare");
            return;
        }
        let tape = trace(&[0.3, -0.7, 1.1], every_op).unwrap();
        for kind in [
            "mul_add", "mul_sub", "sub_mul", "sin_cos", "powf", "root", "neg", "sqrt", "div", "tan", "exp", "ln", "cbrt", "cbrt_cr", "sin",
            "cos",
        ] {
            assert!(tape.stats().count(kind) > 0, "the test lost its `{kind}`:\n{}", tape.stats());
        }
        let code = compile(&tape).expect("executable memory");
        for x in points() {
            let mut interpreted: Scratch<Batch> = tape.scratch();
            let mut compiled: Scratch<Batch> = tape.scratch();
            let (ri, rc) = (interpreted.bind(&tape), compiled.bind(&tape));
            let nc = tape.consts.len();
            ri[nc..nc + 3].copy_from_slice(&x);
            rc[nc..nc + 3].copy_from_slice(&x);
            tape.interpret(ri);
            assert!(code.run(rc));
            for &o in &tape.outputs {
                for l in 0..LANES {
                    let (i, c) = (ri[o as usize].0[l], rc[o as usize].0[l]);
                    assert!(same(i, c), "register {o}, lane {l}: interpreted {i} ({:#x}), compiled {c} ({:#x})", i.to_bits(), c.to_bits());
                }
            }
            // and through the public path, which uses the code
            let mut out = vec![Batch::splat(0.0); tape.n_outputs()];
            tape.eval(&x, &mut out, &mut Scratch::new()).unwrap();
            for (k, &o) in tape.outputs.iter().enumerate() {
                assert!((0..LANES).all(|l| same(out[k].0[l], ri[o as usize].0[l])));
            }
        }
        // a file too short for the code is refused, not overrun
        assert!(!code.run(&mut vec![Batch::splat(0.0); tape.n_regs - 1]));
    }
}
