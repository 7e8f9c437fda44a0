/* bxopt's compiled integrator: Dormand-Prince 5(4) with error control, dense output
 * and event location, for one mode of the reduced ODE (bxopt/reduced.py).
 *
 * Included by the generated wrapper of a mode (bxopt/backends/compiled.py), which defines
 *   NX, NIND                      state and indicator sizes
 *   NPQ, f_prep(p, pq)            the parameters with their parameter-only parts appended
 *                                 (computed once a call of bx_run), which f_rhs and f_ind read
 *   f_rhs(x, pq, s, dx)           dx/ds
 *   f_ind(x, pq, s, e)            event indicators (an event fires when one turns negative)
 *
 * Method (Dormand & Prince 1980; the 4th-order continuous extension of Shampine 1986):
 * local extrapolation (the 5th-order solution advances), error per component scaled by
 * atol + rtol max(|y|, |y_new|), RMS norm, step factor 0.9 err^(-1/5) within [0.2, 10]
 * (no growth right after a rejection), steps capped at h_max. After each accepted step
 * the indicators are evaluated at the output points inside it (dense output, written to
 * the output rows there and then) and at its end, so no sign change between output points
 * is missed that the output grid would show; an indicator i is "active" for s >= from[i]
 * (before that it counts as +1), and a change from >= 0 to < 0 is located on the dense
 * output by the Illinois method to s_tol; the earliest root among the indicators wins.
 * The event is placed at the bracket's non-negative end (within s_tol of the root: a
 * release keeps N >= 0, a touch-down a gap >= 0). The state at the event is then
 * recomputed by one Runge-Kutta step from the step's start (5th order, not the
 * 4th-order interpolant). No allocation, no callbacks.
 */
#include <math.h>
#include <string.h>

#define BX_OK 0
#define BX_EVENT 1
#define BX_TOO_MANY_STEPS -1
#define BX_STEP_TOO_SMALL -2
#define BX_NOT_FINITE -3

static const double A21 = 1.0 / 5;
static const double A31 = 3.0 / 40, A32 = 9.0 / 40;
static const double A41 = 44.0 / 45, A42 = -56.0 / 15, A43 = 32.0 / 9;
static const double A51 = 19372.0 / 6561, A52 = -25360.0 / 2187, A53 = 64448.0 / 6561, A54 = -212.0 / 729;
static const double A61 = 9017.0 / 3168, A62 = -355.0 / 33, A63 = 46732.0 / 5247, A64 = 49.0 / 176,
                    A65 = -5103.0 / 18656;
static const double B1 = 35.0 / 384, B3 = 500.0 / 1113, B4 = 125.0 / 192, B5 = -2187.0 / 6784, B6 = 11.0 / 84;
static const double C2 = 1.0 / 5, C3 = 3.0 / 10, C4 = 4.0 / 5, C5 = 8.0 / 9;
static const double E1 = -71.0 / 57600, E3 = 71.0 / 16695, E4 = -71.0 / 1920, E5 = 17253.0 / 339200,
                    E6 = -22.0 / 525, E7 = 1.0 / 40;
/* dense output: y(s + th h) = y + h sum_j K_j (P_j1 th + P_j2 th^2 + P_j3 th^3 + P_j4 th^4) */
static const double PD[7][4] = {
    {1.0, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
    {0.0, 0.0, 0.0, 0.0},
    {0.0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933, 87487479700.0 / 32700410799},
    {0.0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
    {0.0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408, 701980252875.0 / 199316789632},
    {0.0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
    {0.0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423}};

typedef struct {
    double k[7][NX];
    long nfev, nind, nsteps, nreject;
} bx_work;

/* One Dormand-Prince step of size h from (s, y) with k[0] = f(s, y) given; fills
 * k[1..6] (k[6] = f(s + h, ynew)) and ynew; returns the scaled RMS error. */
static double bx_step(const double* p, double s, double h, const double* y, bx_work* w, double* ynew,
                      double rtol, double atol) {
    double yt[NX];
    double (*k)[NX] = w->k;
    int i;
    for (i = 0; i < NX; ++i) yt[i] = y[i] + h * A21 * k[0][i];
    f_rhs(yt, p, s + C2 * h, k[1]);
    for (i = 0; i < NX; ++i) yt[i] = y[i] + h * (A31 * k[0][i] + A32 * k[1][i]);
    f_rhs(yt, p, s + C3 * h, k[2]);
    for (i = 0; i < NX; ++i) yt[i] = y[i] + h * (A41 * k[0][i] + A42 * k[1][i] + A43 * k[2][i]);
    f_rhs(yt, p, s + C4 * h, k[3]);
    for (i = 0; i < NX; ++i) yt[i] = y[i] + h * (A51 * k[0][i] + A52 * k[1][i] + A53 * k[2][i] + A54 * k[3][i]);
    f_rhs(yt, p, s + C5 * h, k[4]);
    for (i = 0; i < NX; ++i)
        yt[i] = y[i] + h * (A61 * k[0][i] + A62 * k[1][i] + A63 * k[2][i] + A64 * k[3][i] + A65 * k[4][i]);
    f_rhs(yt, p, s + h, k[5]);
    for (i = 0; i < NX; ++i)
        ynew[i] = y[i] + h * (B1 * k[0][i] + B3 * k[2][i] + B4 * k[3][i] + B5 * k[4][i] + B6 * k[5][i]);
    f_rhs(ynew, p, s + h, k[6]);
    w->nfev += 6;
    double acc = 0.0;
    for (i = 0; i < NX; ++i) {
        double e = h * (E1 * k[0][i] + E3 * k[2][i] + E4 * k[3][i] + E5 * k[4][i] + E6 * k[5][i] + E7 * k[6][i]);
        double sc = atol + rtol * fmax(fabs(y[i]), fabs(ynew[i]));
        acc += (e / sc) * (e / sc);
    }
    return sqrt(acc / NX);
}

static void bx_dense(const double* y, double (*k)[NX], double h, double th, double* out) {
    double b[7];
    double t2 = th * th, t3 = t2 * th, t4 = t3 * th;
    int i, j;
    for (j = 0; j < 7; ++j) b[j] = PD[j][0] * th + PD[j][1] * t2 + PD[j][2] * t3 + PD[j][3] * t4;
    for (i = 0; i < NX; ++i) {
        double acc = 0.0;
        for (j = 0; j < 7; ++j) acc += b[j] * k[j][i];
        out[i] = y[i] + h * acc;
    }
}

static double bx_rms(const double* a, const double* y, double rtol, double atol) {
    double acc = 0.0;
    int i;
    for (i = 0; i < NX; ++i) {
        double sc = atol + rtol * fabs(y[i]);
        acc += (a[i] / sc) * (a[i] / sc);
    }
    return sqrt(acc / NX);
}

/* indicators with the activation mask: +1 before from[i]; an indicator not yet armed
 * (shift[i] > 0) counts as e + shift[i] */
static void bx_ind_masked(const double* x, const double* p, double s, const double* from, const double* shift,
                          double* e, bx_work* w) {
    int i;
#if NIND > 0
    f_ind(x, p, s, e);
#endif
    w->nind += 1;
    for (i = 0; i < NIND; ++i) {
        if (s < from[i]) e[i] = 1.0;
        else e[i] += shift[i];
    }
}

/* arming at a sample point s: an indicator whose own value has reached its shift is
 * armed from there on (its masked value e becomes the indicator itself) */
static void bx_arm(double* shift, double* e, double s, const double* from) {
    int i;
    for (i = 0; i < NIND; ++i)
        if (shift[i] > 0 && s >= from[i] && e[i] - shift[i] >= shift[i]) {
            e[i] -= shift[i];
            shift[i] = 0.0;
        }
}

/* Integrate from (s0, x0) to s1 or the first event.
 *   s_out[n_out]: output points (increasing, in (s0, s1]); x_out: n_out x NX, row-major;
 *     *n_written: how many were written (those before the event, or all; a row past them
 *     may hold scratch: the scan's state at an output point beyond the event)
 *   from[NIND]: activation of each indicator (s); +INFINITY disables it
 *   open[NIND]: arming of each indicator: 0 armed; g > 0: the indicator counts as e + g
 *     until a sample point (an output point or a step end) shows e >= g, and as e after
 *     (a touch-down after a release is armed once the gap has opened by g; a penetration
 *     deeper than g fires it anyway)
 *   h_init: first step (0: chosen automatically); h_max: largest step
 *   s_tol: event location tolerance in s
 *   on BX_EVENT: *s_ev, x_ev[NX], *i_ev; always: stats[4] = steps, rejected, rhs, indicators;
 *   *h_next: the step size the controller proposes next
 * Returns BX_OK, BX_EVENT or a negative failure code (*s_ev holds the time reached). */
int bx_run(const double* x0, const double* p_in, double s0, double s1, int n_out, const double* s_out,
           double* x_out, int* n_written, const double* from, const double* open, double rtol, double atol,
           long max_steps, double h_init, double h_max, double s_tol, double* s_ev, double* x_ev, int* i_ev,
           long* stats, double* h_next) {
    double pq[NPQ];
    const double* p = pq;
    bx_work w;
    double y[NX], ynew[NX], e_old[NIND + 1], e_new[NIND + 1], e_try[NIND + 1], yt[NX];
    double s = s0, h, shift[NIND + 1], zero[NIND + 1];
    int i, j, io = 0, rc = BX_OK;
    int rejected = 0;
    f_prep(p_in, pq);
    w.nfev = w.nind = w.nsteps = w.nreject = 0;
    memcpy(y, x0, sizeof(y));
    *n_written = 0;
    *i_ev = -1;
    while (io < n_out && s_out[io] <= s0) ++io;      /* nothing at or before the start */
    for (i = 0; i < NIND; ++i) { shift[i] = open[i] > 0 ? open[i] : 0.0; zero[i] = 0.0; }
    f_rhs(y, p, s, w.k[0]);
    w.nfev += 1;
    bx_ind_masked(y, p, s, from, shift, e_old, &w);
    bx_arm(shift, e_old, s, from);
    for (i = 0; i < NIND; ++i)                        /* a start on the surface counts as clear */
        if (e_old[i] < 0) e_old[i] = 0.0;
    if (h_init > 0) {
        h = h_init;
    } else {                                          /* Hairer, Norsett & Wanner II.4 */
        double d0 = bx_rms(y, y, rtol, atol), d1 = bx_rms(w.k[0], y, rtol, atol), h0, d2;
        h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        h0 = fmin(h0, s1 - s0);
        for (i = 0; i < NX; ++i) yt[i] = y[i] + h0 * w.k[0][i];
        f_rhs(yt, p, s + h0, w.k[1]);
        w.nfev += 1;
        for (i = 0; i < NX; ++i) ynew[i] = (w.k[1][i] - w.k[0][i]) / h0;
        d2 = bx_rms(ynew, y, rtol, atol);
        h = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / fmax(d1, d2), 0.2);
        h = fmin(100 * h0, h);
    }
    if (h > h_max) h = h_max;
    while (s < s1) {
        if (w.nsteps >= max_steps) { rc = BX_TOO_MANY_STEPS; break; }
        if (s + h >= s1 || s + 1.0001 * h >= s1) h = s1 - s;
        if (h <= 1e-14 * fmax(1.0, fabs(s))) { rc = BX_STEP_TOO_SMALL; break; }
        double err = bx_step(p, s, h, y, &w, ynew, rtol, atol);
        if (!isfinite(err)) {
            w.nreject += 1;
            rejected = 1;
            h *= 0.2;
            if (h <= 1e-14 * fmax(1.0, fabs(s))) { rc = BX_NOT_FINITE; break; }
            continue;
        }
        if (err > 1.0) {
            w.nreject += 1;
            rejected = 1;
            h *= fmax(0.2, 0.9 * pow(err, -0.2));
            continue;
        }
        w.nsteps += 1;
        double snew = (s + h >= s1 - 1e-15 * fabs(s1)) ? s1 : s + h;
        /* ---- events on this step: the indicators at the output points inside it (on the
         *      dense output) and at its end; the first sub-interval with a sign change
         *      brackets each root */
        int hit = -1;
        double th_hit = 2.0;
        bx_ind_masked(ynew, p, snew, from, zero, e_new, &w);     /* the shift is added at its turn */
        if (NIND > 0) {
            double ta = 0.0, ea[NIND + 1], eb[NIND + 1], sb;
            int jo = io, done[NIND + 1];
            for (i = 0; i < NIND; ++i) { ea[i] = e_old[i]; done[i] = 0; }
            for (;;) {
                double tb;
                if (jo < n_out && s_out[jo] < snew) {   /* the output row itself (kept below) */
                    double* xo = x_out + (long)jo * NX;
                    tb = (s_out[jo] - s) / h;
                    sb = s_out[jo];
                    bx_dense(y, w.k, h, tb, xo);
                    bx_ind_masked(xo, p, sb, from, shift, eb, &w);
                    ++jo;
                } else {
                    tb = 1.0;
                    sb = snew;
                    for (i = 0; i < NIND; ++i) eb[i] = e_new[i] + (sb >= from[i] ? shift[i] : 0.0);
                }
                for (i = 0; i < NIND; ++i) {
                    if (done[i] || !(ea[i] >= 0 && eb[i] < 0)) continue;
                    done[i] = 1;
                    double a = ta, b = tb, fa = ea[i], fb = eb[i];
                    int side = 0, it;
                    for (it = 0; it < 200 && (b - a) * h > s_tol; ++it) {
                        double c = (it < 40 && fb != fa) ? b - fb * (b - a) / (fb - fa) : 0.5 * (a + b);
                        if (!(c > a && c < b)) c = 0.5 * (a + b);
                        bx_dense(y, w.k, h, c, yt);
                        bx_ind_masked(yt, p, s + c * h, from, shift, e_try, &w);
                        double fc = e_try[i];
                        if (fc < 0) {
                            b = c; fb = fc;
                            if (side == -1) fa *= 0.5;
                            side = -1;
                        } else {
                            a = c; fa = fc;
                            if (side == 1) fb *= 0.5;
                            side = 1;
                        }
                    }
                    if (a < th_hit) { th_hit = a; hit = i; }    /* the state on the clear side */
                }
                if (hit >= 0) break;
                bx_arm(shift, eb, sb, from);
                for (i = 0; i < NIND; ++i) ea[i] = eb[i];
                if (tb >= 1.0) break;
                ta = tb;
            }
            for (i = 0; i < NIND; ++i) e_new[i] = ea[i];      /* the step end's masked values */
        }
        if (hit >= 0) {
            double hev = th_hit * h;
            double sev = (th_hit >= 1.0) ? snew : s + hev;
            while (io < n_out && s_out[io] < sev) ++io;    /* written by the scan (NIND > 0) */
            if (th_hit >= 1.0) {
                memcpy(x_ev, ynew, sizeof(ynew));
            } else {                                  /* 5th-order state at the event */
                double kk[NX], xd[NX];
                bx_dense(y, w.k, h, th_hit, xd);     /* its indicator was >= 0 (the bracket's end) */
                memcpy(kk, w.k[0], sizeof(kk));
                bx_step(p, s, hev, y, &w, x_ev, rtol, atol);
                memcpy(w.k[0], kk, sizeof(kk));
                bx_ind_masked(x_ev, p, sev, from, shift, e_try, &w);
                if (e_try[hit] < 0) memcpy(x_ev, xd, sizeof(xd));   /* keep the event on its clear side */
            }
            *s_ev = sev;
            *i_ev = hit;
            rc = BX_EVENT;
            s = sev;
            break;
        }
        /* ---- outputs in (s, snew] */
        while (io < n_out && s_out[io] <= snew) {     /* with indicators, the scan wrote those < snew */
            if (s_out[io] >= snew) memcpy(x_out + (long)io * NX, ynew, sizeof(ynew));
            else if (NIND == 0) bx_dense(y, w.k, h, (s_out[io] - s) / h, x_out + (long)io * NX);
            ++io;
        }
        s = snew;
        memcpy(y, ynew, sizeof(y));
        memcpy(w.k[0], w.k[6], sizeof(w.k[0]));
        for (j = 0; j < NIND; ++j) e_old[j] = e_new[j];
        double fac = (err == 0.0) ? 10.0 : fmin(10.0, fmax(0.2, 0.9 * pow(err, -0.2)));
        if (rejected && fac > 1.0) fac = 1.0;
        rejected = 0;
        h = fmin(h * fac, h_max);
    }
    if (rc != BX_EVENT) {
        *s_ev = s;
        memcpy(x_ev, y, sizeof(y));
    }
    *n_written = io;
    stats[0] = w.nsteps;
    stats[1] = w.nreject;
    stats[2] = w.nfev;
    stats[3] = w.nind;
    *h_next = h;
    return rc;
}
