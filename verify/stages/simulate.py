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
    ``holds`` (yes/partly/no/n/a) by the rule in the ``rule`` column. The
    rules are fixed in :data:`CLAIMS` and do not look at any result.
tables/controllers.csv
    kp, kd and the constants of every controller, with the largest real part
    of the linearised closed loop over an alpha grid (rigid and N-mode).
tables/readings.csv
    Every choice of each reading with its value, source and justification.
tables/hinf_design.csv
    The synthesised H-infinity controller of the corrected reading: gains and
    gamma (LMI bound, and python-control at each vertex).
figures/fig6_<reading>.png, figures/fig7_<reading>.png, figures/tip_<reading>.png
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from design.controllers import Controller, closed_loop_linear, make_controller  # noqa: E402
from design.fuzzy import intuitive_estimator, optimal_estimator  # noqa: E402
from design.params import DiscretisationParams, Study  # noqa: E402
from design.plant import FlexibleLink, build_model  # noqa: E402
from design import registry  # noqa: E402
from design.readings import READINGS as _READING_DEFS  # noqa: E402
from design.readings import choices, reading_plant  # noqa: E402
from design.simulate import SimResult, simulate, simulate_blocks  # noqa: E402
from verify.metrics import substantiation_curve  # noqa: E402
from verify.pipeline import StageContext  # noqa: E402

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
#: The paper's out-of-range gain and its computed one (Fig. 6c, 6d).
K_OUT, K_PAPER = 2.0, 0.22

#: (label, kind, overrides per reading) of the simulated controllers.
CONTROLLERS = {
    "smc": ("smc", {"paper": {}, "corrected": {}}),
    "hinf": ("hinf", {"paper": {}, "corrected": {}}),
    "hybrid": ("hybrid", {"paper": {}, "corrected": {}}),
    "hybrid_K2": ("hybrid", {"paper": {"K_hinf": K_OUT},
                             "corrected": {"hinf_scale": K_OUT / K_PAPER}}),
}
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
    return {
        **out,
        "mean_error": float(e.mean()),
        "mean_abs_error": float(np.abs(e).mean()),
        "std_error": float(e.std()),
        "mse": float(np.mean(e**2)),
        "max_abs_error": float(np.abs(e).max()),
        "rms_torque": float(np.sqrt(np.mean(tau**2))),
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
def _verdict(flags: list[bool | None]) -> str:
    """yes if it holds at every alpha, partly if at some (or at all evaluable ones while some
    alpha could not be evaluated), no if at none, n/a if no alpha could be evaluated."""
    f = [x for x in flags if x is not None]
    if not f:
        return "n/a"
    if all(f):
        return "yes" if len(f) == len(flags) else "partly"
    return "partly" if any(f) else "no"


def _per_alpha(vals: dict[float, str]) -> str:
    return "; ".join(f"a={a:+g}: {v}" for a, v in vals.items())


def _g(x: float) -> str:
    return "diverged" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.4g}"


@dataclass(frozen=True)
class Claim:
    """A claim of Section V and the rule that decides it (fixed before any run)."""

    cid: str
    claim: str
    where: str
    paper_value: str
    rule: str
    evaluate: Callable[[dict], tuple[str, str]]
    per_alpha: bool = True


def _m(ctx: dict, reading: str, label: str, ref: str, noise: bool, alpha: float) -> dict:
    b = ctx["batches"].get((reading, label, ref, noise))
    if b is None:  # a controller this reading does not have (the optimised pair has no H-inf alone)
        return {"status": "n/a", "diverged": False}
    return metrics(b, alpha)


def _ok_result(ctx, reading, label, ref, noise):
    b = ctx["batches"].get((reading, label, ref, noise))
    return b if b is not None and b.result is not None else None


def _c_estimator(ctx, reading):
    est = ctx["estimators"][reading]
    dist = ctx["study"].disturbance
    al = np.linspace(dist.alpha_min, dist.alpha_max, 201)
    out = {}
    for w in (1.0, 0.1):
        td = np.linspace(-w, w, 4001)
        d = dist.torque(td[:, None], al[None, :])
        out[w] = float(np.max(np.abs(d - est(td)[:, None])))
    holds = "yes" if out[1.0] < 0.4 else ("partly" if out[0.1] < 0.4 else "no")
    return f"sup|d-d_hat| = {out[1.0]:.4g} (|theta_dot|<=1), {out[0.1]:.4g} (<=0.1) N m", holds


def _tracks_fail(m):  # H-inf alone "cannot track" at this alpha
    return m["diverged"] or m["mean_abs_error"] > 0.1


def _c_hinf_alone(ctx, reading):
    ms = {a: _m(ctx, reading, "hinf", "sine", False, a) for a in ALPHAS}
    if all(m["status"] != "ok" for m in ms.values()):
        return "n/a", "n/a"
    val = _per_alpha({a: _g(m["mean_abs_error"]) for a, m in ms.items()})
    return "mean|e| " + val, _verdict([_tracks_fail(m) for m in ms.values()])


def _c_k2_unstable(ctx, reading):
    s2 = ctx["stab"].get((reading, "hybrid_K2"))
    s1 = ctx["stab"].get((reading, "hybrid"))
    if s1 is None or s2 is None:
        return "n/a", "n/a"
    val = (f"max Re (rigid, alpha grid): K=0.22: {s1['max_re_rigid']:.4g}, "
           f"K=2: {s2['max_re_rigid']:.4g} 1/s")
    if s2["max_re_rigid"] < 0:
        return val, "no"
    return val, "yes" if s1["max_re_rigid"] < 0 else "partly"


def _better(m_a, m_b):
    """True if run a tracks better (lower mean|e|) than run b; diverged is worst."""
    if m_a["status"] != "ok" or m_b["status"] != "ok":
        return None
    if m_a["diverged"]:
        return False
    if m_b["diverged"]:
        return True
    return m_a["mean_abs_error"] < m_b["mean_abs_error"]


def _c_k022_better(ctx, reading):
    ms = {a: (_m(ctx, reading, "hybrid", "sine", False, a), _m(ctx, reading, "hybrid_K2", "sine",
                                                               False, a)) for a in ALPHAS}
    val = _per_alpha({a: f"{_g(x['mean_abs_error'])} vs {_g(y['mean_abs_error'])}"
                      for a, (x, y) in ms.items()})
    return "mean|e| K=0.22 vs K=2: " + val, _verdict([_better(x, y) for x, y in ms.values()])


def _late_max_abs(b: Batch, alpha: float, t0: float) -> float | None:
    rows = b.rows_of(alpha)
    if b.result.diverged[rows].any():
        return None
    e = _error(b, rows)
    return float(np.abs(e[:, b.result.t >= t0]).max())


def _c_hybrid_sine(ctx, reading):
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    if b is None:
        return "n/a", "n/a"
    v = {a: _late_max_abs(b, a, 5.0) for a in ALPHAS}
    return ("max|e| for t>=5 s " + _per_alpha({a: _g(x) for a, x in v.items()}),
            _verdict([x is not None and x < 0.1 for x in v.values()]))


def _c_hybrid_square(ctx, reading):
    b = _ok_result(ctx, reading, "hybrid", "square", False)
    if b is None:
        return "n/a", "n/a"
    t = b.result.t
    win = ((t >= 8.0) & (t < 10.0)) | ((t >= 18.0) & (t < 20.0))
    v = {}
    for a in ALPHAS:
        rows = b.rows_of(a)
        v[a] = None if b.result.diverged[rows].any() else float(np.abs(_error(b, rows)[:, win]).max())
    return ("max|e| in the 2 s before each edge " + _per_alpha({a: _g(x) for a, x in v.items()}),
            _verdict([x is not None and x < 0.05 for x in v.values()]))


def _c_torque_smooth(ctx, reading):
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    if b is None:
        return "n/a", "n/a"
    v = {}
    for a in ALPHAS:
        rows = b.rows_of(a)
        if b.result.diverged[rows].any():
            v[a] = None
            continue
        tau = b.result.tau[rows[0]]
        v[a] = float(np.abs(np.diff(tau)).max() / (tau.max() - tau.min()))
    return ("max|dtau| / range " + _per_alpha({a: _g(x) for a, x in v.items()}),
            _verdict([x is not None and x <= 0.01 for x in v.values()]))


def _c_substantiation(ctx, reading):
    b = _ok_result(ctx, reading, "hybrid", "sine", False)
    if b is None:
        return "n/a", "n/a"
    v = {}
    for a in ALPHAS:
        i = b.rows_of(a)[0]
        r = b.result
        v[a] = None if r.diverged[i] else float(substantiation_curve(r.t, r.theta[i], r.tau[i]).min())
    return ("min_t of eq. 26 " + _per_alpha({a: _g(x) for a, x in v.items()}),
            _verdict([x is not None and x >= 0.0 for x in v.values()]))


def _c_smc_vulnerable(ctx, reading):
    v, f = {}, []
    for a in ALPHAS:
        mn, mc = _m(ctx, reading, "smc", "sine", True, a), _m(ctx, reading, "smc", "sine", False, a)
        if mn["status"] != "ok" or mc["status"] != "ok":
            f.append(None)
            v[a] = "n/a"
        elif mn["diverged"] or mc["diverged"]:
            f.append(bool(mn["diverged"] and not mc["diverged"]))
            v[a] = "diverged"
        else:
            ratio = mn["mse"] / mc["mse"]
            f.append(ratio >= 2.0)
            v[a] = f"{ratio:.4g}"
    return "MSE(noise)/MSE(clean) " + _per_alpha(v), _verdict(f)


def _c_error_value(label, mean_ref, std_ref):
    def ev(ctx, reading):
        v, f = {}, []
        for a in ALPHAS:
            m = _m(ctx, reading, label, "sine", True, a)
            if m["status"] != "ok" or m["diverged"]:
                f.append(None if m["status"] != "ok" else False)
                v[a] = "diverged" if m["diverged"] else "n/a"
                continue
            v[a] = (f"{m['mean_abs_error']:.3g} +- {m['std_error']:.3g} "
                    f"(signed mean {m['mean_error']:.3g})")
            f.append(abs(m["mean_abs_error"] - mean_ref) <= 0.5 * mean_ref
                     and abs(m["std_error"] - std_ref) <= 0.5 * std_ref)
        return "mean|e| +- std(e): " + _per_alpha(v), _verdict(f)
    return ev


def _pair(ctx, reading, a, noise=True):
    return (_m(ctx, reading, "hybrid", "sine", noise, a), _m(ctx, reading, "smc", "sine", noise, a))


def _c_hybrid_lower_error(ctx, reading):
    v, f = {}, []
    for a in ALPHAS:
        h, s = _pair(ctx, reading, a)
        if h["status"] != "ok" or s["status"] != "ok":
            f.append(None)
            v[a] = "n/a"
            continue
        if h["diverged"] or s["diverged"]:
            f.append(bool(s["diverged"] and not h["diverged"]))
            v[a] = "diverged"
            continue
        v[a] = f"MSE {h['mse']:.3g} vs {s['mse']:.3g}"
        f.append(h["mse"] < s["mse"] and h["std_error"] < s["std_error"]
                 and h["mean_abs_error"] < s["mean_abs_error"])
    return "hybrid vs SMC with noise: " + _per_alpha(v), _verdict(f)


def _c_less_sensitive(ctx, reading):
    v, f = {}, []
    for a in ALPHAS:
        hn, sn = _pair(ctx, reading, a, True)
        hc, sc = _pair(ctx, reading, a, False)
        ms = (hn, sn, hc, sc)
        if any(m["status"] != "ok" for m in ms) or any(m["diverged"] for m in ms):
            f.append(None)
            v[a] = "n/a (diverged or failed)"
            continue
        dh, ds = hn["mse"] - hc["mse"], sn["mse"] - sc["mse"]
        v[a] = f"dMSE {dh:.3g} vs {ds:.3g}"
        f.append(dh < ds)
    return "hybrid vs SMC: " + _per_alpha(v), _verdict(f)


def _noise_torque_rms(ctx, reading, label, a):
    bn = _ok_result(ctx, reading, label, "sine", True)
    bc = _ok_result(ctx, reading, label, "sine", False)
    if bn is None or bc is None:
        return None
    rn, rc = bn.rows_of(a), bc.rows_of(a)
    if bn.result.diverged[rn].any() or bc.result.diverged[rc].any():
        return None
    d = bn.result.tau[rn] - bc.result.tau[rc[0]][None, :]
    return float(np.sqrt(np.mean(d**2)))


def _c_low_pass(ctx, reading):
    v, f = {}, []
    for a in ALPHAS:
        h, s = _noise_torque_rms(ctx, reading, "hybrid", a), _noise_torque_rms(ctx, reading, "smc", a)
        if h is None or s is None:
            f.append(None)
            v[a] = "n/a"
            continue
        v[a] = f"{h:.4g} vs {s:.4g} N m"
        f.append(h < s)
    return "rms noise torque hybrid vs SMC " + _per_alpha(v), _verdict(f)


def _c_robust(ctx, reading):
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


#: Every claim of Section V with its rule (fixed here, before any result is seen).
CLAIMS: tuple[Claim, ...] = (
    Claim("C01", "Fuzzy estimation error is bounded in the vicinity of the origin", "Sec. V, Fig. 6a",
          "bounded (figure)",
          "yes if sup|d - d_hat| over |theta_dot| <= 1 rad/s, alpha in [-1,1] is < 0.4 N m (the "
          "paper's k, eq. 17); partly if only over |theta_dot| <= 0.1; else no", _c_estimator, per_alpha=False),
    Claim("C02", "The linear H-infinity controller alone cannot properly stabilise/track",
          "Sec. V, Fig. 6b", "cannot track",
          "fails at alpha if diverged or mean|e| > 0.1 rad on the clean sine; yes if it fails at "
          "every alpha in {-1,0,1}, partly if at some, no if at none", _c_hinf_alone),
    Claim("C03", "||K|| <= 0.22 is required: K = 2 is outside the stabilising range",
          "eq. 30, Sec. V, Fig. 6c", "K <= 0.22",
          "yes if the linearised rigid hybrid loop (with derivative filter) is unstable at some "
          "alpha of a 41-point grid on [-1,1] with K = 2 and stable at all with K = 0.22; no if "
          "stable at all with K = 2; else partly", _c_k2_unstable, per_alpha=False),
    Claim("C04", "K = 0.22 tracks more efficiently than K = 2", "Sec. V, Fig. 6c-d",
          "K=0.22 better",
          "better at alpha = lower mean|e| on the clean sine (a diverged run is worst); yes if "
          "better at every alpha in {-1,0,1}, partly if at some, no if at none", _c_k022_better),
    Claim("C05", "The hybrid controller appropriately tracks the sinusoidal reference",
          "Sec. V, Fig. 6d", "tracks",
          "tracks at alpha if not diverged and max|e| < 0.1 rad for t >= 5 s; yes/partly/no = "
          "at all/some/no alpha in {-1,0,1}", _c_hybrid_sine),
    Claim("C06", "The hybrid controller appropriately tracks the square pulse", "Sec. V, Fig. 6e",
          "tracks",
          "tracks at alpha if not diverged and |e| < 0.05 rad in [8,10) s and [18,20) s (the 2 s "
          "before each edge); yes/partly/no = at all/some/no alpha", _c_hybrid_square),
    Claim("C07", "The total torque changes smoothly without drastic switching", "Sec. V, Fig. 6f",
          "smooth",
          "smooth at alpha if max_k |tau_k+1 - tau_k| <= 1 % of (max tau - min tau) on the clean "
          "sine at the sample rate; yes/partly/no = at all/some/no alpha", _c_torque_smooth),
    Claim("C08", "The stability substantiation curve (eq. 26, M = 1) is positive", "Sec. V, Fig. 6g",
          "positive, growing",
          "positive at alpha if not diverged and int_0^t (theta^2 + tau^2) - theta^2/2 >= 0 at "
          "every sample (hybrid, clean sine); yes/partly/no = at all/some/no alpha. Positivity of "
          "this curve is not a stability certificate", _c_substantiation),
    Claim("C09", "Pure SMC is vulnerable to noise", "Sec. V, Fig. 7a", "vulnerable",
          "vulnerable at alpha if the noise at least doubles the MSE of pure SMC on the sine; "
          "yes/partly/no = at all/some/no alpha", _c_smc_vulnerable),
    Claim("C10", "Pure SMC tracking error with noise is 0.04 +- 0.03", "Sec. V text",
          "0.04 +- 0.03",
          "matches at alpha if |mean|e| - 0.04| <= 0.02 and |std(e) - 0.03| <= 0.015 (within "
          "50 %), pooled seeds; yes/partly/no = at all/some/no alpha",
          _c_error_value("smc", 0.04, 0.03)),
    Claim("C11", "Hybrid tracking error with noise is 0.02 +- 0.01", "Sec. V text", "0.02 +- 0.01",
          "matches at alpha if |mean|e| - 0.02| <= 0.01 and |std(e) - 0.01| <= 0.005 (within "
          "50 %), pooled seeds; yes/partly/no = at all/some/no alpha",
          _c_error_value("hybrid", 0.02, 0.01)),
    Claim("C12", "With noise the hybrid has less error (mean, std, MSE) than pure SMC",
          "Sec. V, Fig. 7c-f", "hybrid lower",
          "at alpha if mean|e|, std(e) and MSE are all lower for the hybrid (pooled seeds; a "
          "diverged SMC with a finite hybrid counts as lower); yes/partly/no over alpha",
          _c_hybrid_lower_error),
    Claim("C13", "The hybrid is less sensitive to noise than pure SMC", "Sec. V, Fig. 7a-b",
          "less sensitive",
          "at alpha if MSE(noise) - MSE(clean) is smaller for the hybrid; yes/partly/no over alpha",
          _c_less_sensitive),
    Claim("C14", "The hybrid acts like a low-pass filter on the noise", "Sec. V text",
          "low-pass",
          "at alpha if rms(tau_noise - tau_clean) is smaller for the hybrid than for pure SMC; "
          "yes/partly/no over alpha", _c_low_pass),
    Claim("C15", "K = 0.22 is a robust gain: the hybrid is stable for all alpha in [-1, 1]",
          "eq. 30, Sec. V", "stable",
          "yes if the linearised rigid hybrid loop is stable on a 41-point alpha grid and no "
          "simulated hybrid run (sine, square, clean) diverges; partly if one of the two; else no",
          _c_robust, per_alpha=False),
)


#: Appended to every per-alpha rule: how an alpha that cannot be evaluated is counted.
NA_NOTE = (" [an alpha that cannot be evaluated (diverged or failed run) counts as missing: "
           "the verdict is then at most partly]")


def claims_table(ctx: dict) -> pd.DataFrame:
    rows = []
    for c in CLAIMS:
        rule = c.rule + (NA_NOTE if c.per_alpha else "")
        row = {"claim_id": c.cid, "claim": c.claim, "where": c.where, "paper_value": c.paper_value,
               "rule": rule}
        for reading in READINGS:
            try:
                val, holds = c.evaluate(ctx, reading)
            except Exception as exc:  # a claim that cannot be evaluated is a row, not a crash
                val, holds = f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200], "n/a"
            row[f"ours_{reading}"] = val
            row[f"holds_{reading}"] = holds
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- figures
_ALPHA_STYLE = {-1.0: ("tab:red", "alpha = -1"), 1.0: ("tab:blue", "alpha = +1")}
_STEP = 10  # plot every 10th sample


def _plot_tracking(ax, b: Batch | None, title: str, *, what: str = "theta") -> None:
    ax.set_title(title, fontsize=9)
    if b is None or b.result is None:
        ax.text(0.5, 0.5, "not available", ha="center", transform=ax.transAxes)
        return
    r = b.result
    t = r.t[::_STEP]
    if what == "theta":
        ax.plot(t, r.theta_ref[::_STEP], "k--", lw=1.0, label="theta_d")
    for a in FIG_ALPHAS:
        i = b.rows_of(a)[0]
        col, lab = _ALPHA_STYLE[a]
        if r.diverged[i]:
            lab += f" (diverged at {r.t_diverged[i]:.3g} s)"
        if what == "theta":
            y = r.theta[i]
        elif what == "error":
            y = r.theta_ref - r.theta[i]
        elif what == "tau":
            y = r.tau[i]
        elif what == "tip":
            y = r.tip[i]
        elif what == "eq26":
            y = substantiation_curve(r.t, r.theta[i], r.tau[i])
        ax.plot(t, y[::_STEP], color=col, lw=0.9, label=lab)
    ax.set_xlabel("t [s]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, loc="best")
    ax.grid(alpha=0.3)


def _plot_mse_samples(ax, b: Batch | None, title: str) -> None:
    ax.set_title(title, fontsize=9)
    if b is None or b.result is None:
        ax.text(0.5, 0.5, "not available", ha="center", transform=ax.transAxes)
        return
    r = b.result
    n_win = int(round(r.t[-1]))
    edges = np.searchsorted(r.t, np.arange(n_win + 1))
    for a in FIG_ALPHAS:
        col, lab = _ALPHA_STYLE[a]
        rows = b.rows_of(a)
        e = r.theta_ref[None, :] - r.theta[rows]
        mse = np.array([[np.mean(e[s, edges[j]:edges[j + 1]] ** 2) for j in range(n_win)]
                        for s in range(rows.size)])
        centres = np.arange(n_win) + 0.5
        for s in range(rows.size):
            ax.plot(centres, mse[s], ".", color=col, ms=2, alpha=0.5)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows of diverged seeds
            mean = np.nanmean(mse, axis=0)
        ax.plot(centres, mean, "-", color=col, lw=1.0,
                label=f"{lab}: mean over {rows.size} seeds")
    ax.set_yscale("log")
    ax.set_xlabel("t [s] (1 s windows)", fontsize=8)
    ax.set_ylabel("MSE [rad^2]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)


def figure6(batches: dict, reading: str):
    fig, axs = plt.subplots(3, 2, figsize=(10, 10))
    g = batches.get
    _plot_tracking(axs[0, 0], g((reading, "hinf", "sine", False)), "6b  H-inf alone, sine")
    _plot_tracking(axs[0, 1], g((reading, "hybrid_K2", "sine", False)),
                   "6c  hybrid, K = 2" + (" (synthesised x 2/0.22)" if reading == "corrected" else ""))
    _plot_tracking(axs[1, 0], g((reading, "hybrid", "sine", False)), "6d  hybrid, K = 0.22, sine"
                   if reading == "paper" else "6d  hybrid, sine")
    _plot_tracking(axs[1, 1], g((reading, "hybrid", "square", False)), "6e  hybrid, square pulse")
    _plot_tracking(axs[2, 0], g((reading, "hybrid", "sine", False)), "6f  total torque [N m]",
                   what="tau")
    _plot_tracking(axs[2, 1], g((reading, "hybrid", "sine", False)),
                   "6g  eq. 26: int(theta^2 + tau^2) - theta^2/2", what="eq26")
    fig.suptitle(f"Fig. 6 equivalents, reading '{reading}' (theta [rad])", fontsize=11)
    fig.tight_layout()
    return fig


def figure7(batches: dict, reading: str):
    fig, axs = plt.subplots(3, 2, figsize=(10, 10))
    s = batches.get((reading, "smc", "sine", True))
    h = batches.get((reading, "hybrid", "sine", True))
    _plot_tracking(axs[0, 0], s, "7a  pure SMC with noise (seed 0)")
    _plot_tracking(axs[0, 1], h, "7b  hybrid with noise (seed 0)")
    _plot_tracking(axs[1, 0], s, "7c  pure SMC error e [rad]", what="error")
    _plot_tracking(axs[1, 1], h, "7d  hybrid error e [rad]", what="error")
    _plot_mse_samples(axs[2, 0], s, "7e  pure SMC: MSE samples")
    _plot_mse_samples(axs[2, 1], h, "7f  hybrid: MSE samples")
    fig.suptitle(f"Fig. 7 equivalents, reading '{reading}'", fontsize=11)
    fig.tight_layout()
    return fig


def figure_tip(batches: dict, reading: str):
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    _plot_tracking(axs[0], batches.get((reading, "hybrid", "sine", False)),
                   "hybrid, sine: tip deflection w(L, t) [m]", what="tip")
    _plot_tracking(axs[1], batches.get((reading, "hybrid", "square", False)),
                   "hybrid, square: tip deflection w(L, t) [m]", what="tip")
    fig.suptitle(f"Tip deflection (not shown in the paper), reading '{reading}'", fontsize=11)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- stage
def run(ctx: StageContext) -> dict:
    """Simulate every (reading, controller, reference, noise) batch; tables and figures."""
    study = ctx.study
    plant = {r: reading_plant(study, "corrected" if r == "optimised" else r) for r in READINGS}
    models = {r: build_model(plant[r], study.disturbance, study.discretisation) for r in READINGS}
    rigids = {r: build_model(plant[r], study.disturbance, DiscretisationParams(
        n_elements=study.discretisation.n_elements, n_modes=0)) for r in READINGS}
    designs = ctx.json("tables/design.json")
    batches, ctrls = run_all(study, models, designs)
    stab = {k: stability(models[k[0]], rigids[k[0]], c, study) for k, c in ctrls.items()
            if not isinstance(c, str)}
    ests = {"paper": intuitive_estimator(study.fuzzy),
            "corrected": optimal_estimator(study.fuzzy, study.disturbance, "minimax").estimator}
    cctx = {"batches": batches, "stab": stab, "study": study, "estimators": ests}
    out = {
        "tables/tracking.csv": tracking_table(batches),
        "tables/claims.csv": claims_table(cctx),
        "tables/controllers.csv": controllers_table(ctrls, stab),
        "tables/readings.csv": readings_table(study),
        "tables/hinf_design.csv": hinf_table(ctrls, study),
    }
    for reading in READINGS:
        out[f"figures/fig6_{reading}.png"] = figure6(batches, reading)
        out[f"figures/fig7_{reading}.png"] = figure7(batches, reading)
        out[f"figures/tip_{reading}.png"] = figure_tip(batches, reading)
    return out
