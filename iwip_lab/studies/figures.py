"""Figures (PNG, matplotlib's Agg backend): the paper's Figures 3-6, 8 and 9, and sweep summaries.

Plotting only: every function receives finished arrays (:class:`Trace`) or outcomes and
draws them; nothing here computes a result that a table or a claim relies on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from iwip_lab.studies.sweep import RunOutcome

CONTROLLER_COLORS = {"smc": "tab:red", "stw": "tab:blue", "rise": "tab:green", "astw": "black", "lqr": "tab:purple"}


@dataclass
class Trace:
    """One run to draw: a legend label, a colour and named signals (SI units), all on ``t``."""

    label: str
    color: str
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


LABELS = {
    "theta1": r"$\theta_1$ (rad)",
    "theta1_dot": r"$\dot\theta_1$ (rad/s)",
    "theta2_dot": r"$\dot\theta_2$ (rad/s)",
    "tau": r"$\tau$ (N m)",
    "sigma": r"$\sigma$ (rad)",
    "sigma_dot": r"$\dot\sigma$ (rad/s)",
    "k1": r"$k_1$",
    "k2": r"$k_2$",
    "voltage": "voltage (V)",
}


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def _time_panel(
    ax: Axes,
    traces: Sequence[Trace],
    name: str,
    tag: str,
    window: tuple[float, float] | None,
    busiest_first: bool = False,
) -> None:
    """One signal of every trace against time; ``busiest_first`` draws the traces with the
    largest total variation first (underneath), so chattering ones do not hide the others."""
    cut = []
    for tr in traces:
        t = tr["t"]
        y = tr[name]
        if window is not None:
            sel = (t >= window[0]) & (t <= window[1])
            t, y = t[sel], y[sel]
        cut.append((tr, t, y))
    if busiest_first:
        cut.sort(key=lambda c: -float(np.nansum(np.abs(np.diff(c[2])))) if c[2].size > 1 else 0.0)
    for tr, t, y in cut:
        ax.plot(t, y, color=tr.color, lw=0.7 if busiest_first else 0.9, label=tr.label)
    ax.set_ylabel(LABELS.get(name, name))
    ax.set_xlabel("t (s)")
    ax.set_title(f"({tag})", loc="left", fontsize=9)
    ax.grid(True, lw=0.3, alpha=0.6)


def _phase_panel(ax: Axes, traces: Sequence[Trace], x: str, y: str, tag: str) -> None:
    for tr in traces:
        ax.plot(tr[x], tr[y], color=tr.color, lw=0.6, label=tr.label)
        ax.plot(tr[x][:1], tr[y][:1], "o", color=tr.color, ms=3)
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    ax.set_title(f"({tag}) phase diagram", loc="left", fontsize=9)
    ax.grid(True, lw=0.3, alpha=0.6)


def astw_states_figure(traces: Sequence[Trace], title: str, path: Path, dpi: int = 110) -> Path:
    """Figures 3-5: (a) theta1, (b) theta1_dot, (c) wheel speed, (d) torque, (e) sigma,
    (f) sliding diagram sigma vs sigma_dot, (g) k1, (h) k2, one colour per run."""
    fig = Figure(figsize=(11, 12), layout="constrained")
    axes = fig.subplots(4, 2)
    names = ["theta1", "theta1_dot", "theta2_dot", "tau", "sigma", None, "k1", "k2"]
    for i, (ax, name) in enumerate(zip(axes.flat, names, strict=True)):
        tag = "abcdefgh"[i]
        if name is None:
            _phase_panel(ax, traces, "sigma", "sigma_dot", tag)
            ax.set_title(f"({tag}) sliding diagram", loc="left", fontsize=9)
        else:
            _time_panel(ax, traces, name, tag, None)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


def disturbance_figure(
    traces: Sequence[Trace], title: str, path: Path, zoom: tuple[float, float], dpi: int = 110
) -> Path:
    """Figure 6: (a) theta1, (b) theta1_dot, (c) wheel speed, (d) torque, (e) sigma; left the
    whole run, right zoomed on ``zoom`` = (t0, t1) s."""
    fig = Figure(figsize=(11, 12), layout="constrained")
    axes = fig.subplots(5, 2)
    for i, name in enumerate(["theta1", "theta1_dot", "theta2_dot", "tau", "sigma"]):
        tag = "abcde"[i]
        _time_panel(axes[i, 0], traces, name, tag, None)
        _time_panel(axes[i, 1], traces, name, f"{tag}, zoom", zoom)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


def experiment1_figure(
    traces: Sequence[Trace], title: str, path: Path, voltage_zoom: tuple[float, float], dpi: int = 110
) -> Path:
    """Figure 8: (a) theta1, (b) control input, (c) theta1_dot, (d) phase diagram theta1 vs
    theta1_dot, (e) wheel speed, (f) voltage zoomed on ``voltage_zoom`` s (the paper's zoom)."""
    fig = Figure(figsize=(11, 10), layout="constrained")
    axes = fig.subplots(3, 2)
    _time_panel(axes[0, 0], traces, "theta1", "a", None, busiest_first=True)
    _time_panel(axes[0, 1], traces, "tau", "b", None, busiest_first=True)
    _time_panel(axes[1, 0], traces, "theta1_dot", "c", None, busiest_first=True)
    _phase_panel(axes[1, 1], traces, "theta1", "theta1_dot", "d")
    _time_panel(axes[2, 0], traces, "theta2_dot", "e", None, busiest_first=True)
    tag = f"f, zoom on [{voltage_zoom[0]:g}, {voltage_zoom[1]:g}] s"
    _time_panel(axes[2, 1], traces, "voltage", tag, voltage_zoom, busiest_first=True)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


def experiment2_figure(
    traces: Sequence[Trace], title: str, path: Path, window: tuple[float, float], dpi: int = 110
) -> Path:
    """Figure 9: (a) theta1, (b) wheel speed, (c) theta1_dot, (d) control input, on ``window`` s."""
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, name, tag in zip(axes.flat, ["theta1", "theta2_dot", "theta1_dot", "tau"], "abcd", strict=True):
        _time_panel(ax, traces, name, tag, window, busiest_first=True)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


def gains_figure(rows: Sequence[tuple[str, Sequence[Trace]]], title: str, path: Path, dpi: int = 110) -> Path:
    """Adapted gains k1 and k2 of each trace, one row of two panels per (row title, traces)."""
    fig = Figure(figsize=(11, 3.2 * len(rows)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(rows), 2))
    for i, (row_title, traces) in enumerate(rows):
        for j, name in enumerate(("k1", "k2")):
            _time_panel(axes[i, j], traces, name, f"{row_title}: {name}", None)
        axes[i, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


def region_figure(
    q1: np.ndarray, q2: np.ndarray, grids: dict[str, np.ndarray], title: str, path: Path, dpi: int = 100
) -> Path:
    """Converged (filled) and failed (cross) initial angles (q1(0), q2(0)) in rad, one panel per grid."""
    fig = Figure(figsize=(4.6 * len(grids), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(grids)))
    a, b = np.meshgrid(q1, q2, indexing="ij")
    for ax, (label, grid) in zip(axes, grids.items(), strict=True):
        ax.scatter(a[grid], b[grid], c="tab:green", s=22, label="converged")
        ax.scatter(a[~grid], b[~grid], c="tab:red", marker="x", s=22, label="did not")
        ax.set_xlabel("q1(0) (rad)")
        ax.set_ylabel("q2(0) (rad)")
        ax.set_title(label, fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=11)
    return _save(fig, path, dpi)


# ---------------------------------------------------------------------- sweeps


def sweep_summary(outcomes: Sequence[RunOutcome], value_keys: Sequence[str], out: Path, dpi: int = 100) -> list[Path]:
    """``success_rate.png``, ``ise_distribution.png`` and, per varied key (4 at most),
    ``ise_vs_<key>.png``; returns the paths."""
    controllers = list(dict.fromkeys(o.controller for o in outcomes))
    colors = [CONTROLLER_COLORS.get(c, f"C{i}") for i, c in enumerate(controllers)]
    paths: list[Path] = []

    fig = Figure(figsize=(1.6 + 1.2 * len(controllers), 3.6), layout="constrained")
    ax = fig.subplots()
    rates = []
    for c in controllers:
        mine = [o for o in outcomes if o.controller == c]
        rates.append(100.0 * sum(o.stable for o in mine) / len(mine))
        ax.text(len(rates) - 1, rates[-1] + 2, f"{sum(o.stable for o in mine)}/{len(mine)}", ha="center", fontsize=8)
    ax.bar(range(len(controllers)), rates, color=colors)
    ax.set_xticks(range(len(controllers)), controllers)
    ax.set_ylim(0, 110)
    ax.set_ylabel("success rate (%)")
    ax.set_title("not diverged and |theta1| < 0.05 rad over the last 2 s", fontsize=8)
    paths.append(_save(fig, out / "success_rate.png", dpi))

    fig = Figure(figsize=(1.6 + 1.2 * len(controllers), 3.6), layout="constrained")
    ax = fig.subplots()
    rng = np.random.default_rng(0)  # jitter only
    data = [np.array([_num(o.metrics.get("ise")) for o in outcomes if o.controller == c]) for c in controllers]
    positive = [d[np.isfinite(d) & (d > 0)] for d in data]
    if any(p.size for p in positive):
        ax.boxplot([p if p.size else [math.nan] for p in positive], positions=range(len(controllers)), widths=0.5)
    for i, c in enumerate(controllers):
        mine = [o for o in outcomes if o.controller == c]
        ise = np.array([_num(o.metrics.get("ise")) for o in mine])
        ok = np.array([o.stable for o in mine])
        x = i + rng.uniform(-0.15, 0.15, size=len(mine))
        ax.plot(x[ok], ise[ok], ".", color=colors[i], ms=4)
        ax.plot(x[~ok], ise[~ok], "x", color="tab:red", ms=5)
    ax.set_xticks(range(len(controllers)), controllers)
    if any(p.size for p in positive):
        ax.set_yscale("log")
    ax.set_ylabel(r"ISE (rad$^2$ s)")
    ax.set_title("ISE per run (x: not successful)", fontsize=8)
    paths.append(_save(fig, out / "ise_distribution.png", dpi))

    for key in list(value_keys)[:4]:
        if not all(isinstance(o.values.get(key), int | float) for o in outcomes):
            continue
        fig = Figure(figsize=(6, 3.8), layout="constrained")
        ax = fig.subplots()
        for i, c in enumerate(controllers):
            mine = sorted((o for o in outcomes if o.controller == c), key=lambda o: float(o.values[key]))
            xs = np.array([float(o.values[key]) for o in mine])
            ys = np.array([_num(o.metrics.get("ise")) for o in mine])
            ok = np.array([o.stable for o in mine])
            style = "-o" if len(set(xs.tolist())) == len(xs) and len(value_keys) == 1 else "o"
            ax.plot(xs, ys, style, color=colors[i], ms=3, lw=0.8, label=c)
            ax.plot(xs[~ok], ys[~ok], "x", color="tab:red", ms=6)
        if np.all(np.array([_num(o.metrics.get("ise")) for o in outcomes]) > 0):
            ax.set_yscale("log")
        ax.set_xlabel(key)
        ax.set_ylabel(r"ISE (rad$^2$ s)")
        ax.legend(fontsize=8)
        ax.set_title("ISE per run (x: not successful)", fontsize=8)
        paths.append(_save(fig, out / f"ise_vs_{key}.png", dpi))
    return paths


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)
