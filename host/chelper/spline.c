/* spline.c - re-timing of the smoothed path (section 3.4): natural cubic spline in arc length under the quintic time law. */
#include "ovf.h"

void ovf_spline_second(int n, const double *u, const double *y, double *m, double *work)
{
    for (int i = 0; i < 3 * n; i++) {
        m[i] = 0.0;
    }
    if (n < 3) {
        return;
    }
    /* Rows k = 1..n-2: h_{k-1} m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_k m_{k+1}
     * = 6 ((y_{k+1} - y_k) / h_k - (y_k - y_{k-1}) / h_{k-1}), m_0 = m_{n-1} = 0.
     * Thomas algorithm: work[k] holds the modified super-diagonal, m the
     * modified right-hand side, then back substitution in place. */
    for (int k = 1; k <= n - 2; k++) {
        const double hl = u[k] - u[k - 1], hr = u[k + 1] - u[k];
        const double denom = 2.0 * (hl + hr) - (k > 1 ? hl * work[k - 1] : 0.0);
        work[k] = hr / denom;
        for (int c = 0; c < 3; c++) {
            const double rhs =
                6.0 * ((y[3 * (k + 1) + c] - y[3 * k + c]) / hr - (y[3 * k + c] - y[3 * (k - 1) + c]) / hl);
            m[3 * k + c] = (rhs - (k > 1 ? hl * m[3 * (k - 1) + c] : 0.0)) / denom;
        }
    }
    for (int k = n - 3; k >= 1; k--) {
        for (int c = 0; c < 3; c++) {
            m[3 * k + c] -= work[k] * m[3 * (k + 1) + c];
        }
    }
}

void ovf_spline_reference(int n, const double *u, const double *y, const double *m, double t_f, const double *t, int nt,
                          double *out)
{
    for (int r = 0; r < nt; r++) {
        double tau = t[r] / t_f;
        tau = tau < 0.0 ? 0.0 : (tau > 1.0 ? 1.0 : tau);
        const double uu = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        const double du = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / t_f;
        /* Interval i with u[i] <= uu < u[i + 1] (the last one for uu = 1). */
        int lo = 0, hi = n - 1;
        while (hi - lo > 1) {
            const int mid = (lo + hi) / 2;
            if (u[mid] <= uu) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        const double h = u[lo + 1] - u[lo];
        const double a = (u[lo + 1] - uu) / h, b = 1.0 - a;
        double *o = &out[6L * r];
        for (int c = 0; c < 3; c++) {
            const double y0 = y[3 * lo + c], y1 = y[3 * (lo + 1) + c];
            const double m0 = m[3 * lo + c], m1 = m[3 * (lo + 1) + c];
            o[c] = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * (h * h / 6.0);
            const double slope = (y1 - y0) / h + ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1) * (h / 6.0);
            o[3 + c] = slope * du;
        }
    }
}
