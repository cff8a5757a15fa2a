"""Float64 reference of the generated rotor-loss detector (hexa_loss_detector_step and _command).

Written from the detector's specification (the hexa_mixer.h doc comment and the reasoning of
codegen/failure.py), not from its C: every number is derived here from the airframe.

- The rotors' torque columns come from the geometry (`reference.allocation_from_geometry`: rows
  T, τx, τy, τz in N and N m per newton of rotor thrust), each rotor's loss direction is
  J⁻¹ (τx, τy, τz)ᵢ solved against the diagonal inertia (rad/s² per N).
- The rate coupling is Euler's equation J ω̇ = τ - ω × (J ω) evaluated as a cross product on the
  Euler-angle rates (the design model's simplification: they stand for the body rates).
- The motor lag is the first-order lag τ ḟ = c - f solved over one period h with the command c
  held: f(h) = c + (f(0) - c) e^(-h/τ), and the period's mean thrust
  (1/h) ∫₀ʰ f = c + (f(0) - c) τ/h (1 - e^(-h/τ)); τ = 0 is the limit (the thrust is the command).
- The residual's filter is the first-order low-pass of time constant τ_f discretised exactly for an
  input held over the period: r ← r + (1 - e^(-h/τ_f)) (e - r).

The rule, as the header states it: each step the measured angular acceleration (the Euler-angle
rates differenced over the period) less the predicted one (the coupling at the period's start plus
each rotor's direction times its mean thrust over the period) is filtered into the residual, and
the predicted and the measured accelerations are filtered alike. What the model may miss (the
allowance) is model_error times the smaller of the two filtered accelerations plus the smaller of
their largest changes over the last timing_periods steps (an estimate late, a motor slower than
modelled). A rotor explains the residual when its mean thrust is at least the floor (a share of the
hover thrust per rotor), the residual lies within acos(cos_min) of its missing torque's direction
-J⁻¹ M_i, and the residual's length along that direction, less the allowance, says at least
fraction_min of that mean thrust is missing; of those, the nearest in direction. The same rotor for
`periods` steps running is found, and latched until the reset. Judged only while enabled, tilted
at most tilt_max_deg and turning at most rate_max_deg_s (outside, the residual and the filtered
accelerations restart from zero), with the previous step's rates and a command for the period held
(a non-finite measurement restarts the residual; a non-finite command is none).

The rule's parameters (codegen/failure.py's DETECT_* constants) are handed in (`DetectorRule`): the
oracle imports nothing of hexagen.codegen (tests/test_layers.py).

Each step also says whether it is decided: whether every comparison the rule made (the tilt and
rate gates, each rotor's thrust floor, cosine and missing share, the choice between two rotors) is
farther from its threshold than float32 can move it (`residual_tolerance`: 64 ε times the largest
magnitude the C's sums have worked with since the reset, the argument of tests/test_equivalence.py).
A comparison within that of its threshold may go either way in the C; the reference says so
(`decided` False) instead of pretending to know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from hexagen.model.airframe import Airframe
from hexagen.verify.oracle.reference import EPS, TOL_FACTOR, allocation_from_geometry


@dataclass(frozen=True)
class DetectorRule:
    """The detector's parameters, as codegen/failure.py argues them (DETECT_<NAME> for each field)."""

    filter_s: float  # s, time constant of the residual's filter
    fraction_min: float  # least share of a rotor's modelled thrust the residual must say is missing
    cos_min: float  # least cosine between the residual and the rotor's loss direction
    periods: int  # steps in a row one rotor must explain the residual
    thrust_floor: float  # least modelled thrust judged, as a share of the hover thrust per rotor
    tilt_max_deg: float  # largest tilt judged
    model_error: float  # share of the angular acceleration the model may miss
    timing_periods: int  # periods by which the timing may be off (the acceleration's largest change over them)
    rate_max_deg_s: float  # largest Euler-rate norm judged

    @classmethod
    def from_constants(cls, namespace) -> DetectorRule:
        """The rule from an object holding DETECT_<FIELD> attributes (a module: codegen.failure)."""
        return cls(**{f.name: getattr(namespace, "DETECT_" + f.name.upper()) for f in fields(cls)})


class LossDetectorReference:
    """The detector for one airframe, float64 throughout; the same calls as the C: `step` once per
    control period before the mixer, `command` after it, `reset` on the ground."""

    def __init__(self, af: Airframe, rule: DetectorRule):
        self.rule = rule
        self.h = float(af.h)
        M = allocation_from_geometry(af)  # 4 x n: T, τx, τy, τz per newton of each rotor
        self.n = M.shape[1]
        self.inertia = np.array(af.inertia, dtype=float)
        self.direction = np.linalg.solve(np.diag(self.inertia), M[1:4]).T  # (n, 3), rad/s² per N
        self.direction_norm = np.linalg.norm(self.direction, axis=1)
        self.abs_direction = np.abs(self.direction)
        self.channel = np.array([r.channel for r in af.rotors], dtype=int)
        tau = float(af.time_constant)
        if tau > 0:
            self.lag_decay = math.exp(-self.h / tau)
            self.lag_mean = tau / self.h * (1.0 - self.lag_decay)
        else:
            self.lag_decay = self.lag_mean = 0.0
        self.filter_gain = 1.0 - math.exp(-self.h / rule.filter_s)
        self.tilt_cos_min = math.cos(math.radians(rule.tilt_max_deg))
        self.rate_max = math.radians(rule.rate_max_deg_s)
        self.thrust_floor_n = rule.thrust_floor * af.mass * af.gravity / self.n
        self.reset()

    # -- the model ---------------------------------------------------------------------------------
    def coupling(self, w: np.ndarray) -> np.ndarray:
        """The angular acceleration the rates alone make: -J⁻¹ (ω × J ω)."""
        Jw = self.inertia * w
        return -np.array([w[1] * Jw[2] - w[2] * Jw[1], w[2] * Jw[0] - w[0] * Jw[2],
                          w[0] * Jw[1] - w[1] * Jw[0]]) / self.inertia

    def period_mean(self) -> np.ndarray:
        """Each rotor's thrust averaged over the period just ended (the lag from its state at the
        period's start toward the command held over it)."""
        return self.cmd + (self.lag - self.cmd) * self.lag_mean

    # -- the calls ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self.lag = np.zeros(self.n)  # each rotor's thrust now, as the lag makes it
        self.cmd = np.zeros(self.n)  # the thrusts commanded for the period running
        self.have_command = False  # a command came for the period running
        self.lag_known = False  # the lag state follows the commands (a first command seen)
        self.last_rates: np.ndarray | None = None  # the previous step's rates; None: none held
        self.residual = np.zeros(3)  # filtered measured minus predicted angular acceleration, rad/s²
        self.predicted = np.zeros(3)  # filtered predicted angular acceleration, rad/s²
        self.measured = np.zeros(3)  # filtered measured angular acceleration, rad/s²
        # their last values, newest first (what their largest change over timing_periods is taken from)
        self.recent = {"predicted": [np.zeros(3)] * self.rule.timing_periods,
                       "measured": [np.zeros(3)] * self.rule.timing_periods}
        self.candidate = 0
        self.count = 0
        self.detected = 0
        self.fraction = 0.0
        self.allowance = 0.0  # rad/s²: what the model may miss (its error and its timing), the last step's
        self.scale = 0.0  # the largest magnitude the C's sums have met since the reset
        self.thrust_scale = 0.0  # the largest thrust met since the reset
        self.decided = True
        self.gates: dict[str, bool | None] = {}  # the last step's gates: enabled, tilt, rate (None: too close)
        self.floored = 0  # rotors the last step left unjudged for their modelled thrust

    @property
    def residual_tolerance(self) -> float:
        """What float32 may have moved the residual or a filtered acceleration by (rad/s²):
        TOL_FACTOR ε times the largest magnitude of the terms the C summed since the reset."""
        return TOL_FACTOR * EPS * self.scale

    def command(self, thrust) -> None:
        """The rotor thrusts (N, rotor order) commanded for the period starting now; non-finite:
        none commanded."""
        f = np.asarray(thrust, dtype=float)
        if not np.all(np.isfinite(f)):
            self.have_command = False
            return
        self.cmd = f.copy()
        if not self.lag_known:  # the rotors taken as settled on the first command
            self.lag = f.copy()
            self.lag_known = True
        self.have_command = True
        self.thrust_scale = max(self.thrust_scale, float(np.max(np.abs(f))))

    def step(self, attitude, rates, enabled: bool = True) -> int:
        """Attitude (φ, θ, rad) and Euler-angle rates (φ̇, θ̇, ψ̇, rad/s) measured now. Returns the
        latched output channel found lost (0: none); `decided` says whether float32 must agree."""
        rule = self.rule
        phi, theta = (float(v) for v in attitude)
        w_now = np.array(rates, dtype=float)
        self.decided, self.gates, self.floored = True, {}, 0
        if not (math.isfinite(phi) and math.isfinite(theta) and np.all(np.isfinite(w_now))):
            # the residual restarts (its filters and their histories); the next step only records the
            # rates; the motors ran the period's command all the same
            if self.have_command:
                self.lag = self.cmd + (self.lag - self.cmd) * self.lag_decay
            self.last_rates, self.have_command = None, False
            self._restart()
            self.candidate, self.count = 0, 0
            return self.detected
        mean = self.period_mean()
        judged = self.last_rates is not None and self.have_command and self.lag_known
        shift = {"predicted": 0.0, "measured": 0.0}
        if judged:
            w0 = self.last_rates
            pred = self.coupling(w0) + mean @ self.direction
            measured = (w_now - w0) / self.h
            self.residual = self.residual + self.filter_gain * (measured - pred - self.residual)
            self.predicted = self.predicted + self.filter_gain * (pred - self.predicted)
            self.measured = self.measured + self.filter_gain * (measured - self.measured)
            for key in shift:  # the largest change over the last timing_periods, then this value the newest
                now, recent = getattr(self, key), self.recent[key]
                shift[key] = max(_norm(now - q) for q in recent)
                self.recent[key] = [now, *recent[:-1]]
            terms = (np.abs(w_now) + np.abs(w0)) / self.h + (np.abs(self.cmd) + np.abs(self.lag)) @ self.abs_direction \
                + np.abs(self.coupling(np.abs(w0)))
            self.scale = max(self.scale, float(terms.max()), float(np.abs(pred).max()))
        if self.have_command:  # the lag over the period just ended
            self.lag = self.cmd + (self.lag - self.cmd) * self.lag_decay
        self.last_rates, self.have_command = w_now, False
        tol = TOL_FACTOR * EPS
        self.gates = {"enabled": bool(enabled),
                      "tilt": _compare(math.cos(phi) * math.cos(theta), self.tilt_cos_min, tol),
                      "rate": _compare(self.rate_max**2, float(w_now @ w_now), tol * self.rate_max**2)}
        judging = _all(self.gates.values())
        if judging is None:
            self.decided = False
        if judging is not True:
            self._restart()
        # what the model may miss: its error, a share of the acceleration, and its timing, the
        # acceleration's change; each of the smaller of the predicted and the measured
        self.allowance = rule.model_error * min(_norm(self.predicted), _norm(self.measured)) + min(shift.values())
        best, best_fraction = 0, 0.0
        if judging is True and judged and np.any(self.residual != 0):
            best, best_fraction = self._explain(mean)
        self.count = self.count + 1 if best and best == self.candidate else (1 if best else 0)
        self.candidate, self.fraction = best, best_fraction
        if not self.detected and best and self.count >= rule.periods:
            self.detected = best
        return self.detected

    def _restart(self) -> None:
        """The filters and their histories from zero."""
        self.residual, self.predicted, self.measured = np.zeros(3), np.zeros(3), np.zeros(3)
        self.recent = {k: [np.zeros(3)] * self.rule.timing_periods for k in ("predicted", "measured")}

    def _explain(self, mean: np.ndarray) -> tuple[int, float]:
        """The rotor whose loss explains the residual, nearest in direction among those that pass
        every test: (its output channel, the share of its thrust missing); (0, 0.0) for none."""
        rule, r, T, allowance = self.rule, self.residual, self.residual_tolerance, self.allowance
        rn, gn = _norm(r), self.direction_norm
        along = -(self.direction @ r) / gn  # the residual's length along each missing torque's direction
        cos = along / rn
        missing = (along - allowance) / gn  # N of its thrust the residual says each rotor is missing
        with np.errstate(divide="ignore", invalid="ignore"):
            fraction = missing / mean
            # the residual's error, the allowance's (model_error of an acceleration's, two of them in a
            # change), the products' rounding; and the mean thrust's own error
            frac_tol = (((1 + rule.model_error + 2) * T + TOL_FACTOR * EPS * (np.abs(along) + allowance)) / gn
                        + TOL_FACTOR * EPS * self.thrust_scale * np.abs(fraction)) / mean
        cos_tol = 2 * T / rn + TOL_FACTOR * EPS
        floor_tol = TOL_FACTOR * EPS * self.thrust_scale
        passing = []
        for i, (m, c, f, ft) in enumerate(zip(mean.tolist(), cos.tolist(), fraction.tolist(), frac_tol.tolist(),
                                              strict=True)):
            floor = _compare(m, self.thrust_floor_n, floor_tol)
            if floor is False:
                self.floored += 1
                continue
            ok = _all([floor, _compare(c, rule.cos_min, cos_tol), _compare(f, rule.fraction_min, ft)])
            if ok is None:
                self.decided = False
            elif ok:
                passing.append((c, i, f))
        if not passing:
            return 0, 0.0
        passing.sort()
        c, i, f = passing[-1]
        if len(passing) > 1 and c - passing[-2][0] <= 2 * cos_tol:
            self.decided = False  # two rotors explain it nearly as well: float32 may pick either
        return int(self.channel[i]), f


def _norm(v: np.ndarray) -> float:
    return math.sqrt(float(v @ v))


def _compare(value: float, threshold: float, tol: float) -> bool | None:
    """value >= threshold: True, False, or None when within tol of it (float32 may decide either way)."""
    if abs(value - threshold) <= tol:
        return None
    return bool(value >= threshold)


def _all(values) -> bool | None:
    """Three-valued and: False if any is False, else None if any is undecided, else True."""
    values = list(values)
    if any(v is False for v in values):
        return False
    return None if any(v is None for v in values) else True
