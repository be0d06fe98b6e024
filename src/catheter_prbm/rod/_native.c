/* The rod reference's kernels in C (the state vector, the loads and the method are documented
 * in _native.py, which loads this file's library with ctypes). Built when the package is
 * installed, with strict IEEE arithmetic (no -ffast-math, no fused multiply-adds: the same bits
 * on every CPU and at every optimisation level).
 *
 * Arrays are C-contiguous float64 (int64 for indices), passed as pointers with their sizes.
 * Tangent matrices T are (18, ld) with nd <= ld columns in use. No global state: every call
 * works on its own stack frame (and heap blocks for multiple shooting), so threads may call
 * concurrently. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#define TG(i, d) T[(i) * ld + (d)]

typedef struct {
    const int64_t *load_index;
    const double *Fw, *Mw, *Fb, *Mb, *Db, *Bf, *fd, *binv, *cinv;
    int cosserat;
} problem_t;

static void rhs(const double *y, const double *T, int ld, int nd, const problem_t *p, double *dy,
                double *dT) {
    const double *binv = p->binv, *cinv = p->cinv, *fd = p->fd;
    double u0 = (y[3] * y[15] + y[6] * y[16] + y[9] * y[17]) * binv[0];
    double u1 = (y[4] * y[15] + y[7] * y[16] + y[10] * y[17]) * binv[1];
    double u2 = (y[5] * y[15] + y[8] * y[16] + y[11] * y[17]) * binv[2];
    double v0 = 0.0, v1 = 0.0, v2 = 1.0;
    if (p->cosserat) {
        v0 = (y[3] * y[12] + y[6] * y[13] + y[9] * y[14]) * cinv[0];
        v1 = (y[4] * y[12] + y[7] * y[13] + y[10] * y[14]) * cinv[1];
        v2 = 1.0 + (y[5] * y[12] + y[8] * y[13] + y[11] * y[14]) * cinv[2];
    }
    for (int i = 0; i < 3; i++) {
        double r0 = y[3 + 3 * i], r1 = y[4 + 3 * i], r2 = y[5 + 3 * i];
        dy[i] = r0 * v0 + r1 * v1 + r2 * v2;
        dy[3 + 3 * i] = r1 * u2 - r2 * u1;
        dy[4 + 3 * i] = r2 * u0 - r0 * u2;
        dy[5 + 3 * i] = r0 * u1 - r1 * u0;
    }
    dy[12] = -fd[0];
    dy[13] = -fd[1];
    dy[14] = -fd[2];
    dy[15] = -(dy[1] * y[14] - dy[2] * y[13]);
    dy[16] = -(dy[2] * y[12] - dy[0] * y[14]);
    dy[17] = -(dy[0] * y[13] - dy[1] * y[12]);
    for (int d = 0; d < nd; d++) {
        double du0 = (TG(3, d) * y[15] + TG(6, d) * y[16] + TG(9, d) * y[17] + y[3] * TG(15, d) +
                      y[6] * TG(16, d) + y[9] * TG(17, d)) *
                     binv[0];
        double du1 = (TG(4, d) * y[15] + TG(7, d) * y[16] + TG(10, d) * y[17] + y[4] * TG(15, d) +
                      y[7] * TG(16, d) + y[10] * TG(17, d)) *
                     binv[1];
        double du2 = (TG(5, d) * y[15] + TG(8, d) * y[16] + TG(11, d) * y[17] + y[5] * TG(15, d) +
                      y[8] * TG(16, d) + y[11] * TG(17, d)) *
                     binv[2];
        double dv0 = 0.0, dv1 = 0.0, dv2 = 0.0;
        if (p->cosserat) {
            dv0 = (TG(3, d) * y[12] + TG(6, d) * y[13] + TG(9, d) * y[14] + y[3] * TG(12, d) +
                   y[6] * TG(13, d) + y[9] * TG(14, d)) *
                  cinv[0];
            dv1 = (TG(4, d) * y[12] + TG(7, d) * y[13] + TG(10, d) * y[14] + y[4] * TG(12, d) +
                   y[7] * TG(13, d) + y[10] * TG(14, d)) *
                  cinv[1];
            dv2 = (TG(5, d) * y[12] + TG(8, d) * y[13] + TG(11, d) * y[14] + y[5] * TG(12, d) +
                   y[8] * TG(13, d) + y[11] * TG(14, d)) *
                  cinv[2];
        }
        for (int i = 0; i < 3; i++) {
            double r0 = y[3 + 3 * i], r1 = y[4 + 3 * i], r2 = y[5 + 3 * i];
            double t0 = TG(3 + 3 * i, d), t1 = TG(4 + 3 * i, d), t2 = TG(5 + 3 * i, d);
            dT[i * ld + d] = t0 * v0 + t1 * v1 + t2 * v2 + r0 * dv0 + r1 * dv1 + r2 * dv2;
            dT[(3 + 3 * i) * ld + d] = (t1 * u2 - t2 * u1) + (r1 * du2 - r2 * du1);
            dT[(4 + 3 * i) * ld + d] = (t2 * u0 - t0 * u2) + (r2 * du0 - r0 * du2);
            dT[(5 + 3 * i) * ld + d] = (t0 * u1 - t1 * u0) + (r0 * du1 - r1 * du0);
        }
        dT[12 * ld + d] = 0.0;
        dT[13 * ld + d] = 0.0;
        dT[14 * ld + d] = 0.0;
        double a0 = dT[0 * ld + d], a1 = dT[1 * ld + d], a2 = dT[2 * ld + d];
        dT[15 * ld + d] = -((a1 * y[14] - a2 * y[13]) + (dy[1] * TG(14, d) - dy[2] * TG(13, d)));
        dT[16 * ld + d] = -((a2 * y[12] - a0 * y[14]) + (dy[2] * TG(12, d) - dy[0] * TG(14, d)));
        dT[17 * ld + d] = -((a0 * y[13] - a1 * y[12]) + (dy[0] * TG(13, d) - dy[1] * TG(12, d)));
    }
}

/* One classical RK4 step of size h [m] (negative: towards the base), in place. The work
 * arrays are sized for ld <= 9 columns. */
static void rk4(double *y, double *T, int ld, int nd, double h, const problem_t *p) {
    double k[4][18], yt[18];
    double K[4][18 * 9], Tt[18 * 9];
    rhs(y, T, ld, nd, p, k[0], K[0]);
    double half = 0.5 * h;
    for (int i = 0; i < 18; i++) {
        yt[i] = y[i] + half * k[0][i];
        for (int d = 0; d < nd; d++) Tt[i * ld + d] = TG(i, d) + half * K[0][i * ld + d];
    }
    rhs(yt, Tt, ld, nd, p, k[1], K[1]);
    for (int i = 0; i < 18; i++) {
        yt[i] = y[i] + half * k[1][i];
        for (int d = 0; d < nd; d++) Tt[i * ld + d] = TG(i, d) + half * K[1][i * ld + d];
    }
    rhs(yt, Tt, ld, nd, p, k[2], K[2]);
    for (int i = 0; i < 18; i++) {
        yt[i] = y[i] + h * k[2][i];
        for (int d = 0; d < nd; d++) Tt[i * ld + d] = TG(i, d) + h * K[2][i * ld + d];
    }
    rhs(yt, Tt, ld, nd, p, k[3], K[3]);
    double sixth = h / 6.0;
    for (int i = 0; i < 18; i++) {
        y[i] += sixth * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
        for (int d = 0; d < nd; d++) {
            int j = i * ld + d;
            T[j] += sixth * (K[0][j] + 2.0 * K[1][j] + 2.0 * K[2][j] + K[3][j]);
        }
    }
}

/* World components (F, M) of load idx at the current state, and their tangents dF, dM
 * (3, ld): world-fixed, body-fixed and magnetic (dipole in the cross-section frame). */
static void load_at(const double *y, const double *T, int ld, int nd, int64_t idx,
                    const problem_t *p, double *F, double *M, double *dF, double *dM) {
    const double *Fw = p->Fw + 3 * idx, *Mw = p->Mw + 3 * idx, *Fb = p->Fb + 3 * idx;
    const double *Mb = p->Mb + 3 * idx, *Db = p->Db + 3 * idx, *Bf = p->Bf;
    for (int i = 0; i < 3; i++) {
        F[i] = Fw[i];
        M[i] = Mw[i];
        for (int j = 0; j < 3; j++) {
            F[i] += y[3 + 3 * i + j] * Fb[j];
            M[i] += y[3 + 3 * i + j] * Mb[j];
        }
        for (int d = 0; d < nd; d++) {
            double a = 0.0, b = 0.0;
            for (int j = 0; j < 3; j++) {
                a += TG(3 + 3 * i + j, d) * Fb[j];
                b += TG(3 + 3 * i + j, d) * Mb[j];
            }
            dF[i * ld + d] = a;
            dM[i * ld + d] = b;
        }
    }
    double v[3] = {0.0, 0.0, 0.0}, dv[3 * 9];
    for (int j = 0; j < 3 * ld; j++) dv[j] = 0.0;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++) {
            v[i] += y[3 + 3 * i + j] * Db[j];
            for (int d = 0; d < nd; d++) dv[i * ld + d] += TG(3 + 3 * i + j, d) * Db[j];
        }
    }
    M[0] += v[1] * Bf[2] - v[2] * Bf[1];
    M[1] += v[2] * Bf[0] - v[0] * Bf[2];
    M[2] += v[0] * Bf[1] - v[1] * Bf[0];
    for (int d = 0; d < nd; d++) {
        dM[0 * ld + d] += dv[1 * ld + d] * Bf[2] - dv[2 * ld + d] * Bf[1];
        dM[1 * ld + d] += dv[2 * ld + d] * Bf[0] - dv[0 * ld + d] * Bf[2];
        dM[2 * ld + d] += dv[0 * ld + d] * Bf[1] - dv[1 * ld + d] * Bf[0];
    }
}

/* Cross load idx: towards the tip (sign = +1) n -= F, m -= M; towards the base, +=. */
static void jump(double *y, double *T, int ld, int nd, int64_t idx, double sign,
                 const problem_t *p) {
    double F[3], M[3], dF[3 * 9], dM[3 * 9];
    load_at(y, T, ld, nd, idx, p, F, M, dF, dM);
    for (int i = 0; i < 3; i++) {
        y[12 + i] -= sign * F[i];
        y[15 + i] -= sign * M[i];
        for (int d = 0; d < nd; d++) {
            TG(12 + i, d) -= sign * dF[i * ld + d];
            TG(15 + i, d) -= sign * dM[i * ld + d];
        }
    }
}

/* x = a^-1 b by LU with partial pivoting, (LAPACK dgetf2's order) (a, b overwritten);
 * 0 if singular (a zero pivot, or |det a| < 1e-300). */
static int solve_linear(double *a, double *b, double *x, int n) {
    double det = 1.0;
    for (int j = 0; j < n; j++) {
        int pivot = j;
        double largest = fabs(a[j * n + j]);
        for (int i = j + 1; i < n; i++) {
            if (fabs(a[i * n + j]) > largest) {
                largest = fabs(a[i * n + j]);
                pivot = i;
            }
        }
        if (pivot != j) {
            for (int c = 0; c < n; c++) {
                double t = a[j * n + c];
                a[j * n + c] = a[pivot * n + c];
                a[pivot * n + c] = t;
            }
            double t = b[j];
            b[j] = b[pivot];
            b[pivot] = t;
        }
        det *= a[j * n + j];
        if (a[j * n + j] == 0.0) return 0;
        double reciprocal = 1.0 / a[j * n + j];
        for (int i = j + 1; i < n; i++) a[i * n + j] *= reciprocal;
        for (int i = j + 1; i < n; i++) {
            double factor = a[i * n + j];
            for (int c = j + 1; c < n; c++) a[i * n + c] -= factor * a[j * n + c];
        }
    }
    if (!(fabs(det) >= 1e-300)) return 0;
    for (int i = 0; i < n; i++) {
        double value = b[i];
        for (int c = 0; c < i; c++) value -= a[i * n + c] * x[c];
        x[i] = value;
    }
    for (int i = n - 1; i >= 0; i--) {
        double value = x[i];
        for (int c = i + 1; c < n; c++) value -= a[i * n + c] * x[c];
        x[i] = value / a[i * n + i];
    }
    return 1;
}

/* As _native.shoot: integrate from the clamp with base wrench w (6) to the tip; res (6), jac
 * (6, 6), traj (n_nodes, 18) filled if store. */
static void shoot(const double *w, const double *nodes, int64_t n_nodes, const problem_t *p,
                  double *res, double *jac, double *traj, int store) {
    enum { ld = 6 };
    double T[18 * ld] = {0.0}, y[18] = {0.0};
    int nd = ld;
    y[3] = 1.0;
    y[7] = 1.0;
    y[11] = 1.0;
    for (int i = 0; i < 6; i++) {
        y[12 + i] = w[i];
        TG(12 + i, i) = 1.0;
    }
    int64_t last = n_nodes - 1;
    if (store)
        for (int i = 0; i < 18; i++) traj[i] = y[i];
    for (int64_t k = 0; k < last; k++) {
        rk4(y, T, ld, nd, nodes[k + 1] - nodes[k], p);
        int64_t idx = p->load_index[k + 1];
        if (k + 1 < last && idx >= 0) jump(y, T, ld, nd, idx, 1.0, p);
        if (store)
            for (int i = 0; i < 18; i++) traj[(k + 1) * 18 + i] = y[i];
    }
    double F[3] = {0.0}, M[3] = {0.0}, dF[3 * ld] = {0.0}, dM[3 * ld] = {0.0};
    int64_t idx = p->load_index[last];
    if (idx >= 0) load_at(y, T, ld, nd, idx, p, F, M, dF, dM);
    for (int i = 0; i < 3; i++) {
        res[i] = y[12 + i] - F[i];
        res[3 + i] = y[15 + i] - M[i];
        for (int d = 0; d < nd; d++) {
            jac[i * 6 + d] = TG(12 + i, d) - dF[i * ld + d];
            jac[(3 + i) * 6 + d] = TG(15 + i, d) - dM[i * ld + d];
        }
    }
}

#define PROBLEM                                                                                \
    problem_t p = {load_index, Fw, Mw, Fb, Mb, Db, Bf, fd, binv, cinv, cosserat}

int64_t rod_shoot(const double *w, const double *nodes, int64_t n_nodes,
                  const int64_t *load_index, const double *Fw, const double *Mw,
                  const double *Fb, const double *Mb, const double *Db, const double *Bf,
                  const double *fd, const double *binv, const double *cinv, int64_t cosserat,
                  double *res, double *jac, double *traj, int64_t store) {
    PROBLEM;
    shoot(w, nodes, n_nodes, &p, res, jac, traj, (int)store);
    return 0;
}

/* As _native.newton: returns the status (0 converged, 1 iteration limit, 2 singular Jacobian,
 * 3 non-finite residual); out[0] = iterations, out[1] = scaled residual norm. */
int64_t rod_newton(double *w, const double *nodes, int64_t n_nodes, const int64_t *load_index,
                   const double *Fw, const double *Mw, const double *Fb, const double *Mb,
                   const double *Db, const double *Bf, const double *fd, const double *binv,
                   const double *cinv, int64_t cosserat, const double *scale, double tol,
                   int64_t max_iter, double *traj, int64_t store, double *out) {
    PROBLEM;
    double res[6], jac[36], js[36], rs[6], step[6];
    double norm = INFINITY, previous = INFINITY;
    for (int64_t it = 0; it < max_iter + 1; it++) {
        shoot(w, nodes, n_nodes, &p, res, jac, traj, (int)store);
        norm = 0.0;
        for (int i = 0; i < 6; i++) {
            double r = res[i] * scale[i];
            norm += r * r;
        }
        norm = sqrt(norm);
        out[0] = (double)it;
        out[1] = norm;
        if (!isfinite(norm)) return 3;
        if (norm <= tol) return 0;
        if (it > 0 && norm <= 100.0 * tol && norm > 0.5 * previous) return 0;
        previous = norm;
        if (it == max_iter) break;
        for (int i = 0; i < 6; i++) {
            rs[i] = -res[i] * scale[i];
            for (int j = 0; j < 6; j++) js[i * 6 + j] = scale[i] * jac[i * 6 + j] / scale[j];
        }
        if (!solve_linear(js, rs, step, 6)) return 2;
        for (int i = 0; i < 6; i++) w[i] += step[i] / scale[i];
    }
    out[0] = (double)max_iter;
    out[1] = norm;
    return 1;
}

/* World-frame rotation variation dphi = vee(dR R^T) of tangent column d. */
static void rotation_variation(const double *y, const double *T, int ld, int d, double *phi) {
    double a[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double s = 0.0;
            for (int c = 0; c < 3; c++) s += TG(3 + 3 * i + c, d) * y[3 + 3 * j + c];
            a[3 * i + j] = s;
        }
    phi[0] = 0.5 * (a[7] - a[5]);
    phi[1] = 0.5 * (a[2] - a[6]);
    phi[2] = 0.5 * (a[3] - a[1]);
}

static void record(const double *y, const double *T, int ld, double *ys, double *zs) {
    for (int d = 0; d < 3; d++) {
        double q[3];
        rotation_variation(y, T, ld, d, q);
        ys[0 * 3 + d] = q[0];
        ys[1 * 3 + d] = q[1];
        ys[2 * 3 + d] = q[2];
        double m0 = y[15], m1 = y[16], m2 = y[17];
        zs[0 * 3 + d] = TG(15, d) + 0.5 * (m1 * q[2] - m2 * q[1]);
        zs[1 * 3 + d] = TG(16, d) + 0.5 * (m2 * q[0] - m0 * q[2]);
        zs[2 * 3 + d] = TG(17, d) + 0.5 * (m0 * q[1] - m1 * q[0]);
    }
}

/* As _native._orthonormalise: the fields recombined to orthonormal columns of [y; zscale z]
 * by modified Gram-Schmidt, T -> T r^-1 (r upper triangular, positive diagonal). 0 if r is
 * singular or not finite (the fields overflowed). */
static int orthonormalise(double *T, int ld, double *ys, double *zs, double zscale) {
    double a[6][3], r[3][3] = {{0.0}}, inverse[3][3] = {{0.0}};
    for (int i = 0; i < 3; i++)
        for (int d = 0; d < 3; d++) {
            a[i][d] = ys[3 * i + d];
            a[3 + i][d] = zscale * zs[3 * i + d];
        }
    for (int d = 0; d < 3; d++) {
        for (int e = 0; e < d; e++) {
            double dot = 0.0;
            for (int i = 0; i < 6; i++) dot += a[i][e] * a[i][d];
            r[e][d] = dot;
            for (int i = 0; i < 6; i++) a[i][d] -= dot * a[i][e];
        }
        double norm = 0.0;
        for (int i = 0; i < 6; i++) norm += a[i][d] * a[i][d];
        norm = sqrt(norm);
        r[d][d] = norm;
        for (int i = 0; i < 6; i++) a[i][d] /= norm;
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            if (!isfinite(r[i][j])) return 0;
    if (r[0][0] == 0.0 || r[1][1] == 0.0 || r[2][2] == 0.0) return 0;
    for (int j = 0; j < 3; j++) { /* column j of r^-1: back substitution of r x = e_j */
        inverse[j][j] = 1.0 / r[j][j];
        for (int i = j - 1; i >= 0; i--) {
            double total = 0.0;
            for (int c = i + 1; c <= j; c++) total += r[i][c] * inverse[c][j];
            inverse[i][j] = -total / r[i][i];
        }
    }
    for (int i = 0; i < 18; i++) {
        double scratch[3];
        for (int d = 0; d < 3; d++) {
            double total = 0.0;
            for (int e = 0; e < 3; e++) total += TG(i, e) * inverse[e][d];
            scratch[d] = total;
        }
        for (int d = 0; d < 3; d++) TG(i, d) = scratch[d];
    }
    for (int i = 0; i < 3; i++)
        for (int d = 0; d < 3; d++) {
            ys[3 * i + d] = a[i][d];
            zs[3 * i + d] = a[3 + i][d] / zscale;
        }
    return 1;
}

/* As _native.jacobi_fields: ys, zs (n_nodes, 3, 3). Returns 0, or 1 if the fields overflowed
 * (no test to read). */
int64_t rod_jacobi_fields(const double *y_tip, const double *nodes, int64_t n_nodes,
                          const int64_t *load_index, const double *Fw, const double *Mw,
                          const double *Fb, const double *Mb, const double *Db, const double *Bf,
                          const double *fd, const double *binv, const double *cinv,
                          int64_t cosserat, double *ys, double *zs) {
    PROBLEM;
    enum { ld = 3 };
    int nd = ld;
    double T[18 * ld] = {0.0}, y[18];
    for (int i = 0; i < 18; i++) y[i] = y_tip[i];
    for (int j = 0; j < 3; j++)
        for (int c = 0; c < 3; c++) {
            double r0 = y[3 + c], r1 = y[6 + c], r2 = y[9 + c];
            if (j == 0) {
                TG(3 + c, j) = 0.0;
                TG(6 + c, j) = -r2;
                TG(9 + c, j) = r1;
            } else if (j == 1) {
                TG(3 + c, j) = r2;
                TG(6 + c, j) = 0.0;
                TG(9 + c, j) = -r0;
            } else {
                TG(3 + c, j) = -r1;
                TG(6 + c, j) = r0;
                TG(9 + c, j) = 0.0;
            }
        }
    int64_t last = n_nodes - 1;
    int64_t idx = load_index[last];
    if (idx >= 0) {
        double F[3], M[3], dF[3 * ld], dM[3 * ld];
        load_at(y, T, ld, nd, idx, &p, F, M, dF, dM);
        for (int i = 0; i < 3; i++)
            for (int d = 0; d < nd; d++) {
                TG(12 + i, d) = dF[i * ld + d];
                TG(15 + i, d) = dM[i * ld + d];
            }
    }
    record(y, T, ld, ys + 9 * last, zs + 9 * last);
    double zscale = nodes[last] * binv[0];
    for (int64_t k = last; k > 0; k--) {
        rk4(y, T, ld, nd, nodes[k - 1] - nodes[k], &p);
        idx = load_index[k - 1];
        if (k - 1 > 0 && idx >= 0) jump(y, T, ld, nd, idx, -1.0, &p);
        record(y, T, ld, ys + 9 * (k - 1), zs + 9 * (k - 1));
        if (!orthonormalise(T, ld, ys + 9 * (k - 1), zs + 9 * (k - 1), zscale)) return 1;
    }
    return 0;
}

/* As _native.advance: y_out (18) one RK4 step of size h [m] from y0, without tangents. */
int64_t rod_advance(const double *y0, double h, const double *fd, const double *binv,
                    const double *cinv, int64_t cosserat, double *y_out) {
    problem_t p = {0, 0, 0, 0, 0, 0, 0, fd, binv, cinv, (int)cosserat};
    double T[1] = {0.0};
    for (int i = 0; i < 18; i++) y_out[i] = y0[i];
    rk4(y_out, T, 0, 0, h, &p);
    return 0;
}

/* Complex arithmetic written out in CPython's algorithms (a fixed order of operations). */
typedef struct {
    double re, im;
} cplx;

static cplx c_mul(cplx a, cplx b) {
    cplx r = {a.re * b.re - a.im * b.im, a.re * b.im + a.im * b.re};
    return r;
}

static cplx c_sub(cplx a, cplx b) {
    cplx r = {a.re - b.re, a.im - b.im};
    return r;
}

static cplx c_add(cplx a, cplx b) {
    cplx r = {a.re + b.re, a.im + b.im};
    return r;
}

static cplx c_div(cplx a, cplx b) { /* CPython's _Py_c_quot (the caller excludes b = 0) */
    double abs_re = fabs(b.re), abs_im = fabs(b.im);
    cplx r;
    if (abs_re >= abs_im) {
        if (abs_re == 0.0) {
            r.re = NAN;
            r.im = NAN;
        } else {
            double ratio = b.im / b.re, denom = b.re + b.im * ratio;
            r.re = (a.re + a.im * ratio) / denom;
            r.im = (a.im - a.re * ratio) / denom;
        }
    } else if (abs_im >= abs_re) {
        double ratio = b.re / b.im, denom = b.re * ratio + b.im;
        r.re = (a.re * ratio + a.im) / denom;
        r.im = (a.im * ratio - a.re) / denom;
    } else {
        r.re = NAN;
        r.im = NAN;
    }
    return r;
}

/* As _native.cayley_phase: phase (count) unwrapped arg det Omega from the tip; returns the
 * largest step between neighbouring nodes [rad] (infinity, and NaN phases from there on, where
 * Y + iZ is singular at a node). */
double rod_cayley_phase(const double *ys, const double *zs, int64_t count, double zscale,
                        double *phase) {
    cplx previous = {1.0, 0.0};
    double max_step = 0.0;
    for (int64_t k = 0; k < count; k++) phase[k] = 0.0;
    for (int64_t k = count - 1; k >= 0; k--) {
        cplx a[9];
        for (int i = 0; i < 9; i++) {
            a[i].re = ys[9 * k + i];
            a[i].im = zscale * zs[9 * k + i];
        }
        cplx d = c_add(
            c_sub(c_mul(a[0], c_sub(c_mul(a[4], a[8]), c_mul(a[5], a[7]))),
                  c_mul(a[1], c_sub(c_mul(a[3], a[8]), c_mul(a[5], a[6])))),
            c_mul(a[2], c_sub(c_mul(a[3], a[7]), c_mul(a[4], a[6]))));
        if (previous.re == 0.0 && previous.im == 0.0) { /* Y + iZ singular: no phase */
            for (int64_t j = 0; j <= k; j++) phase[j] = NAN;
            return INFINITY;
        }
        cplx q = c_div(d, previous);
        double step = 2.0 * atan2(q.im, q.re);
        if (k < count - 1) {
            phase[k] = phase[k + 1] + step;
            if (fabs(step) > max_step) max_step = fabs(step);
        }
        previous = d;
    }
    return max_step;
}

/* e_k^ A (3 x 3, row-major), exactly (e_k^ has entries 0 and +-1). */
static void hat_times(int k, const double *A, double *out) {
    for (int j = 0; j < 3; j++) {
        if (k == 0) {
            out[0 + j] = 0.0;
            out[3 + j] = -A[6 + j];
            out[6 + j] = A[3 + j];
        } else if (k == 1) {
            out[0 + j] = A[6 + j];
            out[3 + j] = 0.0;
            out[6 + j] = -A[0 + j];
        } else {
            out[0 + j] = -A[3 + j];
            out[3 + j] = A[0 + j];
            out[6 + j] = 0.0;
        }
    }
}

static void vee_skew(const double *A, double *v) {
    v[0] = 0.5 * (A[7] - A[5]);
    v[1] = 0.5 * (A[2] - A[6]);
    v[2] = 0.5 * (A[3] - A[1]);
}

/* exp(phi^) by Rodrigues' formula (series below 1e-8 rad). */
static void exp_rotation(const double *phi, double *out) {
    double t2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2];
    double t = sqrt(t2), a, b;
    if (t < 1e-8) {
        a = 1.0 - t2 / 6.0;
        b = 0.5 - t2 / 24.0;
    } else {
        a = sin(t) / t;
        b = (1.0 - cos(t)) / t2;
    }
    double h[9] = {0.0, -phi[2], phi[1], phi[2], 0.0, -phi[0], -phi[1], phi[0], 0.0};
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double hh = 0.0;
            for (int c = 0; c < 3; c++) hh += h[3 * i + c] * h[3 * c + j];
            out[3 * i + j] = (i == j ? 1.0 : 0.0) + a * h[3 * i + j] + b * hh;
        }
}

/* As _native.shoot_segments: res (n), jac (n, n), n = 6 + 9 (S - 1). */
static void shoot_segments(const int64_t *bounds, int64_t S, const double *rotations,
                           const double *wrenches, const double *nodes, int64_t n_nodes,
                           const problem_t *p, double *res, double *jac, double *traj,
                           int store) {
    enum { ld = 9 };
    int64_t n = 6 + 9 * (S - 1);
    int64_t last = n_nodes - 1;
    double y[18] = {0.0}, T[18 * ld], F[3], M[3], dF[3 * ld], dM[3 * ld];
    double A[9], dA[9], Rn[9], v[3], position[3] = {0.0, 0.0, 0.0};
    for (int64_t i = 0; i < n * n; i++) jac[i] = 0.0;
    for (int64_t seg = 0; seg < S; seg++) {
        int nd = seg == 0 ? 6 : 9;
        int64_t column;
        for (int i = 0; i < 18; i++)
            for (int d = 0; d < nd; d++) TG(i, d) = 0.0;
        for (int i = 0; i < 3; i++) y[i] = position[i];
        if (seg == 0) {
            for (int i = 0; i < 9; i++) y[3 + i] = 0.0;
            y[3] = 1.0;
            y[7] = 1.0;
            y[11] = 1.0;
            for (int i = 0; i < 6; i++) {
                y[12 + i] = wrenches[i];
                TG(12 + i, i) = 1.0;
            }
            column = 0;
        } else {
            const double *R = rotations + 9 * seg;
            for (int i = 0; i < 9; i++) y[3 + i] = R[i];
            for (int i = 0; i < 6; i++) y[12 + i] = wrenches[6 * seg + i];
            /* d R / d phi_k = R e_k^ (body-frame perturbation) */
            for (int k = 0; k < 3; k++) {
                double h[9] = {0.0};
                if (k == 0) {
                    h[5] = -1.0;
                    h[7] = 1.0;
                } else if (k == 1) {
                    h[2] = 1.0;
                    h[6] = -1.0;
                } else {
                    h[1] = -1.0;
                    h[3] = 1.0;
                }
                for (int a = 0; a < 3; a++)
                    for (int b = 0; b < 3; b++) {
                        double value = 0.0;
                        for (int c = 0; c < 3; c++) value += R[3 * a + c] * h[3 * c + b];
                        TG(3 + 3 * a + b, k) = value;
                    }
            }
            for (int i = 0; i < 6; i++) TG(12 + i, 3 + i) = 1.0;
            column = 6 + 9 * (seg - 1);
        }
        int64_t first = bounds[seg], end = bounds[seg + 1];
        if (seg == 0 && store)
            for (int i = 0; i < 18; i++) traj[i] = y[i];
        for (int64_t k = first; k < end; k++) {
            rk4(y, T, ld, nd, nodes[k + 1] - nodes[k], p);
            int64_t idx = p->load_index[k + 1];
            if (k + 1 < last && idx >= 0) jump(y, T, ld, nd, idx, 1.0, p);
            if (store)
                for (int i = 0; i < 18; i++) traj[(k + 1) * 18 + i] = y[i];
        }
        for (int i = 0; i < 3; i++) position[i] = y[i];
        if (seg < S - 1) {
            int64_t row = 9 * seg, nxt = seg + 1, nxt_column = 6 + 9 * seg;
            for (int i = 0; i < 9; i++) Rn[i] = rotations[9 * nxt + i];
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++) {
                    double value = 0.0;
                    for (int c = 0; c < 3; c++) value += Rn[3 * c + a] * y[3 + 3 * c + b];
                    A[3 * a + b] = value;
                }
            vee_skew(A, v);
            for (int i = 0; i < 3; i++) {
                res[row + i] = v[i];
                res[row + 3 + i] = y[12 + i] - wrenches[6 * nxt + i];
                res[row + 6 + i] = y[15 + i] - wrenches[6 * nxt + 3 + i];
            }
            for (int d = 0; d < nd; d++) {
                for (int a = 0; a < 3; a++)
                    for (int b = 0; b < 3; b++) {
                        double value = 0.0;
                        for (int c = 0; c < 3; c++) value += Rn[3 * c + a] * TG(3 + 3 * c + b, d);
                        dA[3 * a + b] = value;
                    }
                vee_skew(dA, v);
                for (int i = 0; i < 3; i++) {
                    jac[(row + i) * n + column + d] = v[i];
                    jac[(row + 3 + i) * n + column + d] = TG(12 + i, d);
                    jac[(row + 6 + i) * n + column + d] = TG(15 + i, d);
                }
            }
            /* R_next^T = exp(-phi^) Rbar^T: d A / d phi_k = -e_k^ A */
            for (int k = 0; k < 3; k++) {
                hat_times(k, A, dA);
                for (int i = 0; i < 9; i++) dA[i] = -dA[i];
                vee_skew(dA, v);
                for (int i = 0; i < 3; i++) jac[(row + i) * n + nxt_column + k] = v[i];
            }
            for (int i = 0; i < 6; i++) jac[(row + 3 + i) * n + nxt_column + 3 + i] = -1.0;
        } else {
            int64_t row = 9 * (S - 1);
            int64_t idx = p->load_index[last];
            for (int i = 0; i < 3; i++) {
                F[i] = 0.0;
                M[i] = 0.0;
            }
            for (int i = 0; i < 3 * ld; i++) {
                dF[i] = 0.0;
                dM[i] = 0.0;
            }
            if (idx >= 0) load_at(y, T, ld, nd, idx, p, F, M, dF, dM);
            for (int i = 0; i < 3; i++) {
                res[row + i] = y[12 + i] - F[i];
                res[row + 3 + i] = y[15 + i] - M[i];
                for (int d = 0; d < nd; d++) {
                    jac[(row + i) * n + column + d] = TG(12 + i, d) - dF[i * ld + d];
                    jac[(row + 3 + i) * n + column + d] = TG(15 + i, d) - dM[i * ld + d];
                }
            }
        }
    }
}

int64_t rod_shoot_segments(const int64_t *bounds, int64_t S, const double *rotations,
                           const double *wrenches, const double *nodes, int64_t n_nodes,
                           const int64_t *load_index, const double *Fw, const double *Mw,
                           const double *Fb, const double *Mb, const double *Db,
                           const double *Bf, const double *fd, const double *binv,
                           const double *cinv, int64_t cosserat, double *res, double *jac,
                           double *traj, int64_t store) {
    PROBLEM;
    shoot_segments(bounds, S, rotations, wrenches, nodes, n_nodes, &p, res, jac, traj,
                   (int)store);
    return 0;
}

/* As _native.newton_segments (status 4: a spurious root, frames half a turn apart);
 * out[0] = iterations, out[1] = scaled residual norm; status -1: out of memory. */
int64_t rod_newton_segments(const int64_t *bounds, int64_t S, double *rotations,
                            double *wrenches, const double *nodes, int64_t n_nodes,
                            const int64_t *load_index, const double *Fw, const double *Mw,
                            const double *Fb, const double *Mb, const double *Db,
                            const double *Bf, const double *fd, const double *binv,
                            const double *cinv, int64_t cosserat, const double *scale,
                            double tol, int64_t max_iter, double *traj, double *out) {
    PROBLEM;
    int64_t n = 6 + 9 * (S - 1);
    double *block = malloc(sizeof(double) * (size_t)(2 * n * n + 5 * n));
    if (!block) return -1;
    double *jac = block, *js = jac + n * n, *res = js + n * n, *rs = res + n, *step = rs + n;
    double *unknown_scale = step + n, *row_scale = unknown_scale + n;
    int64_t status = 1;
    for (int i = 0; i < 6; i++) unknown_scale[i] = scale[i];
    for (int64_t seg = 1; seg < S; seg++) {
        int64_t o = 6 + 9 * (seg - 1), r = 9 * (seg - 1);
        for (int i = 0; i < 3; i++) {
            unknown_scale[o + i] = 1.0;
            row_scale[r + i] = 1.0;
        }
        for (int i = 0; i < 6; i++) {
            unknown_scale[o + 3 + i] = scale[i];
            row_scale[r + 3 + i] = scale[i];
        }
    }
    for (int i = 0; i < 6; i++) row_scale[9 * (S - 1) + i] = scale[i];
    double norm = INFINITY, previous = INFINITY;
    out[0] = (double)max_iter;
    for (int64_t it = 0; it < max_iter + 1; it++) {
        shoot_segments(bounds, S, rotations, wrenches, nodes, n_nodes, &p, res, jac, traj, 1);
        norm = 0.0;
        for (int64_t i = 0; i < n; i++) {
            double q = res[i] * row_scale[i];
            norm += q * q;
        }
        norm = sqrt(norm);
        out[0] = (double)it;
        if (!isfinite(norm)) {
            status = 3;
            break;
        }
        if (norm <= tol || (it > 0 && norm <= 100.0 * tol && norm > 0.5 * previous)) {
            status = 0;
            for (int64_t b = 1; b < S; b++) {
                double trace = 0.0;
                for (int i = 0; i < 9; i++) trace += rotations[9 * b + i] * traj[bounds[b] * 18 + 3 + i];
                if (trace < 1.0) {
                    status = 4;
                    break;
                }
            }
            break;
        }
        previous = norm;
        if (it == max_iter) {
            status = 1;
            break;
        }
        for (int64_t i = 0; i < n; i++) {
            rs[i] = -res[i] * row_scale[i];
            for (int64_t j = 0; j < n; j++)
                js[i * n + j] = row_scale[i] * jac[i * n + j] / unknown_scale[j];
        }
        if (!solve_linear(js, rs, step, (int)n)) {
            status = 2;
            break;
        }
        for (int64_t i = 0; i < n; i++) step[i] /= unknown_scale[i];
        for (int i = 0; i < 6; i++) wrenches[i] += step[i];
        for (int64_t seg = 1; seg < S; seg++) {
            int64_t o = 6 + 9 * (seg - 1);
            double turn[9], Rn[9];
            exp_rotation(step + o, turn);
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++) {
                    double value = 0.0;
                    for (int c = 0; c < 3; c++) value += rotations[9 * seg + 3 * a + c] * turn[3 * c + b];
                    Rn[3 * a + b] = value;
                }
            for (int i = 0; i < 9; i++) rotations[9 * seg + i] = Rn[i];
            for (int i = 0; i < 6; i++) wrenches[6 * seg + i] += step[o + 3 + i];
        }
    }
    out[1] = norm;
    free(block);
    return status;
}
