/*
 * Host timing of the generated controller and mixer, free of ctypes overhead:
 * n calls on a sweep of states around the paper's circle; returns nanoseconds per call
 * of controller + mixer together.
 */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "hexa_controller.h"
#include "hexa_mixer.h"

double hexa_bench_ns(int n)
{
    hexa_controller_config_t cfg;
    hexa_integrator_t integ;
    hexa_controller_output_t u;
    hexa_mixer_output_t m;
    uint32_t sat = 0u;
    hexa_state_t x = {0};
    hexa_reference_t r = {{4.0f, 0.0f, 3.0f}, {0.0f, 0.36f, 0.0f}, {0.0f, 0.0f, 0.0f}, 0.0f, 0.0f};
    struct timespec t0, t1;
    volatile float sink = 0.0f;
    hexa_controller_config_init(&cfg);
    hexa_integrator_init(&integ);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < n; ++k) {
        const float a = (float)(k % 1000) * 0.001f;
        x.x = a;
        x.theta = 0.1f * a;
        x.phi = -0.05f * a;
        x.psi_dot = 0.01f * a;
        hexa_controller_step(&cfg, &integ, &x, &r, 0.0f, sat, &u);
        hexa_mixer_step(&u.wrench, &m);
        sat = m.saturation;
        sink += m.command[0];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    (void)sink;
    return ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / n;
}
