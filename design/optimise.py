"""Tuning any controller family on the design model of the loop that runs (issue 18).

The problem, the same for every family (:mod:`design.families`):

    minimise   mean over the (reference, noise reading) cells of  max over alpha of  metric
    subject to, at every alpha of the grid and under each noise reading:
               spectral radius of the sampled loop <= exp(-decay_margin h)  (at rest and along the
                                                          sine: design.sampled_loop)
               rms torque the noise causes <= torque_rms_max,  rms hub rate <= rate_rms_max
               |tau_fb| <= torque_peak_max and |theta_dot| <= rate_peak_max along a unit step
               Re T(j w) - rho_min |T(j w)|^2 + nu >= 0 on a frequency grid, T = w -> theta_dot
                                                         (the linear families: design.passivity)
    over       the family's variables in their bounds (log scale)

with the metric and every constraint value from :mod:`design.sampled_loop` (exact for the
linearised sampled loop; casadi AD gives exact derivatives). The max over alpha is an
epigraph: one variable t_c per cell and ``metric(alpha, c) <= t_c``. IPOPT (limited-memory
Hessian) runs to its tolerance; its status, iterations and final KKT residuals are part of
the result. A family that is not differentiable (mixsyn) is tuned by Nelder-Mead on the same
objective with the constraints as an exact penalty (scipy; its status says so).

The alpha grid is refined by exchange (as in semi-infinite programming): the optimum on the
grid is checked on ``check_alphas``; where a constraint or a cell's metric there is worse
than on the grid, that alpha joins the grid and the problem is solved again from the last
point (at most :data:`MAX_EXCHANGES` times). The QSR condition's frequency grid is refined the
same way: the optimum is checked on a dense grid, and the dense grid's points around a dip below
zero (:data:`DIP_WINDOW` on each side) join the design grid.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.optimize

from design import interrupts
from design.adaptive import learning_torque
from design.casadi_linalg import zoh
from design.families import Family, FamilyContext, describing_gain, numeric_matrices
from design.inverse import inverse_feedforward
from design.params import SimulationParams
from design.passivity import CHECK_FREQUENCIES, FREQUENCIES, loop_rate_matrices, qsr_floor, qsr_rows
from design.plant import FlexibleLink
from design.sampled_loop import LoopGrid, loop_prediction, plant_sampling

__all__ = ["Limits", "DesignProblem", "Design", "DesignError", "CELLS", "solve", "predict",
           "MAX_EXCHANGES", "ipopt_minimise", "problem_for", "worst_noise", "noise_key"]

#: The (reference, noise reading) cells of the objective, in order.
CELLS = (("sine", "theta"), ("sine", "torque"), ("square", "theta"), ("square", "torque"))
#: Rounds of the alpha exchange.
MAX_EXCHANGES = 3
#: A check-grid value worse than the grid's by this relative amount brings its alpha in.
EXCHANGE_TOL = 2e-3
#: Scale of the objective [rad] (IPOPT sees O(1) numbers).
METRIC_SCALE = 0.05


class DesignError(RuntimeError):
    """No design satisfies the constraints (the message names them), or the solver failed."""


@dataclass(frozen=True)
class Limits:
    """The constraints every family is held to (the config's ``[design]`` limits)."""

    torque_rms_max: float
    rate_rms_max: float
    torque_peak_max: float
    rate_peak_max: float
    decay_margin: float


@dataclass(frozen=True)
class DesignProblem:
    """One family's tuning problem.

    Attributes
    ----------
    label : str
        Registry label of the result.
    family : Family
    feedforward : str
        ``"midrange"`` or ``"known"`` (:mod:`design.sampled_loop`).
    bounds, start : dict
        variable -> (lo, hi) and variable -> value.
    alphas : tuple of float
        The starting alpha grid.
    check_alphas : tuple of float
        The grid the exchange checks.
    limits : Limits
    metric_start_s : float
    max_iter : int
    tol : float
    feedforward_model : str
        ``"inverse"``: the reference is fed forward through the inverse of the model the problem
        is solved on (:mod:`design.inverse`, built with the design model's sampling); ``"rigid"``:
        ``J theta_d''`` (``design.feedforward_model``; the paper's structure has its own).
    startup : design.startup.StartUp or None
        The controller's start-up trajectory (:mod:`design.startup`; the linear designs').
    learning : design.adaptive.EKFParams or None
        The adaptive designs' estimator: with a start-up, the model carries the feedforward's
        torque error while it learns alpha (:func:`design.adaptive.learning_torque`).
    qsr : tuple
        ``(rho_min, nu)`` of the QSR condition of :mod:`design.passivity` (``design.qsr_rho_min``
        [N m s/rad], ``certificates.qsr_nu`` [rad/(N m s)]): its floor is predicted; empty: not
        evaluated (the paper structure, whose certified loop is not the family's linearisation).
    qsr_imposed : bool
        Whether the design must meet it (``design.<family>.qsr``).
    """

    label: str
    family: Family
    feedforward: str
    bounds: dict
    start: dict
    alphas: tuple
    check_alphas: tuple
    limits: Limits
    metric_start_s: float
    max_iter: int = 300
    tol: float = 1e-8
    weights: tuple = (1.0, 1.0, 1.0, 1.0)
    constants: tuple = ()
    estimator: object = None
    feedforward_model: str = "rigid"
    startup: object = None
    learning: object = None
    qsr: tuple = ()
    qsr_imposed: bool = False


@dataclass(frozen=True)
class Design:
    """A tuned controller and how it was found.

    Attributes
    ----------
    problem : DesignProblem
    values : dict
        variable -> value.
    status : str
        IPOPT's return status (or the derivative-free method's).
    iterations : int
    kkt : dict
        ``dual_infeasibility``, ``constraint_violation`` at the end (IPOPT's scaled values).
    cells : dict
        (reference, reading) -> worst metric over the final grid [rad].
    predictions : dict
        alpha -> dict of every predicted quantity (check grid included).
    alphas : tuple
        The final alpha grid.
    active : tuple of str
        Constraints within 1 % of their bound at the optimum, and bounds reached.
    seconds : float
    """

    problem: DesignProblem
    values: dict
    status: str
    iterations: int
    kkt: dict
    cells: dict
    predictions: dict
    alphas: tuple
    active: tuple
    seconds: float = 0.0
    exchanges: int = 0
    notes: tuple = field(default_factory=tuple)

    @property
    def objective(self) -> float:
        """Mean over the cells of the worst metric [rad]."""
        return float(np.mean([self.cells[c] for c in CELLS]))


#: The references the learning model runs the estimator on (design.adaptive.learning_torque).
LEARNING_REFERENCES = ("sine", "square")


@functools.lru_cache(maxsize=64)
def _learned(ekf, dist, alphas: tuple, startup, n: int) -> np.ndarray:
    # the estimator's run is a pure function of its arguments and costs seconds (a Python loop
    # over the horizon): the designs of one process share it
    err = learning_torque(ekf, dist, alphas, LEARNING_REFERENCES, startup, n)
    err.flags.writeable = False
    return err


# --------------------------------------------------------------------------- the model per alpha
@dataclass
class _Context:
    model: FlexibleLink
    sim: SimulationParams
    grid: LoopGrid
    fctx: FamilyContext
    J: float
    samplings: dict = field(default_factory=dict)

    estimator: object = None
    predictors: dict = field(default_factory=dict)
    inverse: object = None
    startup: object = None
    learning: object = None
    alphas: tuple = ()
    learned: dict = field(default_factory=dict)

    def predictor(self, alpha: float, feedforward: str, shapes: tuple, repeated: bool = False) -> ca.Function:
        """(Ak, Bk, Ck, Dk) -> (predictions, peak torque, peak rate) at ``alpha``, built once.

        ``repeated``: the function will be evaluated many times (the derivative-free search), so
        its repeated loop pieces are shared first (casadi's common-subexpression elimination).
        The elimination costs 0.12-0.28 s per predictor on the paper study and saves 3-5 ms per
        evaluation, so it pays from some 50-100 evaluations on: not for the few of a gradient-based
        design. It gives the same numbers to the bit: it only merges identical subexpressions."""
        key = (round(float(alpha), 12), feedforward, shapes)
        cached = self.predictors.get(key)
        if cached is None or (repeated and not cached[1]):
            syms = [ca.MX.sym(n, *sh) for n, sh in zip(("Ak", "Bk", "Ck", "Dk"), shapes, strict=True)]
            vec, pt, prate, _ = _predict_expr(self, float(alpha), tuple(syms), feedforward)
            sizes = [int(vec.numel()), int(pt.numel()), int(prate.numel())]
            out = ca.vertcat(vec, pt, prate)
            if repeated:
                out = ca.cse(out)
            parts = ca.vertsplit(out, [0, sizes[0], sizes[0] + sizes[1], sum(sizes)])
            self.predictors[key] = (ca.Function("predict", syms, parts), repeated)
        return self.predictors[key][0]

    def sampling(self, alpha: float):
        key = round(float(alpha), 12)
        if key not in self.samplings:
            ffs = ("midrange", "known") + (("fuzzy",) if self.estimator is not None else ())
            self.samplings[key] = plant_sampling(self.model, key, self.grid.h, self.J, ffs, self.estimator,
                                                 self.inverse, self.startup, self.learning_at(key),
                                                 self.grid.end + 1)
        return self.samplings[key]

    def learning_at(self, alpha: float) -> dict | None:
        """reference -> the torque error of learning alpha (None without the learning model); the
        problem's alphas in one batch of the estimator the first time."""
        if self.learning is None or self.startup is None:
            return None
        if alpha not in self.learned:
            batch = tuple(sorted({alpha, *(round(float(a), 12) for a in self.alphas)} - set(self.learned)))
            err = _learned(self.learning, self.model.disturbance, batch, self.startup, self.grid.end + 1)
            for a, e in zip(batch, err, strict=True):
                self.learned[a] = dict(zip(LEARNING_REFERENCES, e, strict=True))
        return self.learned[alpha]


_OUTPUTS = ("radius",) + tuple(f"metric_{r}_{n}" for r, n in CELLS) + tuple(
    f"{q}_{n}" for n in ("theta", "torque") for q in ("rms_tau", "rms_rate", "rms_e")) + (
    "clean_sine", "clean_square") + tuple(
    f"{q}_sine_{n}" for n in ("theta", "torque") for q in ("rms_tau", "rms_rate", "rms_e"))
# The rms noise quantities: ``<q>_<reading>`` in the loop at rest (the square pulse's),
# ``<q>_sine_<reading>`` in the loop along the sine (design.sampled_loop); a budget holds for both.


def _predict_expr(ctx: _Context, alpha: float, mats, feedforward: str, extra_rows=None):
    """Every prediction at ``alpha`` for discrete controller matrices ``mats``: (named scalars
    in :data:`_OUTPUTS` order as one column, peak torque vector, peak rate vector, the prediction)."""
    pr = loop_prediction(ctx.sampling(alpha), mats, ctx.grid, ctx.sim, feedforward, extra_rows=extra_rows)
    vals = [pr.radius] + [pr.metric[c] for c in CELLS]
    for n in ("theta", "torque"):
        vals += [pr.noise[n]["rms_tau"], pr.noise[n]["rms_rate"], pr.noise[n]["rms_e"]]
    vals += [pr.clean["sine"], pr.clean["square"]]
    for n in ("theta", "torque"):
        ns = pr.noise_sine.get(n, pr.noise[n])
        vals += [ns["rms_tau"], ns["rms_rate"], ns["rms_e"]]
    return ca.vertcat(*vals), pr.peak_tau, pr.peak_rate, pr


def _discrete(fam: Family, v, ctx: _Context, problem: DesignProblem):
    """(the ZOH discretisation (Ad, Bd, Cc, Dc), the continuous controller (Ac, Bc, Cc, Dc))."""
    Ac, Bc, Cc, Dc = fam.matrices(v, ctx.fctx)
    lo = {k: b[0] for k, b in problem.bounds.items()}
    hi = {k: b[1] for k, b in problem.bounds.items()}
    Ad, Bd = zoh(Ac, Bc, ctx.grid.h, fam.norm_bound(hi, lo, ctx.fctx))
    return (Ad, Bd, Cc, Dc), (Ac, Bc, Cc, Dc)


def _rate_loop(ctx: _Context, alpha: float, cmats):
    """The loop w -> theta_dot at ``alpha`` with the continuous controller ``cmats``."""
    m = ctx.model
    return loop_rate_matrices(m.A(float(alpha)), m.G, m.C[0], m.C[1], cmats, float(ctx.sim.derivative_tau))


def _qsr_prediction(ctx: _Context, problem: DesignProblem, alpha: float, cmats) -> dict:
    """The QSR condition's floor on the dense grid, its frequency, and (imposed) its violation in
    units of nu."""
    rho, nu = problem.qsr
    Acl, Bcl, Ccl = _rate_loop(ctx, alpha, tuple(np.atleast_2d(np.asarray(m, float)) for m in cmats))
    floor, w = qsr_floor(np.array(ca.evalf(Acl)), Bcl, Ccl, rho, nu)
    out = {"qsr_floor": floor, "qsr_omega": w}
    if problem.qsr_imposed:
        out["qsr_violation"] = -floor / nu
    return out


def _numeric_discrete(fam: Family, values: dict, ctx: _Context, cmats=None):
    """The ZOH discretisation (Ad, Bd, Cc, Dc) of the design ``values``; ``cmats``: their
    continuous controller (Ac, Bc, Cc, Dc) when already built -- it must be that of ``values``
    (not checked). A synthesis such as mixsyn's is the cost of a derivative-free step: built
    once per point, not once for each use."""
    Ac, Bc, Cc, Dc = numeric_matrices(fam, values, ctx.fctx) if cmats is None else cmats
    n, m = Bc.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = Ac * ctx.grid.h, Bc * ctx.grid.h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:], Cc, Dc


def _windows(ws: list[float]) -> list[tuple[float, float]]:
    """Sorted frequencies grouped into runs of neighbours (ratio < 1.05): (first, last) of each."""
    out: list[list[float]] = []
    for w in sorted(ws):
        if out and w / out[-1][1] < 1.05:
            out[-1][1] = w
        else:
            out.append([w, w])
    return [(a, b) for a, b in out]


#: Points of the dense grid on each side of a dip that join the design grid.
DIP_WINDOW = 3


def _around(w: float) -> list[float]:
    """The dense check grid's frequencies within :data:`DIP_WINDOW` points of ``w``."""
    grid = np.asarray(CHECK_FREQUENCIES)
    k = int(np.argmin(np.abs(grid - w)))
    return [float(x) for x in grid[max(0, k - DIP_WINDOW): k + DIP_WINDOW + 1]]


def noise_key(q: str, reference: str, reading: str) -> str:
    """The prediction's key of ``q`` (``"rms_tau"``, ``"rms_rate"`` or ``"rms_e"``) in the loop the
    noise meets on ``reference``: along the sine for the sine, at rest for the square pulse."""
    return f"{q}_sine_{reading}" if reference == "sine" else f"{q}_{reading}"


def worst_noise(pred: dict, q: str, reading: str) -> float:
    """The larger of ``q`` (``"rms_tau"`` or ``"rms_rate"``) in the loop at rest and along the
    sine: what the budget is held to."""
    return max(pred[noise_key(q, "square", reading)], pred[noise_key(q, "sine", reading)])


def _named(vec: np.ndarray, pt: np.ndarray, prate: np.ndarray) -> dict:
    out = dict(zip(_OUTPUTS, (float(x) for x in vec), strict=True))
    out["peak_tau"] = float(np.max(np.abs(pt)))
    out["peak_rate"] = float(np.max(np.abs(prate)))
    return out


def predict(problem: DesignProblem, values: dict, model: FlexibleLink, sim: SimulationParams,
            alphas, J: float) -> dict:
    """The design model's predictions for ``values`` at each alpha: alpha -> dict."""
    ctx = _make_context(problem, model, sim, J)
    cmats = numeric_matrices(problem.family, values, ctx.fctx)
    return _evaluate(ctx, problem, _numeric_discrete(problem.family, values, ctx, cmats), alphas, cmats)


def _evaluate(ctx: _Context, problem: DesignProblem, mats, alphas, cmats=None, repeated: bool = False) -> dict:
    """alpha -> predictions of the discrete controller ``mats`` (and, given the continuous
    ``cmats`` of a problem with the QSR condition, its floor: :func:`_qsr_prediction`);
    ``repeated``: :meth:`_Context.predictor`'s."""
    out = {}
    mats = tuple(np.atleast_2d(np.asarray(m, dtype=float)) for m in mats)
    shapes = tuple(m.shape for m in mats)
    for a in alphas:
        vec, pt, prate = ctx.predictor(float(a), problem.feedforward, shapes, repeated)(*mats)
        out[float(a)] = _named(np.array(vec).ravel(), np.array(pt).ravel(), np.array(prate).ravel())
        if problem.qsr and cmats is not None:
            out[float(a)].update(_qsr_prediction(ctx, problem, float(a), cmats))
    return out


def _make_context(problem: DesignProblem, model: FlexibleLink, sim: SimulationParams, J: float) -> _Context:
    grid = LoopGrid.from_simulation(sim, problem.metric_start_s)
    d = model.disturbance
    alpha0 = 0.5 * (d.alpha_min + d.alpha_max)
    fctx = FamilyContext.of(model, alpha0, sim.power_of("theta"), grid.h, J)
    fctx = replace(fctx, constants=tuple(problem.constants))
    inverse = inverse_feedforward(model, grid.h) if problem.feedforward_model == "inverse" else None
    return _Context(model, sim, grid, fctx, J, estimator=problem.estimator, inverse=inverse,
                    startup=problem.startup, learning=problem.learning,
                    alphas=tuple(problem.alphas) + tuple(problem.check_alphas))


# --------------------------------------------------------------------------- constraints
def _constraint_rows(vec, pt, prate, t, lim: Limits, h: float):
    """(g, lbg, ubg) at one alpha, every row scaled to O(1) with bound 0 (or +-1 for peaks)."""
    idx = {k: i for i, k in enumerate(_OUTPUTS)}
    g, lb, ub = [], [], []
    for i, c in enumerate(CELLS):
        g.append(vec[idx[f"metric_{c[0]}_{c[1]}"]] / t[i] - 1.0)
    g.append(ca.log(vec[idx["radius"]]) / h / _decay_scale(lim) + (1.0 if lim.decay_margin > 0 else 0.0))
    for n in ("theta", "torque"):
        for where in ("", "sine_"):
            g.append(vec[idx[f"rms_tau_{where}{n}"]] / lim.torque_rms_max - 1.0)
            g.append(vec[idx[f"rms_rate_{where}{n}"]] / lim.rate_rms_max - 1.0)
    lb += [-math.inf] * len(g)
    ub += [0.0] * len(g)
    g.append(pt / lim.torque_peak_max)
    g.append(prate / lim.rate_peak_max)
    npk = int(pt.shape[0])
    lb += [-1.0] * (2 * npk)
    ub += [1.0] * (2 * npk)
    return g, lb, ub


def _decay_scale(lim: Limits) -> float:
    """The decay constraint's scale [1/s]: its margin, or 1 when the margin is 0 (then the
    constraint is ln(radius) / h <= 0, Schur stability)."""
    return lim.decay_margin if lim.decay_margin > 0 else 1.0


def _violations(pred: dict, lim: Limits, h: float) -> dict:
    """Relative violation (> 0) of each constraint at one alpha's predictions."""
    decay = (math.log(pred["radius"]) / h / _decay_scale(lim) + (1.0 if lim.decay_margin > 0 else 0.0)
             if pred["radius"] > 0 else -1.0)  # radius 0: every mode dies in finitely many samples
    return {
        "decay_margin": decay,
        "torque_rms_theta": worst_noise(pred, "rms_tau", "theta") / lim.torque_rms_max - 1.0,
        "torque_rms_torque": worst_noise(pred, "rms_tau", "torque") / lim.torque_rms_max - 1.0,
        "rate_rms_theta": worst_noise(pred, "rms_rate", "theta") / lim.rate_rms_max - 1.0,
        "rate_rms_torque": worst_noise(pred, "rms_rate", "torque") / lim.rate_rms_max - 1.0,
        "torque_peak": pred["peak_tau"] / lim.torque_peak_max - 1.0,
        "rate_peak": pred["peak_rate"] / lim.rate_peak_max - 1.0,
        **({"qsr_passivity": pred["qsr_violation"]} if "qsr_violation" in pred else {}),
    }


def _sliding_row(fam: Family, v):
    """{"S": row} for the paper structure: the noise part of S = e_dot + lam e from the
    observer's estimates, -(lam theta_hat + omega_hat), on the controller's states."""
    if fam.name not in ("smc", "hybrid"):
        return None
    lam = v[0]
    parts = [-lam, -1.0] + ([0.0] if fam.name == "hybrid" else [])
    return {"S": ca.horzcat(*parts)}


# --------------------------------------------------------------------------- solving
#: Variables optimised on a linear scale through z = log(x + shift) (they may be <= 0): none yet.
LINEAR: dict[str, float] = {}


def _from_z(name, z, xp=np):
    return xp.exp(z) - LINEAR[name] if name in LINEAR else xp.exp(z)


def _to_z(name, x):
    return math.log(x + LINEAR[name]) if name in LINEAR else math.log(x)

def _solve_ipopt(problem: DesignProblem, ctx: _Context, alphas, z0: np.ndarray, t0: np.ndarray,
                 frequencies=FREQUENCIES):
    fam = problem.family
    names = fam.variables
    z = ca.MX.sym("z", len(names))
    t = ca.MX.sym("t", len(CELLS))
    v = [_from_z(k, z[i], ca) for i, k in enumerate(names)]
    mats, cmats = _discrete(fam, v, ctx, problem)
    extra = _sliding_row(fam, v)
    g, lbg, ubg, s2 = [], [], [], []
    for a in alphas:
        vec, pt, prate, pr = _predict_expr(ctx, float(a), mats, problem.feedforward, extra)
        gi, lb, ub = _constraint_rows(vec, pt, prate, t, problem.limits, ctx.grid.h)
        g += gi
        lbg += lb
        ubg += ub
        if extra:
            s2.append(pr.noise["theta"]["S"] ** 2)
        if problem.qsr and problem.qsr_imposed:  # floor / nu >= 0 at each frequency
            rho, nu = problem.qsr
            rows = qsr_rows(*_rate_loop(ctx, a, cmats), rho, nu, frequencies)
            g.append(-rows / nu)
            lbg += [-math.inf] * int(rows.numel())
            ubg += [0.0] * int(rows.numel())
    if extra:
        # the describing-function fixed point: g_eq is the gain the switching term shows at the
        # rms sliding variable the angle noise causes (mean square over the alpha grid)
        sig = ca.sqrt(sum(s2) / len(s2))
        g.append(ca.log(v[-1]) - ca.log(describing_gain(v, sig, ctx.fctx, fam.name == "hybrid")))
        lbg.append(0.0)
        ubg.append(0.0)
    w = ca.vertcat(z, t)
    wts = ca.DM(problem.weights)
    f = ca.dot(wts, t) / (float(np.sum(problem.weights)) * METRIC_SCALE)
    lo = np.array([_to_z(k, problem.bounds[k][0]) for k in names])
    hi = np.array([_to_z(k, problem.bounds[k][1]) for k in names])
    x0 = np.concatenate([np.clip(z0, lo, hi), t0])
    # one expression graph for the objective and the constraints with every repeated subexpression
    # shared (casadi's common-subexpression elimination): the alphas and readings build the same
    # loop pieces; 15-25 % less time per IPOPT iteration, the same iterates
    fg = ca.cse(ca.vertcat(f, *g))
    f, gg = fg[0], fg[1:]
    x, status, iters, kkt = ipopt_minimise(
        f, gg, w, x0, np.concatenate([lo, np.full(len(CELLS), 1e-6)]),
        np.concatenate([hi, np.full(len(CELLS), 1e3)]), np.array(lbg), np.array(ubg),
        max_iter=problem.max_iter, tol=problem.tol, name=f"design_{fam.name}")
    return x[: len(names)], x[len(names):], status, iters, kkt


def ipopt_minimise(f, g, x, x0, lbx, ubx, lbg, ubg, *, max_iter: int = 300, tol: float = 1e-8,
                   name: str = "nlp"):
    """IPOPT (limited-memory Hessian, casadi's exact first derivatives) on min f(x), lbg <= g(x) <= ubg.

    Returns
    -------
    (x, status, iterations, kkt)
        The last iterate, IPOPT's return status, its iteration count and its final scaled KKT
        residuals (``dual_infeasibility``, ``constraint_violation``).
    """
    nlp = {"x": x, "f": f, "g": g}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": int(max_iter),
            "ipopt.tol": float(tol), "ipopt.acceptable_tol": 1e-6,
            "show_eval_warnings": False}  # NaN trial points are IPOPT's to reject, not a log line each
    # interruptible: run in a worker thread, stopped at its next iteration once abandoned
    solver = interrupts.IpoptSolver(name, nlp, opts)
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    st = solver.stats()
    it = st.get("iterations", {})
    kkt = {"dual_infeasibility": float(it["inf_du"][-1]) if it.get("inf_du") else math.nan,
           "constraint_violation": float(it["inf_pr"][-1]) if it.get("inf_pr") else math.nan}
    return (np.asarray(sol["x"]).ravel(), str(st.get("return_status", "unknown")),
            int(st.get("iter_count", -1)), kkt)


def _penalised(problem: DesignProblem, ctx: _Context, alphas):
    """z (log values) -> (objective + penalty, predictions) for the derivative-free path."""
    fam = problem.family
    names = fam.variables
    cache = {}

    def f(z):
        key = tuple(np.round(z, 12))
        if key in cache:
            return cache[key][0]
        vals = dict(zip(names, np.exp(z), strict=True))
        try:
            cmats = numeric_matrices(fam, vals, ctx.fctx)
            mats = _numeric_discrete(fam, vals, ctx, cmats)
            if not all(np.all(np.isfinite(m)) for m in mats):
                # a synthesis that returns a non-finite controller (mixsyn near a singular
                # weighting): no design there, as a stabilisation failure is
                raise ArithmeticError("non-finite controller")
            preds = _evaluate(ctx, problem, mats, alphas, cmats, repeated=True)
        except (ValueError, np.linalg.LinAlgError, ArithmeticError):
            cache[key] = (1e6, None)
            return 1e6
        worst = [max(p[f"metric_{r}_{n}"] for p in preds.values()) for r, n in CELLS]
        pen = sum(max(0.0, v) for p in preds.values() for v in _violations(p, problem.limits, ctx.grid.h).values())
        val = float(np.dot(problem.weights, worst) / np.sum(problem.weights)) / METRIC_SCALE + 1e3 * pen
        if not math.isfinite(val):
            val = 1e6
        cache[key] = (val, preds)
        return val

    return f


#: Derivative-free tuning: points of a scrambled Sobol sample of the log box (fixed seed) scored
#: before Nelder-Mead starts from the best of them and from the configured start.
FREE_SOBOL_POINTS = 16
#: Nelder-Mead's evaluations per variable before it gives up. At 100 the paper study's mixsyn
#: stopped on the budget (300 evaluations); run on, it meets its tolerances after 418
#: (xatol 1e-3 in log scale, fatol 1e-5), so that the H-infinity baseline is tuned to
#: convergence like the gradient-based designs.
FREE_EVALUATIONS_PER_VARIABLE = 400


def _solve_free(problem: DesignProblem, ctx: _Context, alphas, z0: np.ndarray):
    from scipy.stats import qmc

    f = _penalised(problem, ctx, alphas)
    names = problem.family.variables
    lo = np.log([problem.bounds[k][0] for k in names])
    hi = np.log([problem.bounds[k][1] for k in names])
    pts = qmc.Sobol(d=len(names), scramble=True, seed=20201).random(FREE_SOBOL_POINTS)
    cands = [np.clip(z0, lo, hi)] + [lo + u * (hi - lo) for u in pts]
    best = min(cands, key=f)
    res = scipy.optimize.minimize(f, best, method="Nelder-Mead", bounds=list(zip(lo, hi, strict=True)),
                                  options={"maxfev": FREE_EVALUATIONS_PER_VARIABLE * len(names), "xatol": 1e-3,
                                           "fatol": 1e-5})
    status = ("Nelder-Mead converged" if res.success else f"Nelder-Mead: {res.message}") + \
        f" (from the best of {len(cands)} points)"
    return res.x, status, int(res.nit), {"dual_infeasibility": math.nan, "constraint_violation": math.nan}


def solve(problem: DesignProblem, model: FlexibleLink, sim: SimulationParams, J: float) -> Design:
    """Tune ``problem.family`` (module docstring).

    Raises
    ------
    DesignError
        If the start is not stabilising, or no point meets the constraints (the message names
        the violated ones at the best point found).
    """
    t_start = time.perf_counter()
    fam = problem.family
    names = fam.variables
    ctx = _make_context(problem, model, sim, J)
    z = np.array([_to_z(k, problem.start[k]) for k in names])
    alphas = sorted({float(a) for a in problem.alphas})
    # in the solve's own context: the grid's predictors built here serve the search (a
    # derivative-free one evaluates them many times: eliminated) and the optimum's check
    start_pred = _evaluate(ctx, problem, _numeric_discrete(fam, dict(problem.start), ctx), alphas,
                           repeated=not fam.differentiable)
    if not all(p["radius"] < 1.0 for p in start_pred.values()):
        bad = [a for a, p in start_pred.items() if not p["radius"] < 1.0]
        raise DesignError(f"{problem.label}: the start {problem.start} is not stabilising at alpha = "
                          f"{bad} (spectral radius >= 1 of the loop at rest or of the loop along the sine, "
                          f"d's slope averaged along it): choose a stabilising design.{fam.name}.start")
    t0 = np.array([max(p[f"metric_{r}_{n}"] for p in start_pred.values()) for r, n in CELLS]) * 1.05
    status, iters, kkt, exchanges, notes = "", 0, {}, 0, []
    freqs = list(FREQUENCIES)
    for rnd in range(MAX_EXCHANGES + 1):
        if fam.differentiable:
            z, tt, status, it, kkt = _solve_ipopt(problem, ctx, alphas, z, t0, tuple(freqs))
        else:
            z, status, it, kkt = _solve_free(problem, ctx, alphas, z)
        iters += max(it, 0)
        values = {k: float(_from_z(k, zi)) for k, zi in zip(names, z, strict=True)}
        cmats = numeric_matrices(fam, values, ctx.fctx)
        mats = _numeric_discrete(fam, values, ctx, cmats)
        grid_pred = _evaluate(ctx, problem, mats, alphas, cmats)
        extra = [a for a in problem.check_alphas if float(a) not in alphas]
        check_pred = _evaluate(ctx, problem, mats, extra, cmats)
        # dips of the QSR condition between the design grid's frequencies, at any alpha checked:
        # the dense grid's points around each join the design grid (the frequency alone is not
        # enough: held there, the dip moves to a neighbour)
        new_w = sorted({w for p in (*grid_pred.values(), *check_pred.values())
                        if p.get("qsr_violation", -1.0) > 1e-4 for w in _around(p["qsr_omega"])}
                       - set(freqs)) if fam.differentiable else []
        worst_grid = {c: max(p[f"metric_{c[0]}_{c[1]}"] for p in grid_pred.values()) for c in CELLS}
        bad = None
        for a, p in check_pred.items():
            v = max(_violations(p, problem.limits, ctx.grid.h).values())
            worse = max(p[f"metric_{c[0]}_{c[1]}"] / worst_grid[c] - 1.0 for c in CELLS)
            if v > 1e-4 or worse > EXCHANGE_TOL:
                score = max(v, worse)
                if bad is None or score > bad[1]:
                    bad = (a, score)
        if (bad is None and not new_w) or rnd == MAX_EXCHANGES:
            if bad is not None:
                notes.append(f"alpha = {bad[0]:g} still worse than the grid after {MAX_EXCHANGES} exchanges")
            break
        if bad is not None:
            alphas = sorted({*alphas, float(bad[0])})
        freqs = sorted({*freqs, *new_w})
        exchanges += 1
        t0 = np.array([worst_grid[c] for c in CELLS]) * 1.02
    preds = {**grid_pred, **check_pred}
    viol = {a: _violations(p, problem.limits, ctx.grid.h) for a, p in preds.items()}
    worst = {k: max(v[k] for v in viol.values()) for k in next(iter(viol.values()))}
    if max(worst.values()) > 1e-4:
        names_bad = [f"{k} by {100 * v:.3g} %" for k, v in worst.items() if v > 1e-4]
        raise DesignError(f"{problem.label}: no point meets the constraints; at the best point found "
                          f"({status}) violated: {', '.join(names_bad)}. Relax the [design] limits or "
                          f"widen design.{fam.name}.bounds")
    active = [k for k, v in worst.items() if v > -0.01]
    for k in names:
        lo_, hi_ = problem.bounds[k]
        if values[k] <= lo_ * (1 + 1e-6):
            active.append(f"{k} >= {lo_:g}")
        if values[k] >= hi_ * (1 - 1e-6):
            active.append(f"{k} <= {hi_:g}")
    cells = {c: max(p[f"metric_{c[0]}_{c[1]}"] for p in preds.values()) for c in CELLS}
    added = sorted(set(freqs) - set(FREQUENCIES))
    if added:
        notes.append(f"QSR frequency grid + {len(added)} point(s) in " + ", ".join(
            f"[{lo:.4g}, {hi:.4g}]" for lo, hi in _windows(added)) + " rad/s")
    return Design(problem, values, status, iters, kkt, cells, preds, tuple(alphas), tuple(active),
                  time.perf_counter() - t_start, exchanges, tuple(notes))


def problem_for(study, label: str, start: dict | None = None) -> DesignProblem:
    """The tuning problem of the registry label ``baseline/<family>``, ``adaptive/<family>`` or
    ``optimised/<kind>`` for ``study`` (its ``[design]`` limits, grids and the family's bounds and
    start; ``start`` overrides the start, e.g. with a related design's optimum)."""
    from design.adaptive import ekf_params
    from design.families import family
    from design.startup import start_up

    reading, fam = label.split("/", 1)
    if reading not in ("baseline", "adaptive", "optimised"):
        raise ValueError(f"{label!r} is not a tuned design (baseline/*, adaptive/* or optimised/*)")
    spec = study.design
    d = study.disturbance
    constants, estimator = (), None
    warm = start
    if reading == "optimised":
        from design.tune import VARIABLES, paper_structure_constants

        names = VARIABLES[fam]
        bounds = {k: spec.bounds_map[k] for k in names}
        start = {k: spec.start_map[k] for k in names}
        bounds["g_eq"] = (1e-6 * bounds["gain"][0], bounds["gain"][1])
        start["g_eq"] = start["gain"]
        constants, estimator = paper_structure_constants(study, fam)
    else:
        fp = getattr(spec, fam)
        bounds, start = fp.bounds_map, fp.start_map
    lim = Limits(spec.torque_rms_max, spec.rate_rms_max, spec.torque_peak_max, spec.rate_peak_max,
                 spec.decay_margin)
    alphas = tuple(float(a) for a in np.linspace(d.alpha_min, d.alpha_max, spec.n_alpha))
    check = tuple(float(a) for a in np.linspace(d.alpha_min, d.alpha_max, spec.exchange_alphas))
    w = (spec.weight_sine, spec.weight_sine, spec.weight_square, spec.weight_square)
    if warm is not None:  # a related design's optimum where it has the variable, else the config's
        start = {k: float(warm.get(k, start[k])) for k in bounds}
    start = {k: min(max(float(start[k]), bounds[k][0]), bounds[k][1]) for k in bounds}
    ff = {"baseline": "midrange", "adaptive": "known", "optimised": "fuzzy"}[reading]
    startup = None if reading == "optimised" else start_up(study)
    qsr = () if reading == "optimised" else (float(spec.qsr_rho_min), float(study.certificates.qsr_nu))
    qsr_imposed = bool(qsr) and bool(getattr(spec, fam).qsr)
    return DesignProblem(label, family(fam), ff, bounds, start, alphas, check, lim,
                         float(study.simulation.metric_start), max_iter=int(spec.max_iter),
                         tol=float(spec.tol), weights=w, constants=constants, estimator=estimator,
                         feedforward_model="rigid" if reading == "optimised" else spec.feedforward_model,
                         startup=startup,
                         learning=ekf_params(study) if reading == "adaptive" and startup is not None else None,
                         qsr=qsr, qsr_imposed=qsr_imposed)
