/*
 * Pure-C timing of ab_fixed_point_newton (benchmarks/c_speed.py builds and runs it).
 * usage: bench_fixed_point_newton PROBLEMS.bin U_OUT.bin REPEAT
 * PROBLEMS.bin: int32 count, int32 cold (1: ab_init before every solve; 0: warm-started along
 * the sequence, as in a closed loop), then count packed problems (allocators/layout.py, float64).
 * Prints "ns_per_solve <best mean over REPEAT passes> <median pass> iters_mean <x>" and writes
 * the answers of the last pass (float64) to U_OUT.bin.
 */
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "ab_fixed_point_newton.h"

#ifdef AB_FLOAT
#define TOL 1e-5f /* AB_FPN_TOL (1e-7) is below float rounding of the cost */
#else
#define TOL AB_FPN_TOL
#endif

#define PACKED (4 + AB_M * AB_N + AB_M + AB_M * AB_M + AB_N * AB_N + 3 * AB_N)
#define MAX_PROBLEMS 100000

static ab_problem probs[MAX_PROBLEMS];
static double uout[MAX_PROBLEMS][AB_N];
static double passes[1000];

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
    FILE *fp;
    int count, cold, repeat, r, t, i;
    double d[PACKED], best = 1e300;
    long long iters = 0;
    ab_fpn_state s;
    ab_fpn_info info;
    if (argc != 4)
        return 2;
    repeat = atoi(argv[3]);
    if (repeat < 1 || repeat > 1000)
        return 2;
    fp = fopen(argv[1], "rb");
    if (!fp || fread(&count, 4, 1, fp) != 1 || fread(&cold, 4, 1, fp) != 1 || count < 1 ||
        count > MAX_PROBLEMS)
        return 3;
    for (t = 0; t < count; t++) {
        const double *q = d + 4;
        if (fread(d, sizeof(double), PACKED, fp) != PACKED || (int)d[0] != AB_M || (int)d[1] != AB_N)
            return 4;
        for (i = 0; i < AB_M * AB_N; i++) probs[t].B[i] = (ab_real)*q++;
        for (i = 0; i < AB_M; i++) probs[t].v[i] = (ab_real)*q++;
        for (i = 0; i < AB_M * AB_M; i++) probs[t].Wv[i] = (ab_real)*q++;
        for (i = 0; i < AB_N * AB_N; i++) probs[t].Wu[i] = (ab_real)*q++;
        for (i = 0; i < AB_N; i++) probs[t].ud[i] = (ab_real)*q++;
        for (i = 0; i < AB_N; i++) probs[t].lb[i] = (ab_real)*q++;
        for (i = 0; i < AB_N; i++) probs[t].ub[i] = (ab_real)*q++;
    }
    fclose(fp);
    for (r = 0; r < repeat; r++) {
        double t0, dt;
        iters = 0;
        ab_fpn_init(&s, &probs[0]);
        t0 = now_ns();
        for (t = 0; t < count; t++) {
            if (cold)
                ab_fpn_init(&s, &probs[t]);
            if (ab_fpn_solve(&probs[t], &s, -1, TOL, AB_FPN_MAX_ITERATIONS, &info) > AB_FPN_MAX_ITER)
                ab_fpn_init(&s, &probs[t]);
            iters += info.iterations;
            for (i = 0; i < AB_N; i++)
                uout[t][i] = (double)s.u[i];
        }
        dt = (now_ns() - t0) / count;
        passes[r] = dt;
        if (dt < best)
            best = dt;
    }
    qsort(passes, (size_t)repeat, sizeof(double), cmp);
    fp = fopen(argv[2], "wb");
    if (!fp || fwrite(uout, sizeof(double) * AB_N, (size_t)count, fp) != (size_t)count)
        return 5;
    fclose(fp);
    printf("ns_per_solve %.2f %.2f iters_mean %.3f\n", best, passes[repeat / 2], (double)iters / count);
    return 0;
}
