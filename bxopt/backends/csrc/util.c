/* bxopt's small compiled utilities (bxopt/backends/compiled.py: ``util()``).
 *
 * bx_linrec2: the 2-state affine recurrence of the head swing's exact discretization
 * (bxopt/head.py), x_{i+1} = A_i x_i + u_i, A_i = [[a11, a12], [a21, a22]]_i; writes
 * x_0 .. x_n into g (first component) and v (second), n + 1 values each.
 */
void bx_linrec2(int n, const double* a11, const double* a12, const double* a21, const double* a22,
                const double* u0, const double* u1, double g0, double v0, double* g, double* v) {
    int i;
    double x = g0, y = v0;
    g[0] = x;
    v[0] = y;
    for (i = 0; i < n; ++i) {
        double xn = a11[i] * x + a12[i] * y + u0[i];
        double yn = a21[i] * x + a22[i] * y + u1[i];
        x = xn;
        y = yn;
        g[i + 1] = x;
        v[i + 1] = y;
    }
}
