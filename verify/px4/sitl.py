"""hexagen inside PX4: put the generated library and module into a PX4 tree, build SITL, fly
PX4's SIH simulator headless with hexagen's module and with PX4's own controllers, and judge
both from the ULog (pyulog).

The PX4 tree is the user's (``HEXAGEN_PX4_DIR`` or ``--tree``): a PX4-Autopilot checkout of
main 2026-03-02 (02e73e3b) with its submodules, configured once for ``px4_sitl_default``.
Nothing here downloads anything.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hexagen import resource
from hexagen.verify.px4 import sih_vehicle

FLY_AIRFRAME = "s550-tuned"
"""The airframe PX4 flies (tests/test_px4_sitl.py, tests/test_px4_failsafe.py, `make px4-sitl`, CI's
builds): s550-integral tuned by `hexagen tune` to the noise budget real motors tolerate (its thrust
and torque noise on EKF2 within that of PX4's stock cascade, docs/px4.md)."""
BOARD = "boards/px4/sitl/default.px4board"
SITL = "px4_sitl_default"


def board_file(board: str) -> str:
    """The board configuration of a PX4 build target VENDOR_MODEL_LABEL, as PX4 lays them out:
    ``px4_fmu-v6x_default`` is ``boards/px4/fmu-v6x/default.px4board``."""
    vendor, sep, rest = board.partition("_")
    model, sep2, label = rest.rpartition("_")
    if not (sep and sep2 and vendor and model and label):
        raise PX4Error(f"--board: {board!r} is not a PX4 build target VENDOR_MODEL_LABEL (e.g. px4_fmu-v6x_default)")
    return f"boards/{vendor}/{model}/{label}.px4board"
LIB_LINE = "add_subdirectory(hexa_control/px4 hexa_control)  # hexagen"
LOG_LINE = "\tadd_topic(\"hexa_control_status\", 0);  // hexagen (optional topics must exist when the logger starts)"
LOG_ANCHOR = '\tadd_topic_multi("vehicle_torque_setpoint", 20, 2);\n'
MSG = "HexaControlStatus.msg"
AIRFRAMES = "ROMFS/px4fmu_common/init.d/airframes"
AIRFRAME_ANCHOR = {"Hexarotor x": "\t\t6001_hexa_x\n", "Hexarotor +": "\t\t7001_hexa_+\n"}
MC_APPS = "ROMFS/px4fmu_common/init.d/rc.mc_apps"
MC_APPS_ANCHOR = "if param compare -s MC_RAPTOR_ENABLE 1\nthen\n\tmc_raptor start\nfi\n"
MC_APPS_BLOCK = "\n# hexagen\nif param compare -s HEXA_EN 1\nthen\n\thexa_robust_control start\nfi"
RECEIVER = "src/modules/mavlink/mavlink_receiver.cpp"
RECEIVER_GATE = ("\t\t\tif (vehicle_status.nav_state == vehicle_status_s::NAVIGATION_STATE_OFFBOARD) {\n"
                 "\t\t\t\t// only publish setpoint once in OFFBOARD\n")
RECEIVER_PATCHED = ("\t\t\tif (vehicle_status.nav_state == vehicle_status_s::NAVIGATION_STATE_OFFBOARD\n"
                    "\t\t\t    || offboard_replaced(vehicle_status)) { // hexagen\n"
                    "\t\t\t\t// only publish setpoint once in OFFBOARD\n")
RECEIVER_ANCHOR = '#include "mavlink_receiver.h"\n'
RECEIVER_HELPER = (
    "\n"
    "// hexagen: an external mode that stands in for Offboard (its control mode sets the offboard flag)\n"
    "// takes MAVLink's offboard trajectory setpoints as Offboard does. PX4 main 02e73e3b forwards them\n"
    "// only in Offboard itself (PX4 issue #26768; upstream PX4 added its own way after it, #26949).\n"
    "#include <uORB/topics/vehicle_control_mode.h>\n"
    "static bool offboard_replaced(const vehicle_status_s &status)\n"
    "{\n"
    "\tif (status.nav_state < vehicle_status_s::NAVIGATION_STATE_EXTERNAL1\n"
    "\t    || status.nav_state > vehicle_status_s::NAVIGATION_STATE_EXTERNAL8) {\n"
    "\t\treturn false;\n"
    "\t}\n"
    "\n"
    "\tuORB::Subscription control_mode_sub{ORB_ID(vehicle_control_mode)};\n"
    "\tvehicle_control_mode_s control_mode{};\n"
    "\treturn control_mode_sub.copy(&control_mode) && control_mode.flag_control_offboard_enabled;\n"
    "}\n"
    "\n"
)


class PX4Error(RuntimeError):
    pass


def _add_line(path: Path, line: str, after: str | None = None) -> None:
    text = path.read_text()
    if line in text:
        return
    if after is None:
        text = text.rstrip("\n") + "\n" + line + "\n"
    else:
        if after not in text:
            raise PX4Error(f"{path}: cannot find {after.strip()!r}: not the PX4 version hexagen was written for")
        text = text.replace(after, after + line + "\n", 1)
    path.write_text(text)


def _sync_file(src: Path, dst: Path) -> None:
    """Copy `src` to `dst` only when the content differs: PX4's build is incremental on file
    times, and a new time on the message file rebuilds every uORB topic (minutes)."""
    data = src.read_bytes()
    if not dst.is_file() or dst.read_bytes() != data:
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(data)


def _sync_tree(src: Path, dst: Path, skip: tuple[str, ...] = ()) -> None:
    """Make folder `dst` hold exactly the files of `src` (less the `skip` subfolders), touching
    only what changed."""
    want = {p.relative_to(src) for p in src.rglob("*") if p.is_file()
            and not any(part in skip for part in p.relative_to(src).parts)}
    if dst.exists():
        for p in dst.rglob("*"):
            if p.is_file() and p.relative_to(dst) not in want:
                p.unlink()
    for rel in sorted(want):
        _sync_file(src / rel, dst / rel)


def install(generated: Path, tree: Path, test_reference: bool = False, board: str = SITL) -> list[str]:
    """Copy the generated library and module into `tree` and register them; idempotent.

    Library: ``src/lib/hexa_control`` (``add_subdirectory(hexa_control/px4 hexa_control)``);
    module: ``src/modules/hexa_robust_control``, enabled in `board`'s configuration
    (``CONFIG_MODULES_HEXA_ROBUST_CONTROL=y``; default SITL, or a NuttX board such as
    px4_fmu-v6x_default); log message: ``msg/HexaControlStatus.msg``, listed in
    msg/CMakeLists.txt and logged by default. `test_reference` adds the SITL test's trajectory
    generator module, the test relay, and SIH flying the generated airframe (`sih_vehicle`; SITL only).
    """
    generated, tree = Path(generated), Path(tree)
    if not (tree / BOARD).is_file():
        raise PX4Error(f"{tree}: not a PX4-Autopilot tree (no {BOARD})")
    board_cfg = board_file(board)
    if not (tree / board_cfg).is_file():
        raise PX4Error(f"{tree}: --board {board}: no such board ({board_cfg} does not exist)")
    if test_reference and board != SITL:
        raise PX4Error(f"--board {board}: the SITL test's reference module is for {SITL} only")
    _check_anchors(generated, tree)  # every edit's anchor first: a tree hexagen does not know is left untouched
    if test_reference:
        try:
            sih_vehicle.check(tree)
        except sih_vehicle.SIHPatchError as e:
            raise PX4Error(str(e)) from None
    done = []
    lib = tree / "src/lib/hexa_control"
    _sync_tree(generated, lib, skip=("hexa_robust_control", "msg", "ROMFS"))
    _add_line(tree / "src/lib/CMakeLists.txt", LIB_LINE)
    done.append(str(lib.relative_to(tree)))
    mods = {"hexa_robust_control": generated / "px4" / "hexa_robust_control"}
    if test_reference:
        mods["hexa_sitl_reference"] = resource("verify", "px4", "hexa_sitl_reference")
        mods["hexa_sitl_relay"] = resource("verify", "px4", "hexa_sitl_relay")
    for name, src in mods.items():
        dst = tree / "src/modules" / name
        _sync_tree(src, dst)
        _add_line(tree / board_cfg, f"CONFIG_MODULES_{name.upper()}=y")
        done.append(str(dst.relative_to(tree)))
    done.append(_install_airframe(generated, tree))
    if test_reference:  # SIH flies the generated airframe (verify/px4/sih_vehicle.py)
        done += sih_vehicle.patch_sih(tree)
        done.append(sih_vehicle.install_sitl_airframe(tree, *romfs_airframe(generated)))
    _add_line(tree / MC_APPS, MC_APPS_BLOCK, after=MC_APPS_ANCHOR)
    done.append(MC_APPS)
    _patch_receiver(tree / RECEIVER)
    done.append(RECEIVER)
    _sync_file(generated / "px4" / "msg" / MSG, tree / "msg" / MSG)
    _add_line(tree / "msg/CMakeLists.txt", f"\t{MSG}", after="set(msg_files\n")
    _add_line(tree / "src/modules/logger/logged_topics.cpp", LOG_LINE, after=LOG_ANCHOR)
    done.append(f"msg/{MSG}")
    return done


def _check_anchors(generated: Path, tree: Path) -> None:
    """Every PX4 file `install` edits, with the text it anchors on (or hexagen's own line, on a tree
    it has already edited): PX4Error naming the first that is missing, before anything is written."""
    _, kind = romfs_airframe(generated)
    receiver = tree / RECEIVER
    checks = [
        (tree / "msg/CMakeLists.txt", ("set(msg_files\n",)),
        (tree / "src/modules/logger/logged_topics.cpp", (LOG_ANCHOR, LOG_LINE)),
        (tree / AIRFRAMES / "CMakeLists.txt", (AIRFRAME_ANCHOR[kind],)),
        (tree / MC_APPS, (MC_APPS_ANCHOR, MC_APPS_BLOCK)),
        (tree / "src/lib/CMakeLists.txt", ("",)),
    ]
    for path, anchors in checks:
        text = path.read_text() if path.is_file() else None
        if text is None or not any(a in text for a in anchors):
            what = "does not exist" if text is None else f"has no {anchors[0].strip()!r}"
            raise PX4Error(f"{path}: {what}: not the PX4 version hexagen was written for")
    text = receiver.read_text() if receiver.is_file() else ""
    if "offboard_replaced(vehicle_status)" not in text and (text.count(RECEIVER_GATE) != 2
                                                            or RECEIVER_ANCHOR not in text):
        raise PX4Error(f"{receiver}: the offboard setpoint gates are not PX4 main 02e73e3b's: "
                       "not the PX4 version hexagen was written for")


ROMFS_AIRFRAME = "px4/ROMFS/airframe"  # in the generated folder


def romfs_airframe(generated: Path) -> tuple[str, str]:
    """(file name in PX4's airframes folder, layout type) of the generated PX4 airframe:
    ``<SYS_AUTOSTART>_hexagen_<airframe name>``."""
    text = (Path(generated) / ROMFS_AIRFRAME).read_text()
    name = re.search(r"^# @name hexagen (\S+)$", text, re.M).group(1)
    kind = re.search(r"^# @type (.+)$", text, re.M).group(1)
    autostart = re.search(r"select it with SYS_AUTOSTART (\d+)", text).group(1)
    return f"{autostart}_hexagen_{name}", kind


def _install_airframe(generated: Path, tree: Path) -> str:
    """The generated airframe into PX4's ROMFS, listed in its airframes CMakeLists beside PX4's own
    of the same layout (one hexagen airframe at a time: an earlier one is replaced). Its anchor
    was checked by `_check_anchors`."""
    fname, kind = romfs_airframe(generated)
    folder = tree / AIRFRAMES
    for old in folder.glob("*_hexagen_*"):
        if old.name != fname:
            old.unlink()
    _sync_file(Path(generated) / ROMFS_AIRFRAME, folder / fname)
    (folder / fname).chmod(0o644)
    cm = folder / "CMakeLists.txt"
    text = re.sub(r"\t\t\d+_hexagen_\S+  # hexagen\n", "", cm.read_text())
    anchor = AIRFRAME_ANCHOR[kind]
    text = text.replace(anchor, anchor + f"\t\t{fname}  # hexagen\n", 1)
    if cm.read_text() != text:
        cm.write_text(text)
    return f"{AIRFRAMES}/{fname}"


def _patch_receiver(path: Path) -> None:
    """MAVLink's offboard setpoints to an external mode that stands in for Offboard (HEXA_OFFB):
    the two trajectory_setpoint gates of the receiver (SET_POSITION_TARGET_LOCAL_NED and
    _GLOBAL_INT) also open for it. Idempotent; `_check_anchors` refused a receiver it does not
    recognise."""
    text = path.read_text()
    if "offboard_replaced(vehicle_status)" in text:
        return
    text = text.replace(RECEIVER_GATE, RECEIVER_PATCHED).replace(RECEIVER_ANCHOR, RECEIVER_ANCHOR + RECEIVER_HELPER, 1)
    path.write_text(text)


def build(tree: Path, log: Path | None = None, board: str = SITL, configure: bool = True) -> None:
    """Configure (first time; again where `configure`, for a changed board file) and build `board`
    (default px4_sitl_default: its ``px4`` binary; a NuttX board: its whole firmware) with ninja.
    The tree's own Python environment (``.venv-px4`` or ``.venv``, with PX4's build requirements)
    is put first on PATH. A re-configure regenerates PX4's board configuration header and so
    rebuilds the whole board (fmu-v6x: 950 steps, 5 minutes in CI); `configure=False` leaves it to
    ninja, which re-runs CMake only where its inputs changed."""
    tree = Path(tree)
    board_file(board)  # a clear error for a target that is not VENDOR_MODEL_LABEL
    env = dict(os.environ, GIT_SUBMODULES_ARE_EVIL="1")
    for venv in (tree / ".venv-px4" / "bin", tree / ".venv" / "bin"):
        if venv.is_dir():  # a Python environment of the tree's own, with PX4's build requirements
            env["PATH"] = f"{venv}{os.pathsep}{env['PATH']}"
            break
    bdir = tree / "build" / board
    log = Path(log) if log else tree / "build" / f"hexagen-{board}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as out:
        if not (bdir / "build.ninja").exists():
            cmd = ["cmake", "-S", ".", "-B", str(bdir), "-G", "Ninja", f"-DCONFIG={board}"]
        elif configure:  # a changed board file or Kconfig needs a re-configure
            cmd = ["cmake", str(bdir)]
        else:
            cmd = ["true"]
        r = subprocess.run(cmd, cwd=tree, env=env, stdout=out, stderr=subprocess.STDOUT)
        if r.returncode == 0:
            target = ["px4"] if board == SITL else []
            r = subprocess.run(["ninja", "-C", str(bdir), *target], cwd=tree, env=env, stdout=out,
                               stderr=subprocess.STDOUT)
    if r.returncode != 0:
        raise PX4Error(f"PX4 build of {board} failed (see {log})")


@dataclass
class FirmwareSize:
    """What a NuttX firmware with hexagen's module uses, from the build's own outputs: the linker's
    memory-region report (``--print-memory-usage``, printed when it links the ELF) for the flash
    region, and the ELF's symbol table for the module's and the library's share."""

    board: str
    flash_region: str
    flash_used: int  # B
    flash_size: int  # B
    module_flash: int  # B: code and constants of hexagen's symbols (text, rodata, data)
    module_ram: int  # B: their data and bss

    def row(self) -> str:
        share = 100 * self.flash_used / self.flash_size
        return (f"| `{self.board}` | {self.flash_region} {self.flash_used:,} B of {self.flash_size // 1024:,} "
                f"KB ({share:.2f} %) | {self.module_flash:,} B | {self.module_ram:,} B |")


SIZE_HEADER = ("| board | firmware flash (linker) | hexagen flash | hexagen RAM |\n"
               "|---|---|---|---|")

_HEXAGEN_SYMBOL = re.compile(r"hexa_|HexaRobustControl|hexa_robust_control")


def firmware_size(tree: Path, board: str, toolchain_prefix: str = "arm-none-eabi-") -> FirmwareSize:
    """Relink `board`'s firmware (removing only its ELF, so that the linker prints its memory report
    again), and read the module's share from the ELF's symbols (``nm -S``)."""
    bdir = Path(tree) / "build" / board
    elfs = sorted(bdir.glob("*.elf"))
    if not elfs:
        raise PX4Error(f"{bdir}: no firmware ELF; build {board} first (hexagen px4 build --board {board})")
    elf = elfs[0]
    elf.unlink()
    log = Path(tree) / "build" / f"hexagen-{board}-relink.log"
    build(tree, log, board, configure=False)  # a relink, not a re-configure (which rebuilds the board)
    report = re.findall(r"^\s*(FLASH\w*):\s+(\d+)\s+B\s+(\d+)\s+KB\s+([\d.]+)%", log.read_text(), re.M)
    if not report:
        raise PX4Error(f"{log}: no linker memory-region report for the flash")
    region, used, size_kb, _ = report[-1]
    nm = subprocess.run([f"{toolchain_prefix}nm", "-S", "--size-sort", "-C", str(elf)], capture_output=True,
                        text=True, check=True).stdout
    flash = ram = 0
    for line in nm.splitlines():
        parts = line.split(maxsplit=3)
        if len(parts) == 4 and _HEXAGEN_SYMBOL.search(parts[3]):
            size, kind = int(parts[1], 16), parts[2].lower()
            if kind in "trd":
                flash += size
            if kind in "bd":
                ram += size
    return FirmwareSize(board, region, int(used), int(size_kb) * 1024, flash, ram)


def format_sizes(sizes: list[FirmwareSize]) -> str:
    """The README's size table (`hexagen px4 size`)."""
    return "\n".join([SIZE_HEADER, *(s.row() for s in sizes)])


@dataclass
class SIHSetup:
    """PX4's SIH configured to an airframe; EKF2's noise matched to SIH's sensors."""

    params: dict[str, float] = field(default_factory=dict)
    boot_params: dict[str, float] = field(default_factory=dict)  # set before the modules start

    @classmethod
    def for_airframe(cls, af, circle_speed: float) -> SIHSetup:
        drag = af.air_density * af.drag_area[0] * circle_speed  # dF/dv of 0.5 rho CdA v^2 at the circle speed
        p = {
            "SIH_MASS": af.mass, "SIH_IXX": af.inertia[0], "SIH_IYY": af.inertia[1], "SIH_IZZ": af.inertia[2],
            "SIH_T_MAX": af.thrust_max, "SIH_Q_MAX": af.yaw_coefficient * af.thrust_max,
            "SIH_L_ROLL": af.arm_length, "SIH_L_PITCH": af.arm_length, "SIH_T_TAU": af.time_constant,
            "SIH_KDV": drag,
            "SIH_T_FAC": af.thrust_model_factor,  # the props' curve; THR_MDL_FAC stays the airframe's (sih_vehicle.py)
            "MPC_THR_HOVER": af.mass * af.gravity / (6 * af.thrust_max),
            "MIS_TAKEOFF_ALT": 3.0,
            "EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.1,  # SIH's armed sensor noise
            "COM_DISARM_PRFLT": -1.0,
        }
        return cls(p)


def _wait_for(logfile: Path, pattern: str, proc: subprocess.Popen, timeout: float) -> bool:
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if pattern in logfile.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.5)
    return False


SEGMENTS = (("hexagen", True), ("stock", False), ("hexagen", False))
"""The SITL flight: hexagen on ground truth, PX4's stock controllers on EKF2, hexagen on EKF2, one
after the other in ONE boot, so that both controllers on EKF2 face the same estimator
realisation (EKF2's position bias in SIH is set at boot and differs by tens of cm between boots:
measured 0.1-0.9 m, before either controller is engaged)."""

NAV_EXTERNAL1 = 23  # vehicle_status.nav_state of the first external mode
NAV_OFFBOARD = 14


SPEED_ENV = "HEXAGEN_SIH_SPEED"
"""The environment variable that asks SIH to run faster than real time (PX4_SIM_SPEED_FACTOR); unset:
real time. CI sets it (.ci/run): docs/px4.md has what it changes and what it does not."""
LOSS_TIMEOUTS = ("COM_DL_LOSS_T", "COM_RC_LOSS_T", "COM_OF_LOSS_T", "COM_OBC_LOSS_T")
"""The commander's link-loss timeouts PX4's posix rcS multiplies by PX4_SIM_SPEED_FACTOR (for peers
that keep wall time); SIHSession resets them to PX4's defaults, so that a flight at any factor meets
the same timeouts in simulated time, in which every judge reads the log."""


def sih_speed(speed: float | None = None) -> float:
    """The speed factor asked of SIH: `speed`, else $HEXAGEN_SIH_SPEED, else 1 (real time)."""
    if speed is None:
        text = os.environ.get(SPEED_ENV, "").strip()
        try:
            speed = float(text) if text else 1.0
        except ValueError:
            raise PX4Error(f"${SPEED_ENV}: {text!r} is not a number (a speed factor, e.g. 2)") from None
    if not (math.isfinite(speed) and 1.0 <= speed <= 10.0):
        raise PX4Error(f"${SPEED_ENV}: {speed:g} is outside 1 to 10 (SIH's speed factor)")
    return float(speed)


class SIHSession:
    """One headless SIH boot of a built tree (``with SIHSession(tree, setup) as px4:``): PX4 starts
    with the SIH hexacopter, the setup's parameters are set, ``px4.cmd(...)`` runs a PX4 shell command
    (returning its output), ``px4.sleep(s)`` waits `s` seconds of simulated time, ``px4.ulog`` is the
    boot's ULog once the session has ended.

    `speed` (default: `sih_speed()`) is PX4_SIM_SPEED_FACTOR. SIH steps in lockstep with PX4's work
    queues (``px4_lockstep_wait_for_components`` in ``sih.cpp``): every controller, the estimator and
    hexagen's module run the same steps of simulated time at any factor, and the factor is only how
    fast SIH may go; on a busy machine it goes slower. So the flights wait in simulated time (the test
    relay's ``clock``), never in wall time, and ``achieved`` says what the boot reached."""

    def __init__(self, tree: Path, setup: SIHSetup, console: Path | None = None, speed: float | None = None):
        self.root = Path(tree) / "build/px4_sitl_default/rootfs"
        self.bindir = self.root.parent / "bin"
        if not (self.bindir / "px4").exists():
            raise PX4Error(f"{tree}: no SITL build (bin/px4); run the build first")
        self.setup = setup
        self.speed = sih_speed(speed)
        self.console = console or Path(tempfile.mkstemp(prefix="px4-sih-", suffix=".log")[1])
        self.ulog: Path | None = None
        self.achieved: float | None = None  # simulated over wall time, from setup to shutdown

    def __enter__(self) -> SIHSession:
        for f in ("parameters.bson", "parameters_backup.bson"):
            (self.root / f).unlink(missing_ok=True)
        try:  # the generated airframe, SIH flying its rotors (sih_vehicle.py)
            model = sih_vehicle.sim_model(self.root.parent)
        except FileNotFoundError as e:
            raise PX4Error(str(e)) from None
        self.model = model
        env = dict(os.environ, PX4_SIM_MODEL=model, PX4_SIMULATOR="sihsim")
        env = {k: v for k, v in env.items() if not k.startswith("PX4_PARAM_")}
        # parameters a module reads once at start (HEXA_OUT_MODE): PX4's rcS sets PX4_PARAM_<name>
        # after the airframe and before the modules start
        env.update({f"PX4_PARAM_{k}": f"{v:.6g}" for k, v in self.setup.boot_params.items()})
        env.pop("PX4_SIM_SPEED_FACTOR", None)
        if self.speed != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{self.speed:g}"
        from hexagen.verify.px4.mavlink_events import EventListener

        # a ground station on PX4's GCS link from boot: the events it is sent (mavlink_events.py)
        try:
            self.listener = EventListener().__enter__()
        except RuntimeError as e:
            raise PX4Error(str(e)) from e
        with open(self.console, "w") as out:
            self.proc = subprocess.Popen([str(self.bindir / "px4"), "-d"], cwd=self.root, env=env, stdout=out,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        try:
            if not _wait_for(self.console, "Ready for takeoff", self.proc, 120):
                raise PX4Error(f"PX4 did not get ready; see {self.console}")
            self.cmd("param", "reset", *LOSS_TIMEOUTS)
            for k, v in self.setup.params.items():
                self.cmd("param", "set", k, f"{v:.6g}")
            self.cmd("logger", "on")  # one ULog from here to the end, across disarms (SDLOG_MODE logs per arming)
            self._start = (time.monotonic(), self.clock())
        except BaseException:
            self._kill()
            self.listener.__exit__(None, None, None)
            raise
        return self

    def cmd(self, *words) -> str:
        r = subprocess.run([str(self.bindir / f"px4-{words[0]}"), *map(str, words[1:])], cwd=self.root,
                           capture_output=True, timeout=30, text=True, errors="replace")
        return r.stdout + r.stderr

    def require_module(self) -> None:
        """PX4Error unless hexagen's module runs (the generated airframe starts it at boot)."""
        status = self.cmd("hexa_robust_control", "status")
        if "not running" in status or "rotor layout" not in status:
            raise PX4Error(f"hexagen's module is not running after boot ({status.strip()[-160:]!r}); "
                           f"see {self.console}")

    def clock(self) -> float:
        """PX4's clock, s: in lockstep SITL the simulated time (the test relay's ``clock`` verb)."""
        out = self.cmd("hexa_sitl_relay", "clock")
        m = re.search(r"clock: (\d+)", out)
        if m is None:
            if self.proc.poll() is not None:
                raise PX4Error(f"PX4 has exited; see {self.console}")
            raise PX4Error(f"`hexa_sitl_relay clock` gave no clock ({out.strip()[-120:]!r}): install the tree with "
                           "the test modules (hexagen px4 sitl does)")
        return int(m.group(1)) * 1e-6

    def sleep(self, seconds: float) -> None:
        """Wait until `seconds` of simulated time have passed (PX4Error if PX4 exits, or if the
        simulation has not got there after 30 s plus 4 x `seconds` of wall time: SIH stalled)."""
        end = self.clock() + seconds
        give_up = time.monotonic() + 30.0 + 4.0 * seconds
        while (left := end - self.clock()) > 0:
            if self.proc.poll() is not None:
                raise PX4Error(f"PX4 exited while the test waited; see {self.console}")
            if time.monotonic() > give_up:
                raise PX4Error(f"SIH did not advance {seconds:g} s in {30 + 4 * seconds:g} s of wall time; "
                               f"see {self.console}")
            time.sleep(min(max(left / self.speed, 0.02), 0.5))

    def _kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __exit__(self, kind, value, tb) -> None:
        try:
            if kind is None:
                wall0, sim0 = self._start
                self.achieved = (self.clock() - sim0) / max(time.monotonic() - wall0, 1e-9)
                self.cmd("logger", "off")
                self.cmd("shutdown")
                self.proc.wait(timeout=20)
        finally:
            self._kill()
            self.listener.__exit__(None, None, None)
        if kind is None:
            logs = re.findall(r"(log/\S+\.ulg)", self.console.read_text(errors="replace"))
            if not logs:
                raise PX4Error(f"no ULog written; see {self.console}")
            self.ulog = self.root / logs[-1]
            self._write_events()
            print(f"SIH boot: speed factor {self.speed:g} asked, {self.achieved:.2f} achieved; ULog {self.ulog}",
                  flush=True)


    def told(self) -> list[dict]:
        """The events the ground-station link has carried so far, named from the tree's metadata
        (as `_write_events` writes them): for a judge that refuses before the boot ends."""
        from hexagen.verify.px4.mavlink_events import EventCatalogue

        try:
            names = EventCatalogue.of_tree(self.root.parents[2]).events
        except FileNotFoundError:
            names = {}
        return [dict(zip(("name", "message"), names.get(e.id, ("", "")), strict=True), id=e.id,
                     time_boot_ms=e.time_boot_ms, sequence=e.sequence, log_level=e.log_level,
                     arguments=e.arguments.hex()) for e in list(self.listener.events)]

    def _write_events(self) -> None:
        """The events the ground-station link carried, named from the tree's metadata, beside the ULog
        (EVENTS_SUFFIX): what a ground station was told, for the judges."""
        rows = self.told()
        side = self.ulog.with_suffix(EVENTS_SUFFIX)
        if side.parent.is_dir():  # (a stand-in PX4, as tests/test_px4_sitl.py's, names a log it never wrote)
            side.write_text(json.dumps(rows, indent=1) + "\n")


EVENTS_SUFFIX = ".events.json"
"""Beside a SIH boot's ULog: the PX4 events its ground-station link carried (SIHSession)."""


def fly_sih(tree: Path, setup: SIHSetup, segments=SEGMENTS, hover_s: float = 30.0, radius: float = 4.0,
            rate: float = 0.09, altitude: float = 3.0, laps: float = 1.0,
            console: Path | None = None, speed: float | None = None, preflight=None,
            postflight=None) -> SIHSession:
    """One headless SIH boot: take off with PX4's own Takeoff mode, then per segment switch to Hold,
    restart the reference generator (hover at the origin, 3 m up, then the circle from there: every segment flies the
    same reference, and a lap ends where it began) and switch to hexagen's
    mode (External 1) or to Offboard (PX4's stock controllers); return the ended session (its ULog,
    the speed factor asked and achieved). The generated airframe started hexagen's module at boot
    (HEXA_EN 1, rc.mc_apps), as on a Pixhawk; `preflight(px4)`, if given, runs on the ground before
    the takeoff, `postflight(px4)` after the last segment, in Hold (in the air)."""
    with SIHSession(tree, setup, console, speed) as px4:
        px4.sleep(2)
        px4.require_module()
        if preflight is not None:
            preflight(px4)
        px4.cmd("commander", "arm")
        px4.sleep(1)
        px4.cmd("commander", "takeoff")
        px4.sleep(12)
        fly_segments(px4, segments, hover_s, radius, rate, altitude, laps)
        if postflight is not None:
            postflight(px4)
    return px4


def fly_segments(px4: SIHSession, segments=SEGMENTS, hover_s: float = 30.0, radius: float = 4.0,
                 rate: float = 0.09, altitude: float = 3.0, laps: float = 1.0) -> None:
    """Per segment, from Hold: the reference restarted (hover, then the circle) and the segment's
    controller switched in; back in Hold at the end (in the air)."""
    for controller, ground_truth in segments:
        # from Hold: restarting the reference in Offboard starves it for about COM_OF_LOSS_T (1 s), and
        # the commander's failsafe then leaves Offboard and comes back to it on its own (seen in CI),
        # which is a switch the test did not make
        px4.cmd("commander", "mode", "auto:loiter")
        px4.sleep(1)
        px4.cmd("hexa_sitl_reference", "stop")
        px4.cmd("param", "set", "HEXA_SIM_IN", 1 if ground_truth else 0)
        px4.cmd("hexa_sitl_reference", "start", hover_s, radius, rate, altitude, 0, 0)  # same for every segment
        px4.sleep(1)
        px4.cmd("commander", "mode", "ext1" if controller == "hexagen" else "offboard")
        px4.sleep(hover_s + laps * 2 * math.pi / rate + 1)
    px4.cmd("commander", "mode", "auto:loiter")
    px4.sleep(1)


@dataclass
class SIHResult:
    controller: str
    ground_truth: bool
    hover_rms_xy: float
    hover_rms_z: float
    circle_rms_xy: float
    circle_rms_z: float
    circle_rms_xy_estimate: float  # m: the same circle error measured on the estimate the controller sees
    estimate_bias: list[float]  # m, NED: mean of EKF2's estimate minus the truth over the segment
    thrust_std_n: float
    torque_std_nm: list[float]
    failsafe: bool
    mean_period_s: float | None  # s: engaged time over steps (SITL's clock ticks at SIH's 4 ms: 8/12 ms steps)
    ulog: str
    sih_speed: float | None = None  # the speed factor asked of SIH (None: a record from before it was logged)
    sih_achieved: float | None = None  # simulated over wall time of the whole boot
    sih_model: str | None = None  # the SITL airframe SIH flew (None: PX4's sihsim_hex, before sih_vehicle.py)
    hover_window_us: list[int] | None = None  # [t0, t1], PX4's clock: the hover the effort is measured over

    def row(self) -> str:
        src = "ground truth" if self.ground_truth else "EKF2"
        per = f"{1e3 * self.mean_period_s:.2f} ms" if self.mean_period_s else "-"
        bias = math.hypot(*self.estimate_bias)
        return (f"{self.controller:<8} {src:<12} {100 * self.hover_rms_xy:8.2f} {100 * self.hover_rms_z:8.2f} "
                f"{100 * self.circle_rms_xy:9.2f} {100 * self.circle_rms_z:9.2f} "
                f"{100 * self.circle_rms_xy_estimate:9.2f} {100 * bias:9.1f} "
                f"{self.thrust_std_n:9.3f} {'/'.join(f'{t:.3f}' for t in self.torque_std_nm):>20} {per:>9} "
                f"{'FAILSAFE' if self.failsafe else 'ok'}")


HEADER = (f"{'ctrl':<8} {'state':<12} {'hov xy':>8} {'hov z':>8} {'circ xy':>9} {'circ z':>9} {'(est.)':>9} "
          f"{'EKF bias':>9} {'thrust σ':>9} {'torque σ x/y/z':>20} {'period':>9} status\n"
          f"{'':<21}{'cm RMS (truth; est.: on the estimate)':^46}{'cm':>9} {'N':>9} {'N m':>20}")


def ulog_topic(u, name: str, path: Path, missing: str = "in the log"):
    """The data of instance 0 of topic `name` in pyulog's `u` (read from `path`); PX4Error when absent."""
    d = [x for x in u.data_list if x.name == name and x.multi_id == 0]
    if not d:
        raise PX4Error(f"{path}: no {name} {missing}")
    return d[0].data


def analyse(ulog_path: Path, segments=SEGMENTS, torque_scale=(1.0, 1.0, 1.0), thrust_scale: float = 1.0,
            settle_s: float = 20.0, hover_skip_s: float = 10.0, first: int = 0) -> list[SIHResult]:
    """Per segment: the ground-truth position against the logged trajectory_setpoint, hover from
    `hover_skip_s` after the switch to the last logged setpoint before the circle's first moving one
    (the logger keeps trajectory_setpoint at 5 Hz), circle from `settle_s` after that first moving
    one to the end of the segment; control effort (std of the setpoints in N, N m) over the hover.
    `first`: the segments begin at that switch to the test's modes (the earlier ones are another
    flight's: the wind's segments after the still-air comparison)."""
    from pyulog import ULog

    u = ULog(str(ulog_path))

    def topic(name):
        d = [x for x in u.data_list if x.name == name]
        return d[0].data if d else None

    gt, sp, st = topic("vehicle_local_position_groundtruth"), topic("trajectory_setpoint"), topic("vehicle_status")
    lp, hs = topic("vehicle_local_position"), topic("hexa_control_status")
    th, tq = topic("vehicle_thrust_setpoint"), topic("vehicle_torque_setpoint")
    if gt is None or sp is None or st is None or lp is None:
        raise PX4Error(f"{ulog_path}: missing ground truth, trajectory_setpoint, vehicle_status or local position")
    t_st, nav = st["timestamp"], st["nav_state"].astype(int)
    change = np.flatnonzero(np.diff(nav) != 0) + 1
    starts = [(t_st[k], nav[k]) for k in change if nav[k] in (NAV_EXTERNAL1, NAV_OFFBOARD)][first:]
    if len(starts) < len(segments):
        raise PX4Error(f"{ulog_path}: {len(starts)} switches to the test's modes, {len(segments)} expected")
    tg = gt["timestamp"]
    pos = np.stack([gt["x"], gt["y"], gt["z"]], axis=1)
    ts = sp["timestamp"]
    ref = np.stack([np.interp(tg, ts, sp[f"position[{i}]"]) for i in range(3)], axis=1)
    err = pos - ref
    results = []
    for n, (controller, ground_truth) in enumerate(segments):
        t_on, mode = starts[n]
        want = NAV_EXTERNAL1 if controller == "hexagen" else NAV_OFFBOARD
        if mode != want:
            raise PX4Error(f"{ulog_path}: segment {n} flew nav_state {mode}, not {want}")
        later = t_st[(t_st > t_on) & (nav != mode)]  # the segment ends when the mode changes (to Hold),
        t_end = (later[0] if later.size else min(ts[-1], tg[-1])) - 1.5e6  # less 1.5 s of margin
        moving = (np.hypot(sp["velocity[0]"], sp["velocity[1]"]) > 1e-3) & (ts > t_on) & (ts < t_end)
        t_circle = ts[np.argmax(moving)] if moving.any() else t_end
        # the hover ends at the last logged setpoint still at rest: the logger keeps trajectory_setpoint
        # at 5 Hz, so the circle began up to 0.2 s before its first moving sample, and its start's
        # transient (a 0.36 m/s step in the reference) must not count as hover noise
        before = ts[(ts > t_on) & (ts < t_circle)]
        t_hover_end = before[-1] if before.size else t_circle

        def rms(mask, cols):
            e = err[mask][:, cols]
            return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1)))) if e.size else float("nan")

        hov = (tg > t_on + hover_skip_s * 1e6) & (tg < t_hover_end)
        cir = (tg > t_circle + settle_s * 1e6) & (tg < t_end)
        seg = (lp["timestamp"] > t_on) & (lp["timestamp"] < t_end)
        bias = [float(np.mean(lp[k][seg] - np.interp(lp["timestamp"][seg], tg, gt[k]))) for k in "xyz"]
        tl = lp["timestamp"]
        c_est = (tl > t_circle + settle_s * 1e6) & (tl < t_end)
        e_est = np.stack([lp[k][c_est] - np.interp(tl[c_est], ts, sp[f"position[{i}]"]) for i, k in enumerate("xy")], 1)
        circle_est = float(np.sqrt(np.mean(np.sum(e_est ** 2, axis=1)))) if e_est.size else float("nan")
        wth = (th["timestamp"] > t_on + hover_skip_s * 1e6) & (th["timestamp"] < t_hover_end)
        wtq = (tq["timestamp"] > t_on + hover_skip_s * 1e6) & (tq["timestamp"] < t_hover_end)
        ws = np.zeros(0, dtype=bool)
        if controller == "hexagen" and hs is not None:
            ws = (hs["timestamp"] > t_on + hover_skip_s * 1e6) & (hs["timestamp"] < t_hover_end) & (hs["engaged"] > 0)
        if ws.any() and np.all(hs["output_mode"][ws] == 1):
            # the direct route publishes no torque setpoint (allocation is off): its effort is the
            # wrench the law commanded, N and N m, as hexa_control_status logs it each step
            thrust_std = float(np.std(hs["thrust"][ws]))
            torque_std = [float(np.std(hs[f"torque[{i}]"][ws])) for i in range(3)]
        else:
            thrust_std = float(np.std(th["xyz[2]"][wth]) / thrust_scale)
            torque_std = [float(np.std(tq[f"xyz[{i}]"][wtq]) / torque_scale[i]) for i in range(3)]
        flight = (t_st >= t_on) & (t_st < t_end)
        failsafe = bool(np.any(st["failsafe"][flight])) or bool(np.any(nav[flight] != want))
        period = None
        if hs is not None and controller == "hexagen":
            w = (hs["timestamp"] > t_on) & (hs["timestamp"] < t_end) & (hs["engaged"] > 0)
            tw = hs["timestamp"][w]
            period = float((tw[-1] - tw[0]) / (tw.size - 1) * 1e-6) if tw.size > 1 else None
        results.append(SIHResult(controller, ground_truth, rms(hov, [0, 1]), rms(hov, [2]), rms(cir, [0, 1]),
                                 rms(cir, [2]), circle_est, bias, thrust_std, torque_std, failsafe, period,
                                 str(ulog_path), hover_window_us=[int(t_on + hover_skip_s * 1e6), int(t_hover_end)]))
    return results


def sitl_campaign(tree: Path, generated: Path, airframe, hover_s=30.0, radius=4.0, rate=0.09, altitude=3.0,
                  laps=1.0, build_log: Path | None = None, segments=SEGMENTS,
                  speed: float | None = None, boot_params: dict | None = None, preflight=None,
                  postflight=None) -> list[SIHResult]:
    """Install, build, fly the segments in one boot; returns the judged results. `boot_params` are
    set before the modules start (HEXA_OUT_MODE 1: the direct route); `preflight`, `postflight` as
    `fly_sih`."""
    return sitl_boot(tree, generated, airframe, hover_s, radius, rate, altitude, laps, build_log, segments, speed,
                     boot_params, preflight, postflight)[1]


def sitl_boot(tree: Path, generated: Path, airframe, hover_s=30.0, radius=4.0, rate=0.09, altitude=3.0,
              laps=1.0, build_log: Path | None = None, segments=SEGMENTS, speed: float | None = None,
              boot_params: dict | None = None, preflight=None, postflight=None) -> tuple[SIHSession, list[SIHResult]]:
    """`sitl_campaign`, and the ended session with it (its ULog also where no segment was flown)."""
    install(generated, tree, test_reference=True)
    build(tree, build_log)
    design = json.loads((Path(generated) / "design.json").read_text())
    setup = SIHSetup.for_airframe(airframe, radius * rate)
    setup.boot_params.update(boot_params or {})
    boot = fly_sih(tree, setup, segments, hover_s, radius, rate, altitude, laps, speed=speed, preflight=preflight,
                   postflight=postflight)
    results = analyse(boot.ulog, segments, design["px4_torque_scale"], design["px4_thrust_scale"]) if segments else []
    for r in results:
        r.sih_speed, r.sih_achieved, r.sih_model = boot.speed, boot.achieved, boot.model
    return boot, results


GT_HOVER_MAX = 0.01  # m RMS: `make verify` holds hover to well under 1 cm
GT_CIRCLE_XY_MAX = 0.05  # m RMS after settling: the flight-circle scenario's threshold
GT_CIRCLE_Z_MAX = 0.01
EKF_RATIO_MAX = 1.2  # on EKF2, no worse than 1.2 x PX4's stock controllers in the same boot

EFFORT_PREDICTED_RATIO = 1.25
"""On EKF2 hexagen's thrust σ and each torque σ at most this times the design's prediction
(design.json noise_prediction), predicted before the flight from the airframe's [noise]: a bound
that does not move with the boot. (The stock cascade's σ, which the criteria used to divide by,
moves by +-20 % between boots: honest boots failed on it; docs/px4.md, "How the SIH criteria are
judged".) 1.25, not the 15 % the prediction is meant to reach: over fifteen boots the measured
thrust σ is 0.76-0.97 x the prediction and the yaw torque's 1.08-1.16 x (the coupling the decoupled
prediction leaves out); from the boots' spread an honest boot would fail 1.15 x (with the yaw floor)
with a 0.2 % (thrust) and 0.6 % (yaw) chance, 1.25 x with 0.03 % and 0.008 %."""
EFFORT_TORQUE_FLOOR = 0.02
"""A torque axis passes also below this fraction of its torque limit (design.json torque_limit_nm):
noise that small is nothing a motor feels (the yaw prediction is low by 8-16 %, docs/px4.md)."""
ESTIMATE_CIRCLE_RATIO = 0.7
"""hexagen's circle error on the estimate (what a law can act on) at most this times the stock's."""
POOLED_THRUST_RATIO = 1.5
POOLED_TORQUE_RATIO = 2.0
"""Over the recorded boots pooled (the mean σ of each), hexagen's thrust σ at most 1.5 x the stock
cascade's and each torque σ at most 2 x (or EFFORT_TORQUE_FLOOR of its limit): the comparison with
PX4's cascade the README states, judged where one boot's luck averages out (`pooled_effort`)."""


@dataclass(frozen=True)
class Criterion:
    """One SIH criterion of one boot: `value` must not exceed `limit` (`strict`: must stay below)."""

    name: str
    value: float
    limit: float
    why: str  # the failure's message, figures included
    strict: bool = False

    @property
    def ok(self) -> bool:
        return bool(self.value < self.limit) if self.strict else bool(self.value <= self.limit)

    @property
    def margin(self) -> float:
        """value / limit: below 1 passes."""
        return self.value / self.limit


def tracking_criteria(results) -> list[Criterion]:
    """The tracking criteria: on ground truth as `make verify`; on EKF2 within EKF_RATIO_MAX of the
    stock cascade in the same boot (root-sum-square of xy and z)."""
    by = _by(results)
    gt, ekf, stock = by.get(("hexagen", True)), by.get(("hexagen", False)), by.get(("stock", False))
    out = []
    if gt:
        for what, v, lim in (("hover xy", gt.hover_rms_xy, GT_HOVER_MAX), ("hover z", gt.hover_rms_z, GT_HOVER_MAX),
                             ("circle xy", gt.circle_rms_xy, GT_CIRCLE_XY_MAX),
                             ("circle z", gt.circle_rms_z, GT_CIRCLE_Z_MAX)):
            out.append(Criterion(f"ground truth: {what}", v, lim,
                                 f"hexagen on ground truth: {what} RMS {100 * v:.2f} cm >= {100 * lim:.0f} cm", True))
    if ekf and stock:
        for what, (a, b) in tracking(ekf, stock).items():
            out.append(Criterion(f"EKF2: {what} vs stock", a, EKF_RATIO_MAX * b,
                                 f"hexagen on EKF2: {what} RMS {100 * a:.1f} cm > {EKF_RATIO_MAX} x stock "
                                 f"{100 * b:.1f} cm"))
    return out


def judge(results: list[SIHResult]) -> list[str]:
    """The SITL criteria: on ground truth as `make verify`; on EKF2 within 1.2x of stock; no failsafe."""
    out = [f"{r.controller} ({'ground truth' if r.ground_truth else 'EKF2'}): failsafe or mode lost"
           for r in _by(results).values() if r.failsafe]
    return out + [c.why for c in tracking_criteria(results) if not c.ok]


def tracking(ekf: SIHResult, stock: SIHResult) -> dict[str, tuple[float, float]]:
    """{"hover", "circle"}: (hexagen's, the stock's) error on EKF2 as `judge` compares them, the
    root-sum-square of the xy and z RMS (m)."""
    return {"hover": (math.hypot(ekf.hover_rms_xy, ekf.hover_rms_z), math.hypot(stock.hover_rms_xy, stock.hover_rms_z)),
            "circle": (math.hypot(ekf.circle_rms_xy, ekf.circle_rms_z),
                       math.hypot(stock.circle_rms_xy, stock.circle_rms_z))}


def _rows(results) -> list[SIHResult]:
    """SIHResults, or their JSON dicts (a record), as SIHResults."""
    return [r if isinstance(r, SIHResult) else SIHResult(**r) for r in results]


def _by(results) -> dict:
    return {(r.controller, r.ground_truth): r for r in _rows(results)}


def effort_criteria(results, prediction: dict, torque_limit_nm) -> list[Criterion]:
    """The control-effort criteria of a law tuned for real motors, on EKF2: thrust σ and each torque
    σ against the design's prediction (`prediction`: design.json noise_prediction's "wrench"), the
    circle error on the estimate against the stock cascade of the same boot."""
    by = _by(results)
    ekf, stock = by.get(("hexagen", False)), by.get(("stock", False))
    if ekf is None or stock is None:
        raise PX4Error("no hexagen and stock flights on EKF2 in the record")
    k = EFFORT_PREDICTED_RATIO
    pt = prediction["thrust_std_n"]
    out = [Criterion("EKF2: thrust σ vs predicted", ekf.thrust_std_n, k * pt,
                     f"thrust σ {ekf.thrust_std_n:.3f} N > {k} x the predicted {pt:.3f} N")]
    for axis, a, p, lim in zip("xyz", ekf.torque_std_nm, prediction["torque_std_nm"], torque_limit_nm, strict=True):
        allowed = max(k * p, EFFORT_TORQUE_FLOOR * lim)
        out.append(Criterion(f"EKF2: torque {axis} σ vs predicted", a, allowed,
                             f"torque {axis} σ {a:.4f} N m > {allowed:.4f} N m (the larger of {k} x the predicted "
                             f"{p:.4f} and {100 * EFFORT_TORQUE_FLOOR:g} % of the {lim:.3f} N m limit)"))
    out.append(Criterion("EKF2: circle on the estimate vs stock", ekf.circle_rms_xy_estimate,
                         ESTIMATE_CIRCLE_RATIO * stock.circle_rms_xy_estimate,
                         f"circle on the estimate {100 * ekf.circle_rms_xy_estimate:.1f} cm > "
                         f"{ESTIMATE_CIRCLE_RATIO} x "
                         f"stock {100 * stock.circle_rms_xy_estimate:.1f} cm"))
    return out


def judge_effort(results, prediction: dict, torque_limit_nm) -> list[str]:
    """`effort_criteria`'s failures (tracking is `judge`'s)."""
    try:
        return [c.why for c in effort_criteria(results, prediction, torque_limit_nm) if not c.ok]
    except PX4Error as exc:
        return [str(exc)]


def pooled_effort(records: list, torque_limit_nm) -> list[str]:
    """hexagen's noise against the stock cascade's over recorded boots pooled: the mean σ of each
    over the boots; thrust at most POOLED_THRUST_RATIO x, each torque axis POOLED_TORQUE_RATIO x (or
    EFFORT_TORQUE_FLOOR of its limit). Failures, as messages."""
    hexa = [_by(r)[("hexagen", False)] for r in records]
    stock = [_by(r)[("stock", False)] for r in records]
    out = []
    a, b = np.mean([h.thrust_std_n for h in hexa]), np.mean([s.thrust_std_n for s in stock])
    if not a <= POOLED_THRUST_RATIO * b:
        out.append(f"pooled thrust σ {a:.3f} N > {POOLED_THRUST_RATIO} x the stock's {b:.3f} N")
    for i, (axis, lim) in enumerate(zip("xyz", torque_limit_nm, strict=True)):
        a, b = np.mean([h.torque_std_nm[i] for h in hexa]), np.mean([s.torque_std_nm[i] for s in stock])
        allowed = max(POOLED_TORQUE_RATIO * b, EFFORT_TORQUE_FLOOR * lim)
        if not a <= allowed:
            out.append(f"pooled torque {axis} σ {a:.4f} N m > {allowed:.4f} N m")
    return out


BOOTS_HEADER = ("| boot (ULog) | SIH vehicle; speed: asked / achieved | thrust σ, N: hexagen (predicted) / stock "
                "| torque σ x, y, z, N m: hexagen (predicted) / stock | tracking vs stock, hover / circle "
                "| circle on the estimate, cm: hexagen / stock |\n|---|---|---|---|---|---|")


def format_boots(records: list, prediction: dict) -> str:
    """The table of SIH boots (records of `hexagen px4 sitl --record`, one per boot): hexagen's
    thrust and torque σ on EKF2 beside the design's prediction (design.json noise_prediction) and
    the stock cascade's, the tracking ratios `judge` uses (root-sum-square of xy and z) and the
    circle errors on the estimate."""
    w = prediction["wrench"]
    lines = [BOOTS_HEADER]
    for i, rec in enumerate(records, 1):
        by = _by(rec)
        e, s = by[("hexagen", False)], by[("stock", False)]
        hover, circle = (a / b for a, b in tracking(e, s).values())
        torque = ", ".join(f"{a:.4f} ({p:.4f})" for a, p in zip(e.torque_std_nm, w["torque_std_nm"], strict=True))
        speed = "1 (real time)" if e.sih_speed is None else f"{e.sih_speed:g} / {e.sih_achieved:.2f}"
        speed = f"{e.sih_model or 'sihsim_hex'}; {speed}"
        lines.append(f"| {i} ({e.ulog}) | {speed} | {e.thrust_std_n:.3f} ({w['thrust_std_n']:.3f}) / "
                     f"{s.thrust_std_n:.3f} | "
                     f"{torque} / {', '.join(f'{b:.4f}' for b in s.torque_std_nm)} | {hover:.2f}x / {circle:.2f}x | "
                     f"{100 * e.circle_rms_xy_estimate:.1f} / {100 * s.circle_rms_xy_estimate:.1f} |")
    return "\n".join(lines)


def boot_criteria(record, design: dict) -> list[Criterion]:
    """Every per-boot SIH criterion of a record (tracking and effort), judged against `design`
    (design.json)."""
    return tracking_criteria(record) + effort_criteria(record, design["noise_prediction"]["wrench"],
                                                       design["torque_limit_nm"])


CI_PASS_TARGET = 0.975
"""The probability with which an honest build passes CI's SIH comparison (one boot), at least, as
`format_spread` bounds it from the recorded boots. Not 99.5 %: the tracking comparison with the stock
cascade on ground truth moves with EKF2's bias drawn at boot (in hover 0.89-0.99 x at 0.4-0.8 m of
bias, 0.66-0.91 x at 0.1-0.3 m), and a Student-t prediction over 15 boots with a union bound over the
criteria leaves about 1.4 % in its tail (docs/px4.md, "How the SIH criteria are judged")."""


@dataclass(frozen=True)
class Spread:
    """One criterion over recorded boots: its margins (value / limit), and the probability that one
    more honest boot exceeds its limit, from a Student-t prediction interval on ln(margin) (the
    boots taken as independent draws of a log-normal margin, its mean and σ unknown)."""

    name: str
    margins: tuple[float, ...]
    faster: tuple[bool, ...] = ()  # per margin: its boot flew SIH faster than real time

    @property
    def p_fail(self) -> float:
        from scipy import stats

        x = np.log(np.asarray(self.margins))
        n = x.size
        if n < 3:
            return math.nan
        s = float(np.std(x, ddof=1))
        if s == 0.0:
            return 0.0 if x[0] < 0 else 1.0
        return float(stats.t.sf(-float(np.mean(x)) / (s * math.sqrt(1.0 + 1.0 / n)), n - 1))


def _of_this_harness(record) -> bool:
    """A record of the current harness: SIH flew the generated airframe (its SITL airframe, the
    rotors and thrust curve of sih_vehicle.py), which the record names. Earlier records flew PX4's
    sihsim_hex (a Hexa-X with linear rotors and THR_MDL_FAC 0); they are still judged, each, but a
    spread is a property of one vehicle and harness, so only this one's records enter it."""
    return _rows(record)[0].sih_model is not None


def current(records: list) -> list:
    """The records of the current harness (`_of_this_harness`)."""
    return [r for r in records if _of_this_harness(r)]


def spreads(records: list, design: dict) -> list[Spread]:
    """Each criterion of `boot_criteria` over the current harness's records, in its order."""
    per = [(_speed(r) > 1.0, boot_criteria(r, design)) for r in current(records)]
    if not per:
        return []
    out = []
    for i, name in enumerate(c.name for c in per[0][1]):
        out.append(Spread(name, tuple(b[i].margin for _, b in per), tuple(fast for fast, _ in per)))
    return out


SPREAD_HEADER = ("| criterion | margin (value / limit) over the boots: min, mean, max | mean margin: real time / "
                 "faster | one more honest boot fails it |\n|---|---|---|---|")


def _speed(record) -> float:
    """The speed factor a record's boot asked of SIH (1 for records from before it was logged)."""
    s = _rows(record)[0].sih_speed
    return 1.0 if s is None else s


def format_spread(records: list, design: dict) -> str:
    """docs/px4.md's table of the criteria's spread over the recorded boots (`hexagen px4 boots`): per
    criterion the margins, their mean over the boots flown in real time and over those flown faster
    (PX4_SIM_SPEED_FACTOR > 1), and the probability that an honest boot fails it; then their sum,
    which bounds the chance that CI's one boot fails any (a union bound), and the failsafe count."""
    rows = spreads(records, design)
    older = len(records) - len(current(records))
    speeds = np.array([_speed(r) > 1.0 for r in current(records)])
    lines = [SPREAD_HEADER]
    for s in rows:
        m, fast = np.asarray(s.margins), np.asarray(s.faster, dtype=bool)
        p = s.p_fail
        by = " / ".join(f"{m[g].mean():.3f}" if g.any() else "-" for g in (~fast, fast))
        lines.append(f"| {s.name} | {m.min():.3f}, {m.mean():.3f}, {m.max():.3f} | {by} | "
                     f"{'< 1e-6' if p < 1e-6 else f'{p:.1e}'} |")
    total = sum(s.p_fail for s in rows)
    failsafes = sum(any(r.failsafe for r in _rows(rec)) for rec in records)
    lines.append(f"\nOver the {len(speeds)} boots of this harness, SIH flying the generated airframe "
                 f"({int((~speeds).sum())} in real time, {int(speeds.sum())} faster; the {older} earlier boots, on "
                 f"PX4's sihsim_hex, are judged each but not counted here): an "
                 f"honest boot fails some criterion with probability at most {100 * total:.2f} % (the sum), so CI "
                 f"passes with at least {100 * (1 - total):.2f} % (target {100 * CI_PASS_TARGET:g} %); failsafes "
                 f"or modes lost, over all {len(records)} boots: {failsafes}.")
    return "\n".join(lines)


def ci_pass_probability(records: list, design: dict) -> float:
    """1 - the sum of the criteria's failure probabilities over `records` (`format_spread`)."""
    return 1.0 - sum(s.p_fail for s in spreads(records, design))


def format_results(results) -> str:
    """The table `hexagen px4 sitl` prints and the README shows (results or their JSON dicts)."""
    rows = _rows(results)
    return "\n".join([HEADER, *(r.row() for r in rows)])
