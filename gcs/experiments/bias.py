"""Fig 12 a, b, c: formation bias against n, sigma and b (section VIII.C), with both bounds.

Every trial forms the circle around the system center (the centroid, Theorem 2) from a random
start. Trial t uses the same start and noise seed at every point of a sweep (common random
numbers), so the differences between points are the parameter's, not the draws'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.evaluation import bounds
from gcs.evaluation.report import SimParams
from gcs.experiments.grid import Setting
from gcs.experiments.output import Table, markdown_table, number, yes_no
from gcs.experiments.running import Config, TrialRunner
from gcs.experiments.sweep import fly
from gcs.planning import formations
from gcs.planning.modes import Mode
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

RADIUS, L0, BEARING_SIGMA = 200.0, 120.0, 0.05
# Every robot is within a few metres of its goal by slot 250 (the rule closes in one ring width,
# 1 m, a slot inside R_m); after that the bias is stationary. Runs whose stopping test never
# holds for all 15 at once (small n) end here.
MAX_SLOTS = 500
FULL_TRIALS, QUICK_TRIALS = 20, 4


@dataclass(frozen=True)
class Point:
    """One setting: n measurements, range noise sigma, n_r rings (b = log2 n_r)."""

    n: int
    sigma: float
    rings: int

    @property
    def bits(self) -> float:
        return math.log2(self.rings)

    @property
    def noise(self) -> float:
        """Standard deviation of the averaged range, sigma / sqrt(n)."""
        return self.sigma / math.sqrt(self.n)

    @property
    def ring_width(self) -> float:
        return RADIUS / self.rings


@dataclass(frozen=True)
class Sweep:
    """key a/b/c; variable: "n", "sigma" or "b"; regressor: the fit's x, "noise" or "ring_width"."""

    key: str
    variable: str
    regressor: str
    points: tuple[Point, ...]

    def value(self, point: Point) -> float:
        return {"n": point.n, "sigma": point.sigma, "b": point.bits}[self.variable]

    def regressor_of(self, value: np.ndarray) -> np.ndarray:
        """The fit's x as a function of the swept value (for drawing the fitted curve)."""
        base = self.points[0]
        if self.variable == "n":
            return base.sigma / np.sqrt(value)
        if self.variable == "sigma":
            return value / math.sqrt(base.n)
        return RADIUS * np.exp2(-value)

    def bounds_of(self, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """theorem1 and corrected_bound along the swept value (the others fixed)."""
        base = self.points[0]
        n, sigma, bits = base.n, base.sigma, base.bits
        if self.variable == "n":
            n = value
        elif self.variable == "sigma":
            sigma = value
        else:
            bits = value
        return bounds.theorem1(n, sigma, bits, L0), bounds.corrected_bound(n, sigma, bits, L0)


def sweeps(quick: bool) -> tuple[Sweep, ...]:
    """The paper's three sweeps; quick: their ends and a middle point."""
    ns = (1, 20, 60) if quick else tuple(range(1, 61))
    sigmas = (0.1, 0.7, 1.3) if quick else tuple(round(0.1 * k, 1) for k in range(1, 14))
    rings = (50, 100, 200) if quick else tuple(range(50, 201, 10))
    return (
        Sweep("a", "n", "noise", tuple(Point(n, 2.0, 200) for n in ns)),
        Sweep("b", "sigma", "noise", tuple(Point(10, s, 200) for s in sigmas)),
        Sweep("c", "b", "ring_width", tuple(Point(10, 0.01, r) for r in rings)),
    )


@dataclass(frozen=True)
class TrialResult:
    formation_bias: float
    max_error: float
    reached: bool
    slots: int


def setting(point: Point, latch: bool) -> Setting:
    """What the trials at one point fly: the circle around the centroid, with this rule."""
    rule = RuleParams(
        radius=RADIUS,
        rings=point.rings,
        measurements=point.n,
        sigma=point.sigma,
        bearing_sigma=BEARING_SIGMA,
        l0=L0,
        latch=latch,
    )
    circle = formations.circle(paper.VEHICLES, paper.AREA)
    return Setting(circle, paper.VEHICLES, Mode.CENTER, SimParams(rule, max_slots=MAX_SLOTS))


def trial(task: tuple[Setting, int, int]) -> TrialResult:
    """Worker: one trial at one point, flown as a sweep's; task = (setting, seed, trial)."""
    (run,) = fly(*task)
    error = np.linalg.norm(run.trajectory[-1] - run.final_goals, axis=1)
    return TrialResult(
        run.report.formation_bias, float(error.max()), run.report.reached, run.report.slots
    )


@dataclass(frozen=True)
class Fit:
    """Least squares bias = intercept + slope * x over all trials of a sweep."""

    intercept: float
    slope: float
    rms: float  # of the point means about the fitted line

    def __call__(self, x):
        return self.intercept + self.slope * np.asarray(x)


@dataclass(frozen=True)
class PointResult:
    point: Point
    trials: tuple[TrialResult, ...]
    theorem1: float
    corrected: float

    @property
    def biases(self) -> np.ndarray:
        return np.array([t.formation_bias for t in self.trials])

    @property
    def mean(self) -> float:
        return float(self.biases.mean())

    @property
    def standard_error(self) -> float:
        b = self.biases
        return float(b.std(ddof=1) / math.sqrt(len(b))) if len(b) > 1 else 0.0

    @property
    def reached(self) -> int:
        return sum(t.reached for t in self.trials)


@dataclass(frozen=True)
class SweepResult:
    sweep: Sweep
    points: tuple[PointResult, ...]
    fit: Fit

    def regressor(self, p: PointResult) -> float:
        return getattr(p.point, self.sweep.regressor)


@dataclass(frozen=True)
class Bias:
    seed: int
    trials: int
    latch: bool
    sweeps: tuple[SweepResult, ...]


def fit(points: tuple[PointResult, ...], regressor: str) -> Fit:
    x = np.concatenate([np.full(len(p.trials), getattr(p.point, regressor)) for p in points])
    y = np.concatenate([p.biases for p in points])
    (intercept, slope), *_ = np.linalg.lstsq(np.column_stack([np.ones_like(x), x]), y)
    residual = [p.mean - intercept - slope * getattr(p.point, regressor) for p in points]
    return Fit(float(intercept), float(slope), float(np.sqrt(np.mean(np.square(residual)))))


def sweep_result(sweep: Sweep, trials: list[TrialResult]) -> SweepResult:
    per_point = len(trials) // len(sweep.points)
    points = tuple(
        PointResult(
            point,
            tuple(trials[k * per_point : (k + 1) * per_point]),
            float(bounds.theorem1(point.n, point.sigma, point.bits, L0)),
            float(bounds.corrected_bound(point.n, point.sigma, point.bits, L0)),
        )
        for k, point in enumerate(sweep.points)
    )
    return SweepResult(sweep, points, fit(points, sweep.regressor))


def compute(config: Config, runner: TrialRunner) -> Bias:
    trials = config.trials_or(FULL_TRIALS, QUICK_TRIALS)
    results = []
    for sweep in sweeps(config.quick):
        latch = not config.resense
        tasks = [(setting(p, latch), config.seed, t) for p in sweep.points for t in range(trials)]
        results.append(sweep_result(sweep, runner.map(trial, tasks, f"bias {sweep.key}")))
    return Bias(config.seed, trials, not config.resense, tuple(results))


def figure_files(result: Bias) -> list[str]:
    return [f"fig12{s.sweep.key}_bias_vs_{s.sweep.variable}.png" for s in result.sweeps] + [
        "fig12_bias_vs_noise.png"
    ]


def tables(result: Bias) -> dict[str, Table]:
    trial_rows, point_rows = [], []
    for s in result.sweeps:
        for p in s.points:
            setting = (s.sweep.key, p.point.n, p.point.sigma, p.point.rings, p.point.bits)
            for t, r in enumerate(p.trials):
                trial_rows.append(setting + (t, r.formation_bias, r.max_error, r.reached, r.slots))
            point_rows.append(
                setting
                + (
                    p.point.noise,
                    p.point.ring_width,
                    len(p.trials),
                    p.mean,
                    p.standard_error,
                    p.reached,
                    s.fit(s.regressor(p)),
                )
                + (p.theorem1, p.theorem1 < p.mean, p.corrected, p.corrected < p.mean)
            )
    setting = ("sweep", "n", "sigma", "rings", "b")
    trial_header = setting + ("trial", "formation_bias", "max_error", "reached", "slots")
    point_header = setting + (
        "noise",
        "ring_width",
        "trials",
        "bias_mean",
        "bias_se",
        "reached",
        "fit",
    )
    point_header += ("theorem1", "theorem1_below", "corrected", "corrected_below")
    fits = tuple(
        (s.sweep.key, s.sweep.regressor, s.fit.intercept, s.fit.slope, s.fit.rms)
        for s in result.sweeps
    )
    return {
        "trials": Table(trial_header, tuple(trial_rows)),
        "points": Table(point_header, tuple(point_rows)),
        "fits": Table(("sweep", "x", "intercept", "slope", "rms"), fits),
    }


TITLES = {
    "a": "against the number of measurements n (sigma = 2, n_r = 200)",
    "b": "against the range noise sigma (n = 10, n_r = 200)",
    "c": "against the quantisation b = log2 n_r (n = 10, sigma = 0.01)",
}
X_NAMES = {"noise": "sigma/sqrt(n)", "ring_width": "R/n_r"}


def trend(s: SweepResult) -> str:
    """The fitted slope and the ends of the sweep, in words."""
    first, last = s.points[0], s.points[-1]
    direction = "falls" if last.mean < first.mean else "rises"
    variable = s.sweep.variable
    return (
        f"Fit: bias = {s.fit.intercept:.3f} + {s.fit.slope:.3f} * {X_NAMES[s.sweep.regressor]} "
        f"(rms of the point means about it {s.fit.rms:.3f}). From {variable} = "
        f"{s.sweep.value(first.point):g} to {s.sweep.value(last.point):g} the measured bias "
        f"{direction} from {first.mean:.3f} to {last.mean:.3f}."
    )


def _point_table(s: SweepResult) -> str:
    rows = [
        (s.sweep.value(p.point), p.mean, p.standard_error, f"{p.reached}/{len(p.trials)}")
        + (s.fit(s.regressor(p)), p.theorem1, p.theorem1 < p.mean, p.corrected)
        + (p.corrected < p.mean,)
        for p in s.points
    ]
    return markdown_table(
        (s.sweep.variable, "bias", "s.e.", "reached", "fit", "theorem1", "below")
        + ("corrected", "below"),
        rows,
        [lambda v: f"{v:g}", number, number, str, number, number, yes_no, number, yes_no],
    )


def _counts(s: SweepResult) -> str:
    published = sum(p.theorem1 < p.mean for p in s.points)
    corrected = sum(p.corrected < p.mean for p in s.points)
    total = len(s.points)
    return (
        f"Below the measured bias: theorem1 at {published}/{total} points, "
        f"corrected_bound at {corrected}/{total}."
    )


def summary(result: Bias) -> str:
    sections = "\n\n".join(
        f"## ({s.sweep.key}) Bias {TITLES[s.sweep.key]}\n\n{trend(s)} {_counts(s)}\n\n"
        + _point_table(s)
        for s in result.sweeps
    )
    figures = "\n".join(f"- `{name}`" for name in figure_files(result))
    rule = (
        "the paper's stop rule taken literally (eq 12: a robot that senses itself in the "
        "innermost ring stops for good, `latch`)"
        if result.latch
        else "the project's default stop rule (a robot keeps sensing and steps back in when a "
        "later estimate puts it outside the innermost ring)"
    )
    robots = f"{paper.VEHICLES} robots form the circle (S = {paper.AREA:g})"
    return f"""# Formation bias (paper Fig 12)

{result.trials} trials per point (seed {result.seed}): {robots}
around the system center from a random start; R = 200, bearing noise 0.05, l0 = 120 for the
bounds; the simulator's other settings at their defaults (U_max 5, 32 sectors, safety 5 m);
stop rule: {rule}. The
bias is eq 14 (`formation_bias`) when the formation counts as reached (every robot in its
innermost ring for 3 slots), or after {MAX_SLOTS} slots if that never happens ("reached" counts
the trials where it did). theorem1 is eq 24 as published, corrected the errata-corrected bound
(docs/bounds.md); "below" means the bound is below the mean measured bias.

The fit is linear least squares over all trials, bias = a + c x, in the scale the swept
parameter acts through: x = sigma/sqrt(n), the standard deviation of the averaged range, for
(a) and (b); x = R/n_r, the ring width, for (c).

{sections}

## Figures

`fig12_bias_vs_noise.png` puts sweeps (a) and (b) on one axis, the standard deviation of the
averaged range sigma/sqrt(n) (their rings are both 1 m wide).

{figures}
"""
