/*
 * Pendulum-cart reference model, C implementation (the physics only, no FMI).
 *
 * The same equations, parameter names and defaults as model/pendulum_cart.py
 * (the Python module docstring is the specification):
 *
 *   state s = [x (m), v (m/s), theta (rad, + = leaning forward), theta_dot (rad/s)]
 *   input a = cart acceleration (m/s^2)
 *   l theta'' = g sin(theta) - a cos(theta) - (d / (m l)) theta_dot
 *   F = (M + m) a + m l (cos(theta) theta'' - sin(theta) theta_dot^2)   (N)
 *
 * The value references (PC_VR_*) and the GUID are read by plant/fmu/build.py when
 * it writes modelDescription.xml, so this header is their single source.
 * Change PC_GUID whenever the variable interface changes.
 */
#ifndef PENDULUM_CART_H
#define PENDULUM_CART_H

#define PC_MODEL_IDENTIFIER "PendulumCart"
#define PC_GUID "{9d4d58c1-7cb8-41c0-8cbc-7f76196f5066}"

#define PC_NX 4

/* value references */
#define PC_VR_X            0   /* m       state: cart position              */
#define PC_VR_V            1   /* m/s     state: cart velocity              */
#define PC_VR_THETA        2   /* rad     state: pendulum angle             */
#define PC_VR_THETA_DOT    3   /* rad/s   state: pendulum rate              */
#define PC_VR_DER_X        4   /* m/s     der(x)                            */
#define PC_VR_DER_V        5   /* m/s2    der(v)                            */
#define PC_VR_DER_THETA    6   /* rad/s   der(theta)                        */
#define PC_VR_DER_THETA_DOT 7  /* rad/s2  der(theta_dot)                    */
#define PC_VR_A            8   /* m/s2    input: cart acceleration          */
#define PC_VR_F            9   /* N       output: force on the cart         */
#define PC_VR_X_MASS       10  /* m       output: x + l sin(theta)          */
#define PC_VR_XI           11  /* m       output: capture point / step corr. */
#define PC_VR_L            12  /* m       parameter                         */
#define PC_VR_M_PEND       13  /* kg      parameter m                       */
#define PC_VR_M_CART       14  /* kg      parameter M                       */
#define PC_VR_G            15  /* m/s2    parameter                         */
#define PC_VR_D            16  /* N.m.s/rad parameter                       */
#define PC_VR_OMEGA        17  /* 1/s     calculated parameter sqrt(g/l)    */
#define PC_VR_CS_STEP      18  /* s       parameter: CS internal RK4 step   */
#define PC_N_VR            19

/* defaults (identical to PendulumCartParams in pendulum_cart.py) */
#define PC_DEFAULT_L       0.45
#define PC_DEFAULT_M_PEND  4.0
#define PC_DEFAULT_M_CART  2.5
#define PC_DEFAULT_G       9.81
#define PC_DEFAULT_D       0.0
#define PC_DEFAULT_CS_STEP 1e-4

typedef struct {
    double l;   /* m */
    double m;   /* kg, pendulum */
    double M;   /* kg, cart */
    double g;   /* m/s^2 */
    double d;   /* N m s / rad */
} pc_params;

/* fills p with the defaults above */
void pc_default_params(pc_params *p);

/* 0 if the parameters are physical (l > 0, m > 0, M >= 0, g > 0, d >= 0, finite) */
int pc_check_params(const pc_params *p);

/* sqrt(g/l), 1/s */
double pc_omega(const pc_params *p);

/* ds = d/dt s for the cart acceleration a */
void pc_derivatives(const pc_params *p, const double s[PC_NX], double a, double ds[PC_NX]);

/* force on the cart (N) that realises the acceleration a */
double pc_cart_force(const pc_params *p, const double s[PC_NX], double a);

/* horizontal position of the pendulum mass x + l sin(theta), m */
double pc_mass_position(const pc_params *p, const double s[PC_NX]);

/* capture point l tan(theta) + l theta_dot / (omega cos^2(theta)), m (h = l) */
double pc_capture_point(const pc_params *p, const double s[PC_NX]);

/*
 * Advance s over [0, H] with n classical RK4 steps, the input following
 * a(t) = a0 + a1 t (t relative to the start of the interval; a1 in m/s^3).
 */
void pc_integrate_rk4(const pc_params *p, double s[PC_NX], double a0, double a1, double H, int n);

#endif /* PENDULUM_CART_H */
