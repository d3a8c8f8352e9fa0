/*
 * Hand-written C reference of the plant, for the code-generation benchmark only
 * (benchmarks/bench_codegen.py): Eqs. (1)-(6) with the exact geometry (3)-(5), written the way
 * a person would, using d xi_1/d x_n = cos(alpha_1) and d xi_2/d x_n = -cos(alpha_2) (the
 * projection convention of derivation/geometry.py) instead of the expanded derivative.  Same
 * calling data as cabledamp_plant_ode: x[6], u[2], d[3], p[19] in the parameter file's order.
 */
#include <math.h>

void reference_plant_ode(const double *x, const double *u, const double *d, const double *p, double *xdot);
void reference_plant_step(const double *x, const double *u, const double *d, const double *p, double h,
                          int substeps, double *x_next);
enum { M, K, B, K_L, B_L, I_1, I_2, B_M1, B_M2, K_T1, K_T2, R, R_1, R_2, Y_N, Y_1, Y_2, DX_1, DX_2 };

void reference_plant_ode(const double *x, const double *u, const double *d, const double *p, double *xdot) {
    const double xn = x[0], phi1 = x[1], phi2 = x[2], xdn = x[3], phid1 = x[4], phid2 = x[5];
    /* Eq. (4): free lengths and cable angles, at x_n and at the reference x_n = 0 */
    const double h1 = p[Y_N] - p[Y_1], c1 = p[R_1] - p[R];
    const double h2 = p[Y_N] - p[Y_2], c2 = p[R_2] - p[R];
    const double a1 = xn + p[DX_1], a2 = p[DX_2] - xn;
    const double L1 = sqrt(a1 * a1 + h1 * h1 - c1 * c1);
    const double L2 = sqrt(a2 * a2 + h2 * h2 - c2 * c2);
    const double L10 = sqrt(p[DX_1] * p[DX_1] + h1 * h1 - c1 * c1);
    const double L20 = sqrt(p[DX_2] * p[DX_2] + h2 * h2 - c2 * c2);
    const double al1 = atan(h1 / a1) + atan(c1 / L1), al10 = atan(h1 / p[DX_1]) + atan(c1 / L10);
    const double al2 = atan(h2 / a2) + atan(c2 / L2), al20 = atan(h2 / p[DX_2]) + atan(c2 / L20);
    const double ca1 = cos(al1), ca2 = cos(al2);
    /* Eqs. (3), (5): extensions and their rates */
    const double xi1 = L1 - L10 + c1 * (al1 - al10) + phi1 * p[R_1];
    const double xi2 = L2 - L20 + c2 * (al2 - al20) - phi2 * p[R_2];
    const double xid1 = ca1 * xdn + p[R_1] * phid1;
    const double xid2 = -ca2 * xdn - p[R_2] * phid2;
    /* Eq. (2): cable forces and beam force; Eq. (6): drive torques */
    const double F1 = (p[K_L] * xi1 + p[B_L] * xid1) / L1;
    const double F2 = (p[K_L] * xi2 + p[B_L] * xid2) / L2;
    const double F = p[K] * (xn - d[0]) + p[B] * (xdn - d[1]);
    /* Eq. (1) */
    xdot[0] = xdn;
    xdot[1] = phid1;
    xdot[2] = phid2;
    xdot[3] = (-F + F2 * ca2 - F1 * ca1 + d[2]) / p[M];
    xdot[4] = (p[K_T1] * u[0] - F1 * p[R_1] - p[B_M1] * phid1) / p[I_1];
    xdot[5] = (p[K_T2] * u[1] + F2 * p[R_2] - p[B_M2] * phid2) / p[I_2];
}

void reference_plant_step(const double *x, const double *u, const double *d, const double *p, double h,
                          int substeps, double *x_next) {
    double z[6], k1[6], k2[6], k3[6], k4[6], tmp[6];
    const double dt = h / substeps;
    int i, n;
    for (i = 0; i < 6; ++i) z[i] = x[i];
    for (n = 0; n < substeps; ++n) {
        reference_plant_ode(z, u, d, p, k1);
        for (i = 0; i < 6; ++i) tmp[i] = z[i] + dt / 2 * k1[i];
        reference_plant_ode(tmp, u, d, p, k2);
        for (i = 0; i < 6; ++i) tmp[i] = z[i] + dt / 2 * k2[i];
        reference_plant_ode(tmp, u, d, p, k3);
        for (i = 0; i < 6; ++i) tmp[i] = z[i] + dt * k3[i];
        reference_plant_ode(tmp, u, d, p, k4);
        for (i = 0; i < 6; ++i) z[i] += dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
    }
    for (i = 0; i < 6; ++i) x_next[i] = z[i];
}
