//! A plant defined outside the nrfl workspace crates, using only nrfl's public
//! API: a *scaled* second-order chained system
//! $$\ddot y_1 = u_1,\quad \ddot y_2 = u_2,\quad \ddot y_3 = a\, y_2 u_1,$$
//! which the coordinate change $x = (y_1, \dot y_1, y_2, \dot y_2, y_3/a, \dot y_3/a)$
//! brings into the chained form (16). Implementing [`NormalForm`] is all it
//! takes for the chained-form paper's controllers (`chained-linearizing`,
//! `chained-switching`) to drive it; registering it with typetag makes
//! `type = "scaled-chained"` valid in scenario files; and `main` is one line.
//!
//! The second plant, [`flex3::Flex3`] (`type = "flex3"`), is a 3-link
//! flexible-joint robot from the building block `FlexJointModel`: it runs
//! under the linearization paper's and the backstepping paper's generic controllers and `nrfl check`.

mod flex3;

use nrfl_core::{Dims, Dynamics, Error, FormMapsOf, NormalForm, Plant, Scalar, Sym};
use serde::{Deserialize, Serialize};

/// $\ddot y_3 = a\,y_2 u_1$ with a nonzero coupling $a$.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScaledChained {
    pub a: f64,
}

impl Dims for ScaledChained {
    fn n_states(&self) -> usize {
        6
    }
    fn n_inputs(&self) -> usize {
        2
    }
}

impl<S: Scalar> Dynamics<S> for ScaledChained {
    fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) {
        out[0] = x[1];
        out[1] = u[0];
        out[2] = x[3];
        out[3] = u[1];
        out[4] = x[5];
        out[5] = x[2] * u[0] * self.a;
    }
}

#[typetag::serde(name = "scaled-chained")]
impl Plant for ScaledChained {
    fn state_names(&self) -> Vec<String> {
        ["y1", "dy1", "y2", "dy2", "y3", "dy3"].map(String::from).to_vec()
    }
    fn input_names(&self) -> Vec<String> {
        vec!["u1".into(), "u2".into()]
    }
    fn validate(&self) -> Result<(), Error> {
        if self.a.is_finite() && self.a != 0.0 { Ok(()) } else { Err(Error::invalid("plant.a", self.a, "must be finite and nonzero")) }
    }
    fn normal_form(&self) -> Option<&dyn NormalForm> {
        Some(self)
    }
    /// The dynamics are generic, branch-free and do not read `t`: sweeps
    /// integrate 8 samples at a time (AVX2 where the CPU has it).
    fn on_lanes(&self) -> Option<&dyn Dynamics<nrfl_core::Batch>> {
        Some(nrfl_core::Vectorized::of(self))
    }
    /// The same code on the tracing scalar: a sweep traces plant and law into one tape.
    fn on_symbols(&self) -> Option<&dyn Dynamics<Sym>> {
        Some(self)
    }
}

/// The form's maps on any scalar: the `f64` maps below and the traced ones
/// (`NormalForm::on_symbols`) are this code, so (25) through this form traces
/// with the plant, and a sweep under `chained-linearizing` runs on lanes, a
/// sweep over `a` included (each lane its own plant).
impl<S: Scalar> FormMapsOf<S> for ScaledChained {
    fn map_to_form(&self, x: &[S], y: &mut [S]) {
        y[..4].copy_from_slice(&x[..4]);
        y[4] = x[4] / self.a;
        y[5] = x[5] / self.a;
    }
    /// The inputs are the same in both coordinates.
    fn map_input_to_plant(&self, _x: &[S], w: &[S], u: &mut [S]) {
        u[..2].copy_from_slice(&w[..2]);
    }
}

impl NormalForm for ScaledChained {
    fn form(&self) -> &'static str {
        "chained"
    }
    fn n_form_states(&self) -> usize {
        6
    }
    fn to_form(&self, x: &[f64], y: &mut [f64]) -> bool {
        self.map_to_form(x, y);
        true
    }
    fn from_form(&self, y: &[f64], x: &mut [f64]) -> bool {
        x[..4].copy_from_slice(&y[..4]);
        x[4] = y[4] * self.a;
        x[5] = y[5] * self.a;
        true
    }
    fn input_to_plant(&self, x: &[f64], w: &[f64], u: &mut [f64]) -> bool {
        self.map_input_to_plant(x, w, u);
        true
    }
    fn input_to_form(&self, _x: &[f64], u: &[f64], w: &mut [f64]) -> bool {
        w[..2].copy_from_slice(&u[..2]);
        true
    }
    fn singularity(&self, _x: &[f64]) -> f64 {
        1.0 // the change of coordinates is global
    }
    fn form_state_names(&self) -> Vec<String> {
        (1..=6).map(|i| format!("x{i}")).collect()
    }
    fn on_symbols(&self) -> Option<&dyn FormMapsOf<Sym>> {
        Some(self)
    }
}

fn main() -> std::process::ExitCode {
    nrfl_cli::run()
}
