//! The linearization paper, Theorem 1 with Remark 1: the nonregular static feedback
//! linearization of the second-order cascade (4),
//! $$\ddot x = f(x, \dot x) + p(x, \dot x)\,y + g(x, \dot x)\,u,\qquad \ddot y = u,
//! \qquad x, y, u \in \mathbb R^n,$$
//! for any plant in the class: Assumptions 1-2 ($p$ upper triangular and
//! nonsingular, $g$ strictly upper triangular of rank $n - 1$) or the relaxed
//! Assumption 3 (a positive definite $M(x, \dot x)$ with $Mp$ upper and $Mg$
//! strictly upper triangular). The plant supplies $f$, $M$, $Mp$, $Mg$
//! through [`Seed002Plant`] (the backstepping paper's Assumption 1 is the same structure;
//! Assumptions 1-2 are $M = I$).
//!
//! **Backward solution (7)-(9).** Ask $\ddot x_i = x_{i+1}$ for $i < n$ and let
//! $\ddot x_n = \eta_1$ free: with $a = [x_2, \dots, x_n, \eta_1]$, the rows of
//! $M(a - f) = (Mp)\,y + (Mg)\,u$ are, row $n$ (no $u$: row $n$ of $Mg$ is zero),
//! $$\eta_1 = f_n + \frac{1}{M_{nn}}\Big((Mp\,y)_n - \sum_{j<n} M_{nj}(a_j - f_j)\Big),$$
//! and rows $i = n-1, \dots, 1$, solved backwards for $u_{i+1} = \alpha_{i+1}$ (9):
//! $$\alpha_{i+1} = \frac{1}{(Mg)_{i,i+1}}\Big((M(a - f))_i - (Mp\,y)_i - \sum_{j > i+1}(Mg)_{ij}\alpha_j\Big).$$
//! With $M = I$ this is (9) itself; $u_1$ stays free.
//!
//! **Linearizing output (10)-(12).** Under $u = (u_1, \alpha_2, \dots, \alpha_n)$
//! the closed loop is a field $X$ plus $u_1$ on $\ddot y_1$; $h = x_1$ has
//! relative degree $4n$, $z = [h, L_X h, \dots, L_X^{4n-1}h]$ (11) and
//! $u_1 = (v - L_X^{4n}h)/\gamma_1$ (12) with $\gamma_1 = L_{g_1}L_X^{4n-1}h$,
//! all from the Taylor-mode engine ([`nrfl_core::lie::flow_jets`]), and
//! $v = -\sum_i l_i z_i$: $\dot z = [z_2, \dots, z_{4n}, v]$.
//!
//! The flexible-joint controller (27) is this construction on the robot's
//! cascade form (21) ($M = M_1$, $Mp = K_e$, $Mg = -M_2$): the tests check that
//! [`CascadeLinearizing`] on [`nrfl_models::FlexJoint`] gives the torque of
//! [`super::flexjoint::FlexJointLinearizing`] (the paper's closed forms (22)-(27),
//! corrected).

use nrfl_core::hurwitz::{gains_all_at, gains_from_poles};
use nrfl_core::trace::Sym;
use nrfl_core::{Assumption1Of, CascadeDims, CascadeForm, CascadeOf, Control, Controller, Coordinates, Error, Jet, Mode, Scalar};

use crate::backstepping::triangular::{PlantCascade, Seed002Plant};
use crate::compiled::CompiledLaw;

pub use super::Linearization;

/// The linearization paper's linearizing controller for a cascade plant in the class of Theorem 1 / Remark 1.
#[derive(Debug, Clone)]
pub struct CascadeLinearizing<P: Seed002Plant> {
    plant: P,
    n: usize,
    /// $l_1..l_{4n}$ of $v = -Lz$.
    pub gains: Vec<f64>,
    /// The cascade input $[w, l] \mapsto u$ traced to a tape ([`crate::compiled`];
    /// the gains are inputs, so it holds for any `gains`), if the plant's form
    /// exists on symbols ([`CascadeForm::on_symbols`]); the jet code is the
    /// definition and the fallback.
    ///
    /// The whole law (the cascade input and the plant's input map) as one
    /// tape, if the plant's input map traces too
    /// ([`CascadeForm::plant_input_on_symbols`]); on `f64` and on lanes. Of
    /// $[x, l]$ (plant state, gains: a straight-line program of the state,
    /// [`Controller::straight_line`]) where the map to the cascade traces
    /// ([`CascadeForm::to_cascade_on_symbols`]; `torque_of_state`), else of $[w, l, x]$.
    ///
    /// Both traced at their first use: a family sweep's lanes trace the whole
    /// law with the plant instead ([`Controller::on_symbols`]).
    tapes: std::sync::OnceLock<Tapes>,
    /// Whether the whole law is generic code of the plant state ([`Controller::on_symbols`]).
    of_state: std::sync::OnceLock<bool>,
}

/// [`CascadeLinearizing`]'s tapes.
#[derive(Debug, Clone)]
struct Tapes {
    compiled: Option<CompiledLaw>,
    compiled_torque: Option<CompiledLaw>,
    torque_of_state: bool,
}

/// Relative size under which a structurally zero entry counts as zero.
const STRUCTURE_TOL: f64 = 1e-12;

impl<P: Seed002Plant> CascadeLinearizing<P> {
    /// Checks $m = n$, the structure of Assumption 3 (Assumptions 1-2 when $M = I$)
    /// at the origin and at sample states, the gains, and the relative degree $4n$.
    pub fn new(plant: P, gains: Vec<f64>) -> Result<Self, Error> {
        let form = plant.form();
        let (n, m) = (form.n_x(), form.n_y());
        if m != n {
            return Err(Error::NotApplicable(format!(
                "the linearization paper's class (4) has as many inputs as links (m = n); this cascade has n = {n}, m = {m}"
            )));
        }
        if n < 1 {
            return Err(Error::NotApplicable("a cascade needs at least one link".into()));
        }
        super::check_gains(&gains, 4 * n)?;
        let c = CascadeLinearizing { plant, n, gains, tapes: std::sync::OnceLock::new(), of_state: std::sync::OnceLock::new() };
        for k in 0..4 {
            // the origin, then three spread states
            let w: Vec<f64> = (0..4 * n).map(|i| if k == 0 { 0.0 } else { 0.3 * ((i * 7 + k * 3) % 5) as f64 / 4.0 - 0.15 }).collect();
            c.check_structure(&w)?;
        }
        let probe: Vec<f64> = (0..4 * n).map(|i| 0.1 + 0.05 * i as f64).collect();
        let l = c.linearization(&probe);
        if !l.gamma1.is_finite() || l.gamma1.abs() <= 1e-12 {
            return Err(Error::NotApplicable(format!(
                "the output x_1 does not reach relative degree {} (decoupling coefficient {})",
                4 * n,
                l.gamma1
            )));
        }
        Ok(c)
    }

    /// All $4n$ closed-loop poles at $-\lambda$.
    pub fn all_poles_at(plant: P, lambda: f64) -> Result<Self, Error> {
        let n = plant.form().n_x();
        let gains = gains_all_at(lambda, 4 * n).map_err(|e| Error::invalid("controller.lambda", lambda, e.to_string()))?;
        Self::new(plant, gains)
    }

    /// Closed-loop poles given as `(re, im)` (conjugates listed once each way).
    pub fn with_poles(plant: P, poles: &[(f64, f64)]) -> Result<Self, Error> {
        let gains = gains_from_poles(poles).map_err(|e| Error::invalid("controller.poles", format!("{poles:?}"), e.to_string()))?;
        Self::new(plant, gains)
    }

    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// $\partial X/\partial w$ at rest ($u_1 = 0$) in cascade coordinates,
    /// row-major $4n \times 4n$, by first-order jets through the backward solution (9).
    pub fn open_loop_jacobian(&self) -> Vec<f64> {
        let n = self.n;
        let mut w = vec![0.0; 4 * n];
        if let Some(xe) = self.equilibrium() {
            self.plant.to_cascade(&xe, &mut w);
        }
        nrfl_core::design::jacobian(|x, out| self.field(x, nrfl_core::Jet::constant(0.0), out), &w)
    }

    /// The LQR problem of [`super::AutoRule::Lqr`] at rest in cascade coordinates
    /// $w = [x, \dot x, y, \dot y]$: $\dot w = Aw + bu_1$ ($A$ = [`Self::open_loop_jacobian`],
    /// $b$ by jets), Bryson's state cost on positions $x, y$ and rates $\dot x, \dot y$,
    /// and the cost of the plant's inputs $\tau(w, u_1)$ (the plant's input map of the
    /// cascade input $[u_1, u_2..u_n]$ of the backward solution (9)) linearized by
    /// five-point central differences, since the plant's maps are `f64` code.
    pub fn lqr_problem(&self, scales: &super::LqrScales) -> nrfl_core::design::LqrProblem {
        let (n, r) = (self.n, 4 * self.n);
        let m = self.plant.n_plant_inputs();
        let mut we = vec![0.0; r];
        if let Some(xe) = self.equilibrium() {
            self.plant.to_cascade(&xe, &mut we);
        }
        let wu: Vec<f64> = we.iter().copied().chain([0.0]).collect();
        let field = |wu: &[Jet], out: &mut [Jet]| self.field(&wu[..r], wu[r], out);
        let fw = nrfl_core::design::jacobian_of_map(field, &wu, r);
        let a: Vec<f64> = (0..r * r).map(|ij| fw[(ij / r) * (r + 1) + ij % r]).collect();
        let b: Vec<f64> = (0..r).map(|i| fw[i * (r + 1) + r]).collect();
        let torque = |wu: &[f64], tau: &mut [f64]| {
            let (mut acc, mut u) = (vec![0.0; n], vec![0.0; n]);
            self.backward(&wu[..r], &mut acc, &mut u);
            u[0] = wu[r];
            let mut state = vec![0.0; self.plant.n_plant_states()];
            self.plant.from_cascade(&wu[..r], &mut state);
            if !self.plant.plant_input(&state, &u, tau) {
                tau.fill(f64::NAN);
            }
        };
        let tw = super::five_point_jacobian(torque, &wu, m);
        let c: Vec<f64> = (0..m * r).map(|ij| tw[(ij / r) * (r + 1) + ij % r]).collect();
        let d: Vec<f64> = (0..m).map(|i| tw[i * (r + 1) + r]).collect();
        let state_scales: Vec<f64> = (0..r).map(|i| if (i / n) % 2 == 0 { scales.angle } else { scales.rate }).collect();
        let mut p = nrfl_core::design::LqrProblem::with_state_scales(a, b, r, 1, &state_scales);
        p.add_output_cost(&c, &d, &vec![scales.torque; m]);
        p
    }

    /// Assumption 3 at cascade state `w`: $Mg$ strictly upper triangular with
    /// $(Mg)_{i,i+1} \ne 0$, $Mp$ upper triangular with $(Mp)_{ii} \ne 0$, $M_{nn} \ne 0$.
    pub fn check_structure(&self, w: &[f64]) -> Result<(), Error> {
        let n = self.n;
        let (mut minv, mut h0, mut g0) = (vec![0.0; n * n], vec![0.0; n * n], vec![0.0; n * n]);
        Assumption1Of::<f64>::factor(self.plant.form(), &w[..n], &w[n..2 * n], &mut minv, &mut h0, &mut g0);
        let scale = |a: &[f64]| a.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-300);
        let (sh, sg) = (scale(&h0), scale(&g0));
        let at = format!("at the cascade state {w:?}");
        for i in 0..n {
            for j in 0..n {
                let (h, g) = (h0[i * n + j], g0[i * n + j]);
                if j < i && h.abs() > STRUCTURE_TOL * sh {
                    return Err(Error::NotApplicable(format!(
                        "the linearization paper's Assumption 1/3: (Mp)[{}][{}] = {h:e} below the diagonal {at}",
                        i + 1,
                        j + 1
                    )));
                }
                if j <= i && g.abs() > STRUCTURE_TOL * sg {
                    return Err(Error::NotApplicable(format!(
                        "the linearization paper's Assumption 2/3: (Mg)[{}][{}] = {g:e} on or below the diagonal {at}",
                        i + 1,
                        j + 1
                    )));
                }
            }
            if h0[i * n + i].abs() <= STRUCTURE_TOL * sh {
                return Err(Error::NotApplicable(format!("the linearization paper's Assumption 1/3: (Mp)[{0}][{0}] = 0 {at}", i + 1)));
            }
            if i + 1 < n && g0[i * n + i + 1].abs() <= STRUCTURE_TOL * sg {
                return Err(Error::NotApplicable(format!(
                    "the linearization paper's Assumption 2/3: (Mg)[{}][{}] = 0 (rank n - 1 fails) {at}",
                    i + 1,
                    i + 2
                )));
            }
        }
        if minv[n * n - 1] == 0.0 || minv[n * n - 1].is_nan() {
            return Err(Error::NotApplicable(format!("the linearization paper's Assumption 3: M[n][n] = 0 {at}")));
        }
        Ok(())
    }

    /// The backward solution (9) at cascade state $w = [x, \dot x, y, \dot y]$:
    /// writes $\ddot x = a = [x_2, \dots, x_n, \eta_1]$ and $u_{2..n} = \alpha_{2..n}$
    /// (into `u[1..]`; `u[0]` is left alone).
    pub fn backward<S: Scalar>(&self, w: &[S], a: &mut [S], u: &mut [S])
    where
        P::Form: Assumption1Of<S>,
    {
        self.backward_in(self.plant.form(), w, a, u)
    }

    /// [`Self::backward`] on a given form of the plant's cascade (the plant's
    /// own, or the same on symbols).
    fn backward_in<S: Scalar, F: Assumption1Of<S> + ?Sized>(&self, form: &F, w: &[S], a: &mut [S], u: &mut [S]) {
        let n = self.n;
        let (x, xd, y) = (&w[..n], &w[n..2 * n], &w[2 * n..3 * n]);
        let mut f = vec![S::zero(); n];
        form.drift(x, xd, &mut f);
        let (mut minv, mut h0, mut g0) = (vec![S::zero(); n * n], vec![S::zero(); n * n], vec![S::zero(); n * n]);
        form.factor(x, xd, &mut minv, &mut h0, &mut g0);
        let hy = |i: usize| (0..n).fold(S::zero(), |s, j| s + h0[i * n + j] * y[j]);
        a[..n - 1].copy_from_slice(&x[1..n]);
        // row n
        let mut r = hy(n - 1);
        for j in 0..n - 1 {
            r -= minv[(n - 1) * n + j] * (a[j] - f[j]);
        }
        a[n - 1] = f[n - 1] + r / minv[(n - 1) * n + n - 1];
        // rows n-1 .. 1, backwards
        for i in (0..n - 1).rev() {
            let mut r = -hy(i);
            for j in 0..n {
                r += minv[i * n + j] * (a[j] - f[j]);
            }
            for j in i + 2..n {
                r -= g0[i * n + j] * u[j];
            }
            u[i + 1] = r / g0[i * n + i + 1];
        }
    }

    /// The closed-loop field $X$ plus $u_1$ on $\ddot y_1$, on the cascade state.
    fn field<S: Scalar>(&self, w: &[S], u1: S, out: &mut [S])
    where
        P::Form: Assumption1Of<S>,
    {
        self.field_in(self.plant.form(), w, u1, out)
    }

    fn field_in<S: Scalar, F: Assumption1Of<S> + ?Sized>(&self, form: &F, w: &[S], u1: S, out: &mut [S]) {
        let n = self.n;
        let mut a = vec![S::zero(); n];
        let mut u = vec![S::zero(); n];
        self.backward_in(form, w, &mut a, &mut u);
        u[0] = u1;
        out[..n].copy_from_slice(&w[n..2 * n]);
        out[n..2 * n].copy_from_slice(&a);
        out[2 * n..3 * n].copy_from_slice(&w[3 * n..4 * n]);
        out[3 * n..4 * n].copy_from_slice(&u);
    }

    /// $z$ (11), $L_X^{4n}h$ and $\gamma_1$ at cascade state `w`, by the Taylor-mode engine.
    pub fn linearization(&self, w: &[f64]) -> Linearization {
        super::linearization_of(|wj, u1, out| self.field(wj, u1, out), w, 4 * self.n)
    }

    /// The cascade input $u = (u_1, \alpha_2, \dots, \alpha_n)$ at cascade state `w`, $v = -Lz$.
    /// By the jet code (the definition the compiled law is checked against).
    pub fn cascade_input(&self, w: &[f64], u: &mut [f64]) {
        self.cascade_input_in(self.plant.form(), w, &self.gains, u)
    }

    /// [`Self::cascade_input`] on a given form over any coefficient scalar, the
    /// gains $l$ given: no branch on a value.
    fn cascade_input_in<S: Scalar, F: Assumption1Of<S> + Assumption1Of<Jet<S>> + ?Sized>(
        &self,
        form: &F,
        w: &[S],
        gains: &[S],
        u: &mut [S],
    ) {
        let n = self.n;
        let mut a = vec![S::zero(); n];
        self.backward_in::<S, F>(form, w, &mut a, u);
        let (z, lf_r, gamma1) = super::linearization_terms(|wj, u1, out| self.field_in::<Jet<S>, F>(form, wj, u1, out), w, 4 * n);
        let mut lz = S::zero();
        for i in 0..4 * n {
            lz += gains[i] * z[i];
        }
        u[0] = (-lz - lf_r) / gamma1;
    }

    /// The tapes, traced at the first call.
    fn tapes(&self) -> &Tapes {
        self.tapes.get_or_init(|| {
            let compiled = self.trace();
            let (compiled_torque, torque_of_state) = match self.trace_whole_of_state() {
                Some(law) => (Some(law), true),
                None => (self.trace_whole(), false),
            };
            Tapes { compiled, compiled_torque, torque_of_state }
        })
    }

    /// Whether the plant's maps to the cascade and back to its inputs exist on
    /// symbols (a trace of the two maps alone, once), so that the whole law is
    /// generic code of the plant state.
    fn law_of_state_traces(&self) -> bool {
        *self.of_state.get_or_init(|| {
            let Some(_) = self.plant.form().on_symbols() else { return false };
            let ok = std::cell::Cell::new(false);
            let x0 = vec![0.0; self.plant.n_plant_states()];
            let traced = nrfl_core::trace::trace(&x0, |x| {
                let mut w = vec![Sym::zero(); 4 * self.n];
                let mut tau = vec![Sym::zero(); self.plant.n_plant_inputs()];
                let u = vec![Sym::zero(); self.n];
                let form = self.plant.form();
                ok.set(form.to_cascade_on_symbols(x, &mut w) && form.plant_input_on_symbols(x, &u, &mut tau));
                [w, tau].concat()
            });
            traced.is_ok() && ok.get() && self.plant.n_plant_inputs() > 0
        })
    }

    /// Traces $[w, l] \mapsto u$ at the origin (the tape holds everywhere), if
    /// the plant's form exists on symbols.
    fn trace(&self) -> Option<CompiledLaw> {
        let form = self.plant.form().on_symbols()?;
        let r = 4 * self.n;
        let x0: Vec<f64> = vec![0.0; r].into_iter().chain(self.gains.iter().copied()).collect();
        CompiledLaw::trace(&x0, |wl| {
            let mut u = vec![Sym::zero(); self.n];
            self.cascade_input_in(form, &wl[..r], &wl[r..], &mut u);
            u
        })
    }

    /// The whole law: inputs $[w, l, x]$ (the cascade state, the gains, the plant
    /// state), outputs the plant inputs; `None` where the input map does not trace.
    fn trace_whole(&self) -> Option<CompiledLaw> {
        let form = self.plant.form().on_symbols()?;
        let r = 4 * self.n;
        let m_in = self.plant.n_plant_inputs();
        let mut xe = vec![0.0; self.plant.n_plant_states()];
        self.plant.from_cascade(&vec![0.0; r], &mut xe);
        let x0: Vec<f64> = [vec![0.0; r], self.gains.clone(), xe].concat();
        let ng = self.gains.len();
        CompiledLaw::trace(&x0, |wlx| {
            let (w, rest) = wlx.split_at(r);
            let (l, x) = rest.split_at(ng);
            let mut u = vec![Sym::zero(); self.n];
            self.cascade_input_in(form, w, l, &mut u);
            let mut tau = vec![Sym::zero(); m_in];
            // not available: no outputs, and the tape is dropped
            if self.plant.form().plant_input_on_symbols(x, &u, &mut tau) { tau } else { Vec::new() }
        })
        .filter(|law| law.n_outputs() == m_in && m_in > 0)
    }

    /// The whole law of $[x, l]$ (`None` where the input map or the map to the
    /// cascade does not trace): $w$ from $x$ on symbols, then as [`Self::trace_whole`].
    fn trace_whole_of_state(&self) -> Option<CompiledLaw> {
        let form = self.plant.form().on_symbols()?;
        let r = 4 * self.n;
        let m_in = self.plant.n_plant_inputs();
        let mut xe = vec![0.0; self.plant.n_plant_states()];
        self.plant.from_cascade(&vec![0.0; r], &mut xe);
        let nx = xe.len();
        let x0: Vec<f64> = [xe, self.gains.clone()].concat();
        CompiledLaw::trace(&x0, |xl| {
            let (x, l) = xl.split_at(nx);
            let mut w = vec![Sym::zero(); r];
            if !self.plant.form().to_cascade_on_symbols(x, &mut w) {
                return Vec::new();
            }
            let mut u = vec![Sym::zero(); self.n];
            self.cascade_input_in(form, &w, l, &mut u);
            let mut tau = vec![Sym::zero(); m_in];
            if self.plant.form().plant_input_on_symbols(x, &u, &mut tau) { tau } else { Vec::new() }
        })
        .filter(|law| law.n_outputs() == m_in && m_in > 0)
    }

    /// The whole compiled law's inputs, in `buf`: $[x, l]$ (`torque_of_state`) or $[w, l, x]$.
    fn whole_inputs(&self, state: &[f64], buf: &mut [f64]) {
        let ng = self.gains.len();
        if self.tapes().torque_of_state {
            let nx = buf.len() - ng;
            buf[..nx].copy_from_slice(&state[..nx]);
            buf[nx..].copy_from_slice(&self.gains);
            return;
        }
        let r = 4 * self.n;
        self.plant.to_cascade(state, &mut buf[..r]);
        buf[r..r + ng].copy_from_slice(&self.gains);
        let nx = buf.len() - r - ng;
        buf[r + ng..].copy_from_slice(&state[..nx]);
    }

    /// The number of the whole compiled law's inputs.
    fn whole_len(&self) -> usize {
        let cascade = if self.tapes().torque_of_state { 0 } else { 4 * self.n };
        cascade + self.gains.len() + self.plant.n_plant_states()
    }

    /// The whole compiled law (`None` if the plant's input map does not trace).
    pub fn compiled_torque(&self) -> Option<&CompiledLaw> {
        self.tapes().compiled_torque.as_ref()
    }

    /// The torque by the parts: the compiled cascade input (or the jet code),
    /// then the plant's `f64` input map (what the whole law is checked against).
    pub fn torque_by_parts(&self, state: &[f64], out: &mut [f64]) {
        let n = self.n;
        let mut w = vec![0.0; 4 * n];
        self.plant.to_cascade(state, &mut w);
        let mut u = vec![0.0; n];
        match self.compiled() {
            Some(law) => {
                w.extend_from_slice(&self.gains);
                law.eval(&w, &mut u);
            }
            None => self.cascade_input(&w, &mut u),
        }
        if !self.plant.plant_input(state, &u, out) {
            out.iter_mut().for_each(|o| *o = f64::NAN);
        }
    }

    /// The compiled cascade input (inputs: the cascade state, then the gains).
    pub fn compiled(&self) -> Option<&CompiledLaw> {
        self.tapes().compiled.as_ref()
    }

    /// $z$ (11) at a plant state.
    pub fn z(&self, state: &[f64]) -> Vec<f64> {
        let mut w = vec![0.0; 4 * self.n];
        self.plant.to_cascade(state, &mut w);
        self.linearization(&w).z
    }
}

impl<P: Seed002Plant> Control<f64> for CascadeLinearizing<P> {
    fn control(&self, _t: f64, state: &[f64], _mode: &Mode, out: &mut [f64]) {
        match self.compiled_torque() {
            Some(law) => {
                let len = self.whole_len();
                nrfl_core::linalg::with_scratch(len, |buf: &mut [f64]| {
                    self.whole_inputs(state, buf);
                    law.eval(buf, &mut out[..self.plant.n_plant_inputs()]);
                });
            }
            None => self.torque_by_parts(state, out),
        }
    }
}

/// The whole law on symbols, of the plant state, with the gains as constants
/// (what [`CascadeLinearizing::compiled_torque`] traces with the gains as
/// inputs), for a sweep to trace it with the plant ([`Controller::on_symbols`]).
impl<P: Seed002Plant> Control<Sym> for CascadeLinearizing<P> {
    fn control(&self, _t: f64, x: &[Sym], _mode: &Mode, tau: &mut [Sym]) {
        let form = self.plant.form();
        let Some(on_symbols) = form.on_symbols() else { return };
        let mut w = vec![Sym::zero(); 4 * self.n];
        let gains: Vec<Sym> = self.gains.iter().map(|&l| Sym::cst(l)).collect();
        let mut u = vec![Sym::zero(); self.n];
        // offered only where both maps trace (`law_of_state_traces`)
        form.to_cascade_on_symbols(x, &mut w);
        self.cascade_input_in(on_symbols, &w, &gains, &mut u);
        form.plant_input_on_symbols(x, &u, tau);
    }
}

/// The whole compiled law on lanes ([`Controller::on_lanes`]).
impl<P: Seed002Plant> Control<nrfl_core::Batch> for CascadeLinearizing<P> {
    fn control(&self, _t: f64, x: &[nrfl_core::Batch], _mode: &Mode, u: &mut [nrfl_core::Batch]) {
        let Some(law) = self.compiled_torque() else {
            u.fill(nrfl_core::Batch::splat(f64::NAN));
            return;
        };
        let len = self.whole_len();
        law.eval_lanes_assembled(x, len, |xl, buf| self.whole_inputs(xl, buf), &mut u[..self.plant.n_plant_inputs()]);
    }
}

impl<P: Seed002Plant> Controller for CascadeLinearizing<P> {
    fn n_states(&self) -> usize {
        self.plant.n_plant_states()
    }
    /// The rest point with $z = 0$: $x = \dot x = \dot y = 0$, $u = 0$ and
    /// $f(0, 0) + p(0, 0)\,y = 0$, solved as $(Mp)\,y = -M f$ by back substitution
    /// ($Mp$ upper triangular). `None` when it is the origin (no gravity, no offset).
    fn equilibrium(&self) -> Option<Vec<f64>> {
        let n = self.n;
        let zero = vec![0.0; n];
        let form = self.plant.form();
        let mut f = vec![0.0; n];
        CascadeOf::<f64>::drift(form, &zero, &zero, &mut f);
        let (mut minv, mut h0, mut g0) = (vec![0.0; n * n], vec![0.0; n * n], vec![0.0; n * n]);
        Assumption1Of::<f64>::factor(form, &zero, &zero, &mut minv, &mut h0, &mut g0);
        let mut y = vec![0.0; n];
        for i in (0..n).rev() {
            let mut r = -(0..n).map(|j| minv[i * n + j] * f[j]).sum::<f64>();
            for j in i + 1..n {
                r -= h0[i * n + j] * y[j];
            }
            y[i] = r / h0[i * n + i];
        }
        if y.iter().all(|&v| v == 0.0) || !y.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut w = vec![0.0; 4 * n];
        w[2 * n..3 * n].copy_from_slice(&y);
        let mut state = vec![0.0; self.plant.n_plant_states()];
        self.plant.from_cascade(&w, &mut state);
        Some(state)
    }
    fn n_inputs(&self) -> usize {
        self.plant.n_plant_inputs()
    }
    fn coordinates(&self) -> Option<&dyn Coordinates> {
        Some(self)
    }
    /// The whole compiled law, time-invariant and branch-free: sweeps batch it.
    fn on_lanes(&self) -> Option<&dyn Control<nrfl_core::Batch>> {
        self.compiled_torque().is_some().then_some(self as &dyn Control<nrfl_core::Batch>)
    }
    /// The whole law as a tape of $[x, l]$, where the plant's map to the cascade traces.
    fn straight_line(&self) -> Option<nrfl_core::StraightLine<'_>> {
        let t = self.tapes();
        let law = t.compiled_torque.as_ref().filter(|_| t.torque_of_state)?;
        Some(nrfl_core::StraightLine { tape: law.tape(), fixed: &self.gains })
    }
    /// The whole law on symbols (gains as constants), where the plant's maps trace.
    fn on_symbols(&self) -> Option<&dyn Control<Sym>> {
        self.law_of_state_traces().then_some(self as &dyn Control<Sym>)
    }
}

impl<P: Seed002Plant> Coordinates for CascadeLinearizing<P> {
    fn names(&self) -> Vec<String> {
        (1..=4 * self.n).map(|i| format!("z{i}")).collect()
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let z = self.z(x);
        out[..z.len()].copy_from_slice(&z);
    }
}

/// Scenario form: `type = "cascade-linearizing"` with, by default, the
/// automatic design of [`nrfl_core::design`] (optional `damping`, `min_decay`),
/// or `lambda` (all $4n$ poles at $-\lambda$) or `poles` ($4n$ pairs `[re, im]`): the linearization paper's generic
/// construction on the flexible-joint robots `flexjoint` (n links) and
/// `flexjoint2` (the backstepping paper's robot, which is in the linearization paper's class too). User
/// cascades use [`CascadeLinearizing`] through the library.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CascadeLinearizingSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poles: Option<Vec<[f64; 2]>>,
    /// $\zeta$ of the automatic rule (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// $\sigma_{\min}$ of the spectrum rule, 1/s (default 2); the LQR's degree of stability $\alpha$ (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_decay: Option<f64>,
    /// The automatic rule: `"spectrum"` (default) or `"lqr"` ([`super::AutoRule`]).
    /// (These keys repeat in both linearizing specs, read by `auto_keys_of!`:
    /// serde's `flatten` does not work with `deny_unknown_fields`.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design: Option<super::AutoRule>,
    /// Bryson scales of `design = "lqr"` ([`super::LqrScales`]): position, rate and input units (defaults 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_scale: Option<f64>,
}

impl CascadeLinearizingSpec {
    fn build_for<P: Seed002Plant>(&self, p: &P) -> Result<(CascadeLinearizing<P>, super::Design), Error> {
        let r = 4 * p.form().n_x();
        let mut c = CascadeLinearizing::new(p.clone(), vec![1.0; r])?;
        let auto = super::auto_keys_of!(self);
        let d = super::design_gains(self.lambda, self.poles.as_deref(), auto, &c.open_loop_jacobian(), r, Some(&|s| c.lqr_problem(s)))?;
        c.gains = d.gains.clone();
        Ok((c, d))
    }

    /// The controller (boxed) and how its gains were chosen.
    pub fn build_with_design(&self, plant: &dyn nrfl_core::Plant) -> Result<(Box<dyn nrfl_core::Controller>, super::Design), Error> {
        plant.validate()?;
        let (c, d) = self.build_for(&PlantCascade::new(plant, "cascade-linearizing")?)?;
        Ok((Box::new(c), d))
    }
}

#[typetag::serde(name = "cascade-linearizing")]
impl nrfl_core::ControllerSpec for CascadeLinearizingSpec {
    fn build(&self, plant: &dyn nrfl_core::Plant) -> Result<Box<dyn nrfl_core::Controller>, Error> {
        Ok(self.build_with_design(plant)?.0)
    }
}
