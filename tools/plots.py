"""Reusable plotting helpers for the `kaylion` tools and the chapter's figures (matplotlib, Agg).

matplotlib is the `plot` extra (pyproject.toml), so it is imported only when a plot is made;
without it `require_matplotlib()` raises `PlotUnavailable`, whose message names the install
command. Figures are built on `matplotlib.figure.Figure` with the Agg canvas, never through
pyplot's global figure registry, so helpers can be called from tests and threads and leave no
open figures behind.

- `plot_time_series(panels, out)`: stacked subplots sharing one time axis, one `Panel` each.
- `plot_bode(curves, out)`: a frequency response as Bode magnitude (dB) and phase (deg),
  log-frequency axis, one `BodeCurve` per response (for instance simulated against recorded).
Both return the Figure (already saved when `out` is given) so callers can add to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "INSTALL_HINT",
    "PlotUnavailable",
    "PlotError",
    "Series",
    "Panel",
    "BodeCurve",
    "require_matplotlib",
    "plot_time_series",
    "plot_bode",
    "save_figure",
]

INSTALL_HINT = "pip install -e '.[plot]'"


class PlotUnavailable(Exception):
    """matplotlib (the `plot` extra) is not installed."""


class PlotError(ValueError):
    """A helper was given arrays or panels it cannot plot (a caller's mistake)."""


@dataclass(frozen=True)
class Series:
    """One line: `t` (s, or any x unit of the panel) against `y`, with its legend label.

    `style` is passed to matplotlib's `Axes.plot` (for instance {"linestyle": "--"}); a tuple
    of pairs so the dataclass stays hashable and immutable.
    """

    label: str
    t: np.ndarray
    y: np.ndarray
    style: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if t.ndim != 1 or t.shape != y.shape:
            raise PlotError(f"series {self.label!r}: t {t.shape} and y {y.shape} differ")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)


@dataclass(frozen=True)
class Panel:
    """One subplot: its y-axis label (with the unit) and its lines."""

    ylabel: str
    series: tuple[Series, ...] = field(default_factory=tuple)
    title: str | None = None


@dataclass(frozen=True)
class BodeCurve:
    """A frequency response: `freq_hz`, magnitude in dB and phase in degrees, same length."""

    label: str
    freq_hz: np.ndarray
    magnitude_db: np.ndarray
    phase_deg: np.ndarray
    style: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        arrays = [np.asarray(a, dtype=float) for a in (self.freq_hz, self.magnitude_db,
                                                       self.phase_deg)]
        if arrays[0].ndim != 1 or any(a.shape != arrays[0].shape for a in arrays):
            raise PlotError(f"bode curve {self.label!r}: arrays differ in shape")
        if np.any(arrays[0] <= 0):
            raise PlotError(f"bode curve {self.label!r}: frequencies must be > 0 Hz")
        for name, a in zip(("freq_hz", "magnitude_db", "phase_deg"), arrays, strict=True):
            object.__setattr__(self, name, a)

    @classmethod
    def from_complex(cls, label: str, freq_hz: np.ndarray, response: np.ndarray,
                     style: tuple[tuple[str, Any], ...] = ()) -> BodeCurve:
        """From a complex response H(j 2 pi f): 20 log10 |H| and the unwrapped phase."""
        h = np.asarray(response, dtype=complex)
        with np.errstate(divide="ignore"):
            mag = 20.0 * np.log10(np.abs(h))
        phase = np.degrees(np.unwrap(np.angle(h)))
        return cls(label, np.asarray(freq_hz, dtype=float), mag, phase, style)


def require_matplotlib() -> Any:
    """The matplotlib module, with the Agg backend; PlotUnavailable when not installed."""
    try:
        import matplotlib
    except ImportError as err:
        raise PlotUnavailable(f"plotting needs matplotlib: {INSTALL_HINT}") from err
    matplotlib.use("Agg")
    return matplotlib


def _new_figure(rows: int, height_per_row_in: float, width_in: float) -> tuple[Any, list[Any]]:
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, max(2.5, rows * height_per_row_in)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def save_figure(fig: Any, out: str | Path, dpi: int = 120) -> Path:
    """Write `fig` (PNG, or the format `out`'s suffix names) and return the path."""
    path = Path(out)
    fig.savefig(path, dpi=dpi)
    return path


def plot_time_series(panels: Sequence[Panel], out: str | Path | None = None, *,
                     title: str | None = None, xlabel: str = "t (s)",
                     width_in: float = 10.0, height_per_panel_in: float = 2.2,
                     spans: Sequence[tuple[float, float]] = ()) -> Any:
    """Stacked subplots, one per panel, sharing the x axis (time in s by default).

    `spans` are (start, end) x intervals shaded on every panel (for instance armed time).
    Returns the Figure, saved to `out` first when given.
    """
    if not panels:
        raise PlotError("plot_time_series needs at least one panel")
    fig, axes = _new_figure(len(panels), height_per_panel_in, width_in)
    for ax, panel in zip(axes, panels, strict=True):
        for s in panel.series:
            ax.plot(s.t, s.y, label=s.label, linewidth=1.0, **dict(s.style))
        for start, end in spans:
            ax.axvspan(start, end, color="0.9", zorder=0)
        ax.set_ylabel(panel.ylabel)
        if panel.title:
            ax.set_title(panel.title, fontsize="medium")
        ax.grid(True, linewidth=0.4, alpha=0.6)
        if panel.series:
            ax.legend(loc="upper right", fontsize="x-small", ncol=min(4, len(panel.series)))
        else:
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center",
                    color="0.5")
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    if out is not None:
        save_figure(fig, out)
    return fig


def plot_bode(curves: Sequence[BodeCurve], out: str | Path | None = None, *,
              title: str | None = None, width_in: float = 8.0,
              magnitude_lines_db: Sequence[float] = (),
              phase_lines_deg: Sequence[float] = ()) -> Any:
    """Bode magnitude (dB) over phase (deg) against log frequency (Hz), one line per curve.

    `magnitude_lines_db` / `phase_lines_deg` draw horizontal reference lines (0 dB, -180 deg
    for margins; -3 dB for bandwidth). Returns the Figure, saved to `out` first when given.
    """
    if not curves:
        raise PlotError("plot_bode needs at least one curve")
    fig, (ax_mag, ax_phase) = _new_figure(2, 2.8, width_in)
    for c in curves:
        style = dict(c.style)
        ax_mag.semilogx(c.freq_hz, c.magnitude_db, label=c.label, linewidth=1.0, **style)
        ax_phase.semilogx(c.freq_hz, c.phase_deg, label=c.label, linewidth=1.0, **style)
    for level in magnitude_lines_db:
        ax_mag.axhline(level, color="0.4", linewidth=0.6, linestyle=":")
    for level in phase_lines_deg:
        ax_phase.axhline(level, color="0.4", linewidth=0.6, linestyle=":")
    ax_mag.set_ylabel("magnitude (dB)")
    ax_phase.set_ylabel("phase (deg)")
    ax_phase.set_xlabel("frequency (Hz)")
    for ax in (ax_mag, ax_phase):
        ax.grid(True, which="both", linewidth=0.4, alpha=0.6)
    ax_mag.legend(loc="best", fontsize="x-small")
    if title:
        fig.suptitle(title)
    if out is not None:
        save_figure(fig, out)
    return fig
