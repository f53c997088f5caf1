/*
 * Pendulum-cart reference model: physics (see pendulum_cart.h and the module
 * docstring of model/pendulum_cart.py, which is the specification).
 */
#include <math.h>

#include "pendulum_cart.h"

void pc_default_params(pc_params *p)
{
    p->l = PC_DEFAULT_L;
    p->m = PC_DEFAULT_M_PEND;
    p->M = PC_DEFAULT_M_CART;
    p->g = PC_DEFAULT_G;
    p->d = PC_DEFAULT_D;
}

int pc_check_params(const pc_params *p)
{
    if (!isfinite(p->l) || !isfinite(p->m) || !isfinite(p->M) || !isfinite(p->g) || !isfinite(p->d))
        return -1;
    if (p->l <= 0.0 || p->m <= 0.0 || p->M < 0.0 || p->g <= 0.0 || p->d < 0.0)
        return -1;
    return 0;
}

double pc_omega(const pc_params *p)
{
    return sqrt(p->g / p->l);
}

static double theta_ddot(const pc_params *p, double theta, double theta_dot, double a)
{
    const double zeta = p->d / (p->m * p->l * p->l); /* 1/s */
    return (p->g * sin(theta) - a * cos(theta)) / p->l - zeta * theta_dot;
}

void pc_derivatives(const pc_params *p, const double s[PC_NX], double a, double ds[PC_NX])
{
    ds[0] = s[1];
    ds[1] = a;
    ds[2] = s[3];
    ds[3] = theta_ddot(p, s[2], s[3], a);
}

double pc_cart_force(const pc_params *p, const double s[PC_NX], double a)
{
    const double th = s[2], thd = s[3];
    const double thdd = theta_ddot(p, th, thd, a);
    return (p->M + p->m) * a + p->m * p->l * (cos(th) * thdd - sin(th) * thd * thd);
}

double pc_mass_position(const pc_params *p, const double s[PC_NX])
{
    return s[0] + p->l * sin(s[2]);
}

double pc_capture_point(const pc_params *p, const double s[PC_NX])
{
    const double c = cos(s[2]);
    return p->l * tan(s[2]) + p->l * s[3] / (c * c) / pc_omega(p);
}

void pc_integrate_rk4(const pc_params *p, double s[PC_NX], double a0, double a1, double H, int n)
{
    const double h = H / n;
    double k1[PC_NX], k2[PC_NX], k3[PC_NX], k4[PC_NX], tmp[PC_NX];
    int i, j;

    for (i = 0; i < n; i++) {
        const double t = i * h;
        const double a_start = a0 + a1 * t;
        const double a_mid = a0 + a1 * (t + 0.5 * h);
        const double a_end = a0 + a1 * (t + h);

        pc_derivatives(p, s, a_start, k1);
        for (j = 0; j < PC_NX; j++) tmp[j] = s[j] + 0.5 * h * k1[j];
        pc_derivatives(p, tmp, a_mid, k2);
        for (j = 0; j < PC_NX; j++) tmp[j] = s[j] + 0.5 * h * k2[j];
        pc_derivatives(p, tmp, a_mid, k3);
        for (j = 0; j < PC_NX; j++) tmp[j] = s[j] + h * k3[j];
        pc_derivatives(p, tmp, a_end, k4);
        for (j = 0; j < PC_NX; j++) s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
    }
}
