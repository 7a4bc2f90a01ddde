//! The mechanical plants on [`Batch`] lanes against their `f64` dynamics:
//! every lane of `Dynamics<Batch>` (reached through `Plant::on_lanes`, with
//! `t` = NaN as the batched simulator passes it) equals `Dynamics<f64>` at
//! that lane's state and input bit for bit (NaN where NaN, whatever its
//! payload), for the plant of every shipped scenario that is a mechanical
//! system, the defaults, n-link arms up to n = 9 (past the stack scratch) and
//! plants whose mass matrix is not positive definite at some lanes' states.
//! The same for the field traced once into a tape (`Plant::on_symbols`),
//! evaluated at every lane's state: equal up to the sign of a zero where
//! finite, and non-finite where the `f64` field is.

use nrfl_core::{Batch, LANES, Lanes, Plant, trace_dynamics};

use crate::test_rng::Rng;
use crate::{FlexJoint, FlexJoint2, PprRobot};

/// The `[plant]` of every scenario in `scenarios/` that is a mechanical system.
fn shipped_mechanical_plants() -> Vec<(String, Box<dyn Plant>)> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios");
    let mut files: Vec<_> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "toml")).collect();
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let table: toml::Table = toml::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        let Some(plant) = table.get("plant") else { continue };
        let plant: Box<dyn Plant> = toml::from_str(&toml::to_string(plant).unwrap()).unwrap();
        if plant.as_lagrangian().is_some() {
            plant.validate().unwrap();
            out.push((f.file_name().unwrap().to_string_lossy().into_owned(), plant));
        }
    }
    out
}

fn arm(n: usize) -> FlexJoint {
    let f = |a: f64, b: f64| (0..n).map(|i| a / (1.0 + b * i as f64)).collect::<Vec<f64>>();
    let mut p = FlexJoint::planar_with_rotors(&f(1.0, 0.2), &f(0.5, 0.1), &f(0.02, 0.1), &f(0.1, 0.1), &f(100.0, -0.05), 9.81);
    p.link_damping = f(0.1, 0.3);
    p.motor_damping = f(0.2, 0.1);
    p
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Lane `l` of the batched field equals the scalar field; returns how many
/// lanes came out non-finite.
fn check(what: &str, p: &dyn Plant, rng: &mut Rng) -> usize {
    let lanes = p.on_lanes().unwrap_or_else(|| panic!("{what}: a mechanical plant must offer itself on lanes"));
    let symbols = p.on_symbols().unwrap_or_else(|| panic!("{what}: a mechanical plant must offer itself on symbols"));
    let (ns, nu) = (p.n_states(), p.n_inputs());
    let mut non_finite = 0;
    for round in 0..20 {
        let mut xs: Vec<Vec<f64>> =
            (0..LANES).map(|_| (0..ns).map(|i| if i < ns / 2 { 3.0 } else { 2.0 } * rng.next()).collect()).collect();
        let us: Vec<Vec<f64>> = (0..LANES).map(|_| rng.vec(nu, 5.0)).collect();
        if round == 0 {
            xs[LANES - 1][ns - 1] = f64::NAN; // a failed lane must not leak into the others
            xs[LANES - 2][ns / 2] = 1e6;
        }
        let x: Vec<Batch> = (0..ns).map(|i| Lanes(std::array::from_fn(|l| xs[l][i]))).collect();
        let u: Vec<Batch> = (0..nu).map(|i| Lanes(std::array::from_fn(|l| us[l][i]))).collect();
        let mut f = vec![Batch::splat(0.0); ns];
        lanes.xdot(f64::NAN, &x, &u, &mut f);
        // the field traced once at lane 0's point, then evaluated at every lane's
        let tape = trace_dynamics(symbols, &xs[0], &us[0]).unwrap_or_else(|e| panic!("{what}: the field must trace: {e}"));
        for l in 0..LANES {
            let mut fl = vec![0.0; ns];
            p.xdot(0.0, &xs[l], &us[l], &mut fl);
            for i in 0..ns {
                assert!(same(f[i].0[l], fl[i]), "{what}: lane {l}, entry {i}: {} on lanes vs {} on f64", f[i].0[l], fl[i]);
            }
            let xu: Vec<f64> = xs[l].iter().chain(&us[l]).copied().collect();
            let ft = tape.eval_f64(&xu).unwrap();
            if fl.iter().all(|v| v.is_finite()) {
                // the tracer's contract: the same f64 operations, equal up to the sign of a zero
                for i in 0..ns {
                    assert!(ft[i] == fl[i], "{what}: lane {l}, entry {i}: {} traced vs {} on f64", ft[i], fl[i]);
                }
            } else {
                // `x * 0` folded away may keep some entries finite, but the step still fails
                assert!(ft.iter().any(|v| !v.is_finite()), "{what}: lane {l}: the traced field hides a failure: {ft:?}");
            }
            if fl.iter().any(|v| !v.is_finite()) {
                non_finite += 1;
            }
        }
    }
    non_finite
}

#[test]
fn mechanical_plants_on_lanes_equal_their_f64_dynamics_bit_for_bit() {
    let mut rng = Rng(0x0B17_F0B1);
    let shipped = shipped_mechanical_plants();
    for ty in ["flexjoint2", "flexjoint", "ppr"] {
        assert!(shipped.iter().any(|(_, p)| p.typetag_name() == ty), "no shipped scenario with a `{ty}` plant: the test lost its coverage");
    }
    let mut plants: Vec<(String, Box<dyn Plant>)> = shipped;
    plants.push(("flexjoint default".into(), Box::new(FlexJoint::default())));
    plants.push(("flexjoint2 default".into(), Box::new(FlexJoint2::default())));
    plants.push(("ppr default".into(), Box::new(PprRobot::default())));
    for n in 2..=9 {
        plants.push((format!("arm n={n}"), Box::new(arm(n))));
    }
    for (what, p) in &plants {
        // only the lanes seeded with a NaN state fail
        assert_eq!(check(what, p.as_ref(), &mut rng), 1, "{what}");
    }
    // Not positive definite at some states: NaN in those lanes only. With
    // I3 < 0 the Schur complement a3 - a4^2 (c3^2 / a1 + s3^2 / a2) of the
    // PPR robot's M is positive near q3 = 0 and negative near q3 = pi/2 when
    // a4^2 / a1 < a3 < a4^2 / a2: a1 = 11.01, a2 = 1.01, a3 = 0.5, a4 = 1.
    let bad = PprRobot { m1: 10.0, m2: 0.01, i3: -0.5, ..Default::default() };
    let failed = check("ppr, I3 < 0", &bad, &mut rng);
    assert!(failed > 1 && failed < 20 * LANES, "{failed} lanes failed: the mix of definite and indefinite states was lost");
    let mut schur = arm(3);
    schur.m3[1][1] = 1e-4; // below the coupling rotor 2 carries: indefinite everywhere
    assert_eq!(check("arm n=3, tiny rotor", &schur, &mut rng), 20 * LANES);
}
