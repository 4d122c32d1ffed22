"""The paper's experiments (section VIII): one module each, computing data with pure functions.

Every experiment module has `compute(config, runner)`, `tables(result)` (CSV data) and
`summary(result)` (Markdown); `figures.DRAW[name]` draws its PNGs; the `formation experiment`
command writes them all.
"""

from gcs.experiments import bias, cost_comparison, illustration

EXPERIMENTS = {"illustration": illustration, "cost-comparison": cost_comparison, "bias": bias}
