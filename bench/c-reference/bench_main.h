/* The command-line driver shared by the C references: reads starts, integrates each with
 * d5_integrate (dopri5.h), times it, writes the per-trajectory results.
 *
 * The includer defines D5_DIM, D5_NU, D5_RHS (see dopri5.h), and
 *   BENCH_NPAR          parameters per start that follow the D5_DIM state entries
 *   BENCH_PARAMS(row)   a pointer to the parameter block of an input row, passed to D5_RHS
 *                       as p (row: D5_DIM states, then BENCH_NPAR parameters)
 *
 * Usage (all files raw little-endian doubles, row after row):
 *   PROG sweep IN.bin N T_END RTOL ATOL MAX_STEPS DOMAIN_LIMIT REPS OUT.bin
 *       integrates every row of IN REPS times (the results are identical each time) and
 *       writes, per row: the final state (D5_DIM), max |u|, rhs calls, status, t_final
 *   PROG eval IN.bin N OUT.bin
 *       writes, per row, the right-hand side (D5_DIM) and the inputs (D5_NU) at its state
 *   PROG rhs IN.bin N PASSES REPS
 *       times PASSES sweeps of single right-hand-side calls over the N rows' states
 * Each prints one JSON line on stdout.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define BENCH_W (D5_DIM + BENCH_NPAR)

static double wall_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static double cpu_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static double *read_rows(const char *path, long n) {
    double *a = malloc(sizeof(double) * BENCH_W * (size_t)n);
    FILE *f = fopen(path, "rb");
    if (!a || !f || fread(a, sizeof(double), (size_t)(BENCH_W * n), f) != (size_t)(BENCH_W * n)) {
        fprintf(stderr, "error: cannot read %ld rows of %d doubles from %s\n", n, BENCH_W, path);
        exit(1);
    }
    fclose(f);
    return a;
}

static void print_list(const char *key, const double *v, int n, const char *end) {
    printf("\"%s\": [", key);
    for (int i = 0; i < n; i++) printf("%s%.9g", i ? ", " : "", v[i]);
    printf("]%s", end);
}

int main(int argc, char **argv) {
    if (argc >= 11 && !strcmp(argv[1], "sweep")) {
        long n = atol(argv[3]);
        d5_config cfg = {atof(argv[4]), atof(argv[5]), atof(argv[6]), atol(argv[7]), atof(argv[8])};
        int reps = atoi(argv[9]);
        if (reps < 1 || reps > 64 || n < 1) { fprintf(stderr, "error: need N >= 1 and 1 <= REPS <= 64\n"); return 2; }
        double *in = read_rows(argv[2], n);
        const int w_out = D5_DIM + 4;
        double *out = malloc(sizeof(double) * w_out * (size_t)n);
        double wall[64], cpu[64];
        long total_rhs = 0;
        for (int r = 0; r < reps; r++) {
            total_rhs = 0;
            double w0 = wall_now(), c0 = cpu_now();
            for (long j = 0; j < n; j++) {
                d5_result res;
                double *o = out + w_out * j;
                d5_integrate(in + BENCH_W * j, BENCH_PARAMS(in + BENCH_W * j), &cfg, o, &res);
                o[D5_DIM] = res.max_abs_input;
                o[D5_DIM + 1] = (double)res.n_rhs;
                o[D5_DIM + 2] = (double)res.status;
                o[D5_DIM + 3] = res.t;
                total_rhs += res.n_rhs;
            }
            wall[r] = wall_now() - w0;
            cpu[r] = cpu_now() - c0;
        }
        FILE *f = fopen(argv[10], "wb");
        if (!f || fwrite(out, sizeof(double), (size_t)(w_out * n), f) != (size_t)(w_out * n)) {
            fprintf(stderr, "error: cannot write %s\n", argv[10]);
            return 1;
        }
        fclose(f);
        printf("{\"n\": %ld, \"rhs_total\": %ld, ", n, total_rhs);
        print_list("wall_s", wall, reps, ", ");
        print_list("cpu_s", cpu, reps, "}\n");
        return 0;
    }
    if (argc >= 5 && !strcmp(argv[1], "eval")) {
        long n = atol(argv[3]);
        if (n < 1) { fprintf(stderr, "error: need N >= 1\n"); return 2; }
        double *in = read_rows(argv[2], n);
        FILE *f = fopen(argv[4], "wb");
        if (!f) { fprintf(stderr, "error: cannot write %s\n", argv[4]); return 1; }
        for (long j = 0; j < n; j++) {
            double o[D5_DIM + D5_NU];
            D5_RHS(in + BENCH_W * j, BENCH_PARAMS(in + BENCH_W * j), o, o + D5_DIM);
            fwrite(o, sizeof(double), D5_DIM + D5_NU, f);
        }
        fclose(f);
        printf("{\"n\": %ld}\n", n);
        return 0;
    }
    if (argc >= 6 && !strcmp(argv[1], "rhs")) {
        long n = atol(argv[3]);
        int passes = atoi(argv[4]), reps = atoi(argv[5]);
        if (reps < 1 || reps > 64 || n < 1 || passes < 1) { fprintf(stderr, "error: need N, PASSES >= 1, 1 <= REPS <= 64\n"); return 2; }
        double *in = read_rows(argv[2], n);
        double ns[64], cns[64], dx[D5_DIM], u[D5_NU], check = 0.0;
        for (int r = 0; r < reps; r++) {
            double w0 = wall_now(), c0 = cpu_now();
            for (int k = 0; k < passes; k++)
                for (long j = 0; j < n; j++) {
                    D5_RHS(in + BENCH_W * j, BENCH_PARAMS(in + BENCH_W * j), dx, u);
                    /* consume every output so no evaluation can be dropped */
                    for (int i = 0; i < D5_DIM; i++) check += dx[i];
                }
            ns[r] = (wall_now() - w0) / ((double)passes * (double)n) * 1e9;
            cns[r] = (cpu_now() - c0) / ((double)passes * (double)n) * 1e9;
        }
        printf("{\"evaluations_per_rep\": %ld, \"checksum\": %.17g, ", (long)passes * n, check);
        print_list("ns_per_rhs", ns, reps, ", ");
        print_list("cpu_ns_per_rhs", cns, reps, "}\n");
        return 0;
    }
    fprintf(stderr, "usage: %s sweep IN.bin N T_END RTOL ATOL MAX_STEPS DOMAIN_LIMIT REPS OUT.bin\n"
                    "       %s eval IN.bin N OUT.bin\n"
                    "       %s rhs IN.bin N PASSES REPS\n", argv[0], argv[0], argv[0]);
    return 2;
}
