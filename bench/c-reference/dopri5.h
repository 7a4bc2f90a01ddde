/* A scalar Dormand-Prince 5(4) integrator (DOPRI5) with nrfl's step-size control.
 *
 * Method: J. R. Dormand and P. J. Prince, "A family of embedded Runge-Kutta formulae"
 * (1980), with the step control and initial-step heuristic of E. Hairer, S. P. Norsett
 * and G. Wanner, "Solving Ordinary Differential Equations I: Nonstiff Problems",
 * sections II.4-II.5, and their Fortran code dopri5.f.
 *
 * This is a benchmark reference, written to perform the same floating-point operations
 * in the same order as nrfl's crates/sim/src/ode/dopri5.rs and its `hairer_initial_step`
 * (ode/mod.rs), so that step counts and results agree with nrfl's rows:
 *   - initial step: Hairer's hinit with order 5, sums (not means) of squares;
 *   - error norm: RMS of e_i / (atol + rtol max(|x_i|, |x_new_i|)), accept iff err <= 1;
 *   - next step: h * clamp(0.9 err^(-1/5), 0.2, 10), no growth right after a rejection,
 *     no PI term (beta = 0);
 *   - the last step is stretched by up to 1 % to land on t_end, and a step shortened to
 *     hit t_end keeps the previous proposal if that was larger;
 *   - stage sums as x + h * (sum_j a_j k_j), accumulated from 0 left to right.
 * Compile without contraction of a*b+c into fused multiply-adds (-ffp-contract=off):
 * Rust never fuses, and a fused operation rounds differently.
 *
 * The includer defines, before including this file:
 *   D5_DIM           state dimension
 *   D5_NU            number of inputs
 *   D5_RHS(x, p, dx, u)  closed-loop right-hand side: writes dx[D5_DIM] and the inputs
 *                    u[D5_NU] at state x, for the parameter pointer p
 * Autonomous systems only (the closed loops benchmarked here are time-invariant).
 */
#ifndef NRFL_BENCH_DOPRI5_H
#define NRFL_BENCH_DOPRI5_H

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* Butcher tableau of Dormand-Prince 5(4) (the c_i are not needed: autonomous). */
#define D5_A21 (1.0 / 5.0)
#define D5_A31 (3.0 / 40.0)
#define D5_A32 (9.0 / 40.0)
#define D5_A41 (44.0 / 45.0)
#define D5_A42 (-56.0 / 15.0)
#define D5_A43 (32.0 / 9.0)
#define D5_A51 (19372.0 / 6561.0)
#define D5_A52 (-25360.0 / 2187.0)
#define D5_A53 (64448.0 / 6561.0)
#define D5_A54 (-212.0 / 729.0)
#define D5_A61 (9017.0 / 3168.0)
#define D5_A62 (-355.0 / 33.0)
#define D5_A63 (46732.0 / 5247.0)
#define D5_A64 (49.0 / 176.0)
#define D5_A65 (-5103.0 / 18656.0)
/* 5th-order weights (b_2 = 0; b = row 7 of A, which makes the method FSAL) */
#define D5_B1 (35.0 / 384.0)
#define D5_B3 (500.0 / 1113.0)
#define D5_B4 (125.0 / 192.0)
#define D5_B5 (-2187.0 / 6784.0)
#define D5_B6 (11.0 / 84.0)
/* error weights: 5th minus embedded 4th order */
#define D5_E1 (71.0 / 57600.0)
#define D5_E3 (-71.0 / 16695.0)
#define D5_E4 (71.0 / 1920.0)
#define D5_E5 (-17253.0 / 339200.0)
#define D5_E6 (22.0 / 525.0)
#define D5_E7 (-1.0 / 40.0)

/* Controller constants of nrfl's AdaptiveConfig::default(). */
#define D5_SAFETY 0.9
#define D5_FAC_MIN 0.2
#define D5_FAC_MAX 10.0
#define D5_H_MIN 1e-14

typedef struct {
    double t_end, rtol, atol;
    long max_steps;      /* step attempts (accepted + rejected), as nrfl's sim.max_steps */
    double domain_limit; /* stop when max |x_i| exceeds it at a step end (<= 0: off) */
} d5_config;

enum { D5_HORIZON = 0, D5_STEP_LIMIT = 1, D5_UNDERFLOW = 2, D5_NON_FINITE = 3, D5_LEFT_DOMAIN = 4 };

typedef struct {
    int status;           /* one of the D5_* codes above */
    double t;             /* where the run ended */
    long n_rhs;           /* every right-hand-side call, as nrfl's rhs_evals column */
    long n_accepted, n_rejected;
    double max_abs_input; /* max |u_i| at t0 and at every accepted step end, as nrfl's column */
} d5_result;

static inline double d5_max(double a, double b) { return fmax(a, b); }
static inline double d5_min(double a, double b) { return fmin(a, b); }

/* nrfl's step floor: max(h_min max(1, |t|), 4 eps |t|, smallest normal). */
static inline double d5_h_floor(double t) {
    double at = fabs(t);
    return d5_max(d5_max(D5_H_MIN * d5_max(at, 1.0), 4.0 * DBL_EPSILON * at), DBL_MIN);
}

static inline void d5_peak(double *peak, const double *u) {
    for (int i = 0; i < D5_NU; i++) *peak = d5_max(*peak, fabs(u[i]));
}

/* Integrates x' = f(x) from x0 at t = 0 to cfg->t_end; the final state goes to x. */
static void d5_integrate(const double *x0, const void *p, const d5_config *cfg, double *x, d5_result *res) {
    enum { N = D5_DIM };
    double k1[N], k2[N], k3[N], k4[N], k5[N], k6[N], k7[N], y[N], xn[N], u[D5_NU];
    const double rtol = cfg->rtol, atol = cfg->atol, t_end = cfg->t_end;
    long n_rhs = 0, attempts = 0, acc = 0, rej = 0;
    double peak = 0.0, t = 0.0, h;
    int status = D5_HORIZON;

    memcpy(x, x0, sizeof k1);
    D5_RHS(x, p, k1, u);
    n_rhs++;
    d5_peak(&peak, u);

    /* Hairer's initial step: an explicit Euler step with local error ~0.01 in the
       weighted norm, the second derivative estimated from one more evaluation. */
    {
        double dnf = 0.0, dny = 0.0, der2 = 0.0;
        for (int i = 0; i < N; i++) {
            double sk = atol + rtol * fabs(x[i]);
            dnf += (k1[i] / sk) * (k1[i] / sk);
            dny += (x[i] / sk) * (x[i] / sk);
        }
        h = (dnf <= 1e-10 || dny <= 1e-10) ? 1e-6 : sqrt(dny / dnf) * 0.01;
        for (int i = 0; i < N; i++) {
            double s = 0.0;
            s += 1.0 * k1[i];
            y[i] = x[i] + h * s;
        }
        D5_RHS(y, p, k2, u);
        n_rhs++;
        for (int i = 0; i < N; i++) {
            double d = (k2[i] - k1[i]) / (atol + rtol * fabs(x[i]));
            der2 += d * d;
        }
        der2 = sqrt(der2) / h;
        double der12 = d5_max(fabs(der2), sqrt(dnf));
        double h1 = der12 <= 1e-15 ? d5_max(h * 1e-3, 1e-6) : pow(0.01 / der12, 1.0 / 5.0);
        h = d5_min(100.0 * h, h1);
        if (!(h > 0.0 && isfinite(h))) h = 1e-6;
    }

    int last_nonfinite = 0;
    while (t < t_end) {
        int rejected = 0; /* within this accepted step: no growth right after a rejection */
        for (;;) {
            if (attempts >= cfg->max_steps) { status = D5_STEP_LIMIT; goto done; }
            if (isnan(h) || h < d5_h_floor(t)) { status = last_nonfinite ? D5_NON_FINITE : D5_UNDERFLOW; goto done; }
            int truncated = t + 1.01 * h >= t_end;
            double hh = truncated ? t_end - t : h;
            double t_new = truncated ? t_end : t + h;
            int i;
#define D5_STAGE(out, ...)                                              \
            for (i = 0; i < N; i++) {                                   \
                double s = 0.0;                                         \
                __VA_ARGS__;                                            \
                out[i] = x[i] + hh * s;                                 \
            }
            D5_STAGE(y, s += D5_A21 * k1[i]);
            D5_RHS(y, p, k2, u);
            D5_STAGE(y, s += D5_A31 * k1[i]; s += D5_A32 * k2[i]);
            D5_RHS(y, p, k3, u);
            D5_STAGE(y, s += D5_A41 * k1[i]; s += D5_A42 * k2[i]; s += D5_A43 * k3[i]);
            D5_RHS(y, p, k4, u);
            D5_STAGE(y, s += D5_A51 * k1[i]; s += D5_A52 * k2[i]; s += D5_A53 * k3[i]; s += D5_A54 * k4[i]);
            D5_RHS(y, p, k5, u);
            D5_STAGE(y, s += D5_A61 * k1[i]; s += D5_A62 * k2[i]; s += D5_A63 * k3[i]; s += D5_A64 * k4[i];
                     s += D5_A65 * k5[i]);
            D5_RHS(y, p, k6, u);
            D5_STAGE(xn, s += D5_B1 * k1[i]; s += D5_B3 * k3[i]; s += D5_B4 * k4[i]; s += D5_B5 * k5[i];
                     s += D5_B6 * k6[i]);
            D5_RHS(xn, p, k7, u); /* FSAL: f at the new point, and its inputs for the peak */
#undef D5_STAGE
            n_rhs += 6;
            attempts++;

            double sum = 0.0;
            int finite = 1;
            for (i = 0; i < N; i++) {
                double e = hh * (D5_E1 * k1[i] + D5_E3 * k3[i] + D5_E4 * k4[i] + D5_E5 * k5[i] + D5_E6 * k6[i]
                                 + D5_E7 * k7[i]);
                double sk = atol + rtol * d5_max(fabs(x[i]), fabs(xn[i]));
                sum += (e / sk) * (e / sk);
                finite &= isfinite(xn[i]) != 0;
            }
            double err = sqrt(sum / (double)N);
            if (!(finite && isfinite(err))) err = INFINITY;

            if (err <= 1.0) {
                double fac = D5_SAFETY * pow(err, -0.2); /* err = 0: +inf, clamped below */
                fac = d5_min(d5_max(fac, D5_FAC_MIN), D5_FAC_MAX);
                if (rejected) fac = d5_min(fac, 1.0);
                double h_next = hh * fac;
                if (truncated) h_next = d5_max(h_next, h);
                h = h_next;
                t = t_new;
                memcpy(x, xn, sizeof xn);
                memcpy(k1, k7, sizeof k7);
                acc++;
                d5_peak(&peak, u);
#ifdef D5_TRACE /* every accepted step on stderr: t, h, x, u (for comparing step sequences) */
                fprintf(stderr, "%.17g %.17g", t, hh);
                for (i = 0; i < N; i++) fprintf(stderr, " %.17g", x[i]);
                for (i = 0; i < D5_NU; i++) fprintf(stderr, " %.17g", u[i]);
                fprintf(stderr, "\n");
#endif
                break;
            }
            rej++;
            rejected = 1;
            last_nonfinite = !isfinite(err);
            h = isfinite(err) ? hh * d5_max(D5_SAFETY * pow(err, -0.2), D5_FAC_MIN) : hh * D5_FAC_MIN;
        }
        if (cfg->domain_limit > 0.0) {
            double m = 0.0;
            for (int i = 0; i < N; i++) m = d5_max(m, fabs(x[i]));
            if (!(m <= cfg->domain_limit)) { status = D5_LEFT_DOMAIN; break; }
        }
    }
done:
    res->status = status;
    res->t = t;
    res->n_rhs = n_rhs;
    res->n_accepted = acc;
    res->n_rejected = rej;
    res->max_abs_input = peak;
}

#endif
