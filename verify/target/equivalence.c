/*
 * On-target equivalence: runs the generated controller, mixer and PX4 conversion on every
 * case of vectors.h (written by hexagen.verify.target from the reference's stratified cases)
 * and prints each output as the bit patterns of its float32 values, one case per line:
 *   C status thrust tau_x tau_y tau_z u_z u_psi u_theta u_phi
 *   M status saturation f1..f6 omega1..omega6 command1..command6 normalised1..6 rotor_momentum
 *   P status x vx y vy z vz theta theta_dot phi phi_dot psi psi_dot
 */
#include <stdint.h>
#include <string.h>

#include "hexa_controller.h"
#include "hexa_mixer.h"
#include "target.h"
#include "vectors.h"

static float f_of(uint32_t bits)
{
    float f;
    memcpy(&f, &bits, sizeof f);
    return f;
}

static void put_f(float f)
{
    uint32_t bits;
    memcpy(&bits, &f, sizeof bits);
    hexa_target_put_hex(bits);
}

static void put_status(char tag, int status)
{
    const char head[3] = {tag, ' ', '\0'};
    hexa_target_puts(head);
    hexa_target_put_hex((uint32_t)status);
}

int hexa_target_main(void)
{
    for (unsigned int k = 0u; k < HEXA_VEC_N_CONTROLLER; ++k) {
        const uint32_t *v = HEXA_VEC_CONTROLLER[k];
        hexa_controller_config_t cfg;
        hexa_state_t x;
        hexa_reference_t r;
        hexa_controller_output_t out;
        float *xs = &x.x;
        for (unsigned int i = 0u; i < 12u; ++i) {
            xs[i] = f_of(v[i]);
        }
        for (unsigned int i = 0u; i < 3u; ++i) {
            r.position[i] = f_of(v[12u + i]);
            r.velocity[i] = f_of(v[15u + i]);
            r.acceleration[i] = f_of(v[18u + i]);
        }
        r.yaw = f_of(v[21]);
        r.yaw_rate = f_of(v[22]);
        (void)hexa_controller_config_init(&cfg); /* the thrust bounds: the rotors' whole range */
        for (unsigned int i = 0u; i < 4u; ++i) {
            cfg.gamma[i] = f_of(v[24u + i]);
        }
        hexa_integrator_t integ;
        (void)hexa_integrator_init(&integ); /* zero action: the integrator is tested on the host */
        const int st = (int)hexa_controller_step(&cfg, &integ, &x, &r, f_of(v[23]), 0u, &out);
        put_status('C', st);
        put_f(out.wrench.thrust);
        for (unsigned int i = 0u; i < 3u; ++i) {
            put_f(out.wrench.torque[i]);
        }
        for (unsigned int i = 0u; i < 4u; ++i) {
            put_f(out.virtual_input[i]);
        }
        hexa_target_puts("\n");
    }
    for (unsigned int k = 0u; k < HEXA_VEC_N_MIXER; ++k) {
        const uint32_t *v = HEXA_VEC_MIXER[k];
        const hexa_wrench_t w = {f_of(v[0]), {f_of(v[1]), f_of(v[2]), f_of(v[3])}};
        hexa_mixer_output_t m;
        const uint32_t lost = (uint32_t)f_of(v[4]); /* 0: the six-rotor mixer */
        const int st = (lost == 0u) ? (int)hexa_mixer_step(&w, &m) : (int)hexa_mixer_step_lost(&w, lost, &m);
        put_status('M', st);
        hexa_target_put_hex(m.saturation);
        for (unsigned int i = 0u; i < 6u; ++i) {
            put_f(m.thrust[i]);
        }
        for (unsigned int i = 0u; i < 6u; ++i) {
            put_f(m.omega[i]);
        }
        for (unsigned int i = 0u; i < 6u; ++i) {
            put_f(m.command[i]);
        }
        for (unsigned int i = 0u; i < 6u; ++i) {
            put_f(m.thrust_normalised[i]);
        }
        put_f(m.rotor_momentum);
        hexa_target_puts("\n");
    }
    for (unsigned int k = 0u; k < HEXA_VEC_N_PX4; ++k) {
        const uint32_t *v = HEXA_VEC_PX4[k];
        float a[12];
        for (unsigned int i = 0u; i < 12u; ++i) {
            a[i] = f_of(v[i]);
        }
        hexa_state_t x;
        const int st = (int)hexa_state_from_px4(&a[0], &a[3], a[6], a[7], a[8], &a[9], &x);
        put_status('P', st);
        const float *xs = &x.x;
        for (unsigned int i = 0u; i < 12u; ++i) {
            put_f(xs[i]);
        }
        hexa_target_puts("\n");
    }
    hexa_target_puts("END\n");
    return 0;
}
