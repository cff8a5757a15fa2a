"""Render a `Design` into C through the Jinja2 templates; write the output folder atomically."""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import fields
from pathlib import Path

import jinja2
import numpy as np

from hexagen import resource
from hexagen.codegen.design import TILT_STATE, Design
from hexagen.model.vocabulary import SUBSYSTEM_BY_NAME

RENDER_LIST: tuple[tuple[str, str], ...] = (
    ("hexa_common.h.j2", "hexa_common.h"),
    ("hexa_controller.h.j2", "hexa_controller.h"),
    ("hexa_controller.c.j2", "hexa_controller.c"),
    ("hexa_mixer.h.j2", "hexa_mixer.h"),
    ("hexa_mixer.c.j2", "hexa_mixer.c"),
    ("hexa_envelope.h.j2", "hexa_envelope.h"),
    ("hexa_envelope.c.j2", "hexa_envelope.c"),
    ("hexa_px4.h.j2", "hexa_px4.h"),
    ("hexa_px4.c.j2", "hexa_px4.c"),
    ("CMakeLists.txt.j2", "CMakeLists.txt"),
    ("px4_CMakeLists.txt.j2", "px4/CMakeLists.txt"),
    ("px4/CMakeLists.txt.j2", "px4/hexa_robust_control/CMakeLists.txt"),
    ("px4/Kconfig.j2", "px4/hexa_robust_control/Kconfig"),
    ("px4/module.yaml.j2", "px4/hexa_robust_control/module.yaml"),
    ("px4/module_sitl.yaml.j2", "px4/hexa_robust_control/module_sitl.yaml"),
    ("px4/HexaRobustControl.hpp.j2", "px4/hexa_robust_control/HexaRobustControl.hpp"),
    ("px4/HexaRobustControl.cpp.j2", "px4/hexa_robust_control/HexaRobustControl.cpp"),
    ("px4/HexaRobustControlMode.cpp.j2", "px4/hexa_robust_control/HexaRobustControlMode.cpp"),
    ("px4/HexaRobustControlReport.cpp.j2", "px4/hexa_robust_control/HexaRobustControlReport.cpp"),
    ("px4/HexaRobustControlIO.cpp.j2", "px4/hexa_robust_control/HexaRobustControlIO.cpp"),
    ("px4/HexaControlStatus.msg.j2", "px4/msg/HexaControlStatus.msg"),
    ("px4/airframe.j2", "px4/ROMFS/airframe"),
)
"""Every generated file but design.json: (template, output name)."""

AIRFRAME_INDEPENDENT = ("px4/msg/HexaControlStatus.msg",)
"""Generated files that name the generator but no airframe: the uORB message's layout does not
depend on it, and a PX4 tree rebuilds every message when one changes."""


def c_float(x: float) -> str:
    """A float32 C literal that round-trips: 9 significant digits and an ``f`` suffix."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite constant {x!r} cannot be emitted")
    f = np.float32(x)
    if abs(float(f)) == 0.0:
        return "0.0f"
    if not np.isfinite(f) or abs(f) < np.finfo(np.float32).tiny:  # the design rejects these first
        raise ValueError(f"constant {x!r} is not a normal float32")
    s = f"{float(f):.9g}"
    if "e" not in s and "." not in s:
        s += ".0"
    assert np.float32(float(s)) == f
    return s + "f"


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(resource("templates"))),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )
    env.filters["c_float"] = c_float
    env.filters["g"] = c_g
    return env


def c_g(x: float) -> str:
    """A number for a comment, as Python's ``g`` format."""
    return f"{float(x):g}"


MATH_CONSTANTS = {"pi": math.pi, "two_pi": 2 * math.pi, "rad_per_deg": math.pi / 180}
"""The only numbers the templates receive that are not Design fields: mathematics, not design."""


def context(d: Design) -> dict:
    """What the templates receive: the Design's fields under their own names (so every number in
    the C is a design.json field), the subsystems with their vocabulary title, and MATH_CONSTANTS."""
    ctx = {f.name: getattr(d, f.name) for f in fields(d) if f.name != "subsystems"}
    ctx.update(MATH_CONSTANTS)
    ctx["subsystems"] = [_subsystem_context(s) for s in d.subsystems]
    ctx["any_integral"] = any(s.integral is not None for s in d.subsystems)
    ctx["position_hold"] = d.position_error_limit_m > 0 and any(
        s.integral is not None for s in d.subsystems if s.name in TILT_STATE)  # x, y integrators to hold
    ctx["integral_rule"] = INTEGRAL_RULE
    ctx["shaped_hold"] = any(s.integral is not None for s in d.subsystems if s.name in ("z", "theta", "phi"))
    ctx["rotors"] = [{"angle": a, "spin": sp, "channel": c}
                     for a, sp, c in zip(d.rotor_angles_deg, d.rotor_spins, d.rotor_channels, strict=True)]
    ctx["ca_rotors"] = ca_rotors(d)
    ctx["romfs_type"] = "Hexarotor +" if any(abs(a) < 1e-9 for a in d.rotor_angles_deg) else "Hexarotor x"
    ctx["romfs_id"] = ROMFS_ID[ctx["romfs_type"]]
    return ctx


ROMFS_ID = {"Hexarotor x": 6900, "Hexarotor +": 7900}
"""SYS_AUTOSTART of hexagen's PX4 airframe, inside PX4's range for its rotor layout (ROMFS/
px4fmu_common/init.d/airframes/CMakeLists.txt: [6000, 6999] Hexarotor x, [7000, 7999] Hexarotor +),
above PX4's own (6001, 6002, 7001)."""


def ca_rotors(d: Design) -> list[dict]:
    """PX4's CA_ROTORn_* for the design's rotors, in output-channel order (CA_ROTORn drives PX4's
    Motor n + 1, which hexagen's mixer writes to channel n + 1): FRD position PX, PY (m), from the
    allocation M (FLU roll torque per N is the rotor's y, pitch torque per N minus its x), KM
    (PX4: moment = KM thrust about FRD z, > 0 for a CCW rotor; FLU yaw torque per N negated) and
    CT = the rotor's full-command thrust (N)."""
    M = d.allocation
    rows = []
    for i in sorted(range(len(d.rotor_channels)), key=lambda i: d.rotor_channels[i]):
        y_flu, x_flu = M[1][i], -M[2][i]
        rows.append({k: _param(v) for k, v in (("px", x_flu), ("py", -y_flu), ("km", -M[3][i]))}
                    | {"ct": d.rotor_thrust_max_n})
    return rows


def _param(v: float) -> float:
    """A PX4 parameter value as the airframe writes it: 6 significant digits (as `%.6g`), far from
    the design's last digits (L cos 60 deg = 0.13375 sits on a 4-decimal rounding boundary), and a
    zero that is one (sin 180 deg is 1e-17 of either sign, following those digits) written "0"."""
    return 0.0 if abs(v) < 1e-9 else float(f"{v:.6g}")


INTEGRAL_RULE = ("integral_limit (airframe) x the largest steady disturbance the vehicle can balance: z "
                 "min(6 f_max / m - g, g - 6 f_min / m); psi yaw torque limit / Iz; x-theta, y-phi the "
                 "maximum tilt, times |K - gamma L| of the angle at the gamma in use.")


def _subsystem_context(s) -> dict:
    """A subsystem for the templates. K and L are the design's whole gain rows: with integral
    action their last entry is the integrator's (K_i, L_i), after the n plant-state entries."""
    n = len(s.states)
    ctx = {"name": s.name, "NAME": s.name.upper(), "title": SUBSYSTEM_BY_NAME[s.name].title, "n": n,
           "states": s.states, "state_names": s.state_names[:n], "input": s.input,
           "K": s.K, "L": s.L, "gamma": s.gamma, "gamma_limit": s.gamma_limit, "integral": None}
    if s.integral is not None:
        i = s.integral
        tilt = i["tilt_state"]
        doc = (f"{i['limit_fraction']:g} x max tilt {i['authority']:.6g} rad (x |K - gamma L| of "
               f"{s.state_names[tilt]})" if tilt is not None
               else f"{i['limit_fraction']:g} x {i['authority']:.6g} {i['authority_unit']}")
        ctx["integral"] = {**i, "limit_doc": doc}
    return ctx


def render(d: Design) -> dict[str, str]:
    """All generated files as {relative name: text}."""
    env = _environment()
    ctx = context(d)
    files = {out: env.get_template(tpl).render(ctx) for tpl, out in RENDER_LIST}
    files["design.json"] = d.to_json()
    return files


MANIFEST = ".hexagen-manifest"
"""Written last into every output folder: the files hexagen wrote there, one per line. A folder
is replaced only when it is new, empty, or holds exactly files its manifest names."""


class OutputError(Exception):
    """The output folder cannot be written or replaced: one line naming the folder and why."""


def _foreign_file(out: Path) -> str | None:
    """The first file in `out` that hexagen did not write there (None when it may be replaced)."""
    present = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if not p.is_dir())
    if not present:
        return None
    manifest = out / MANIFEST
    ours = set(manifest.read_text(encoding="utf-8").splitlines()) | {MANIFEST} if manifest.is_file() else set()
    return next((p for p in present if p not in ours), None)


def _check_replaceable(out: Path) -> None:
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputError(f"{out}: exists and is not a folder; refusing to replace it")
    cwd = Path.cwd().resolve()
    if out.resolve() == cwd or out.resolve() in cwd.parents:
        raise OutputError(f"{out}: is the current folder (or holds it); name a folder inside it, e.g. --out hexa")
    if out.exists():
        foreign = _foreign_file(out)
        if foreign is not None:
            raise OutputError(f"{out}: holds {foreign}, which hexagen did not write; refusing to replace "
                              "the folder (remove the file or choose another --out)")


def write_tree(files: dict[str, str], out: str | Path) -> None:
    """Replace folder `out` with exactly `files` (and the manifest), whole or not at all.

    The files are written into a fresh sibling folder first; only when all of them are
    written is the old folder moved aside and the new one renamed into place. Every OS error
    becomes one `OutputError` line, with the previous folder left as it was.
    """
    out = Path(out)
    _check_replaceable(out)
    parent = out.parent if str(out.parent) else Path(".")
    tmp = old = None
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=parent))
        for name, text in sorted(files.items()):
            path = tmp / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8", newline="\n")
        (tmp / MANIFEST).write_text("".join(f"{n}\n" for n in sorted(files)), encoding="utf-8", newline="\n")
        os.chmod(tmp, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.rmdir(old)
            os.rename(out, old)
        os.rename(tmp, out)
        tmp = None
    except OSError as exc:
        if old is not None and not out.exists():
            os.rename(old, out)  # put the previous output back
            old = None
        raise OutputError(f"{out}: cannot be written ({exc.strerror or exc})") from None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def generate(d: Design, out: str | Path) -> list[str]:
    """Render `d` and replace folder `out` with the result; returns the file names."""
    files = render(d)
    write_tree(files, out)
    return sorted(files)
