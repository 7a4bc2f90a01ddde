//! A 3-link flexible-joint robot written outside nrfl with the building block
//! [`nrfl_models::flexjoint::FlexJointModel`]: the user gives $M_1(q_1)$, the
//! link-side bias $C_1\dot q_1 + G_1$, $M_2$, $M_3$ and the stiffnesses,
//! generic over the scalar; [`nrfl_models::flexible_joint!`] derives the
//! dynamics, the mechanical structure and the cascade form (the linearization paper's (21)),
//! so `cascade-linearizing`, `triangular-backstepping` and `nrfl check` work
//! on it from scenario files (`flex3-*.toml`).
//!
//! $M_1 = \mathrm{diag}(3, 2, 1.5) + w w^T$ with a constant $w$ (so
//! $C_1 = 0$), gravity-like $G_1 = (g_1\sin q_{1,1},\ g_2\sin q_{1,2},\ 0)$,
//! $M_2$ with $m_{12}, m_{23} \ne 0$ (the linearization paper's Assumption 4), $M_3$ diagonal.

use nrfl_core::{CascadeForm, Error, Plant, Scalar};
use nrfl_models::flexjoint::{self, FlexJointModel};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Flex3 {
    /// The rank-one part of $M_1$.
    pub w: [f64; 3],
    /// $g_1, g_2$ of $G_1$.
    pub gravity: [f64; 2],
    /// $m_{12}$, $m_{23}$ of $M_2$.
    pub coupling: [f64; 2],
    /// $\mathrm{diag}(M_3)$.
    pub motors: [f64; 3],
    /// $k_1, k_2, k_3$.
    pub stiffness: [f64; 3],
}

impl Default for Flex3 {
    fn default() -> Self {
        Flex3 { w: [0.5, 0.3, 0.2], gravity: [4.0, 2.0], coupling: [0.2, 0.1], motors: [1.0, 0.8, 0.6], stiffness: [100.0, 150.0, 200.0] }
    }
}

impl FlexJointModel for Flex3 {
    fn n(&self) -> usize {
        3
    }
    fn link_inertia<S: Scalar>(&self, _q1: &[S], out: &mut [S]) {
        let d = [3.0, 2.0, 1.5];
        for i in 0..3 {
            for j in 0..3 {
                out[i * 3 + j] = S::cst(if i == j { d[i] } else { 0.0 } + self.w[i] * self.w[j]);
            }
        }
    }
    fn link_bias<S: Scalar>(&self, q1: &[S], _qd1: &[S], out: &mut [S]) {
        out[0] = q1[0].sin() * self.gravity[0];
        out[1] = q1[1].sin() * self.gravity[1];
        out[2] = S::zero();
    }
    fn m2_entry(&self, i: usize, j: usize) -> f64 {
        match (i, j) {
            (0, 1) => self.coupling[0],
            (1, 2) => self.coupling[1],
            _ => 0.0,
        }
    }
    fn m3_entry(&self, i: usize, j: usize) -> f64 {
        if i == j { self.motors[i] } else { 0.0 }
    }
    fn spring(&self, i: usize) -> f64 {
        self.stiffness[i]
    }
}

nrfl_models::flexible_joint!(Flex3);

#[typetag::serde(name = "flex3")]
impl Plant for Flex3 {
    fn state_names(&self) -> Vec<String> {
        flexjoint::state_names(3)
    }
    fn input_names(&self) -> Vec<String> {
        (1..=3).map(|i| format!("tau_{i}")).collect()
    }
    fn validate(&self) -> Result<(), Error> {
        for (i, k) in self.stiffness.iter().enumerate() {
            nrfl_core::error::require_positive(&format!("plant.stiffness[{i}]"), *k)?;
        }
        for (i, m) in self.motors.iter().enumerate() {
            nrfl_core::error::require_positive(&format!("plant.motors[{i}]"), *m)?;
        }
        // M positive definite at sampled link angles (M3 must exceed M2^T M1^-1 M2)
        flexjoint::check_mass_matrix(self, "plant.w", "plant.motors")
    }
    fn as_lagrangian(&self) -> Option<&dyn nrfl_core::mechanics::Lagrangian> {
        Some(self)
    }
    fn cascade_form(&self) -> Option<&(dyn CascadeForm + 'static)> {
        Some(self)
    }
    /// The terms above are branch-free generic code and do not read `t`, and
    /// so is what `flexible_joint!` derives from them: batched sweeps.
    fn on_lanes(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Batch>> {
        Some(self)
    }
    /// The same generic code, traced once per model (a parameter sweep's lanes).
    fn on_symbols(&self) -> Option<&dyn nrfl_core::Dynamics<nrfl_core::Sym>> {
        Some(self)
    }
}
