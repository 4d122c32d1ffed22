"""PNG figures (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gcs.planning.plan import Plan  # noqa: E402


def save(figure, path: str | Path) -> None:
    figure.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(figure)


def plot_plan(start: np.ndarray, plan: Plan, path: str | Path) -> None:
    """Start points, every phase's goals and the assignment lines from start to final goal."""
    figure, axes = plt.subplots(figsize=(7, 7))
    final = plan.phases[-1].goals
    for a, b in zip(start, final, strict=True):
        axes.plot([a[0], b[0]], [a[1], b[1]], color="0.7", lw=0.8, zorder=1)
    axes.scatter(start[:, 0], start[:, 1], s=18, label="start", zorder=2)
    for phase in plan.phases:
        axes.scatter(phase.goals[:, 0], phase.goals[:, 1], s=30, marker="x", label=phase.name)
    arrangement = plan.arrangement
    if arrangement.leader is not None:
        lead = start[arrangement.leader]
        axes.scatter([lead[0]], [lead[1]], s=120, facecolors="none", edgecolors="red")
        axes.annotate("leader", lead, textcoords="offset points", xytext=(6, 6), color="red")
    for i, (x, y) in enumerate(start):
        axes.annotate(str(i), (x, y), textcoords="offset points", xytext=(3, -9), fontsize=7)
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_title(
        f"{plan.formation.name}, {plan.mode} mode: estimated cost {plan.estimated_cost:.6g}"
    )
    axes.legend(loc="best", fontsize=8)
    save(figure, path)


def plot_runs(start: np.ndarray, runs, path: str | Path) -> None:
    """Trajectories of every vehicle, coloured by phase, with each phase's final goals."""
    figure, axes = plt.subplots(figsize=(7, 7))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    axes.scatter(start[:, 0], start[:, 1], s=14, color="black", label="start", zorder=3)
    for k, run in enumerate(runs):
        colour = colours[k % len(colours)]
        paths = run.trajectory
        for vehicle in range(paths.shape[1]):
            axes.plot(paths[:, vehicle, 0], paths[:, vehicle, 1], color=colour, lw=0.7)
        goals = run.final_goals
        axes.scatter(goals[:, 0], goals[:, 1], marker="x", s=30, color=colour, label=run.phase.name)
    axes.set_aspect("equal")
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_title("trajectories (x: goals reached at the end of each phase)")
    axes.legend(loc="best", fontsize=8)
    save(figure, path)
