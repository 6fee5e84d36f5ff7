"""Rotor and motor constants from bench data, as the chapter identified them (eqs 11.23-11.27):

- `fit_thrust`: k_T and k_Q (eqs 11.10, 11.11: T = k_T Omega^2, Q = k_Q Omega^2) as the
  gradient of the least-squares line through the origin of thrust and torque against Omega^2,
  the chapter's method. Standard error s / sqrt(sum x^2) with s^2 = sum r^2 / (n - 1), and a
  95 % confidence interval from Student's t with n - 1 degrees of freedom.
- `fit_motor`: K_m, the offset delta* and T_m of eq. 11.17, Omega_dot = (K_m (delta - delta*)
  - Omega) / T_m, from a record of the input delta and the rotor speed through one or more
  input steps, by nonlinear least squares (scipy.optimize.least_squares) on the simulated
  response: the input is held from each sample to the next and the response advanced exactly
  (Omega_ss + (Omega - Omega_ss) exp(-dt / T_m)); below delta* the motor is not driven, as in
  plant/motor.py. The speed at the first sample is a fourth (nuisance) parameter. Confidence
  intervals (95 %) from the Jacobian at the solution, cov = s^2 (J^T J)^-1, Student's t with
  n - 4 degrees of freedom. K_m and delta* are told apart only by two or more driven input
  levels (a step between two speeds), which the fit checks.

The CSV readers name the file and line of a malformed row (tools/card.py `read_numeric_csv`);
every problem is an `IdentifyError`, one line for the CLI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tools.card import LogToolError, read_numeric_csv

__all__ = ["IdentifyError", "Estimate", "ThrustFit", "MotorFit", "fit_thrust", "fit_motor",
           "read_bench_csv", "THRUST_COLUMNS", "MOTOR_COLUMNS", "vehicle_fragment"]

THRUST_COLUMNS = ("omega_rad_s", "thrust_N", "torque_Nm")
MOTOR_COLUMNS = ("t_s", "input", "omega_rad_s")
CONFIDENCE = 0.95


class IdentifyError(Exception):
    """Bench data that cannot be fitted; the message names the file (and line) and why."""


@dataclass(frozen=True)
class Estimate:
    value: float
    std_error: float
    ci_low: float
    ci_high: float

    def as_dict(self) -> dict[str, float]:
        return {"value": self.value, "std_error": self.std_error,
                "ci95": [self.ci_low, self.ci_high]}


def _estimate(value: float, se: float, dof: int) -> Estimate:
    from scipy import stats  # here: importing scipy.stats costs every kaylion command 1.6 s

    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof)) * se if dof > 0 else math.inf
    return Estimate(float(value), float(se), float(value - half), float(value + half))


@dataclass(frozen=True)
class ThrustFit:
    k_t: Estimate
    k_q: Estimate
    samples: int
    thrust_residual_rms_n: float
    torque_residual_rms_nm: float
    thrust_r2: float
    torque_r2: float

    def as_dict(self) -> dict[str, Any]:
        return {"k_T": self.k_t.value, "k_Q": self.k_q.value,
                "k_T_ci95": [self.k_t.ci_low, self.k_t.ci_high],
                "k_Q_ci95": [self.k_q.ci_low, self.k_q.ci_high],
                "k_T_std_error": self.k_t.std_error, "k_Q_std_error": self.k_q.std_error,
                "samples": self.samples,
                "thrust_residual_rms_N": self.thrust_residual_rms_n,
                "torque_residual_rms_Nm": self.torque_residual_rms_nm,
                "thrust_r2": self.thrust_r2, "torque_r2": self.torque_r2}


@dataclass(frozen=True)
class MotorFit:
    k_m: Estimate
    offset: Estimate
    t_m: Estimate
    omega0: float
    samples: int
    residual_rms_rad_s: float
    residual_max_rad_s: float
    residuals: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {"K_m": self.k_m.value, "offset": self.offset.value, "T_m": self.t_m.value,
                "K_m_ci95": [self.k_m.ci_low, self.k_m.ci_high],
                "offset_ci95": [self.offset.ci_low, self.offset.ci_high],
                "T_m_ci95": [self.t_m.ci_low, self.t_m.ci_high],
                "K_m_std_error": self.k_m.std_error, "offset_std_error": self.offset.std_error,
                "T_m_std_error": self.t_m.std_error, "omega0_rad_s": self.omega0,
                "samples": self.samples, "residual_rms_rad_s": self.residual_rms_rad_s,
                "residual_max_rad_s": self.residual_max_rad_s}


def read_bench_csv(path: str | Path, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The `columns` of a bench CSV (header line first); IdentifyError naming the file and the
    line of a row that is short, not a number or not finite."""
    try:
        table = read_numeric_csv(path, columns)
    except LogToolError as err:
        raise IdentifyError(str(err)) from None
    for name in columns:
        bad = np.nonzero(~np.isfinite(table[name]))[0]
        if bad.size:
            raise IdentifyError(f"{path}: line {int(bad[0]) + 2}: {name} is not finite "
                                f"({table[name][bad[0]]!r})")
    return {name: table[name] for name in columns}


def _origin_line(x: np.ndarray, y: np.ndarray) -> tuple[Estimate, np.ndarray, float]:
    sxx = float(np.dot(x, x))
    k = float(np.dot(x, y)) / sxx
    r = y - k * x
    dof = len(x) - 1
    s2 = float(np.dot(r, r)) / dof
    sst = float(np.dot(y - y.mean(), y - y.mean()))
    r2 = 1.0 - float(np.dot(r, r)) / sst if sst > 0 else 1.0
    return _estimate(k, math.sqrt(s2 / sxx), dof), r, r2


def fit_thrust(omega_rad_s: np.ndarray, thrust_n: np.ndarray, torque_nm: np.ndarray,
               source: str = "<data>") -> ThrustFit:
    """k_T and k_Q as the gradients of thrust and torque against Omega^2 through the origin."""
    omega = np.asarray(omega_rad_s, dtype=float)
    x = omega ** 2
    if len(x) < 3:
        raise IdentifyError(f"{source}: {len(x)} rows; a line with a confidence interval "
                            "needs at least 3")
    if np.count_nonzero(x) < 2:
        raise IdentifyError(f"{source}: omega_rad_s is 0 in all but {np.count_nonzero(x)} "
                            "row(s): nothing to fit")
    k_t, r_t, r2_t = _origin_line(x, np.asarray(thrust_n, dtype=float))
    k_q, r_q, r2_q = _origin_line(x, np.asarray(torque_nm, dtype=float))
    return ThrustFit(k_t, k_q, len(x), float(np.sqrt(np.mean(r_t ** 2))),
                     float(np.sqrt(np.mean(r_q ** 2))), r2_t, r2_q)


def motor_response(t_s: np.ndarray, delta: np.ndarray, k_m: float, offset: float, t_m: float,
                   omega0: float) -> np.ndarray:
    """Eq 11.17's speed at each sample for the input held from sample to sample (exact)."""
    target = k_m * np.maximum(delta - offset, 0.0)
    decay = np.exp(-np.diff(t_s) / t_m)
    out = np.empty(len(t_s))
    w = omega0
    out[0] = w
    for i in range(len(decay)):
        w = target[i] + (w - target[i]) * decay[i]
        out[i + 1] = w
    return out


def _initial_guess(t: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Steady levels of each held input (the last third of each run) give K_m and delta*; T_m
    starts at a tenth of the shortest run."""
    edges = np.nonzero(np.diff(u))[0] + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(u)]])
    levels = []
    for a, b in zip(starts, ends, strict=True):
        if b - a >= 3:
            tail = slice(a + 2 * (b - a) // 3, b)
            levels.append((float(u[a]), float(np.mean(w[tail]))))
    driven = [(x, y) for x, y in levels if y > 0.05 * max(abs(w).max(), 1.0)]
    if len({x for x, _ in driven}) < 2:
        return np.array([])
    xs, ys = np.array(driven).T
    slope, intercept = np.polyfit(xs, ys, 1)
    shortest = min(float(t[b - 1] - t[a]) for a, b in zip(starts, ends, strict=True)
                   if b - a >= 2)
    return np.array([slope, -intercept / slope if slope else 0.0, max(shortest / 10, 1e-4),
                     float(w[0])])


def fit_motor(t_s: np.ndarray, delta: np.ndarray, omega_rad_s: np.ndarray,
              source: str = "<data>") -> MotorFit:
    """K_m, delta* and T_m of eq. 11.17 by least squares (module docstring)."""
    t, u, w = (np.asarray(a, dtype=float) for a in (t_s, delta, omega_rad_s))
    if len(t) < 10:
        raise IdentifyError(f"{source}: {len(t)} rows; a step response needs at least 10")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        raise IdentifyError(f"{source}: line {int(bad[0]) + 3}: t_s must increase "
                            f"({t[bad[0] + 1]!r} after {t[bad[0]]!r})")
    x0 = _initial_guess(t, u, w)
    if x0.size == 0:
        raise IdentifyError(f"{source}: K_m and the offset need at least two input levels that "
                            "drive the motor (a step between two speeds)")
    scale = np.abs(x0) + np.array([1.0, 0.01, 1e-3, 1.0])

    def residuals(p: np.ndarray) -> np.ndarray:
        return motor_response(t, u, p[0], p[1], p[2], p[3]) - w

    lower = [0.0, -np.inf, 1e-6, -np.inf]
    from scipy import optimize  # here, as stats above

    fit = optimize.least_squares(residuals, x0, bounds=(lower, np.inf), x_scale=scale,
                                 method="trf")
    if not fit.success:
        raise IdentifyError(f"{source}: the least-squares fit did not converge: {fit.message}")
    r = fit.fun
    dof = len(t) - 4
    s2 = float(np.dot(r, r)) / dof
    jac = fit.jac
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        raise IdentifyError(f"{source}: the parameters cannot be told apart from this record "
                            "(singular Jacobian): step between two driven speeds") from None
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    k_m, off, t_m, w0 = fit.x
    return MotorFit(_estimate(k_m, se[0], dof), _estimate(off, se[1], dof),
                    _estimate(t_m, se[2], dof), float(w0), len(t),
                    float(np.sqrt(np.mean(r ** 2))), float(np.max(np.abs(r))), r)


def _source_text(how: str, est: Estimate, unit: str) -> str:
    return (f"{how}; 95 % CI {est.ci_low:.5g}..{est.ci_high:.5g} {unit}")


def vehicle_fragment(fit: ThrustFit | MotorFit, how: str) -> str:
    """The fitted values as a vehicle-file fragment (plant/vehicles/kaylion.toml's format),
    to paste over the [rotor] or [motor] entries it names."""
    lines = [f"# {how}: fitted values for the vehicle file (plant/vehicles/kaylion.toml)"]
    if isinstance(fit, ThrustFit):
        lines += ["[rotor]",
                  f'k_t = {{ value = {fit.k_t.value:.6g}, unit = "N/(rad/s)^2", source = '
                  f'"{_source_text(how, fit.k_t, "N/(rad/s)^2")}" }}',
                  f'k_q = {{ value = {fit.k_q.value:.6g}, unit = "N m/(rad/s)^2", source = '
                  f'"{_source_text(how, fit.k_q, "N m/(rad/s)^2")}" }}']
    else:
        lines += ["# delta* is not a key of the vehicle file: the loader fits it to",
                  "# motor.full_throttle_thrust (plant/calibration.py). This bench gave "
                  f"{fit.offset.value:.5g} (95 % CI {fit.offset.ci_low:.5g}..{fit.offset.ci_high:.5g}).",
                  "[motor]",
                  f'k_m = {{ value = {fit.k_m.value:.6g}, unit = "rad/s/V", source = '
                  f'"{_source_text(how, fit.k_m, "rad/s/V")}" }}',
                  f't_m = {{ value = {fit.t_m.value:.6g}, unit = "s", source = '
                  f'"{_source_text(how, fit.t_m, "s")}" }}']
    return "\n".join(lines) + "\n"
