//! Driving a plant through its normal form: a controller written for the
//! chained system (16) steers any plant that can be brought into that form
//! (the PPR robot by (32)-(33)).

use nrfl_core::{Control, Controller, Crossing, Error, Mode, NormalForm, Plant, Singular};
use nrfl_models::Chained;

/// `inner` written for the form's coordinates, applied to the plant:
/// $u = \Psi^{-1}(x, \kappa(\Phi(x)))$.
#[derive(Debug)]
pub struct OnNormalForm<C> {
    model: Box<dyn Plant>,
    inner: C,
}

impl<C> OnNormalForm<C> {
    fn form(&self) -> &dyn NormalForm {
        self.model.normal_form().expect("checked at construction")
    }
    fn to_form(&self, x: &[f64]) -> [f64; 6] {
        let mut y = [f64::NAN; 6];
        self.form().to_form(x, &mut y);
        y
    }
}

impl<C: Controller> Control<f64> for OnNormalForm<C> {
    fn control(&self, t: f64, x: &[f64], mode: &Mode, u: &mut [f64]) {
        let y = self.to_form(x);
        let mut w = [0.0; 2];
        self.inner.control(t, &y, mode, &mut w);
        if !self.form().input_to_plant(x, &w, u) {
            u.iter_mut().for_each(|v| *v = f64::NAN);
        }
    }
}

impl<C: Controller> Controller for OnNormalForm<C> {
    fn n_states(&self) -> usize {
        self.model.n_states()
    }
    fn n_inputs(&self) -> usize {
        self.model.n_inputs()
    }
    fn is_switching(&self) -> bool {
        self.inner.is_switching()
    }
    fn initial_mode(&self, t: f64, x: &[f64]) -> Mode {
        self.inner.initial_mode(t, &self.to_form(x))
    }
    fn n_guards(&self, mode: &Mode) -> usize {
        self.inner.n_guards(mode)
    }
    fn guards(&self, t: f64, x: &[f64], mode: &Mode, out: &mut [f64]) {
        self.inner.guards(t, &self.to_form(x), mode, out)
    }
    fn guard_crossing(&self, mode: &Mode, index: usize) -> Crossing {
        self.inner.guard_crossing(mode, index)
    }
    fn on_guard(&self, t: f64, x: &[f64], mode: &Mode, index: usize) -> Mode {
        self.inner.on_guard(t, &self.to_form(x), mode, index)
    }
    /// The nearer of the form's own singularity ($\cos q_3 = 0$ for the PPR
    /// robot) and the inner controller's.
    fn singular(&self, t: f64, x: &[f64], mode: &Mode) -> Option<Singular> {
        let plant = Singular { value: self.form().singularity(x), surface: "q3 = pi/2 + k pi (the chained form is undefined)" };
        match self.inner.singular(t, &self.to_form(x), mode) {
            Some(s) if s.value.abs() < plant.value.abs() => Some(s),
            _ => Some(plant),
        }
    }
    fn certify(&self, x: &[f64]) -> Option<nrfl_core::Membership> {
        self.inner.certify(&self.to_form(x))
    }
    fn mode_name(&self, mode: &Mode) -> String {
        self.inner.mode_name(mode)
    }
    fn transformed_names(&self) -> Vec<String> {
        let mut names = self.form().form_state_names();
        names.extend(self.inner.transformed_names());
        names
    }
    fn transformed(&self, x: &[f64], out: &mut [f64]) {
        let y = self.to_form(x);
        let n = y.len();
        out[..n].copy_from_slice(&y);
        self.inner.transformed(&y, &mut out[n..]);
    }
}

/// Builds `law` (written for (16)) for `plant`: directly for the chained
/// system, through the normal form for plants that have a chained one.
pub fn on_chained_form<C: Controller + 'static>(plant: &dyn Plant, law: C, name: &str) -> Result<Box<dyn Controller>, Error> {
    if let Some(ch) = plant.as_any().downcast_ref::<Chained>() {
        if ch.orders == [2, 2, 2] {
            return Ok(Box::new(law));
        }
        return Err(Error::NotApplicable(format!(
            "controller `{name}` is for the second-order chained system (16), plant.orders = [2, 2, 2]; got {:?} (use `chained-high-order`)",
            ch.orders
        )));
    }
    match plant.normal_form() {
        Some(f) if f.form() == "chained" && f.n_form_states() == 6 => {
            Ok(Box::new(OnNormalForm { model: plant.clone_box(), inner: law }))
        }
        _ => Err(Error::NotApplicable(format!(
            "controller `{name}` needs the chained system (16) or a plant with a chained normal form (e.g. `ppr`); this plant has neither"
        ))),
    }
}
