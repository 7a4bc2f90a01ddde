//! DOPRI5 on lanes: the stages, error norm and step factor of
//! [`Dopri5::step`](crate::ode::Dopri5), operation for operation.

use nrfl_core::{Batch, LANES};

use super::{LaneMethod, LaneRhs, LaneState, ScalarStart, error_scale, lincomb};
use crate::ode::dopri5::{
    A21, A31, A32, A41, A42, A43, A51, A52, A53, A54, A61, A62, A63, A64, A65, B1, B3, B4, B5, B6, Dopri5, E1, E3, E4, E5, E6, E7,
};
use crate::ode::{AdaptiveConfig, Stats};
use crate::run::MAX_INPUTS;

/// The stages k1..k7 of every lane.
pub(super) struct Dopri5Lanes {
    k: [Vec<Batch>; 7],
}

impl LaneMethod for Dopri5Lanes {
    const ERR_PREV_INIT: f64 = crate::ode::dopri5::ERR_PREV_INIT;
    type Scalar = Dopri5;

    fn new(n: usize) -> Self {
        Dopri5Lanes { k: std::array::from_fn(|_| vec![Batch::splat(0.0); n]) }
    }

    fn scalar(n: usize, ac: AdaptiveConfig) -> Dopri5 {
        Dopri5::new(n, ac)
    }

    fn scalar_stats(s: &mut Dopri5) -> &mut Stats {
        &mut s.stats
    }

    fn scalar_start(s: &Dopri5) -> ScalarStart<'_> {
        ScalarStart { t: s.t, t_prev: s.t_prev, h: s.h, err_prev: s.err_prev, stats: s.stats, x: &s.x, k1: &s.k1 }
    }

    fn k1(&mut self) -> &mut [Batch] {
        &mut self.k[0]
    }

    /// As `Dopri5::attempt` (6 rhs calls; the 7th stage is the next step's k1).
    #[inline(always)]
    fn attempt(
        &mut self,
        f: &LaneRhs,
        ac: &AdaptiveConfig,
        x: &[Batch],
        x_new: &mut [Batch],
        y: &mut [Batch],
        h: Batch,
        u_end: &mut [Batch; MAX_INPUTS],
    ) -> ([f64; LANES], [u64; LANES]) {
        let n = x.len();
        // the stages' inputs go straight to `u_end`: the last stage's are the step end's
        // (a 1 KiB local copied out per attempt was 8 % of a chained sweep)
        let u = u_end;
        let k = &mut self.k;
        lincomb(y, x, h, [(A21, &k[0])]);
        f.eval(y, &mut k[1], u);
        lincomb(y, x, h, [(A31, &k[0]), (A32, &k[1])]);
        f.eval(y, &mut k[2], u);
        lincomb(y, x, h, [(A41, &k[0]), (A42, &k[1]), (A43, &k[2])]);
        f.eval(y, &mut k[3], u);
        lincomb(y, x, h, [(A51, &k[0]), (A52, &k[1]), (A53, &k[2]), (A54, &k[3])]);
        f.eval(y, &mut k[4], u);
        lincomb(y, x, h, [(A61, &k[0]), (A62, &k[1]), (A63, &k[2]), (A64, &k[3]), (A65, &k[4])]);
        f.eval(y, &mut k[5], u);
        lincomb(x_new, x, h, [(B1, &k[0]), (B3, &k[2]), (B4, &k[3]), (B5, &k[4]), (B6, &k[5])]);
        f.eval(x_new, &mut k[6], u);

        let (rtol, atol) = (ac.rtol, ac.atol);
        let mut sum = Batch::splat(0.0);
        let mut finite = [true; LANES];
        let x = &x[..n];
        let xn = &x_new[..n];
        for i in 0..n {
            let e = h * (k[0][i] * E1 + k[2][i] * E3 + k[3][i] * E4 + k[4][i] * E5 + k[5][i] * E6 + k[6][i] * E7);
            let q = e / error_scale(x[i], xn[i], atol, rtol, &mut finite);
            sum += q * q;
        }
        let mut err = [0.0; LANES];
        for l in 0..LANES {
            let e = (sum.0[l] / n.max(1) as f64).sqrt();
            err[l] = if finite[l] && e.is_finite() { e } else { f64::INFINITY };
        }
        (err, [6; LANES])
    }

    #[inline(always)]
    fn exponent(beta: f64) -> f64 {
        0.2 - 0.75 * beta
    }

    #[inline(always)]
    fn accept_factor(ac: &AdaptiveConfig, err: f64, err_prev: f64, exponent: f64) -> f64 {
        let mut fac = ac.safety * err.powf(-exponent);
        if ac.beta != 0.0 {
            fac *= err_prev.powf(ac.beta);
        }
        fac
    }

    fn fsal(&mut self) -> (&mut [Batch], &mut [Batch]) {
        let (k1, k7) = self.k.split_at_mut(6);
        (&mut k1[0], &mut k7[0])
    }

    fn load(&self, s: &mut Dopri5, l: usize, st: &LaneState, x: &[Batch], x_prev: &[Batch]) {
        s.t = st.t;
        s.t_prev = st.t_prev;
        s.h_done = st.h_done;
        s.stats = st.stats;
        let k = &self.k;
        for j in 0..s.dim {
            s.x[j] = x[j].0[l];
            s.x_prev[j] = x_prev[j].0[l];
            s.k1[j] = k[0][j].0[l];
            s.k3[j] = k[2][j].0[l];
            s.k4[j] = k[3][j].0[l];
            s.k5[j] = k[4][j].0[l];
            s.k6[j] = k[5][j].0[l];
            s.k7[j] = k[6][j].0[l];
        }
    }
}
