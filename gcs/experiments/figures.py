"""The experiments' PNG figures (matplotlib, headless). Only the command imports this module,
so trial workers never load matplotlib."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs.evaluation.report import REPORT_NAMES  # noqa: E402
from gcs.experiments import bias, cost_comparison, illustration, sweep  # noqa: E402
from gcs.output.plots import save  # noqa: E402

STRATEGY_STYLE = {"hungarian": ("C0", "o"), "fixed": ("C3", "s"), "random": ("C2", "^")}


def _limits(points: np.ndarray, margin: float = 0.06) -> tuple[tuple, tuple]:
    low, high = points.min(axis=0), points.max(axis=0)
    pad = margin * float((high - low).max())
    return (low[0] - pad, high[0] + pad), (low[1] - pad, high[1] + pad)


def draw_conversion(conversion: illustration.Conversion, path: Path) -> None:
    """2 x 2 snapshots: robots, their paths so far, and the final goals."""
    trajectory = conversion.trajectory
    goals = conversion.runs[-1].final_goals
    xlim, ylim = _limits(np.vstack([trajectory.reshape(-1, 2), goals]))
    aspect = (ylim[1] - ylim[0]) / (xlim[1] - xlim[0])
    figure, axes = plt.subplots(2, 2, figsize=(10, min(10.0, 10 * aspect + 1.2)))
    leader = conversion.runs[-1].phase.arrangement.leader
    for k, (ax, slot) in enumerate(zip(axes.flat, conversion.snapshot_slots(), strict=True)):
        for robot in range(trajectory.shape[1]):
            ax.plot(*trajectory[: slot + 1, robot].T, color="0.75", lw=0.7, zorder=1)
        ax.scatter(*goals.T, marker="x", s=40, color="C1", label="final goals", zorder=2)
        ax.scatter(*trajectory[slot].T, s=22, color="C0", label="robots", zorder=3)
        if leader is not None:
            ax.scatter(*trajectory[slot, leader], s=140, facecolors="none", edgecolors="red")
        if conversion.step.center is not None:
            ax.scatter(*conversion.step.center, marker="+", s=120, color="k", label="given center")
        ax.set_xlim(xlim)
        ax.set_ylim(ylim)
        ax.set_aspect("equal")
        ax.set_title(f"({'abcd'[k]}) slot {slot}", fontsize=10)
        ax.tick_params(labelsize=8)
    axes[0, 0].legend(loc="best", fontsize=8)
    figure.suptitle(
        f"{conversion.figure}: {conversion.label}\nestimated {conversion.estimated_phases:.6g}, "
        f"practical {conversion.practical_phases:.6g} (paper {conversion.paper[0]:.6g} / "
        f"{conversion.paper[1]:.6g})",
        fontsize=11,
    )
    save(figure, path)


def draw_illustration(result: illustration.Illustration, directory: Path) -> list[Path]:
    paths = [directory / name for name in illustration.figure_files(result)]
    for conversion, path in zip(result.conversions, paths, strict=True):
        draw_conversion(conversion, path)
    return paths


def draw_costs(result: cost_comparison.CostComparison, case: str, path: Path) -> None:
    """Per-trial estimated and practical cost of the three strategies, log scale."""
    figure, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for ax, kind, title in zip(
        axes, ("estimated_cost", "practical_cost"), ("estimated", "practical"), strict=True
    ):
        for strategy, (colour, marker) in STRATEGY_STYLE.items():
            rows = [r for r in result.rows if r.case == case and r.strategy == strategy]
            values = [getattr(r.report, kind) for r in rows]
            ax.plot([r.trial for r in rows], values, color=colour, marker=marker, ms=3, lw=0.6)
            ax.lines[-1].set_label(f"{strategy} (mean {np.mean(values):.3g})")
        ax.set_yscale("log")
        ax.set_ylabel(f"{title} cost (m^2)")
        ax.legend(loc="lower left", bbox_to_anchor=(0, 1), ncol=3, fontsize=8, frameon=False)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("trial")
    figure.suptitle(f"moving cost per trial: {case} ({result.trials} trials)")
    save(figure, path)


def draw_cost_comparison(result: cost_comparison.CostComparison, directory: Path) -> list[Path]:
    paths = []
    for case, name in cost_comparison.FIGURES.items():
        draw_costs(result, case, directory / name)
        paths.append(directory / name)
    return paths


def draw_sweep(s: bias.SweepResult, path: Path) -> None:
    """Trials, point means, the fit, and both bounds against the swept parameter."""
    figure, ax = plt.subplots(figsize=(8, 5.5))
    values = np.array([s.sweep.value(p.point) for p in s.points])
    for value, p in zip(values, s.points, strict=True):
        ax.scatter(np.full(len(p.trials), value), p.biases, s=6, color="0.7", zorder=1)
    means = [p.mean for p in s.points]
    ax.plot(values, means, "o-", color="C3", ms=4, label="measured (mean of trials)", zorder=3)
    dense = np.linspace(values.min(), values.max(), 300)
    ax.plot(dense, s.fit(s.sweep.regressor_of(dense)), color="k", label="least-squares fit")
    published, corrected = s.sweep.bounds_of(dense)
    ax.plot(dense, published, color="C0", label="theorem1 (eq 24 as published)")
    ax.plot(dense, corrected, "--", color="C2", label="corrected bound")
    ax.set_xlabel(
        {"n": "measurements n", "sigma": "range noise sigma", "b": "b (bits)"}[s.sweep.variable]
    )
    ax.set_ylabel("formation bias (m)")
    ax.set_title(f"Fig 12{s.sweep.key}: formation bias {bias.TITLES[s.sweep.key]}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    save(figure, path)


def draw_noise(result: bias.Bias, path: Path) -> None:
    """Sweeps a and b together against sigma/sqrt(n): one curve of the averaged range noise."""
    figure, ax = plt.subplots(figsize=(8, 5.5))
    for s, colour in zip(result.sweeps[:2], ("C3", "C4"), strict=True):
        noise = [p.point.noise for p in s.points]
        ax.plot(noise, [p.mean for p in s.points], "o", color=colour, ms=4)
        ax.lines[-1].set_label(f"({s.sweep.key}) {bias.TITLES[s.sweep.key]}")
    ax.set_xscale("log")
    ax.set_xlabel("standard deviation of the averaged range, sigma/sqrt(n) (m); ring width 1 m")
    ax.set_ylabel("formation bias (m)")
    ax.set_title("formation bias against the range noise the rule sees")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(figure, path)


def draw_bias(result: bias.Bias, directory: Path) -> list[Path]:
    paths = [directory / name for name in bias.figure_files(result)]
    for s, path in zip(result.sweeps, paths, strict=False):
        draw_sweep(s, path)
    draw_noise(result, paths[-1])
    return paths


def _lines(result: sweep.SweepResult, k: int) -> dict[str, list[sweep.PointResult]]:
    """The points along axis k, grouped by the values of the other axes (a line each)."""
    others = [a for i, a in enumerate(result.grid.axes) if i != k]
    lines: dict[str, list[sweep.PointResult]] = {}
    for p in result.points:
        rest = [v for i, v in enumerate(p.point.values) if i != k]
        label = ", ".join(f"{a.name}={v}" for a, v in zip(others, rest, strict=True))
        lines.setdefault(label, []).append(p)
    return lines


def draw_parameter(result: sweep.SweepResult, k: int, path: Path) -> None:
    """Every figure's mean and standard deviation over the trials against the option of axis k,
    a line per combination of the other options; the bounds with the formation bias."""
    axis = result.grid.axes[k]
    names = REPORT_NAMES
    rows = (len(names) + 1) // 2
    figure, panels = plt.subplots(rows, 2, figsize=(11, 2.6 * rows), layout="constrained")
    position = {v: v if axis.numeric else i for i, v in enumerate(axis.values)}
    for colour, (label, points) in enumerate(_lines(result, k).items()):
        x = [position[p.point.values[k]] for p in points]
        style = {"color": f"C{colour % 10}", "label": label or None}
        for ax, name in zip(panels.flat, names, strict=False):
            mean, deviation = np.array([p.spread(name) for p in points]).T
            ax.errorbar(x, mean, yerr=deviation, fmt="o-", ms=3, lw=1, capsize=2, **style)
        bias = panels.flat[names.index("formation_bias")]
        bias.plot(x, [p.theorem1 for p in points], "--", lw=0.8, color=style["color"])
        bias.plot(x, [p.corrected for p in points], ":", lw=0.8, color=style["color"])
    for ax, name in zip(panels.flat, names, strict=False):
        ax.set_ylabel(name.replace("_", " "), fontsize=9)
        ax.set_xlabel(axis.name, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        if not axis.numeric:
            ax.set_xticks(range(len(axis.values)), [str(v) for v in axis.values])
    handles, labels = panels.flat[0].get_legend_handles_labels()
    for ax in panels.flat[len(names) :]:
        ax.axis("off")
        if labels:
            ax.legend(handles, labels, loc="center", fontsize=8, frameon=False)
            labels = []
    if labels:
        figure.legend(handles, labels, loc="outside lower center", fontsize=8, frameon=False)
    figure.suptitle(
        f"sweep: mean and standard deviation of {result.trials} trials against {axis.name}; "
        "with the formation bias,\ntheorem1 (eq 24 as published) dashed, the corrected bound "
        "dotted",
        fontsize=10,
    )
    save(figure, path)


def draw_sweep_grid(result: sweep.SweepResult, directory: Path) -> list[Path]:
    paths = [directory / name for name in sweep.figure_files(result)]
    varied = [k for k, axis in enumerate(result.grid.axes) if axis in result.grid.varied]
    for k, path in zip(varied, paths, strict=True):
        draw_parameter(result, k, path)
    return paths


DRAW = {
    "illustration": draw_illustration,
    "cost-comparison": draw_cost_comparison,
    "bias": draw_bias,
    "sweep": draw_sweep_grid,
}
