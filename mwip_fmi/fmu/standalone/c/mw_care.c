/* The LQR's Riccati solver in C: mwip_fmi/core/care.py line for line (the same IEEE operations in
 * the same order, only +, -, *, / and sqrt, which are correctly rounded everywhere), so that the
 * standalone LQR designs the bits the Python FMUs design (tests/test_care.py compares both over a
 * grid of weights, masses and references).  Bounded work: at most MW_CARE_SIGN_ITERATIONS
 * inversions of a 6 x 6 matrix and MW_CARE_NEWTON_STEPS 9 x 9 solves; no allocation. */
#include <math.h>
#include "mw_care.h"

#define N MW_CARE_N
#define N2 (2 * MW_CARE_N)

/* X with M X = R (M n x n, R n x m, row-major): Gauss-Jordan with partial pivoting (the first
 * largest |pivot|); 0 when a pivot is 0 (or NaN), else 1.  n <= 9, n + m <= 12. */
static int mw_care_solve(const double *M, int n, const double *R, int m, double *X) {
    double a[N * N * (N * N + N)];
    int w = n + m;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) a[i * w + j] = M[i * n + j];
        for (int j = 0; j < m; j++) a[i * w + n + j] = R[i * m + j];
    }
    for (int c = 0; c < n; c++) {
        int p = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(a[r * w + c]) > fabs(a[p * w + c])) p = r;
        double piv = a[p * w + c];
        if (!(piv != 0.0)) return 0;
        if (p != c)
            for (int j = 0; j < w; j++) {
                double t = a[p * w + j];
                a[p * w + j] = a[c * w + j];
                a[c * w + j] = t;
            }
        for (int j = 0; j < w; j++) a[c * w + j] = a[c * w + j] / piv;
        for (int r = 0; r < n; r++)
            if (r != c) {
                double f = a[r * w + c];
                for (int j = 0; j < w; j++) a[r * w + j] = a[r * w + j] - f * a[c * w + j];
            }
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < m; j++) X[i * m + j] = a[i * w + n + j];
    return 1;
}

static double mw_care_norm(const double *x, int n) {
    double s = 0.0;
    for (int i = 0; i < n; i++) s = s + x[i] * x[i];
    return sqrt(s);
}

static int mw_care_stable(const double *Ak) {
    double a2 = -((Ak[0] + Ak[4]) + Ak[8]);
    double a1 = ((Ak[0] * Ak[4] - Ak[1] * Ak[3]) + (Ak[0] * Ak[8] - Ak[2] * Ak[6])) + (Ak[4] * Ak[8] - Ak[5] * Ak[7]);
    double det = (Ak[0] * (Ak[4] * Ak[8] - Ak[5] * Ak[7]) - Ak[1] * (Ak[3] * Ak[8] - Ak[5] * Ak[6])) +
                 Ak[2] * (Ak[3] * Ak[7] - Ak[4] * Ak[6]);
    double a0 = -det;
    return a2 > 0.0 && a0 > 0.0 && a2 * a1 > a0;
}

static void mw_care_gain(const double *B, double r, const double *P, double *K) {
    for (int j = 0; j < N; j++) {
        double s = 0.0;
        for (int i = 0; i < N; i++) s = s + B[i] * P[i * N + j];
        K[j] = s / r;
    }
}

static void mw_care_closed_loop(const double *A, const double *B, const double *K, double *Ak) {
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) Ak[i * N + j] = A[i * N + j] - B[i] * K[j];
}

static int mw_care_lyapunov(const double *Ak, const double *Qk, double *X) {
    enum { NN = N * N };
    double L[NN * NN], rhs[NN], x[NN];
    for (int i = 0; i < NN * NN; i++) L[i] = 0.0;
    for (int j = 0; j < N; j++)
        for (int i = 0; i < N; i++) {
            int row = j * N + i;
            for (int k = 0; k < N; k++) L[row * NN + j * N + k] = L[row * NN + j * N + k] + Ak[k * N + i];
            for (int k = 0; k < N; k++) L[row * NN + k * N + i] = L[row * NN + k * N + i] + Ak[k * N + j];
            rhs[row] = -Qk[i * N + j];
        }
    if (!mw_care_solve(L, NN, rhs, 1, x)) return 0;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) X[i * N + j] = 0.5 * (x[j * N + i] + x[i * N + j]);
    return 1;
}

int mw_care(const double *A, const double *B, const double *q, double r, double *K, double *P) {
    double H[N2 * N2], eye[N2 * N2], Z[N2 * N2], Zi[N2 * N2], Zn[N2 * N2], d[N2 * N2];
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            H[i * N2 + j] = A[i * N + j];
            H[i * N2 + N + j] = -(B[i] * B[j] / r);
            H[(N + i) * N2 + j] = i == j ? -q[i] : 0.0;
            H[(N + i) * N2 + N + j] = -A[j * N + i];
        }
    for (int i = 0; i < N2; i++)
        for (int j = 0; j < N2; j++) eye[i * N2 + j] = i == j ? 1.0 : 0.0;
    for (int k = 0; k < N2 * N2; k++) Z[k] = H[k];
    int scale = 1, converged = 0;
    for (int it = 0; it < MW_CARE_SIGN_ITERATIONS; it++) {
        if (!mw_care_solve(Z, N2, eye, N2, Zi)) return 0;
        double c = scale ? sqrt(mw_care_norm(Zi, N2 * N2) / mw_care_norm(Z, N2 * N2)) : 1.0;
        if (!(c > 0.0 && isfinite(c))) return 0;
        for (int k = 0; k < N2 * N2; k++) Zn[k] = 0.5 * (c * Z[k] + Zi[k] / c);
        for (int k = 0; k < N2 * N2; k++) d[k] = Zn[k] - Z[k];
        double change = mw_care_norm(d, N2 * N2), size = mw_care_norm(Zn, N2 * N2);
        for (int k = 0; k < N2 * N2; k++) Z[k] = Zn[k];
        if (!isfinite(size)) return 0;
        if (change <= MW_CARE_SIGN_TOL * size) {
            converged = 1;
            break;
        }
        scale = change > MW_CARE_SCALE_UNTIL * size;
    }
    if (!converged) return 0;
    double Nm[N2 * N], Mm[N2 * N], NtN[N * N], NtM[N * N], Pm[N * N];
    for (int i = 0; i < N2; i++)
        for (int j = 0; j < N; j++) {
            Nm[i * N + j] = Z[i * N2 + N + j] + ((i >= N && i - N == j) ? 1.0 : 0.0);
            Mm[i * N + j] = Z[i * N2 + j] + (i == j ? 1.0 : 0.0);
        }
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) {
            double s = 0.0, t = 0.0;
            for (int k = 0; k < N2; k++) {
                s = s + Nm[k * N + i] * Nm[k * N + j];
                t = t + Nm[k * N + i] * Mm[k * N + j];
            }
            NtN[i * N + j] = s;
            NtM[i * N + j] = -t;
        }
    if (!mw_care_solve(NtN, N, NtM, N, Pm)) return 0;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) P[i * N + j] = 0.5 * (Pm[i * N + j] + Pm[j * N + i]);
    double Ak[N * N], Qk[N * N], X[N * N];
    for (int step = 0; step < MW_CARE_NEWTON_STEPS; step++) {
        mw_care_gain(B, r, P, K);
        mw_care_closed_loop(A, B, K, Ak);
        if (!mw_care_stable(Ak)) return 0;
        for (int i = 0; i < N; i++)
            for (int j = 0; j < N; j++) Qk[i * N + j] = (i == j ? q[i] : 0.0) + K[i] * r * K[j];
        if (!mw_care_lyapunov(Ak, Qk, X)) return 0;
        for (int k = 0; k < N * N; k++) P[k] = X[k];
    }
    mw_care_gain(B, r, P, K);
    for (int k = 0; k < N * N; k++)
        if (!isfinite(P[k])) return 0;
    mw_care_closed_loop(A, B, K, Ak);
    return mw_care_stable(Ak);
}
