/*
 * libFuzzer target over the whole input of the generated controller and mixer.
 *
 * The input bytes are read as 40 floats (zero-padded): state (12), reference (11), rotor
 * momentum (1), gamma (4), a raw wrench (4) for the mixer, a raw integrator (4) and a reset
 * action (4); the first 12 also feed hexa_state_from_px4, and v[6..9] as a quaternion for
 * hexa_state_from_px4_quat; the bits of the 32nd float are the mixer saturation handed to
 * the controller, which runs three steps with the integrator, from the raw one and from a
 * reset; the PX4 hand-off (hexa_px4.h) gets the reference words as a trajectory_setpoint,
 * the state words as the estimate, and the wrench words for the setpoint normalisation; the
 * rotor-geometry check takes n = the third byte mod 13 rotors, PX from v[0], PY from v[10],
 * KM from v[20], CT from v[28]; the envelope takes v[12..21] raw (its check must bring any words
 * into range, and hexa_envelope_apply's thrust bounds, with raw words v[4], v[5] as a config's,
 * must keep the controller's thrust within the rotors' range), and the shaper runs three steps
 * from the state toward the reference words, in the mode of the fourth byte. Any output that is not
 * finite or leaves its documented limits traps, and so does a status the header does not
 * document. Built with clang -fsanitize=fuzzer,address,undefined (see tests/test_fuzz.py).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "hexa_controller.h"
#include "hexa_envelope.h"
#include "hexa_mixer.h"
#include "hexa_px4.h"

#define CHECK(cond) do { if (!(cond)) { __builtin_trap(); } } while (0)

static int fin(float v) { return v - v == 0.0f; }

/* |action| within the limit the header documents (x-theta, y-phi: scaled by |K - gamma L|,
 * bounded here by the step's own range check), or unchanged. */
static void check_integrator(hexa_status_t st, const hexa_integrator_t *before, const hexa_integrator_t *after)
{
    for (unsigned i = 0; i < HEXA_NUM_SUBSYSTEMS; ++i) {
        if (st < 0) {
            CHECK(memcmp(&before->action[i], &after->action[i], sizeof(float)) == 0); /* untouched */
        } else {
            CHECK(fin(after->action[i]));
        }
    }
#if !HEXA_INTEGRAL_Z
    if (st >= 0) {
        CHECK(memcmp(&before->action[HEXA_SUBSYSTEM_Z], &after->action[HEXA_SUBSYSTEM_Z], sizeof(float)) == 0);
    }
#else
    if (st >= 0 && fabsf(before->action[HEXA_SUBSYSTEM_Z]) <= HEXA_INTEGRAL_LIMIT_Z) {
        CHECK(fabsf(after->action[HEXA_SUBSYSTEM_Z]) <= HEXA_INTEGRAL_LIMIT_Z);
    }
#endif
}

static void check_mixer(hexa_status_t st, const hexa_mixer_output_t *m)
{
    CHECK(st == HEXA_OK || st == HEXA_SATURATED || st == HEXA_ERR_NONFINITE || st == HEXA_ERR_RANGE);
    for (unsigned i = 0; i < HEXA_NUM_ROTORS; ++i) {
        CHECK(fin(m->thrust[i]) && m->thrust[i] >= HEXA_ROTOR_THRUST_MIN_N && m->thrust[i] <= HEXA_ROTOR_THRUST_MAX_N);
        CHECK(fin(m->omega[i]) && m->omega[i] >= 0.0f && m->omega[i] <= HEXA_ROTOR_OMEGA_MAX_RADPS * 1.0001f);
        CHECK(fin(m->command[i]) && m->command[i] >= 0.0f && m->command[i] <= 1.0f);
    }
    CHECK(fin(m->rotor_momentum));
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    float v[40] = {0};
    memcpy(v, data, size < sizeof v ? size : sizeof v);

    hexa_state_t s;
    memcpy(&s, v, sizeof s);
    hexa_reference_t r;
    memcpy(r.position, v + 12, sizeof r.position);
    memcpy(r.velocity, v + 15, sizeof r.velocity);
    memcpy(r.acceleration, v + 18, sizeof r.acceleration);
    r.yaw = v[21];
    r.yaw_rate = v[22];
    hexa_controller_config_t cfg;
    CHECK(hexa_controller_config_init(&cfg) == HEXA_OK);
    for (unsigned i = 0; i < HEXA_NUM_SUBSYSTEMS; ++i) {
        (void)hexa_controller_set_gamma(&cfg, (hexa_subsystem_t)i, v[24 + i]);
        CHECK(cfg.gamma[i] >= 0.0f);
    }
    cfg.gamma[3] = v[27]; /* the step must also survive a raw, unclamped config */

    hexa_controller_output_t out;
    uint32_t mixer_sat;
    memcpy(&mixer_sat, &v[31], sizeof mixer_sat);
    hexa_integrator_t integ;
    memcpy(integ.action, v + 32, sizeof integ.action); /* a raw, unchecked integrator */
    hexa_integrator_t before = integ;
    hexa_status_t st = hexa_controller_step(&cfg, &integ, &s, &r, v[23], mixer_sat, &out);
    CHECK(st == HEXA_OK || st == HEXA_SATURATED || st == HEXA_ERR_NONFINITE || st == HEXA_ERR_RANGE);
    check_integrator(st, &before, &integ);
    const hexa_status_t s_reset = hexa_integrator_reset(&integ, &cfg, v + 36);
    CHECK(s_reset == HEXA_OK || s_reset == HEXA_SATURATED || s_reset == HEXA_ERR_NONFINITE);
    for (unsigned k = 0; k < 2u; ++k) {
        before = integ;
        st = hexa_controller_step(&cfg, &integ, &s, &r, v[23], mixer_sat, &out);
        CHECK(st == HEXA_OK || st == HEXA_SATURATED || st == HEXA_ERR_NONFINITE || st == HEXA_ERR_RANGE);
        check_integrator(st, &before, &integ);
    }
    CHECK(fin(out.wrench.thrust) && out.wrench.thrust >= HEXA_TOTAL_THRUST_MIN_N && out.wrench.thrust <= HEXA_TOTAL_THRUST_MAX_N);
    for (unsigned i = 0; i < 3u; ++i) {
        CHECK(fin(out.wrench.torque[i]) && out.wrench.torque[i] >= -HEXA_TORQUE_LIMIT_NM[i] &&
              out.wrench.torque[i] <= HEXA_TORQUE_LIMIT_NM[i]);
    }
    for (unsigned i = 0; i < HEXA_NUM_SUBSYSTEMS; ++i) {
        CHECK(fin(out.virtual_input[i]));
    }

    hexa_mixer_output_t m;
    check_mixer(hexa_mixer_step(&out.wrench, &m), &m);

    /* the envelope from raw words: checked into range; its thrust bounds, and raw ones, in the config */
    hexa_envelope_t env;
    memcpy(&env, v + 12, sizeof env);
    const hexa_envelope_t env_raw = env;
    const hexa_status_t sv = hexa_envelope_check(&env);
    CHECK(sv == HEXA_OK || sv == HEXA_SATURATED);
    CHECK(env.tilt_max_rad >= HEXA_ENVELOPE_TILT_FLOOR_RAD && env.tilt_max_rad <= HEXA_ENVELOPE_TILT_CEILING_RAD);
    CHECK(env.speed_xy_mps >= HEXA_ENVELOPE_SPEED_FLOOR_MPS && env.speed_xy_mps <= HEXA_ENVELOPE_SPEED_CEILING_MPS);
    CHECK(env.jerk_mps3 >= HEXA_ENVELOPE_JERK_FLOOR_MPS3 && env.jerk_mps3 <= HEXA_ENVELOPE_JERK_CEILING_MPS3);
    CHECK(env.thrust_min >= HEXA_ENVELOPE_THRUST_FLOOR && env.thrust_max <= 1.0f && env.thrust_min < env.thrust_max);
    hexa_controller_config_t cfg_env = cfg;
    CHECK(hexa_envelope_apply(&env_raw, &cfg_env) == sv);
    hexa_integrator_t integ_env;
    (void)hexa_integrator_init(&integ_env);
    for (unsigned k = 0; k < 2u; ++k) {
        if (k == 1u) {
            cfg_env.thrust_min_n = v[4]; /* raw bounds: crossed, non-finite, beyond the rotors */
            cfg_env.thrust_max_n = v[5];
        }
        const hexa_status_t se2 = hexa_controller_step(&cfg_env, &integ_env, &s, &r, v[23], mixer_sat, &out);
        CHECK(se2 == HEXA_OK || se2 == HEXA_SATURATED || se2 == HEXA_ERR_NONFINITE || se2 == HEXA_ERR_RANGE);
        CHECK(fin(out.wrench.thrust) && out.wrench.thrust >= HEXA_TOTAL_THRUST_MIN_N &&
              out.wrench.thrust <= HEXA_TOTAL_THRUST_MAX_N);
        if (k == 0u && se2 >= 0) {
            CHECK(out.wrench.thrust >= cfg_env.thrust_min_n && out.wrench.thrust <= cfg_env.thrust_max_n);
        }
    }
    hexa_shaper_limits_t lim;
    CHECK(hexa_shaper_limits(&env_raw, &lim) == sv);
    CHECK(lim.accel_xy > 0.0f && lim.accel_up > 0.0f && lim.accel_down > 0.0f && lim.jerk > 0.0f);
    hexa_shaper_t sh;
    const hexa_status_t sz = hexa_shaper_reset(&sh, &s);
    CHECK(sz == HEXA_OK || sz == HEXA_ERR_NONFINITE || sz == HEXA_ERR_RANGE);
    const uint32_t mode = (uint32_t)(size > 3 ? data[3] : 0u) & 0x3u;
    for (unsigned k = 0; k < 3u; ++k) {
        hexa_reference_t shaped;
        const hexa_status_t ss = hexa_shaper_step(&env_raw, &sh, &r, mode, &shaped);
        CHECK(ss == HEXA_OK || ss == HEXA_SATURATED || ss == HEXA_ERR_NONFINITE || ss == HEXA_ERR_RANGE);
        for (unsigned i = 0; i < 3u; ++i) {
            CHECK(fin(shaped.position[i]) && fin(shaped.velocity[i]) && fin(shaped.acceleration[i]));
            CHECK(fin(sh.position[i]) && fin(sh.velocity[i]) && fin(sh.acceleration[i]));
        }
        CHECK(fin(shaped.yaw) && fin(shaped.yaw_rate));
        if (ss >= 0 && k > 0u) { /* once running the shaper's own limits hold (float rounding aside) */
            CHECK(sqrtf(sh.velocity[0] * sh.velocity[0] + sh.velocity[1] * sh.velocity[1]) <= lim.speed_xy * 1.0001f);
            CHECK(sh.velocity[2] <= lim.speed_up * 1.0001f && -sh.velocity[2] <= lim.speed_down * 1.0001f);
        }
    }

    hexa_state_t conv;
    const hexa_status_t sc = hexa_state_from_px4(v, v + 3, v[6], v[7], v[8], v + 9, &conv);
    CHECK(sc == HEXA_OK || sc == HEXA_ERR_NONFINITE || sc == HEXA_ERR_RANGE);
    if (sc == HEXA_OK) {
        CHECK(conv.psi >= -3.15f && conv.psi <= 3.15f);
    } else {
        CHECK(conv.x == 0.0f && conv.psi_dot == 0.0f);
    }
    const hexa_wrench_t raw = { v[28], { v[29], v[30], v[31] } };
    check_mixer(hexa_mixer_step(&raw, &m), &m);
    for (unsigned i = 0; i < HEXA_NUM_ROTORS; ++i) {
        CHECK(fin(m.thrust_normalised[i]) && m.thrust_normalised[i] >= 0.0f && m.thrust_normalised[i] <= 1.0f);
    }

    const hexa_status_t sq = hexa_state_from_px4_quat(v, v + 3, v + 6, v + 9, &conv);
    CHECK(sq == HEXA_OK || sq == HEXA_ERR_NONFINITE || sq == HEXA_ERR_RANGE);
    if (sq == HEXA_OK) {
        CHECK(fin(conv.phi) && fin(conv.theta) && fin(conv.psi) && fin(conv.phi_dot) && fin(conv.theta_dot)
              && fin(conv.psi_dot) && conv.psi >= -3.15f && conv.psi <= 3.15f);
    } else {
        CHECK(conv.x == 0.0f && conv.psi_dot == 0.0f);
    }

    /* PX4 hand-off: engage at the state's position, then one reference step */
    hexa_px4_estimate_t est;
    memset(&est, 0, sizeof est);
    est.xy_valid = v[0] > 0.0f;
    est.z_valid = v[1] > 0.0f;
    est.v_xy_valid = v[2] > 0.0f;
    est.v_z_valid = v[3] > 0.0f;
    est.xy_reset_counter = (uint8_t)(size > 0 ? data[0] : 0u);
    est.delta_xy[0] = v[4];
    est.delta_xy[1] = v[5];
    est.delta_z = v[10];
    est.delta_heading = v[11];
    hexa_px4_handoff_t h;
    memset(&h, 0, sizeof h);
    const hexa_status_t se = hexa_px4_engage(&h, v + 24, v[27], &est);
    CHECK(se == HEXA_OK || se == HEXA_ERR_NONFINITE || se == HEXA_ERR_RANGE);
    hexa_px4_setpoint_t sp;
    sp.timestamp_us = (uint64_t)(size > 1 ? data[1] : 0u) * 10000u;
    memcpy(sp.position, v + 12, sizeof sp.position);
    memcpy(sp.velocity, v + 15, sizeof sp.velocity);
    memcpy(sp.acceleration, v + 18, sizeof sp.acceleration);
    sp.yaw = v[21];
    sp.yawspeed = v[22];
    uint32_t flags = 0u;
    hexa_reference_t pr;
    const hexa_status_t sr = hexa_px4_reference(&h, &sp, 1000000u, &est, v + 28, &pr, &flags);
    CHECK(sr == HEXA_OK || sr == HEXA_ERR_NONFINITE || sr == HEXA_ERR_RANGE);
    if (sr == HEXA_OK) {
        for (unsigned i = 0; i < 3u; ++i) {
            CHECK(fin(pr.position[i]) && fin(pr.velocity[i]) && fin(pr.acceleration[i]));
        }
        CHECK(fin(pr.yaw) && pr.yaw >= -3.15f && pr.yaw <= 3.15f && fin(pr.yaw_rate));
    }
    const uint32_t sat = hexa_px4_allocator_saturation(v[0] > 0.0f, v + 12, v[1] > 0.0f, v + 15);
    CHECK((sat & ~(uint32_t)0x7F8u) == 0u); /* only the directional HEXA_SAT_* bits */
    float thrust_body[3];
    float torque_body[3];
    const hexa_status_t sn = hexa_px4_setpoints(&raw, thrust_body, torque_body);
    CHECK(sn == HEXA_OK || sn == HEXA_SATURATED || sn == HEXA_ERR_NONFINITE);
    CHECK(thrust_body[2] >= -1.0f && thrust_body[2] <= 0.0f);
    for (unsigned i = 0; i < 3u; ++i) {
        CHECK(fin(torque_body[i]) && torque_body[i] >= -1.0f && torque_body[i] <= 1.0f);
    }

    /* rotor-geometry check: up to 12 rotors from overlapping windows of the words */
    const uint32_t n_rotors = (uint32_t)(size > 2 ? data[2] : 0u) % (HEXA_PX4_MAX_ROTORS + 1u);
    float shape[3];
    const hexa_status_t sg = hexa_px4_check_geometry(n_rotors, v, v + 10, v + 20, v + 28, shape);
    CHECK(sg == HEXA_OK || sg == HEXA_ERR_NONFINITE || sg == HEXA_ERR_RANGE);
    CHECK(fin(shape[0]) && fin(shape[1]) && fin(shape[2]));
    if (sg == HEXA_ERR_NONFINITE || n_rotors == 0u) {
        CHECK(shape[0] == 0.0f && shape[1] == 0.0f && shape[2] == 0.0f);
    }
    if (sg == HEXA_OK) {
        static const float design[3] = { HEXA_PX4_SHAPE_ROLL_PITCH, HEXA_PX4_SHAPE_YAW, HEXA_PX4_SHAPE_THRUST };
        CHECK(n_rotors == HEXA_NUM_ROTORS);
        for (unsigned i = 0; i < 3u; ++i) {
            CHECK(fabsf(shape[i] - design[i]) <= HEXA_PX4_SHAPE_TOLERANCE * design[i]);
        }
    }
    return 0;
}
