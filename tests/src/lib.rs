//! Shared helpers of the workspace-level integration tests (the papers reproduced).

pub mod ddjet;
pub mod jet_f64_baseline;

/// Deterministic uniform samples in [-1, 1) (xorshift64*): tests need no RNG crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed.wrapping_mul(0x9E3779B97F4A7C15) | 1)
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let r = self.0.wrapping_mul(0x2545F4914F6CDD1D);
        (r >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    pub fn vec(&mut self, scale: &[f64]) -> Vec<f64> {
        scale.iter().map(|s| s * self.uniform()).collect()
    }
}

/// The exact solution of the Brunovsky chain $z^{(6)}_1 = -\sum k_i z_i$ with all
/// poles at $-\lambda$, by an independent route: $z_1(t) = e^{-\lambda t} q(t)$ with
/// $q^{(m)}(0) = \sum_j \binom{m}{j}\lambda^{m-j} z_1^{(j)}(0)$ (a quintic), and
/// $z_{i+1} = \dot z_i$ computed on the polynomial: $\frac{d}{dt}(e^{-\lambda t} q) = e^{-\lambda t}(q' - \lambda q)$.
pub fn brunovsky_solution(z0: &[f64], lambda: f64, t: f64) -> Vec<f64> {
    let n = z0.len();
    // q coefficients (ascending) from the Taylor data of e^{λt} z1 at 0
    let mut q = vec![0.0; n];
    let mut fact = 1.0;
    for m in 0..n {
        if m > 0 {
            fact *= m as f64;
        }
        let mut binom = 1.0;
        let mut s = 0.0;
        for j in 0..=m {
            s += binom * lambda.powi((m - j) as i32) * z0[j];
            binom = binom * (m - j) as f64 / (j + 1) as f64;
        }
        q[m] = s / fact;
    }
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let val: f64 = q.iter().rev().fold(0.0, |acc, c| acc * t + c);
        out.push((-lambda * t).exp() * val);
        // q <- q' - λ q
        let mut next = vec![0.0; n];
        for k in 0..n {
            let d = if k + 1 < n { (k + 1) as f64 * q[k + 1] } else { 0.0 };
            next[k] = d - lambda * q[k];
        }
        q = next;
    }
    out
}

/// The planar test arm of the flexible-joint tests (the linearization and backstepping papers), n <= 5
/// links: rotors on the previous link, so $M_2$ is strictly upper triangular with
/// $m_{i,i+1} = I_{r,i+1} \ne 0$ (the linearization paper's Assumption 4) and $M_1$ is full.
pub fn planar_arm(n: usize, gravity: f64) -> nrfl_models::FlexJoint {
    let masses = [1.0, 0.8, 0.6, 0.5, 0.4];
    let lengths = [0.6, 0.5, 0.4, 0.3, 0.3];
    let inertias = [0.05, 0.03, 0.02, 0.01, 0.01];
    let rotors = [0.3, 0.25, 0.2, 0.15, 0.1];
    let k = [100.0, 80.0, 60.0, 50.0, 40.0];
    nrfl_models::FlexJoint::planar_with_rotors(&masses[..n], &lengths[..n], &inertias[..n], &rotors[..n], &k[..n], gravity)
}

/// $\dot V(x)$ along the field `f` by a central difference over straight-line
/// steps $x \pm h f(x)$ (the flow to $O(h^2)$): a second route to a Lyapunov
/// function's analytic rate.
pub fn rate_along(f: impl Fn(&[f64]) -> Vec<f64>, v: impl Fn(&[f64]) -> f64, x: &[f64], h: f64) -> f64 {
    let dx = f(x);
    let xp: Vec<f64> = x.iter().zip(&dx).map(|(a, d)| a + h * d).collect();
    let xm: Vec<f64> = x.iter().zip(&dx).map(|(a, d)| a - h * d).collect();
    (v(&xp) - v(&xm)) / (2.0 * h)
}

/// The 3-link vertical arm of `scenarios/flexjoint3-triangular.toml` and
/// `flexjoint3-linearizing.toml`, as the scenarios give it (validated); the
/// first has `gravity = 9.81`, the second 0.
pub fn flexjoint3_scenario_plant(gravity: f64) -> Box<dyn nrfl_core::Plant> {
    let plant: Box<dyn nrfl_core::Plant> = serde_json::from_str(&format!(
        r#"{{
            "type": "flexjoint",
            "m2": [[0.0, 0.25, 0.2], [0.0, 0.0, 0.2], [0.0, 0.0, 0.0]],
            "m3": [[0.3, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.2]],
            "stiffness": [100.0, 80.0, 60.0],
            "links": {{"kind": "planar-arm", "masses": [1.0, 0.8, 0.6], "lengths": [0.6, 0.5, 0.4], "inertias": [0.3, 0.23, 0.02], "gravity": {gravity:?}}}
        }}"#
    ))
    .expect("the scenario's plant table");
    plant.validate().expect("the scenario's plant is valid");
    plant
}

/// Asserts that the controller's law on lanes ([`nrfl_core::Controller::on_lanes`],
/// which must be offered) gives each lane its `f64` torque bit for bit, on the
/// states taken [`nrfl_core::LANES`] at a time (a last partial group is left out).
pub fn assert_lanes_match_f64<C: nrfl_core::Controller + ?Sized>(what: &str, c: &C, states: &[Vec<f64>]) {
    use nrfl_core::{Batch, LANES, Lanes, Mode};
    let on_lanes = c.on_lanes().unwrap_or_else(|| panic!("{what}: the law is offered on lanes"));
    let (nx, nu) = (c.n_states(), c.n_inputs());
    for group in states.chunks_exact(LANES) {
        let xl: Vec<Batch> = (0..nx).map(|i| Lanes(std::array::from_fn(|l| group[l][i]))).collect();
        let mut ul = vec![Batch::splat(f64::NAN); nu];
        on_lanes.control(f64::NAN, &xl, &Mode::default(), &mut ul);
        for (l, x) in group.iter().enumerate() {
            let mut u = vec![f64::NAN; nu];
            c.control(0.0, x, &Mode::default(), &mut u);
            for (k, uk) in u.iter().enumerate() {
                assert_eq!(ul[k].0[l].to_bits(), uk.to_bits(), "{what}, lane {l}, input {k}");
            }
        }
    }
}
