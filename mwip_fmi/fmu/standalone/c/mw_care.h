/* The LQR's Riccati solver (mw_care.c, the twin of mwip_fmi/core/care.py). */
#ifndef MW_CARE_H
#define MW_CARE_H

#define MW_CARE_N 3
#define MW_CARE_SIGN_ITERATIONS 100
#define MW_CARE_SIGN_TOL 1e-10
#define MW_CARE_SCALE_UNTIL 1e-2
#define MW_CARE_NEWTON_STEPS 3

/* K (u = -K x) and P of the LQR for dx/dt = A x + B u with Q = diag(q), R = r (A row-major 3 x 3,
 * B of 3, q of 3, r > 0): 1, or 0 when there is no stabilising solution (K and P then undefined). */
int mw_care(const double *A, const double *B, const double *q, double r, double *K, double *P);

#endif
