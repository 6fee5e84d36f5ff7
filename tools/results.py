"""The chapter's results (SEED_FACTS "Results") reproduced on emulated flights: each figure
computed here from a flight (`kaylion results` prints them).

(a) Fig. 11.8: with the Table 11.6 gains the vehicle is stable and a disturbance settles within
    5 s: the `disturbance` scenario's moment kick (8 deg of tilt), time until roll and pitch are
    within 1 deg of the attitude the vehicle held in the 2 s before the kick (a built vehicle
    hovers a little off level: its VN-100 is not square to the frame) and rates within 0.1 rad/s,
    for good while it hovers (up to the pilot's descent; the hover itself wanders by a few
    tenths of a degree: the 8-bit PWM, the motors' spread, vibration and sensor noise).
(b) Fig. 11.10: the `elevator_chirp` scenario; the pitch angle and pitch rate response to the
    pitch setpoint the elevator stick commands, estimated from the flight (scipy.signal Welch
    cross-spectra), with the frequency where pitch falls 3 dB below its low-frequency gain.
(c) Fig. 11.11: the `throttle_chirp` scenario; the heave (vertical acceleration) response to the
    throttle channel and its -3 dB bandwidth; the chapter saw the heave follow up to about 1 Hz.
(d) Flight duration about 8 minutes, and 16 g of thrust per motor: two figures the nominal
    vehicle is fitted to (delta* to the 16 g, the battery's usable capacity fraction to the
    480 s: plant/calibration.py), so they are inputs there, recomputed here as a check (the
    16 g through the plant itself). What the fit did not set: a built vehicle's (the one the
    hover flies, plant/imperfections.py) four motors' full-throttle thrust on a full battery,
    each from the plant, and with --full-endurance the `battery_endurance` scenario flown on
    its build until it can no longer hold 1 m.
(e) At 200 Hz, VN-100 binary at 115200 baud, 8 MHz: the loop's worst tick against its 40,000
    cycles and the UART load, from the `hover` flight's budget.
Each figure is computed here from the flight; nothing is typed in.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

import plant
from plant.calibration import hover_endurance_s
from plant.imperfections import IDEAL, Imperfections
from plant.simulator import Plant
from tools.flight import Flight, FlightResult, vehicle_build
from tools.outcome import (
    bandwidth_hz,
    find_crash,
    frequency_response,
    resample,
    settling_time_s,
    truth_array,
)
from tools.report import flight_report
from tools.scenario import load_scenario

ALL = ("a", "b", "c", "d", "e")


def fly(name: str, duration_s: float | None = None) -> tuple[FlightResult, dict[str, Any]]:
    flight = Flight(load_scenario(name), duration_s=duration_s)
    result = flight.run()
    return result, flight_report(result, flight.duration_ns / 1e9)


def _sticks(result: FlightResult) -> dict[str, np.ndarray]:
    arr = np.asarray(result.sticks, dtype=float)
    names = ("t",) + tuple(result.firmware.settings.channel_map)
    return {n: arr[:, i] for i, n in enumerate(names[: arr.shape[1]])}


def _trim_deg(tr: dict[str, np.ndarray], t_s: float) -> tuple[float, float]:
    """The roll and pitch (deg) the vehicle held in the 2 s before `t_s`."""
    before = (tr["t"] >= t_s - 2.0) & (tr["t"] < t_s)
    return (float(np.degrees(tr["phi"][before].mean())),
            float(np.degrees(tr["theta"][before].mean())))


def kick_settling(result: FlightResult) -> tuple[float | None, float]:
    """(settling time s or None, peak tilt deg from the trim) of the flight's first moment
    kick (module docstring, (a))."""
    settling = disturbance_settling(result, ("kick",))
    if settling is None:
        raise ValueError(f"{result.scenario.name}: no kick to settle from")
    return settling


def disturbance_settling(result: FlightResult, kinds: tuple[str, ...] = ("kick", "gust")
                         ) -> tuple[float | None, float] | None:
    """`kick_settling` for the flight's first disturbance of `kinds`; None without one."""
    tr = truth_array(result.truth, result.truth_columns)
    kick = next((d for d in result.scenario.disturbances if d.kind in kinds), None)
    if kick is None:
        return None
    trim = _trim_deg(tr, kick.start_s)
    pilot = result.scenario.pilot
    # the hover ends where the pilot's altitude schedule starts down to the floor
    descent = pilot.altitude_m[-2][0] if pilot is not None and len(pilot.altitude_m) > 1 else None
    settle = settling_time_s(tr, kick.start_s + kick.duration_s, angle_band_deg=1.0,
                             rate_band_rad_s=0.1, until_s=descent, trim_deg=trim)
    window = (tr["t"] >= kick.start_s) & (tr["t"] < kick.start_s + 5)
    tilt = np.stack([np.degrees(tr["phi"]) - trim[0], np.degrees(tr["theta"]) - trim[1]])
    return settle, float(np.max(np.abs(tilt[:, window])))


def result_a(plots: Path | None = None) -> dict[str, Any]:
    result, _ = fly("disturbance")
    tr = truth_array(result.truth, result.truth_columns)
    kick = next(d for d in result.scenario.disturbances if d.kind == "kick")
    trim = _trim_deg(tr, kick.start_s)
    settle, peak_deg = kick_settling(result)
    out = {"result": "a", "scenario": "disturbance", "settling_time_s": settle,
           "peak_tilt_deg": peak_deg, "trim_deg": trim, "crash": find_crash(tr) is not None,
           "within_5_s": settle is not None and settle <= 5.0}
    if plots is not None:
        w = (tr["t"] >= kick.start_s - 1) & (tr["t"] < kick.start_s + 8)
        _time_plot(plots / "result_a_disturbance.png", tr["t"][w], {
            "Euler angles (deg)": {"roll": np.degrees(tr["phi"][w]),
                                   "pitch": np.degrees(tr["theta"][w]),
                                   "yaw": np.degrees(tr["psi"][w])},
            "body rates (rad/s)": {"p": tr["p"][w], "q": tr["q"][w], "r": tr["r"][w]},
        }, f"Fig. 11.8 reproduced: moment kick at {kick.start_s:.1f} s")
    return out


def _time_plot(out: Path, t: np.ndarray, panels: dict[str, dict[str, np.ndarray]],
               title: str) -> None:
    from tools import plots as pl

    pl.plot_time_series([pl.Panel(ylabel, tuple(pl.Series(name, t, y) for name, y in lines.items()))
                         for ylabel, lines in panels.items()], out, title=title)


def _bode_plot(out: Path, f: np.ndarray, curves: dict[str, tuple[np.ndarray, np.ndarray]],
               title: str) -> None:
    from tools import plots as pl

    pl.plot_bode([pl.BodeCurve(name, f, 20 * np.log10(g), ph) for name, (g, ph) in curves.items()],
                 out, title=title, magnitude_lines_db=(-3.0,))


def _chirp_window(result: FlightResult, channel: str) -> tuple[float, float]:
    seg = next(s for s in result.scenario.sticks if s.channel == channel and s.kind == "chirp")
    return seg.start_s, seg.end_s


def result_b(plots: Path | None = None) -> dict[str, Any]:
    result, _ = fly("elevator_chirp")
    tr = truth_array(result.truth, result.truth_columns)
    st = _sticks(result)
    s = result.firmware.settings
    t0, t1 = _chirp_window(result, "elevator")
    t = tr["t"][(tr["t"] >= t0) & (tr["t"] < t1)]
    ele = resample(st["t"], st["ele"], t, hold=True)
    # the firmware's stick map: +-500 us is +-max_angle (deadband aside), in rad
    sp = np.radians((ele - 1500.0) * s.max_angle_cdeg / 500.0 / 100.0)
    theta = np.interp(t, tr["t"], tr["theta"])
    q = np.interp(t, tr["t"], tr["q"])
    fs = 100.0
    # 5 s Welch segments: the chirp sweeps 0.65 Hz per segment, so longer ones smear the
    # low-frequency bins with leakage from the sweep's start
    fr_angle = frequency_response(sp, theta, fs, segment_s=5.0)
    fr_rate = frequency_response(sp, q, fs, segment_s=5.0)
    f0 = next(x for x in result.scenario.sticks if x.kind == "chirp").params["f0_hz"]
    f1 = next(x for x in result.scenario.sticks if x.kind == "chirp").params["f1_hz"]
    bw = bandwidth_hz(fr_angle, max(f0, 0.2), f1)

    def at(fr, f):
        i = int(np.argmin(np.abs(fr.f_hz - f)))
        return {"f_hz": float(fr.f_hz[i]), "gain": float(fr.gain[i]),
                "phase_deg": float(fr.phase_deg[i]), "coherence": float(fr.coherence[i])}

    out = {"result": "b", "scenario": "elevator_chirp", "pitch_bandwidth_hz": bw,
           "pitch_per_setpoint": [at(fr_angle, f) for f in (0.4, 1.0, 2.0, 3.0)],
           "rate_per_setpoint_rad_s_per_rad": [at(fr_rate, f) for f in (0.4, 1.0, 2.0, 3.0)],
           "crash": find_crash(tr) is not None}
    if plots is not None:
        _time_plot(plots / "result_b_elevator_chirp.png", t, {
            "pitch (deg)": {"setpoint": np.degrees(sp), "pitch": np.degrees(theta)},
            "pitch rate (rad/s)": {"q": q},
        }, "Fig. 11.10 reproduced: elevator chirp")
        keep = (fr_angle.f_hz >= f0) & (fr_angle.f_hz <= f1)
        _bode_plot(plots / "result_b_pitch_bode.png", fr_angle.f_hz[keep], {
            "pitch / setpoint": (fr_angle.gain[keep], fr_angle.phase_deg[keep]),
            "pitch rate / setpoint (1/s)": (fr_rate.gain[keep], fr_rate.phase_deg[keep])},
            "Pitch response to the elevator chirp")
    return out


def result_c(plots: Path | None = None) -> dict[str, Any]:
    result, _ = fly("throttle_chirp")
    tr = truth_array(result.truth, result.truth_columns)
    st = _sticks(result)
    t0, t1 = _chirp_window(result, "throttle")
    t = tr["t"][(tr["t"] >= t0) & (tr["t"] < t1)]
    thr = resample(st["t"], st["thr"], t, hold=True)
    up = -np.interp(t, tr["t"], tr["z"])
    accel_up = np.gradient(np.gradient(up, t), t)
    fs = 100.0
    fr_acc = frequency_response(thr, accel_up, fs)
    fr_pos = frequency_response(thr, up, fs)
    seg = next(x for x in result.scenario.sticks if x.kind == "chirp")
    f0, f1 = seg.params["f0_hz"], seg.params["f1_hz"]
    bw = bandwidth_hz(fr_acc, f0, f1)
    motor_bw = 1.0 / (2 * math.pi * plant.load_vehicle().motor.t_m_s)
    out = {"result": "c", "scenario": "throttle_chirp", "heave_bandwidth_hz": bw,
           "motor_bandwidth_hz": motor_bw, "crash": find_crash(tr) is not None,
           "heave_accel_gain_m_s2_per_us": [
               {"f_hz": float(fr_acc.f_hz[i]), "gain": float(fr_acc.gain[i]),
                "coherence": float(fr_acc.coherence[i])}
               for i in (int(np.argmin(np.abs(fr_acc.f_hz - f))) for f in (0.3, 1.0, 2.0, 3.0))]}
    if plots is not None:
        keep = (fr_acc.f_hz >= f0) & (fr_acc.f_hz <= f1)
        _bode_plot(plots / "result_c_heave_bode.png", fr_acc.f_hz[keep], {
            "heave accel / throttle (m/s^2 per us)": (fr_acc.gain[keep], fr_acc.phase_deg[keep]),
            "height / throttle (m per us)": (fr_pos.gain[keep], fr_pos.phase_deg[keep]),
        }, "Fig. 11.11 reproduced: throttle chirp")
    return out


def full_throttle_thrust_g(params: Any, build: Imperfections = IDEAL) -> list[float]:
    """Each motor's static thrust (grams-force, no ground effect) at full duty on a full
    battery with all four running, as the fit of delta* assumes: the plant run for 1 s (12
    motor time constants) on an ideal floor-free body, each rotor's k_T Omega^2 at the end."""
    sim = Plant(params, dt_s=1e-3, ground=False, build=build)
    for _ in range(1000):
        sim.step((1.0, 1.0, 1.0, 1.0))
    k_t = params.rotor.k_t
    g = params.environment.gravity_m_s2
    return [1e3 * k_t * f * w * w / g for f, w in zip(build.k_t, sim.state.omega_rad_s,
                                                       strict=True)]


def result_d(full: bool = False) -> dict[str, Any]:
    params = plant.load_vehicle()
    hover = load_scenario("hover")
    build = vehicle_build(hover, params, hover.seed)
    built = full_throttle_thrust_g(params, build)
    weight_g = 1e3 * params.rigid_body.mass_kg
    out = {"result": "d",
           # fitted: the nominal vehicle is fitted to these two (plant/calibration.py)
           "fitted_to_full_throttle_g": params.motor.full_throttle_thrust_g,
           "fitted_to_hover_endurance_s": params.battery.hover_endurance_target_s,
           "delta_offset_v": params.motor.delta_offset_v,
           "usable_capacity_fraction": params.battery.usable_capacity_fraction,
           # the fit's own checks, by other paths than the fit's closed forms
           "model_hover_endurance_s": hover_endurance_s(params),
           "nominal_full_throttle_g": full_throttle_thrust_g(params)[0],
           # predictions: the built vehicle of the hover's seed
           "built_full_throttle_g": built,
           "built_thrust_to_weight": sum(built) / weight_g}
    if full:
        result, _ = fly("battery_endurance")
        tr = truth_array(result.truth, result.truth_columns)
        held = np.nonzero((-tr["z"] > 0.8) & (tr["t"] > 6.0))[0]
        out["flown_endurance_s"] = float(tr["t"][held[-1]] - 6.0) if held.size else 0.0
        out["final_soc"] = float(tr["soc"][-1])
    return out


def result_e() -> dict[str, Any]:
    _, budget = fly("hover")
    loop, uart = budget["loop"], budget["uart"]
    return {"result": "e", "cycles_budget": loop["cycles_budget"],
            "cycles_mean": loop["cycles_mean"], "cycles_max": loop["cycles_max"],
            "margin_pct": loop["margin_pct"],
            "overruns": loop["overruns"], "rx_load_pct": 100 * uart["rx_bytes_per_s"]
            / uart["capacity_bytes_per_s"], "tx_load_pct": 100 * uart["tx_bytes_per_s"]
            / uart["capacity_bytes_per_s"], "fits": budget["fits"]}


