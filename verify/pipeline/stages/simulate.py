"""Stage ``simulate``: the paper's Fig. 6b-g and 7a-f per reading, tracking table, claims (issue 4).

Every run is the N-mode flexible model (``discretisation``) with the
nonlinear disturbance, simulated by :func:`design.simulate.simulate` under
the controllers of :mod:`design.controllers` for both readings of
:mod:`design.readings`.

alpha: tables use alpha in {-1, 0, 1}; figures show alpha = -1 (the worst
case: the linearised disturbance is most anti-damping, c - b alpha = 0.22, and
d grows exponentially with theta_dot) and alpha = +1 (the benign end, the only
one of the two inside eq. 4's [0, 1]). Noise runs use ``N_SEEDS`` seeds per
alpha (``SeedSequence(simulation.seed).spawn``, the same streams for every
controller, so comparisons are paired); their metrics pool all seeds.

Outputs
-------
tables/tracking.csv
    One row per (reading, controller, reference, noise, alpha). e = theta_d - theta
    over the whole horizon at the sample rate. A diverged run (or a noise row
    with a diverged seed) has ``diverged = True`` and blank metrics.
tables/claims.csv
    Each claim of Section V, the paper's value, ours per reading, and
    ``holds`` (yes/partly/no/n/a) by the rule in the ``rule`` column, which
    is assembled from the thresholds and policies the evaluator uses
    (:attr:`Claim.rule`; its clauses also in ``test``, ``on_diverged``,
    ``aggregation``, ``stand_in``, ``not_counted``). The rules are fixed in
    :data:`CLAIMS` and do not look at any result. ``counted = no`` (C08):
    a claim whose verdict certifies nothing, with its own verdict words.
tables/controllers.csv
    kp, kd and the constants of every controller, with the largest real part
    of the linearised closed loop over an alpha grid (rigid and N-mode).
tables/readings.csv
    Every choice of each reading with its value, source and justification.
tables/hinf_design.csv
    The synthesised H-infinity controller of the corrected reading: gains and
    gamma (LMI bound, and python-control at each vertex).
tables/deflection.csv
    Per batch and alpha: the largest tip deflection |w(L, t)| and whether it
    leaves the small-deflection range of the beam model,
    |w(L)| > :data:`SMALL_DEFLECTION_FRACTION` L (and when).
figures/fig6_<reading>.png, figures/fig7_<reading>.png, figures/tip_<reading>.png
"""

from __future__ import annotations

import math
import textwrap
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design import interrupts, registry  # noqa: E402
from design.controllers import Controller, closed_loop_linear  # noqa: E402
from design.fuzzy import intuitive_estimator, optimal_estimator  # noqa: E402
from design.params import Study  # noqa: E402
from design.plant import FlexibleLink, build_model  # noqa: E402
from design.readings import READINGS as _READING_DEFS  # noqa: E402
from design.readings import choices  # noqa: E402
from design.registry import K_OUT, K_PAPER  # noqa: E402
from design.simulate import SQUARE_FREQUENCY_HZ, SimResult, simulate, simulate_blocks  # noqa: E402
from verify.pipeline.runner import StageContext  # noqa: E402
from verify.report.figstyle import FIGURE_WIDTH_IN, legible  # noqa: E402
from verify.study.metrics import SMALL_DEFLECTION_FRACTION, substantiation_curve, tracking_metrics  # noqa: E402

ALPHAS = (-1.0, 0.0, 1.0)
#: Readings simulated: the two readings of the paper and the optimised designs (design stage).
READINGS = ("paper", "corrected", "optimised")
#: Controller labels simulated per reading (the optimised designs are a sliding mode and a hybrid).
LABELS = {"paper": ("smc", "hinf", "hybrid", "hybrid_K2"),
          "corrected": ("smc", "hinf", "hybrid", "hybrid_K2"),
          "optimised": ("smc", "hybrid")}
FIG_ALPHAS = (-1.0, 1.0)
N_SEEDS = 10
STAB_GRID = 41
#: The simulated controllers of the paper and corrected readings (built from
#: :data:`design.registry.REGISTRY`: ``"<reading>/<name>"``).
CONTROLLERS = ("smc", "hinf", "hybrid", "hybrid_K2")
#: (controller label, reference, noise) of every simulated batch.
RUNS = (
    [(c, r, False) for c in CONTROLLERS for r in ("sine", "square")]
    + [("smc", "sine", True), ("hybrid", "sine", True)]
)

TRACK_COLS = ["reading", "controller", "reference", "noise", "alpha", "n_runs", "status",
              "mean_error", "mean_abs_error", "std_error", "mse", "max_abs_error", "rms_torque",
              "torque_total_variation", "diverged", "n_diverged", "t_diverged"]


# --------------------------------------------------------------------------- runs
@dataclass
class Batch:
    """One simulated batch: runs = alphas x seeds (seed-major within an alpha)."""

    reading: str
    controller: str
    reference: str
    noise: bool
    alphas: np.ndarray
    result: SimResult | None
    status: str = "ok"
    n_seeds: int = 1
    extra: dict = field(default_factory=dict)

    def rows_of(self, alpha: float) -> np.ndarray:
        return np.nonzero(self.alphas == alpha)[0]


def _controller(study: Study, reading: str, label: str, designs: dict | None = None) -> Controller:
    return registry.build(study, f"{reading}/{label}", designs)


def _simulate(study: Study, model: FlexibleLink, ctrl: Controller, reading: str, label: str,
              reference: str, noise: bool) -> Batch:
    n_seeds = N_SEEDS if noise else 1
    alphas = np.repeat(np.array(ALPHAS), n_seeds)
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate(model, ctrl, alphas, reference, study.simulation, noise=noise)
        return Batch(reading, label, reference, noise, alphas, res, "ok", n_seeds)
    except Exception as exc:  # a failed batch becomes rows with a status
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return Batch(reading, label, reference, noise, alphas, None,
                     f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200], n_seeds)


def _simulate_together(study: Study, model: FlexibleLink, ctrls: dict[tuple[str, str], Controller],
                       reference: str, noise: bool) -> dict[tuple[str, str], Batch]:
    """The batches of several controllers (one reference, one noise setting) in one simulation.

    Keyed like ``ctrls``, (reading, label). :func:`design.simulate.simulate_blocks`:
    each block is, bit for bit, what :func:`_simulate` returns for it (the same
    runs and noise seeds); the integrator's per-sample overhead is paid once.
    On any error the result is empty and the caller simulates every batch on
    its own, so that a failure is reported per batch as before.
    """
    n_seeds = N_SEEDS if noise else 1
    alphas = np.repeat(np.array(ALPHAS), n_seeds)
    if len(ctrls) < 2 or alphas.size < 2:  # a block of one run would round differently
        return {}
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            res = simulate_blocks(model, list(ctrls.values()), [alphas] * len(ctrls), reference,
                                  study.simulation, noise=noise)
    except Exception:  # noqa: BLE001 - re-run one by one, which reports it
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return {}
    return {(reading, label): Batch(reading, label, reference, noise, alphas, r, "ok", n_seeds)
            for (reading, label), r in zip(ctrls, res, strict=True)}


def run_all(study: Study, models: dict[str, FlexibleLink], designs: dict | None = None
            ) -> tuple[dict, dict]:
    """All batches, keyed (reading, controller, reference, noise); and the controllers.

    ``models``: reading -> the model that reading's controllers run on.
    """
    batches, ctrls = {}, {}
    for reading in READINGS:
        for label in LABELS[reading]:
            try:
                ctrls[(reading, label)] = _controller(study, reading, label, designs)
            except Exception as exc:
                interrupts.raise_if_signalled()  # a signal a library turned into an error
                ctrls[(reading, label)] = f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200]
    # the batches of one (reference, noise), all readings and controllers, are simulated together
    together = {}
    for ref, noise in dict.fromkeys((r, nz) for _, r, nz in RUNS):
        for reading in READINGS:
            built = {(reading, label): ctrls[(reading, label)] for label, r, nz in RUNS
                     if (r, nz) == (ref, noise) and (reading, label) in ctrls
                     and not isinstance(ctrls[(reading, label)], str)}
            together.update({(reading, label, ref, noise): b for (reading, label), b in
                             _simulate_together(study, models[reading], built, ref, noise).items()})
    for reading in READINGS:
        for label, ref, noise in RUNS:
            if label not in LABELS[reading]:
                continue
            c = ctrls[(reading, label)]
            key = (reading, label, ref, noise)
            if isinstance(c, str):
                batches[key] = Batch(reading, label, ref, noise, np.array(ALPHAS), None, c)
            elif key in together:
                batches[key] = together[key]
            else:
                batches[key] = _simulate(study, models[reading], c, reading, label, ref, noise)
    return batches, ctrls


# --------------------------------------------------------------------------- metrics
def _error(b: Batch, rows: np.ndarray) -> np.ndarray:
    r = b.result
    return r.theta_ref[None, :] - r.theta[rows]


def metrics(b: Batch, alpha: float) -> dict:
    """Tracking metrics of the runs of ``b`` at ``alpha`` (pooled over seeds)."""
    out = {"n_runs": b.n_seeds, "status": b.status}
    nan = float("nan")
    blank = {k: nan for k in ("mean_error", "mean_abs_error", "std_error", "mse", "max_abs_error",
                              "rms_torque", "torque_total_variation", "t_diverged")}
    if b.result is None:
        return {**out, **blank, "diverged": False, "n_diverged": 0}
    rows = b.rows_of(alpha)
    r = b.result
    div = r.diverged[rows]
    if div.any():
        return {**out, **blank, "diverged": True, "n_diverged": int(div.sum()),
                "t_diverged": float(np.nanmin(r.t_diverged[rows]))}
    e = _error(b, rows)
    tau = r.tau[rows]
    # pooled over the seeds: the metrics of one run made of all of them, end to end
    pooled = tracking_metrics(e.reshape(1, -1), tau.reshape(1, -1))
    return {
        **out,
        **{k: float(v[0]) for k, v in pooled.items()},
        "torque_total_variation": float(np.mean(np.abs(np.diff(tau, axis=1)).sum(axis=1))),
        "diverged": False,
        "n_diverged": 0,
        "t_diverged": nan,
    }


def tracking_table(batches: dict) -> pd.DataFrame:
    rows = []
    for (reading, label, ref, noise), b in batches.items():
        for a in ALPHAS:
            rows.append({"reading": reading, "controller": label, "reference": ref, "noise": noise,
                         "alpha": a, **metrics(b, a)})
    return pd.DataFrame(rows, columns=TRACK_COLS)


# --------------------------------------------------------------------------- stability
def stability(model: FlexibleLink, rigid: FlexibleLink, ctrl: Controller, study: Study) -> dict:
    """max Re of the linearised closed-loop poles over an alpha grid (rigid and N-mode)."""
    grid = np.linspace(study.disturbance.alpha_min, study.disturbance.alpha_max, STAB_GRID)
    out = {}
    for name, m in (("rigid", rigid), ("flex", model)):
        re = [float(np.max(np.real(closed_loop_linear(m, ctrl, a).poles()))) for a in grid]
        out[f"max_re_{name}"] = max(re)
        out[f"alpha_worst_{name}"] = float(grid[int(np.argmax(re))])
    return out


def controllers_table(ctrls: dict, stab: dict) -> pd.DataFrame:
    keys = ["k", "phi", "K", "J_hat", "d_hat0", "d_hat_slope0", "sup_estimation_error", "k_s0",
            "k_i0", "k_e", "k_ed", "k_v", "hinf_scale", "hinf_kp", "hinf_kd", "gamma"]
    rows = []
    for (reading, label), c in ctrls.items():
        row = {"reading": reading, "controller": label}
        if isinstance(c, str):
            row["status"] = c
        else:
            row.update(status="ok", kind=c.kind, kp=c.kp, kd=c.kd, n_states=c.n_states,
                       tau0=c.linear.tau0, **stab[(reading, label)])
            row.update({k: c.gains.get(k, float("nan")) for k in keys})
        rows.append(row)
    cols = ["reading", "controller", "status", "kind", "kp", "kd", "n_states", "tau0",
            "max_re_rigid", "alpha_worst_rigid", "max_re_flex", "alpha_worst_flex"] + keys
    return pd.DataFrame(rows).reindex(columns=cols)


def readings_table(study: Study) -> pd.DataFrame:
    rows = [{"reading": name, "parameter": c.parameter, "value": c.value, "source": c.source,
             "justification": c.justification}
            for name, rd in _READING_DEFS.items() for c in choices(rd, study.controller, study.plant)]
    return pd.DataFrame(rows)


def hinf_table(ctrls: dict, study: Study) -> pd.DataFrame:
    c = ctrls.get(("corrected", "hinf"))
    if isinstance(c, str) or c is None or c.hinf is None:
        return pd.DataFrame({"status": [c if isinstance(c, str) else "missing"]})
    d = c.hinf
    dist = study.disturbance
    rows = []
    for alpha, a, g, p in zip((dist.alpha_max, dist.alpha_min), d.spec.damping, d.vertex_gamma,
                              d.vertex_poles, strict=True):
        rows.append({
            "vertex_alpha": alpha, "damping": a, "gamma_vertex": g, "gamma_lmi": d.gamma,
            "status": d.status, "certified": d.certified, "max_lmi_eig": d.max_lmi_eig,
            "k_e": d.K[0], "k_ed": d.K[1], "k_v": d.K[2], "kp_dc": d.kp, "kd_dc": d.kd,
            "poles": " ".join(f"{z.real:.6g}{z.imag:+.6g}j" for z in p),
        })
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- claims
#: How a per-alpha test counts an alpha at which a run diverged (:data:`ON_DIVERGED`).
WORST, MISSING = "worst", "missing"
#: The text of each divergence policy, printed in every rule that uses it; :func:`_val` implements it.
ON_DIVERGED = {
    WORST: ("a run that diverged within the horizon counts as the worst possible value (an infinite "
            "error, MSE or torque jump, an eq. 26 minimum of minus infinity): it fails an accuracy test "
            "and loses a comparison; if both compared runs diverged the test fails"),
    MISSING: ("an alpha at which a compared run diverged cannot be evaluated and counts as missing, so the "
              "verdict is then at most partly"),
}
#: How the per-alpha results become a verdict (:func:`_verdict`), printed in every per-alpha rule.
VERDICT_RULE = ("verdict over alpha in {-1, 0, 1}: yes if the test holds at every alpha, partly if at some "
                "(or at every alpha that can be evaluated while another is missing), no if at none, n/a if "
                "none can be evaluated; a failed batch makes its alpha missing")
#: Verdict words of a claim that does not count in the tallies (:attr:`Claim.counted`).
UNCOUNTED_WORDS = {"yes": "observed", "partly": "partly observed", "no": "not observed"}
#: What stands in for the paper's gain K = 0.22 (and K = 2) in the readings that have no such gain.
STAND_IN = {
    "corrected": f"the synthesised H-infinity branch at scale 1 for K = {K_PAPER:g} and at scale "
                 f"{K_OUT:g}/{K_PAPER:g} = {K_OUT / K_PAPER:.3g} for K = {K_OUT:g}",
    "optimised": "the optimised hybrid's H-infinity branch (the optimised pair has no K = 2 variant)",
}


def _verdict(flags: list[bool | None]) -> str:
    """yes if it holds at every alpha, partly if at some (or at all evaluable ones while some
    alpha could not be evaluated), no if at none, n/a if no alpha could be evaluated
    (:data:`VERDICT_RULE`)."""
    f = [x for x in flags if x is not None]
    if not f:
        return "n/a"
    if all(f):
        return "yes" if len(f) == len(flags) else "partly"
    return "partly" if any(f) else "no"


def _per_alpha(vals: dict[float, str]) -> str:
    return "; ".join(f"a={a:+g}: {v}" for a, v in vals.items())


def _g(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return "diverged" if isinstance(x, float) and math.isinf(x) else f"{x:.4g}"


@dataclass(frozen=True)
class Claim:
    """A claim of Section V and the rule that decides it (fixed before any run).

    The printed rule (:attr:`rule`) is assembled from the same fields the
    evaluator reads: ``test`` (formatted with ``params``, the thresholds the
    evaluator uses), the divergence policy ``on_diverged`` (applied by
    :func:`_val`) and, per alpha, :data:`VERDICT_RULE` (:func:`_verdict`).
    """

    cid: str
    claim: str
    where: str
    paper_value: str
    test: str
    evaluate: Callable[[dict, str, Claim], tuple[str, str]]
    per_alpha: bool = True
    on_diverged: str | None = WORST
    params: dict = field(default_factory=dict)
    #: False for a claim whose verdict certifies nothing: reported, never tallied.
    counted: bool = True
    not_counted_because: str = ""
    #: True for a claim about the paper's gain K = 0.22: other readings test a stand-in (n/a).
    paper_gain: bool = False

    def rule_parts(self) -> dict[str, str]:
        """The rule's clauses by role (blank when they do not apply), in the order printed."""
        shown = {k: _intervals(v) if isinstance(v, list) else v for k, v in self.params.items()}
        stand_in = ""
        if self.paper_gain:
            stand_in = (f"only the paper reading has a gain K = {K_PAPER:g}: under the other readings the "
                        "verdict is n/a and the value column gives the same test on a stand-in (corrected: "
                        f"{STAND_IN['corrected']}; optimised: {STAND_IN['optimised']})")
        not_counted = ""
        if not self.counted:
            not_counted = (f"not counted in the tallies ({self.not_counted_because}); verdict words "
                           + ", ".join(UNCOUNTED_WORDS.values()))
        return {"test": self.test.format(**shown),
                "on_diverged": ON_DIVERGED[self.on_diverged] if self.on_diverged else "",
                "aggregation": VERDICT_RULE if self.per_alpha else "",
                "stand_in": stand_in, "not_counted": not_counted}

    @property
    def rule(self) -> str:
        """The whole rule, as printed in ``tables/claims.csv``."""
        return "; ".join(v for v in self.rule_parts().values() if v)


def _intervals(windows: list[tuple[float, float]]) -> str:
    """``[(8, 10), (18, 20)]`` as ``[8, 10) and [18, 20)``."""
    return " and ".join(f"[{lo:g}, {'inf' if math.isinf(hi) else f'{hi:g}'})" for lo, hi in windows)


def _m(ctx: dict, reading: str, label: str, ref: str, noise: bool, alpha: float) -> dict:
    b = ctx["batches"].get((reading, label, ref, noise))
    if b is None:  # a controller this reading does not have (the optimised pair has no H-inf alone)
        return {"status": "n/a", "diverged": False}
    return metrics(b, alpha)


def _val(m: dict, key: str, policy: str | None) -> float | None:
    """Metric ``key`` of a run under the divergence ``policy`` (:data:`ON_DIVERGED`).

    None (missing) for a failed or absent batch and, under MISSING, for a
    diverged run; +inf for a diverged run under WORST.
    """
    if m.get("status") != "ok":
        return None
    if m["diverged"]:
        return math.inf if policy == WORST else None
    return float(m[key])


def _ok_result(ctx, reading, label, ref, noise):
    b = ctx["batches"].get((reading, label, ref, noise))
    return b if b is not None and b.result is not None else None


def _abscissa(ctx: dict, reading: str, label: str, alpha: float) -> float | None:
    """Largest real part of the linearised N-mode closed loop at ``alpha`` [1/s], or None."""
    ctrl = ctx.get("ctrls", {}).get((reading, label))
    model = ctx.get("models", {}).get(reading)
    if ctrl is None or model is None or isinstance(ctrl, str):
        return None
    return float(np.max(np.real(closed_loop_linear(model, ctrl, alpha).poles())))


def _estimator_of(ctx: dict, reading: str):
    est = ctx["estimators"].get(reading)
    if est is None:  # the optimised designs: the estimator their hybrid uses
        ctrl = ctx.get("ctrls", {}).get((reading, "hybrid"))
        est = getattr(ctrl, "estimator", None)
    return est


def _c_estimator(ctx, reading, c):
    est = _estimator_of(ctx, reading)
    if est is None:
        return "n/a (no estimator)", "n/a"
    dist = ctx["study"].disturbance
    al = np.linspace(dist.alpha_min, dist.alpha_max, 201)
    out = {}
    for w in (c.params["wide_rad_s"], c.params["narrow_rad_s"]):
        td = np.linspace(-w, w, 4001)
        d = dist.torque(td[:, None], al[None, :])
        out[w] = float(np.max(np.abs(d - est(td)[:, None])))
    k = ctx["study"].controller.k
    wide, narrow = out[c.params["wide_rad_s"]], out[c.params["narrow_rad_s"]]
    holds = "yes" if wide < k else ("partly" if narrow < k else "no")
    return (f"sup|d-d_hat| = {wide:.4g} (|theta_dot|<={c.params['wide_rad_s']:g}), {narrow:.4g} "
            f"(<={c.params['narrow_rad_s']:g}) N m", holds)


def _c_hinf_alone(ctx, reading, c):
    thr = c.params["mean_abs_error_rad"]
    vals, flags = {}, []
    for a in ALPHAS:
        e = _val(_m(ctx, reading, "hinf", "sine", False, a), "mean_abs_error", c.on_diverged)
        re_ = _abscissa(ctx, reading, "hinf", a)
        if e is None:
            flags.append(None)
            vals[a] = "n/a"
            continue
        flags.append(bool(e > thr or (re_ is not None and re_ >= 0.0)))
        vals[a] = f"{_g(e)}" + (f", max Re {re_:.3g} 1/s" if re_ is not None else "")
    if all(v == "n/a" for v in vals.values()):
        return "n/a", "n/a"
    return "mean|e| " + _per_alpha(vals), _verdict(flags)


def _c_k2_unstable(ctx, reading, c):
    s2 = ctx["stab"].get((reading, "hybrid_K2"))
    s1 = ctx["stab"].get((reading, "hybrid"))
    if s1 is None or s2 is None:
        return "n/a (no K = 2 variant)", "n/a"
    val = (f"max Re (rigid, alpha grid): K=0.22: {s1['max_re_rigid']:.4g}, "
           f"K=2: {s2['max_re_rigid']:.4g} 1/s")
    if s2["max_re_rigid"] < 0:
        return val, "no"
    return val, "yes" if s1["max_re_rigid"] < 0 else "partly"


def _c_k022_better(ctx, reading, c):
    vals, flags = {}, []
    for a in ALPHAS:
        x = _val(_m(ctx, reading, "hybrid", "sine", False, a), "mean_abs_error", c.on_diverged)
        y = _val(_m(ctx, reading, "hybrid_K2", "sine", False, a), "mean_abs_error", c.on_diverged)
        if x is None or y is None:
            flags.append(None)
            vals[a] = "n/a"
            continue
        flags.append(bool(x < y))
        vals[a] = f"{_g(x)} vs {_g(y)}"
    if all(v == "n/a" for v in vals.values()):
        return "n/a (no K = 2 variant)", "n/a"
    return "mean|e| K=0.22 vs K=2: " + _per_alpha(vals), _verdict(flags)


def _windows(c: Claim) -> list[tuple[float, float]]:
    return [tuple(w) for w in c.params["windows_s"]]


def _window_max_abs_error(ctx, reading, ref, c) -> tuple[str, str]:
    """max |e| inside the claim's time windows (clipped to the horizon), per alpha."""
    b = _ok_result(ctx, reading, "hybrid", ref, False)
    if b is None:
        return "n/a", "n/a"
    t = b.result.t
    win = np.zeros(t.shape, dtype=bool)
    for lo, hi in _windows(c):
        win |= (t >= lo) & (t < hi)
    if not win.any():
        return f"n/a: the {t[-1]:.3g} s horizon ends before the windows", "n/a"
    thr = c.params["max_abs_error_rad"]
    vals, flags = {}, []
    for a in ALPHAS:
        rows = b.rows_of(a)
        x = math.inf if b.result.diverged[rows].any() else float(np.abs(_error(b, rows)[:, win]).max())
        flags.append(bool(x < thr))
        vals[a] = _g(x)
    return "max|e| in the windows " + _per_alpha(vals), _verdict(flags)


def _c_hybrid_sine(ctx, reading, c):
    return _window_max_abs_error(ctx, reading, "sine", c)


def _c_hybrid_square(ctx, reading, c):
    return _window_max_abs_error(ctx, reading, "square", c)


def _c_torque_smooth(ctx, reading, c):
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    if b is None:
        return "n/a", "n/a"
    vals, flags = {}, []
    for a in ALPHAS:
        rows = b.rows_of(a)
        if b.result.diverged[rows].any():
            x = math.inf
        else:
            tau = b.result.tau[rows[0]]
            x = float(np.abs(np.diff(tau)).max() / (tau.max() - tau.min()))
        flags.append(bool(x <= c.params["fraction"]))
        vals[a] = _g(x)
    return "max|dtau| / range " + _per_alpha(vals), _verdict(flags)


def _c_substantiation(ctx, reading, c):
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    if b is None:
        return "n/a", "n/a"
    vals, flags = {}, []
    for a in ALPHAS:
        i = b.rows_of(a)[0]
        r = b.result
        x = -math.inf if r.diverged[i] else float(substantiation_curve(r.t, r.theta[i], r.tau[i]).min())
        flags.append(bool(x >= 0.0))
        vals[a] = "diverged" if math.isinf(x) else f"{x:.4g}"
    return "min_t of eq. 26 " + _per_alpha(vals), _verdict(flags)


def _c_smc_vulnerable(ctx, reading, c):
    vals, flags = {}, []
    for a in ALPHAS:
        n = _val(_m(ctx, reading, "smc", "sine", True, a), "mse", c.on_diverged)
        k = _val(_m(ctx, reading, "smc", "sine", False, a), "mse", c.on_diverged)
        if n is None or k is None:
            flags.append(None)
            vals[a] = "n/a"
            continue
        if math.isinf(k):  # the clean run diverged: noise cannot make it worse (both: the test fails)
            flags.append(False)
            vals[a] = "clean run diverged"
            continue
        ratio = n / k
        flags.append(bool(ratio >= c.params["ratio"]))
        vals[a] = "noisy run diverged" if math.isinf(ratio) else f"{ratio:.4g}"
    return "MSE(noise)/MSE(clean) " + _per_alpha(vals), _verdict(flags)


def _c_error_value(label):
    def ev(ctx, reading, c):
        mean_ref, std_ref, tol = c.params["mean_rad"], c.params["std_rad"], c.params["rel_tol"]
        vals, flags = {}, []
        for a in ALPHAS:
            m = _m(ctx, reading, label, "sine", True, a)
            e = _val(m, "mean_abs_error", c.on_diverged)
            if e is None:
                flags.append(None)
                vals[a] = "n/a"
                continue
            if math.isinf(e):
                flags.append(False)
                vals[a] = "diverged"
                continue
            vals[a] = (f"{m['mean_abs_error']:.3g} +- {m['std_error']:.3g} "
                       f"(signed mean {m['mean_error']:.3g})")
            flags.append(abs(m["mean_abs_error"] - mean_ref) <= tol * mean_ref
                         and abs(m["std_error"] - std_ref) <= tol * std_ref)
        return "mean|e| +- std(e): " + _per_alpha(vals), _verdict(flags)
    return ev


def _c_hybrid_lower_error(ctx, reading, c):
    vals, flags = {}, []
    for a in ALPHAS:
        h = {k: _val(_m(ctx, reading, "hybrid", "sine", True, a), k, c.on_diverged)
             for k in ("mse", "std_error", "mean_abs_error")}
        s = {k: _val(_m(ctx, reading, "smc", "sine", True, a), k, c.on_diverged)
             for k in ("mse", "std_error", "mean_abs_error")}
        if None in h.values() or None in s.values():
            flags.append(None)
            vals[a] = "n/a"
            continue
        flags.append(all(h[k] < s[k] for k in h))
        vals[a] = f"MSE {_g(h['mse'])} vs {_g(s['mse'])}"
    return "hybrid vs SMC with noise: " + _per_alpha(vals), _verdict(flags)


def _c_less_sensitive(ctx, reading, c):
    vals, flags = {}, []
    for a in ALPHAS:
        hn, hc = (_val(_m(ctx, reading, "hybrid", "sine", nz, a), "mse", c.on_diverged) for nz in (True, False))
        sn, sc = (_val(_m(ctx, reading, "smc", "sine", nz, a), "mse", c.on_diverged) for nz in (True, False))
        if None in (hn, hc, sn, sc):
            flags.append(None)
            vals[a] = "n/a (diverged or failed)"
            continue
        dh, ds = hn - hc, sn - sc
        vals[a] = f"dMSE {dh:.3g} vs {ds:.3g}"
        flags.append(bool(dh < ds))
    return "hybrid vs SMC: " + _per_alpha(vals), _verdict(flags)


def _noise_torque_rms(ctx, reading, label, a):
    bn = _ok_result(ctx, reading, label, "sine", True)
    bc = _ok_result(ctx, reading, label, "sine", False)
    if bn is None or bc is None:
        return None
    rn, rc = bn.rows_of(a), bc.rows_of(a)
    if bn.result.diverged[rn].any() or bc.result.diverged[rc].any():
        return None  # MISSING (the rule's divergence policy)
    d = bn.result.tau[rn] - bc.result.tau[rc[0]][None, :]
    return float(np.sqrt(np.mean(d**2)))


def _c_low_pass(ctx, reading, c):
    vals, flags = {}, []
    for a in ALPHAS:
        h, s = _noise_torque_rms(ctx, reading, "hybrid", a), _noise_torque_rms(ctx, reading, "smc", a)
        if h is None or s is None:
            flags.append(None)
            vals[a] = "n/a"
            continue
        vals[a] = f"{h:.4g} vs {s:.4g} N m"
        flags.append(h < s)
    return "rms noise torque hybrid vs SMC " + _per_alpha(vals), _verdict(flags)


def _c_robust(ctx, reading, c):
    s = ctx["stab"].get((reading, "hybrid"))
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    bq = _ok_result(ctx, reading, "hybrid", "square", False)
    if s is None or b is None or bq is None:
        return "n/a", "n/a"
    lin_ok = s["max_re_rigid"] < 0
    sim_ok = not (b.result.diverged.any() or bq.result.diverged.any())
    val = (f"max Re rigid {s['max_re_rigid']:.4g}, N-mode {s['max_re_flex']:.4g} 1/s; "
           f"diverged runs: {int(b.result.diverged.sum() + bq.result.diverged.sum())}")
    return val, "yes" if lin_ok and sim_ok else ("partly" if lin_ok or sim_ok else "no")


_H = 0.5 / SQUARE_FREQUENCY_HZ  # half-period of the square pulse [s]: its edges are at k _H

#: Every claim of Section V with its rule (fixed here, before any result is seen).
CLAIMS: tuple[Claim, ...] = (
    Claim("C01", "Fuzzy estimation error is bounded in the vicinity of the origin", "Sec. V, Fig. 6a",
          "bounded (figure)",
          "yes if sup|d - d_hat| over |theta_dot| <= {wide_rad_s:g} rad/s and alpha in [-1, 1] is < k "
          "(the switching gain of eq. 17, config controller.k: the paper's 0.4 N m); partly if only over "
          "|theta_dot| <= {narrow_rad_s:g} rad/s; else no (the estimator of the reading's hybrid controller)",
          _c_estimator, per_alpha=False, on_diverged=None,
          params={"wide_rad_s": 1.0, "narrow_rad_s": 0.1}),
    Claim("C02", "The linear H-infinity controller alone cannot properly stabilise/track",
          "Sec. V, Fig. 6b", "cannot track",
          "the H-infinity controller alone fails at alpha if its run on the clean sine diverged or has "
          "mean|e| > {mean_abs_error_rad:g} rad, or its linearised N-mode closed loop is not asymptotically "
          "stable at alpha (largest real part >= 0: it diverges over a horizon longer than the simulated "
          "one); the claim holds at alpha if it fails there",
          _c_hinf_alone, params={"mean_abs_error_rad": 0.1}),
    Claim("C03", "||K|| <= 0.22 is required: K = 2 is outside the stabilising range",
          "eq. 30, Sec. V, Fig. 6c", "K <= 0.22",
          "yes if the linearised rigid hybrid loop (with derivative filter) is unstable at some alpha of a "
          "{grid}-point grid on [-1, 1] with K = 2 and stable at all with K = 0.22; no if stable at all "
          "with K = 2; else partly",
          _c_k2_unstable, per_alpha=False, on_diverged=None, params={"grid": STAB_GRID}, paper_gain=True),
    Claim("C04", "K = 0.22 tracks more efficiently than K = 2", "Sec. V, Fig. 6c-d",
          "K=0.22 better",
          "holds at alpha if the hybrid with K = 0.22 has a lower mean|e| on the clean sine than with K = 2",
          _c_k022_better, paper_gain=True),
    Claim("C05", "The hybrid controller appropriately tracks the sinusoidal reference",
          "Sec. V, Fig. 6d", "tracks",
          "holds at alpha if max|e| < {max_abs_error_rad:g} rad for t in {windows_s} s (clean sine); n/a if "
          "the horizon ends before the window",
          _c_hybrid_sine, params={"max_abs_error_rad": 0.1, "windows_s": [(5.0, math.inf)]}),
    Claim("C06", "The hybrid controller appropriately tracks the square pulse", "Sec. V, Fig. 6e",
          "tracks",
          "holds at alpha if |e| < {max_abs_error_rad:g} rad in the 2 s before each edge of the pulse, "
          "t in {windows_s} s (clean square pulse); n/a if the horizon ends before them",
          _c_hybrid_square, params={"max_abs_error_rad": 0.05,
                                    "windows_s": [(_H - 2.0, _H), (2 * _H - 2.0, 2 * _H)]}),
    Claim("C07", "The total torque changes smoothly without drastic switching", "Sec. V, Fig. 6f",
          "smooth",
          "holds at alpha if max_k |tau_k+1 - tau_k| <= {fraction:.0%} of (max tau - min tau) on the clean "
          "sine at the sample rate",
          _c_torque_smooth, params={"fraction": 0.01}),
    Claim("C08", "The stability substantiation curve (eq. 26, M = 1) is positive", "Sec. V, Fig. 6g",
          "positive, growing",
          "holds at alpha if int_0^t (theta^2 + tau^2) - theta^2/2 >= 0 at every sample (hybrid, clean "
          "sine)",
          _c_substantiation, counted=False,
          not_counted_because="the curve is >= 0 along diverging runs too, so its positivity certifies "
                              "nothing; see eq. 23-26 among the inconsistencies"),
    Claim("C09", "Pure SMC is vulnerable to noise", "Sec. V, Fig. 7a", "vulnerable",
          "holds at alpha if the noise multiplies the MSE of pure SMC on the sine by at least {ratio:g} "
          "(pooled seeds; a run that diverges only with noise has an infinite ratio)",
          _c_smc_vulnerable, params={"ratio": 2.0}),
    Claim("C10", "Pure SMC tracking error with noise is 0.04 +- 0.03", "Sec. V text",
          "0.04 +- 0.03",
          "holds at alpha if mean|e| is within {rel_tol:.0%} of {mean_rad:g} rad and std(e) within "
          "{rel_tol:.0%} of {std_rad:g} rad (pure SMC, noisy sine, pooled seeds)",
          _c_error_value("smc"), params={"mean_rad": 0.04, "std_rad": 0.03, "rel_tol": 0.5}),
    Claim("C11", "Hybrid tracking error with noise is 0.02 +- 0.01", "Sec. V text", "0.02 +- 0.01",
          "holds at alpha if mean|e| is within {rel_tol:.0%} of {mean_rad:g} rad and std(e) within "
          "{rel_tol:.0%} of {std_rad:g} rad (hybrid, noisy sine, pooled seeds)",
          _c_error_value("hybrid"), params={"mean_rad": 0.02, "std_rad": 0.01, "rel_tol": 0.5}),
    Claim("C12", "With noise the hybrid has less error (mean, std, MSE) than pure SMC",
          "Sec. V, Fig. 7c-f", "hybrid lower",
          "holds at alpha if mean|e|, std(e) and MSE are all lower for the hybrid than for pure SMC (noisy "
          "sine, pooled seeds)",
          _c_hybrid_lower_error),
    Claim("C13", "The hybrid is less sensitive to noise than pure SMC", "Sec. V, Fig. 7a-b",
          "less sensitive",
          "holds at alpha if MSE(noise) - MSE(clean) is smaller for the hybrid than for pure SMC (sine)",
          _c_less_sensitive, on_diverged=MISSING),
    Claim("C14", "The hybrid acts like a low-pass filter on the noise", "Sec. V text",
          "low-pass",
          "holds at alpha if rms(tau_noise - tau_clean) is smaller for the hybrid than for pure SMC (sine)",
          _c_low_pass, on_diverged=MISSING),
    Claim("C15", "K = 0.22 is a robust gain: the hybrid is stable for all alpha in [-1, 1]",
          "eq. 30, Sec. V", "stable",
          "yes if the linearised rigid hybrid loop is stable on a {grid}-point alpha grid and no simulated "
          "hybrid run (sine, square, clean) diverges; partly if one of the two; else no",
          _c_robust, per_alpha=False, on_diverged=None, params={"grid": STAB_GRID}, paper_gain=True),
)


def claims_table(ctx: dict) -> pd.DataFrame:
    """One row per claim: its rule (:attr:`Claim.rule`), our value and verdict per reading."""
    rows = []
    for c in CLAIMS:
        row = {"claim_id": c.cid, "claim": c.claim, "where": c.where, "paper_value": c.paper_value,
               "rule": c.rule}
        for reading in READINGS:
            try:
                val, holds = c.evaluate(ctx, reading, c)
            except Exception as exc:  # a claim that cannot be evaluated is a row, not a crash
                interrupts.raise_if_signalled()  # a signal a library turned into an error
                val, holds = f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200], "n/a"
            if c.paper_gain and reading != "paper":
                val = f"stand-in, not K = {K_PAPER:g} ({STAND_IN[reading]}): {val}; as a test of it: {holds}"
                holds = "n/a"
            if not c.counted:
                holds = UNCOUNTED_WORDS.get(holds, holds)
            row[f"ours_{reading}"] = val
            row[f"holds_{reading}"] = holds
        row.update(c.rule_parts())
        row["counted"] = "yes" if c.counted else "no"
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- deflection
# SMALL_DEFLECTION_FRACTION (verify.study.metrics): where the small-deflection beam model ends
DEFLECTION_COLS = ["reading", "controller", "reference", "noise", "alpha", "n_runs", "L_m", "limit_m",
                   "max_abs_tip_m", "max_abs_tip_over_L", "leaves_range", "t_leaves_s"]


def _tip_excursion(b: Batch, alpha: float, limit: float) -> tuple[float, float]:
    """(max |w(L, t)| over the runs at ``alpha`` before any divergence [m], first time it exceeds
    ``limit`` [s] or NaN)."""
    r = b.result
    w = np.abs(r.tip[b.rows_of(alpha)])
    if not np.isfinite(w).any():
        return math.nan, math.nan
    over = np.nonzero((w > limit).any(axis=0))[0]
    return float(np.nanmax(w)), float(r.t[over[0]]) if over.size else math.nan


def deflection_table(batches: dict, plants: dict) -> pd.DataFrame:
    """Largest tip deflection of every simulated batch and whether it leaves the model's range.

    ``plants``: reading -> :class:`design.params.PlantParams` (the link length L).
    """
    rows = []
    for (reading, label, ref, noise), b in batches.items():
        L = float(plants[reading].L)
        limit = SMALL_DEFLECTION_FRACTION * L
        for a in ALPHAS:
            mx, t_out = (math.nan, math.nan) if b.result is None else _tip_excursion(b, a, limit)
            rows.append({"reading": reading, "controller": label, "reference": ref, "noise": noise,
                         "alpha": a, "n_runs": b.n_seeds, "L_m": L, "limit_m": limit, "max_abs_tip_m": mx,
                         "max_abs_tip_over_L": mx / L, "leaves_range": bool(mx > limit),
                         "t_leaves_s": t_out})
    return pd.DataFrame(rows, columns=DEFLECTION_COLS)


# --------------------------------------------------------------------------- figures
_ALPHA_STYLE = {-1.0: ("tab:red", "α = −1"), 1.0: ("tab:blue", "α = +1")}
_STEP = 10  # plot every 10th sample
#: A diverged run visible for less than this fraction of the horizon gets no legend entry (a note instead).
_VISIBLE = 0.1
#: Legend entries longer than this go under the panel, wrapped at the second width.
_LEGEND_INSIDE_CHARS, _LEGEND_WRAP_CHARS = 24, 44
#: (quantity, y-axis label) of each tracking panel.
_WHAT = {"theta": "θ [rad]", "error": "e = θ_d − θ [rad]", "tau": "τ [N m]", "tip": "w(L, t) [m]",
         "eq26": "eq. 26 value [mixed units]"}


def _series(r: SimResult, i: int, what: str) -> np.ndarray:
    if what == "theta":
        return r.theta[i]
    if what == "error":
        return r.theta_ref - r.theta[i]
    if what == "tau":
        return r.tau[i]
    if what == "tip":
        return r.tip[i]
    return substantiation_curve(r.t, r.theta[i], r.tau[i])


def _plot_tracking(ax, b: Batch | None, title: str, *, what: str = "theta", limit_m: float | None = None
                   ) -> None:
    """One panel of Fig. 6/7: ``what`` against t for alpha = -1 and +1.

    A diverged run is drawn up to its divergence; if that is too short to see, it gets a note in
    the panel instead of a legend entry. With ``limit_m`` a run whose tip leaves the small-deflection
    range (|w(L)| > limit_m) says so in its legend entry (and the tip panel draws the limits).
    """
    ax.set_title(title)
    ax.set_ylabel(_WHAT[what])
    ax.set_xlabel("t [s]")
    if b is None or b.result is None:
        ax.text(0.5, 0.5, "not available", ha="center", transform=ax.transAxes)
        return
    r = b.result
    t = r.t[::_STEP]
    if what == "theta":
        ax.plot(t, r.theta_ref[::_STEP], "k--", lw=1.0, label="θ_d (reference)")
    if what == "tip" and limit_m is not None:
        for s in (1, -1):
            ax.axhline(s * limit_m, color="0.4", ls=":", lw=1.0,
                       label=f"|w(L)| = {SMALL_DEFLECTION_FRACTION:g} L (model's range)" if s > 0 else None)
    for a in FIG_ALPHAS:
        i = b.rows_of(a)[0]
        col, lab = _ALPHA_STYLE[a]
        if limit_m is not None:
            over = np.nonzero(np.abs(r.tip[i]) > limit_m)[0]
            if over.size:
                lab += f", |w(L)| > {SMALL_DEFLECTION_FRACTION:g} L from {r.t[over[0]]:.2g} s"
        if r.diverged[i]:
            lab += f", diverged at {r.t_diverged[i]:.2g} s"
            if r.t_diverged[i] < _VISIBLE * r.t[-1]:
                lab += " (too early to see)"  # in the legend: a note on the axes overflows it
        y = _series(r, i, what)
        ax.plot(t, y[::_STEP], color=col, lw=1.1, label=lab, zorder=3 if a < 0 else 2)
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        if max(len(x) for x in labels) > _LEGEND_INSIDE_CHARS:
            # flagged runs make long entries: wrapped, under the panel, never over the data
            ax.legend(handles, [textwrap.fill(x, _LEGEND_WRAP_CHARS) for x in labels], loc="upper center",
                      bbox_to_anchor=(0.5, -0.2), frameon=False, borderaxespad=0.0)
        else:
            ax.legend(loc="best")


def _plot_mse_samples(ax, b: Batch | None, title: str) -> None:
    ax.set_title(title)
    ax.set_xlabel("t [s] (1 s windows)")
    ax.set_ylabel("MSE [rad²]")
    if b is None or b.result is None:
        ax.text(0.5, 0.5, "not available", ha="center", transform=ax.transAxes)
        return
    r = b.result
    n_win = max(int(round(r.t[-1])), 1)
    edges = np.searchsorted(r.t, np.linspace(0.0, r.t[-1], n_win + 1))
    drawn = False
    for a in FIG_ALPHAS:
        col, lab = _ALPHA_STYLE[a]
        rows = b.rows_of(a)
        e = r.theta_ref[None, :] - r.theta[rows]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows of diverged seeds
            mse = np.array([[np.mean(e[s, edges[j]:edges[j + 1]] ** 2) for j in range(n_win)]
                            for s in range(rows.size)])
            mean = np.nanmean(mse, axis=0)
        centres = 0.5 * (r.t[edges[:-1]] + r.t[edges[1:]])
        for s in range(rows.size):
            ax.plot(centres, mse[s], ".", color=col, ms=3, alpha=0.5)
        n_div = int(r.diverged[rows].sum())
        if np.isfinite(mean).any():
            ax.plot(centres, mean, "-", color=col, lw=1.2, label=f"{lab}: mean over {rows.size} seeds"
                    + (f" ({n_div} diverged)" if n_div else ""))
            drawn = True
        else:
            ax.text(0.02, 0.9 if a < 0 else 0.8, f"{lab}: all {rows.size} seeds diverged", color=col,
                    transform=ax.transAxes)
    if drawn:
        ax.set_yscale("log")
        ax.legend()


@legible
def figure6(batches: dict, reading: str, limit_m: float | None = None):
    fig, axs = plt.subplots(3, 2, figsize=(FIGURE_WIDTH_IN, 13.5), layout="constrained")
    g = batches.get
    kw = {"limit_m": limit_m}
    _plot_tracking(axs[0, 0], g((reading, "hinf", "sine", False)), "6b  H∞ alone, sine", **kw)
    _plot_tracking(axs[0, 1], g((reading, "hybrid_K2", "sine", False)),
                   "6c  hybrid, K = 2" + (" (synthesised ×2/0.22)" if reading == "corrected" else ""), **kw)
    _plot_tracking(axs[1, 0], g((reading, "hybrid", "sine", False)), "6d  hybrid, K = 0.22, sine"
                   if reading == "paper" else "6d  hybrid, sine", **kw)
    _plot_tracking(axs[1, 1], g((reading, "hybrid", "square", False)), "6e  hybrid, square pulse", **kw)
    _plot_tracking(axs[2, 0], g((reading, "hybrid", "sine", False)), "6f  total torque, sine",
                   what="tau", **kw)
    _plot_tracking(axs[2, 1], g((reading, "hybrid", "sine", False)),
                   "6g  eq. 26: ∫(θ² + τ²) dt − θ²/2", what="eq26", **kw)
    fig.suptitle(f"Fig. 6 equivalents, reading “{reading}”")
    return fig


@legible
def figure7(batches: dict, reading: str, limit_m: float | None = None):
    fig, axs = plt.subplots(3, 2, figsize=(FIGURE_WIDTH_IN, 13.5), layout="constrained")
    s = batches.get((reading, "smc", "sine", True))
    h = batches.get((reading, "hybrid", "sine", True))
    kw = {"limit_m": limit_m}
    _plot_tracking(axs[0, 0], s, "7a  pure SMC with noise (seed 0)", **kw)
    _plot_tracking(axs[0, 1], h, "7b  hybrid with noise (seed 0)", **kw)
    _plot_tracking(axs[1, 0], s, "7c  pure SMC: tracking error", what="error", **kw)
    _plot_tracking(axs[1, 1], h, "7d  hybrid: tracking error", what="error", **kw)
    _plot_mse_samples(axs[2, 0], s, "7e  pure SMC: MSE per second")
    _plot_mse_samples(axs[2, 1], h, "7f  hybrid: MSE per second")
    fig.suptitle(f"Fig. 7 equivalents, reading “{reading}”")
    return fig


@legible
def figure_tip(batches: dict, reading: str, limit_m: float | None = None):
    fig, axs = plt.subplots(1, 2, figsize=(FIGURE_WIDTH_IN, 5.0), layout="constrained")
    for ax, ref in zip(axs, ("sine", "square"), strict=True):
        _plot_tracking(ax, batches.get((reading, "hybrid", ref, False)), f"hybrid, {ref}", what="tip",
                       limit_m=limit_m)
    fig.suptitle(f"Tip deflection (not shown in the paper), reading “{reading}”")
    return fig


# --------------------------------------------------------------------------- stage
def run(ctx: StageContext) -> dict:
    """Simulate every (reading, controller, reference, noise) batch; tables and figures."""
    study = ctx.study
    plant = {r: registry.plant_for(study, f"{r}/hybrid") for r in READINGS}  # every reading has one
    models = {r: build_model(plant[r], study.disturbance, study.discretisation) for r in READINGS}
    rigids = {r: build_model(plant[r], study.disturbance, replace(study.discretisation, n_modes=0))
              for r in READINGS}
    designs = ctx.json("tables/design.json")
    batches, ctrls = run_all(study, models, designs)
    stab = {k: stability(models[k[0]], rigids[k[0]], c, study) for k, c in ctrls.items()
            if not isinstance(c, str)}
    ests = {"paper": intuitive_estimator(study.fuzzy),
            "corrected": optimal_estimator(study.fuzzy, study.disturbance, "minimax").estimator}
    cctx = {"batches": batches, "stab": stab, "study": study, "estimators": ests, "ctrls": ctrls,
            "models": models}
    out = {
        "tables/tracking.csv": tracking_table(batches),
        "tables/claims.csv": claims_table(cctx),
        "tables/controllers.csv": controllers_table(ctrls, stab),
        "tables/readings.csv": readings_table(study),
        "tables/hinf_design.csv": hinf_table(ctrls, study),
    }
    out["tables/deflection.csv"] = deflection_table(batches, plant)
    for reading in READINGS:
        lim = SMALL_DEFLECTION_FRACTION * plant[reading].L
        out[f"figures/fig6_{reading}.png"] = figure6(batches, reading, lim)
        out[f"figures/fig7_{reading}.png"] = figure7(batches, reading, lim)
        out[f"figures/tip_{reading}.png"] = figure_tip(batches, reading, lim)
    return out
