/*
 * ab_active_set.c -- see ab_active_set.h. A faithful port of allocators/active_set.py
 * (active_set_ws, active_set_packed) and allocators/linalg.py (form_hf_ws, reduced_rhs,
 * chol_solve_subset, all_finite): the same operations in the same order, so the double
 * build rounds exactly as the numba kernel does (compile without floating-point
 * contraction: -ffp-contract=off, which ISO C mode -std=c99 implies for gcc).
 */
#include "ab_active_set.h"

#include <math.h>

#define N AB_N
#define M AB_M

#ifdef AB_FLOAT
#define AB_SQRT sqrtf
/* single precision: the double build's relative tolerances (1e-12, 1e-11) are below float
 * rounding; chosen: 1e-6 and 1e-5 of the box width (about 8 and 80 float epsilons) */
#define AB_FEAS_RTOL 1e-6f
#define AB_MULT_RTOL 1e-5f
#define AB_TINY 1e-30f
#else
#define AB_SQRT sqrt
#define AB_FEAS_RTOL 1e-12 /* active_set_ws: tol = 1e-12 * width */
#define AB_MULT_RTOL 1e-11 /* active_set_ws: worst_val = -1e-11 * width */
#define AB_TINY 1e-300
#endif

static ab_real ab_clip(ab_real x, ab_real lo, ab_real hi)
{
    /* min(max(x, lo), hi) as numba evaluates it */
    ab_real t = x > lo ? x : lo;
    return t < hi ? t : hi;
}

static int ab_isfinite(ab_real x)
{
    return x == x && x - x == x - x; /* false for NaN and +-inf, no C99 isfinite needed */
}

/* linalg.form_hf_ws: H = B'WvB + Wu, f = B'Wv v + Wu ud, exploiting diagonal weights */
static long long form_hf(const ab_problem *p, int wv_diag, int wu_diag,
                         ab_real H[N][N], ab_real f[N])
{
    ab_real WB[M * N];
    ab_real Wvv[M];
    long long fl = 0;
    int i, j, k;
    if (wv_diag) {
        for (i = 0; i < M; i++) {
            ab_real w = p->Wv[i * M + i];
            for (j = 0; j < N; j++)
                WB[i * N + j] = w * p->B[i * N + j];
        }
        fl += M * N;
    } else {
        for (i = 0; i < M; i++)
            for (j = 0; j < N; j++) {
                ab_real s = p->Wv[i * M] * p->B[j];
                for (k = 1; k < M; k++)
                    s += p->Wv[i * M + k] * p->B[k * N + j];
                WB[i * N + j] = s;
            }
        fl += (long long)M * N * (2 * M - 1);
    }
    for (i = 0; i < N; i++)
        for (j = 0; j < N; j++) {
            ab_real s = p->B[i] * WB[j];
            for (k = 1; k < M; k++)
                s += p->B[k * N + i] * WB[k * N + j];
            H[i][j] = s;
        }
    fl += (long long)N * N * (2 * M - 1);
    if (wu_diag) {
        for (i = 0; i < N; i++)
            H[i][i] += p->Wu[i * N + i];
        fl += N;
    } else {
        for (i = 0; i < N; i++)
            for (j = 0; j < N; j++)
                H[i][j] += p->Wu[i * N + j];
        fl += N * N;
    }
    if (wv_diag) {
        for (i = 0; i < M; i++)
            Wvv[i] = p->Wv[i * M + i] * p->v[i];
        fl += M;
    } else {
        for (i = 0; i < M; i++) {
            ab_real s = p->Wv[i * M] * p->v[0];
            for (k = 1; k < M; k++)
                s += p->Wv[i * M + k] * p->v[k];
            Wvv[i] = s;
        }
        fl += M * (2 * M - 1);
    }
    for (i = 0; i < N; i++) {
        ab_real s = p->B[i] * Wvv[0];
        for (k = 1; k < M; k++)
            s += p->B[k * N + i] * Wvv[k];
        f[i] = s;
    }
    fl += N * (2 * M - 1);
    if (wu_diag) {
        for (i = 0; i < N; i++)
            f[i] += p->Wu[i * N + i] * p->ud[i];
        fl += 2 * N;
    } else {
        for (i = 0; i < N; i++) {
            ab_real s = p->Wu[i * N] * p->ud[0];
            for (k = 1; k < N; k++)
                s += p->Wu[i * N + k] * p->ud[k];
            f[i] += s;
        }
        fl += N * (2 * N - 1) + N;
    }
    return fl;
}

/* linalg.chol_solve_subset: H[idx,idx] x = rhs by Cholesky; 0 on a non-positive pivot */
static int chol_solve(ab_real H[N][N], const ab_real rhs[N], const int idx[N], int k,
                      ab_real L[N][N], ab_real x[N], long long *fl)
{
    int i, j, q;
    for (j = 0; j < k; j++) {
        ab_real s = H[idx[j]][idx[j]];
        ab_real d;
        for (q = 0; q < j; q++)
            s -= L[j][q] * L[j][q];
        *fl += 2 * j;
        if (s <= 0)
            return 0;
        d = AB_SQRT(s);
        *fl += 1;
        L[j][j] = d;
        for (i = j + 1; i < k; i++) {
            ab_real t = H[idx[i]][idx[j]];
            for (q = 0; q < j; q++)
                t -= L[i][q] * L[j][q];
            L[i][j] = t / d;
        }
        *fl += (long long)(k - 1 - j) * (2 * j + 1);
    }
    for (i = 0; i < k; i++) { /* forward: L y = rhs */
        ab_real t = rhs[i];
        for (q = 0; q < i; q++)
            t -= L[i][q] * x[q];
        x[i] = t / L[i][i];
        *fl += 2 * i + 1;
    }
    for (i = k - 1; i >= 0; i--) { /* back: L' x = y */
        ab_real t = x[i];
        for (q = i + 1; q < k; q++)
            t -= L[q][i] * x[q];
        x[i] = t / L[i][i];
        *fl += 2 * (k - 1 - i) + 1;
    }
    return 1;
}

/* active_set.active_set_ws: the primal active-set iterations from the warm start (u, W) */
static int active_set_core(ab_real H[N][N], const ab_real f[N], const ab_real lb[N],
                           const ab_real ub[N], ab_real u[N], int W[N], int max_iter,
                           int *iters, long long *flops)
{
    ab_real rhs[N], x[N], L[N][N];
    int idx[N];
    long long fl = 0;
    ab_real width = 0, tol;
    int i, j, a, it;
    for (i = 0; i < N; i++) {
        ab_real w;
        if (lb[i] == ub[i])
            W[i] = -1;
        if (W[i] == -1)
            u[i] = lb[i];
        else if (W[i] == 1)
            u[i] = ub[i];
        else
            u[i] = ab_clip(u[i], lb[i], ub[i]);
        w = ub[i] - lb[i];
        if (w > width)
            width = w;
    }
    tol = AB_FEAS_RTOL * (width > AB_TINY ? width : AB_TINY);
    for (it = 1; it <= max_iter; it++) {
        int k = 0, feasible = 1, block = -1, side = 0, worst = -1;
        ab_real alpha = 1, worst_val;
        for (i = 0; i < N; i++)
            if (W[i] == 0)
                idx[k++] = i;
        if (k > 0) {
            for (a = 0; a < k; a++) { /* linalg.reduced_rhs */
                ab_real t;
                i = idx[a];
                t = f[i];
                for (j = 0; j < N; j++)
                    if (W[j] != 0) {
                        t -= H[i][j] * u[j];
                        fl += 2;
                    }
                rhs[a] = t;
            }
            if (!chol_solve(H, rhs, idx, k, L, x, &fl)) {
                *iters = it;
                *flops = fl;
                return AB_PIVOT;
            }
            for (a = 0; a < k; a++) {
                i = idx[a];
                if (x[a] < lb[i] - tol || x[a] > ub[i] + tol)
                    feasible = 0;
            }
            if (!feasible) {
                for (a = 0; a < k; a++) {
                    ab_real pa, s;
                    i = idx[a];
                    pa = x[a] - u[i];
                    fl += 1;
                    if (pa < 0 && x[a] < lb[i] - tol) {
                        s = (lb[i] - u[i]) / pa;
                        fl += 2;
                        if (s < alpha) {
                            alpha = s;
                            block = i;
                            side = -1;
                        }
                    } else if (pa > 0 && x[a] > ub[i] + tol) {
                        s = (ub[i] - u[i]) / pa;
                        fl += 2;
                        if (s < alpha) {
                            alpha = s;
                            block = i;
                            side = 1;
                        }
                    }
                }
                if (alpha < 0)
                    alpha = 0;
                for (a = 0; a < k; a++) {
                    i = idx[a];
                    u[i] = u[i] + alpha * (x[a] - u[i]);
                    fl += 3;
                    u[i] = ab_clip(u[i], lb[i], ub[i]);
                }
                if (block < 0) /* numba's W[-1]: the last entry (only if rounding gave s = 1) */
                    block = N - 1;
                W[block] = side;
                u[block] = side == -1 ? lb[block] : ub[block];
                continue;
            }
            for (a = 0; a < k; a++) {
                i = idx[a];
                u[i] = ab_clip(x[a], lb[i], ub[i]);
            }
        }
        /* feasible face minimiser: check the multipliers of the fixed variables */
        worst_val = -AB_MULT_RTOL * (width > AB_TINY ? width : AB_TINY);
        for (i = 0; i < N; i++) {
            if (W[i] != 0 && lb[i] < ub[i]) {
                ab_real g = -f[i], lam;
                for (j = 0; j < N; j++)
                    g += H[i][j] * u[j];
                fl += 2 * N + 1;
                lam = W[i] == -1 ? g / H[i][i] : -g / H[i][i];
                fl += 1;
                if (lam < worst_val) {
                    worst_val = lam;
                    worst = i;
                }
            }
        }
        if (worst < 0) {
            *iters = it;
            *flops = fl;
            return AB_OPTIMAL;
        }
        W[worst] = 0;
    }
    *iters = max_iter;
    *flops = fl;
    return AB_MAX_ITER;
}

static int is_diagonal(const ab_real *A, int k)
{
    int i, j;
    for (i = 0; i < k; i++)
        for (j = i + 1; j < k; j++)
            if (A[i * k + j] != 0 || A[j * k + i] != 0)
                return 0;
    return 1;
}

static int solve_flags(const ab_problem *p, ab_state *s, int max_iter, int wv_diag,
                       int wu_diag, ab_info *info)
{
    ab_real H[N][N], f[N];
    long long fl, fl2 = 0;
    int st, it = 0, i;
    if (max_iter < 1)
        max_iter = 1;
    fl = form_hf(p, wv_diag, wu_diag, H, f);
    st = active_set_core(H, f, p->lb, p->ub, s->u, s->W, max_iter, &it, &fl2);
    for (i = 0; i < N; i++) /* linalg.all_finite */
        if (!ab_isfinite(s->u[i]))
            st = AB_NONFINITE;
    if (info) {
        info->iterations = it;
        info->flops = fl + fl2;
    }
    return st;
}

void ab_init(ab_state *s, const ab_problem *p)
{
    int i;
    for (i = 0; i < N; i++) {
        s->u[i] = p->ud[i];
        s->W[i] = 0;
    }
}

int ab_solve(const ab_problem *p, ab_state *s, int max_iter, ab_info *info)
{
    return solve_flags(p, s, max_iter, is_diagonal(p->Wv, M), is_diagonal(p->Wu, N), info);
}

int ab_solve_packed(const double *data, double *u, int *W, int max_iter, long long *info2)
{
    ab_problem p;
    ab_state s;
    ab_info info;
    const double *d;
    int i, st;
    if ((int)data[0] != M || (int)data[1] != N)
        return AB_BAD_SIZE;
    d = data + 4; /* layout.HEADER */
    for (i = 0; i < M * N; i++) p.B[i] = (ab_real)*d++;
    for (i = 0; i < M; i++) p.v[i] = (ab_real)*d++;
    for (i = 0; i < M * M; i++) p.Wv[i] = (ab_real)*d++;
    for (i = 0; i < N * N; i++) p.Wu[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.ud[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.lb[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.ub[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) {
        s.u[i] = (ab_real)u[i];
        s.W[i] = W[i];
    }
    st = solve_flags(&p, &s, max_iter, data[2] != 0.0, data[3] != 0.0, &info);
    for (i = 0; i < N; i++) {
        double lo = data[4 + M * N + M + M * M + N * N + N + i], hi = data[4 + M * N + M + M * M + N * N + 2 * N + i];
        W[i] = s.W[i];
        u[i] = (double)s.u[i];
#ifdef AB_FLOAT
        /* back in double: a fixed variable sits exactly on its double bound, a free one
         * inside the double box (the float bounds are rounded copies) */
        if (s.W[i] == -1)
            u[i] = lo;
        else if (s.W[i] == 1)
            u[i] = hi;
        else if (u[i] == u[i])
            u[i] = u[i] < lo ? lo : (u[i] > hi ? hi : u[i]);
#else
        (void)lo;
        (void)hi;
#endif
    }
    info2[0] = info.iterations;
    info2[1] = info.flops;
    return st;
}

int ab_config(int *m, int *n)
{
    *m = M;
    *n = N;
    return (int)sizeof(ab_real);
}
