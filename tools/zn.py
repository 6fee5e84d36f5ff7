"""Ziegler-Nichols tuning of one attitude loop on the emulated vehicle: the firmware model and
the plant, flown (tools/flight.py), as the chapter tuned Table 11.6 in simulation first.

The process. Roll and pitch are double integrators behind the motors' lag (eq 11.17) and the
loop's delay: under proportional control alone such a loop oscillates with a growing amplitude
at every gain, so it has no ultimate gain to find. The firmware's PID takes its derivative on
the measured body rate (firmware_model/pid.py), which is an inner rate loop; with it held at the
settings' Kd the attitude loop is an integrator behind a lag, which is stable at a low
proportional gain and oscillates above one: the ultimate gain Ku, at the period Tu. So the
sweep flies Ki = 0, Kd held (`kd_hold`, Table 11.6's by default) and Kp swept; the tuned
derivative is the held one plus the rule's Kp Td (the rule's D term on the same measurement).
Yaw is treated alike.

The sweep: each trial flies `zn_kick` (take off, a 50 ms moment kick on the axis at 8 s, 6 s
watched) with Kp on the axis, and measures the oscillation after the kick: the half-cycle
amplitudes between zero crossings of the angle about its pre-kick mean, and from them the
growth per cycle (1: sustained) and the period. Kp grows by `GROWTH_STEP` from `kp_start` until
a trial grows (or the vehicle is lost), then bisects (on log Kp) `BISECTIONS` times; Ku is
interpolated where log(growth) crosses 0 between the bracketing trials, Tu is the period of the
trial closest to it. A trial whose oscillation falls below `NOISE_DEG` (the hover's own wander
is a few tenths of a degree) before it has two cycles counts as decaying.

The rules (Ku, Tu -> Kp, Ti, Td; Ki = Kp / Ti, Kd = Kp Td):
classic Ziegler-Nichols 0.6 Ku, Tu / 2, Tu / 8; Tyreus-Luyben 0.45 Ku (Ku / 2.2), 2.2 Tu,
Tu / 6.3; "no overshoot" 0.2 Ku, Tu / 2, Tu / 3.

Step response (`step_response`): `zn_step` with the gains: a 1600 us aileron (or elevator)
step at 8 s, a 5.51 deg setpoint after the firmware's deadband, or a 0.5 s rudder step at
1750 us, a 44.1 deg heading change; both computed by the firmware's own stick mapper. The angle
is taken about its mean in the second before the step: rise time 10 % to 90 % of the setpoint,
overshoot above it in percent, settling time until it stays within SETTLE_BAND of it to the end
of the flight (5 s after the step).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np

from firmware_model import FirmwareModelError
from firmware_model.pid import gains_from_decimal
from firmware_model.setpoints import SetpointConfig, StickMapper
from firmware_model.settings import SETTINGS_SCHEMA, FirmwareSettings
from tools.flight import Flight, firmware_settings
from tools.outcome import find_crash, truth_array
from tools.scenario import Scenario, StickSegment, load_scenario
from tools.toml_write import dumps

__all__ = ["AXES", "RULES", "Trial", "UltimateGain", "StepFigures", "oscillation",
           "p_only_trial", "ultimate_gain", "rule_gains", "step_response", "settings_document",
           "gain_text", "TuneError"]

AXES = ("roll", "pitch", "yaw")
_ANGLE = {"roll": "phi", "pitch": "theta", "yaw": "psi"}
_KICK = {"roll": (1.0e-3, 0.0, 0.0), "pitch": (0.0, 1.0e-3, 0.0), "yaw": (0.0, 0.0, 5.0e-4)}
# name -> (Kp / Ku, Ti / Tu, Td / Tu)
RULES: dict[str, tuple[float, float, float]] = {
    "classic": (0.6, 0.5, 0.125),
    "tyreus-luyben": (1 / 2.2, 2.2, 1 / 6.3),
    "no-overshoot": (0.2, 0.5, 1 / 3),
}
GROWTH_STEP = 1.5
BISECTIONS = 4
NOISE_DEG = 0.5
SETTLE_BAND = 0.10
STEP_START_S = 8.0
MAX_TRIALS = 30


class TuneError(Exception):
    """The tuning cannot go on (no oscillation up to the firmware's largest gain, ...)."""


@dataclass(frozen=True)
class Trial:
    kp: float
    growth: float  # amplitude ratio per cycle: < 1 decays, 1 sustained, > 1 grows
    period_s: float | None
    half_cycles: int
    crashed: bool


@dataclass(frozen=True)
class UltimateGain:
    axis: str
    ku: float
    tu_s: float
    kd_hold: float
    trials: tuple[Trial, ...]


@dataclass(frozen=True)
class StepFigures:
    setpoint_deg: float
    rise_s: float | None
    overshoot_pct: float | None
    settling_s: float | None
    crashed: bool


def gain_text(x: float) -> str:
    """A gain as the firmware settings' decimal string (4 significant digits)."""
    return f"{float(f'{x:.4g}'):.6f}".rstrip("0").rstrip(".") or "0"


def _with_gains(scenario: Scenario, axis: str, gains: tuple[str, str, str]) -> Scenario:
    firmware = {**scenario.firmware, f"gains_{axis}": gains}
    return dataclasses.replace(scenario, firmware=firmware)


def kick_scenario(axis: str) -> Scenario:
    base = load_scenario("zn_kick")
    kicks = tuple(dataclasses.replace(d, vector=_KICK[axis]) for d in base.disturbances)
    return dataclasses.replace(base, disturbances=kicks)


def oscillation(t: np.ndarray, angle_rad: np.ndarray, t_from: float,
                reference_rad: float) -> tuple[float, float | None, int]:
    """(growth per cycle, period s or None, half-cycles above NOISE_DEG) of `angle` after
    `t_from`, about `reference` (module docstring)."""
    keep = t >= t_from
    tt = t[keep]
    x = np.degrees(angle_rad[keep] - reference_rad)
    sign = np.sign(x)
    crossings = np.nonzero(sign[1:] * sign[:-1] < 0)[0] + 1
    bounds = np.concatenate([[0], crossings, [len(x)]])
    amps = np.array([np.max(np.abs(x[a:b])) for a, b in zip(bounds[:-1], bounds[1:],
                                                            strict=True) if b > a])
    # the first half-cycle is the kick's forced response; the last may be cut by the end
    amps = amps[1:-1] if len(amps) > 2 else amps[1:]
    big = np.nonzero(amps < NOISE_DEG)[0]
    n = int(big[0]) if big.size else len(amps)
    times = tt[crossings]
    period = float(2 * np.median(np.diff(times[: n + 2]))) if n >= 2 and len(times) > 2 else None
    if n >= 3:
        ratios = amps[1:n] / amps[: n - 1]
        return float(np.exp(2 * np.mean(np.log(ratios)))), period, n
    if n >= 1 and len(amps) > n:  # fell into the noise within two cycles
        return float((amps[n] / amps[0]) ** (2 / max(n, 1))), period, n
    return 0.0, period, n


def _trial_from(result: Any, axis: str, kp: float, t_kick: float) -> Trial:
    tr = truth_array(result.truth, result.truth_columns)
    t = tr["t"]
    angle = np.unwrap(tr[_ANGLE[axis]]) if axis == "yaw" else tr[_ANGLE[axis]]
    before = (t >= t_kick - 1.0) & (t < t_kick)
    crash = find_crash(tr)
    if crash is not None and crash.t_s >= t_kick - 1.0:
        return Trial(kp, math.inf, None, 0, True)
    growth, period, n = oscillation(t, angle, t_kick + 0.05, float(angle[before].mean()))
    return Trial(kp, growth, period, n, crash is not None)


def p_only_trial(axis: str, kp: float, kd_hold: str, firmware_path: str | None = None,
                 seed: int | None = None, ideal: bool = False) -> Trial:
    """One flight of `zn_kick` with Kp on `axis`, Ki 0, Kd held; its oscillation."""
    scenario = _with_gains(kick_scenario(axis), axis, (gain_text(kp), "0", kd_hold))
    result = Flight(scenario, seed=seed, firmware_path=firmware_path, ideal=ideal).run()
    return _trial_from(result, axis, kp, scenario.disturbances[0].start_s)


def largest_kp(settings: FirmwareSettings, axis: str, kd: str) -> float:
    """The largest Kp the firmware accepts on `axis` (its Kp x error must fit int32)."""
    lo, hi = 0.01, 1e4
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        try:
            gains_from_decimal(gain_text(mid), "0", kd, loop_hz=settings.loop_hz,
                               scale=settings.output_scale(axis))
            lo = mid
        except FirmwareModelError:
            hi = mid
    return float(gain_text(lo * 0.999))


def _interpolate(lo: Trial, hi: Trial) -> float:
    """Kp where log(growth) crosses 0 between a decaying and a growing trial (log-log)."""
    if not (math.isfinite(hi.growth) and lo.growth > 0 and hi.growth > 0):
        return math.sqrt(lo.kp * hi.kp)
    a, b = math.log(lo.growth), math.log(hi.growth)
    if b <= a:
        return math.sqrt(lo.kp * hi.kp)
    frac = -a / (b - a)
    return math.exp(math.log(lo.kp) + frac * (math.log(hi.kp) - math.log(lo.kp)))


def ultimate_gain(axis: str, firmware_path: str | None = None, seed: int | None = None,
                  ideal: bool = False, kp_start: float | None = None,
                  kd_hold: str | None = None, progress: Any = None) -> UltimateGain:
    """Ku and Tu of `axis` by a proportional-gain sweep (module docstring)."""
    if axis not in AXES:
        raise TuneError(f"--axis: {axis!r} is not one of {', '.join(AXES)}")
    settings = firmware_settings(load_scenario("zn_kick"), firmware_path)
    kp0, _ki0, kd0 = settings.gains(axis)
    kd = kd0 if kd_hold is None else kd_hold
    limit = largest_kp(settings, axis, kd)
    kp = kp_start if kp_start is not None else float(Fraction(kp0)) / 2
    trials: list[Trial] = []

    def fly(k: float) -> Trial:
        trial = p_only_trial(axis, k, kd, firmware_path, seed, ideal)
        trials.append(trial)
        if progress is not None:
            progress(trial)
        return trial

    low = fly(kp)
    if low.growth >= 1.0:
        raise TuneError(f"{axis}: the loop already oscillates at the starting Kp {kp:g} "
                        f"(growth {low.growth:.2f} per cycle); give a lower --kp-start")
    high = None
    while high is None:
        k = min(low.kp * GROWTH_STEP, limit)
        trial = fly(k)
        if trial.growth >= 1.0:
            high = trial
        elif k >= limit or len(trials) >= MAX_TRIALS:
            raise TuneError(f"{axis}: no sustained oscillation up to Kp {k:g}, the largest the "
                            f"firmware accepts on this axis (growth {trial.growth:.2f} per "
                            "cycle there)")
        else:
            low = trial
    for _ in range(BISECTIONS):
        trial = fly(math.sqrt(low.kp * high.kp))
        if trial.growth >= 1.0:
            high = trial
        else:
            low = trial
    ku = _interpolate(low, high)
    near = min((t for t in (low, high) if t.period_s is not None),
               key=lambda t: abs(math.log(t.kp / ku)), default=None)
    if near is None:
        raise TuneError(f"{axis}: the oscillation near Ku {ku:g} has no measurable period")
    return UltimateGain(axis, ku, near.period_s, float(Fraction(kd)), tuple(trials))


def rule_gains(ug: UltimateGain, rule: str) -> tuple[float, float, float]:
    """(Kp, Ki, Kd) of a rule; Kd is the held derivative plus the rule's Kp Td."""
    a, b, c = RULES[rule]
    kp = a * ug.ku
    return kp, kp / (b * ug.tu_s), ug.kd_hold + kp * c * ug.tu_s


def _step_scenario(axis: str) -> Scenario:
    base = load_scenario("zn_step")
    arm, step = base.sticks
    if axis == "pitch":
        step = dataclasses.replace(step, channel="elevator")
    elif axis == "yaw":
        step = StickSegment("rudder", "step", step.start_s, step.start_s + 0.5,
                            {"value_us": 1750.0})
    return dataclasses.replace(base, sticks=(arm, step))


def _setpoint_deg(settings: FirmwareSettings, step: StickSegment) -> float:
    """The setpoint change the firmware's stick mapper makes of the step, in degrees."""
    mapper = StickMapper(SetpointConfig(settings.max_angle_cdeg, settings.deadband_us,
                                        settings.max_yaw_rate_cdeg_s, settings.loop_hz,
                                        settings.battery_nominal_mv))
    width = int(step.params["value_us"])
    if step.channel == "rudder":
        ticks = round((step.end_s - step.start_s) * settings.loop_hz)
        for _ in range(ticks):
            mapper.update_values(1000, 1500, 1500, width)
        return mapper.yaw_cdeg / 100.0
    return mapper.angle_cdeg(width) / 100.0


def step_response(axis: str, gains: tuple[str, str, str] | None, firmware_path: str | None = None,
                  seed: int | None = None, ideal: bool = False) -> tuple[StepFigures, Any]:
    """The step figures of `axis` with `gains` (None: the settings' own), and the flight."""
    scenario = _step_scenario(axis)
    if gains is not None:
        scenario = _with_gains(scenario, axis, gains)
    flight = Flight(scenario, seed=seed, firmware_path=firmware_path, ideal=ideal)
    result = flight.run()
    sp = _setpoint_deg(flight.settings, scenario.sticks[1])
    tr = truth_array(result.truth, result.truth_columns)
    t = tr["t"]
    angle = np.degrees(np.unwrap(tr[_ANGLE[axis]]) if axis == "yaw" else tr[_ANGLE[axis]])
    before = (t >= STEP_START_S - 1.0) & (t < STEP_START_S)
    after = t >= STEP_START_S
    x = angle[after] - angle[before].mean()
    ta = t[after] - STEP_START_S
    crash = find_crash(tr)
    if crash is not None:
        return StepFigures(sp, None, None, None, True), result
    y = x / sp

    def first(level: float) -> float | None:
        idx = np.nonzero(y >= level)[0]
        return float(ta[idx[0]]) if idx.size else None

    t10, t90 = first(0.1), first(0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    overshoot = max(0.0, float(np.max(y)) - 1.0) * 100.0
    out = np.nonzero(np.abs(y - 1.0) > SETTLE_BAND)[0]
    if out.size == 0:
        settling: float | None = 0.0
    elif out[-1] + 1 < len(ta):
        settling = float(ta[out[-1] + 1])
    else:
        settling = None
    return StepFigures(sp, rise, overshoot, settling, False), result


def settings_document(settings: FirmwareSettings) -> dict[str, Any]:
    """`settings` as the firmware settings file's tables (kaylion_firmware.toml's layout)."""
    doc: dict[str, dict[str, Any]] = {}
    for section, key, name, _check in SETTINGS_SCHEMA:
        value = getattr(settings, name)
        if section == "gains":
            value = {"kp": value[0], "ki": value[1], "kd": value[2]}
        elif isinstance(value, tuple):
            value = list(value)
        doc.setdefault(section, {})[key] = value
    return doc


def settings_text(settings: FirmwareSettings, header: str) -> str:
    """The settings file `kaylion fly --firmware` reads, with the gains' fixed-point
    constants (the Q16/Q20 integers the firmware compiles them to) in the header."""
    lines = [header, "", "The gains as the firmware compiles them (firmware_model/pid.py: kp Q16 "
             "mV/cdeg, ki Q20 mV per cdeg-step, kd Q16 mV per mrad/s):"]
    for axis in AXES:
        g = gains_from_decimal(*settings.gains(axis), loop_hz=settings.loop_hz,
                               scale=settings.output_scale(axis))
        kp, ki, kd = settings.gains(axis)
        lines.append(f"  {axis}: kp {kp} ki {ki} kd {kd} -> kp_q16 {g.kp_q16}, ki_q20 "
                     f"{g.ki_q20}, kd_q16 {g.kd_q16}")
    return dumps(settings_document(settings), "\n".join(lines))
