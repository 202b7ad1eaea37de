/* linalg.c - small fixed-size linear algebra with singularity reported as a status, never as NaN. */
#include <math.h>

#include "ffd.h"

/* Pivots below this fraction of the largest |entry| count as singular. */
static const double REL_PIVOT_TOL = 1e-12;

ffd_status ffd_solve_multi(int n, int k, const double *A, const double *B, double *X)
{
    if (n < 1 || n > 6 || k < 1 || k > 6) return FFD_BAD_ARG;
    double a[6][6], b[6][6], scale = 0.0;
    for (int r = 0; r < n; r++) {
        for (int c = 0; c < n; c++) {
            a[r][c] = A[r * n + c];
            if (!isfinite(a[r][c])) return FFD_NONFINITE;
            if (fabs(a[r][c]) > scale) /* a[r][c] is finite here: same as fmax, without the call */
                scale = fabs(a[r][c]);
        }
        for (int c = 0; c < k; c++)
            b[r][c] = B[r * k + c];
    }
    if (scale == 0.0) return FFD_SINGULAR;
    /* Gaussian elimination with partial pivoting. */
    for (int col = 0; col < n; col++) {
        int piv = col;
        for (int r = col + 1; r < n; r++) {
            if (fabs(a[r][col]) > fabs(a[piv][col])) piv = r;
        }
        if (fabs(a[piv][col]) <= REL_PIVOT_TOL * scale) return FFD_SINGULAR;
        if (piv != col) {
            for (int c = 0; c < n; c++) {
                const double t = a[col][c];
                a[col][c] = a[piv][c];
                a[piv][c] = t;
            }
            for (int c = 0; c < k; c++) {
                const double t = b[col][c];
                b[col][c] = b[piv][c];
                b[piv][c] = t;
            }
        }
        for (int r = col + 1; r < n; r++) {
            const double f = a[r][col] / a[col][col];
            for (int c = col; c < n; c++)
                a[r][c] -= f * a[col][c];
            for (int c = 0; c < k; c++)
                b[r][c] -= f * b[col][c];
        }
    }
    for (int c = 0; c < k; c++) {
        for (int r = n - 1; r >= 0; r--) {
            double v = b[r][c];
            for (int s = r + 1; s < n; s++)
                v -= a[r][s] * X[s * k + c];
            X[r * k + c] = v / a[r][r];
        }
    }
    for (int i = 0; i < n * k; i++) {
        if (!isfinite(X[i])) return FFD_NONFINITE;
    }
    return FFD_OK;
}

ffd_status ffd_solve(int n, const double *A, const double *b, double *x)
{
    return ffd_solve_multi(n, 1, A, b, x);
}

ffd_status ffd_inv3(const double A[9], double Ainv[9])
{
    static const double I3[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    return ffd_solve_multi(3, 3, A, I3, Ainv);
}

/* Eigenvalues of a symmetric 3x3 matrix (closed form, Smith 1961), ascending. */
static void sym3_eigenvalues(const double S[9], double ev[3])
{
    const double p1 = S[1] * S[1] + S[2] * S[2] + S[5] * S[5];
    const double tr = (S[0] + S[4] + S[8]) / 3.0;
    if (p1 == 0.0) {
        ev[0] = S[0];
        ev[1] = S[4];
        ev[2] = S[8];
    } else {
        const double p2 = (S[0] - tr) * (S[0] - tr) + (S[4] - tr) * (S[4] - tr) + (S[8] - tr) * (S[8] - tr) + 2.0 * p1;
        const double pp = sqrt(p2 / 6.0);
        double B[9];
        for (int i = 0; i < 9; i++)
            B[i] = (S[i] - (i % 4 == 0 ? tr : 0.0)) / pp;
        const double detB = B[0] * (B[4] * B[8] - B[5] * B[7]) - B[1] * (B[3] * B[8] - B[5] * B[6]) +
                            B[2] * (B[3] * B[7] - B[4] * B[6]);
        const double r = fmax(-1.0, fmin(1.0, detB / 2.0));
        const double phi = acos(r) / 3.0;
        ev[2] = tr + 2.0 * pp * cos(phi);
        ev[0] = tr + 2.0 * pp * cos(phi + 2.0 * M_PI / 3.0);
        ev[1] = 3.0 * tr - ev[0] - ev[2];
    }
    for (int i = 0; i < 2; i++) { /* sort ascending */
        for (int j = i + 1; j < 3; j++) {
            if (ev[j] < ev[i]) {
                const double t = ev[i];
                ev[i] = ev[j];
                ev[j] = t;
            }
        }
    }
}

/* Largest singular value of a 3x3 matrix: sqrt of the top eigenvalue of A^T A
 * (the top eigenvalue of the closed form is accurate to rounding, the
 * smallest is not, hence cond = sigma_max(A) sigma_max(A^-1)). */
static double sigma_max3(const double A[9])
{
    double S[9], ev[3];
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++)
            S[r * 3 + c] = A[0 * 3 + r] * A[0 * 3 + c] + A[1 * 3 + r] * A[1 * 3 + c] + A[2 * 3 + r] * A[2 * 3 + c];
    }
    sym3_eigenvalues(S, ev);
    return sqrt(fmax(ev[2], 0.0));
}

ffd_status ffd_inv3_cond(const double A[9], double Ainv[9], double *cond)
{
    const ffd_status st = ffd_inv3(A, Ainv);
    if (st != FFD_OK) {
        *cond = 1e300;
        return st;
    }
    const double c = sigma_max3(A) * sigma_max3(Ainv);
    *cond = isfinite(c) ? fmax(c, 1.0) : 1e300;
    return FFD_OK;
}

double ffd_cond3(const double A[9])
{
    double Ainv[9], c;
    (void)ffd_inv3_cond(A, Ainv, &c); /* c is 1e300 when A has no inverse */
    return c;
}

ffd_status ffd_pinv_2xn(const double J[6], int n, double Jp[6])
{
    if (n < 1 || n > 3) return FFD_BAD_ARG;
    for (int i = 0; i < 6; i++)
        Jp[i] = 0.0;
    /* J^+ = J^T (J J^T)^+, with the 2x2 Gram matrix G = J J^T decomposed
     * into eigenpairs; eigenvalues (sigma^2) below tol * max are dropped. */
    double g00 = 0.0, g01 = 0.0, g11 = 0.0;
    for (int j = 0; j < n; j++) {
        if (!isfinite(J[j]) || !isfinite(J[3 + j])) return FFD_NONFINITE;
        g00 += J[j] * J[j];
        g01 += J[j] * J[3 + j];
        g11 += J[3 + j] * J[3 + j];
    }
    const double mean = 0.5 * (g00 + g11);
    const double rad = hypot(0.5 * (g00 - g11), g01);
    const double l1 = mean + rad, l2 = mean - rad;
    if (!(l1 > 0.0)) return FFD_SINGULAR;
    /* Unit eigenvector of l1. */
    double u0, u1;
    if (fabs(g01) > 0.0 || g00 != g11) {
        const double theta = 0.5 * atan2(2.0 * g01, g00 - g11);
        u0 = cos(theta);
        u1 = sin(theta);
    } else {
        u0 = 1.0;
        u1 = 0.0;
    }
    double Gp[4];
    Gp[0] = u0 * u0 / l1;
    Gp[1] = u0 * u1 / l1;
    Gp[3] = u1 * u1 / l1;
    if (l2 > 1e-12 * l1) { /* second eigenvector is (-u1, u0) */
        Gp[0] += u1 * u1 / l2;
        Gp[1] -= u0 * u1 / l2;
        Gp[3] += u0 * u0 / l2;
    }
    Gp[2] = Gp[1];
    for (int j = 0; j < n; j++) {
        Jp[j * 2 + 0] = J[j] * Gp[0] + J[3 + j] * Gp[2];
        Jp[j * 2 + 1] = J[j] * Gp[1] + J[3 + j] * Gp[3];
    }
    return FFD_OK;
}
