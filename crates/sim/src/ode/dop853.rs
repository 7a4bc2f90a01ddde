//! Dormand–Prince 8(5,3) (`DOP853`), following Hairer, Nørsett & Wanner,
//! *Solving ODEs I*, §II.5 and §II.6, and the Fortran code `dop853.f`.
//!
//! The coefficients are copied digit for digit from `dop853.f` (30 significant
//! digits, more than an `f64` holds; the literal is rounded to the nearest
//! double), so they can be audited against the Fortran source line by line.
#![allow(clippy::excessive_precision)]

use super::{AdaptiveConfig, OdeSystem, Stats, StepFailure, Stepper, all_finite, check_init, lincomb};

// Nodes c_i (c_1 = 0, c_12 = c_13 = 1; c_14..c_16 belong to the dense output).
pub(crate) const C2: f64 = 0.526001519587677318785587544488e-01;
pub(crate) const C3: f64 = 0.789002279381515978178381316732e-01;
pub(crate) const C4: f64 = 0.118350341907227396726757197510e+00;
pub(crate) const C5: f64 = 0.281649658092772603273242802490e+00;
pub(crate) const C6: f64 = 0.333333333333333333333333333333e+00;
pub(crate) const C7: f64 = 0.25e+00;
pub(crate) const C8: f64 = 0.307692307692307692307692307692e+00;
pub(crate) const C9: f64 = 0.651282051282051282051282051282e+00;
pub(crate) const C10: f64 = 0.6e+00;
pub(crate) const C11: f64 = 0.857142857142857142857142857142e+00;
pub(crate) const C14: f64 = 0.1e+00;
pub(crate) const C15: f64 = 0.2e+00;
pub(crate) const C16: f64 = 0.777777777777777777777777777778e+00;

// 8th-order weights b_i (b_2 = .. = b_5 = 0); they are also a_{13,i}, which
// makes the method FSAL.
pub(crate) const B1: f64 = 5.42937341165687622380535766363e-2;
pub(crate) const B6: f64 = 4.45031289275240888144113950566e0;
pub(crate) const B7: f64 = 1.89151789931450038304281599044e0;
pub(crate) const B8: f64 = -5.8012039600105847814672114227e0;
pub(crate) const B9: f64 = 3.1116436695781989440891606237e-1;
pub(crate) const B10: f64 = -1.52160949662516078556178806805e-1;
pub(crate) const B11: f64 = 2.01365400804030348374776537501e-1;
pub(crate) const B12: f64 = 4.47106157277725905176885569043e-2;

// Embedded 3rd-order weights (on k1, k9, k12): err3 = Σ b_i k_i - Σ bhh_i k_i.
pub(crate) const BHH1: f64 = 0.244094488188976377952755905512e+00;
pub(crate) const BHH2: f64 = 0.733846688281611857341361741547e+00;
pub(crate) const BHH3: f64 = 0.220588235294117647058823529412e-01;

// 5th-order error weights e_i = b_i - b̂_i.
pub(crate) const ER1: f64 = 0.1312004499419488073250102996e-01;
pub(crate) const ER6: f64 = -0.1225156446376204440720569753e+01;
pub(crate) const ER7: f64 = -0.4957589496572501915214079952e+00;
pub(crate) const ER8: f64 = 0.1664377182454986536961530415e+01;
pub(crate) const ER9: f64 = -0.3503288487499736816886487290e+00;
pub(crate) const ER10: f64 = 0.3341791187130174790297318841e+00;
pub(crate) const ER11: f64 = 0.8192320648511571246570742613e-01;
pub(crate) const ER12: f64 = -0.2235530786388629525884427845e-01;

// Coupling coefficients a_ij of the 12 stages (zero entries omitted).
pub(crate) const A21: f64 = 5.26001519587677318785587544488e-2;
pub(crate) const A31: f64 = 1.97250569845378994544595329183e-2;
pub(crate) const A32: f64 = 5.91751709536136983633785987549e-2;
pub(crate) const A41: f64 = 2.95875854768068491816892993775e-2;
pub(crate) const A43: f64 = 8.87627564304205475450678981324e-2;
pub(crate) const A51: f64 = 2.41365134159266685502369798665e-1;
pub(crate) const A53: f64 = -8.84549479328286085344864962717e-1;
pub(crate) const A54: f64 = 9.24834003261792003115737966543e-1;
pub(crate) const A61: f64 = 3.7037037037037037037037037037e-2;
pub(crate) const A64: f64 = 1.70828608729473871279604482173e-1;
pub(crate) const A65: f64 = 1.25467687566822425016691814123e-1;
pub(crate) const A71: f64 = 3.7109375e-2;
pub(crate) const A74: f64 = 1.70252211019544039314978060272e-1;
pub(crate) const A75: f64 = 6.02165389804559606850219397283e-2;
pub(crate) const A76: f64 = -1.7578125e-2;
pub(crate) const A81: f64 = 3.70920001185047927108779319836e-2;
pub(crate) const A84: f64 = 1.70383925712239993810214054705e-1;
pub(crate) const A85: f64 = 1.07262030446373284651809199168e-1;
pub(crate) const A86: f64 = -1.53194377486244017527936158236e-2;
pub(crate) const A87: f64 = 8.27378916381402288758473766002e-3;
pub(crate) const A91: f64 = 6.24110958716075717114429577812e-1;
pub(crate) const A94: f64 = -3.36089262944694129406857109825e0;
pub(crate) const A95: f64 = -8.68219346841726006818189891453e-1;
pub(crate) const A96: f64 = 2.75920996994467083049415600797e1;
pub(crate) const A97: f64 = 2.01540675504778934086186788979e1;
pub(crate) const A98: f64 = -4.34898841810699588477366255144e1;
pub(crate) const A101: f64 = 4.77662536438264365890433908527e-1;
pub(crate) const A104: f64 = -2.48811461997166764192642586468e0;
pub(crate) const A105: f64 = -5.90290826836842996371446475743e-1;
pub(crate) const A106: f64 = 2.12300514481811942347288949897e1;
pub(crate) const A107: f64 = 1.52792336328824235832596922938e1;
pub(crate) const A108: f64 = -3.32882109689848629194453265587e1;
pub(crate) const A109: f64 = -2.03312017085086261358222928593e-2;
pub(crate) const A111: f64 = -9.3714243008598732571704021658e-1;
pub(crate) const A114: f64 = 5.18637242884406370830023853209e0;
pub(crate) const A115: f64 = 1.09143734899672957818500254654e0;
pub(crate) const A116: f64 = -8.14978701074692612513997267357e0;
pub(crate) const A117: f64 = -1.85200656599969598641566180701e1;
pub(crate) const A118: f64 = 2.27394870993505042818970056734e1;
pub(crate) const A119: f64 = 2.49360555267965238987089396762e0;
pub(crate) const A1110: f64 = -3.0467644718982195003823669022e0;
pub(crate) const A121: f64 = 2.27331014751653820792359768449e0;
pub(crate) const A124: f64 = -1.05344954667372501984066689879e1;
pub(crate) const A125: f64 = -2.00087205822486249909675718444e0;
pub(crate) const A126: f64 = -1.79589318631187989172765950534e1;
pub(crate) const A127: f64 = 2.79488845294199600508499808837e1;
pub(crate) const A128: f64 = -2.85899827713502369474065508674e0;
pub(crate) const A129: f64 = -8.87285693353062954433549289258e0;
pub(crate) const A1210: f64 = 1.23605671757943030647266201528e1;
pub(crate) const A1211: f64 = 6.43392746015763530355970484046e-1;

// The three extra stages of the continuous extension (k13 = f(t + h, x_new)).
pub(crate) const A141: f64 = 5.61675022830479523392909219681e-2;
pub(crate) const A147: f64 = 2.53500210216624811088794765333e-1;
pub(crate) const A148: f64 = -2.46239037470802489917441475441e-1;
pub(crate) const A149: f64 = -1.24191423263816360469010140626e-1;
pub(crate) const A1410: f64 = 1.5329179827876569731206322685e-1;
pub(crate) const A1411: f64 = 8.20105229563468988491666602057e-3;
pub(crate) const A1412: f64 = 7.56789766054569976138603589584e-3;
pub(crate) const A1413: f64 = -8.298e-3;
pub(crate) const A151: f64 = 3.18346481635021405060768473261e-2;
pub(crate) const A156: f64 = 2.83009096723667755288322961402e-2;
pub(crate) const A157: f64 = 5.35419883074385676223797384372e-2;
pub(crate) const A158: f64 = -5.49237485713909884646569340306e-2;
pub(crate) const A1511: f64 = -1.08347328697249322858509316994e-4;
pub(crate) const A1512: f64 = 3.82571090835658412954920192323e-4;
pub(crate) const A1513: f64 = -3.40465008687404560802977114492e-4;
pub(crate) const A1514: f64 = 1.41312443674632500278074618366e-1;
pub(crate) const A161: f64 = -4.28896301583791923408573538692e-1;
pub(crate) const A166: f64 = -4.69762141536116384314449447206e0;
pub(crate) const A167: f64 = 7.68342119606259904184240953878e0;
pub(crate) const A168: f64 = 4.06898981839711007970213554331e0;
pub(crate) const A169: f64 = 3.56727187455281109270669543021e-1;
pub(crate) const A1613: f64 = -1.39902416515901462129418009734e-3;
pub(crate) const A1614: f64 = 2.9475147891527723389556272149e0;
pub(crate) const A1615: f64 = -9.15095847217987001081870187138e0;

// Dense-output coefficients d_{j,i} of `dop853.f` (j = 4..7; i over k1, k6..k16).
pub(crate) const D41: f64 = -0.84289382761090128651353491142e+01;
pub(crate) const D46: f64 = 0.56671495351937776962531783590e+00;
pub(crate) const D47: f64 = -0.30689499459498916912797304727e+01;
pub(crate) const D48: f64 = 0.23846676565120698287728149680e+01;
pub(crate) const D49: f64 = 0.21170345824450282767155149946e+01;
pub(crate) const D410: f64 = -0.87139158377797299206789907490e+00;
pub(crate) const D411: f64 = 0.22404374302607882758541771650e+01;
pub(crate) const D412: f64 = 0.63157877876946881815570249290e+00;
pub(crate) const D413: f64 = -0.88990336451333310820698117400e-01;
pub(crate) const D414: f64 = 0.18148505520854727256656404962e+02;
pub(crate) const D415: f64 = -0.91946323924783554000451984436e+01;
pub(crate) const D416: f64 = -0.44360363875948939664310572000e+01;
pub(crate) const D51: f64 = 0.10427508642579134603413151009e+02;
pub(crate) const D56: f64 = 0.24228349177525818288430175319e+03;
pub(crate) const D57: f64 = 0.16520045171727028198505394887e+03;
pub(crate) const D58: f64 = -0.37454675472269020279518312152e+03;
pub(crate) const D59: f64 = -0.22113666853125306036270938578e+02;
pub(crate) const D510: f64 = 0.77334326684722638389603898808e+01;
pub(crate) const D511: f64 = -0.30674084731089398182061213626e+02;
pub(crate) const D512: f64 = -0.93321305264302278729567221706e+01;
pub(crate) const D513: f64 = 0.15697238121770843886131091075e+02;
pub(crate) const D514: f64 = -0.31139403219565177677282850411e+02;
pub(crate) const D515: f64 = -0.93529243588444783865713862664e+01;
pub(crate) const D516: f64 = 0.35816841486394083752465898540e+02;
pub(crate) const D61: f64 = 0.19985053242002433820987653617e+02;
pub(crate) const D66: f64 = -0.38703730874935176555105901742e+03;
pub(crate) const D67: f64 = -0.18917813819516756882830838328e+03;
pub(crate) const D68: f64 = 0.52780815920542364900561016686e+03;
pub(crate) const D69: f64 = -0.11573902539959630126141871134e+02;
pub(crate) const D610: f64 = 0.68812326946963000169666922661e+01;
pub(crate) const D611: f64 = -0.10006050966910838403183860980e+01;
pub(crate) const D612: f64 = 0.77771377980534432092869265740e+00;
pub(crate) const D613: f64 = -0.27782057523535084065932004339e+01;
pub(crate) const D614: f64 = -0.60196695231264120758267380846e+02;
pub(crate) const D615: f64 = 0.84320405506677161018159903784e+02;
pub(crate) const D616: f64 = 0.11992291136182789328035130030e+02;
pub(crate) const D71: f64 = -0.25693933462703749003312586129e+02;
pub(crate) const D76: f64 = -0.15418974869023643374053993627e+03;
pub(crate) const D77: f64 = -0.23152937917604549567536039109e+03;
pub(crate) const D78: f64 = 0.35763911791061412378285349910e+03;
pub(crate) const D79: f64 = 0.93405324183624310003907691704e+02;
pub(crate) const D710: f64 = -0.37458323136451633156875139351e+02;
pub(crate) const D711: f64 = 0.10409964950896230045147246184e+03;
pub(crate) const D712: f64 = 0.29840293426660503123344363579e+02;
pub(crate) const D713: f64 = -0.43533456590011143754432175058e+02;
pub(crate) const D714: f64 = 0.96324553959188282948394950600e+02;
pub(crate) const D715: f64 = -0.39177261675615439165231486172e+02;
pub(crate) const D716: f64 = -0.14972683625798562581422125276e+03;

/// Initial and minimum `err_prev` of the PI controller (`facold` in dop853.f).
pub(crate) const ERR_PREV_INIT: f64 = 1e-4;

/// Dormand–Prince 8(5,3) with FSAL, local extrapolation and the 7th-order
/// continuous extension.
///
/// **Error estimate** (as in `dop853.f`): with $s_i = \mathrm{atol} + \mathrm{rtol}\max(|x_i|, |\hat x_i|)$,
/// $E_5 = \sum_i (e^{(5)}_i/s_i)^2$ from the embedded 5th-order solution and
/// $E_3 = \sum_i (e^{(3)}_i/s_i)^2$ from the embedded 3rd-order one (the
/// differences $e = \sum_j (b_j - \hat b_j) k_j$ per unit step),
/// $$\mathrm{err} = |h|\,\frac{E_5}{\sqrt{n\,(E_5 + 0.01\,E_3)}},$$
/// which behaves like an 8th-order estimate ($h^{12}/h^4$) but is robust
/// when the 5th-order difference is accidentally small. A step is accepted
/// iff $\mathrm{err} \le 1$; the next step is
/// $h \cdot \mathrm{clamp}(\mathrm{safety}\cdot \mathrm{err}^{-(1/8 - \beta/5)}\,\mathrm{err}_{n-1}^{\beta}, f_{\min}, f_{\max})$,
/// no growth right after a rejection; on rejection
/// $h \cdot \max(f_{\min}, \mathrm{safety}\cdot\mathrm{err}^{-(1/8-\beta/5)})$.
/// A NaN/inf error estimate, state or end-point derivative counts as a
/// rejection with the smallest factor.
///
/// **Controller defaults.** The step control uses the [`AdaptiveConfig`] as
/// given. `dop853.f`'s own defaults differ from [`AdaptiveConfig::default`]
/// (which are `dopri5.f`'s apart from `beta = 0`): `fac_min = 0.333`,
/// `fac_max = 6` (vs 0.2 / 10), `safety = 0.9` and `beta = 0` (same). They are
/// *not* applied silently; [`Dop853::hairer_config`] returns them. With that
/// config and `h0`/`h_max` set as in the Fortran driver the step sequence
/// reproduces `dop853.f` (checked against its Van der Pol run).
///
/// **Cost.** 11 rhs calls per attempted step plus one for the FSAL derivative
/// $f(t + h, x_{new})$ of each accepted step (12 per accepted, 11 per rejected
/// step), plus 3 for the dense-output stages, see below.
///
/// **Dense output.** The 7th-order interpolant needs three extra stages
/// $k_{14..16}$ per step. [`Stepper::dense`] has no access to the system, so
/// they cannot be evaluated inside it. By default ([`set_eager_dense(true)`](Self::set_eager_dense))
/// they are computed after every accepted step (as `dop853.f` does with
/// `iout = 2`): 15 rhs per accepted step, and every `Stepper` client, including
/// [`advance`](super::advance), gets the 7th-order interpolant. With
/// `set_eager_dense(false)` steps cost 12 rhs and the stages are computed only
/// by [`prepare_dense`](Self::prepare_dense) (call it after a `step` and
/// before `dense`); until then `dense` falls back to the cubic Hermite
/// interpolant of the step end points (3rd order only; see
/// [`has_full_dense`](Self::has_full_dense)). In both modes the dense
/// polynomial coefficients themselves are formed on demand in `dense`.
pub struct Dop853 {
    pub(crate) cfg: AdaptiveConfig,
    pub(crate) dim: usize,
    /// Evaluate k14..k16 after every accepted step.
    pub(crate) eager_dense: bool,
    pub(crate) ready: bool,
    /// k14..k16 are valid for the last accepted step.
    pub(crate) dense_ready: bool,
    pub(crate) t: f64,
    pub(crate) t_prev: f64,
    /// Step proposal for the next attempt.
    pub(crate) h: f64,
    /// Length of the last accepted step (the dense-output interval).
    pub(crate) h_done: f64,
    /// Error of the last accepted step, for the PI term (`facold` in dop853.f).
    pub(crate) err_prev: f64,
    pub(crate) steps_since_init: usize,
    pub(crate) stats: Stats,
    pub(crate) x: Vec<f64>,
    pub(crate) x_prev: Vec<f64>,
    pub(crate) x_new: Vec<f64>,
    pub(crate) y: Vec<f64>,
    // During an attempt from (t, x): k1 = f(t, x), k2..k12 the stages, and on
    // acceptance k13 = f(t_new, x_new). After an accepted step k1 and k13 are
    // swapped: k1 = f(t, x) (FSAL, ready for the next step) and k13 holds the
    // derivative at the step start; k6..k12 (and k14..k16 if `dense_ready`)
    // are the stages of that step.
    pub(crate) k1: Vec<f64>,
    pub(crate) k2: Vec<f64>,
    pub(crate) k3: Vec<f64>,
    pub(crate) k4: Vec<f64>,
    pub(crate) k5: Vec<f64>,
    pub(crate) k6: Vec<f64>,
    pub(crate) k7: Vec<f64>,
    pub(crate) k8: Vec<f64>,
    pub(crate) k9: Vec<f64>,
    pub(crate) k10: Vec<f64>,
    pub(crate) k11: Vec<f64>,
    pub(crate) k12: Vec<f64>,
    pub(crate) k13: Vec<f64>,
    pub(crate) k14: Vec<f64>,
    pub(crate) k15: Vec<f64>,
    pub(crate) k16: Vec<f64>,
}

/// Which step the extra dense stages are computed for.
#[derive(Clone, Copy)]
enum Base {
    /// The step just attempted from `(t, x)`, not yet committed
    /// (`f_start = k1`, `f_end = k13`, length `h` passed in).
    Pending(f64),
    /// The last accepted step from `(t_prev, x_prev)` (`f_start = k13`, `f_end = k1`).
    Done,
}

impl Dop853 {
    /// Allocates all buffers for systems of dimension `dim`, with eager dense
    /// stages. The configuration is validated by `init`.
    pub fn new(dim: usize, cfg: AdaptiveConfig) -> Self {
        let v = || vec![0.0; dim];
        Self {
            cfg,
            dim,
            eager_dense: true,
            ready: false,
            dense_ready: false,
            t: 0.0,
            t_prev: 0.0,
            h: 0.0,
            h_done: 0.0,
            err_prev: ERR_PREV_INIT,
            steps_since_init: 0,
            stats: Stats::default(),
            x: v(),
            x_prev: v(),
            x_new: v(),
            y: v(),
            k1: v(),
            k2: v(),
            k3: v(),
            k4: v(),
            k5: v(),
            k6: v(),
            k7: v(),
            k8: v(),
            k9: v(),
            k10: v(),
            k11: v(),
            k12: v(),
            k13: v(),
            k14: v(),
            k15: v(),
            k16: v(),
        }
    }

    /// The step-control defaults of `dop853.f` with the given tolerances:
    /// `safety = 0.9`, `fac_min = 0.333`, `fac_max = 6`, `beta = 0`; all other
    /// fields as in [`AdaptiveConfig::default`].
    pub fn hairer_config(rtol: f64, atol: f64) -> AdaptiveConfig {
        AdaptiveConfig { safety: 0.9, fac_min: 0.333, fac_max: 6.0, beta: 0.0, ..AdaptiveConfig::with_tol(rtol, atol) }
    }

    pub fn config(&self) -> &AdaptiveConfig {
        &self.cfg
    }

    /// Changes the configuration. Tolerances and step bounds apply from the next
    /// step; `h0` and validation take effect at the next `init`/`restart`.
    pub fn set_config(&mut self, cfg: AdaptiveConfig) {
        self.cfg = cfg;
    }

    /// Whether the three dense-output stages are evaluated after every accepted
    /// step (default `true`); takes effect from the next step.
    pub fn set_eager_dense(&mut self, eager: bool) {
        self.eager_dense = eager;
    }

    pub fn eager_dense(&self) -> bool {
        self.eager_dense
    }

    /// Does `dense` currently use the 7th-order interpolant (rather than the
    /// cubic Hermite fallback)? Always true after an accepted step in eager
    /// mode; in lazy mode after a successful [`prepare_dense`](Self::prepare_dense).
    /// Also true when there is no step to interpolate (after `init`, or after
    /// a failed `step` collapsed the interpolant to the constant `x()`).
    pub fn has_full_dense(&self) -> bool {
        self.dense_ready || self.h_done == 0.0
    }

    /// Evaluates the three extra stages of the last accepted step (3 rhs calls,
    /// once per step; a no-op if they are there already or no step was taken)
    /// so that `dense` is 7th order. `sys` must be the system of that step.
    ///
    /// If a stage is non-finite the step stays on the Hermite fallback and
    /// [`StepFailure::NonFinite`] is returned; the stepper itself is unaffected.
    pub fn prepare_dense(&mut self, sys: &dyn OdeSystem) -> Result<(), StepFailure> {
        if self.has_full_dense() {
            return Ok(());
        }
        if sys.dim() != self.dim {
            return Err(StepFailure::InvalidInput { reason: "system dimension differs from stepper dimension" });
        }
        if self.extra_stages(sys, Base::Done) {
            self.dense_ready = true;
            Ok(())
        } else {
            Err(StepFailure::NonFinite { t: self.t_prev })
        }
    }

    fn start(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64], keep_h: bool) -> Result<(), StepFailure> {
        self.ready = false;
        self.dense_ready = false;
        self.cfg.validate()?;
        check_init(self.dim, sys, t0, x0)?;
        self.x.copy_from_slice(x0);
        self.x_prev.copy_from_slice(x0);
        self.t = t0;
        self.t_prev = t0;
        self.h_done = 0.0;
        self.steps_since_init = 0;
        self.err_prev = ERR_PREV_INIT;
        self.stats.n_rhs += 1;
        sys.rhs(t0, &self.x, &mut self.k1);
        if !all_finite(&self.k1) {
            return Err(StepFailure::NonFinite { t: t0 });
        }
        self.k13.copy_from_slice(&self.k1);
        let keep = keep_h && self.h > 0.0 && self.h.is_finite();
        if !keep {
            self.h = match self.cfg.h0 {
                Some(h0) => h0,
                None => self.initial_step(sys),
            };
        }
        self.h = self.h.min(self.cfg.h_max);
        self.ready = true;
        Ok(())
    }

    /// Hairer's `hinit` with order 8 (see [`super::hairer_initial_step`]).
    fn initial_step(&mut self, sys: &dyn OdeSystem) -> f64 {
        super::hairer_initial_step(sys, self.t, &self.x, &self.k1, 8, &self.cfg, &mut self.y, &mut self.k2, &mut self.stats)
    }

    /// One attempted step of size `h` from `(t, x)`: fills k2..k12 and `x_new`
    /// (11 rhs calls), returns the combined error norm (inf if anything became
    /// non-finite).
    fn attempt(&mut self, sys: &dyn OdeSystem, h: f64, t_new: f64) -> f64 {
        let t = self.t;
        let eval = |stats: &mut Stats, tt: f64, x: &[f64], out: &mut [f64]| {
            stats.n_rhs += 1;
            sys.rhs(tt, x, out);
        };
        let s = &mut self.stats;
        lincomb(&mut self.y, &self.x, h, [(A21, &self.k1)]);
        eval(s, t + C2 * h, &self.y, &mut self.k2);
        lincomb(&mut self.y, &self.x, h, [(A31, &self.k1), (A32, &self.k2)]);
        eval(s, t + C3 * h, &self.y, &mut self.k3);
        lincomb(&mut self.y, &self.x, h, [(A41, &self.k1), (A43, &self.k3)]);
        eval(s, t + C4 * h, &self.y, &mut self.k4);
        lincomb(&mut self.y, &self.x, h, [(A51, &self.k1), (A53, &self.k3), (A54, &self.k4)]);
        eval(s, t + C5 * h, &self.y, &mut self.k5);
        lincomb(&mut self.y, &self.x, h, [(A61, &self.k1), (A64, &self.k4), (A65, &self.k5)]);
        eval(s, t + C6 * h, &self.y, &mut self.k6);
        lincomb(&mut self.y, &self.x, h, [(A71, &self.k1), (A74, &self.k4), (A75, &self.k5), (A76, &self.k6)]);
        eval(s, t + C7 * h, &self.y, &mut self.k7);
        lincomb(&mut self.y, &self.x, h, [(A81, &self.k1), (A84, &self.k4), (A85, &self.k5), (A86, &self.k6), (A87, &self.k7)]);
        eval(s, t + C8 * h, &self.y, &mut self.k8);
        lincomb(
            &mut self.y,
            &self.x,
            h,
            [(A91, &self.k1), (A94, &self.k4), (A95, &self.k5), (A96, &self.k6), (A97, &self.k7), (A98, &self.k8)],
        );
        eval(s, t + C9 * h, &self.y, &mut self.k9);
        lincomb(
            &mut self.y,
            &self.x,
            h,
            [(A101, &self.k1), (A104, &self.k4), (A105, &self.k5), (A106, &self.k6), (A107, &self.k7), (A108, &self.k8), (A109, &self.k9)],
        );
        eval(s, t + C10 * h, &self.y, &mut self.k10);
        lincomb(
            &mut self.y,
            &self.x,
            h,
            [
                (A111, &self.k1),
                (A114, &self.k4),
                (A115, &self.k5),
                (A116, &self.k6),
                (A117, &self.k7),
                (A118, &self.k8),
                (A119, &self.k9),
                (A1110, &self.k10),
            ],
        );
        eval(s, t + C11 * h, &self.y, &mut self.k11);
        lincomb(
            &mut self.y,
            &self.x,
            h,
            [
                (A121, &self.k1),
                (A124, &self.k4),
                (A125, &self.k5),
                (A126, &self.k6),
                (A127, &self.k7),
                (A128, &self.k8),
                (A129, &self.k9),
                (A1210, &self.k10),
                (A1211, &self.k11),
            ],
        );
        // c12 = 1: evaluate at the exact step end so a truncated last step
        // sees f(t_max, ·).
        eval(s, t_new, &self.y, &mut self.k12);

        let n = self.dim;
        let (x, xn) = (&self.x[..n], &mut self.x_new[..n]);
        let (k1, k6, k7, k8, k9, k10, k11, k12) =
            (&self.k1[..n], &self.k6[..n], &self.k7[..n], &self.k8[..n], &self.k9[..n], &self.k10[..n], &self.k11[..n], &self.k12[..n]);
        let (rtol, atol) = (self.cfg.rtol, self.cfg.atol);
        let (mut sum5, mut sum3) = (0.0, 0.0);
        let mut finite = true;
        for i in 0..n {
            // Same association as dop853.f, so the reproduction test can ask for
            // identical step sequences.
            let bk = B1 * k1[i] + B6 * k6[i] + B7 * k7[i] + B8 * k8[i] + B9 * k9[i] + B10 * k10[i] + B11 * k11[i] + B12 * k12[i];
            xn[i] = x[i] + h * bk;
            let sk = atol + rtol * x[i].abs().max(xn[i].abs());
            let e3 = bk - BHH1 * k1[i] - BHH2 * k9[i] - BHH3 * k12[i];
            let e5 = ER1 * k1[i] + ER6 * k6[i] + ER7 * k7[i] + ER8 * k8[i] + ER9 * k9[i] + ER10 * k10[i] + ER11 * k11[i] + ER12 * k12[i];
            sum3 += (e3 / sk) * (e3 / sk);
            sum5 += (e5 / sk) * (e5 / sk);
            finite &= xn[i].is_finite();
        }
        let mut deno = sum5 + 0.01 * sum3;
        if deno <= 0.0 {
            deno = 1.0;
        }
        let err = h.abs() * sum5 * (1.0 / (n.max(1) as f64 * deno)).sqrt();
        // NaN compares false everywhere; map it (and a non-finite state hidden by
        // an infinite scale) to +inf so the caller sees a plain rejection.
        if finite && err.is_finite() { err } else { f64::INFINITY }
    }

    /// The three extra stages k14..k16 of the continuous extension (3 rhs
    /// calls). Returns whether they are all finite.
    fn extra_stages(&mut self, sys: &dyn OdeSystem, base: Base) -> bool {
        let (t, h, x, f_start, f_end) = match base {
            Base::Pending(h) => (self.t, h, &self.x, &self.k1, &self.k13),
            Base::Done => (self.t_prev, self.h_done, &self.x_prev, &self.k13, &self.k1),
        };
        lincomb(
            &mut self.y,
            x,
            h,
            [
                (A141, f_start),
                (A147, &self.k7),
                (A148, &self.k8),
                (A149, &self.k9),
                (A1410, &self.k10),
                (A1411, &self.k11),
                (A1412, &self.k12),
                (A1413, f_end),
            ],
        );
        self.stats.n_rhs += 1;
        sys.rhs(t + C14 * h, &self.y, &mut self.k14);
        lincomb(
            &mut self.y,
            x,
            h,
            [
                (A151, f_start),
                (A156, &self.k6),
                (A157, &self.k7),
                (A158, &self.k8),
                (A1511, &self.k11),
                (A1512, &self.k12),
                (A1513, f_end),
                (A1514, &self.k14),
            ],
        );
        self.stats.n_rhs += 1;
        sys.rhs(t + C15 * h, &self.y, &mut self.k15);
        lincomb(
            &mut self.y,
            x,
            h,
            [
                (A161, f_start),
                (A166, &self.k6),
                (A167, &self.k7),
                (A168, &self.k8),
                (A169, &self.k9),
                (A1613, f_end),
                (A1614, &self.k14),
                (A1615, &self.k15),
            ],
        );
        self.stats.n_rhs += 1;
        sys.rhs(t + C16 * h, &self.y, &mut self.k16);
        all_finite(&self.k14) && all_finite(&self.k15) && all_finite(&self.k16)
    }
}

impl Stepper for Dop853 {
    fn prepare_dense(&mut self, sys: &dyn OdeSystem) -> Result<(), StepFailure> {
        Dop853::prepare_dense(self, sys)
    }

    fn dim(&self) -> usize {
        self.dim
    }

    fn init(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.start(sys, t0, x0, false)
    }

    fn restart(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.start(sys, t0, x0, true)
    }

    fn step(&mut self, sys: &dyn OdeSystem, t_max: f64) -> Result<(), StepFailure> {
        if !self.ready {
            return Err(StepFailure::InvalidInput { reason: "step called before a successful init" });
        }
        if t_max.is_nan() {
            return Err(StepFailure::InvalidInput { reason: "t_max is NaN" });
        }
        if t_max <= self.t {
            return Ok(());
        }
        let cfg = self.cfg;
        let mut rejected = false;
        let mut last_nonfinite = false;
        loop {
            let failure = if self.steps_since_init >= cfg.max_steps {
                Some(StepFailure::TooManySteps { t: self.t })
            } else if self.h.is_nan() || self.h < cfg.h_floor(self.t) {
                Some(if last_nonfinite {
                    StepFailure::NonFinite { t: self.t }
                } else {
                    StepFailure::StepSizeUnderflow { t: self.t, h: self.h }
                })
            } else {
                None
            };
            if let Some(failure) = failure {
                if rejected {
                    // Rejected attempts overwrote the stages of the last accepted
                    // step: collapse its dense output to the current point.
                    self.t_prev = self.t;
                    self.h_done = 0.0;
                    self.dense_ready = false;
                }
                return Err(failure);
            }
            // Stretch by up to 1 % to land on t_max instead of leaving a sliver
            // (as dop853.f does).
            let truncated = self.t + 1.01 * self.h >= t_max;
            let (h, t_new) = if truncated { (t_max - self.t, t_max) } else { (self.h, self.t + self.h) };
            let mut err = self.attempt(sys, h, t_new);
            self.steps_since_init += 1;
            if err <= 1.0 {
                // The FSAL derivative (and, in eager mode, the dense stages) are
                // needed before committing: a non-finite value there rejects the
                // step like a non-finite error estimate (dop853.f does the same
                // when its fcn reports an error).
                self.stats.n_rhs += 1;
                sys.rhs(t_new, &self.x_new, &mut self.k13);
                let ok = all_finite(&self.k13) && (!self.eager_dense || self.extra_stages(sys, Base::Pending(h)));
                if !ok {
                    err = f64::INFINITY;
                }
            }
            let exponent = 0.125 - 0.2 * cfg.beta;

            if err <= 1.0 {
                // err = 0 gives +inf here, clamped to fac_max.
                let mut fac = cfg.safety * err.powf(-exponent) * self.err_prev.powf(cfg.beta);
                fac = fac.clamp(cfg.fac_min, cfg.fac_max);
                self.err_prev = err.max(ERR_PREV_INIT);
                if rejected {
                    fac = fac.min(1.0);
                }
                let mut h_next = h * fac;
                if truncated {
                    // A step shortened to hit t_max says little about the scale;
                    // keep the proposal we had.
                    h_next = h_next.max(self.h);
                }
                self.h = h_next.min(cfg.h_max);
                self.h_done = h;
                self.dense_ready = self.eager_dense;
                self.t_prev = self.t;
                self.t = t_new;
                std::mem::swap(&mut self.x_prev, &mut self.x);
                std::mem::swap(&mut self.x, &mut self.x_new);
                // FSAL: f(t_new, x_new) becomes the next k1; the old k1 moves to
                // k13 for the dense output.
                std::mem::swap(&mut self.k1, &mut self.k13);
                self.stats.n_accepted += 1;
                return Ok(());
            }
            self.stats.n_rejected += 1;
            rejected = true;
            last_nonfinite = !err.is_finite();
            let fac = if err.is_finite() { (cfg.safety * err.powf(-exponent)).max(cfg.fac_min) } else { cfg.fac_min };
            self.h = h * fac;
        }
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn x(&self) -> &[f64] {
        &self.x
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn step_size(&self) -> f64 {
        self.h
    }

    /// `contd8` of `dop853.f`: with $\theta = (t - t_{prev})/h$, $\theta_1 = 1-\theta$,
    /// $$u(\theta) = r_1 + \theta\Big(r_2 + \theta_1\big(r_3 + \theta(r_4 + \theta_1 p(\theta))\big)\Big),\quad
    /// p = r_5 + \theta\big(r_6 + \theta_1(r_7 + \theta r_8)\big),$$
    /// where $r_1 = x_{prev}$, $r_2 = x - x_{prev}$, $r_3 = h f_{prev} - r_2$,
    /// $r_4 = r_2 - h f - r_3$ and $r_j = h\sum_i d_{j,i} k_i$ ($j = 5..8$,
    /// Hairer's `d4..d7`). Without the extra stages (lazy mode before
    /// [`Dop853::prepare_dense`]) $p = 0$: the cubic Hermite interpolant.
    fn dense(&self, t: f64, out: &mut [f64]) {
        let h = self.h_done;
        if h == 0.0 {
            for (o, &x) in out.iter_mut().zip(&self.x) {
                *o = x;
            }
            return;
        }
        let s = (t - self.t_prev) / h;
        let s1 = 1.0 - s;
        let n = out.len().min(self.dim);
        let out = &mut out[..n];
        let (xp, x) = (&self.x_prev[..n], &self.x[..n]);
        // See the field comment: k13 = f at the step start, k1 = f at its end.
        let (f_start, f_end) = (&self.k13[..n], &self.k1[..n]);
        let (k6, k7, k8, k9, k10, k11, k12) =
            (&self.k6[..n], &self.k7[..n], &self.k8[..n], &self.k9[..n], &self.k10[..n], &self.k11[..n], &self.k12[..n]);
        let (k14, k15, k16) = (&self.k14[..n], &self.k15[..n], &self.k16[..n]);
        let full = self.dense_ready;
        for i in 0..n {
            let r2 = x[i] - xp[i];
            let r3 = h * f_start[i] - r2;
            let r4 = r2 - h * f_end[i] - r3;
            let p = if full {
                let r = |d: [f64; 12]| {
                    h * (d[0] * f_start[i]
                        + d[1] * k6[i]
                        + d[2] * k7[i]
                        + d[3] * k8[i]
                        + d[4] * k9[i]
                        + d[5] * k10[i]
                        + d[6] * k11[i]
                        + d[7] * k12[i]
                        + d[8] * f_end[i]
                        + d[9] * k14[i]
                        + d[10] * k15[i]
                        + d[11] * k16[i])
                };
                let r5 = r([D41, D46, D47, D48, D49, D410, D411, D412, D413, D414, D415, D416]);
                let r6 = r([D51, D56, D57, D58, D59, D510, D511, D512, D513, D514, D515, D516]);
                let r7 = r([D61, D66, D67, D68, D69, D610, D611, D612, D613, D614, D615, D616]);
                let r8 = r([D71, D76, D77, D78, D79, D710, D711, D712, D713, D714, D715, D716]);
                r5 + s * (r6 + s1 * (r7 + s * r8))
            } else {
                0.0
            };
            out[i] = xp[i] + s * (r2 + s1 * (r3 + s * (r4 + s1 * p)));
        }
    }

    fn stats(&self) -> Stats {
        self.stats
    }
}

#[cfg(test)]
mod tableau_tests {
    //! Order conditions of the coefficient tables, checked directly: every
    //! rooted tree $t$ of order $\le p$ must satisfy $b^T\Phi(t) = 1/\gamma(t)$
    //! (dense output: $b(\theta)^T\Phi(t) = \theta^{|t|}/\gamma(t)$). Exact
    //! coefficients rounded to f64 leave residuals ~1e-15; the bound 1e-13
    //! catches a perturbation of ~1e-11 in any single coefficient, far below
    //! what the integration tests in `tests.rs` can resolve.
    use super::*;

    const S: usize = 16;

    fn tableau() -> ([[f64; S]; S], [f64; S]) {
        let mut a = [[0.0; S]; S];
        let rows: [&[(usize, f64)]; S] = [
            &[],
            &[(1, A21)],
            &[(1, A31), (2, A32)],
            &[(1, A41), (3, A43)],
            &[(1, A51), (3, A53), (4, A54)],
            &[(1, A61), (4, A64), (5, A65)],
            &[(1, A71), (4, A74), (5, A75), (6, A76)],
            &[(1, A81), (4, A84), (5, A85), (6, A86), (7, A87)],
            &[(1, A91), (4, A94), (5, A95), (6, A96), (7, A97), (8, A98)],
            &[(1, A101), (4, A104), (5, A105), (6, A106), (7, A107), (8, A108), (9, A109)],
            &[(1, A111), (4, A114), (5, A115), (6, A116), (7, A117), (8, A118), (9, A119), (10, A1110)],
            &[(1, A121), (4, A124), (5, A125), (6, A126), (7, A127), (8, A128), (9, A129), (10, A1210), (11, A1211)],
            &[(1, B1), (6, B6), (7, B7), (8, B8), (9, B9), (10, B10), (11, B11), (12, B12)],
            &[(1, A141), (7, A147), (8, A148), (9, A149), (10, A1410), (11, A1411), (12, A1412), (13, A1413)],
            &[(1, A151), (6, A156), (7, A157), (8, A158), (11, A1511), (12, A1512), (13, A1513), (14, A1514)],
            &[(1, A161), (6, A166), (7, A167), (8, A168), (9, A169), (13, A1613), (14, A1614), (15, A1615)],
        ];
        let mut c = [0.0; S];
        for (i, row) in rows.iter().enumerate() {
            for &(j, v) in *row {
                a[i][j - 1] = v;
            }
            c[i] = row.iter().map(|&(_, v)| v).sum();
        }
        (a, c)
    }

    /// All ordered (plane) rooted trees of order `n` as `(Φ, γ)`; duplicates of
    /// the same unordered tree are harmless (the condition is checked twice).
    fn trees(a: &[[f64; S]; S], n: usize) -> Vec<([f64; S], f64)> {
        // Forests of total order m: (elementwise product of A·Φ(child), Π γ(child)).
        fn forests(a: &[[f64; S]; S], m: usize) -> Vec<([f64; S], f64)> {
            if m == 0 {
                return vec![([1.0; S], 1.0)];
            }
            let mut out = vec![];
            for k in 1..=m {
                for (phi, g) in trees(a, k) {
                    let mut aphi = [0.0; S];
                    for i in 0..S {
                        aphi[i] = (0..S).map(|j| a[i][j] * phi[j]).sum();
                    }
                    for (rest, gr) in forests(a, m - k) {
                        let mut p = [0.0; S];
                        for i in 0..S {
                            p[i] = aphi[i] * rest[i];
                        }
                        out.push((p, g * gr));
                    }
                }
            }
            out
        }
        forests(a, n - 1).into_iter().map(|(p, g)| (p, g * n as f64)).collect()
    }

    fn max_residual(a: &[[f64; S]; S], w: &[f64; S], order: usize, theta: f64) -> f64 {
        let mut worst = 0.0f64;
        for n in 1..=order {
            for (phi, gamma) in trees(a, n) {
                let lhs: f64 = (0..S).map(|i| w[i] * phi[i]).sum();
                worst = worst.max((lhs - theta.powi(n as i32) / gamma).abs());
            }
        }
        worst
    }

    fn weights(pairs: &[(usize, f64)]) -> [f64; S] {
        let mut w = [0.0; S];
        for &(j, v) in pairs {
            w[j - 1] += v;
        }
        w
    }

    #[test]
    fn order_conditions_hold() {
        let (a, c) = tableau();
        let expect_c = [0.0, C2, C3, C4, C5, C6, C7, C8, C9, C10, C11, 1.0, 1.0, C14, C15, C16];
        for i in 0..S {
            assert!((c[i] - expect_c[i]).abs() < 1e-14, "row sum {i}: {}", c[i]);
        }
        let b = weights(&[(1, B1), (6, B6), (7, B7), (8, B8), (9, B9), (10, B10), (11, B11), (12, B12)]);
        let r8 = max_residual(&a, &b, 8, 1.0);
        // The order-9 conditions must fail (else the test could not see anything).
        let r9 = (trees(&a, 9).iter()).map(|(phi, g)| ((0..S).map(|i| b[i] * phi[i]).sum::<f64>() - 1.0 / g).abs()).fold(0.0, f64::max);
        let er = weights(&[(1, ER1), (6, ER6), (7, ER7), (8, ER8), (9, ER9), (10, ER10), (11, ER11), (12, ER12)]);
        let b5: [f64; S] = std::array::from_fn(|i| b[i] - er[i]);
        let r5 = max_residual(&a, &b5, 5, 1.0);
        let b3 = weights(&[(1, BHH1), (9, BHH2), (12, BHH3)]);
        let r3 = max_residual(&a, &b3, 3, 1.0);
        println!("order residuals: b {r8:.1e} (order 9: {r9:.1e}), b5 {r5:.1e}, b3 {r3:.1e}");
        assert!(r8 < 1e-13 && r5 < 1e-13 && r3 < 1e-13);
        assert!(r9 > 1e-6);

        // Dense output: u(θ) = x + h Σ b_i(θ) k_i with contd8's polynomial.
        let d = [
            [D41, D46, D47, D48, D49, D410, D411, D412, D413, D414, D415, D416],
            [D51, D56, D57, D58, D59, D510, D511, D512, D513, D514, D515, D516],
            [D61, D66, D67, D68, D69, D610, D611, D612, D613, D614, D615, D616],
            [D71, D76, D77, D78, D79, D710, D711, D712, D713, D714, D715, D716],
        ];
        let stages = [1, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16];
        let dv: Vec<[f64; S]> = d.iter().map(|row| weights(&stages.iter().copied().zip(row.iter().copied()).collect::<Vec<_>>())).collect();
        for theta in [0.2, 0.5, 0.9] {
            let t1 = 1.0 - theta;
            let w: [f64; S] = std::array::from_fn(|i| {
                let e1 = if i == 0 { 1.0 } else { 0.0 };
                let e13 = if i == 12 { 1.0 } else { 0.0 };
                let (r2, r3) = (b[i], e1 - b[i]);
                let r4 = r2 - e13 - r3;
                let p = dv[0][i] + theta * (dv[1][i] + t1 * (dv[2][i] + theta * dv[3][i]));
                theta * (r2 + t1 * (r3 + theta * (r4 + t1 * p)))
            });
            let r7 = max_residual(&a, &w, 7, theta);
            println!("dense θ = {theta}: order-7 residual {r7:.1e}");
            assert!(r7 < 1e-13, "θ = {theta}: {r7:e}");
        }
    }
}
