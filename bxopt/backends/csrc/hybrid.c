/* bxopt's compiled phase loop: ``bxopt.simulate._run_phase_compiled`` in C.
 *
 * One phase of a hybrid run: integrate the current mode to the phase's end or its first
 * event (the mode library's bx_run), compute the channels of the segment (bx_chan),
 * apply the event (a touch-down: the new mode's bx_touchdown; a release: the state as it
 * is) and go on in the new mode. The modes' functions come from their own compiled
 * libraries (bxopt/backends/compiled.py) as function pointers; this file depends on no model.
 *
 * Bookkeeping as the Python loop's (bxopt.simulate._Book): a release indicator is active
 * only from the end of the dwell after the last touch-down, and not at all once
 * max_contacts touch-downs have happened; a touchdown indicator whose target mode is not
 * one of the phase's is off. After a release, the touch-down back into the mode just left
 * is armed only once its gap has opened by rearm_gap (m) at a sample point, and until then
 * fires only on a penetration deeper than rearm_gap (bx_run's open[]): a body released
 * on the surface does not touch down again at once.
 */
#include <math.h>
#include <string.h>

/* Buffer sizes, given by bxopt/backends/compiled.py as -D flags (its _MAXX, _MAXC, _MAXI, _MAXIDX: one
 * source; engine.check_sizes refuses a model past them): the largest full state (2 nq) and
 * reduced state, number of constraints, of indicators of a mode, of reduced coordinates. */
#if !defined(BX_MAXX) || !defined(BX_MAXC) || !defined(BX_MAXI) || !defined(BX_MAXIDX)
#error "compile with -DBX_MAXX= -DBX_MAXC= -DBX_MAXI= -DBX_MAXIDX= (bxopt/backends/compiled.py)"
#endif
/* per event record: [gap, x_ev (2 nq), x_flat (2 nq), x_after (2 nq), Lam (nc), T-, V-, T+, V+] */
#define BX_EVD (1 + 3 * BX_MAXX + BX_MAXC + 4)

typedef int (*bx_run_fn)(const double*, const double*, double, double, int, const double*, double*, int*,
                         const double*, const double*, double, double, long, double, double, double, double*,
                         double*, int*, long*, double*);
typedef void (*bx_chan_fn)(int, const double*, const double*, const double*, double*);
typedef void (*bx_full_fn)(const double*, const double*, const double*, double*);
typedef int (*bx_td_fn)(const double*, const double*, const double*, double, int, double*, double*, double*,
                        double*, int*);
typedef void (*bx_ind_fn)(const double*, const double*, const double*, double*);

typedef struct {
    bx_run_fn run;
    bx_chan_fn chan;
    bx_full_fn full;
    bx_td_fn touchdown;
    const double* p;        /* the mode's parameter vector for the whole phase */
    int nxr, nch, nq, nc, nind, nidx, i_gap;
    int idx[BX_MAXIDX];     /* positions of the reduced coordinates in q */
    int ev_kind[BX_MAXI];   /* 0 touch-down, 1 release */
    int ev_target[BX_MAXI]; /* index of the target mode in the phase's table, -1: not in this phase */
    bx_ind_fn ind;          /* the mode's indicators at a reduced state */
} bx_mode;

/* The release indicator (the normal force, N) of mode nm at the full state x, or +1 when
 * the mode has none; *irel: its index, *to: its target. */
static double bx_release_now(const bx_mode* nm, const double* x, double s, int* irel) {
    double xr[BX_MAXX], e[BX_MAXI + 1];
    int i;
    *irel = -1;
    for (i = 0; i < nm->nind; ++i)
        if (nm->ev_kind[i] == 1 && nm->ev_target[i] >= 0) *irel = i;
    if (*irel < 0) return 1.0;
    for (i = 0; i < nm->nidx; ++i) {
        xr[i] = x[nm->idx[i]];
        xr[nm->nidx + i] = x[nm->nq + nm->idx[i]];
    }
    xr[2 * nm->nidx] = xr[2 * nm->nidx + 1] = 0.0;
    nm->ind(xr, nm->p, &s, e);
    return e[*irel];
}

/* One phase's job: the inputs, the output buffers with their sizes, and the results
 * (bx_phase fills counts, mode_end and s_fail). Field for field the ctypes Structure
 * ``_PhaseJob`` of bxopt/backends/compiled.py.
 *   S (max_rows), Y (max_rows x nch of the rows' modes, row-major, stride ystride): samples;
 *   seg_start (max_seg + 1), seg_mode, seg_loss (energy removed by the event that starts
 *   the segment), seg_stats (4 per segment): segments; ev_kind (0 touch-down, 1 release,
 *   2 Zeno guard), ev_from, ev_to, ev_s, ev_data (BX_EVD each): events;
 *   counts[3] = rows, segments, events; x_end (full state at the phase's end), mode_end;
 *   s_fail: where a failure happened. */
typedef struct {
    const bx_mode* modes; const double* x0; const double* s_grid;
    double s_tol, rtol, atol, T, min_dwell, rearm_gap, proj_tol;
    long max_steps;
    int mode0, n_grid, max_contacts, proj_maxit, max_rows, max_seg, max_ev, ystride;
    double* work; double* S; double* Y; int* seg_start; int* seg_mode; double* seg_loss; long* seg_stats;
    int* ev_kind; int* ev_from; int* ev_to; double* ev_s; double* ev_data; double* x_end;
    int counts[3];
    int mode_end;
    double s_fail;
} bx_phase_job;

/* Returns 0 (the phase's end reached), or the failing segment's code (< 0). */
static int phase_loop(const bx_mode* modes, int mode0, const double* x0, double s_tol, int n_grid, const double* s_grid,
             double rtol, double atol, long max_steps, double T, int max_contacts, double min_dwell,
             double rearm_gap, double proj_tol, int proj_maxit, int max_rows, int max_seg, int max_ev, int ystride,
             double* work, double* S, double* Y, int* seg_start, int* seg_mode, double* seg_loss, long* seg_stats,
             int* ev_kind, int* ev_from, int* ev_to, double* ev_s, double* ev_data, int* counts, double* x_end,
             int* mode_end, double* s_fail) {
    double x[BX_MAXX], xr[BX_MAXX], xev[BX_MAXX], active[BX_MAXI + 1], open[BX_MAXI + 1];
    double xf[BX_MAXX], xp[BX_MAXX];
    double lam[BX_MAXC], tv[4];
    double s_cur = 0.0, release_after = -1e300, pending = 0.0;
    int m = mode0, n_touch = 0, rows = 0, nseg = 0, nev = 0, rc = 0, released_from = -1;
    int i, j;
    memcpy(x, x0, sizeof(double) * 2 * modes[m].nq);
    *s_fail = 0.0;
    for (;;) {
        const bx_mode* md = &modes[m];
        int k0 = 0, n_later, nw = 0, iev = -1, nrow;
        double sev = 0.0, hn = 0.0;
        long st[4] = {0, 0, 0, 0};
        while (k0 < n_grid && !(s_grid[k0] > s_cur + s_tol)) ++k0;
        n_later = n_grid - k0;
        if (n_later <= 0 || nseg >= max_seg || rows + n_later + 2 > max_rows) break;
        for (i = 0; i < md->nind; ++i) {
            if (md->ev_target[i] < 0) active[i] = INFINITY;
            else if (md->ev_kind[i] == 1)
                active[i] = (n_touch >= max_contacts) ? INFINITY : (release_after > -1e299 ? release_after / T : 0.0);
            else active[i] = 0.0;
            open[i] = (md->ev_kind[i] == 0 && md->ev_target[i] == released_from) ? rearm_gap : 0.0;
        }
        /* reduced state with zero works */
        for (i = 0; i < md->nidx; ++i) {
            xr[i] = x[md->idx[i]];
            xr[md->nidx + i] = x[md->nq + md->idx[i]];
        }
        xr[2 * md->nidx] = xr[2 * md->nidx + 1] = 0.0;
        /* rows of this segment: the start, the outputs reached, the event */
        double* X = work;
        memcpy(X, xr, sizeof(double) * md->nxr);
        S[rows] = s_cur;
        rc = md->run(xr, md->p, s_cur, 1.0, n_later, s_grid + k0, X + md->nxr, &nw, active, open, rtol, atol,
                     max_steps, 0.0, 1.0, s_tol, &sev, xev, &iev, st, &hn);
        for (j = 0; j < nw; ++j) S[rows + 1 + j] = s_grid[k0 + j];
        nrow = 1 + nw;
        if (rc == 1) {
            memcpy(X + (long)nrow * md->nxr, xev, sizeof(double) * md->nxr);
            S[rows + nrow] = sev;
            ++nrow;
        }
        md->chan(nrow, X, md->p, S + rows, Y + (long)rows * ystride);
        md->full(X + (long)(nrow - 1) * md->nxr, md->p, S + rows + nrow - 1, x);
        seg_start[nseg] = rows;
        seg_mode[nseg] = m;
        seg_loss[nseg] = pending;
        for (i = 0; i < 4; ++i) seg_stats[4 * nseg + i] = st[i];
        ++nseg;
        rows += nrow;
        if (rc < 0) { *s_fail = sev; break; }
        if (rc == 0) break;
        if (nev + 2 > max_ev) { rc = -10; *s_fail = sev; break; }
        /* ---- the event */
        {
            int kind = md->ev_kind[iev], to = md->ev_target[iev];
            double* d = ev_data + (long)nev * BX_EVD;
            const bx_mode* nm = &modes[to];
            int nx = 2 * md->nq;
            memset(d, 0, sizeof(double) * BX_EVD);
            d[0] = Y[(long)(rows - 1) * ystride + md->i_gap];
            memcpy(d + 1, x, sizeof(double) * nx);
            ev_kind[nev] = kind;
            ev_from[nev] = m;
            ev_to[nev] = to;
            ev_s[nev] = sev;
            if (kind == 0) {
                int it = 0;
                int rct = nm->touchdown(x, nm->p, &sev, proj_tol, proj_maxit, xf, xp, lam, tv, &it);
                if (rct != 0) { rc = (rct == -1) ? -11 : -12; *s_fail = sev; break; }   /* not recorded */
                memcpy(d + 1 + BX_MAXX, xf, sizeof(double) * nx);
                memcpy(d + 1 + 2 * BX_MAXX, xp, sizeof(double) * nx);
                memcpy(d + 1 + 3 * BX_MAXX, lam, sizeof(double) * nm->nc);
                memcpy(d + 1 + 3 * BX_MAXX + BX_MAXC, tv, sizeof(double) * 4);
                memcpy(x, xp, sizeof(double) * nx);
                ++n_touch;
                pending = (tv[0] + tv[1]) - (tv[2] + tv[3]);
                release_after = T * sev + min_dwell;
                ++nev;
                released_from = -1;
                if (n_touch >= max_contacts) {
                    ev_kind[nev] = 2;
                    ev_from[nev] = ev_to[nev] = to;
                    ev_s[nev] = sev;
                    ++nev;
                } else if (min_dwell <= 0.0) {
                    /* a normal force that pulls right after the impact: the body leaves at once */
                    int irel;
                    if (bx_release_now(nm, x, sev, &irel) < 0) {
                        ev_kind[nev] = 1;
                        ev_from[nev] = to;
                        ev_to[nev] = nm->ev_target[irel];
                        ev_s[nev] = sev;
                        ++nev;
                        released_from = to;
                        to = nm->ev_target[irel];
                    }
                }
            } else {
                pending = 0.0;
                ++nev;
                released_from = m;
            }
            m = to;
            s_cur = sev;
        }
    }
    counts[0] = rows;
    counts[1] = nseg;
    counts[2] = nev;
    seg_start[nseg] = rows;
    memcpy(x_end, x, sizeof(double) * 2 * modes[m].nq);
    *mode_end = m;
    return rc < 0 ? rc : 0;
}


int bx_phase(bx_phase_job* j) {
    return phase_loop(j->modes, j->mode0, j->x0, j->s_tol, j->n_grid, j->s_grid, j->rtol, j->atol, j->max_steps, j->T,
                      j->max_contacts, j->min_dwell, j->rearm_gap, j->proj_tol, j->proj_maxit, j->max_rows,
                      j->max_seg, j->max_ev, j->ystride, j->work, j->S, j->Y, j->seg_start, j->seg_mode, j->seg_loss,
                      j->seg_stats, j->ev_kind, j->ev_from, j->ev_to, j->ev_s, j->ev_data, j->counts, j->x_end,
                      &j->mode_end, &j->s_fail);
}
