/**
 * @file sih_wind_params.c
 *
 * The parameters of the wind hexagen's test modules put into PX4's SIH (hexagen's
 * verify/px4/sih_wind.py). Defined here, in the SITL-only test relay, so that only SITL knows them:
 * a NuttX board that builds SIH keeps its own parameters and flash (SIH's wind code is SITL-only).
 * PX4's parameter generator reads the PARAM_DEFINE_* of every enabled module's .c files; this one
 * is not compiled.
 */

/**
 * Wind toward north (hexagen, test builds)
 *
 * The air's velocity north (the direction it blows toward).
 * Drag acts on the vehicle's velocity relative to the air. Installed by hexagen's test modules.
 *
 * @unit m/s
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_WIND_N, 0.0f);

/**
 * Wind toward east (hexagen, test builds)
 *
 * The air's velocity east (the direction it blows toward).
 *
 * @unit m/s
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_WIND_E, 0.0f);

/**
 * Quadratic drag along body x (hexagen, test builds)
 *
 * 1/2 rho CdA along the body x axis: the force on that axis
 * is -SIH_KDV2_X |u| u for the air-relative velocity u along it.
 *
 * @min 0.0
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_KDV2_X, 0.0f);

/**
 * Quadratic drag along body y (hexagen, test builds)
 *
 * 1/2 rho CdA along the body y axis.
 *
 * @min 0.0
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_KDV2_Y, 0.0f);

/**
 * Quadratic drag along body z (hexagen, test builds)
 *
 * 1/2 rho CdA along the body z axis.
 *
 * @min 0.0
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_KDV2_Z, 0.0f);

/**
 * Dryden gust intensity (hexagen, test builds)
 *
 * The wind speed at 20 ft of MIL-F-8785C's low-altitude
 * Dryden turbulence (sigma_w = 0.1 W20); 0: no gusts.
 *
 * @unit m/s
 * @min 0.0
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_GUST_W20, 0.0f);

/**
 * Altitude of the gusts' scales (hexagen, test builds)
 *
 * The altitude MIL-F-8785C's intensities and
 * scale lengths are taken at (clamped to 10-1000 ft).
 *
 * @unit m
 * @min 0.0
 * @decimal 3
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_GUST_ALT, 3.0f);

/**
 * Seed of the gusts (hexagen, test builds)
 *
 * The seed of the gusts' white noise: the same gusts for the
 * same seed.
 *
 * @group Simulation In Hardware
 */
PARAM_DEFINE_INT32(SIH_GUST_SEED, 1);
