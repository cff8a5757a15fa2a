"""Monte-Carlo campaigns: a campaign file, one flight per run, parameters drawn from (seed, run).

A campaign file (TOML) names a base scenario of verify/flight/scenarios.toml and a distribution per
uncertain parameter. Run i of a campaign with seed S draws each parameter NAME from its own
stream, ``SeedSequence(S, spawn_key=(i, crc32(NAME)))``, so a run's draws depend on nothing
but (S, i, NAME): any run re-flies alone, bit for bit, and adding a parameter to a campaign
leaves the draws of the others unchanged (common random numbers across a study's points).
The gust and sensor-noise seeds of a run come from two more such streams.

This module is the pure part (file, draws, one flight, one batch); `hexagen.verify.campaign.runner`
executes batches on Dask and `hexagen.verify.campaign.report` writes the report.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.special import ndtr, ndtri

from hexagen import resource
from hexagen.model.airframe import Airframe, load_airframe, resolve_airframe
from hexagen.model.vocabulary import SUBSYSTEM_NAMES
from hexagen.verify.flight import metrics as M
from hexagen.verify.flight import scenarios as S

CAMPAIGNS = resource("verify", "campaign", "campaigns")
"""The campaign files shipped with hexagen (`hexagen campaign NAME` finds them by name)."""

INF = math.inf


@dataclass(frozen=True)
class Domain:
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    unit: str
    doc: str
    integer: bool = False

    def contains(self, x: float) -> bool:
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below and (not self.integer or float(x).is_integer())

    def text(self) -> str:
        lo = "(-inf" if self.lo == -INF else f"{'(' if self.lo_open else '['}{self.lo:g}"
        hi = "inf)" if self.hi == INF else f"{self.hi:g}{')' if self.hi_open else ']'}"
        return f"{lo}, {hi}" + (" (integers)" if self.integer else "")


def _scale(doc: str, zero_ok: bool = False) -> Domain:
    return Domain(0.0, INF, not zero_ok, True, "x design", f"{doc}, as a factor on the airframe's value")


PARAMETERS: dict[str, Domain] = {
    "mass": _scale("plant mass"),
    "inertia": _scale("plant inertia, all three axes together"),
    "Ix": _scale("plant inertia about body x"),
    "Iy": _scale("plant inertia about body y"),
    "Iz": _scale("plant inertia about body z"),
    "Jp": _scale("rotor inertia", zero_ok=True),
    "k": _scale("motor constant (thrust coefficient k)"),
    "c": _scale("rotor drag-torque coefficient c", zero_ok=True),
    "omega_max": _scale("motor top speed"),
    "drag": _scale("body drag area, all three axes together", zero_ok=True),
    "CdA_x": _scale("body drag area along x", zero_ok=True),
    "CdA_y": _scale("body drag area along y", zero_ok=True),
    "CdA_z": _scale("body drag area along z", zero_ok=True),
    "rho": _scale("air density"),
    "tau_motor": Domain(0.0, 1.0, False, False, "s", "motor time constant (absolute)"),
    "wind_mean": Domain(0.0, 30.0, False, False, "m/s", "mean wind speed"),
    "wind_direction_deg": Domain(-INF, INF, True, True, "deg", "direction the wind blows toward, "
                                 "counter-clockwise from east"),
    "turbulence_w20": Domain(0.0, 30.0, False, False, "m/s", "Dryden gust intensity (wind at 20 ft)"),
    "noise_scale": Domain(0.0, INF, False, True, "x scenario", "sensor noise, as a factor on the "
                          "base scenario's noise_std"),
    "noise_pos": Domain(0.0, INF, False, True, "m", "position noise std"),
    "noise_vel": Domain(0.0, INF, False, True, "m/s", "velocity noise std"),
    "noise_angle": Domain(0.0, INF, False, True, "rad", "attitude noise std"),
    "noise_rate": Domain(0.0, INF, False, True, "rad/s", "angle-rate noise std"),
    "delay": Domain(0.0, 1.0, False, False, "periods", "measurement delay", integer=True),
    "roll0_deg": Domain(-60.0, 60.0, False, False, "deg", "initial roll"),
    "pitch0_deg": Domain(-60.0, 60.0, False, False, "deg", "initial pitch"),
    "yaw0_deg": Domain(-INF, INF, True, True, "deg", "initial yaw"),
    "lost_channel": Domain(1.0, 6.0, False, False, "", "output channel of the rotor lost (a rotor_failure "
                           "scenario)", integer=True),
    "failure_time": Domain(0.0, INF, False, True, "s", "when the rotor is lost (a rotor_failure scenario)"),
    "report_delay": Domain(0.0, INF, False, True, "s", "how long after the loss the mixer is told (a "
                           "rotor_failure scenario)"),
    **{f"gamma_{s}": Domain(0.0, INF, False, True, "", f"robust gain of subsystem {s} (absolute; "
                            "must stay below the design's gamma_max)") for s in SUBSYSTEM_NAMES},
    "gamma_scale": Domain(0.0, INF, False, True, "x design", "every subsystem's robust gain, as a factor "
                          "on the design's (must stay below gamma_max)"),
}
"""Everything a campaign may draw: the truth plant's parameters, the wind, sensor noise and
delay, initial attitude and the controller's run-time γ."""

DISTRIBUTIONS = {"uniform": ({"low", "high"}, set()), "normal": ({"mean", "std"}, {"min", "max"}),
                 "choice": ({"values"}, {"weights"}), "constant": ({"value"}, set())}
"""Distribution name -> (required keys, optional keys). A normal with min/max is truncated
(exactly, by inverse CDF), never clipped."""

_TOP = {"name", "description", "scenario", "airframe", "seed", "batch", "duration", "settle_time",
        "effort_noise", "noise_model", "success", "report", "parameters"}
WHITE_NOISE = ("noise_pos", "noise_vel", "noise_angle", "noise_rate")
"""The white-noise parameters (σ per state kind); with noise_model "airframe" only noise_scale."""
_SUCCESS = {"rms_xy", "rms_z", "tilt_deg", "max_xy", "touchdown_speed"}
FAILURE_DRAWS = ("lost_channel", "failure_time", "report_delay")
"""Draws that change the base scenario's rotor_failure (which it must have)."""
_REPORT = {"envelope", "versus"}
DEFAULT_BATCH = 20


class CampaignError(ValueError):
    """A user error in a campaign file, as one line ``FILE: FIELD: RULE``."""

    def __init__(self, path: str | Path, field: str, rule: str):
        super().__init__(f"{path}: {field}: {rule}")


@dataclass(frozen=True)
class Distribution:
    kind: str
    args: dict

    def sample(self, rng: np.random.Generator) -> float:
        a = self.args
        if self.kind == "constant":
            return float(a["value"])
        if self.kind == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.kind == "normal":
            lo, hi = a.get("min", -INF), a.get("max", INF)
            u = rng.uniform(ndtr((lo - a["mean"]) / a["std"]), ndtr((hi - a["mean"]) / a["std"]))
            return float(min(max(a["mean"] + a["std"] * ndtri(u), lo), hi))
        values, weights = a["values"], a.get("weights")
        p = None if weights is None else np.asarray(weights, float) / np.sum(weights)
        return float(values[int(rng.choice(len(values), p=p))])

    def describe(self) -> str:
        a = self.args
        if self.kind == "constant":
            return f"{a['value']:g}"
        if self.kind == "uniform":
            return f"uniform [{a['low']:g}, {a['high']:g}]"
        if self.kind == "normal":
            lo, hi = a.get("min", -INF), a.get("max", INF)
            trunc = f", truncated to [{lo:g}, {hi:g}]" if "min" in a or "max" in a else ""
            return f"normal({a['mean']:g}, {a['std']:g}){trunc}"
        w = f", weights {a['weights']}" if "weights" in a else ""
        return f"choice {[float(v) for v in a['values']]}{w}"


@dataclass(frozen=True)
class Campaign:
    path: str  # as given
    name: str
    description: str
    sha256: str  # of the campaign file's bytes
    scenario: S.Scenario  # the base scenario with the file's duration/settle overrides
    airframe: Airframe  # read and validated once, with its path and sha256; pickled to the workers, so
    # a worker on another host flies exactly the client's airframe and needs no shared folder
    seed: int
    batch: int
    effort_noise: bool
    noise_model: str  # "white" (the scenario's noise_std and the noise_* draws) or "airframe" ([noise])
    success: dict
    parameters: dict[str, Distribution]
    envelope: tuple[str, str] | None
    versus: str | None
    gamma_design: tuple[float, ...]  # the design's γ per subsystem (order of SUBSYSTEM_NAMES)
    gamma_limit: tuple[float, ...]  # the C clamp (largest float32 below γ_max)
    noise_error: tuple[float, float] = (0.0, 0.0)  # m, (xy, z): noise_model "airframe", the design's
    # predicted steady-state tracking error σ that the [noise] alone causes at noise_scale 1 (codegen/noise.py)
    overrides: dict = field(default_factory=dict)  # parameters fixed by a study point
    q_scale: float = 1.0  # a study's factor on every subsystem's Q (R fixed): a redesign

    def with_parameters(self, fixed: dict[str, float], label: str) -> Campaign:
        """This campaign with some parameters replaced by constants (a study point)."""
        params = dict(self.parameters)
        for k, v in fixed.items():
            params[k] = Distribution("constant", {"value": float(v)})
        return dataclasses.replace(self, parameters=params, overrides={**self.overrides, **fixed},
                                   name=f"{self.name} [{label}]")


def resolve_campaign(spec: str | Path) -> Path:
    """`spec` when it names a file, else the shipped campaign of that name."""
    path = Path(spec)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return path
    shipped = CAMPAIGNS / f"{spec}.toml"
    return shipped if shipped.exists() else path


def shipped_campaigns() -> list[str]:
    return sorted(p.stem for p in CAMPAIGNS.glob("*.toml"))


def _number(path, fieldname, v, integer=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CampaignError(path, fieldname, f"must be a number, got {type(v).__name__}")
    if not math.isfinite(v):
        raise CampaignError(path, fieldname, "must be finite")
    if integer and not float(v).is_integer():
        raise CampaignError(path, fieldname, f"must be an integer, got {v!r}")
    return float(v)


def _distribution(path, fieldname: str, spec: object, dom: Domain) -> Distribution:
    if not isinstance(spec, dict):
        raise CampaignError(path, fieldname, "must be a table with dist = uniform | normal | choice | constant")
    kind = spec.get("dist")
    if kind not in DISTRIBUTIONS:
        raise CampaignError(path, f"{fieldname}.dist", f"must be one of {', '.join(DISTRIBUTIONS)}, got {kind!r}")
    req, opt = DISTRIBUTIONS[kind]
    for k in sorted(set(spec) - req - opt - {"dist"}):
        raise CampaignError(path, f"{fieldname}.{k}", f"unknown key for a {kind} distribution")
    for k in sorted(req - set(spec)):
        raise CampaignError(path, f"{fieldname}.{k}", f"missing (a {kind} distribution needs {', '.join(sorted(req))})")
    where = f"{fieldname} must lie in {dom.text()}"
    args: dict = {}
    if kind == "choice":
        values, weights = spec["values"], spec.get("weights")
        if not isinstance(values, list) or not values:
            raise CampaignError(path, f"{fieldname}.values", "must be a non-empty list")
        args["values"] = [_number(path, f"{fieldname}.values[{i}]", v) for i, v in enumerate(values)]
        for i, v in enumerate(args["values"]):
            if not dom.contains(v):
                raise CampaignError(path, f"{fieldname}.values[{i}]", f"{v:g} is outside the range: {where}")
        if weights is not None:
            if not isinstance(weights, list) or len(weights) != len(values):
                raise CampaignError(path, f"{fieldname}.weights", f"must be a list of {len(values)} numbers")
            args["weights"] = [_number(path, f"{fieldname}.weights[{i}]", w) for i, w in enumerate(weights)]
            if min(args["weights"]) < 0 or sum(args["weights"]) <= 0:
                raise CampaignError(path, f"{fieldname}.weights", "must be >= 0 with a positive sum")
        return Distribution(kind, args)
    for k in sorted(req | (opt & set(spec))):
        args[k] = _number(path, f"{fieldname}.{k}", spec[k])
    if dom.integer:
        raise CampaignError(path, f"{fieldname}.dist", f"an integer parameter takes choice or constant, not {kind}")
    if kind == "constant":
        support = (args["value"], args["value"])
    elif kind == "uniform":
        if not args["low"] < args["high"]:
            raise CampaignError(path, f"{fieldname}.high", f"must be > low ({args['low']:g}), got {args['high']:g}")
        support = (args["low"], args["high"])
    else:
        if not args["std"] > 0:
            raise CampaignError(path, f"{fieldname}.std", f"must be > 0, got {args['std']:g}")
        lo, hi = args.get("min", -INF), args.get("max", INF)
        if not lo < hi:
            raise CampaignError(path, f"{fieldname}.max", f"must be > min ({lo:g}), got {hi:g}")
        if ndtr((hi - args["mean"]) / args["std"]) - ndtr((lo - args["mean"]) / args["std"]) < 1e-9:
            raise CampaignError(path, fieldname, "the truncation [min, max] holds no probability mass")
        support = (lo, hi)
    for end, key in zip(support, ("low/min/value", "high/max/value"), strict=True):
        if not dom.contains(end) and not (math.isinf(end) and math.isinf(dom.lo if end < 0 else dom.hi)):
            hint = " (a normal needs min and max inside it)" if kind == "normal" else ""
            raise CampaignError(path, fieldname, f"support reaches {end:g} ({key}): {where}{hint}")
    return Distribution(kind, args)


def load_campaign(spec: str | Path) -> Campaign:
    """Read and validate a campaign file; every broken rule raises CampaignError (one line)."""
    from hexagen.codegen.design import build_design

    path = resolve_campaign(spec)
    try:
        raw = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError):
        raise CampaignError(path, "(file)", f"no such file (or shipped campaign: {', '.join(shipped_campaigns())})") \
            from None
    try:
        data = tomllib.loads(raw.decode())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CampaignError(path, "(toml)", str(exc).splitlines()[0]) from None
    for k in sorted(set(data) - _TOP):
        raise CampaignError(path, k, f"unknown key (known: {', '.join(sorted(_TOP))})")
    scenarios = S.load_scenarios()
    if "scenario" not in data:
        raise CampaignError(path, "scenario", "missing: name a base scenario of `hexagen scenarios`")
    if data["scenario"] not in scenarios:
        raise CampaignError(path, "scenario", f"unknown scenario {data['scenario']!r}; known: {', '.join(scenarios)}")
    sc = scenarios[data["scenario"]]
    for k in ("name", "description", "airframe"):
        if k in data and not isinstance(data[k], str):
            raise CampaignError(path, k, "must be a string")
    from hexagen.model.airframe import AirframeError

    af_path = resolve_airframe(data.get("airframe", sc.airframe))
    if "airframe" in data and not Path(data["airframe"]).is_absolute() and (path.parent / data["airframe"]).exists():
        af_path = path.parent / data["airframe"]  # a file beside the campaign file
    try:
        af = load_airframe(af_path)
        design = build_design(af)
    except AirframeError as exc:
        raise CampaignError(path, "airframe", str(exc)) from None
    over = {}
    for k in ("duration", "settle_time"):
        if k in data:
            v = _number(path, k, data[k])
            if not v > 0 if k == "duration" else v < 0:
                raise CampaignError(path, k, "must be > 0" if k == "duration" else "must be >= 0")
            over[k] = v
    sc = dataclasses.replace(sc, **over)
    if sc.settle_time >= sc.duration:
        raise CampaignError(path, "settle_time", f"must be < duration ({sc.duration:g} s)")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(path, "seed", f"must be an integer >= 0, got {seed!r}")
    batch = data.get("batch", DEFAULT_BATCH)
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 100_000:
        raise CampaignError(path, "batch", f"must be an integer in [1, 100000], got {batch!r}")
    effort = data.get("effort_noise", False)
    if not isinstance(effort, bool):
        raise CampaignError(path, "effort_noise", "must be true or false")
    noise_model = data.get("noise_model", sc.noise_model)
    if noise_model not in S.NOISE_MODELS:
        raise CampaignError(path, "noise_model", f"must be one of {', '.join(map(repr, S.NOISE_MODELS))}, "
                                                 f"got {noise_model!r}")
    if noise_model == "airframe" and af.noise is None:
        raise CampaignError(path, "noise_model", f"\"airframe\" needs a [noise] table in {af.path}")
    success = {k: sc.thresholds[k] for k in ("rms_xy", "rms_z", "tilt_deg", "max_xy", "touchdown_speed")
               if k in sc.thresholds}
    succ = data.get("success", {})
    if not isinstance(succ, dict):
        raise CampaignError(path, "success", "must be a table of " + ", ".join(sorted(_SUCCESS)))
    for k, v in succ.items():
        if k not in _SUCCESS:
            raise CampaignError(path, f"success.{k}", f"unknown key (known: {', '.join(sorted(_SUCCESS))})")
        success[k] = _number(path, f"success.{k}", v)
        if not success[k] > 0:
            raise CampaignError(path, f"success.{k}", "must be > 0")
    params_raw = data.get("parameters", {})
    if not isinstance(params_raw, dict):
        raise CampaignError(path, "parameters", "must be a table of [parameters.NAME] tables")
    gamma_design = tuple(design.subsystem(s).gamma for s in SUBSYSTEM_NAMES)
    gamma_limit = tuple(design.subsystem(s).gamma_limit for s in SUBSYSTEM_NAMES)
    params = {}
    for name, pspec in params_raw.items():
        f = f"parameters.{name}"
        if name not in PARAMETERS:
            raise CampaignError(path, f, f"unknown parameter (known: {', '.join(PARAMETERS)})")
        if noise_model == "airframe" and name in WHITE_NOISE:
            raise CampaignError(path, f, "a white-noise sigma: with noise_model = \"airframe\" draw noise_scale "
                                         "(a factor on the airframe's [noise] sigmas)")
        params[name] = _distribution(path, f, pspec, PARAMETERS[name])
        _check_gamma(path, f, name, params[name], gamma_design, gamma_limit)
        if name in FAILURE_DRAWS and not sc.rotor_failure:
            raise CampaignError(path, f, f"draws a rotor failure: the base scenario {sc.name!r} has no rotor_failure")
    groups = [("inertia", ("Ix", "Iy", "Iz")), ("drag", ("CdA_x", "CdA_y", "CdA_z")),
              ("gamma_scale", tuple(f"gamma_{s}" for s in SUBSYSTEM_NAMES)),
              ("noise_scale", WHITE_NOISE)]
    for group, members in groups:
        for m in members:
            if group in params and m in params:
                raise CampaignError(path, f"parameters.{m}", f"conflicts with parameters.{group} (pick one)")
    envelope, versus = None, None
    rep = data.get("report", {})
    if not isinstance(rep, dict):
        raise CampaignError(path, "report", "must be a table")
    for k in sorted(set(rep) - _REPORT):
        raise CampaignError(path, f"report.{k}", f"unknown key (known: {', '.join(sorted(_REPORT))})")
    if "envelope" in rep:
        env = rep["envelope"]
        if not (isinstance(env, list) and len(env) == 2 and all(e in params for e in env) and env[0] != env[1]):
            raise CampaignError(path, "report.envelope", "must name two different parameters of [parameters]")
        envelope = (env[0], env[1])
    if "versus" in rep:
        if rep["versus"] not in params:
            raise CampaignError(path, "report.versus", "must name a parameter of [parameters]")
        versus = rep["versus"]
    noise_error = (0.0, 0.0)
    if noise_model == "airframe":
        e = {n: d["error_std"][0] for n, d in design.noise_prediction["subsystems"].items()}
        noise_error = (math.hypot(e["theta"], e["phi"]), e["z"])  # x is x-theta's, y y-phi's first state
    shown = str(spec) if path.parent == CAMPAIGNS and str(spec) == path.stem else str(path)
    return Campaign(noise_error=noise_error, path=shown, name=data.get("name", path.stem),
                    description=data.get("description", ""),
                    sha256=hashlib.sha256(raw).hexdigest(), scenario=sc, airframe=af, seed=seed, batch=batch,
                    effort_noise=effort, noise_model=noise_model,
                    success=success, parameters=params, envelope=envelope, versus=versus,
                    gamma_design=gamma_design, gamma_limit=gamma_limit)


def _support(d: Distribution) -> tuple[float, float]:
    a = d.args
    if d.kind == "constant":
        return a["value"], a["value"]
    if d.kind == "uniform":
        return a["low"], a["high"]
    if d.kind == "normal":
        return a.get("min", -INF), a.get("max", INF)
    return min(a["values"]), max(a["values"])


def _check_gamma(path, f, name, d: Distribution, design, limit) -> None:
    hi = _support(d)[1]
    if name == "gamma_scale":
        worst = max(hi * g / lim for g, lim in zip(design, limit, strict=True) if g > 0) if any(design) else 0
        if worst > 1:
            raise CampaignError(path, f, f"support reaches {hi:g}: gamma_scale must keep every gamma below "
                                         f"gamma_max (largest allowed scale {hi / worst:.6g})")
    elif name.startswith("gamma_"):
        lim = limit[SUBSYSTEM_NAMES.index(name[6:])]
        if hi > lim:
            raise CampaignError(path, f, f"support reaches {hi:g}: must stay below gamma_max ({lim:.6g})")


# -- one run -------------------------------------------------------------------------------

def stream(seed: int, run: int, name: str) -> np.random.Generator:
    """The random stream of one parameter of one run: independent of every other (run, name)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run, zlib.crc32(name.encode()))))


def draw(c: Campaign, run: int, seed: int | None = None) -> dict:
    """The parameters of run `run`: each declared parameter, and the gust and noise seeds."""
    seed = c.seed if seed is None else seed
    out = {name: d.sample(stream(seed, run, name)) for name, d in c.parameters.items()}
    for name in ("gust_seed", "noise_seed"):
        out[name] = int(stream(seed, run, name).integers(0, 2**31 - 1))
    return out


@dataclass
class RunInputs:
    scenario: S.Scenario
    p: np.ndarray
    s0: np.ndarray
    w0: np.ndarray
    ref: np.ndarray
    wind: np.ndarray
    noise: np.ndarray | None
    delay: int
    gamma: np.ndarray
    rotor_failure: tuple[int, float, float] | None = None  # ClosedLoop.fly's: (channel, t_fail, t_report)


def inputs(c: Campaign, af, values: dict) -> RunInputs:
    """The closed loop's inputs for one run's drawn values."""
    v = values
    sc = c.scenario
    plant = dict(sc.plant)
    absolute = list(sc.absolute)
    for name in ("mass", "Jp", "k", "c", "omega_max", "rho", "Ix", "Iy", "Iz", "CdA_x", "CdA_y", "CdA_z"):
        if name in v:
            plant[name] = plant.get(name, 1.0) * v[name] if name not in absolute else plant[name] * v[name]
    for group, members in (("inertia", ("Ix", "Iy", "Iz")), ("drag", ("CdA_x", "CdA_y", "CdA_z"))):
        if group in v:
            for m in members:
                plant[m] = plant[m] * v[group] if m in plant else v[group]
    if "tau_motor" in v:
        plant["tau_motor"] = v["tau_motor"]
        absolute = [*absolute, "tau_motor"] if "tau_motor" not in absolute else absolute
    att = list(sc.initial_attitude_deg)
    for i, k in enumerate(("roll0_deg", "pitch0_deg", "yaw0_deg")):
        if k in v:
            att[i] = v[k]
    noise_std = list(sc.noise_std)
    if "noise_scale" in v:
        noise_std = [s * v["noise_scale"] for s in noise_std]
    for i, k in enumerate(("noise_pos", "noise_vel", "noise_angle", "noise_rate")):
        if k in v:
            noise_std[i] = v[k]
    sc = dataclasses.replace(
        sc, plant=plant, absolute=absolute, initial_attitude_deg=att, noise_std=noise_std,
        wind_mean=v.get("wind_mean", sc.wind_mean),
        wind_direction_deg=v.get("wind_direction_deg", sc.wind_direction_deg),
        turbulence_w20=v.get("turbulence_w20", sc.turbulence_w20), delay=int(v.get("delay", sc.delay)),
        seed=v["gust_seed"])
    failure = None
    if sc.rotor_failure:
        rf = dict(sc.rotor_failure)
        rf["time"] = v.get("failure_time", rf["time"])
        rf["report_delay"] = v.get("report_delay", rf.get("report_delay", 0.0))
        sc = dataclasses.replace(sc, rotor_failure=rf)
        failure = sc.failure_of(int(v.get("lost_channel", sc.failed_channels()[0])))
    p = S.plant_params(af, sc)
    ref = S.reference(sc, af.h)
    n = ref.shape[0]
    s0, w0 = S.initial_state(af, sc, p)
    noise = None
    if c.noise_model == "airframe":  # the estimate's error as EKF2's: Gauss-Markov per state, σ scaled
        scale = v.get("noise_scale", 1.0)
        table = {k: ([x * scale for x in val] if k.endswith("_std") else val) for k, val in af.noise.items()}
        noise = S.gauss_markov_noise(table, n, af.h, v["noise_seed"]) if scale > 0 else None
    elif any(noise_std):
        pos, vel, ang, rate = noise_std
        std = np.array([pos, vel, pos, vel, pos, vel, ang, rate, ang, rate, ang, rate])
        noise = np.random.default_rng(v["noise_seed"]).standard_normal((n, 12)) * std
    gamma = np.array([v.get(f"gamma_{s}", g * v.get("gamma_scale", 1.0))
                      for s, g in zip(SUBSYSTEM_NAMES, c.gamma_design, strict=True)])
    return RunInputs(sc, p, s0, w0, ref, S.wind(sc, n, af.h), noise, sc.delay, gamma, failure)


EFFORT_NAMES = ("thrust_noise", "tau_x_noise", "tau_y_noise", "tau_z_noise")
"""std (N, N m) after the settle time of the wrench difference between a run and its noise-free
twin: the control effort that the sensor noise alone causes."""


_LOOPS: dict = {}
"""(airframe bytes, Q scale) -> the compiled closed loop of this process."""


def scaled_airframe(af: Airframe, q_scale: float) -> Airframe:
    """The airframe with every subsystem's Q multiplied by `q_scale` and γ kept at the same
    fraction of the new γ_max as the airframe's γ is of its γ_max (R unchanged)."""
    from hexagen.codegen.design import build_design
    from hexagen.model.airframe import Tuning

    base = build_design(af)
    zero = dataclasses.replace(af, tunings={n: Tuning(t.Q * q_scale, t.R, 0.0) for n, t in af.tunings.items()})
    d0 = build_design(zero)
    tunings = {}
    for n, t in af.tunings.items():
        b, z = base.subsystem(n), d0.subsystem(n)
        frac = 0.0 if b.gamma_max is None or not t.gamma else t.gamma / b.gamma_max
        g = t.gamma if z.gamma_max is None else frac * z.gamma_max
        tunings[n] = Tuning(t.Q * q_scale, t.R, g)
    return dataclasses.replace(af, tunings=tunings)


def scaled_design(af: Airframe, q_scale: float):
    """(airframe, design) of `scaled_airframe`."""
    from hexagen.codegen.design import build_design

    af2 = scaled_airframe(af, q_scale)
    return af2, build_design(af2)


def loop_for(c: Campaign):
    """The compiled closed loop of a campaign: the airframe's generated C, or for a Q-scaled
    study point the C of that redesign (`closed_loop` renders either into the build cache, keyed
    by content)."""
    key = (c.airframe.sha256, c.q_scale)
    if key not in _LOOPS:  # the redesign, rendering and build happen once per process, not per flight
        from hexagen.verify.flight.fly import closed_loop

        af = c.airframe if c.q_scale == 1.0 else scaled_airframe(c.airframe, c.q_scale)
        _LOOPS[key] = closed_loop(af)
    return _LOOPS[key]


NOISE_SHARE_MARGIN = 1.5
"""With the airframe's [noise], a run's noise share (the RMS of its error minus its noise-free
twin's) may be at most this times the design's predicted σ at the run's noise_scale. The share's
spread over 1000 runs of circle-gusts-tuned at another seed (2) is argued in that campaign file."""
NOISE_SHARE_NAMES = ("rms_xy_wind", "rms_z_wind", "rms_xy_noise", "rms_z_noise")
"""noise_model "airframe": the RMS errors of the noise-free twin (the wind's share) and of the
run's error minus the twin's (the noise's share), after the settle time."""


def noise_shares(c: Campaign, traj, twin, settle_time: float, scale: float) -> tuple[dict, list[str]]:
    """(the four NOISE_SHARE_NAMES figures, failures) of a run flown with the airframe's [noise].
    EKF2's errors are correlated over seconds: the loop follows them, no law removes them, and
    the truth's error is theirs as much as the law's (12 cm horizontally and 5.4 cm vertically
    for s550-tuned, predicted). In the linear regime the error is the sum of the wind's share,
    exactly the noise-free twin's, and the noise's, the difference: the twin is judged by the
    campaign's limits (the wind still holds), the difference by the design's prediction of it
    (the noise did what the design said, nothing nonlinear added to it)."""
    k = min(len(traj.t), len(twin.t))
    after = traj.t[:k] >= settle_time
    e = (traj.s[:k, 0:3] - traj.ref[:k, 0:3])[after]
    e_twin = (twin.s[:k, 0:3] - twin.ref[:k, 0:3])[after]
    d = e - e_twin
    rms = lambda x: float(np.sqrt(np.mean(x))) if x.size else math.nan  # noqa: E731
    out = {"rms_xy_wind": rms(np.sum(e_twin[:, :2] ** 2, axis=1)), "rms_z_wind": rms(e_twin[:, 2] ** 2),
           "rms_xy_noise": rms(np.sum(d[:, :2] ** 2, axis=1)), "rms_z_noise": rms(d[:, 2] ** 2)}
    fails = []
    for axis, lim in (("xy", c.success["rms_xy"]), ("z", c.success["rms_z"])):
        if not out[f"rms_{axis}_wind"] < lim:
            fails.append(f"wind's share rms_{axis} {out[f'rms_{axis}_wind']:.4f} m >= {lim} m")
    for axis, pred in (("xy", c.noise_error[0]), ("z", c.noise_error[1])):
        lim = NOISE_SHARE_MARGIN * scale * pred
        if not out[f"rms_{axis}_noise"] <= lim:
            fails.append(f"noise's share rms_{axis} {out[f'rms_{axis}_noise']:.4f} m > {NOISE_SHARE_MARGIN} x the "
                         f"predicted {scale * pred:.4f} m")
    return out, fails


def fly_run(c: Campaign, run: int, seed: int | None = None):
    """Fly run `run`: (row, trajectory). The row holds the drawn values, the metrics, the
    verdict against the campaign's success criteria, and, with effort_noise, the effort noise."""
    loop = loop_for(c)
    values = draw(c, run, seed)
    x = inputs(c, loop.af, values)
    traj = loop.fly(x.p, x.s0, x.w0, x.ref, x.wind, x.noise, x.delay, x.gamma, rotor_failure=x.rotor_failure)
    m = M.compute(traj, x.scenario.settle_time)
    # the noise-free twin (without noise, the run itself), flown once for whichever needs it
    twin = traj
    if x.noise is not None and (c.noise_model == "airframe" or c.effort_noise):
        twin = loop.fly(x.p, x.s0, x.w0, x.ref, x.wind, None, x.delay, x.gamma, rotor_failure=x.rotor_failure)
    if c.noise_model == "airframe":  # the tracking limits judge the wind's share (noise_shares)
        fails = M.judge(m, c.success, report_only=True)
        if m.max_tilt_deg >= c.success["tilt_deg"]:
            fails.append(f"tilt {m.max_tilt_deg:.1f} deg >= {c.success['tilt_deg']} deg")
        shares, more = noise_shares(c, traj, twin, x.scenario.settle_time, values.get("noise_scale", 1.0))
        fails += more
    else:
        fails = M.judge(m, c.success, report_only=False)
    row = {"run": run, **{k: values[k] for k in c.parameters}, "gust_seed": values["gust_seed"],
           "noise_seed": values["noise_seed"], **m.as_row(), "success": not fails,
           **({"max_xy": m.max_xy, "touchdown_speed": m.touchdown_speed} if x.rotor_failure else {}),
           "failure": "; ".join(fails)}
    after = traj.t >= x.scenario.settle_time
    w = traj.wrench[after].astype(float)
    row["thrust_std"] = float(np.std(w[:, 0])) if len(w) else math.nan
    if c.noise_model == "airframe":
        row.update(shares)
    if c.effort_noise:
        if x.noise is None:
            row.update(dict.fromkeys(EFFORT_NAMES, 0.0))
        else:
            k = min(len(twin.t), len(traj.t))
            d = (traj.wrench[:k] - twin.wrench[:k]).astype(float)[traj.t[:k] >= x.scenario.settle_time]
            row.update({n: float(np.std(d[:, i])) if len(d) else math.nan for i, n in enumerate(EFFORT_NAMES)})
    return row, traj


def fly_batch(c: Campaign, runs: list[int]) -> list[dict]:
    """Fly a batch of runs in this process (a Dask task); the compiled loop is built once per
    process and reused for every run of every batch."""
    return [fly_run(c, r)[0] for r in runs]


def columns(c: Campaign) -> list[str]:
    """Column order of the results table."""
    cols = ["run", *c.parameters, "gust_seed", "noise_seed", "rms_x", "rms_y", "rms_z", "max_x", "max_y",
            "max_z", "rms_xy", "tilt_deg", "saturated", "diverged", "success", "failure", "thrust_std"]
    if c.scenario.rotor_failure:
        cols[cols.index("tilt_deg") + 1:cols.index("tilt_deg") + 1] = ["max_xy", "touchdown_speed"]
    return (cols + (list(NOISE_SHARE_NAMES) if c.noise_model == "airframe" else [])
            + (list(EFFORT_NAMES) if c.effort_noise else []))


def refly_command(c: Campaign, run: int, seed: int | None = None) -> str:
    return f"hexagen fly --campaign {c.path} --run {run} --seed {c.seed if seed is None else seed}"
