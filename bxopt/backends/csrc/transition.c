/* bxopt's compiled touch-down map: the flattening projection and the plastic impact of
 * bxopt.transitions (``flatten``, ``impact``), in C.
 *
 * Included by the generated cold unit of a mode (bxopt/backends/compiled.py), which defines
 *   NQ, NC                       coordinates and constraints of the DAE model
 *   bx_mech(x, p, s, M, G, C, Ct, T, V, gap)   dense, column-major M (NQ x NQ), G (NC x NQ)
 *   bx_flatsys(w, x, p, s, r, J)  the generated code of bxopt.transitions.flatten_system:
 *                                the flattening's KKT residual r at w = [y; mu] and its
 *                                Jacobian J (dense, column-major, NK x NK)
 *
 * Flattening: Newton on r(w) = [M0 (y - q-) + G(y)^T mu; C(y)] = 0 from w = [q-; 0], the
 * iteration of bxopt.transitions.flatten (CasADi's Newton rootfinder): stop when
 * max |r| <= tol, else take the step and stop when max |step| <= tol. Impact:
 * [[M, -G^T], [G, 0]] [v+; Lam] = [M v-; -Ct] at the flattened configuration. Dense LU
 * with partial pivoting. tests/test_transitions.py checks both against the Functions.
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
    for (i = 0; i < NK; ++i)
        if (!isfinite(b[i])) return -1;
    return 0;
}

/* Flattening at x (2 NQ): xf = [y, v-]. Returns 0, -1 (Newton not converged in maxit
 * iterations), -2 (singular Jacobian); *iters: the iterations taken. */
int bx_project(const double* x, const double* p, const double* s, double tol, int maxit, double* xf, int* iters) {
    double w[NK], r[NK], J[NK * NK], K[NK][NK];
    int i, j, it, conv = 0;
    for (i = 0; i < NQ; ++i) w[i] = x[i];
    for (i = NQ; i < NK; ++i) w[i] = 0.0;
    for (it = 0; it < maxit; ++it) {
        double rmax = 0.0, dmax = 0.0;
        bx_flatsys(w, x, p, s, r, J);
        for (i = 0; i < NK; ++i) rmax = fmax(rmax, fabs(r[i]));
        if (rmax <= tol) { conv = 1; break; }
        for (i = 0; i < NK; ++i)
            for (j = 0; j < NK; ++j) K[i][j] = J[j * NK + i];
        if (bx_lu_solve(K, r) != 0) return -2;
        for (i = 0; i < NK; ++i) {
            dmax = fmax(dmax, fabs(r[i]));
            w[i] -= r[i];
        }
        if (dmax <= tol) { conv = 1; ++it; break; }
    }
    *iters = it;
    if (!conv) return -1;
    memcpy(xf, w, sizeof(double) * NQ);
    memcpy(xf + NQ, x + NQ, sizeof(double) * NQ);
    return 0;
}

/* Plastic impact at x: xp (positions kept, v+), Lam (NC impulses). Returns 0 or -2. */
int bx_impact(const double* x, const double* p, const double* s, double* xp, double* Lam) {
    double M[NQ * NQ], G[NC * NQ], C[NC], Ct[NC], T, V, gap;
    double K[NK][NK], r[NK];
    int i, j;
    bx_mech(x, p, s, M, G, C, Ct, &T, &V, &gap);
    for (i = 0; i < NK; ++i)
        for (j = 0; j < NK; ++j) K[i][j] = 0.0;
    for (i = 0; i < NQ; ++i)
        for (j = 0; j < NQ; ++j) K[i][j] = M[j * NQ + i];
    for (i = 0; i < NC; ++i)
        for (j = 0; j < NQ; ++j) {
            K[NQ + i][j] = G[j * NC + i];
            K[j][NQ + i] = -G[j * NC + i];
        }
    for (i = 0; i < NQ; ++i) {
        double acc = 0.0;
        for (j = 0; j < NQ; ++j) acc += M[j * NQ + i] * x[NQ + j];
        r[i] = acc;
    }
    for (i = 0; i < NC; ++i) r[NQ + i] = -Ct[i];
    if (bx_lu_solve(K, r) != 0) return -2;
    memcpy(xp, x, sizeof(double) * NQ);
    for (i = 0; i < NQ; ++i) xp[NQ + i] = r[i];
    for (i = 0; i < NC; ++i) Lam[i] = r[NQ + i];
    return 0;
}

/* Touch-down map at x (2 NQ), p, s: flattening then impact. Outputs: xf (flattened,
 * velocity unchanged), xp (after the impact), Lam (NC impulses), tv[4] = T, V before (at
 * x), after (at xp), and the flattening's iteration count. Returns 0, -1 (flattening not
 * converged), -2 (singular). */
int bx_touchdown(const double* x, const double* p, const double* s, double tol, int maxit, double* xf,
                 double* xp, double* Lam, double* tv, int* iters) {
    double M[NQ * NQ], G[NC * NQ], C[NC], Ct[NC], T, V, gap;
    int rc;
    bx_mech(x, p, s, M, G, C, Ct, &T, &V, &gap);
    tv[0] = T;
    tv[1] = V;
    rc = bx_project(x, p, s, tol, maxit, xf, iters);
    if (rc != 0) return rc;
    rc = bx_impact(xf, p, s, xp, Lam);
    if (rc != 0) return rc;
    bx_mech(xp, p, s, M, G, C, Ct, &T, &V, &gap);
    tv[2] = T;
    tv[3] = V;
    return 0;
}
