"""The vehicle SIH flies in a test tree: the airframe hexagen generated, not PX4's `sihsim_hex`.

PX4's SIH (main 02e73e3b, ``src/modules/simulation/simulator_sih/sih.cpp``) models its hexacopter
as a fixed Hexa-X: rotor i at 30 + 60 i degrees, alternating spins, thrust linear in the motor
command (T = SIH_T_MAX u). hexagen's airframes are not that vehicle: `s550-tuned` is a Hexa-+ with
its own channel order, and its props follow PX4's thrust curve THR_MDL_FAC = 0.3. Booting PX4's
SIH airframe (10044) flew hexagen's law on another geometry, which the allocator route hides (the
allocator mixes for whatever CA_ROTOR* says) and the direct route does not.

So `hexagen px4 install --test-modules` (test builds only, as the test relay) installs:

- **SIH's hexacopter, generalised** (`patch_sih`): rotor i, on output channel i + 1, sits in the
  direction of CA_ROTORi_PX/PY (FRD) at SIH_L_ROLL / SIH_L_PITCH from the centre and spins as the
  sign of CA_ROTORi_KM (> 0 counter-clockwise, PX4's convention), read once at SIH's first step:
  the vehicle is what the airframe booted, and a parameter changed later moves no rotor (a test
  that sets another layout in flight changes what PX4 believes, not the vehicle). Its thrust and
  yaw torque follow the thrust curve SIH_T_FAC: f / f_max = fac u^2 + (1 - fac) u, SIH's linear
  rotor at 0 (its default). With PX4's own SIH airframe (unit Hexa-X, KM +-0.05) and SIH_T_FAC 0
  the terms are SIH's own, so a stock boot flies as before.
- **a SITL airframe** (`sitl_airframe`) ``init.d-posix/airframes/<id>_hexagen_<name>`` that
  turns on SIH's simulated sensors and vehicle type, as PX4's 10044, and then runs the generated
  ROMFS airframe itself (its CA_ROTOR*, output functions, THR_MDL_FAC, MPC_THR_HOVER, HEXA_EN):
  PX4_SIM_MODEL=hexagen_<name> boots it (`SIHSession`).

SIH's thrust curve: the SIH setup sets SIH_T_FAC to the airframe's `thrust_model_factor` (the
props' curve the airframe file states, as it sets SIH_MASS from its mass) and leaves THR_MDL_FAC
at the airframe's value, so PX4's output stage inverts the curve the simulated props have. Before
this, SIH's linear props were flown with THR_MDL_FAC forced to 0, a vehicle other than the one
the airframe describes.

- **wind**: drag on the velocity relative to the air, a steady wind and seeded Dryden gusts
  (`sih_wind`; its parameters SIH_WIND_N/E, SIH_KDV2_X/Y/Z, SIH_GUST_* are defined by the SITL-only
  test relay; all zero: SIH as before).
"""

from __future__ import annotations

from pathlib import Path

SIH_CPP = "src/modules/simulation/simulator_sih/sih.cpp"
SIH_PARAMS = "src/modules/simulation/simulator_sih/sih_params.c"
POSIX_AIRFRAMES = "ROMFS/px4fmu_common/init.d-posix/airframes"
POSIX_ANCHOR = "\t10044_sihsim_hex\n"

MARK = "// hexagen (test builds): the airframe's own rotors"

TERMS = (
    "\t\t_T_B = Vector3f(0.0f, 0.0f, -_T_MAX * (+_u[0] + _u[1] + _u[2] + _u[3] + _u[4] + _u[5]));\n"
    "\t\t_Mt_B = Vector3f(_L_ROLL * _T_MAX * (-.5f * _u[0] - _u[1] - .5f * _u[2] + .5f * _u[3] + _u[4]"
    " + .5f * _u[5]),\n"
    "\t\t\t\t _L_PITCH * _T_MAX * (M_SQRT3_F / 2.f) * (+_u[0] - _u[2] - _u[3] + _u[5]),\n"
    "\t\t\t\t _Q_MAX * (+_u[0] - _u[1] + _u[2] - _u[3] + _u[4] - _u[5]));\n"
)
"""SIH's fixed Hexa-X, the terms the patch replaces (PX4 main 02e73e3b)."""

TERMS_PATCHED = (f"#if defined(__PX4_POSIX) {MARK} (hexagen_rotors above; SITL only)\n"
                 "\t\thexagen_rotors(_u, _T_MAX, _Q_MAX, _L_ROLL, _L_PITCH, _T_B, _Mt_B);\n"
                 "#else\n" + TERMS + "#endif\n")

FORCES_ANCHOR = "void Sih::parameters_updated()\n"

HELPER = f"""#if defined(__PX4_POSIX) // SITL only: a board built from this tree flies SIH's own terms
{MARK}, in place of SIH's fixed Hexa-X
// (installed by hexagen's test modules; see hexagen's verify/px4/sih_vehicle.py). Rotor i, on output
// channel i + 1, points from the centre as CA_ROTORi_PX/PY (FRD) and spins as the sign of
// CA_ROTORi_KM, read once at the first step; SIH_L_ROLL / SIH_L_PITCH scale its arm, SIH_T_FAC
// curves its thrust. PX4's own SIH airframe with SIH_T_FAC 0 gives SIH's own terms.
static float hexagen_thrust_factor = 0.f;

static void hexagen_rotors(const float u[], float t_max, float q_max, float l_roll, float l_pitch,
				matrix::Vector3f &thrust, matrix::Vector3f &moment)
{{
	static float layout[6][3] {{}}; // x / r, y / r, spin (+1 counter-clockwise)
	static bool read = false;

	if (!read) {{
		float r = 0.f;
		bool ok = true;
		int32_t count = 0;
		param_get(param_find("CA_ROTOR_COUNT"), &count);

		for (int i = 0; i < 6; i++) {{
			char key[20];
			float v[3] {{NAN, NAN, NAN}};
			const char *names[3] {{"PX", "PY", "KM"}};

			for (int k = 0; k < 3; k++) {{
				snprintf(key, sizeof(key), "CA_ROTOR%d_%s", i, names[k]);
				ok = ok && param_get(param_find(key), &v[k]) == PX4_OK && PX4_ISFINITE(v[k]);
			}}

			layout[i][0] = v[0];
			layout[i][1] = v[1];
			layout[i][2] = (v[2] >= 0.f) ? 1.f : -1.f;
			r += sqrtf(v[0] * v[0] + v[1] * v[1]) / 6.f;
		}}

		ok = ok && count == 6 && r > 0.f;

		for (int i = 0; i < 6; i++) {{ // SIH's own Hexa-X where the airframe gives no hexacopter
			const float a = M_PI_F / 6.f + i * M_PI_F / 3.f;
			layout[i][0] = ok ? layout[i][0] / r : cosf(a);
			layout[i][1] = ok ? layout[i][1] / r : sinf(a);
			layout[i][2] = ok ? layout[i][2] : ((i % 2 == 0) ? 1.f : -1.f);
		}}

		PX4_INFO("hexagen SIH: rotors of %s", ok ? "CA_ROTOR*" : "SIH's Hexa-X (no six CA_ROTOR* entries)");
		read = true;
	}}

	const float fac = hexagen_thrust_factor;
	thrust.zero();
	moment.zero();

	for (int i = 0; i < 6; i++) {{
		const float f = fac * u[i] * u[i] + (1.f - fac) * u[i]; // thrust / SIH_T_MAX
		thrust(2) -= t_max * f;
		moment(0) -= l_roll * t_max * f * layout[i][1];
		moment(1) += l_pitch * t_max * f * layout[i][0];
		moment(2) += q_max * f * layout[i][2];
	}}
}}
#endif

"""

PARAMS_ANCHOR = "\t_T_TAU = _sih_thrust_tau.get();\n"
PARAMS_LINE = ("#if defined(__PX4_POSIX) // hexagen (test builds): the rotors' thrust curve\n"
               "\tparam_get(param_find(\"SIH_T_FAC\"), &hexagen_thrust_factor);\n#endif\n")

PARAM_DEFINE = """
/**
 * Thrust curve of SIH's hexacopter rotors (hexagen, test builds)
 *
 * A rotor's thrust over SIH_T_MAX is fac u^2 + (1 - fac) u for motor command u, the curve PX4's
 * THR_MDL_FAC describes; 0 is SIH's linear rotor. Installed by hexagen's test modules.
 *
 * @min 0.0
 * @max 1.0
 * @decimal 2
 * @group Simulation In Hardware
 */
PARAM_DEFINE_FLOAT(SIH_T_FAC, 0.0f);
"""


class SIHPatchError(RuntimeError):
    pass


def check(tree: Path) -> None:
    """SIHPatchError naming the first file the patch cannot anchor in (nothing written)."""
    tree = Path(tree)
    from hexagen.verify.px4 import sih_wind

    checks = [(SIH_CPP, (TERMS, MARK)), (SIH_CPP, (FORCES_ANCHOR,)), (SIH_CPP, (PARAMS_ANCHOR,)), *sih_wind.anchors(),
              (SIH_PARAMS, ("PARAM_DEFINE_FLOAT(SIH_MASS",)), (f"{POSIX_AIRFRAMES}/CMakeLists.txt", (POSIX_ANCHOR,))]
    for rel, anchors in checks:
        path = tree / rel
        text = path.read_text() if path.is_file() else None
        if text is None or not any(a in text for a in anchors):
            what = "does not exist" if text is None else f"has no {anchors[0].strip()[:60]!r}"
            raise SIHPatchError(f"{path}: {what}: not the PX4 version hexagen was written for")
    text = (tree / SIH_CPP).read_text()
    if MARK in text and (HELPER not in text or TERMS_PATCHED not in text or PARAMS_LINE not in text):
        raise SIHPatchError(f"{tree / SIH_CPP}: SIH holds another version of hexagen's rotor patch: restore its "
                            "sources (git checkout src/modules/simulation/simulator_sih) and install again")
    try:  # a tree an earlier hexagen patched: refused before anything is written
        sih_wind.patch(text)
    except ValueError as e:
        raise SIHPatchError(f"{tree / SIH_CPP}: {e}") from None


def patch_sih(tree: Path) -> list[str]:
    """SIH's hexacopter generalised to the airframe's rotors and thrust curve (idempotent)."""
    tree = Path(tree)
    from hexagen.verify.px4 import sih_wind

    cpp, params = tree / SIH_CPP, tree / SIH_PARAMS
    before, pbefore = cpp.read_text(), params.read_text()
    text = before
    if MARK not in text:
        text = text.replace(TERMS, TERMS_PATCHED, 1).replace(FORCES_ANCHOR, HELPER + FORCES_ANCHOR, 1)
        text = text.replace(PARAMS_ANCHOR, PARAMS_ANCHOR + PARAMS_LINE, 1)
    try:
        text = sih_wind.patch(text)  # the wind (sih_wind.py; its parameters are the test relay's)
    except ValueError as e:
        raise SIHPatchError(f"{cpp}: {e}") from None
    if text != before:  # each file written once, where it changed
        cpp.write_text(text)
    if "SIH_T_FAC" not in pbefore:
        params.write_text(pbefore.rstrip("\n") + "\n" + PARAM_DEFINE)
    return [SIH_CPP, SIH_PARAMS]


def sitl_airframe(romfs_name: str, kind: str) -> str:
    """The SITL airframe that boots the generated ROMFS airframe `romfs_name` in SIH."""
    return f"""#!/bin/sh
#
# @name hexagen {romfs_name.split('_hexagen_', 1)[1]} in SIH
#
# @type {kind}
# @class Copter
#
# @maintainer hexagen
#
# Installed by hexagen's test modules (verify/px4/sih_vehicle.py): SIH's simulated sensors and its
# hexacopter, then the airframe hexagen generated, as a Pixhawk boots it (SYS_AUTOSTART
# {romfs_name.split('_', 1)[0]}). SIH flies that airframe's rotors (CA_ROTOR*) and thrust curve
# (SIH_T_FAC, set by the test's SIH setup to the airframe's).

PX4_SIMULATOR=${{PX4_SIMULATOR:=sihsim}}

param set-default SENS_EN_GPSSIM 1
param set-default SENS_EN_BAROSIM 1
param set-default SENS_EN_MAGSIM 1
param set SIH_VEHICLE_TYPE 4
param set-default EKF2_GPS_DELAY 0

. ${{R}}etc/init.d/airframes/{romfs_name}
"""


def install_sitl_airframe(tree: Path, romfs_name: str, kind: str) -> str:
    """`sitl_airframe` into PX4's SITL airframes, listed in its CMakeLists (one hexagen airframe at
    a time, as the ROMFS one)."""
    import re

    folder = Path(tree) / POSIX_AIRFRAMES
    for old in folder.glob("*_hexagen_*"):
        if old.name != romfs_name:
            old.unlink()
    path = folder / romfs_name
    text = sitl_airframe(romfs_name, kind)
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
    path.chmod(0o644)
    cm = folder / "CMakeLists.txt"
    old_text = cm.read_text()
    new = re.sub(r"\t\d+_hexagen_\S+  # hexagen\n", "", old_text)
    new = new.replace(POSIX_ANCHOR, POSIX_ANCHOR + f"\t{romfs_name}  # hexagen\n", 1)
    if new != old_text:
        cm.write_text(new)
    return f"{POSIX_AIRFRAMES}/{romfs_name}"


def sim_model(build: Path) -> str:
    """PX4_SIM_MODEL of the hexagen SITL airframe in a built SITL folder (`build`, e.g.
    build/px4_sitl_default: its etc/, which PX4 links into rootfs/ only when it first runs), or
    FileNotFoundError when the build has none (the tree installed without the test modules)."""
    folder = Path(build) / "etc/init.d-posix/airframes"
    found = sorted(folder.glob("*_hexagen_*"))
    if not found:
        raise FileNotFoundError(f"{folder}: no hexagen SITL airframe; install the tree with the test modules")
    return found[0].name.split("_", 1)[1]
