/*
 * Instructions per call on the Cortex-M4F, run under qemu-system-arm -icount shift=0 (virtual
 * time advances 1 ns per executed instruction; SysTick counts that time on the processor
 * clock). Every measurement is the same loop of HEXA_BENCH_STEPS calls over a sweep of states
 * around the paper's circle; an identical loop without the call is subtracted, and a loop of
 * a known number of instructions calibrates instructions per SysTick tick. Prints
 * "name ticks" lines for hexagen.verify.bench to turn into instructions per call.
 */
#include <stdint.h>
#include <string.h>

#include "hexa_controller.h"
#include "hexa_mixer.h"
#include "target.h"
#ifdef HEXA_BENCH_CASADI
/* CasADi's generated entry points (their two headers cannot both be included: each defines
 * casadi_real its own way). casadi_int is CasADi's default, long long int. */
typedef long long int casadi_int;
int hexa_casadi_law_double(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int hexa_casadi_law_double_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int hexa_casadi_law_float(const float **arg, float **res, casadi_int *iw, float *w, int mem);
int hexa_casadi_law_float_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
#endif

#define HEXA_BENCH_STEPS 2000
#define HEXA_BENCH_CAL_LOOPS 200000u

static volatile float sink;

static void put_ticks(const char *name, uint32_t ticks)
{
    hexa_target_puts(name);
    hexa_target_puts(" ");
    hexa_target_put_hex(ticks);
    hexa_target_puts("\n");
}

static void sweep(int k, hexa_state_t *x)
{
    const float a = (float)(k % 1000) * 0.001f;
    x->x = a;
    x->theta = 0.1f * a;
    x->phi = -0.05f * a;
    x->psi_dot = 0.01f * a;
}

/* Two Thumb-2 instructions per iteration (subs, bne). */
static uint32_t calibrate(void)
{
    uint32_t n = HEXA_BENCH_CAL_LOOPS;
    hexa_target_ticks_start();
    __asm__ volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
    return hexa_target_ticks();
}

#define HEXA_BENCH_LOOP(NAME, BODY)                                                                \
    do {                                                                                           \
        hexa_target_ticks_start();                                                                 \
        for (int k = 0; k < HEXA_BENCH_STEPS; ++k) {                                               \
            sweep(k, &x);                                                                          \
            BODY;                                                                                  \
            sink += u.wrench.thrust + m.command[0];                                                \
        }                                                                                          \
        put_ticks(NAME, hexa_target_ticks());                                                      \
    } while (0)

int hexa_target_main(void)
{
    hexa_controller_config_t cfg;
    hexa_integrator_t integ;
    hexa_controller_output_t u;
    hexa_mixer_output_t m;
    memset(&u, 0, sizeof u);
    memset(&m, 0, sizeof m);
    hexa_state_t x = {0.0f, 0.0f, 0.0f, 0.0f, 3.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
    const hexa_reference_t r = {{4.0f, 0.0f, 3.0f}, {0.0f, 0.36f, 0.0f}, {0.0f, 0.0f, 0.0f}, 0.0f, 0.0f};
    (void)hexa_controller_config_init(&cfg);
    (void)hexa_integrator_init(&integ);

    hexa_target_puts("steps ");
    hexa_target_put_hex(HEXA_BENCH_STEPS);
    hexa_target_puts("\n");
    put_ticks("calibration", calibrate());
    HEXA_BENCH_LOOP("empty", (void)0);
    HEXA_BENCH_LOOP("controller", (void)hexa_controller_step(&cfg, &integ, &x, &r, m.rotor_momentum, m.saturation, &u));
    HEXA_BENCH_LOOP("controller+mixer", {
        (void)hexa_controller_step(&cfg, &integ, &x, &r, m.rotor_momentum, m.saturation, &u);
        (void)hexa_mixer_step(&u.wrench, &m);
    });
    {
        /* the loss detector as a module runs it, one step and one command per period, in the air */
        hexa_loss_detector_t det;
        float attitude[2];
        float rates[3];
        hexa_loss_detector_reset(&det);
        HEXA_BENCH_LOOP("controller+mixer+detector", {
            (void)hexa_controller_step(&cfg, &integ, &x, &r, m.rotor_momentum, m.saturation, &u);
            attitude[0] = x.phi;
            attitude[1] = x.theta;
            rates[0] = x.phi_dot;
            rates[1] = x.theta_dot;
            rates[2] = x.psi_dot;
            sink += (float)hexa_loss_detector_step(&det, attitude, rates, true);
            (void)hexa_mixer_step(&u.wrench, &m);
            hexa_loss_detector_command(&det, m.thrust);
        });
    }
#ifdef HEXA_BENCH_CASADI
    {
        double xd[12], rd[11], omd = 0.0, gd[4], fd[6], cd[6], wd[512];
        float xf[12], rf[11], omf = 0.0f, gf[4], ff[6], cf[6], wf[512];
        casadi_int iw[8];
        const double *argd[4] = {xd, rd, &omd, gd};
        double *resd[2] = {fd, cd};
        const float *argf[4] = {xf, rf, &omf, gf};
        float *resf[2] = {ff, cf};
        casadi_int sz_arg, sz_res, sz_iw, sz_w;
        (void)hexa_casadi_law_double_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
        if (sz_w > 512 || sz_iw > 8 || sz_arg > 4 || sz_res > 2) {
            return 3;
        }
        (void)hexa_casadi_law_float_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
        if (sz_w > 512 || sz_iw > 8 || sz_arg > 4 || sz_res > 2) {
            return 3;
        }
        const float rr[11] = {4.0f, 0.0f, 3.0f, 0.0f, 0.36f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};
        for (int i = 0; i < 11; ++i) {
            rd[i] = (double)rr[i];
            rf[i] = rr[i];
        }
        for (int i = 0; i < 4; ++i) {
            gd[i] = (double)cfg.gamma[i];
            gf[i] = cfg.gamma[i];
        }
        const float *xs = &x.x;
        HEXA_BENCH_LOOP("casadi-double", {
            for (int i = 0; i < 12; ++i) {
                xd[i] = (double)xs[i];
            }
            (void)hexa_casadi_law_double(argd, resd, iw, wd, 0);
            m.command[0] = (float)cd[0];
        });
        HEXA_BENCH_LOOP("casadi-double-copy", {
            for (int i = 0; i < 12; ++i) {
                xd[i] = (double)xs[i];
            }
            m.command[0] = (float)cd[0];
        });
        HEXA_BENCH_LOOP("casadi-float", {
            for (int i = 0; i < 12; ++i) {
                xf[i] = xs[i];
            }
            (void)hexa_casadi_law_float(argf, resf, iw, wf, 0);
            m.command[0] = cf[0];
        });
        HEXA_BENCH_LOOP("casadi-float-copy", {
            for (int i = 0; i < 12; ++i) {
                xf[i] = xs[i];
            }
            m.command[0] = cf[0];
        });
    }
#endif
    hexa_target_puts("END\n");
    return 0;
}
