//! DOP853 on lanes: the stages, combined 5th/3rd-order error norm, FSAL
//! check and step factor of [`Dop853::step`](crate::ode::Dop853), operation
//! for operation. The dense stages k14..k16 stay lazy, as in the scalar run
//! without output sampling: they are computed by the scalar
//! [`Dop853::prepare_dense`] only for a step in which a monitor crossed.
#![allow(clippy::excessive_precision)]

use nrfl_core::{Batch, LANES};

use super::{LaneMethod, LaneRhs, LaneState, ScalarStart, error_scale, lincomb};
use crate::ode::dop853::{
    A21, A31, A32, A41, A43, A51, A53, A54, A61, A64, A65, A71, A74, A75, A76, A81, A84, A85, A86, A87, A91, A94, A95, A96, A97, A98, A101,
    A104, A105, A106, A107, A108, A109, A111, A114, A115, A116, A117, A118, A119, A121, A124, A125, A126, A127, A128, A129, A1110, A1210,
    A1211, B1, B6, B7, B8, B9, B10, B11, B12, BHH1, BHH2, BHH3, Dop853, ER1, ER6, ER7, ER8, ER9, ER10, ER11, ER12,
};
use crate::ode::{AdaptiveConfig, Stats};
use crate::run::MAX_INPUTS;

/// The stages k1..k13 of every lane (k13 = f at the attempt's end point).
pub(super) struct Dop853Lanes {
    k: [Vec<Batch>; 13],
}

impl LaneMethod for Dop853Lanes {
    const ERR_PREV_INIT: f64 = crate::ode::dop853::ERR_PREV_INIT;
    type Scalar = Dop853;

    fn new(n: usize) -> Self {
        Dop853Lanes { k: std::array::from_fn(|_| vec![Batch::splat(0.0); n]) }
    }

    /// As `make_stepper` without output sampling: lazy dense stages.
    fn scalar(n: usize, ac: AdaptiveConfig) -> Dop853 {
        let mut s = Dop853::new(n, ac);
        s.set_eager_dense(false);
        s
    }

    fn scalar_stats(s: &mut Dop853) -> &mut Stats {
        &mut s.stats
    }

    fn scalar_start(s: &Dop853) -> ScalarStart<'_> {
        ScalarStart { t: s.t, t_prev: s.t_prev, h: s.h, err_prev: s.err_prev, stats: s.stats, x: &s.x, k1: &s.k1 }
    }

    fn k1(&mut self) -> &mut [Batch] {
        &mut self.k[0]
    }

    /// As `Dop853::attempt` (11 rhs calls) followed by the FSAL evaluation
    /// `k13 = f(t_new, x_new)` that `Dop853::step` makes (and counts) only
    /// when the error is acceptable, a non-finite k13 turning the attempt into
    /// a rejection. Here k13 is evaluated in every lane (the lanes run
    /// together) and counted and checked only where the scalar step does.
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
        lincomb(y, x, h, [(A41, &k[0]), (A43, &k[2])]);
        f.eval(y, &mut k[3], u);
        lincomb(y, x, h, [(A51, &k[0]), (A53, &k[2]), (A54, &k[3])]);
        f.eval(y, &mut k[4], u);
        lincomb(y, x, h, [(A61, &k[0]), (A64, &k[3]), (A65, &k[4])]);
        f.eval(y, &mut k[5], u);
        lincomb(y, x, h, [(A71, &k[0]), (A74, &k[3]), (A75, &k[4]), (A76, &k[5])]);
        f.eval(y, &mut k[6], u);
        lincomb(y, x, h, [(A81, &k[0]), (A84, &k[3]), (A85, &k[4]), (A86, &k[5]), (A87, &k[6])]);
        f.eval(y, &mut k[7], u);
        lincomb(y, x, h, [(A91, &k[0]), (A94, &k[3]), (A95, &k[4]), (A96, &k[5]), (A97, &k[6]), (A98, &k[7])]);
        f.eval(y, &mut k[8], u);
        lincomb(y, x, h, [(A101, &k[0]), (A104, &k[3]), (A105, &k[4]), (A106, &k[5]), (A107, &k[6]), (A108, &k[7]), (A109, &k[8])]);
        f.eval(y, &mut k[9], u);
        lincomb(
            y,
            x,
            h,
            [(A111, &k[0]), (A114, &k[3]), (A115, &k[4]), (A116, &k[5]), (A117, &k[6]), (A118, &k[7]), (A119, &k[8]), (A1110, &k[9])],
        );
        f.eval(y, &mut k[10], u);
        lincomb(
            y,
            x,
            h,
            [
                (A121, &k[0]),
                (A124, &k[3]),
                (A125, &k[4]),
                (A126, &k[5]),
                (A127, &k[6]),
                (A128, &k[7]),
                (A129, &k[8]),
                (A1210, &k[9]),
                (A1211, &k[10]),
            ],
        );
        f.eval(y, &mut k[11], u);

        let (rtol, atol) = (ac.rtol, ac.atol);
        let (mut sum5, mut sum3) = (Batch::splat(0.0), Batch::splat(0.0));
        let mut finite = [true; LANES];
        let x = &x[..n];
        let xn = &mut x_new[..n];
        for i in 0..n {
            // The scalar association (dop853.f's); `k * B` is `B * k` exactly.
            let bk =
                k[0][i] * B1 + k[5][i] * B6 + k[6][i] * B7 + k[7][i] * B8 + k[8][i] * B9 + k[9][i] * B10 + k[10][i] * B11 + k[11][i] * B12;
            xn[i] = x[i] + h * bk;
            let sk = error_scale(x[i], xn[i], atol, rtol, &mut finite);
            let e3 = bk - k[0][i] * BHH1 - k[8][i] * BHH2 - k[11][i] * BHH3;
            let e5 = k[0][i] * ER1
                + k[5][i] * ER6
                + k[6][i] * ER7
                + k[7][i] * ER8
                + k[8][i] * ER9
                + k[9][i] * ER10
                + k[10][i] * ER11
                + k[11][i] * ER12;
            let (q3, q5) = (e3 / sk, e5 / sk);
            sum3 += q3 * q3;
            sum5 += q5 * q5;
        }
        // k13 = f(t_new, x_new): the next step's k1 where the attempt is accepted.
        f.eval(x_new, &mut k[12], u);

        let mut err = [0.0; LANES];
        let mut n_rhs = [11; LANES];
        for l in 0..LANES {
            let (s5, s3) = (sum5.0[l], sum3.0[l]);
            let mut deno = s5 + 0.01 * s3;
            if deno <= 0.0 {
                deno = 1.0;
            }
            let e = h.0[l].abs() * s5 * (1.0 / (n.max(1) as f64 * deno)).sqrt();
            err[l] = if finite[l] && e.is_finite() { e } else { f64::INFINITY };
            if err[l] <= 1.0 {
                n_rhs[l] += 1;
                if !k[12][..n].iter().all(|v| v.0[l].is_finite()) {
                    err[l] = f64::INFINITY;
                }
            }
        }
        (err, n_rhs)
    }

    #[inline(always)]
    fn exponent(beta: f64) -> f64 {
        0.125 - 0.2 * beta
    }

    #[inline(always)]
    fn accept_factor(ac: &AdaptiveConfig, err: f64, err_prev: f64, exponent: f64) -> f64 {
        ac.safety * err.powf(-exponent) * err_prev.powf(ac.beta)
    }

    fn fsal(&mut self) -> (&mut [Batch], &mut [Batch]) {
        let (k1, k13) = self.k.split_at_mut(12);
        (&mut k1[0], &mut k13[0])
    }

    fn load(&self, s: &mut Dop853, l: usize, st: &LaneState, x: &[Batch], x_prev: &[Batch]) {
        s.t = st.t;
        s.t_prev = st.t_prev;
        s.h_done = st.h_done;
        s.stats = st.stats;
        // k14..k16 are not there: `prepare_dense` computes them.
        s.dense_ready = false;
        let k = &self.k;
        for j in 0..s.dim {
            s.x[j] = x[j].0[l];
            s.x_prev[j] = x_prev[j].0[l];
            s.k1[j] = k[0][j].0[l];
            s.k6[j] = k[5][j].0[l];
            s.k7[j] = k[6][j].0[l];
            s.k8[j] = k[7][j].0[l];
            s.k9[j] = k[8][j].0[l];
            s.k10[j] = k[9][j].0[l];
            s.k11[j] = k[10][j].0[l];
            s.k12[j] = k[11][j].0[l];
            s.k13[j] = k[12][j].0[l];
        }
    }
}
