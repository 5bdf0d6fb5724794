/* Plain C port of the direct-kinematics solve of hexapod_kinematics.dk_compiled (the benchmark's
 * "practical limit" row). Same algorithm, step for step: IK and residual, quasi-Newton step with
 * a stored 6x6 LU (partial pivoting) of Merlet's J^-1, exponential-map update R <- exp(w^) R,
 * divergence/singularity/iteration guards, factorisation at the result (assembly-mode sign, next
 * call's Jacobian), optional Kantorovich radius, polar re-orthonormalisation at commit.
 *
 * Built by bench/bench_dk.py with the system compiler: cc -O2 -shared -fPIC (no -ffast-math, so
 * the arithmetic is IEEE like numba's). Timed in C around each solve (clock_gettime).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

enum { CONVERGED = 0, ITERATION_LIMIT = 1, DIVERGED = 2, SINGULAR_JACOBIAN = 3, OUTSIDE_LIMITS = 4 };
enum { ERR_SIZE = -1, ERR_NONFINITE = -2, ERR_NONPOSITIVE = -3 };

/* Parameter order: the P_* block of dk_compiled (P_TOL .. P_GROWTH). */
enum {
    PR_TOL, PR_MAX_IT, PR_NEWTON, PR_REFRESH, PR_RATIO, PR_MAX_RES, PR_MAX_TRANS, PR_MAX_ROT,
    PR_PIVOT_TOL, PR_CHECK_LIMITS, PR_CERTIFY, PR_GROWTH, PR_COUNT
};

typedef struct {
    double a[6][3], b[6][3], bnorm[6], lmin[6], lmax[6], margin[6];
    double prm[PR_COUNT];
    double est_p[3], est_R[3][3]; /* last good estimate */
    double lu[6][6], uinv[6]; /* LU factors and 1 / U_kk */
    int piv[6];
    int lu_valid, lu_age;
    /* work */
    double p[3], R[3][3], n[6][3], arm[6][3], rho[6], err[6];
    /* output */
    double out_p[3], out_R[3][3];
    int out_iter, out_sign;
    double out_res, out_radius;
} dk_ctx;

int dk_ctx_size(void) { return (int)sizeof(dk_ctx); }

void dk_init(dk_ctx *c, const double *a, const double *b, const double *lmin, const double *lmax,
             const double *margin, const double *prm, const double *est_p, const double *est_R)
{
    memset(c, 0, sizeof(*c));
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 3; j++) {
            c->a[i][j] = a[3 * i + j];
            c->b[i][j] = b[3 * i + j];
        }
        c->bnorm[i] = sqrt(c->b[i][0] * c->b[i][0] + c->b[i][1] * c->b[i][1] + c->b[i][2] * c->b[i][2]);
        c->lmin[i] = lmin[i];
        c->lmax[i] = lmax[i];
        c->margin[i] = margin[i];
    }
    for (int k = 0; k < PR_COUNT; k++) c->prm[k] = prm[k];
    for (int j = 0; j < 3; j++) {
        c->est_p[j] = est_p[j];
        for (int m = 0; m < 3; m++) c->est_R[j][m] = est_R[3 * j + m];
    }
    c->lu_valid = 0;
    c->lu_age = 0;
}

static double evaluate(dk_ctx *c, const double *rho_m)
{
    double res = 0.0, total = 0.0;
    for (int i = 0; i < 6; i++) {
        const double *bi = c->b[i];
        double ax = c->R[0][0] * bi[0] + c->R[0][1] * bi[1] + c->R[0][2] * bi[2];
        double ay = c->R[1][0] * bi[0] + c->R[1][1] * bi[1] + c->R[1][2] * bi[2];
        double az = c->R[2][0] * bi[0] + c->R[2][1] * bi[1] + c->R[2][2] * bi[2];
        double lx = c->p[0] + ax - c->a[i][0];
        double ly = c->p[1] + ay - c->a[i][1];
        double lz = c->p[2] + az - c->a[i][2];
        double r = sqrt(lx * lx + ly * ly + lz * lz);
        double inv = 1.0 / r;
        c->arm[i][0] = ax; c->arm[i][1] = ay; c->arm[i][2] = az;
        c->n[i][0] = lx * inv; c->n[i][1] = ly * inv; c->n[i][2] = lz * inv;
        c->rho[i] = r;
        double e = rho_m[i] - r;
        c->err[i] = e;
        total += e;
        double ae = fabs(e);
        if (ae > res) res = ae;
    }
    if (!isfinite(total)) return INFINITY;
    return res;
}

/* J^-1 rows [n_i, CB_i x n_i] (Merlet eq. 5.30), LU in place; sign(det) or 0 if singular. */
static int factor(dk_ctx *c)
{
    double (*A)[6] = c->lu;
    for (int i = 0; i < 6; i++) {
        const double *n = c->n[i], *cb = c->arm[i];
        A[i][0] = n[0]; A[i][1] = n[1]; A[i][2] = n[2];
        A[i][3] = cb[1] * n[2] - cb[2] * n[1];
        A[i][4] = cb[2] * n[0] - cb[0] * n[2];
        A[i][5] = cb[0] * n[1] - cb[1] * n[0];
    }
    int sign = 1;
    double umax = 0.0, umin = INFINITY;
    for (int k = 0; k < 6; k++) {
        int p = k;
        double amax = fabs(A[k][k]);
        for (int i = k + 1; i < 6; i++) {
            double v = fabs(A[i][k]);
            if (v > amax) { amax = v; p = i; }
        }
        c->piv[k] = p;
        if (amax == 0.0 || !isfinite(amax)) return 0;
        if (p != k) {
            sign = -sign;
            for (int j = 0; j < 6; j++) { double t = A[k][j]; A[k][j] = A[p][j]; A[p][j] = t; }
        }
        double ukk = A[k][k];
        if (ukk < 0.0) sign = -sign;
        if (amax > umax) umax = amax;
        if (amax < umin) umin = amax;
        double inv = 1.0 / ukk;
        c->uinv[k] = inv;
        for (int i = k + 1; i < 6; i++) {
            double lik = A[i][k] * inv;
            A[i][k] = lik;
            for (int j = k + 1; j < 6; j++) A[i][j] -= lik * A[k][j];
        }
    }
    if (umin <= c->prm[PR_PIVOT_TOL] * umax) return 0;
    return sign;
}

static void lu_solve(const dk_ctx *c, double *x)
{
    for (int k = 0; k < 6; k++) {
        int p = c->piv[k];
        if (p != k) { double t = x[k]; x[k] = x[p]; x[p] = t; }
    }
    for (int i = 1; i < 6; i++) {
        double s = x[i];
        for (int j = 0; j < i; j++) s -= c->lu[i][j] * x[j];
        x[i] = s;
    }
    for (int i = 5; i >= 0; i--) {
        double s = x[i];
        for (int j = i + 1; j < 6; j++) s -= c->lu[i][j] * x[j];
        x[i] = s * c->uinv[i];
    }
}

static void apply_step(dk_ctx *c, const double *d)
{
    c->p[0] += d[0]; c->p[1] += d[1]; c->p[2] += d[2];
    double wx = d[3], wy = d[4], wz = d[5];
    double t2 = wx * wx + wy * wy + wz * wz, a, b;
    if (t2 < 1e-16) { a = 1.0 - t2 / 6.0; b = 0.5 - t2 / 24.0; }
    else { double t = sqrt(t2); a = sin(t) / t; b = (1.0 - cos(t)) / t2; }
    double e00 = 1.0 + b * (wx * wx - t2), e11 = 1.0 + b * (wy * wy - t2), e22 = 1.0 + b * (wz * wz - t2);
    double e01 = -a * wz + b * wx * wy, e10 = a * wz + b * wx * wy;
    double e02 = a * wy + b * wx * wz, e20 = -a * wy + b * wx * wz;
    double e12 = -a * wx + b * wy * wz, e21 = a * wx + b * wy * wz;
    for (int j = 0; j < 3; j++) {
        double r0 = c->R[0][j], r1 = c->R[1][j], r2 = c->R[2][j];
        c->R[0][j] = e00 * r0 + e01 * r1 + e02 * r2;
        c->R[1][j] = e10 * r0 + e11 * r1 + e12 * r2;
        c->R[2][j] = e20 * r0 + e21 * r1 + e22 * r2;
    }
}

static double second_derivative_bound(const dk_ctx *c, double H)
{
    const double s = sqrt(3.0) * H, ex = exp(s), row_p = 0.5 * (1.0 + sqrt(3.0));
    double C = 0.0;
    for (int i = 0; i < 6; i++) {
        double rb = c->bnorm[i], g = rb * ex, rmin = c->rho[i] - s * (1.0 + rb);
        if (rmin <= 0.0) return INFINITY;
        double rq = (row_p + 3.0 * g) / rmin;
        double rw = 3.0 * g / rmin + 3.0 * g + 3.0 * g * g / rmin;
        if (rq > C) C = rq;
        if (rw > C) C = rw;
    }
    return C;
}

/* INV = U^-1 L^-1, so that (J^-1)^-1 = INV P (P the row interchanges). */
static void inverse_times_permutation(const dk_ctx *c, double inv[6][6])
{
    double linv[6][6];
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 6; j++) linv[i][j] = i == j ? 1.0 : 0.0;
        for (int j = 0; j < i; j++) {
            double s = -c->lu[i][j];
            for (int k = j + 1; k < i; k++) s -= c->lu[i][k] * linv[k][j];
            linv[i][j] = s;
        }
    }
    for (int i = 5; i >= 0; i--)
        for (int j = 0; j < 6; j++) {
            double s = linv[i][j];
            for (int k = i + 1; k < 6; k++) s -= c->lu[i][k] * inv[k][j];
            inv[i][j] = s * c->uinv[i];
        }
}

static double certify(const dk_ctx *c)
{
    double inv[6][6], x[6];
    inverse_times_permutation(c, inv);
    double A0 = 0.0, B0 = 0.0;
    for (int i = 0; i < 6; i++) {
        double r = 0.0;
        for (int j = 0; j < 6; j++) r += fabs(inv[i][j]);
        if (r > A0) A0 = r;
    }
    for (int i = 0; i < 6; i++) x[i] = c->err[i];
    for (int k = 0; k < 6; k++) {
        int p = c->piv[k];
        if (p != k) { double t = x[k]; x[k] = x[p]; x[p] = t; }
    }
    for (int i = 0; i < 6; i++) {
        double r = 0.0;
        for (int j = 0; j < 6; j++) r += inv[i][j] * x[j];
        if (fabs(r) > B0) B0 = fabs(r);
    }
    double gamma = 6.0 * second_derivative_bound(c, 0.0), h = A0 * gamma * B0, t_star, beta_star;
    if (!(h <= 0.5)) return NAN;
    t_star = 2.0 * B0 / (1.0 + sqrt(1.0 - 2.0 * h));
    if (!(A0 * gamma * t_star < 1.0)) return NAN;
    double H = 2.0 * t_star + (1.0 - A0 * gamma * t_star) / (2.0 * A0 * gamma);
    gamma = 6.0 * second_derivative_bound(c, H);
    h = A0 * gamma * B0;
    if (!(h <= 0.5)) return NAN;
    double root = sqrt(1.0 - 2.0 * h);
    t_star = 2.0 * B0 / (1.0 + root);
    double t_2star = (1.0 + root) / (A0 * gamma);
    if (!(A0 * gamma * t_star < 1.0)) return NAN;
    beta_star = A0 / (1.0 - A0 * gamma * t_star);
    double r_conv = fmin(1.0 / (2.0 * beta_star * gamma), H - t_star);
    double radius = fmin(fmin(r_conv - t_star, t_2star), H);
    if (!(radius >= t_star && radius > 0.0)) return NAN;
    return radius;
}

static void write_output(dk_ctx *c, const double *p, double (*R)[3], int it, double res, int sign, double radius)
{
    memcpy(c->out_p, p, sizeof(c->out_p));
    memcpy(c->out_R, R, sizeof(c->out_R));
    c->out_iter = it; c->out_res = res; c->out_sign = sign; c->out_radius = radius;
}

static void commit(dk_ctx *c)
{
    double N[3][3];
    memcpy(c->est_p, c->p, sizeof(c->est_p));
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int m = 0; m < 3; m++) s += c->R[m][i] * c->R[m][j];
            N[i][j] = (i == j ? 1.5 : 0.0) - 0.5 * s;
        }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int m = 0; m < 3; m++) s += c->R[i][m] * N[m][j];
            c->est_R[i][j] = s;
        }
}

int dk_solve(dk_ctx *c, const double *rho_m)
{
    for (int i = 0; i < 6; i++) {
        if (!isfinite(rho_m[i])) return ERR_NONFINITE;
        if (rho_m[i] <= 0.0) return ERR_NONPOSITIVE;
    }
    memcpy(c->p, c->est_p, sizeof(c->p));
    memcpy(c->R, c->est_R, sizeof(c->R));
    if (c->prm[PR_CHECK_LIMITS] != 0.0)
        for (int i = 0; i < 6; i++)
            if (rho_m[i] < c->lmin[i] - c->margin[i] || rho_m[i] > c->lmax[i] + c->margin[i]) {
                write_output(c, c->p, c->R, 0, NAN, 0, NAN);
                return OUTSIDE_LIMITS;
            }
    const int max_it = (int)c->prm[PR_MAX_IT], newton = c->prm[PR_NEWTON] != 0.0;
    const int refresh = (int)c->prm[PR_REFRESH], growth_limit = (int)c->prm[PR_GROWTH];
    const double ratio = c->prm[PR_RATIO];
    int k = 0, growth = 0, reason = CONVERGED;
    double prev = INFINITY, step[6];
    double res = evaluate(c, rho_m);
    for (;;) {
        if (!(res <= c->prm[PR_MAX_RES])) { reason = DIVERGED; break; }
        if (res <= c->prm[PR_TOL]) { reason = CONVERGED; break; }
        if (k >= max_it) { reason = ITERATION_LIMIT; break; }
        if (res > prev) {
            if (++growth >= growth_limit) { reason = DIVERGED; break; }
        } else {
            growth = 0;
        }
        if (newton || !c->lu_valid || c->lu_age >= refresh || (k > 0 && res > ratio * prev)) {
            if (factor(c) == 0) { c->lu_valid = 0; reason = SINGULAR_JACOBIAN; break; }
            c->lu_valid = 1;
            c->lu_age = 0;
        }
        memcpy(step, c->err, sizeof(step));
        lu_solve(c, step);
        c->lu_age++;
        double bt = fmax(fmax(fabs(step[0]), fabs(step[1])), fabs(step[2]));
        double br = fmax(fmax(fabs(step[3]), fabs(step[4])), fabs(step[5]));
        if (!(bt <= c->prm[PR_MAX_TRANS] && br <= c->prm[PR_MAX_ROT])) { reason = DIVERGED; break; }
        apply_step(c, step);
        prev = res;
        k++;
        res = evaluate(c, rho_m);
    }
    if (reason != CONVERGED) {
        c->lu_valid = 0;
        write_output(c, c->p, c->R, k, res, 0, NAN);
        return reason;
    }
    int sign = factor(c);
    double radius = NAN;
    if (sign == 0) {
        c->lu_valid = 0;
    } else {
        c->lu_valid = 1;
        c->lu_age = 0;
        if (c->prm[PR_CERTIFY] != 0.0) radius = certify(c);
    }
    commit(c);
    write_output(c, c->est_p, c->est_R, k, res, sign, radius);
    return CONVERGED;
}

uint64_t dk_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* Warm-started solves of a (count, 6) stream; each solve timed in C. iterations[k] is the
 * iteration count, or -1 - reason on failure; poses[k] = p (3), R (9). */
void dk_stream(dk_ctx *c, const double *rho, int count, int64_t *iterations, int64_t *ns, double *poses)
{
    for (int k = 0; k < count; k++) {
        uint64_t t0 = dk_now_ns();
        int code = dk_solve(c, rho + 6 * k);
        uint64_t t1 = dk_now_ns();
        ns[k] = (int64_t)(t1 - t0);
        iterations[k] = code == CONVERGED ? c->out_iter : -1 - code;
        memcpy(poses + 12 * k, c->out_p, 3 * sizeof(double));
        memcpy(poses + 12 * k + 3, c->out_R, 9 * sizeof(double));
    }
}

/* Cold starts: each solve from the given estimate with no stored factorisation. */
void dk_cold(dk_ctx *c, const double *rho, int count, const double *p0, const double *R0,
             int64_t *iterations, double *poses)
{
    for (int k = 0; k < count; k++) {
        memcpy(c->est_p, p0, sizeof(c->est_p));
        memcpy(c->est_R, R0, sizeof(c->est_R));
        c->lu_valid = 0;
        int code = dk_solve(c, rho + 6 * k);
        iterations[k] = code == CONVERGED ? c->out_iter : -1 - code;
        memcpy(poses + 12 * k, c->out_p, 3 * sizeof(double));
        memcpy(poses + 12 * k + 3, c->out_R, 9 * sizeof(double));
    }
}
