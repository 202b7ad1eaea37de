/* ctest.h - a minimal C test harness: CHECK macros and one closing "N passed, N failed" line. */
#ifndef CTEST_H
#define CTEST_H
#include <math.h>
#include <stdio.h>

typedef struct {
    int passed;
    int failed;
} ctest_counts;

/* Each test program defines `static ctest_counts ctest;` via CTEST_MAIN_STATE. */
#define CTEST_STATE static ctest_counts ctest = {0, 0}

#define CHECK(cond)                                                                  \
    do {                                                                             \
        if (cond) {                                                                  \
            ctest.passed++;                                                          \
        } else {                                                                     \
            ctest.failed++;                                                          \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
        }                                                                            \
    } while (0)

/* |a - b| <= tol, printing both values when it fails. */
#define CHECK_NEAR(a, b, tol)                                                                                       \
    do {                                                                                                            \
        double ctest_a_ = (a), ctest_b_ = (b), ctest_t_ = (tol);                                                    \
        if (isfinite(ctest_a_) && isfinite(ctest_b_) && fabs(ctest_a_ - ctest_b_) <= ctest_t_) {                    \
            ctest.passed++;                                                                                         \
        } else {                                                                                                    \
            ctest.failed++;                                                                                         \
            fprintf(stderr, "%s:%d: CHECK_NEAR failed: %s = %.12g, %s = %.12g, tol %.3g\n", __FILE__, __LINE__, #a, \
                    ctest_a_, #b, ctest_b_, ctest_t_);                                                              \
        }                                                                                                           \
    } while (0)

/* Prints the closing line and returns the process exit status. */
#define CTEST_END(name) \
    (printf("%s: %d passed, %d failed\n", (name), ctest.passed, ctest.failed), ctest.failed == 0 ? 0 : 1)

#endif
