"""Stage ``montecarlo``: robustness over uncertain plants and noise (issue 11).

Runs every controller of :func:`verify.study.montecarlo.montecarlo_controllers` on
``montecarlo.n_samples`` samples of the ``[montecarlo]`` uncertainty set
(serially, on a local Dask cluster or on a remote one: :mod:`verify.study.montecarlo`),
then searches the uncertainty box beyond the samples (:mod:`verify.study.worstcase`).

Outputs
-------
tables/montecarlo.csv
    One row per run (sample, controller), in that order: the drawn parameters,
    the noise seed, diverged, t_diverged [s] and the metrics over the recorded
    samples (e = theta_d - theta [rad], torque [N m], tip deflection [m]).
tables/montecarlo_summary.csv
    Per controller: runs, diverged runs, the divergence probability with its
    two-sided 95 % Clopper-Pearson interval and the one-sided 95 % upper bound.
tables/montecarlo_quantiles.csv
    Quantiles of each metric over the runs that did not diverge.
tables/montecarlo_worst_runs.csv
    The ``montecarlo.worst_runs`` worst runs per controller: diverged first
    (earliest first), then by max |e|.
tables/montecarlo_worstcase.csv
    Per controller and uncertain direction (and the joint box): the verdict of
    the worst-case search of the linearised loop's spectral abscissa.
figures/montecarlo_ecdf.png, figures/montecarlo_failures.png
"""

from __future__ import annotations

import textwrap

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker as mticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import registry  # noqa: E402
from design.params import Study  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, MIN_FONT_PT, legible  # noqa: E402
from verify.study.montecarlo import (  # noqa: E402
    METRICS,
    cached_controllers,
    clopper_pearson,
    designs_key,
    run_montecarlo,
    upper_bound,
)
from verify.study.worstcase import box_of, worstcase_table  # noqa: E402

CONFIDENCE = 0.95
QUANTILES = (0.05, 0.5, 0.95, 0.99)


def summary_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Divergence counts and Clopper-Pearson bounds per controller (in the runs' order)."""
    rows = []
    for label in runs.controller.unique():
        g = runs[runs.controller == label]
        n, k = len(g), int(g.diverged.sum())
        lo, hi = clopper_pearson(k, n, CONFIDENCE)
        rows.append({"controller": label, "n_runs": n, "n_diverged": k, "p_diverged": k / n,
                     "ci95_low": lo, "ci95_high": hi, "upper95_one_sided": upper_bound(k, n, CONFIDENCE),
                     "median_t_diverged_s": float(g.t_diverged.median()) if k else float("nan")})
    return pd.DataFrame(rows)


def quantile_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Quantiles (and max) of every metric over the runs that did not diverge."""
    rows = []
    for label in runs.controller.unique():
        g = runs[(runs.controller == label) & ~runs.diverged]
        for m in METRICS:
            v = g[m].to_numpy()
            row = {"controller": label, "metric": m, "n": int(v.size)}
            for q in QUANTILES:
                row[f"q{round(100 * q):02d}"] = float(np.quantile(v, q)) if v.size else float("nan")
            row["max"] = float(v.max()) if v.size else float("nan")
            rows.append(row)
    return pd.DataFrame(rows)


def worst_runs(runs: pd.DataFrame, k: int) -> pd.DataFrame:
    """The ``k`` worst runs per controller: diverged first (earliest first), then largest max |e|."""
    out = []
    for label in runs.controller.unique():
        g = runs[runs.controller == label].copy()
        g["_div_t"] = np.where(g.diverged, g.t_diverged, np.inf)
        g = g.sort_values(["_div_t", "max_abs_error", "sample"], ascending=[True, False, True], kind="stable")
        g = g.head(k).drop(columns="_div_t")
        g.insert(1, "rank", np.arange(1, len(g) + 1))
        out.append(g)
    return pd.concat(out, ignore_index=True)


def _params(study: Study) -> list[str]:
    return [u.name for u in study.montecarlo.uncertain]


@legible
def figure_ecdf(runs: pd.DataFrame):
    """ECDF of mean |e| per controller; a diverged run counts as +inf (the curve stops below 1)."""
    fig, axs = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 5.4), sharey=True, layout="constrained")
    for ax, metric, xl in ((axs[0], "mean_abs_error", "mean |e| [rad]"),
                           (axs[1], "max_abs_error", "max |e| [rad]")):
        for label in runs.controller.unique():
            g = runs[runs.controller == label]
            v = np.sort(g.loc[~g.diverged, metric].to_numpy())
            if v.size:
                y = np.arange(1, v.size + 1) / len(g)
                ax.step(v, y, where="post",
                        label=f"{registry.display(label)} ({int(g.diverged.sum())} of {len(g)} diverged)")
        ax.set_xscale("log")
        # labels at 1, 2, 5 per decade only: matplotlib's default labels every minor tick of a short
        # log axis, and those run into each other
        ax.xaxis.set_major_locator(mticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(mticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(mticker.NullFormatter())
        ax.set_xlabel(xl)
        ax.set_ylim(0, 1.02)
    axs[0].set_ylabel("fraction of runs [-]")
    # under the panels: inside, the entries cover the curves they name
    fig.legend(*axs[0].get_legend_handles_labels(), loc="outside lower center", ncol=2, frameon=False)
    fig.suptitle("Monte Carlo: ECDF of the tracking error (diverged runs never reach the curve)")
    return fig


@legible
def figure_failures(runs: pd.DataFrame, study: Study):
    """Where runs diverge: alpha against EI and against the tip mass, per controller."""
    labels = list(runs.controller.unique())
    pairs = [("alpha", "EI"), ("alpha", "m")]
    fig, axs = plt.subplots(len(pairs), len(labels), figsize=(FIGURE_WIDTH_IN, 3.0 * len(pairs) + 0.6),
                            squeeze=False, sharex=True, sharey="row")
    have = set(_params(study))
    units = {"alpha": "α [s/rad]", "EI": "EI [N m²]", "m": "tip mass m [kg]"}
    for j, label in enumerate(labels):
        g = runs[runs.controller == label]
        for i, (x, y) in enumerate(pairs):
            ax = axs[i, j]
            if not {x, y} <= have:
                ax.text(0.5, 0.5, f"{x} or {y}\nnot uncertain", ha="center", transform=ax.transAxes)
                continue
            ok, bad = g[~g.diverged], g[g.diverged]
            ax.plot(ok[x], ok[y], ".", color="0.55", ms=4, label="ok")
            if len(bad):
                ax.plot(bad[x], bad[y], "x", color="tab:red", ms=5, label="diverged")
            ax.set_title(f"{textwrap.fill(registry.display(label), 12)}\n{len(bad)} / {len(g)}" if i == 0 else "",
                         fontsize=MIN_FONT_PT)
            if i == len(pairs) - 1:
                ax.set_xlabel(units.get(x, x))
            if j == 0:
                ax.set_ylabel(units.get(y, y))
    handles, names = axs[0, 0].get_legend_handles_labels()
    for ax in axs.ravel():
        h, n = ax.get_legend_handles_labels()
        if len(h) > len(handles):
            handles, names = h, n
    if handles:
        fig.legend(handles, names, loc="lower center", ncol=len(names), frameon=False)
    fig.suptitle("Monte Carlo: where the runs diverge (under each name: diverged runs / runs)")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def run(ctx: StageContext) -> dict:
    """Stage entry point."""
    study = ctx.study
    box_of(study)  # a worst-case box that leaves the valid plants is an error before any run
    designs = designs_key(ctx.json("tables/design.json"))
    runs = run_montecarlo(study, scheduler=ctx.scheduler, progress=ctx.progress, designs=designs)
    worst = worst_runs(runs, study.montecarlo.worst_runs)
    names = _params(study)
    starts = {label: [dict(zip(names, r, strict=True)) for r in g[names].itertuples(index=False)]
              for label, g in worst.groupby("controller", sort=False)}
    wc = worstcase_table(study, dict(cached_controllers(study, designs)), starts)
    return {
        "tables/montecarlo.csv": runs,
        "tables/montecarlo_summary.csv": summary_table(runs),
        "tables/montecarlo_quantiles.csv": quantile_table(runs),
        "tables/montecarlo_worst_runs.csv": worst,
        "tables/montecarlo_worstcase.csv": wc,
        "figures/montecarlo_ecdf.png": figure_ecdf(runs),
        "figures/montecarlo_failures.png": figure_failures(runs, study),
    }
