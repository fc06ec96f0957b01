/*
 * ab_fixed_point_newton.c -- see ab_fixed_point_newton.h. A faithful port of
 * allocators/fixed_point_variants.py (newton_full, _setup, _stop, _grad, _cost_ws, _done) and
 * allocators/linalg.py (form_hf_ws, cost_packed, chol_solve_subset, all_finite): the same
 * operations in the same order, so the double build rounds exactly as the numba kernel does
 * (compile without floating-point contraction: -ffp-contract=off).
 */
#include "ab_fixed_point_newton.h"

#include <math.h>

#define N AB_N
#define M AB_M
#define R(x) ((ab_real)(x)) /* a literal in the build's precision */

#ifdef AB_FLOAT
#define AB_SQRT sqrtf
#define AB_TINY 1e-30f /* _setup's cost floor 1e-300 underflows in float; chosen */
#else
#define AB_SQRT sqrt
#define AB_TINY 1e-300 /* _setup: max(1e-12 * j0, 1e-300) */
#endif

/* flops of one _cost_ws call (the kernel's fixed count, whatever the weights' structure) */
#define COST_FLOPS (2LL * M * N + 2LL * M * M + 3LL * N * N + 2)

static ab_real ab_clip(ab_real x, ab_real lo, ab_real hi)
{
    /* min(max(x, lo), hi) as numba evaluates it */
    ab_real t = x > lo ? x : lo;
    return t < hi ? t : hi;
}

static ab_real ab_min(ab_real a, ab_real b) { return b < a ? b : a; }
static ab_real ab_max(ab_real a, ab_real b) { return b > a ? b : a; }
static ab_real ab_abs(ab_real a) { return a < 0 ? -a : a; }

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

/* linalg.cost_packed's x(j): at 0 evaluate at u, 1 at clip(ud), 2 at 0 */
static ab_real cost_x(const ab_problem *p, const ab_real *u, int at, int j)
{
    if (at == 1)
        return ab_clip(p->ud[j], p->lb[j], p->ub[j]);
    if (at == 2)
        return R(0.0);
    return u[j];
}

/* linalg.cost_packed's r(i) = (B x - v)_i */
static ab_real cost_r(const ab_problem *p, const ab_real *u, int at, int i)
{
    ab_real t = -p->v[i];
    int j;
    for (j = 0; j < N; j++)
        t += p->B[i * N + j] * cost_x(p, u, at, j);
    return t;
}

/* linalg.cost_packed: Eq 91 (generalised) in the residual form (no cancellation) */
static ab_real cost(const ab_problem *p, int wv_diag, int wu_diag, const ab_real *u, int at)
{
    ab_real s = R(0.0);
    int i, k;
    if (wv_diag) {
        for (i = 0; i < M; i++) {
            ab_real ri = cost_r(p, u, at, i);
            s += p->Wv[i * M + i] * ri * ri;
        }
    } else {
        for (i = 0; i < M; i++) {
            ab_real ri = cost_r(p, u, at, i);
            for (k = 0; k < M; k++)
                s += ri * p->Wv[i * M + k] * cost_r(p, u, at, k);
        }
    }
    if (wu_diag) {
        for (i = 0; i < N; i++) {
            ab_real e = cost_x(p, u, at, i) - p->ud[i];
            s += p->Wu[i * N + i] * e * e;
        }
    } else {
        for (i = 0; i < N; i++) {
            ab_real ei = cost_x(p, u, at, i) - p->ud[i];
            for (k = 0; k < N; k++)
                s += ei * p->Wu[i * N + k] * (cost_x(p, u, at, k) - p->ud[k]);
        }
    }
    return R(0.5) * s;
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

/* fixed_point_variants._grad: g = H u - f */
static long long grad(ab_real H[N][N], const ab_real f[N], const ab_real u[N], ab_real g[N])
{
    int i, j;
    for (i = 0; i < N; i++) {
        ab_real t = -f[i];
        for (j = 0; j < N; j++)
            t += H[i][j] * u[j];
        g[i] = t;
    }
    return 2LL * N * N;
}

/* the problem-wide constants of _setup and _stop */
typedef struct {
    ab_real H[N][N], f[N];
    ab_real L, mu, floor, c0, tol;
    int wv_diag, wu_diag;
} fpn_work;

/* fixed_point_variants._stop: the guaranteed-gap stop test at u; writes x = clip(u - g/L).
 * Returns 1 stop, 0 go on, -1 a zero divisor (where numba raises ZeroDivisionError). */
static int stop_test(const ab_problem *p, fpn_work *w, const ab_real u[N], ab_real g[N],
                     ab_real x[N], long long *flops)
{
    long long fl = grad(w->H, w->f, u, g);
    ab_real s = R(0.0), bound, q = R(0.0), j;
    int i, k;
    if (w->L == 0 || R(2.0) * w->mu == 0)
        return -1;
    for (i = 0; i < N; i++) {
        ab_real d;
        x[i] = ab_clip(u[i] - g[i] / w->L, p->lb[i], p->ub[i]);
        d = w->L * (u[i] - x[i]);
        s += d * d;
    }
    fl += 6 * N;
    bound = s / (R(2.0) * w->mu);
    for (i = 0; i < N; i++) {
        ab_real t = R(0.5) * w->H[i][i] * x[i] - w->f[i];
        for (k = i + 1; k < N; k++)
            t += w->H[i][k] * x[k];
        q += t * x[i];
    }
    fl += N * N + 3 * N + 4;
    if (bound > w->tol * ab_max(q + w->c0 - bound, w->floor) * R(1.0 + 1e-6)) {
        *flops += fl;
        return 0;
    }
    j = cost(p, w->wv_diag, w->wu_diag, x, 0);
    fl += COST_FLOPS + 3;
    *flops += fl;
    return bound <= w->tol * ab_max(j - bound, w->floor);
}

/* fixed_point_variants._setup: H, f, L (>= lambda_max), mu (<= lambda_min), the cost floor */
static long long setup(const ab_problem *p, fpn_work *w, ab_real mu)
{
    long long fl = form_hf(p, w->wv_diag, w->wu_diag, w->H, w->f);
    ab_real fro = R(0.0), row = R(0.0), g_lo = R(0.0), j0;
    int i, j;
    for (i = 0; i < N; i++) {
        ab_real r = R(0.0), off = R(0.0);
        for (j = 0; j < N; j++) {
            fro += w->H[i][j] * w->H[i][j];
            r += ab_abs(w->H[i][j]);
            if (j != i)
                off += ab_abs(w->H[i][j]);
        }
        row = ab_max(row, r);
        g_lo = i == 0 ? w->H[i][i] - off : ab_min(g_lo, w->H[i][i] - off); /* min(inf, .) */
    }
    w->L = ab_min(AB_SQRT(fro), row); /* both bound lambda_max from above */
    fl += 5LL * N * N + 1;
    if (mu < R(0.0)) { /* diagonal Wu: its least diagonal entry */
        mu = p->Wu[0];
        for (i = 1; i < N; i++)
            mu = ab_min(mu, p->Wu[i * N + i]);
    }
    w->mu = ab_max(mu, g_lo);
    j0 = cost(p, w->wv_diag, w->wu_diag, p->ud, 1); /* at clip(ud) */
    /* c0 = J(u) - (1/2 u'Hu - f'u) = J(0) = 1/2 v'Wv v + 1/2 ud'Wu ud */
    w->c0 = cost(p, w->wv_diag, w->wu_diag, p->ud, 2);
    fl += 2 * (COST_FLOPS);
    w->floor = ab_max(R(1e-12) * j0, AB_TINY);
    return fl;
}

static int done(const ab_real u[N], int code) /* fixed_point_variants._done */
{
    int i;
    for (i = 0; i < N; i++) /* linalg.all_finite */
        if (!ab_isfinite(u[i]))
            return AB_FPN_FAILED;
    return code;
}

/* fixed_point_variants.newton_full: projected Newton on the free set from the warm start u */
static int newton_full(const ab_problem *p, int wv_diag, int wu_diag, ab_real u[N], ab_real mu,
                       ab_real tol, int max_iter, int *iters, long long *flops)
{
    fpn_work w;
    ab_real g[N], x[N], pstep[N], trial[N], rhs[N], sol[N], Lc[N][N];
    int idx[N];
    long long fl;
    int i, a, k, bt, zero_div = 0;
    w.wv_diag = wv_diag;
    w.wu_diag = wu_diag;
    w.tol = tol;
    fl = setup(p, &w, mu);
    for (i = 0; i < N; i++)
        u[i] = ab_clip(u[i], p->lb[i], p->ub[i]);
    for (i = 0; i < N; i++)
        if (w.H[i][i] == 0) { /* numba raises ZeroDivisionError at -g[i] / H[i, i] */
            zero_div = 1;
            break;
        }
    for (k = 0; k < max_iter; k++) {
        int nf = 0, accepted = 0, stop;
        ab_real j0, alpha;
        stop = stop_test(p, &w, u, g, x, &fl);
        if (stop < 0 || (!stop && zero_div)) {
            *iters = k;
            *flops = fl;
            return AB_FPN_ZERO_DIVISOR;
        }
        if (stop) {
            for (i = 0; i < N; i++)
                u[i] = x[i];
            *iters = k;
            *flops = fl;
            return done(u, AB_FPN_OPTIMAL);
        }
        /* binding set (Bertsekas): within eps of a bound with the gradient outward */
        for (i = 0; i < N; i++) {
            ab_real eps = R(1e-3) * (p->ub[i] - p->lb[i]); /* Bertsekas' eps0, per component */
            int binding = (u[i] <= p->lb[i] + eps && g[i] > 0) || (u[i] >= p->ub[i] - eps && g[i] < 0);
            pstep[i] = -g[i] / w.H[i][i]; /* binding: a diagonally scaled gradient step */
            if (!binding) {
                idx[nf] = i;
                rhs[nf] = -g[i];
                nf++;
            }
        }
        if (nf == 0) { /* everything held: the projected gradient step */
            for (i = 0; i < N; i++)
                u[i] = x[i];
            continue;
        }
        if (!chol_solve(w.H, rhs, idx, nf, Lc, sol, &fl)) {
            *iters = k + 1;
            *flops = fl;
            return AB_FPN_FAILED;
        }
        for (a = 0; a < nf; a++)
            pstep[idx[a]] = sol[a];
        /* Armijo along the projection arc: J(u(a)) <= J(u) + 1e-4 g'(u(a) - u) */
        j0 = cost(p, wv_diag, wu_diag, u, 0);
        fl += COST_FLOPS;
        alpha = R(1.0);
        for (bt = 0; bt < 20; bt++) {
            ab_real dec = R(0.0), jt;
            for (i = 0; i < N; i++) {
                trial[i] = ab_clip(u[i] + alpha * pstep[i], p->lb[i], p->ub[i]);
                dec += g[i] * (trial[i] - u[i]);
            }
            jt = cost(p, wv_diag, wu_diag, trial, 0);
            fl += COST_FLOPS + 6 * N;
            if (jt <= j0 + R(1e-4) * dec) {
                accepted = 1;
                break;
            }
            alpha *= R(0.5);
        }
        for (i = 0; i < N; i++) /* no Armijo point: the projected gradient step (descends) */
            u[i] = accepted ? trial[i] : x[i];
    }
    *iters = max_iter;
    *flops = fl;
    return done(u, AB_FPN_MAX_ITER);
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

void ab_fpn_init(ab_fpn_state *s, const ab_problem *p)
{
    int i;
    for (i = 0; i < N; i++)
        s->u[i] = p->ud[i];
}

int ab_fpn_solve(const ab_problem *p, ab_fpn_state *s, ab_real mu_wu, ab_real tol, int max_iter,
                 ab_fpn_info *info)
{
    int wu_diag = is_diagonal(p->Wu, N), it = 0, st, i, j;
    long long fl = 0;
    if (max_iter < 1)
        max_iter = 1;
    if (mu_wu < 0 && !wu_diag) { /* Gershgorin: min_i Wu_ii - sum_j!=i |Wu_ij| */
        for (i = 0; i < N; i++) {
            ab_real t = p->Wu[i * N + i];
            for (j = 0; j < N; j++)
                if (j != i)
                    t -= ab_abs(p->Wu[i * N + j]);
            mu_wu = i == 0 ? t : ab_min(mu_wu, t);
        }
        if (mu_wu < 0) /* keep the kernel's branch "mu < 0: read the diagonal" off */
            mu_wu = R(0.0);
    }
    st = newton_full(p, is_diagonal(p->Wv, M), wu_diag, s->u, mu_wu, tol, max_iter, &it, &fl);
    if (info) {
        info->iterations = it;
        info->flops = fl;
    }
    return st;
}

int ab_fpn_solve_packed(const double *data, double *u, double mu_wu, double tol, int max_iter,
                        long long *info2)
{
    ab_problem p;
    ab_real us[N];
    const double *d;
    long long fl = 0;
    int i, st, it = 0;
    if ((int)data[0] != M || (int)data[1] != N)
        return AB_FPN_BAD_SIZE;
    if (max_iter < 1)
        max_iter = 1;
    d = data + 4; /* layout.HEADER */
    for (i = 0; i < M * N; i++) p.B[i] = (ab_real)*d++;
    for (i = 0; i < M; i++) p.v[i] = (ab_real)*d++;
    for (i = 0; i < M * M; i++) p.Wv[i] = (ab_real)*d++;
    for (i = 0; i < N * N; i++) p.Wu[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.ud[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.lb[i] = (ab_real)*d++;
    for (i = 0; i < N; i++) p.ub[i] = (ab_real)*d++;
    for (i = 0; i < N; i++)
        us[i] = (ab_real)u[i];
    st = newton_full(&p, data[2] != 0.0, data[3] != 0.0, us, (ab_real)mu_wu, (ab_real)tol,
                     max_iter, &it, &fl);
    for (i = 0; i < N; i++) {
        u[i] = (double)us[i];
#ifdef AB_FLOAT
        { /* back in double: inside the double box (the float bounds are rounded copies) */
            double lo = data[4 + M * N + M + M * M + N * N + N + i];
            double hi = data[4 + M * N + M + M * M + N * N + 2 * N + i];
            if (u[i] == u[i])
                u[i] = u[i] < lo ? lo : (u[i] > hi ? hi : u[i]);
        }
#endif
    }
    info2[0] = it;
    info2[1] = fl;
    return st;
}

int ab_fpn_config(int *m, int *n)
{
    *m = M;
    *n = N;
    return (int)sizeof(ab_real);
}
