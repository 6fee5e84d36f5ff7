"""What a flight did, from its truth, sticks and card: the figures the summary, the tests and the
README's reproductions of the chapter's results are made of.

- `crash`: the vehicle tipped past 60 deg in the air or hit the ground faster than 1.5 m/s
  (either wrecks a 40 g airframe's props) [thresholds are kaylion's, not the chapter's].
- `settling_time_s`: after a disturbance, the time until every Euler angle stays within a band
  and every body rate within another (Fig. 11.8: "attenuated to zero within 5 s").
- `hover_statistics`: while the vehicle is above HOVER_ALTITUDE_M, from HOVER_SETTLE_S after it
  first rose above it (clear of the take-off's transient), how its attitude wanders
  (RMS about its mean, and the largest tilt) and how hard the controller works to hold it (the
  logged PID outputs u_roll, u_pitch, u_yaw: RMS, mean and the fraction of records not 0).
- `frequency_response`: the transfer function from an input to an output series estimated with
  Welch cross-spectral densities (scipy.signal.csd / welch), with its coherence, for the
  chirp experiments (Fig. 11.10, 11.11); `bandwidth_hz` is where the gain falls 3 dB below its
  low-frequency level.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

CRASH_TILT_DEG = 60.0
CRASH_IMPACT_M_S = 1.5
AIRBORNE_M = 0.05
HOVER_ALTITUDE_M = 0.5  # "in hover": above this, clear of the take-off and the landing
# ... and this long after first rising above it: a built vehicle's integrators start from 0 at
# lift-off and take up its motors' imbalance, and the ground station brings it back over the pad
HOVER_SETTLE_S = 5.0
EFFORT_FIELDS = ("u_roll", "u_pitch", "u_yaw")


@dataclass(frozen=True)
class Crash:
    t_s: float
    reason: str


def truth_array(truth: Sequence[Sequence[float]], columns: Sequence[str]) -> dict[str, np.ndarray]:
    arr = np.asarray(truth, dtype=float)
    return {name: arr[:, i] for i, name in enumerate(columns)}


def find_crash(tr: dict[str, np.ndarray]) -> Crash | None:
    """The first moment the flight was lost, or None."""
    t, z = tr["t"], tr["z"]
    tilt = np.degrees(np.maximum(np.abs(tr["phi"]), np.abs(tr["theta"])))
    airborne = -z > AIRBORNE_M
    over = np.nonzero(airborne & (tilt > CRASH_TILT_DEG))[0]
    first = (float(t[over[0]]), f"tilted {tilt[over[0]]:.0f} deg in the air") if over.size else None
    vz = np.gradient(z, t) if len(t) > 2 else np.zeros_like(z)
    landed = np.nonzero((~airborne[1:]) & airborne[:-1])[0] + 1
    for i in landed:
        # the plant stops the vehicle at touchdown, so the descent rate is the one just before
        speed = float(np.max(vz[max(0, i - 5):i])) if i > 0 else 0.0
        if speed > CRASH_IMPACT_M_S and (first is None or t[i] < first[0]):
            first = (float(t[i]), f"hit the ground at {speed:.1f} m/s")
            break
    return Crash(*first) if first else None


def settling_time_s(tr: dict[str, np.ndarray], after_s: float, angle_band_deg: float = 0.5,
                    rate_band_rad_s: float = 0.02, until_s: float | None = None,
                    trim_deg: tuple[float, float] = (0.0, 0.0)) -> float | None:
    """Seconds from `after_s` until angles and rates stay inside their bands up to `until_s`
    (None: the end of the flight), or None if they never do. The roll and pitch band is about
    `trim_deg`, the attitude the controller holds in hover (a built vehicle's VN-100 is not
    square to the frame, so the firmware's level is not the body's)."""
    t = tr["t"]
    roll0, pitch0 = trim_deg
    ok = ((np.abs(np.degrees(tr["phi"]) - roll0) < angle_band_deg)
          & (np.abs(np.degrees(tr["theta"]) - pitch0) < angle_band_deg)
          & (np.abs(tr["p"]) < rate_band_rad_s) & (np.abs(tr["q"]) < rate_band_rad_s)
          & (np.abs(tr["r"]) < rate_band_rad_s))
    if until_s is not None:
        keep = t <= until_s
        t, ok = t[keep], ok[keep]
    idx = np.nonzero(t >= after_s)[0]
    if idx.size == 0:
        return None
    bad = np.nonzero(~ok[idx])[0]
    if bad.size == 0:
        return 0.0
    last_bad = idx[bad[-1]]
    if last_bad + 1 >= len(t):
        return None
    return float(t[last_bad + 1] - after_s)


@dataclass(frozen=True)
class FrequencyResponse:
    f_hz: np.ndarray
    gain: np.ndarray  # |H|, output units per input unit
    phase_deg: np.ndarray
    coherence: np.ndarray


def frequency_response(u: np.ndarray, y: np.ndarray, fs_hz: float,
                       segment_s: float = 10.0) -> FrequencyResponse:
    """H(f) = P_uy / P_uu from Welch estimates, with the coherence of u and y."""
    nper = int(segment_s * fs_hz)
    nper = min(nper, len(u))
    u = u - np.mean(u)
    y = y - np.mean(y)
    from scipy import signal  # here: scipy.signal takes 1.7 s to import, every command paid it

    f, puu = signal.welch(u, fs=fs_hz, nperseg=nper)
    _, puy = signal.csd(u, y, fs=fs_hz, nperseg=nper)
    _, coh = signal.coherence(u, y, fs=fs_hz, nperseg=nper)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = puy / puu
    return FrequencyResponse(f, np.abs(h), np.degrees(np.angle(h)), coh)


def bandwidth_hz(fr: FrequencyResponse, f_lo: float, f_hi: float,
                 min_coherence: float = 0.8) -> float | None:
    """First frequency above the reference band where the gain is 3 dB under its mean there.

    The reference is the mean gain over [f_lo, 2 f_lo]; only coherent bins (>= min_coherence)
    between f_lo and f_hi count.
    """
    keep = (fr.f_hz >= f_lo) & (fr.f_hz <= f_hi) & (fr.coherence >= min_coherence)
    f, g = fr.f_hz[keep], fr.gain[keep]
    ref_band = f <= 2 * f_lo
    if not ref_band.any():
        return None
    ref = float(np.mean(g[ref_band]))
    below = np.nonzero((g < ref / math.sqrt(2.0)) & (f > 2 * f_lo))[0]
    return float(f[below[0]]) if below.size else None


def resample(t_src: np.ndarray, v_src: np.ndarray, t: np.ndarray, hold: bool = False) -> np.ndarray:
    """`v_src` at times `t`: linear, or the last value held (for stick frames)."""
    if hold:
        idx = np.searchsorted(t_src, t, side="right") - 1
        return v_src[np.clip(idx, 0, len(v_src) - 1)]
    return np.interp(t, t_src, v_src)


@dataclass(frozen=True)
class HoverStats:
    """The vehicle in hover (`hover_statistics`): seconds there; per axis (roll,
    pitch, yaw) the attitude's mean and RMS about it (deg) and the body rates' RMS (rad/s); the
    largest tilt (deg); per PID output (u_roll, u_pitch, u_yaw, mV of motor input) the RMS, the
    mean (the trim the integrals hold), the standard deviation about it (the corrections), and
    the fraction of log records where it is not 0."""

    seconds: float
    tilt_max_deg: float
    attitude_mean_deg: tuple[float, float, float]
    attitude_rms_deg: tuple[float, float, float]
    rate_rms_rad_s: tuple[float, float, float]
    effort_rms_mv: tuple[float, float, float]
    effort_mean_mv: tuple[float, float, float]
    effort_std_mv: tuple[float, float, float]
    effort_nonzero: tuple[float, float, float]

    def as_dict(self) -> dict[str, object]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def _triple(values: Sequence[float]) -> tuple[float, float, float]:
    return (float(values[0]), float(values[1]), float(values[2]))


def hover_statistics(tr: dict[str, np.ndarray], t_log_s: np.ndarray,
                     effort: np.ndarray) -> HoverStats | None:
    """HoverStats of the truth `tr` and the log's PID outputs `effort` (n x 3, EFFORT_FIELDS
    order) at times `t_log_s`; None when the vehicle never hovered (module docstring)."""
    t = tr["t"]
    up = -tr["z"]
    above = np.nonzero(up > HOVER_ALTITUDE_M)[0]
    if above.size == 0:
        return None
    settled = t >= t[above[0]] + HOVER_SETTLE_S
    hover = (up > HOVER_ALTITUDE_M) & settled
    if not hover.any():
        return None
    angles = np.degrees(np.stack([tr["phi"], tr["theta"], np.unwrap(tr["psi"])]))[:, hover]
    rates = np.stack([tr["p"], tr["q"], tr["r"]])[:, hover]
    mean = angles.mean(axis=1)
    rms = np.sqrt(((angles - mean[:, None]) ** 2).mean(axis=1))
    tilt = float(np.max(np.maximum(np.abs(angles[0]), np.abs(angles[1]))))
    in_hover = ((np.interp(t_log_s, t, up) > HOVER_ALTITUDE_M)
                & (np.interp(t_log_s, t, settled.astype(float)) == 1.0))
    e = np.asarray(effort, dtype=float).reshape(-1, 3)[in_hover]
    if len(e):
        e_rms = np.sqrt((e ** 2).mean(axis=0))
        e_mean = e.mean(axis=0)
        e_std = e.std(axis=0)
        nonzero = (e != 0).mean(axis=0)
    else:
        e_rms = e_mean = e_std = nonzero = np.zeros(3)
    return HoverStats(float(hover.sum()) * float(np.median(np.diff(t))) if len(t) > 1 else 0.0,
                      tilt, _triple(mean), _triple(rms), _triple(np.sqrt((rates ** 2).mean(axis=1))),
                      _triple(e_rms), _triple(e_mean), _triple(e_std), _triple(nonzero))
