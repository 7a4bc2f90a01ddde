//! Driving a plant through its normal form: a controller written for the
//! chained system (16) steers any plant that can be brought into that form
//! (the PPR robot by (32)-(33)).

use nrfl_core::trace::Sym;
use nrfl_core::{
    Certificate, Control, Controller, Coordinates, Crossing, Error, Mode, NormalForm, Plant, Scalar, Singular, SingularSurface, Switching,
};

/// `inner` written for the form's coordinates, applied to the plant:
/// $u = \Psi^{-1}(x, \kappa(\Phi(x)))$.
#[derive(Debug)]
pub struct OnNormalForm<C> {
    model: Box<dyn Plant>,
    inner: C,
    /// `self` as the law on symbols, where `C` has one ([`on_chained_form_traced`]):
    /// a function pointer, since the `Controller` impl cannot name that bound.
    on_symbols: Option<AsSymbolic<C>>,
}

/// An [`OnNormalForm`] as its law on symbols.
type AsSymbolic<C> = fn(&OnNormalForm<C>) -> &dyn Control<Sym>;

/// $u = \Psi^{-1}(x, \kappa(\Phi(x)))$ on symbols, with the form's maps on symbols
/// ([`NormalForm::on_symbols`]): the same operations as on `f64`.
impl<C: Control<Sym>> Control<Sym> for OnNormalForm<C> {
    fn control(&self, t: f64, x: &[Sym], mode: &Mode, u: &mut [Sym]) {
        // offered only where the form has its maps on symbols (`Controller::on_symbols` below)
        let Some(maps) = self.form().on_symbols() else { return };
        let mut y = [Sym::zero(); 6];
        let mut w = [Sym::zero(); 2];
        maps.map_to_form(x, &mut y);
        self.inner.control(t, &y, mode, &mut w);
        maps.map_input_to_plant(x, &w, u);
    }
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
    fn switching(&self) -> Option<&dyn Switching> {
        self.inner.switching().map(|_| self as &dyn Switching)
    }
    /// The form's own singularity ($\cos q_3 = 0$ for the PPR robot) and the inner controller's.
    fn singular_surface(&self) -> Option<&dyn SingularSurface> {
        Some(self)
    }
    fn certificate(&self) -> Option<&dyn Certificate> {
        self.inner.certificate().map(|_| self as &dyn Certificate)
    }
    fn coordinates(&self) -> Option<&dyn Coordinates> {
        Some(self)
    }
    /// Where the inner law and the form's maps trace and nothing switches: a
    /// sweep then traces the whole law with the plant and runs it on lanes.
    fn on_symbols(&self) -> Option<&dyn Control<Sym>> {
        let traces = self.inner.switching().is_none() && self.form().on_symbols().is_some();
        self.on_symbols.filter(|_| traces).map(|f| f(self))
    }
}

impl<C: Controller> Switching for OnNormalForm<C> {
    fn initial_mode(&self, t: f64, x: &[f64]) -> Mode {
        nrfl_core::initial_mode(&self.inner, t, &self.to_form(x))
    }
    fn n_guards(&self, mode: &Mode) -> usize {
        nrfl_core::n_guards(&self.inner, mode)
    }
    fn guards(&self, t: f64, x: &[f64], mode: &Mode, out: &mut [f64]) {
        if let Some(s) = self.inner.switching() {
            s.guards(t, &self.to_form(x), mode, out)
        }
    }
    fn guard_crossing(&self, mode: &Mode, index: usize) -> Crossing {
        self.inner.switching().map_or(Crossing::Either, |s| s.guard_crossing(mode, index))
    }
    fn on_guard(&self, t: f64, x: &[f64], mode: &Mode, index: usize) -> Mode {
        self.inner.switching().map_or(*mode, |s| s.on_guard(t, &self.to_form(x), mode, index))
    }
    fn mode_name(&self, mode: &Mode) -> String {
        nrfl_core::mode_name(&self.inner, mode)
    }
}

impl<C: Controller> SingularSurface for OnNormalForm<C> {
    /// The nearer of the form's own singularity and the inner controller's.
    fn singular(&self, t: f64, x: &[f64], mode: &Mode) -> Option<Singular> {
        let plant = Singular { value: self.form().singularity(x), surface: "q3 = pi/2 + k pi (the chained form is undefined)" };
        match nrfl_core::singular_at(&self.inner, t, &self.to_form(x), mode) {
            Some(s) if s.value.abs() < plant.value.abs() => Some(s),
            _ => Some(plant),
        }
    }
}

/// The inner controller's sets, of the form's coordinates $\Phi(x)$.
impl<C: Controller> Certificate for OnNormalForm<C> {
    fn sets(&self) -> Vec<String> {
        self.inner.certificate().map(|c| c.sets()).unwrap_or_default()
    }
    fn contains(&self, x: &[f64], out: &mut [bool]) {
        if let Some(c) = self.inner.certificate() {
            c.contains(&self.to_form(x), out)
        }
    }
    fn singular_time(&self, x: &[f64]) -> Option<f64> {
        self.inner.certificate().and_then(|c| c.singular_time(&self.to_form(x)))
    }
}

/// The form's coordinates, then the inner controller's.
impl<C: Controller> Coordinates for OnNormalForm<C> {
    fn names(&self) -> Vec<String> {
        let mut names = self.form().form_state_names();
        names.extend(self.inner.coordinates().map(|c| c.names()).unwrap_or_default());
        names
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let y = self.to_form(x);
        let n = y.len();
        out[..n].copy_from_slice(&y);
        if let Some(c) = self.inner.coordinates() {
            c.transform(&y, &mut out[n..]);
        }
    }
}

/// Builds `law` (written for (16)) for `plant`: directly for the chained
/// system, through the normal form for plants that have a chained one.
pub fn on_chained_form<C: Controller + 'static>(plant: &dyn Plant, law: C, name: &str) -> Result<Box<dyn Controller>, Error> {
    on_chained_form_with(plant, law, name, None)
}

/// [`on_chained_form`] for a law that is generic code on symbols too: through
/// a normal form that traces, the whole law is then offered on symbols
/// ([`Controller::on_symbols`]).
pub fn on_chained_form_traced<C: Controller + Control<Sym> + 'static>(
    plant: &dyn Plant,
    law: C,
    name: &str,
) -> Result<Box<dyn Controller>, Error> {
    on_chained_form_with(plant, law, name, Some(|c| c as &dyn Control<Sym>))
}

fn on_chained_form_with<C: Controller + 'static>(
    plant: &dyn Plant,
    law: C,
    name: &str,
    on_symbols: Option<AsSymbolic<C>>,
) -> Result<Box<dyn Controller>, Error> {
    if let Some(orders) = plant.chained_orders() {
        if orders == [2, 2, 2] {
            return Ok(Box::new(law));
        }
        return Err(Error::NotApplicable(format!(
            "controller `{name}` is for the second-order chained system (16), plant.orders = [2, 2, 2]; got {orders:?} (use `chained-high-order`)"
        )));
    }
    match plant.normal_form() {
        Some(f) if f.form() == "chained" && f.n_form_states() == 6 => {
            Ok(Box::new(OnNormalForm { model: plant.clone_box(), inner: law, on_symbols }))
        }
        _ => Err(Error::NotApplicable(format!(
            "controller `{name}` needs the chained system (16) or a plant with a chained normal form (e.g. `ppr`); this plant has neither"
        ))),
    }
}
