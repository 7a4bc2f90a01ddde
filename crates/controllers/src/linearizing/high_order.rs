//! Nonregular linearization of high-order chained systems, the chained-form paper
//! section 4, (28)-(29), with no hand-derived formula: the coordinates
//! $z = T(x) = [h, L_{f_0} h, \dots, L_{f_0}^{n-1} h]$ and the decoupling
//! coefficient $L_{g_0} L_{f_0}^{n-1} h$ come from the Taylor-mode
//! Lie-derivative engine at every evaluation.
//!
//! $u_1 = \phi(x) = y_l^{1/q}$ and $h = x_1 = y_1$, with $q = n$ for odd $n$ and
//! $q = n + 1$ for even $n$ by default. The paper's (28) prints $y_1$ where
//! (15) requires $y_l$ (with $\phi = y_1^{1/q}$ the output is decoupled from
//! $u_2$ at every order: errata E001-9). Section 3's $x_5^{1/3}$ is $q = 3$ for
//! $r = (2, 2, 2)$ (Remark 5 allows any odd $q$):
//! $$u_2 = -(L_{g_0} L_{f_0}^{n-1} h)^{-1}\,(L_{f_0}^n h + K T(x)). \qquad (29)$$

use nrfl_core::hurwitz::{gains_all_at, gains_from_poles};
use nrfl_core::lie::{Decoupling, decoupling};
use nrfl_core::{Control, Controller, Dims, Error, Jet, Mode, Plant, Scalar, Singular};
use nrfl_models::Chained;
use serde::{Deserialize, Serialize};

/// The controller (29) for a chained plant with any chain orders.
#[derive(Debug, Clone)]
pub struct HighOrderChained {
    plant: Chained,
    /// Odd root $q$ of $\phi = y_l^{1/q}$.
    pub root: u32,
    /// $k_1..k_n$.
    pub gains: Vec<f64>,
}

impl HighOrderChained {
    pub fn new(plant: Chained, root: Option<u32>, gains: Vec<f64>) -> Result<Self, Error> {
        plant.validate()?;
        let n = plant.n_states();
        if gains.len() != n {
            return Err(Error::Dimension { key: "controller.poles".into(), expected: n, got: gains.len() });
        }
        let root = root.unwrap_or(if n % 2 == 1 { n as u32 } else { n as u32 + 1 });
        if root.is_multiple_of(2) || root == 0 {
            return Err(Error::invalid("controller.root", root, "must be odd (an odd root is defined for negative y_l)"));
        }
        let c = HighOrderChained { plant, root, gains };
        // Relative degree n: the decoupling coefficient must not vanish at a generic state.
        let probe: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
        let d = c.lie(&probe).map_err(|e| Error::NotApplicable(e.to_string()))?;
        if !(d.coefficient.abs() > 1e-12) || !d.coefficient.is_finite() {
            return Err(Error::NotApplicable(format!(
                "with u1 = y_l^(1/{root}) the output x1 does not reach relative degree {n} (decoupling coefficient {})",
                d.coefficient
            )));
        }
        Ok(c)
    }

    /// $\phi(x) = y_l^{1/q}$.
    pub fn phi<S: Scalar>(&self, x: &[S]) -> S {
        x[self.plant.index(self.plant.n_chains() - 1, 0)].root(self.root)
    }

    /// $[L^k_{f_0} h]_{k \le n}$ and $L_{g_0} L^{n-1}_{f_0} h$ at `x`.
    pub fn lie(&self, x: &[f64]) -> Result<Decoupling, nrfl_core::lie::OrderTooHigh> {
        let feedback = |xj: &[Jet], u: &mut [Jet]| {
            u[0] = self.phi(xj);
            u[1] = Jet::constant(0.0);
        };
        let h = |xj: &[Jet]| xj[0];
        decoupling(&self.plant, &feedback, 1, &h, x, self.plant.n_states())
    }
}

impl Control<f64> for HighOrderChained {
    fn control(&self, _t: f64, x: &[f64], _mode: &Mode, u: &mut [f64]) {
        let n = self.plant.n_states();
        u[0] = self.phi(x);
        u[1] = match self.lie(x) {
            Ok(d) => {
                let kz: f64 = (0..n).map(|i| self.gains[i] * d.derivatives[i]).sum();
                -(d.derivatives[n] + kz) / d.coefficient
            }
            Err(_) => f64::NAN,
        };
    }
}

impl Controller for HighOrderChained {
    fn n_states(&self) -> usize {
        self.plant.n_states()
    }
    fn n_inputs(&self) -> usize {
        2
    }
    fn singular_surface(&self) -> Option<&dyn nrfl_core::SingularSurface> {
        Some(self)
    }
    fn coordinates(&self) -> Option<&dyn nrfl_core::Coordinates> {
        Some(self)
    }
}

impl nrfl_core::SingularSurface for HighOrderChained {
    /// $\phi(x) / \lVert z \rVert$, as for (25).
    fn singular(&self, _t: f64, x: &[f64], _mode: &Mode) -> Option<Singular> {
        let value = match self.lie(x) {
            Ok(d) => {
                let n = self.plant.n_states();
                let norm = d.derivatives[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm.is_finite() && norm > 0.0 { self.phi(x) / norm } else { 0.0 }
            }
            Err(_) => 0.0,
        };
        Some(Singular { value, surface: "y_l = 0" })
    }
}

impl nrfl_core::Coordinates for HighOrderChained {
    fn names(&self) -> Vec<String> {
        (1..=self.plant.n_states()).map(|i| format!("z{i}")).collect()
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let n = self.plant.n_states();
        match self.lie(x) {
            Ok(d) => out[..n].copy_from_slice(&d.derivatives[..n]),
            Err(_) => out[..n].iter_mut().for_each(|v| *v = f64::NAN),
        }
    }
}

/// Scenario form: `type = "chained-high-order"`, `lambda` (default 1) or
/// `poles` (n pairs `[re, im]`), optional odd `root`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighOrderChainedSpec {
    #[serde(default = "super::default_lambda")]
    pub lambda: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poles: Option<Vec<[f64; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<u32>,
}

#[typetag::serde(name = "chained-high-order")]
impl nrfl_core::ControllerSpec for HighOrderChainedSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        let orders = plant.chained_orders().ok_or_else(|| {
            Error::NotApplicable(
                "controller `chained-high-order` needs a chained plant (one that offers `Plant::chained_orders`, e.g. `chained`)".into(),
            )
        })?;
        let ch = &Chained { orders };
        let n = ch.n_states();
        let gains = match &self.poles {
            Some(p) => gains_from_poles(&p.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>())
                .map_err(|e| Error::invalid("controller.poles", format!("{p:?}"), e.to_string()))?,
            None => gains_all_at(self.lambda, n).map_err(|e| Error::invalid("controller.lambda", self.lambda, e.to_string()))?,
        };
        Ok(Box::new(HighOrderChained::new(ch.clone(), self.root, gains)?))
    }
}
