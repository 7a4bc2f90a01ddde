/* C reference of nrfl's sweep benchmark (scenarios/bench-chained.toml): the second-order
 * chained system (16) under the discontinuous linearizing feedback (25) of
 * S. S. Ge, Z. Sun, T. H. Lee and M. W. Spong, "Feedback linearization and stabilization
 * of second-order non-holonomic chained systems", integrated by the DOPRI5 of dopri5.h.
 *
 * Closed loop: with s = x5^(1/3) (u1 = s, (17)) the coordinates (18) are
 *   z = [x1, x2, s, x6/(3 s^2), x3/(3 s) - 2 x6^2/(9 s^5),
 *        x4/(3 s) - 5 x3 x6/(9 s^4) + 10 x6^3/(27 s^8)],
 * z6' = alpha + u2/(3 s) with
 *   alpha = -5/9 x3^2/s^3 + 50/27 x3 x6^2/s^7 - 2/3 x4 x6/s^4 - 80/81 x6^4/s^11
 * (the paper prints x5^3 for s^7 in the second term; nrfl's docs/errata.md, E001-3), and
 * v = -K z (24) with u2 = 3 s (v - alpha) gives the linear closed loop (25).
 * The expression order below is nrfl's (crates/controllers/src/linearizing/chained.rs,
 * `fused` and `control`), so every right-hand side has the same bits.
 *
 * Row layout for bench_main.h: 6 states, then the gains k1..k6 of (24).
 * Build: gcc -O2 -ffp-contract=off -o chained chained.c -lm
 * (-DLIBM_CBRT uses the C library's cbrt instead of fdlibm's: the last bits of s differ
 * from nrfl's, and the trajectories then agree only to the integration tolerance.)
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* The real cube root of fdlibm's s_cbrt.c (Sun Microsystems; the version musl carries),
 * which nrfl uses (nrfl_core::scalar::fast_cbrt): a bit-level estimate to 5 bits, a
 * polynomial to 23 bits, rounding to 21 bits, one Newton step to 53 bits (< 0.667 ulp). */
static inline double fdlibm_cbrt(double x) {
    const uint32_t B1 = 715094163, B2 = 696219795; /* exponent biases: (1023 - 1023/3 - 0.0331) 2^20, ... - 54/3 */
    const double P0 = 1.87595182427177009643, P1 = -1.88497979543377169875, P2 = 1.621429720105354466140,
                 P3 = -0.758397934778766047437, P4 = 0.145996192886612446982;
    uint64_t ui;
    memcpy(&ui, &x, 8);
    uint32_t hx = (uint32_t)(ui >> 32) & 0x7fffffff;
    if (hx >= 0x7ff00000) return x + x; /* NaN, inf */
    if (hx < 0x00100000) {              /* zero or subnormal: scale by 2^54 first */
        double xs = x * 0x1p54;
        memcpy(&ui, &xs, 8);
        hx = (uint32_t)(ui >> 32) & 0x7fffffff;
        if (hx == 0) return x;
        hx = hx / 3 + B2;
    } else {
        hx = hx / 3 + B1;
    }
    ui &= (uint64_t)1 << 63;
    ui |= (uint64_t)hx << 32;
    double t;
    memcpy(&t, &ui, 8);
    double r = (t * t) * (t / x);
    t *= (P0 + r * (P1 + r * P2)) + ((r * r) * r) * (P3 + r * P4);
    memcpy(&ui, &t, 8);
    ui = (ui + 0x80000000u) & 0xffffffffc0000000ull;
    memcpy(&t, &ui, 8);
    double s = t * t;
    r = x / s;
    double w = t + t;
    r = (r - t) / (w + r);
    return t + t * r;
}

#ifdef LIBM_CBRT
#define CBRT cbrt
#else
#define CBRT fdlibm_cbrt
#endif

/* (16) under (25): dx = [x2, u1, x4, u2, x6, x3 u1], u = [s, 3 s (v - alpha)]. */
static inline void chained_rhs(const double *x, const double *k, double *dx, double *u) {
    const double s = CBRT(x[4]);
    const double ic = 1.0 / s, ic2 = ic * ic, ic3 = ic2 * ic, ic4 = ic2 * ic2, ic7 = ic4 * ic3;
    const double x3 = x[2], x4 = x[3], x6 = x[5], x6s = x6 * x6;
    const double z[6] = {
        x[0],
        x[1],
        s,
        x6 * ic2 * (1.0 / 3.0),
        x3 * ic * (1.0 / 3.0) - x6s * ic4 * ic * (2.0 / 9.0),
        x4 * ic * (1.0 / 3.0) - x3 * x6 * ic4 * (5.0 / 9.0) + x6s * x6 * ic4 * ic4 * (10.0 / 27.0),
    };
    const double alpha = -(x3 * x3 * ic3 * (5.0 / 9.0)) + x3 * x6s * ic7 * (50.0 / 27.0)
                         - x4 * x6 * ic4 * (2.0 / 3.0) - x6s * x6s * ic7 * ic4 * (80.0 / 81.0);
    double v = 0.0; /* v = -K z (24), summed as nrfl does */
    for (int i = 0; i < 6; i++) v -= z[i] * k[i];
    u[0] = s;
    u[1] = (v - alpha) * s * 3.0;
    dx[0] = x[1];
    dx[1] = u[0];
    dx[2] = x[3];
    dx[3] = u[1];
    dx[4] = x[5];
    dx[5] = x3 * u[0];
}

#define D5_DIM 6
#define D5_NU 2
#define D5_RHS(x, p, dx, u) chained_rhs((x), (const double *)(p), (dx), (u))
#include "dopri5.h"

#define BENCH_NPAR 6
#define BENCH_PARAMS(row) ((row) + 6)
#include "bench_main.h"
