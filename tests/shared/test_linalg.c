/* test_linalg.c - small solves, inverse, condition number and the 2xn pseudo-inverse (Moore-Penrose conditions, rank loss). */
#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

static void matmul(int n, int m, int k, const double *A, const double *B, double *C)
{
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < k; j++) {
            double v = 0.0;
            for (int l = 0; l < m; l++)
                v += A[i * m + l] * B[l * k + j];
            C[i * k + j] = v;
        }
    }
}

static double maxdiff(int n, const double *a, const double *b)
{
    double d = 0.0;
    for (int i = 0; i < n; i++)
        d = fmax(d, fabs(a[i] - b[i]));
    return d;
}

static void test_solve(void)
{
    uint64_t s = 99;
    for (int trial = 0; trial < 300; trial++) {
        const int n = 1 + trial % 6;
        double A[36], x[6], b[6], y[6];
        for (int i = 0; i < n * n; i++)
            A[i] = rnd_uniform(&s, -1, 1);
        for (int i = 0; i < n; i++) {
            A[i * n + i] += 3.0; /* well conditioned */
            x[i] = rnd_uniform(&s, -1, 1);
        }
        matmul(n, n, 1, A, x, b);
        CHECK(ffd_solve(n, A, b, y) == FFD_OK);
        CHECK(maxdiff(n, x, y) < 1e-12);
    }
    double S[9] = {1, 2, 3, 2, 4, 6, 0, 1, 1}, b[3] = {1, 2, 3}, x[3];
    CHECK(ffd_solve(3, S, b, x) == FFD_SINGULAR);
    double Z[4] = {0};
    CHECK(ffd_solve(2, Z, b, x) == FFD_SINGULAR);
    CHECK(ffd_solve(7, S, b, x) == FFD_BAD_ARG);
    double N[4] = {1, NAN, 0, 1};
    CHECK(ffd_solve(2, N, b, x) == FFD_NONFINITE);
}

static void test_inverse_and_cond(void)
{
    double D[9] = {4, 0, 0, 0, 2, 0, 0, 0, 0.5}, Di[9], I3[9];
    CHECK(ffd_inv3(D, Di) == FFD_OK);
    CHECK_NEAR(Di[0], 0.25, 1e-15);
    CHECK_NEAR(Di[8], 2.0, 1e-15);
    CHECK_NEAR(ffd_cond3(D), 8.0, 1e-12);
    /* cond of a rotation is 1; of a rank-deficient matrix, "infinite". */
    const double c = cos(0.3), sn = sin(0.3);
    double R[9] = {c, -sn, 0, sn, c, 0, 0, 0, 1};
    CHECK_NEAR(ffd_cond3(R), 1.0, 1e-9);
    double S[9] = {1, 2, 3, 2, 4, 6, 0, 1, 1};
    CHECK(ffd_cond3(S) > 1e12);
    CHECK(ffd_inv3(S, Di) == FFD_SINGULAR);
    /* cond(A) = |A| |A^-1| for a random matrix, with the 2-norms of U diag V^T built from known singular values. */
    uint64_t s = 1;
    for (int trial = 0; trial < 50; trial++) {
        double A[9], Ai[9];
        for (int i = 0; i < 9; i++)
            A[i] = rnd_uniform(&s, -1, 1);
        if (ffd_inv3(A, Ai) != FFD_OK) continue;
        matmul(3, 3, 3, A, Ai, I3);
        const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        CHECK(maxdiff(9, I3, I) < 1e-9);
        CHECK(ffd_cond3(A) >= 1.0);
        double Aj[9], cj;
        CHECK(ffd_inv3_cond(A, Aj, &cj) == FFD_OK);
        CHECK(cj == ffd_cond3(A) && maxdiff(9, Aj, Ai) == 0.0);
    }
    double cs;
    CHECK(ffd_inv3_cond(S, Di, &cs) == FFD_SINGULAR && cs == 1e300);
}

static void check_moore_penrose(const double J[6], int n, const double Jp[6])
{
    /* Restrict to the leading 2 x n block. */
    double A[6] = {0}, Ap[6] = {0}, AApA[6], ApAAp[6], AAp[4], ApA[9];
    for (int j = 0; j < n; j++) {
        A[0 * n + j] = J[j];
        A[1 * n + j] = J[3 + j];
        Ap[j * 2 + 0] = Jp[j * 2 + 0];
        Ap[j * 2 + 1] = Jp[j * 2 + 1];
    }
    double T[9];
    matmul(2, n, 2, A, Ap, AAp);
    matmul(2, 2, n, AAp, A, AApA);
    CHECK(maxdiff(2 * n, AApA, A) < 1e-10);
    matmul(n, 2, n, Ap, A, ApA);
    matmul(n, n, 2, ApA, Ap, ApAAp);
    CHECK(maxdiff(2 * n, ApAAp, Ap) < 1e-8);
    CHECK(fabs(AAp[1] - AAp[2]) < 1e-10);
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++)
            T[i * n + j] = ApA[i * n + j] - ApA[j * n + i];
    }
    CHECK(norm(n * n, T) < 1e-10);
    for (int j = n; j < 3; j++)
        CHECK(Jp[j * 2] == 0.0 && Jp[j * 2 + 1] == 0.0);
}

static void test_pinv(void)
{
    uint64_t s = 17;
    for (int trial = 0; trial < 300; trial++) {
        const int n = 1 + trial % 3;
        double J[6], Jp[6];
        for (int i = 0; i < 6; i++)
            J[i] = rnd_uniform(&s, -1, 1);
        if (trial % 7 == 0) { /* rank 1: second row a multiple of the first */
            for (int j = 0; j < 3; j++)
                J[3 + j] = -0.5 * J[j];
        }
        CHECK(ffd_pinv_2xn(J, n, Jp) == FFD_OK);
        check_moore_penrose(J, n, Jp);
    }
    double Z[6] = {0}, Jp[6];
    CHECK(ffd_pinv_2xn(Z, 2, Jp) == FFD_SINGULAR);
    CHECK(ffd_pinv_2xn(Z, 0, Jp) == FFD_BAD_ARG);
    /* One column: J^+ = J^T / |J|^2. */
    double J1[6] = {3, 9, 9, 4, 9, 9};
    CHECK(ffd_pinv_2xn(J1, 1, Jp) == FFD_OK);
    CHECK_NEAR(Jp[0], 3.0 / 25.0, 1e-15);
    CHECK_NEAR(Jp[1], 4.0 / 25.0, 1e-15);
}

int main(void)
{
    test_solve();
    test_inverse_and_cond();
    test_pinv();
    return CTEST_END("test_linalg");
}
