//! Checks of the flexible-joint robots by second routes: the Lagrangian of
//! their energies, the printed partial-feedback formulas, the energy balance,
//! the scalars against each other and the scenario round trip.

use super::*;
use crate::cascade::Cascade;
use crate::energy::LagrangianPlant;
use nrfl_core::lie::flow_jets;
use nrfl_core::linalg::solve_in_place;
use nrfl_core::mechanics::{MechanicalDims, MechanicsOf, forward_dynamics, partial_feedback};
use nrfl_core::{Dims, Dynamics};
use nrfl_core::{Dual64, Jet};

use crate::test_rng::Rng;

/// A planar arm with rotors, gravity and friction, n links.
fn planar(n: usize) -> FlexJoint {
    let masses: Vec<f64> = (0..n).map(|i| 1.2 - 0.2 * i as f64).collect();
    let lengths: Vec<f64> = (0..n).map(|i| 0.7 - 0.1 * i as f64).collect();
    let link_inertias: Vec<f64> = (0..n).map(|i| 0.05 + 0.01 * i as f64).collect();
    let rotors: Vec<f64> = (0..n).map(|i| 0.3 - 0.05 * i as f64).collect();
    let stiffness: Vec<f64> = (0..n).map(|i| 100.0 + 50.0 * i as f64).collect();
    let mut p = FlexJoint::planar_with_rotors(&masses, &lengths, &link_inertias, &rotors, &stiffness, 9.81);
    p.link_damping = (0..n).map(|i| 0.1 + 0.05 * i as f64).collect();
    p.motor_damping = (0..n).map(|i| 0.2 + 0.1 * i as f64).collect();
    p
}

/// A planar arm with rotors for any n (`planar` runs out of mass at n = 7).
pub(crate) fn long_arm(n: usize) -> FlexJoint {
    let f = |a: f64, b: f64| (0..n).map(|i| a / (1.0 + b * i as f64)).collect::<Vec<f64>>();
    FlexJoint::planar_with_rotors(&f(1.0, 0.2), &f(0.5, 0.1), &f(0.02, 0.1), &f(0.1, 0.1), &f(100.0, -0.05), 9.81)
}

/// A planar arm with a user M2 (not from rotors) and a full M3.
fn planar_user_coupling() -> FlexJoint {
    FlexJoint {
        links: LinkInertia::PlanarArm { masses: vec![1.0, 0.7, 0.5], lengths: vec![0.6, 0.5, 0.4], inertias: vec![], gravity: 9.81 },
        m2: vec![vec![0.0, 0.15, -0.05], vec![0.0, 0.0, 0.1], vec![0.0, 0.0, 0.0]],
        m3: vec![vec![1.0, 0.1, 0.0], vec![0.1, 0.8, 0.0], vec![0.0, 0.0, 0.6]],
        stiffness: vec![120.0, 90.0, 60.0],
        link_damping: vec![],
        motor_damping: vec![0.3, 0.3, 0.3],
    }
}

fn constant_links() -> FlexJoint {
    FlexJoint {
        links: LinkInertia::Constant { m1: vec![vec![2.0, 0.3, 0.1], vec![0.3, 1.5, 0.2], vec![0.1, 0.2, 1.0]] },
        m2: vec![vec![0.0, 0.2, 0.1], vec![0.0, 0.0, 0.2], vec![0.0, 0.0, 0.0]],
        m3: vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]],
        stiffness: vec![100.0, 100.0, 100.0],
        link_damping: vec![0.5, 0.5, 0.5],
        motor_damping: vec![],
    }
}

/// Every n-link variant under test.
fn robots() -> Vec<(String, FlexJoint)> {
    let mut v: Vec<(String, FlexJoint)> = (2..=4).map(|n| (format!("planar n={n}"), planar(n))).collect();
    v.push(("planar, user M2/M3".into(), planar_user_coupling()));
    v.push(("constant M1".into(), constant_links()));
    v.push(("default".into(), FlexJoint::default()));
    v
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

/// M and N of a Lagrangian against a reference, f64 and dual parts.
fn compare_mechanics<A: Lagrangian, B: Lagrangian>(what: &str, a: &A, b: &B, rng: &mut Rng) {
    let nq = MechanicalDims::n_q(a);
    for _ in 0..20 {
        let (q, qd) = (rng.vec(nq, 3.0), rng.vec(nq, 2.0));
        let (mut ma, mut mb) = (vec![0.0; nq * nq], vec![0.0; nq * nq]);
        MechanicsOf::<f64>::mass_matrix(a, &q, &mut ma);
        MechanicsOf::<f64>::mass_matrix(b, &q, &mut mb);
        let (mut na, mut nb) = (vec![0.0; nq], vec![0.0; nq]);
        MechanicsOf::<f64>::bias(a, &q, &qd, &mut na);
        MechanicsOf::<f64>::bias(b, &q, &qd, &mut nb);
        // Entries are O(1) inertias and O(1e3) spring/gravity forces, each a
        // short sum; the jet polarizations add a few roundings: 1e-11 relative.
        for k in 0..nq * nq {
            assert!(close(ma[k], mb[k], 1e-11), "{what}: M[{k}] {} vs {}", ma[k], mb[k]);
        }
        for k in 0..nq {
            assert!(close(na[k], nb[k], 1e-11), "{what}: N[{k}] {} vs {}", na[k], nb[k]);
        }
        // Dual parts: derivatives along a random state direction (third
        // derivatives of T by order-3 jets: a few more roundings, 1e-10).
        let (dq, dv) = (rng.vec(nq, 1.0), rng.vec(nq, 1.0));
        let qq: Vec<Dual64> = (0..nq).map(|i| Dual64::new(q[i], dq[i])).collect();
        let vv: Vec<Dual64> = (0..nq).map(|i| Dual64::new(qd[i], dv[i])).collect();
        let (mut ma, mut mb) = (vec![Dual64::from_re(0.0); nq * nq], vec![Dual64::from_re(0.0); nq * nq]);
        MechanicsOf::<Dual64>::mass_matrix(a, &qq, &mut ma);
        MechanicsOf::<Dual64>::mass_matrix(b, &qq, &mut mb);
        let (mut na, mut nb) = (vec![Dual64::from_re(0.0); nq], vec![Dual64::from_re(0.0); nq]);
        MechanicsOf::<Dual64>::bias(a, &qq, &vv, &mut na);
        MechanicsOf::<Dual64>::bias(b, &qq, &vv, &mut nb);
        for k in 0..nq * nq {
            assert!(close(ma[k].eps, mb[k].eps, 1e-10), "{what}: dM[{k}] {} vs {}", ma[k].eps, mb[k].eps);
        }
        for k in 0..nq {
            assert!(close(na[k].eps, nb[k].eps, 1e-10), "{what}: dN[{k}] {} vs {}", na[k].eps, nb[k].eps);
        }
    }
}

/// The hand-written $M$ and bias (19) equal the Euler-Lagrange derivation
/// from the energies written from the geometry, for planar arms n = 2, 3, 4,
/// a user coupling, a constant M1, and the backstepping paper's robot (whose energies
/// are the printed M and gravity: the derivation checks the printed C1).
#[test]
fn hand_written_terms_match_the_lagrangian_derivation() {
    let mut rng = Rng(0x1234_5678_9ABC_DEF1);
    for (what, robot) in robots() {
        robot.validate().unwrap();
        compare_mechanics(&what, &robot, &LagrangianPlant(robot.clone()), &mut rng);
    }
    let two = FlexJoint2::default();
    compare_mechanics("flexjoint2", &two, &LagrangianPlant(two.clone()), &mut rng);
}

/// The printed Christoffel form of $C_1$ (the linearization paper, section 3.1),
/// $C_{1,ij} = \frac12[\dot q_1^T \partial_{q_1} M_{1,ij} + (\partial_{q_{1,j}} M_1^i - \partial_{q_{1,i}} M_1^j)\dot q_1]$,
/// with $\partial M_1$ from duals, against the hand-written Coriolis vector.
#[test]
fn printed_c1_is_the_christoffel_matrix_of_m1() {
    let mut robot = planar(3);
    if let LinkInertia::PlanarArm { gravity, .. } = &mut robot.links {
        *gravity = 0.0;
    }
    robot.link_damping.clear();
    let n = 3;
    let mut rng = Rng(77);
    for _ in 0..20 {
        let (q1, qd1) = (rng.vec(n, 3.0), rng.vec(n, 2.0));
        // dm[k][i*n+j] = d M1_ij / d q1_k
        let dm: Vec<Vec<f64>> = (0..n)
            .map(|k| {
                let qq: Vec<Dual64> = (0..n).map(|i| Dual64::new(q1[i], if i == k { 1.0 } else { 0.0 })).collect();
                let mut m = vec![Dual64::from_re(0.0); n * n];
                robot.link_inertia(&qq, &mut m);
                m.iter().map(|d| d.eps).collect()
            })
            .collect();
        let mut cqd = vec![0.0; n];
        for i in 0..n {
            for j in 0..n {
                let mut c = 0.0;
                for k in 0..n {
                    c += 0.5 * (dm[k][i * n + j] + dm[j][i * n + k] - dm[i][j * n + k]) * qd1[k];
                }
                cqd[i] += c * qd1[j];
            }
        }
        let mut hand = vec![0.0; n];
        robot.link_bias(&q1, &qd1, &mut hand);
        for i in 0..n {
            // sums of ~n^3 products of O(1) terms
            assert!(close(cqd[i], hand[i], 1e-12), "(C1 qd1)[{i}]: {} vs {}", cqd[i], hand[i]);
        }
    }
}

/// The printed (20)-(21) of the linearization paper's (= (24)-(27) of the backstepping paper):
/// $\tau = M_2^T(N + M_1^{-1}K_e q_2) + K_e(q_2 - q_1) + F_2 + \bar M u$,
/// $\ddot q_1 = N + M_1^{-1}(K_e q_2 - M_2 u)$, $N = -M_1^{-1}(C_1\dot q_1 + K_e q_1 + G_1 + F_1)$.
fn printed_partial_feedback<F: FlexJointModel>(f: &F, q: &[f64], qd: &[f64], u: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = f.n();
    let (q1, q2) = (&q[..n], &q[n..]);
    let mut big_n = vec![0.0; n];
    f.link_bias(q1, &qd[..n], &mut big_n);
    for i in 0..n {
        big_n[i] = -(big_n[i] + f.spring(i) * q1[i]);
    }
    solve_link(f, q1, &mut big_n, 1);
    let mut m1inv_kq2: Vec<f64> = (0..n).map(|i| f.spring(i) * q2[i]).collect();
    solve_link(f, q1, &mut m1inv_kq2, 1);
    let mut m1inv_m2: Vec<f64> = (0..n * n).map(|k| f.m2_entry(k / n, k % n)).collect();
    solve_link(f, q1, &mut m1inv_m2, n);
    let mut f2 = vec![0.0; n];
    f.motor_friction(&qd[n..], &mut f2);
    let mut tau = vec![0.0; n];
    for i in 0..n {
        let mut t = f.spring(i) * (q2[i] - q1[i]) + f2[i];
        for k in 0..n {
            t += f.m2_entry(k, i) * (big_n[k] + m1inv_kq2[k]);
        }
        for j in 0..n {
            let mut mbar = f.m3_entry(i, j);
            for k in 0..n {
                mbar -= f.m2_entry(k, i) * m1inv_m2[k * n + j];
            }
            t += mbar * u[j];
        }
        tau[i] = t;
    }
    let q1dd: Vec<f64> = (0..n).map(|i| big_n[i] + m1inv_kq2[i] - (0..n).map(|j| m1inv_m2[i * n + j] * u[j]).sum::<f64>()).collect();
    (tau, q1dd)
}

/// Under the partial-feedback torque, the forward dynamics give
/// $\ddot q_2 = u$ and $\ddot q_1 = J u + R$ (the backstepping paper's (3)) for n = 2, 3, 4
/// and the backstepping paper's robot; the torque and $\ddot q_1$ equal the printed
/// (20)-(21) of the linearization paper; and $J = -M_1^{-1}M_2$.
#[test]
fn partial_feedback_reproduces_the_forward_dynamics() {
    let mut rng = Rng(0xDEAD_BEEF);
    fn check<F: FlexJointModel + Lagrangian>(what: &str, f: &F, rng: &mut Rng) {
        let n = f.n();
        for _ in 0..20 {
            let (q, qd, u) = (rng.vec(2 * n, 3.0), rng.vec(2 * n, 2.0), rng.vec(n, 5.0));
            let pf = partial_feedback::<f64, F>(f, &q, &qd).unwrap();
            let mut tau = vec![0.0; n];
            pf.torque(&u, &mut tau);
            let mut qdd = vec![0.0; 2 * n];
            assert!(forward_dynamics::<f64, F>(f, &q, &qd, &tau, &mut qdd));
            let mut q1dd = vec![0.0; n];
            pf.unactuated_acceleration(&u, &mut q1dd);
            // Two solves with M (condition number <= ~1e2 here) on O(1e3)
            // forces: 1e-10 relative.
            for i in 0..n {
                assert!(close(qdd[n + i], u[i], 1e-10), "{what}: q2''[{i}] {} vs u {}", qdd[n + i], u[i]);
                assert!(close(qdd[i], q1dd[i], 1e-10), "{what}: q1''[{i}] {} vs Ju+R {}", qdd[i], q1dd[i]);
            }
            let (tau_p, q1dd_p) = printed_partial_feedback(f, &q, &qd, &u);
            for i in 0..n {
                assert!(close(tau[i], tau_p[i], 1e-10), "{what}: tau[{i}] {} vs printed (20) {}", tau[i], tau_p[i]);
                assert!(close(q1dd[i], q1dd_p[i], 1e-10), "{what}: q1''[{i}] vs printed (21)");
            }
            // the explicit motor-torque formula of the plants' `plant_input` (what the
            // traced controllers record): the same torque by another elimination order
            let state = [q.clone(), qd.clone()].concat();
            let mut tau_x = vec![0.0; n];
            flex_plant_input(f, &state, &u, &mut tau_x);
            for i in 0..n {
                assert!(close(tau_x[i], tau[i], 1e-10), "{what}: explicit tau[{i}] {} vs partial feedback {}", tau_x[i], tau[i]);
            }
            let mut m1inv_m2: Vec<f64> = (0..n * n).map(|k| f.m2_entry(k / n, k % n)).collect();
            solve_link(f, &q[..n], &mut m1inv_m2, n);
            for k in 0..n * n {
                assert!(close(pf.j[k], -m1inv_m2[k], 1e-11), "{what}: J[{k}]");
            }
        }
    }
    for n in 2..=4 {
        check(&format!("planar n={n}"), &planar(n), &mut rng);
    }
    check("constant M1", &constant_links(), &mut rng);
    check("user M2/M3", &planar_user_coupling(), &mut rng);
    check("flexjoint2", &FlexJoint2::default(), &mut rng);
}

/// The cascade view (21) driven by u equals the robot driven by the
/// partial-feedback torque, with $\xi = [q_1, \dot q_1, q_2, \dot q_2]$.
#[test]
fn cascade_view_equals_the_robot_under_partial_feedback() {
    let mut rng = Rng(99);
    for (what, robot) in robots() {
        let n = robot.n_links();
        for _ in 0..10 {
            let (x, u) = (rng.vec(4 * n, 2.0), rng.vec(n, 3.0));
            let pf = partial_feedback::<f64, FlexJoint>(&robot, &x[..2 * n], &x[2 * n..]).unwrap();
            let mut tau = vec![0.0; n];
            pf.torque(&u, &mut tau);
            let mut xd = vec![0.0; 4 * n];
            robot.xdot(0.0, &x, &tau, &mut xd);
            let xi: Vec<f64> = [&x[..n], &x[2 * n..3 * n], &x[n..2 * n], &x[3 * n..]].concat();
            let mut xid = vec![0.0; 4 * n];
            Cascade(robot.clone()).xdot(0.0, &xi, &u, &mut xid);
            let expected: Vec<f64> = [&xd[..n], &xd[2 * n..3 * n], &xd[n..2 * n], &xd[3 * n..]].concat();
            for k in 0..4 * n {
                // as in the partial-feedback test: two solves on O(1e3) forces
                assert!(close(xid[k], expected[k], 1e-10), "{what}: xi'[{k}] {} vs {}", xid[k], expected[k]);
            }
        }
    }
}

/// Power balance $\dot E = \dot q_2^T\tau - \dot q_1^T D_1\dot q_1 - \dot q_2^T D_2 \dot q_2$
/// along the dynamics; $\dot E$ is the dual part of $E(x + \varepsilon\dot x)$
/// (exact), so only the solve's rounding on O(1e3) terms remains.
#[test]
fn energy_balance_along_the_dynamics() {
    let mut rng = Rng(4242);
    for (what, robot) in robots() {
        let n = robot.n_links();
        for _ in 0..20 {
            let (x, tau) = (rng.vec(4 * n, 2.0), rng.vec(n, 10.0));
            let mut xd = vec![0.0; 4 * n];
            robot.xdot(0.0, &x, &tau, &mut xd);
            let xx: Vec<Dual64> = (0..4 * n).map(|i| Dual64::new(x[i], xd[i])).collect();
            let e_dot = robot.energy(&xx).eps;
            let qd = &x[2 * n..];
            let mut power = 0.0;
            let mut scale = 0.0;
            for i in 0..n {
                let (d1, d2) = (FlexJoint::damping(&robot.link_damping, i), FlexJoint::damping(&robot.motor_damping, i));
                power += qd[n + i] * tau[i] - d1 * qd[i] * qd[i] - d2 * qd[n + i] * qd[n + i];
                scale += (qd[n + i] * tau[i]).abs() + robot.stiffness[i] * x[i].abs() * qd[i].abs();
            }
            assert!((e_dot - power).abs() < 1e-11 * (1.0 + scale), "{what}: dE/dt {e_dot} vs power {power}");
        }
    }
    let two = FlexJoint2::default();
    for _ in 0..20 {
        let (x, tau) = (rng.vec(8, 2.0), rng.vec(2, 10.0));
        let mut xd = vec![0.0; 8];
        two.xdot(0.0, &x, &tau, &mut xd);
        let xx: Vec<Dual64> = (0..8).map(|i| Dual64::new(x[i], xd[i])).collect();
        let power = x[6] * tau[0] + x[7] * tau[1];
        // spring forces up to 200 * 4 and gravity 50: scale 1e3
        assert!((two.energy(&xx).eps - power).abs() < 1e-11 * 1e3, "flexjoint2");
    }
}

/// f64, Dual64 and Jet evaluate the same dynamics: equal values; the dual
/// part is the directional derivative (against a central difference); the
/// order-2 Taylor coefficient of the flow is $\frac12 (\partial_x F) F$ (from duals).
#[test]
fn f64_dual_and_jet_agree() {
    let mut rng = Rng(31337);
    let mut plants: Vec<(String, Box<dyn Plant>)> = robots().into_iter().map(|(w, r)| (w, Box::new(r) as Box<dyn Plant>)).collect();
    plants.push(("flexjoint2".into(), Box::new(FlexJoint2::default())));
    for (what, p) in &plants {
        let (ns, nu) = (p.n_states(), p.n_inputs());
        for _ in 0..5 {
            let (x, u, v) = (rng.vec(ns, 2.0), rng.vec(nu, 5.0), rng.vec(ns, 1.0));
            let mut f = vec![0.0; ns];
            p.xdot(0.0, &x, &u, &mut f);
            let xx: Vec<Dual64> = (0..ns).map(|i| Dual64::new(x[i], v[i])).collect();
            let uu: Vec<Dual64> = u.iter().map(|&u| Dual64::from_re(u)).collect();
            let mut fd = vec![Dual64::from_re(0.0); ns];
            p.xdot(0.0, &xx, &uu, &mut fd);
            let h = 1e-6;
            let shifted = |s: f64| {
                let xs: Vec<f64> = (0..ns).map(|i| x[i] + s * v[i]).collect();
                let mut out = vec![0.0; ns];
                p.xdot(0.0, &xs, &u, &mut out);
                out
            };
            let (fp, fm) = (shifted(h), shifted(-h));
            for i in 0..ns {
                // num-dual divides by multiplying with the reciprocal: a rounding apart from f64 per division
                assert!(close(fd[i].re, f[i], 1e-13), "{what}: dual value [{i}] {} vs {}", fd[i].re, f[i]);
                let fdiff = (fp[i] - fm[i]) / (2.0 * h);
                // O(h^2 |F'''|) ~ 1e-9 truncation plus 1e-16 |F| / h ~ 1e-7 rounding at |F| ~ 1e3
                assert!(close(fd[i].eps, fdiff, 1e-6), "{what}: dual derivative [{i}] {} vs {fdiff}", fd[i].eps);
            }
            // Jets along the flow (input held constant)
            let field = |xj: &[Jet], out: &mut [Jet]| {
                let uj: Vec<Jet> = u.iter().map(|&u| Jet::constant(u)).collect();
                p.xdot(0.0, xj, &uj, out);
            };
            let jets = flow_jets(&field, &x, 3).unwrap();
            let xf: Vec<Dual64> = (0..ns).map(|i| Dual64::new(x[i], f[i])).collect();
            let mut jf = vec![Dual64::from_re(0.0); ns];
            p.xdot(0.0, &xf, &uu, &mut jf);
            for i in 0..ns {
                assert!(close(jets[i].coeff(1), f[i], 1e-13), "{what}: jet order 1 [{i}]");
                // the Jacobian-vector product by a dual vs by the jet recurrence: both exact, rounding only
                assert!(
                    close(jets[i].coeff(2), 0.5 * jf[i].eps, 1e-11),
                    "{what}: jet order 2 [{i}] {} vs {}",
                    jets[i].coeff(2),
                    0.5 * jf[i].eps
                );
            }
        }
    }
}

/// Through TOML and back as `Box<dyn Plant>`: same parameters, same dynamics.
#[test]
fn typetag_round_trip_through_toml() {
    let mut plants: Vec<Box<dyn Plant>> = robots().into_iter().map(|(_, r)| Box::new(r) as Box<dyn Plant>).collect();
    plants.push(Box::new(FlexJoint2::default()));
    plants.push(Box::new(FlexJoint2 { p7: 30.0, k2: 150.0, ..Default::default() }));
    for p in &plants {
        let text = toml::to_string(p).unwrap();
        let back: Box<dyn Plant> = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(toml::to_string(&back).unwrap(), text);
        let ns = p.n_states();
        let x: Vec<f64> = (0..ns).map(|i| 0.1 * i as f64 - 0.3).collect();
        let u = vec![0.7; p.n_inputs()];
        let (mut a, mut b) = (vec![0.0; ns], vec![0.0; ns]);
        p.xdot(0.0, &x, &u, &mut a);
        back.xdot(0.0, &x, &u, &mut b);
        assert_eq!(a, b);
    }
}

/// Scenario tables as a user writes them: defaults fill in, integers are accepted.
#[test]
fn scenario_tables_parse_with_defaults() {
    let two: Box<dyn Plant> = toml::from_str("type = \"flexjoint2\"\np7 = 40\n").unwrap();
    let two = two.as_any().downcast_ref::<FlexJoint2>().unwrap();
    assert_eq!(*two, FlexJoint2 { p7: 40.0, ..Default::default() });
    let text = r#"
type = "flexjoint"
stiffness = [100.0, 200.0, 150.0]
m2 = [[0, 0.2, 0.1], [0, 0, 0.1], [0, 0, 0]]
m3 = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
motor_damping = [0.1, 0.1, 0.1]
[links]
kind = "planar-arm"
masses = [1, 1, 1]
lengths = [0.5, 0.5, 0.5]
gravity = 9.81
"#;
    let p: Box<dyn Plant> = toml::from_str(text).unwrap();
    p.validate().unwrap();
    assert_eq!(p.n_states(), 12);
    assert_eq!(p.state_names()[..3], ["q1_1", "q1_2", "q1_3"]);
    assert_eq!(p.state_names()[9], "dq2_1");
    assert_eq!(p.input_names(), ["tau_1", "tau_2", "tau_3"]);
    assert!(p.as_lagrangian().is_some());
    let bad = text.replace("gravity = 9.81", "gravity = 9.81\nmass = 3");
    assert!(toml::from_str::<Box<dyn Plant>>(&bad).is_err(), "unknown keys are refused");
    assert!(p.cascade_form().is_some(), "the flexible-joint robot offers its cascade form");
}

/// The backstepping paper, section 4: at rest at $q_e = [0, 0, 0, p_7/k_2]$ the torque
/// $\tau = (0, p_7)$ ("the steady state of $\tau_2$ is equal to $p_7$") holds
/// the robot still.
#[test]
fn seed_002_equilibrium_is_held_by_tau2_equal_p7() {
    let p = FlexJoint2::default();
    let x = [0.0, 0.0, 0.0, p.p7 / p.k2, 0.0, 0.0, 0.0, 0.0];
    let mut xd = [1.0; 8];
    p.xdot(0.0, &x, &[0.0, p.p7], &mut xd);
    // spring force k2 * p7/k2 against p7: one rounding of 50
    assert!(xd.iter().all(|v| v.abs() < 1e-13), "{xd:?}");
}

#[test]
fn bad_parameters_are_refused_with_their_key() {
    let err = |p: &dyn Plant| p.validate().unwrap_err().to_string();
    assert!(FlexJoint::default().validate().is_ok());
    assert!(FlexJoint2::default().validate().is_ok());
    let mut p = planar(3);
    p.stiffness[1] = -1.0;
    assert!(err(&p).contains("plant.stiffness[1]"));
    let mut p = planar(3);
    p.m2[2][0] = 0.1;
    assert!(err(&p).contains("plant.m2[2][0]"), "{}", err(&p));
    let mut p = planar(3);
    p.m3[1][1] = 0.01; // rotor inertia below the coupling it carries
    assert!(err(&p).contains("plant.m3"), "{}", err(&p));
    let mut p = planar(3);
    p.m3[0][1] = 0.5;
    assert!(err(&p).contains("plant.m3[1][0]"), "{}", err(&p));
    let mut p = planar(3);
    if let LinkInertia::PlanarArm { masses, .. } = &mut p.links {
        masses.pop();
    }
    assert!(err(&p).contains("plant.links.masses"));
    let mut p = planar(2);
    if let LinkInertia::PlanarArm { lengths, .. } = &mut p.links {
        lengths[0] = f64::NAN;
    }
    assert!(err(&p).contains("plant.links.lengths[0]"));
    let mut p = constant_links();
    p.links = LinkInertia::Constant { m1: vec![vec![1.0, 2.0, 0.0], vec![2.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]] };
    assert!(err(&p).contains("plant.links.m1"), "{}", err(&p));
    let mut p = planar(2);
    p.motor_damping = vec![0.1, -0.1];
    assert!(err(&p).contains("plant.motor_damping[1]"));
    let p = FlexJoint { stiffness: vec![100.0], ..planar(1) };
    assert!(err(&p).contains("plant.stiffness"));
    // inconsistent sizes give NaN dynamics, never a panic
    let mut p = planar(3);
    p.m3.pop();
    let mut xd = vec![0.0; 12];
    p.xdot(0.0, &[0.1; 12], &[0.0; 3], &mut xd);
    assert!(xd[6..].iter().all(|v| v.is_nan()));

    assert!(err(&FlexJoint2 { p3: f64::NAN, ..Default::default() }).contains("plant.p3"));
    assert!(err(&FlexJoint2 { k1: 0.0, ..Default::default() }).contains("plant.k1"));
    assert!(err(&FlexJoint2 { p2: -2.0, ..Default::default() }).contains("plant.p2"));
    // (min M11) p6 = 1.5 < p4^2 = 1.69: M not positive definite
    assert!(err(&FlexJoint2 { p4: 1.3, ..Default::default() }).contains("plant.p4"));

    let mut p = planar(3);
    assert!(p.check_assumption_4().is_ok());
    p.m2[1][2] = 0.0;
    assert!(p.check_assumption_4().unwrap_err().to_string().contains("plant.m2[1][2]"));
}

/// `FlexJoint2::validate`'s closed-form test of M > 0 (Schur complement)
/// against the sampled Cholesky test the n-link arm uses, on random inertia
/// parameters around the positive-definiteness boundary: they agree wherever
/// the margin p6 min(p1, p1 + p2) - p4^2 exceeds 1e-6 relative (the sampled
/// test's pivot tolerance is 1e-12; near the boundary its 67 configurations
/// may miss cos^2 q12 = 0 or 1 exactly, so that band is skipped).
#[test]
fn flexjoint2_closed_form_mass_test_agrees_with_sampling() {
    let mut rng = Rng(31);
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..2000 {
        let r = rng.vec(4, 1.0);
        let p = FlexJoint2 { p1: 1.0 + r[0].abs() * 4.0, p2: r[1] * 3.0, p4: r[2] * 3.0, p6: 0.5 + r[3].abs() * 2.0, ..Default::default() };
        if p.p1 + p.p2 <= 0.1 {
            continue;
        }
        let margin = p.p6 * p.p1.min(p.p1 + p.p2) - p.p4 * p.p4;
        if margin.abs() < 1e-6 * p.p4 * p.p4 {
            continue;
        }
        let closed = p.validate();
        let sampled = check_mass_matrix(&p, "plant.p2", "plant.p4");
        assert_eq!(closed.is_ok(), sampled.is_ok(), "{p:?}: closed form {closed:?}, sampled {sampled:?}");
        if closed.is_ok() { ok += 1 } else { refused += 1 }
    }
    assert!(ok > 200 && refused > 200, "both sides of the boundary: {ok} accepted, {refused} refused");
}

/// A jet of `len` coefficients: value `v0`, the others uniform in [-1, 1].
fn random_jet(rng: &mut Rng, v0: f64, len: usize) -> Jet {
    let mut c = rng.vec(len, 1.0);
    c[0] = v0;
    Jet::from_coeffs(&c)
}

/// `got` against `want` coefficient by coefficient (NaN fails), each
/// relative to the largest coefficient of the same order over all entries
/// (entries that vanish or stay constant are judged at the matrix's scale).
fn assert_jets_close(what: &str, got: &[Jet], want: &[Jet], len: usize, tol: f64) {
    for k in 0..len {
        let scale = want.iter().fold(f64::MIN_POSITIVE, |a, w| a.max(w.coeff(k).abs()));
        for (e, (g, w)) in got.iter().zip(want).enumerate() {
            let err = (g.coeff(k) - w.coeff(k)).abs();
            assert!(err <= tol * scale, "{what}: entry {e}, coefficient {k}: {} vs {} (scale {scale})", g.coeff(k), w.coeff(k));
        }
    }
}

/// The jet path of [`LagrangianPlant`] (polarization and duals over jets)
/// equals the hand-written $M$ and $N$ on jets of order 12 and 16 (lengths
/// 13 and 17) at random jet-valued points, for every robot of [`robots`]
/// (planar arms from `planar_with_rotors`, n = 2, 3, 4, with gravity and
/// friction; a user coupling; a constant $M_1$; the default) and the seed
/// 002 robot.
///
/// Tolerance 1e-11 of each order's scale: the geometric $T$ of the planar arm
/// sums products $\sin\theta_k\sin\theta_l + \cos\theta_k\cos\theta_l$
/// whose jets are up to ~100x larger than their sum
/// $\cos(\theta_k - \theta_l)$ (the hand-written form), which costs about two
/// digits; the polarization adds a few roundings. Measured worst: 2.1e-13 for
/// $M$, 2.4e-15 for $N$ (50x headroom). The old jet path (NaN from order 2)
/// and any missing term fail it by O(1).
#[test]
fn jet_path_of_the_lagrangian_equals_the_hand_written_terms() {
    fn check<A: Lagrangian, B: Lagrangian>(what: &str, a: &A, b: &B, rng: &mut Rng) {
        let nq = MechanicalDims::n_q(a);
        for len in [13, 17] {
            for _ in 0..5 {
                let (q0, v0) = (rng.vec(nq, 3.0), rng.vec(nq, 2.0));
                let q: Vec<Jet> = q0.iter().map(|&v| random_jet(rng, v, len)).collect();
                let qd: Vec<Jet> = v0.iter().map(|&v| random_jet(rng, v, len)).collect();
                let (mut ma, mut mb) = (vec![Jet::constant(0.0); nq * nq], vec![Jet::constant(0.0); nq * nq]);
                MechanicsOf::<Jet>::mass_matrix(a, &q, &mut ma);
                MechanicsOf::<Jet>::mass_matrix(b, &q, &mut mb);
                let (mut na, mut nb) = (vec![Jet::constant(0.0); nq], vec![Jet::constant(0.0); nq]);
                MechanicsOf::<Jet>::bias(a, &q, &qd, &mut na);
                MechanicsOf::<Jet>::bias(b, &q, &qd, &mut nb);
                assert_jets_close(&format!("{what}, M, length {len}"), &mb, &ma, len, 1e-11);
                assert_jets_close(&format!("{what}, N, length {len}"), &nb, &na, len, 1e-11);
            }
        }
    }
    let mut rng = Rng(0x0DDB_1A5E_5BAD_5EED);
    for (what, robot) in robots() {
        check(&what, &robot, &LagrangianPlant(robot.clone()), &mut rng);
    }
    let two = FlexJoint2::default();
    check("flexjoint2", &two, &LagrangianPlant(two.clone()), &mut rng);
}

/// Lie derivatives of order 0..=16 of a closed loop under a smooth feedback
/// $u = u_0 - Kx$ (random $K$, $u_0$), for a linear output $h = q_{1,1}$ and a
/// nonlinear one, through [`LagrangianPlant`] equal those through the
/// hand-written plant: the backstepping paper's robot, the default 2-link arm and a 3-link
/// arm (`planar_with_rotors`, gravity, friction), three random states each.
///
/// Values grow like $\omega^k$ (to ~1e36 at order 16); each is compared with
/// its own size, or with its neighbours' geometric mean where it dips by
/// cancellation. Order $k$ passes through $k$ evaluations of the field, each
/// rounding differently on the two routes (the geometric $T$ costs two digits,
/// see above), amplified by the flow: measured worst 4.3e-12 (typically
/// 1e-14), so 1e-10 leaves a factor 20. A wrong order-$k$ coefficient of $N$
/// changes $L^k h$ by O(1).
#[test]
fn lie_derivatives_through_the_lagrangian_equal_the_hand_written_ones() {
    use nrfl_core::lie::{MAX_ORDER, lie_derivatives};
    fn check<A: Dynamics<Jet> + Dims, B: Dynamics<Jet> + Dims>(what: &str, a: &A, b: &B, rng: &mut Rng) {
        let (ns, nu) = (a.n_states(), a.n_inputs());
        let gains = rng.vec(nu * ns, 2.0);
        let u0 = rng.vec(nu, 5.0);
        let feedback = |x: &[Jet], u: &mut [Jet]| {
            for i in 0..nu {
                u[i] = Jet::constant(u0[i]);
                for j in 0..ns {
                    u[i] -= x[j] * gains[i * ns + j];
                }
            }
        };
        let fa = |x: &[Jet], out: &mut [Jet]| {
            let mut u = vec![Jet::constant(0.0); nu];
            feedback(x, &mut u);
            a.xdot(0.0, x, &u, out);
        };
        let fb = |x: &[Jet], out: &mut [Jet]| {
            let mut u = vec![Jet::constant(0.0); nu];
            feedback(x, &mut u);
            b.xdot(0.0, x, &u, out);
        };
        let linear = |x: &[Jet]| x[0];
        let nonlinear = |x: &[Jet]| x[1].sin() * x[ns / 2] + x[0] * x[ns - 1];
        for _ in 0..3 {
            let x0 = rng.vec(ns, 1.0);
            for (name, h) in [("q1_1", &linear as &dyn Fn(&[Jet]) -> Jet), ("nonlinear", &nonlinear)] {
                let la = lie_derivatives(&fa, h, &x0, MAX_ORDER).unwrap();
                let lb = lie_derivatives(&fb, h, &x0, MAX_ORDER).unwrap();
                for k in 0..=MAX_ORDER {
                    let neighbours = if k == 0 || k == MAX_ORDER { 0.0 } else { (la[k - 1] * la[k + 1]).abs().sqrt() };
                    let scale = la[k].abs().max(neighbours).max(f64::MIN_POSITIVE);
                    assert!(
                        (lb[k] - la[k]).abs() <= 1e-10 * scale,
                        "{what}, h = {name}, x0 = {x0:?}: L^{k} h = {} (energies) vs {} (hand-written)",
                        lb[k],
                        la[k]
                    );
                }
            }
        }
    }
    let mut rng = Rng(0x7777_0000_1234_0077);
    let two = FlexJoint2::default();
    check("flexjoint2", &two, &LagrangianPlant(two.clone()), &mut rng);
    let arm = FlexJoint::default();
    check("default", &arm, &LagrangianPlant(arm.clone()), &mut rng);
    let arm3 = planar(3);
    check("planar n=3", &arm3, &LagrangianPlant(arm3.clone()), &mut rng);
}

/// The motor-first block $LDL^T$ ([`flex_solve_mass`]) against the pivoting
/// LU on the whole assembled $M$ ([`flex_mass`]), and against the generic
/// $LDL^T$ of the assembled $M$, for every variant, n = 2..9 (n = 9 takes the
/// heap scratch), three right-hand sides at random states.
///
/// Each solver is backward stable with normwise backward error
/// $\eta \le n_q\gamma_{3n_q+1}$ ($LDL^T$; the block route is the $LDL^T$ of a
/// symmetric permutation of $M$) or $\rho\,n_q\gamma_{3n_q+1}$ (LU, growth $\rho \le 2^{n_q-1}$),
/// so two solutions differ by at most $\kappa(\eta_1 + \eta_2)$ relative to
/// $\|x\|$ (first order; factor 2 for the rest), $\kappa \le \kappa_F =
/// \|M\|_F\|M^{-1}\|_F$ computed here. The residual of the block solve is
/// bounded by its backward error alone: $\|Mx - r\| \le 2(\eta + (n_q+1)u)\|M\|_F\|x\|$.
#[test]
fn block_ldlt_solves_like_lu_on_the_whole_mass_matrix() {
    let mut rng = Rng(0x005E_ED0F_B10C);
    fn check<F: FlexJointModel>(what: &str, f: &F, rng: &mut Rng) {
        let (n, k) = (f.n(), 3);
        let nq = 2 * n;
        let u = f64::EPSILON / 2.0;
        let nf = nq as f64;
        for _ in 0..10 {
            let q = rng.vec(nq, 3.0);
            let r = rng.vec(nq * k, 100.0);
            let mut x = r.clone();
            flex_solve_mass(f, &q[..n], &mut x, k);
            let mut m = vec![0.0; nq * nq];
            flex_mass(f, &q, &mut m);
            // M^{-1} by LU, for kappa_F
            let mut inv = vec![0.0; nq * nq];
            for c in 0..nq {
                let mut a = m.clone();
                let mut e = vec![0.0; nq];
                e[c] = 1.0;
                assert!(solve_in_place(&mut a, &mut e));
                for i in 0..nq {
                    inv[i * nq + c] = e[i];
                }
            }
            let fro = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let kappa = fro(&m) * fro(&inv);
            let eta = nf * (3.0 * nf + 1.0) * u;
            let mut chol = m.clone();
            let mut xc = r.clone();
            nrfl_core::linalg::solve_spd_in_place(&mut chol, &mut xc, k);
            for col in 0..k {
                let xb: Vec<f64> = (0..nq).map(|i| x[i * k + col]).collect();
                let mut a = m.clone();
                let mut xl: Vec<f64> = (0..nq).map(|i| r[i * k + col]).collect();
                assert!(solve_in_place(&mut a, &mut xl));
                let xg: Vec<f64> = (0..nq).map(|i| xc[i * k + col]).collect();
                let diff = |a: &[f64], b: &[f64]| fro(&a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<_>>()) / fro(b);
                let lu_bound = 2.0 * kappa * eta * (1.0 + 2f64.powi(nq as i32 - 1));
                assert!(diff(&xb, &xl) <= lu_bound, "{what}: block vs LU {:e} > {lu_bound:e}", diff(&xb, &xl));
                let chol_bound = 2.0 * kappa * 2.0 * eta;
                assert!(diff(&xb, &xg) <= chol_bound, "{what}: block vs whole-matrix LDL^T {:e} > {chol_bound:e}", diff(&xb, &xg));
                let res: Vec<f64> = (0..nq).map(|i| (0..nq).map(|j| m[i * nq + j] * xb[j]).sum::<f64>() - r[i * k + col]).collect();
                let res_bound = 2.0 * (eta + (nf + 1.0) * u) * fro(&m) * fro(&xb);
                assert!(fro(&res) <= res_bound, "{what}: residual {:e} > {res_bound:e}", fro(&res));
            }
        }
    }
    for (what, robot) in robots() {
        check(&what, &robot, &mut rng);
    }
    for n in [5, 8, 9] {
        let arm = long_arm(n);
        arm.validate().unwrap();
        check(&format!("long arm n={n}"), &arm, &mut rng);
    }
    check("flexjoint2", &FlexJoint2::default(), &mut rng);
}

/// A mass matrix that is not positive definite (which `validate` refuses)
/// gives non-finite accelerations without a panic (on lanes: `crate::lanes_tests`);
/// the velocities are still copied. Three ways: a rotor inertia below the
/// coupling it carries (the Schur complement fails), a motor inertia that is
/// not positive definite ($M_3$ itself), the backstepping paper's robot with $p_4^2/p_6 > M_{1,11}$.
#[test]
fn mass_matrices_that_are_not_positive_definite_give_non_finite_accelerations() {
    let mut schur = planar(3);
    schur.m3[1][1] = 0.01;
    let mut motor = planar(3);
    motor.m3[2][2] = -0.2;
    let two = FlexJoint2 { p6: 0.01, ..FlexJoint2::default() };
    let plants: Vec<(&str, &dyn Plant)> = vec![("schur", &schur), ("motor", &motor), ("flexjoint2", &two)];
    let mut rng = Rng(99);
    for (what, p) in plants {
        assert!(p.validate().is_err(), "{what}: validate must refuse it");
        let (ns, nu) = (p.n_states(), p.n_inputs());
        let nq = ns / 2;
        for _ in 0..5 {
            let (x, u) = (rng.vec(ns, 1.0), rng.vec(nu, 1.0));
            let mut f = vec![0.0; ns];
            p.xdot(0.0, &x, &u, &mut f);
            assert_eq!(&f[..nq], &x[nq..], "{what}: velocities");
            // planar(3) with m3[1][1] = 0.01 fails at every q (the rotor's own
            // coupling exceeds it); the others fail everywhere by construction
            assert!(f[nq..].iter().all(|v| !v.is_finite()), "{what}: {f:?}");
        }
    }
}
