//! `Jet<f64>` after the jet became generic over its coefficient scalar (issue 9)
//! computes exactly the bits of the `f64` jet it replaced
//! (`nrfl_tests::jet_f64_baseline`, a frozen copy): every operation on random
//! jets of every mix of lengths, and the flexible-joint robot's backstepping law
//! written on jets. Trajectories and sweep rows therefore cannot have moved.

use nrfl_controllers::backstepping::design;
use nrfl_controllers::backstepping::flexjoint2::{DEFAULT_GAIN, FlexJoint2Backstepping, step_couplings};
use nrfl_core::jet::JET_CAPACITY;
use nrfl_core::{Jet, Scalar};
use nrfl_models::FlexJoint2;
use nrfl_tests::Rng;
use nrfl_tests::jet_f64_baseline::{BaselineJet, flexjoint2_z_and_v};

/// What the test needs of both jets besides [`Scalar`].
trait Coeffs: Scalar {
    fn from_slice(c: &[f64]) -> Self;
    fn at(&self, k: usize) -> f64;
    fn n(&self) -> usize;
}

impl Coeffs for Jet {
    fn from_slice(c: &[f64]) -> Self {
        Jet::from_coeffs(c)
    }
    fn at(&self, k: usize) -> f64 {
        self.coeff(k)
    }
    fn n(&self) -> usize {
        self.len()
    }
}

impl Coeffs for BaselineJet {
    fn from_slice(c: &[f64]) -> Self {
        BaselineJet::from_coeffs(c)
    }
    fn at(&self, k: usize) -> f64 {
        self.coeff(k)
    }
    fn n(&self) -> usize {
        self.len()
    }
}

/// Every operation, by number (`a` any sign unless `POSITIVE`, `b` a divisor).
const N_OPS: usize = 31;
const POSITIVE: [usize; 5] = [13, 14, 16, 20, 27];

fn apply<J: Coeffs>(op: usize, a: J, b: J) -> J {
    match op {
        0 => a + b,
        1 => a - b,
        2 => a * b,
        3 => a / b,
        4 => -a,
        5 => a + 2.5,
        6 => a - 0.7,
        7 => a * 1.3,
        8 => a / 0.3,
        9 => {
            let mut c = a;
            c += b;
            c -= a * 0.5;
            c *= b;
            c /= b + 1.0;
            c
        }
        10 => a.powi(3),
        11 => a.powi(-2),
        12 => a.powi(0),
        13 => a.powf(0.7),
        14 => a.powf(-1.5),
        15 => a.powf(2.0),
        16 => a.sqrt(),
        17 => a.cbrt(),
        18 => a.root(3),
        19 => a.root(5),
        20 => a.root(4),
        21 => a.pow_ratio(5, 3),
        22 => a.sin(),
        23 => a.cos(),
        24 => a.sin_cos().0 - a.sin_cos().1 * 2.0,
        25 => a.tan(),
        26 => a.exp(),
        27 => a.ln(),
        28 => a.recip(),
        29 => a * J::from_slice(&[b.at(0)]) + J::from_slice(&[a.at(0)]) * b,
        _ => {
            let x = a;
            let p = x.sin() * x.cbrt() + (x * 0.5).exp() / (x.powi(2) + 1.0) - x.pow_ratio(5, 3);
            let q = (x * x + 2.0).sqrt() * (x * 0.3).tan() + (x * x + 0.5).ln() * x.cos() - x.root(5) * x.powi(-2);
            p * q - (x * x + 1.5).powf(0.7) / (q * q + 1.0)
        }
    }
}

#[test]
fn every_jet_operation_keeps_its_f64_bits() {
    let mut r = Rng::new(9);
    for (la, lb) in [(1, 1), (6, 4), (4, 9), (11, 1), (JET_CAPACITY, JET_CAPACITY)] {
        for op in 0..N_OPS {
            for negative in [false, true] {
                let mut a: Vec<f64> = (0..la).map(|_| 0.3 * r.uniform()).collect();
                let mag = 0.3 + 0.45 * (r.uniform() + 1.0);
                a[0] = if negative && !POSITIVE.contains(&op) { -mag } else { mag };
                let mut b: Vec<f64> = (0..lb).map(|_| 0.3 * r.uniform()).collect();
                b[0] = 1.0 + 0.5 * r.uniform();
                let new = apply(op, <Jet as Coeffs>::from_slice(&a), <Jet as Coeffs>::from_slice(&b));
                let old = apply(op, <BaselineJet as Coeffs>::from_slice(&a), <BaselineJet as Coeffs>::from_slice(&b));
                assert_eq!(new.n(), old.n(), "op {op} ({la}, {lb}): length");
                for k in 0..JET_CAPACITY {
                    assert!(old.at(k).is_finite(), "op {op}: coefficient {k} = {} (domain)", old.at(k));
                    assert_eq!(
                        new.at(k).to_bits(),
                        old.at(k).to_bits(),
                        "op {op} ({la}, {lb}): coefficient {k}: {} vs {}",
                        new.at(k),
                        old.at(k)
                    );
                }
            }
        }
    }
}

/// The law `z_and_v` (now `z_and_v_generic::<f64>`) against the law as it was, on
/// the frozen jet, for the former unit design and the bandwidth default, over the
/// seed002 box and beyond it.
#[test]
fn flexjoint2_law_keeps_its_f64_bits() {
    let plant = FlexJoint2::default();
    let unit = FlexJoint2Backstepping::new(&plant, [DEFAULT_GAIN; 8]).unwrap();
    let bandwidth = unit.clone().with_bandwidth(None, design::DEFAULT_GAMMA).unwrap();
    let mut r = Rng::new(2);
    for c in [&unit, &bandwidth] {
        let w = c.omega();
        let s = design::step_scales(&step_couplings(&plant), w);
        let sigma: [f64; 8] = std::array::from_fn(|i| s[i]);
        for n in 0..200 {
            let x: Vec<f64> = if n == 0 { c.equilibrium().to_vec() } else { r.vec(&[1.5, 1.5, 1.5, 1.5, 3.0, 3.0, 3.0, 3.0]) };
            let (z, v) = c.z_and_v(&x);
            let (zb, vb) = flexjoint2_z_and_v(&plant, c.gains(), &sigma, w, &x);
            assert_eq!(v.to_bits(), vb.to_bits(), "v({x:?}): {v} vs {vb}");
            for i in 0..8 {
                assert_eq!(z[i].to_bits(), zb[i].to_bits(), "z{}({x:?}): {} vs {}", i + 1, z[i], zb[i]);
            }
        }
    }
}
