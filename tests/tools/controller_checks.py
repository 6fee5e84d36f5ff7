"""What a working attitude controller does in flight, as checks on a flown result.

The flight tests (tests/tools/test_fly.py) assert these on the shipped firmware; the mutation
check (tests/tools/test_mutants.py) flies broken controllers and requires that at least one
of them fails. Each check raises AssertionError with what it saw. They ask for behaviour, not
for the absence of a crash: a hover whose tilt is bounded but not zero, with the PID outputs
working; attitude steps followed within a time; the heading held and a heading step followed;
failsafe reached and level flight kept through it.

The vehicle is the built one (plant/imperfections.py): its motors differ and its VN-100 is not
square to the frame, so it hovers a little off level (the trim, measured before each step) and
its controller is never idle.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from firmware_model.checks import FLAG_BITS
from firmware_model.setpoints import StickMapper
from protocols.logrecord import DEFAULT_LAYOUT, decode_card
from tools.outcome import find_crash, hover_statistics, truth_array

# Bounds, and why they are what they are (the built hover of the shipped firmware: max tilt
# 1-2.2 deg, RMS 0.2-0.5 deg about its mean, seeds 1-6; tools/outcome.py's hover window).
HOVER_TILT_MAX_DEG = 3.0  # the shipped controller's hover stays inside this
HOVER_RMS_MIN_DEG = 0.02  # a built vehicle's attitude wanders: never this still
HOVER_RMS_MAX_DEG = 1.0
HEADING_HOLD_DEG = 3.0  # heading within this of where it was when the hover settled
EFFORT_NONZERO_MIN = 0.5  # each PID output is not 0 in at least half of the hover's records
EFFORT_RMS_MAX_MV = 300.0  # ... and it does not fight: the mixer's clamp is 1500 mV
STEP_RISE_S = 1.0  # a 6 deg step reaches 70 % of itself within this (the loop is about 1 Hz)
STEP_RISE_FRACTION = 0.7
STEP_HOLD_DEG = 1.5  # and stays within this of the setpoint from STEP_SETTLE_S after the step
STEP_SETTLE_S = 1.5
HEADING_STEP_TOL_DEG = 5.0  # a heading step lands within this, HEADING_SETTLE_S after it
HEADING_SETTLE_S = 2.0
FAILSAFE_TILT_MAX_DEG = 5.0  # failsafe levels the vehicle: it stays inside this
RECOVER_WITHIN_S = 3.0
SETTLE_WITHIN_S = 5.0  # the chapter's Fig. 11.8: a disturbance settles within 5 s
DAMPED_RATE_RMS_RAD_S = 0.2  # the shipped loop 1-2 s after the kick: 0.05-0.07 (seeds 1, 2, 10)


def truth(result: Any) -> dict[str, np.ndarray]:
    return truth_array(result.truth, result.truth_columns)


def log_records(result: Any) -> dict[str, np.ndarray]:
    """The flight's log on its card, by field name (t in s)."""
    logs = sorted((n, d) for n, d in result.card.items() if n.startswith("LOG"))
    recs = np.array([r.values for r in decode_card(logs).records if r.file == result.log_name],
                    dtype=float).reshape(-1, len(DEFAULT_LAYOUT))
    out = {f.name: recs[:, i] for i, f in enumerate(DEFAULT_LAYOUT)}
    out["t"] = out["t_ms"] / 1000.0
    return out


def check_no_crash(result: Any) -> None:
    crash = find_crash(truth(result))
    assert crash is None, f"crashed at {crash.t_s:.2f} s: {crash.reason}"


def check_hover(result: Any) -> None:
    """The hover holds attitude: not crashed, tilt bounded but not zero, heading held, each PID
    output working and not fighting."""
    check_no_crash(result)
    tr = truth(result)
    log = log_records(result)
    effort = np.stack([log["u_roll"], log["u_pitch"], log["u_yaw"]], axis=1)
    h = hover_statistics(tr, log["t"], effort)
    assert h is not None and h.seconds >= 5.0, "never hovered 5 s above 0.5 m"
    assert h.tilt_max_deg < HOVER_TILT_MAX_DEG, f"hover tilt {h.tilt_max_deg:.2f} deg"
    roll_rms, pitch_rms, yaw_rms = h.attitude_rms_deg
    assert max(roll_rms, pitch_rms) > HOVER_RMS_MIN_DEG, \
        f"hover attitude RMS {roll_rms:.4f}/{pitch_rms:.4f} deg: too still for a real vehicle"
    assert max(roll_rms, pitch_rms) < HOVER_RMS_MAX_DEG, \
        f"hover attitude RMS {roll_rms:.2f}/{pitch_rms:.2f} deg: it does not hold attitude"
    assert yaw_rms < HEADING_HOLD_DEG, f"heading wanders {yaw_rms:.2f} deg RMS"
    for axis, nonzero, rms in zip(("u_roll", "u_pitch", "u_yaw"), h.effort_nonzero,
                                  h.effort_rms_mv, strict=True):
        assert nonzero >= EFFORT_NONZERO_MIN, f"{axis} is 0 in {100 * (1 - nonzero):.0f} % " \
                                              "of the hover: the controller is idle"
        assert rms < EFFORT_RMS_MAX_MV, f"{axis} RMS {rms:.0f} mV: the controller fights"


def _setpoint_deg(result: Any, channel: str, t: np.ndarray) -> np.ndarray:
    """The firmware's roll or pitch setpoint (deg) from the stick frames that reached the
    receiver (sticks, the ground station's offsets, the deadband and the stick map)."""
    arr = np.asarray(result.sticks, dtype=float)
    names = ("t",) + tuple(result.firmware.settings.channel_map)
    col = names.index(channel)
    mapper = StickMapper(result.firmware.mapper_config)
    idx = np.clip(np.searchsorted(arr[:, 0], t, side="right") - 1, 0, len(arr) - 1)
    return np.array([mapper.angle_cdeg(int(round(w))) / 100.0 for w in arr[idx, col]])


def check_attitude_steps(result: Any) -> None:
    """Each aileron and elevator step of the scenario is followed: its angle reaches 70 % of
    the step (from the trim before it) within STEP_RISE_S and stays within STEP_HOLD_DEG of
    the setpoint from STEP_SETTLE_S after the step until it ends; each rudder step turns the
    heading by the rate the stick commands, and the heading then holds."""
    check_no_crash(result)
    tr = truth(result)
    t = tr["t"]
    steps = [s for s in result.scenario.sticks if s.kind == "step"
             and s.channel in ("aileron", "elevator") and s.params["value_us"] != 1500]
    assert steps, "the scenario has no attitude steps"
    for s in steps:
        angle = np.degrees(tr["phi"] if s.channel == "aileron" else tr["theta"])
        chan = "ail" if s.channel == "aileron" else "ele"
        before = (t >= s.start_s - 1.0) & (t < s.start_s)
        trim = float(angle[before].mean())
        during = (t >= s.start_s) & (t < s.end_s)
        sp = _setpoint_deg(result, chan, t[during])
        # the trim is where the firmware's setpoint before the step held the body; the step
        # moves the setpoint from there
        sp_before = float(np.median(_setpoint_deg(result, chan, t[before])))
        step = float(np.median(sp)) - sp_before
        assert abs(step) > 1.0, f"{s.channel} step at {s.start_s} s commands {step:.2f} deg"
        rise = (t >= s.start_s) & (t < s.start_s + STEP_RISE_S)
        moved = (angle[rise] - trim) / step
        assert moved.max() >= STEP_RISE_FRACTION, \
            f"{s.channel} step at {s.start_s} s: {100 * moved.max():.0f} % of {step:.1f} deg " \
            f"after {STEP_RISE_S} s"
        late = t[during] >= s.start_s + STEP_SETTLE_S
        err = angle[during][late] - trim - (sp[late] - sp_before)
        assert np.abs(err).max() < STEP_HOLD_DEG, \
            f"{s.channel} step at {s.start_s} s: {np.abs(err).max():.2f} deg off the setpoint"
    mapper = StickMapper(result.firmware.mapper_config)
    yaw = np.degrees(np.unwrap(tr["psi"]))
    turns = [s for s in result.scenario.sticks if s.kind == "step" and s.channel == "rudder"
             and result.scenario.pilot is not None
             and result.scenario.pilot.start_s < s.start_s < result.scenario.pilot.end_s]
    for s in turns:
        rate_cdeg_s = mapper._stick(int(s.params["value_us"])) * mapper.cfg.max_yaw_rate_cdeg_s \
            / mapper._span_us
        expected = rate_cdeg_s / 100.0 * (s.end_s - s.start_s)
        before = (t >= s.start_s - 1.0) & (t < s.start_s)
        after = (t >= s.end_s + HEADING_SETTLE_S) & (t < s.end_s + HEADING_SETTLE_S + 1.0)
        turned = float(yaw[after].mean() - yaw[before].mean())
        assert abs(turned - expected) < HEADING_STEP_TOL_DEG, \
            f"heading step at {s.start_s} s turned {turned:.1f} deg, commanded {expected:.1f}"
        assert np.ptp(yaw[after]) < 2.0, f"heading after the step at {s.start_s} s wanders " \
                                         f"{np.ptp(yaw[after]):.1f} deg"


def check_failsafe(result: Any, budget: dict[str, Any]) -> None:
    """PPM loss: failsafe reached and flown level (it sinks on its fixed throttle and may
    settle on the floor), then the pilot has the vehicle back above 0.5 m within
    RECOVER_WITHIN_S."""
    check_no_crash(result)
    fl = budget["flight"]
    assert fl["records_failsafe"] > 100, f"{fl['records_failsafe']} records in failsafe"
    log = log_records(result)
    tr = truth(result)
    failsafe = (log["flags"].astype(int) >> FLAG_BITS["failsafe"] & 1) == 1
    t_fs = log["t"][failsafe]
    window = (tr["t"] >= t_fs[0] + 0.5) & (tr["t"] <= t_fs[-1])
    tilt = np.degrees(np.maximum(np.abs(tr["phi"]), np.abs(tr["theta"])))[window]
    assert tilt.max() < FAILSAFE_TILT_MAX_DEG, f"failsafe flew {tilt.max():.1f} deg of tilt"
    after = log["t"] > t_fs[-1] + 0.5
    assert after.any() and not failsafe[after].any(), "failsafe did not end"
    back = (tr["t"] > t_fs[-1]) & (tr["t"] < t_fs[-1] + RECOVER_WITHIN_S)
    assert (-tr["z"][back] > 0.5).any(), \
        f"not back above 0.5 m within {RECOVER_WITHIN_S} s of the failsafe's end"


def check_disturbance(result: Any) -> None:
    """Fig. 11.8: the scenario's moment kick tilts the vehicle and it settles within
    SETTLE_WITHIN_S (angles within 1 deg of the trim before the kick, rates within 0.1 rad/s,
    for good while it hovers: tools.results.result_a's measure), and the response is damped:
    from 1 s to 2 s after the kick the body rates' RMS is under DAMPED_RATE_RMS_RAD_S (a loop
    with a thin phase margin rings at its crossover, 3-4 Hz, long after the swing back)."""
    check_no_crash(result)
    from tools.results import kick_settling

    settle, peak = kick_settling(result)
    assert peak > 2.0, f"the kick tilted the vehicle only {peak:.2f} deg"
    assert settle is not None and settle <= SETTLE_WITHIN_S, \
        f"the kick settles after {settle} s" if settle is not None else "the kick never settles"
    tr = truth(result)
    kick = next(d for d in result.scenario.disturbances if d.kind == "kick")
    end = kick.start_s + kick.duration_s
    w = (tr["t"] >= end + 1.0) & (tr["t"] < end + 2.0)
    rms = float(np.sqrt((tr["p"][w] ** 2 + tr["q"][w] ** 2).mean()))
    assert rms < DAMPED_RATE_RMS_RAD_S, \
        f"the kick's response rings: body rates {rms:.2f} rad/s RMS 1-2 s after it"
