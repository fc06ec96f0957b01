/*
 * Pure-C timing of cvxpygen-generated code (QOCOGEN or OSQP) for the allocation problem in the
 * DPP form min 1/2|Bs u - vs|^2 + 1/2|ws.u - cs|^2, lb <= u <= ub (benchmarks/c_speed.py
 * writes this file over the generated cpg_example.c and builds it with the generated CMake).
 * Compile with -DCPG_OSQP for OSQP (string status), -DCPG_OSQP_EPS=1e-8 for its tight variant.
 * usage: cpg_example PARAMS.bin U_OUT.bin REPEAT
 * PARAMS.bin: int32 count, int32 m, int32 n, then per problem Bs (column-major), vs, ws, cs,
 * lb, ub as float64. Timed per solve: the parameter updates and cpg_solve. Prints
 * "ns_per_solve <best pass> <median pass> ok <solves with a solved status in the last pass>"
 * and writes per problem u and the solved flag (float64) to U_OUT.bin.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cpg_solve.h"
#include "cpg_workspace.h"

#ifdef CPG_OSQP
#define SOLVED() (strcmp(CPG_Result.info->status, "solved") == 0)
#else
#define SOLVED() (CPG_Result.info->status == 1) /* QOCO_SOLVED */
#endif

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return 1e9 * (double)t.tv_sec + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

int main(int argc, char **argv)
{
    int hdr[3], count, m, n, per, repeat, r, t, i, ok = 0;
    double *par, *uout, passes[1000], best = 1e300;
    FILE *fp;
    if (argc != 4)
        return 2;
    repeat = atoi(argv[3]);
    if (repeat < 1 || repeat > 1000)
        return 2;
    fp = fopen(argv[1], "rb");
    if (!fp || fread(hdr, 4, 3, fp) != 3)
        return 3;
    count = hdr[0];
    m = hdr[1];
    n = hdr[2];
    per = m * n + m + 4 * n;
    par = malloc(sizeof(double) * (size_t)per * (size_t)count); /* benchmark harness only */
    uout = malloc(sizeof(double) * (size_t)(n + 1) * (size_t)count); /* u, then solved (0/1) */
    if (!par || !uout || fread(par, sizeof(double), (size_t)per * count, fp) != (size_t)per * count)
        return 4;
    fclose(fp);
    cpg_set_solver_default_settings(); /* without it the generated solver returns zeros */
#ifdef CPG_OSQP_EPS
    cpg_set_solver_eps_abs(CPG_OSQP_EPS); /* OSQP at a tight tolerance (default 1e-3) */
    cpg_set_solver_eps_rel(CPG_OSQP_EPS);
    cpg_set_solver_max_iter(100000);
#endif
    for (r = 0; r < repeat; r++) {
        double t0 = now_ns(), dt;
        ok = 0;
        for (t = 0; t < count; t++) {
            const double *q = par + (size_t)per * t;
            for (i = 0; i < m * n; i++) cpg_update_Bs(i, *q++);
            for (i = 0; i < m; i++) cpg_update_vs(i, *q++);
            for (i = 0; i < n; i++) cpg_update_ws(i, *q++);
            for (i = 0; i < n; i++) cpg_update_cs(i, *q++);
            for (i = 0; i < n; i++) cpg_update_lb(i, *q++);
            for (i = 0; i < n; i++) cpg_update_ub(i, *q++);
            cpg_solve();
            ok += SOLVED();
            for (i = 0; i < n; i++)
                uout[(size_t)(n + 1) * t + i] = CPG_Result.prim->u[i];
            uout[(size_t)(n + 1) * t + n] = SOLVED();
        }
        dt = (now_ns() - t0) / count;
        passes[r] = dt;
        if (dt < best)
            best = dt;
    }
    qsort(passes, (size_t)repeat, sizeof(double), cmp);
    fp = fopen(argv[2], "wb");
    if (!fp || fwrite(uout, sizeof(double), (size_t)(n + 1) * count, fp) != (size_t)(n + 1) * count)
        return 5;
    fclose(fp);
    printf("ns_per_solve %.2f %.2f ok %d\n", best, passes[repeat / 2], ok);
    return 0;
}
