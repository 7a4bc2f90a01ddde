//! What one sample runs: a [`Case`], made by a [`CaseFactory`] from the
//! sample's varied values.

use std::sync::Arc;

use nrfl_core::mechanics::{Lagrangian, MechanicsOf};
use nrfl_core::{Controller, Dual64, Plant};

use crate::run::SimConfig;

/// One run: a plant, the controller that drives it, the initial state and
/// the run settings. Plant and controller are shared (`Arc`): consecutive
/// samples that share them (pointer-equal) and the settings are integrated
/// together on SIMD lanes where the models allow it
/// ([`crate::batch::batchable`]).
#[derive(Debug, Clone)]
pub struct Case {
    pub plant: Arc<dyn Plant>,
    pub controller: Arc<dyn Controller>,
    pub x0: Vec<f64>,
    pub sim: SimConfig,
}

impl Case {
    /// Whether `self` and `other` differ at most in the initial state.
    pub fn same_model(&self, other: &Case) -> bool {
        Arc::ptr_eq(&self.plant, &other.plant) && Arc::ptr_eq(&self.controller, &other.controller) && self.sim == other.sim
    }

    /// Whether `self` and `other` can share the lanes of one batched run with
    /// their own models ([`crate::batch::same_family`]) under the same settings.
    pub fn same_family(&self, other: &Case) -> bool {
        self.sim == other.sim
            && crate::batch::same_family(
                (self.plant.as_ref(), self.controller.as_ref()),
                (other.plant.as_ref(), other.controller.as_ref()),
                &self.sim,
            )
    }
}

/// Makes the case of a sample from its varied values (in the order of the
/// [`crate::montecarlo::Space`]'s axes). An error makes the sample's row
/// `invalid` with the reason, it does not stop the sweep.
pub trait CaseFactory: Send + Sync {
    fn case(&self, values: &[f64]) -> Result<Case, String>;
    /// Called once by [`crate::montecarlo::MonteCarlo::new`] with the space's
    /// axis names, so a factory can bind them (a [`StateSweep`] looks them up
    /// among the plant's states). An error stops the sweep before it starts.
    fn bind(&mut self, _axes: &[String]) -> Result<(), String> {
        Ok(())
    }
}

impl<F: Fn(&[f64]) -> Result<Case, String> + Send + Sync> CaseFactory for F {
    fn case(&self, values: &[f64]) -> Result<Case, String> {
        self(values)
    }
}

/// Completes a sample's initial state after the varied coordinates were set
/// (e.g. puts the motors where the springs hold the links still).
pub trait InitialGenerator: Send + Sync {
    fn complete(&self, plant: &dyn Plant, x: &mut [f64]) -> Result<(), String>;
}

impl<F: Fn(&dyn Plant, &mut [f64]) -> Result<(), String> + Send + Sync> InitialGenerator for F {
    fn complete(&self, plant: &dyn Plant, x: &mut [f64]) -> Result<(), String> {
        self(plant, x)
    }
}

/// The actuated coordinates at the *static balance* of the unactuated ones:
/// for a mechanical plant $M\ddot q + N(q, \dot q) = B\tau$ with $n_1$
/// unactuated and $n_2 = n_1$ actuated coordinates, solves
/// $N_{\text{unact}}(q_{\text{unact}}, q_{\text{act}}, 0) = 0$ for $q_{\text{act}}$
/// by Newton's method (Jacobian by dual numbers). For a flexible-joint robot
/// (the linearization paper's (19)) this is $q_2 = q_1 + K_e^{-1}G_1(q_1)$: the springs carry
/// gravity and the links start at rest, so sweeping a link angle does not
/// load the springs. Velocities are left as the sample set them.
#[derive(Debug, Clone, Copy, Default)]
pub struct StaticBalance;

/// Newton iterations of [`StaticBalance`]: quadratic convergence from the
/// sample's own motor positions; a flexible joint needs one (the rows are
/// linear in $q_2$).
const BALANCE_ITERATIONS: usize = 50;

impl InitialGenerator for StaticBalance {
    fn complete(&self, plant: &dyn Plant, x: &mut [f64]) -> Result<(), String> {
        let l = plant.as_lagrangian().ok_or("static balance needs a mechanical plant (Plant::as_lagrangian)")?;
        static_balance(l, x)
    }
}

/// [`StaticBalance`] on a Lagrangian's state $x = [q, \dot q]$.
pub fn static_balance(l: &dyn Lagrangian, x: &mut [f64]) -> Result<(), String> {
    let split = l.split();
    let (un, act) = (split.unactuated().to_vec(), split.actuated().to_vec());
    let nq = l.n_q();
    if un.len() != act.len() {
        return Err(format!("static balance needs as many actuated as unactuated coordinates (n1 = {}, n2 = {})", un.len(), act.len()));
    }
    if x.len() < nq {
        return Err(format!("static balance: the state has {} entries, need q of {nq}", x.len()));
    }
    let k = un.len();
    let zero = vec![Dual64::from_re(0.0); nq];
    for _ in 0..BALANCE_ITERATIONS {
        // residual r = N_unact(q, 0) and its Jacobian in q_act, column by column
        let mut jac = vec![0.0; k * k];
        let mut r = vec![0.0; k];
        for (c, &j) in act.iter().enumerate() {
            let q: Vec<Dual64> = (0..nq).map(|i| Dual64::new(x[i], if i == j { 1.0 } else { 0.0 })).collect();
            let mut n = vec![Dual64::from_re(0.0); nq];
            MechanicsOf::<Dual64>::bias(l, &q, &zero, &mut n);
            for (row, &i) in un.iter().enumerate() {
                r[row] = n[i].re;
                jac[row * k + c] = n[i].eps;
            }
        }
        let scale = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !scale.is_finite() {
            return Err("static balance: the bias N(q, 0) is not finite at this start".into());
        }
        let mut step = r.clone();
        if !nrfl_core::linalg::solve_in_place(&mut jac, &mut step) {
            return Err("static balance: the unactuated rows do not depend invertibly on the actuated coordinates here".into());
        }
        let mut moved = 0.0f64;
        for (c, &j) in act.iter().enumerate() {
            x[j] -= step[c];
            moved = moved.max(step[c].abs() / (1.0 + x[j].abs()));
        }
        // 4 ulp of relative movement: the iteration has reached rounding level
        if moved <= 4.0 * f64::EPSILON {
            return Ok(());
        }
    }
    Err(format!("static balance: Newton did not settle in {BALANCE_ITERATIONS} iterations"))
}

/// The factory of the commonest sweep: one plant and controller, initial
/// states varied by state name (the other coordinates stay at `base`),
/// optionally completed by an [`InitialGenerator`].
pub struct StateSweep {
    plant: Arc<dyn Plant>,
    controller: Arc<dyn Controller>,
    base: Vec<f64>,
    sim: SimConfig,
    vary: Vec<usize>,
    generator: Option<Box<dyn InitialGenerator>>,
}

impl StateSweep {
    /// Checks the settings and dimensions once. The varied coordinates are the
    /// [`crate::montecarlo::Space`]'s axes, matched by state name when the
    /// sweep is built.
    pub fn new(plant: Arc<dyn Plant>, controller: Arc<dyn Controller>, base: Vec<f64>, sim: SimConfig) -> Result<Self, String> {
        sim.validate().map_err(|e| e.to_string())?;
        if base.len() != plant.n_states() {
            return Err(format!(
                "the base state has {} entries, the plant {} ({})",
                base.len(),
                plant.n_states(),
                plant.state_names().join(", ")
            ));
        }
        let names = plant.state_names();
        Ok(StateSweep { plant, controller, base, sim, vary: (0..names.len()).collect(), generator: None })
    }

    /// Completes every start with `g` after the varied values are set.
    pub fn with_generator(mut self, g: impl InitialGenerator + 'static) -> Self {
        self.generator = Some(Box::new(g));
        self
    }

    pub(crate) fn indices(&self, names: &[String]) -> Result<Vec<usize>, String> {
        let states = self.plant.state_names();
        names
            .iter()
            .map(|n| states.iter().position(|s| s == n).ok_or_else(|| format!("`{n}` is not a state of the plant ({})", states.join(", "))))
            .collect()
    }

    pub(crate) fn bind_axes(&mut self, names: &[String]) -> Result<(), String> {
        self.vary = self.indices(names)?;
        Ok(())
    }
}

impl CaseFactory for StateSweep {
    fn case(&self, values: &[f64]) -> Result<Case, String> {
        let mut x0 = self.base.clone();
        for (&k, &v) in self.vary.iter().zip(values) {
            x0[k] = v;
        }
        if let Some(g) = &self.generator {
            g.complete(self.plant.as_ref(), &mut x0)?;
        }
        Ok(Case { plant: self.plant.clone(), controller: self.controller.clone(), x0, sim: self.sim.clone() })
    }
    fn bind(&mut self, axes: &[String]) -> Result<(), String> {
        self.bind_axes(axes)
    }
}
