"""Model against flight: how well one flight's log (the recorded one, a real OpenLog's card or
an emulated flight's) is reproduced by another (the emulator flown on its recorded inputs with
`kaylion fly --replay-inputs`), as the chapter compared its simulation with flights (Figs.
11.10, 11.11).

Both logs are read as SI series (tools/log_series.py) and the simulated one is interpolated onto
the recorded one's record times where both have records. Per channel:

- `rms`: root mean square of simulated - recorded, in the channel's unit;
- `vaf_pct`: variance accounted for, 100 (1 - var(recorded - simulated) / var(recorded)); 100
  is a perfect fit, 0 no better than the recorded mean, negative worse;
- `correlation`: Pearson's r of the two series;
- `delay_s`: the lag of the simulated series behind the recorded one that maximises their
  cross-correlation (scipy.signal.correlate of the series less their means, within
  +-MAX_DELAY_S), positive when the simulation lags.

A constant recorded channel has no variance: its VAF is 100 when the simulated one is equal and
None otherwise, its correlation and delay None. With a chirp on one stick (`chirp_response`),
the frequency response of an output to it is estimated for each flight from Welch cross-spectra
(tools/outcome.py `frequency_response`, scipy.signal) over the span where the stick moves, with
the -3 dB bandwidth (`bandwidth_hz`). The span is found from the recorded stick (first to last
time it is 2 us off its median), so give it (`window`) when the stick moves for other reasons
too (arming on the rudder, the ground station's position hold on aileron and elevator).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from tools.card import LogToolError
from tools.outcome import FrequencyResponse, bandwidth_hz, frequency_response

__all__ = ["ChannelFit", "compare_series", "chirp_response", "CHANNELS", "CHIRP_OUTPUTS",
           "MAX_DELAY_S"]

# (channel, unit) compared by default: the attitude, the body rates, the PID outputs
CHANNELS: tuple[tuple[str, str], ...] = (
    ("roll", "deg"), ("pitch", "deg"), ("yaw", "deg"), ("p", "rad/s"), ("q", "rad/s"),
    ("r", "rad/s"), ("u_roll", "mV"), ("u_pitch", "mV"), ("u_yaw", "mV"))
# a chirp's input stick -> the output whose response to it is estimated
CHIRP_OUTPUTS = {"ail": "roll", "ele": "pitch", "rud": "r", "thr": "m_mean"}
MAX_DELAY_S = 0.5
_CHIRP_MOVES_US = 2.0


@dataclass(frozen=True)
class ChannelFit:
    channel: str
    unit: str
    samples: int
    rms: float
    vaf_pct: float | None
    correlation: float | None
    delay_s: float | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _derived(series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    out = dict(series)
    if "yaw" in out:  # the log's heading wraps at +-180 deg
        out["yaw"] = np.degrees(np.unwrap(np.radians(out["yaw"])))
    motors = [out[m] for m in ("m1", "m2", "m3", "m4") if m in out]
    if len(motors) == 4:
        out["m_mean"] = np.mean(motors, axis=0)
    return out


def _delay_s(y: np.ndarray, yhat: np.ndarray, dt: float) -> float | None:
    a, b = y - y.mean(), yhat - yhat.mean()
    if not (a.any() and b.any()):
        return None
    from scipy import signal  # here, as in tools/outcome.py

    corr = signal.correlate(b, a, mode="full", method="fft")
    lags = signal.correlation_lags(len(b), len(a), mode="full")
    keep = np.abs(lags) * dt <= MAX_DELAY_S
    return float(lags[keep][int(np.argmax(corr[keep]))] * dt)


def channel_fit(channel: str, unit: str, y: np.ndarray, yhat: np.ndarray,
                dt: float) -> ChannelFit:
    """The fit of `yhat` (simulated) to `y` (recorded), sampled every `dt` s."""
    err = yhat - y
    rms = float(np.sqrt(np.mean(err ** 2)))
    var = float(np.var(y))
    if var == 0.0:
        return ChannelFit(channel, unit, len(y), rms, 100.0 if rms == 0.0 else None, None, None)
    vaf = 100.0 * (1.0 - float(np.var(err)) / var)
    corr = None if np.var(yhat) == 0.0 else float(np.corrcoef(y, yhat)[0, 1])
    return ChannelFit(channel, unit, len(y), rms, vaf, corr, _delay_s(y, yhat, dt))


def _common_times(recorded: dict[str, np.ndarray], simulated: dict[str, np.ndarray]
                  ) -> np.ndarray:
    t, ts = recorded["t"], simulated["t"]
    keep = (t >= ts[0]) & (t <= ts[-1])
    if keep.sum() < 2:
        raise LogToolError(f"the two logs do not overlap in time (recorded {t[0]:.2f}-"
                           f"{t[-1]:.2f} s, simulated {ts[0]:.2f}-{ts[-1]:.2f} s)")
    return t[keep]


def compare_series(recorded: dict[str, np.ndarray], simulated: dict[str, np.ndarray],
                   channels: tuple[tuple[str, str], ...] = CHANNELS,
                   span: tuple[float, float] | None = None
                   ) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]],
                              list[ChannelFit]]:
    """(the common times, {channel: (recorded, simulated)} on them, the fit of each channel
    both logs have), over `span` (s) when given."""
    rec, sim = _derived(recorded), _derived(simulated)
    t = _common_times(rec, sim)
    if span is not None:
        t = t[(t >= span[0]) & (t <= span[1])]
        if len(t) < 2:
            raise LogToolError(f"--span: {len(t)} records in {span[0]:g}-{span[1]:g} s")
    dt = float(np.median(np.diff(t)))
    pairs: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    fits: list[ChannelFit] = []
    for name, unit in channels:
        if name not in rec or name not in sim:
            continue
        y = np.interp(t, rec["t"], rec[name])
        yhat = np.interp(t, sim["t"], sim[name])
        pairs[name] = (y, yhat)
        fits.append(channel_fit(name, unit, y, yhat, dt))
    if not fits:
        raise LogToolError("the two logs have no channel in common to compare")
    return t, pairs, fits


@dataclass(frozen=True)
class ChirpResponse:
    input: str
    output: str
    window_s: tuple[float, float]
    recorded: FrequencyResponse
    simulated: FrequencyResponse
    bandwidth_recorded_hz: float | None
    bandwidth_simulated_hz: float | None
    f_lo_hz: float
    f_hi_hz: float

    def summary(self) -> dict[str, Any]:
        def at(fr: FrequencyResponse) -> list[dict[str, float]]:
            rows = []
            for f in (0.5, 1.0, 2.0, 3.0):
                if self.f_lo_hz <= f <= self.f_hi_hz:
                    i = int(np.argmin(np.abs(fr.f_hz - f)))
                    rows.append({"f_hz": float(fr.f_hz[i]), "gain": float(fr.gain[i]),
                                 "phase_deg": float(fr.phase_deg[i]),
                                 "coherence": float(fr.coherence[i])})
            return rows

        return {"input": self.input, "output": self.output, "window_s": list(self.window_s),
                "bandwidth_recorded_hz": self.bandwidth_recorded_hz,
                "bandwidth_simulated_hz": self.bandwidth_simulated_hz,
                "recorded": at(self.recorded), "simulated": at(self.simulated)}


def chirp_window(t: np.ndarray, u: np.ndarray) -> tuple[float, float] | None:
    """First to last time the stick `u` is off its median by more than 2 us, or None."""
    moving = np.nonzero(np.abs(u - np.median(u)) > _CHIRP_MOVES_US)[0]
    if moving.size < 2:
        return None
    return float(t[moving[0]]), float(t[moving[-1]])


def chirp_response(recorded: dict[str, np.ndarray], simulated: dict[str, np.ndarray],
                   stick: str, output: str | None = None, f_lo_hz: float = 0.2,
                   f_hi_hz: float = 4.0, segment_s: float = 5.0,
                   window: tuple[float, float] | None = None) -> ChirpResponse:
    """The frequency response of `output` (default CHIRP_OUTPUTS[stick]) to the stick `stick`
    in each flight, over `window` (s; None: where the stick moves in the recorded flight,
    `chirp_window`); LogToolError when that stick does not move there."""
    rec, sim = _derived(recorded), _derived(simulated)
    output = output or CHIRP_OUTPUTS.get(stick)
    for name in (stick, output):
        if name is None or name not in rec or name not in sim:
            raise LogToolError(f"--chirp: no {name!r} channel in both logs")
    if window is None:
        window = chirp_window(rec["t"], rec[stick])
    if window is None:
        raise LogToolError(f"--chirp: the {stick} stick does not move in the recorded flight")
    t = _common_times(rec, sim)
    t = t[(t >= window[0]) & (t <= window[1])]
    if len(t) < 20:
        raise LogToolError(f"--chirp: {len(t)} records in the window {window[0]:g}-"
                           f"{window[1]:g} s; too few for a frequency response")
    dt = float(np.median(np.diff(t)))
    segment = min(segment_s, (t[-1] - t[0]) / 2.0)
    responses = []
    for s in (rec, sim):
        u = np.interp(t, s["t"], s[stick])
        y = np.interp(t, s["t"], s[output])
        responses.append(frequency_response(u, y, 1.0 / dt, segment_s=segment))
    f_lo = max(f_lo_hz, 2.0 / segment)
    bws = [bandwidth_hz(fr, f_lo, f_hi_hz) for fr in responses]
    return ChirpResponse(stick, output, window, responses[0], responses[1], bws[0], bws[1],
                         f_lo, f_hi_hz)


def format_fits(fits: list[ChannelFit]) -> list[str]:
    def num(v: float | None, spec: str) -> str:
        return "-" if v is None or not math.isfinite(v) else format(v, spec)

    lines = [f"{'channel':8} {'unit':6} {'RMS error':>10} {'VAF %':>8} {'corr':>7} "
             f"{'delay s':>8}"]
    for f in fits:
        lines.append(f"{f.channel:8} {f.unit:6} {num(f.rms, '10.4g')} {num(f.vaf_pct, '8.2f')} "
                     f"{num(f.correlation, '7.4f')} {num(f.delay_s, '8.3f')}")
    return lines
