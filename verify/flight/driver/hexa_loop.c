/*
 * Closed-loop driver: the generated float32 controller and mixer (exactly the files of a
 * generated folder) flying the CasADi-generated double-precision truth plant.
 *
 * The controller runs every `substeps` plant steps with a zero-order hold on the motor
 * commands; the plant runs RK4 at its own step. The whole flight runs in one call.
 * Verification code, not firmware: it may allocate.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "hexa_controller.h"
#include "hexa_envelope.h"
#include "hexa_mixer.h"
#include "hexa_plant.h"

typedef int (*casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
typedef int (*casadi_work_fn)(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

typedef struct {
    casadi_fn fn;
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
} fn_t;

static int fn_open(fn_t *f, casadi_fn fn, casadi_work_fn work)
{
    casadi_int n_arg, n_res, n_iw, n_w;
    if (work(&n_arg, &n_res, &n_iw, &n_w) != 0) {
        return -1;
    }
    f->fn = fn;
    f->arg = calloc((size_t)n_arg + 1, sizeof *f->arg);
    f->res = calloc((size_t)n_res + 1, sizeof *f->res);
    f->iw = calloc((size_t)n_iw + 1, sizeof *f->iw);
    f->w = calloc((size_t)n_w + 1, sizeof *f->w);
    return (f->arg && f->res && f->iw && f->w) ? 0 : -1;
}

static void fn_close(fn_t *f)
{
    free(f->arg);
    free(f->res);
    free(f->iw);
    free(f->w);
}

/* One plant step (exported for the tests). */
int hexa_plant_step_once(const double *s, const double *w_rotor, const double *omega_cmd,
                         const double *wind, const double *p, double *s_next, double *w_next)
{
    fn_t f;
    int rc = fn_open(&f, hexa_plant_step, hexa_plant_step_work);
    if (rc == 0) {
        f.arg[0] = s; f.arg[1] = w_rotor; f.arg[2] = omega_cmd; f.arg[3] = wind; f.arg[4] = p;
        f.res[0] = s_next; f.res[1] = w_next;
        rc = f.fn(f.arg, f.res, f.iw, f.w, 0);
    }
    fn_close(&f);
    return rc;
}

/* Continuous rigid-body dynamics (exported for the tests). */
int hexa_plant_deriv_once(const double *s, const double *omega, const double *wind,
                          const double *p, double *sdot)
{
    fn_t f;
    int rc = fn_open(&f, hexa_plant_deriv, hexa_plant_deriv_work);
    if (rc == 0) {
        f.arg[0] = s; f.arg[1] = omega; f.arg[2] = wind; f.arg[3] = p;
        f.res[0] = sdot;
        rc = f.fn(f.arg, f.res, f.iw, f.w, 0);
    }
    fn_close(&f);
    return rc;
}

/* Run a plant-only flight with constant rotor speed commands (exported for the tests). */
int hexa_plant_run(int n, const double *p, const double *s0, const double *w0,
                   const double *omega_cmd, const double *wind, double *out_s, double *out_w)
{
    fn_t f;
    double s[12], w[6], sn[12], wn[6];
    int rc = fn_open(&f, hexa_plant_step, hexa_plant_step_work);
    memcpy(s, s0, sizeof s);
    memcpy(w, w0, sizeof w);
    for (int k = 0; k < n && rc == 0; ++k) {
        f.arg[0] = s; f.arg[1] = w; f.arg[2] = omega_cmd; f.arg[3] = wind + 3 * k; f.arg[4] = p;
        f.res[0] = sn; f.res[1] = wn;
        rc = f.fn(f.arg, f.res, f.iw, f.w, 0);
        memcpy(s, sn, sizeof s);
        memcpy(w, wn, sizeof w);
        memcpy(out_s + 12 * k, s, sizeof s);
        memcpy(out_w + 6 * k, w, sizeof w);
    }
    fn_close(&f);
    return rc;
}

static int finite_state(const double *s)
{
    for (int i = 0; i < 12; ++i) {
        if (!isfinite(s[i]) || fabs(s[i]) > 1e6) {
            return 0;
        }
    }
    return 1;
}

/*
 * Fly n_ctrl controller periods. Per period k: measure (paper state from the plant, plus
 * noise[k], optionally the previous period's measurement: delay = 1), controller, mixer,
 * then `substeps` plant steps with the commands held. Commands reach the plant through
 * the ESC characteristic: omega_cmd = omega_max * sqrt(fac u^2 + (1 - fac) u). The
 * integrator starts at zero (hexa_integrator_init); the mixer's Omega and saturation flags
 * of one period feed the controller of the next.
 * envelope (NULL: none, the reference is flown as given): the 10 fields of hexa_envelope_t; the
 * reference is then the setpoint of hexa_shaper_step (started from the plant's first measured
 * state, in mode shape_mode[k] per period, NULL: 0), the envelope's thrust bounds go into the
 * controller's config, and out_ref (11 per period, may be NULL) gets the shaped reference.
 * rotor_failure (NULL: none): {output channel c (1..6), period k_fail, period k_report}: from period
 * k_fail on, the rotor on channel c gives no thrust (its speed held at zero: a lost propeller or a
 * stopped motor); from k_report on, the mixer is told (hexa_mixer_step_lost), latched; with
 * rotor_failure[3] = 1 the mixer is also told what the loss detector finds, as soon as it finds it.
 * The loss detector (hexa_loss_detector_step) runs in every flight on what the controller sees;
 * out_detected (may be NULL) gets the channel it has found by each period, 0: none.
 * Returns the number of periods flown (< n_ctrl when the state became non-finite), or -1.
 */
int hexa_loop_run(int n_ctrl, int substeps, const double *p, const double *s0, const double *w0,
                  const float *ref, const double *wind, const float *noise, int delay,
                  const float *gamma, const int *rotor_channel, double fac, double omega_max,
                  double *out_s, float *out_x, float *out_wrench, float *out_thrust,
                  float *out_cmd, float *out_virtual, double *out_rotor, int *out_status,
                  uint32_t *out_sat, float *out_integral, const float *envelope,
                  const uint32_t *shape_mode, float *out_ref, const int *rotor_failure,
                  uint32_t *out_detected)
{
    fn_t step, meas;
    double s[12], w[6], sn[12], wn[6], xm[12], omega_cmd[6];
    float x_prev[12];
    hexa_controller_config_t cfg;
    hexa_integrator_t integ;
    hexa_controller_output_t u;
    hexa_mixer_output_t m;
    hexa_loss_detector_t det;
    int k = 0;

    if (fn_open(&step, hexa_plant_step, hexa_plant_step_work) != 0 ||
        fn_open(&meas, hexa_plant_measure, hexa_plant_measure_work) != 0) {
        return -1;
    }
    hexa_controller_config_init(&cfg);
    hexa_integrator_init(&integ);
    hexa_loss_detector_reset(&det);
    if (gamma != NULL) {
        for (int i = 0; i < HEXA_NUM_SUBSYSTEMS; ++i) {
            hexa_controller_set_gamma(&cfg, (hexa_subsystem_t)i, gamma[i]);
        }
    }
    hexa_envelope_t env;
    hexa_shaper_t shaper;
    shaper.started = false;
    if (envelope != NULL) {
        memcpy(&env, envelope, sizeof env);
        hexa_envelope_apply(&env, &cfg);
    }
    memcpy(s, s0, sizeof s);
    memcpy(w, w0, sizeof w);
    memcpy(out_s, s, sizeof s);
    float omega_sum = 0.0f;
    uint32_t mixer_sat = 0u;

    for (k = 0; k < n_ctrl; ++k) {
        meas.arg[0] = s;
        meas.res[0] = xm;
        meas.fn(meas.arg, meas.res, meas.iw, meas.w, 0);
        float x_now[12];
        for (int i = 0; i < 12; ++i) {
            x_now[i] = (float)xm[i] + (noise ? noise[12 * k + i] : 0.0f);
        }
        const float *x_used = (delay && k > 0) ? x_prev : x_now;
        hexa_state_t st;
        memcpy(&st, x_used, sizeof st);
        memcpy(x_prev, x_now, sizeof x_prev);
        hexa_reference_t r;
        bool shaped = false; /* the envelope shaped this period's reference: the tracking integrators hold */
        const float *rk = ref + 11 * k;
        memcpy(r.position, rk, 3 * sizeof(float));
        memcpy(r.velocity, rk + 3, 3 * sizeof(float));
        memcpy(r.acceleration, rk + 6, 3 * sizeof(float));
        r.yaw = rk[9];
        r.yaw_rate = rk[10];
        if (envelope != NULL) {
            if (k == 0) {
                hexa_shaper_reset(&shaper, &st);
            }
            const uint32_t mode = shape_mode ? shape_mode[k] : 0u;
            /* a velocity setpoint's position follows the estimate, as hexa_px4_reference makes it */
            if ((mode & HEXA_SHAPE_VELOCITY_XY) != 0u) {
                r.position[0] = st.x;
                r.position[1] = st.y;
            }
            if ((mode & HEXA_SHAPE_VELOCITY_Z) != 0u) {
                r.position[2] = st.z;
            }
            const hexa_reference_t setpoint = r;
            shaped = hexa_shaper_step(&env, &shaper, &setpoint, mode, &r) == HEXA_SATURATED;
        }
        if (out_ref != NULL) {
            memcpy(out_ref + 11 * k, r.position, 3 * sizeof(float));
            memcpy(out_ref + 11 * k + 3, r.velocity, 3 * sizeof(float));
            memcpy(out_ref + 11 * k + 6, r.acceleration, 3 * sizeof(float));
            out_ref[11 * k + 9] = r.yaw;
            out_ref[11 * k + 10] = r.yaw_rate;
        }

        out_status[2 * k] = hexa_controller_step(&cfg, &integ, &st, &r, omega_sum,
                                                 mixer_sat | (shaped ? HEXA_SAT_SHAPED : 0u), &u);
        const float attitude[2] = {st.phi, st.theta};
        const float rates[3] = {st.phi_dot, st.theta_dot, st.psi_dot};
        const uint32_t found = hexa_loss_detector_step(&det, attitude, rates, true);
        if (out_detected != NULL) {
            out_detected[k] = found;
        }
        const bool reported = rotor_failure != NULL && k >= rotor_failure[2];
        const bool flown = rotor_failure != NULL && rotor_failure[3] != 0 && found != 0u;
        out_status[2 * k + 1] = hexa_mixer_step_lost(
            &u.wrench, reported ? (uint32_t)rotor_failure[0] : (flown ? found : 0u), &m);
        hexa_loss_detector_command(&det, m.thrust);
        omega_sum = m.rotor_momentum;
        mixer_sat = m.saturation;
        memcpy(out_integral + 4 * k, integ.action, 4 * sizeof(float));
        memcpy(out_x + 12 * k, x_used, 12 * sizeof(float));
        out_wrench[4 * k] = u.wrench.thrust;
        memcpy(out_wrench + 4 * k + 1, u.wrench.torque, 3 * sizeof(float));
        memcpy(out_thrust + 6 * k, m.thrust, 6 * sizeof(float));
        memcpy(out_cmd + 6 * k, m.command, 6 * sizeof(float));
        memcpy(out_virtual + 4 * k, u.virtual_input, 4 * sizeof(float));
        out_sat[k] = m.saturation;
        for (int i = 0; i < 6; ++i) {
            const double c = (double)m.command[rotor_channel[i] - 1];
            const double rel = fac * c * c + (1.0 - fac) * c;
            omega_cmd[i] = omega_max * sqrt(rel > 0.0 ? rel : 0.0);
        }
        int dead = -1;
        if (rotor_failure != NULL && k >= rotor_failure[1]) {
            for (int i = 0; i < 6; ++i) {
                dead = (rotor_channel[i] == rotor_failure[0]) ? i : dead;
            }
        }
        if (dead >= 0) {
            omega_cmd[dead] = 0.0;
        }
        for (int j = 0; j < substeps; ++j) {
            if (dead >= 0) {
                w[dead] = 0.0;
            }
            step.arg[0] = s; step.arg[1] = w; step.arg[2] = omega_cmd;
            step.arg[3] = wind + 3 * ((size_t)k * (size_t)substeps + (size_t)j); step.arg[4] = p;
            step.res[0] = sn; step.res[1] = wn;
            step.fn(step.arg, step.res, step.iw, step.w, 0);
            memcpy(s, sn, sizeof s);
            memcpy(w, wn, sizeof w);
            if (dead >= 0) {
                w[dead] = 0.0;
            }
        }
        memcpy(out_s + 12 * (k + 1), s, sizeof s);
        memcpy(out_rotor + 6 * k, w, sizeof w);
        if (!finite_state(s)) {
            ++k;
            break;
        }
    }
    fn_close(&step);
    fn_close(&meas);
    return k;
}
