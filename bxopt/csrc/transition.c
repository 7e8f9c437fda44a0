/* bxopt's compiled touch-down map: the flattening projection and the plastic impact of
 * bxopt.simulate (``project``, ``impact``) on the mode's mech function, in C.
 *
 * Included by the generated cold unit of a mode (bxopt/engine.py), which defines
 *   NQ, NC                       coordinates and constraints of the DAE model
 *   bx_mech(x, p, s, M, G, C, Ct, T, V, gap)   dense, column-major M (NQ x NQ), G (NC x NQ)
 *
 * Projection: the configuration nearest to q- on C(q) = 0 in the kinetic-energy metric
 * M(q-): Newton iterations of [[M0, G^T], [G, 0]] [dq; mu] = [M0 (q- - q); -C] until
 * max |C| and max |dq| are below tol. Impact: [[M, -G^T], [G, 0]] [v+; Lam] =
 * [M v-; -Ct] at the projected configuration. Dense LU with partial pivoting.
 */
#include <math.h>
#include <string.h>

#define NK (NQ + NC)

/* Solve A x = b in place (A: NK x NK row-major, destroyed; b: overwritten by x). */
static int bx_lu_solve(double A[NK][NK], double* b) {
    int i, j, k;
    for (k = 0; k < NK; ++k) {
        int piv = k;
        double big = fabs(A[k][k]);
        for (i = k + 1; i < NK; ++i)
            if (fabs(A[i][k]) > big) { big = fabs(A[i][k]); piv = i; }
        if (big == 0.0 || !isfinite(big)) return -1;
        if (piv != k) {
            double t;
            for (j = 0; j < NK; ++j) { t = A[k][j]; A[k][j] = A[piv][j]; A[piv][j] = t; }
            t = b[k]; b[k] = b[piv]; b[piv] = t;
        }
        for (i = k + 1; i < NK; ++i) {
            double f = A[i][k] / A[k][k];
            if (f == 0.0) continue;
            for (j = k; j < NK; ++j) A[i][j] -= f * A[k][j];
            b[i] -= f * b[k];
        }
    }
    for (i = NK - 1; i >= 0; --i) {
        double acc = b[i];
        for (j = i + 1; j < NK; ++j) acc -= A[i][j] * b[j];
        b[i] = acc / A[i][i];
    }
    return 0;
}

/* KKT matrix [[M, sg G^T], [G, 0]] from column-major M, G. */
static void bx_kkt(double K[NK][NK], const double* M, const double* G, double sg) {
    int i, j;
    for (i = 0; i < NK; ++i)
        for (j = 0; j < NK; ++j) K[i][j] = 0.0;
    for (i = 0; i < NQ; ++i)
        for (j = 0; j < NQ; ++j) K[i][j] = M[j * NQ + i];
    for (i = 0; i < NC; ++i)
        for (j = 0; j < NQ; ++j) {
            K[NQ + i][j] = G[j * NC + i];
            K[j][NQ + i] = sg * G[j * NC + i];
        }
}

/* Touch-down map at x (2 NQ), p, s. Outputs: xf (projected, velocity unchanged), xp (after
 * the impact), Lam (NC impulses), tv[6] = T, V before (at x), after (at xp), and the
 * projection's iteration count. Returns 0, -1 (projection not converged), -2 (singular). */
int bx_touchdown(const double* x, const double* p, const double* s, double tol, int maxit, double* xf,
                 double* xp, double* Lam, double* tv, int* iters) {
    double M0[NQ * NQ], M[NQ * NQ], G[NC * NQ], C[NC], Ct[NC], T, V, gap;
    double K[NK][NK], r[NK];
    int i, j, it;
    bx_mech(x, p, s, M0, G, C, Ct, &T, &V, &gap);
    tv[0] = T;
    tv[1] = V;
    memcpy(xf, x, sizeof(double) * 2 * NQ);
    for (it = 0; it < maxit; ++it) {
        double cmax = 0.0, dmax = 0.0;
        if (it > 0) bx_mech(xf, p, s, M, G, C, Ct, &T, &V, &gap);
        for (i = 0; i < NC; ++i) cmax = fmax(cmax, fabs(C[i]));
        bx_kkt(K, M0, G, 1.0);
        for (i = 0; i < NQ; ++i) {
            double acc = 0.0;
            for (j = 0; j < NQ; ++j) acc += M0[j * NQ + i] * (x[j] - xf[j]);
            r[i] = acc;
        }
        for (i = 0; i < NC; ++i) r[NQ + i] = -C[i];
        if (bx_lu_solve(K, r) != 0) return -2;
        for (i = 0; i < NQ; ++i) {
            xf[i] += r[i];
            dmax = fmax(dmax, fabs(r[i]));
        }
        if (cmax < tol && dmax < tol) break;
    }
    *iters = it + 1;
    if (it == maxit) return -1;
    /* impact at the projected configuration */
    bx_mech(xf, p, s, M, G, C, Ct, &T, &V, &gap);
    bx_kkt(K, M, G, -1.0);
    for (i = 0; i < NQ; ++i) {
        double acc = 0.0;
        for (j = 0; j < NQ; ++j) acc += M[j * NQ + i] * xf[NQ + j];
        r[i] = acc;
    }
    for (i = 0; i < NC; ++i) r[NQ + i] = -Ct[i];
    if (bx_lu_solve(K, r) != 0) return -2;
    memcpy(xp, xf, sizeof(double) * NQ);
    for (i = 0; i < NQ; ++i) xp[NQ + i] = r[i];
    for (i = 0; i < NC; ++i) Lam[i] = r[NQ + i];
    bx_mech(xp, p, s, M, G, C, Ct, &T, &V, &gap);
    tv[2] = T;
    tv[3] = V;
    return 0;
}
