"""A controller as data: the blocks the compiled kernel runs, and their assembly into arrays.

A kernel-capable policy describes its torque law as a tuple of *blocks* (this module; plain
Python, importing nothing compiled) through a method ``kernel_blocks()``. Each block reads and
writes named per-run *registers* (:data:`REGISTERS`) and may own controller states; the
assembler (:func:`assemble`) turns the tuple into one row of integers per operation (an
opcode, register indices, an offset into one float parameter array, a state offset) that the
kernel's interpreter (``program`` in kernel.c) runs once per sample over a tile of runs.

Registers at the start of every sample: ``theta_m``, ``theta_dot_m`` (what the sensor gives
the policy), ``r``, ``r_dot``, ``r_ddot`` (the reference). The program must leave the torque
in ``tau``. The others are scratch with the names of the study's signals (``e``, ``e_dot``,
``S`` of eq. 12; ``d_hat`` of eq. 11; ``k_s``, ``k_i`` of eq. 20-22; ``tau_s``, ``tau_inf``;
``u``, ``ff``, ``alpha_hat`` for an LTI law with feedforward).

Each block's docstring states its arithmetic in the order the kernel evaluates it: the order
of the numpy definition it mirrors (floating-point operations are not reassociated; only
``exp``/``tanh`` and sums of products differ, by rounding). Adding a block: a dataclass here
with an ``emit`` method, an opcode in :data:`OPS`, its function in kernel.c (a ``case`` of
``program``, which gets the opcodes and register numbers from here: design/kernels/build.py);
a test against its numpy definition.

LTI feedback with feedforward, for any controller of that shape (issue 18)::

    (LTI(Ad, Bd, C, D, output="u"),                # u = C z + D [theta_m - r, theta_dot_m - r_dot]
     Feedforward(J, disturbance, alpha=0.0),       # ff = J r_ddot - d(r_dot; alpha)
     Add("u", "ff", output="tau"))

``design.lti.LTIController.kernel_blocks(output="u")`` gives the first block of a python-control
controller. ``Feedforward(..., alpha_from="alpha_hat")`` reads alpha from a register instead
of a constant: the adaptive design (:class:`design.adaptive.AdaptiveController`) writes it with
:class:`EkfUpdate` and advances its estimator with :class:`EkfStep`; the tracking designs
(:class:`design.tracking.TrackingController`) use :class:`FeedforwardMidrange`.
tests/unit/test_kernel.py checks each against its numpy policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["REGISTERS", "OPS", "Program", "assemble", "kernel_blocks", "Surface", "Estimate",
           "FusedWeights", "Weights", "SmcPrinted", "SmcEquivalent", "HinfStatic",
           "HinfSynthesised", "Hybrid", "Copy", "Add", "Observer", "LTI", "Feedforward",
           "FeedforwardMidrange", "Ekf", "EkfUpdate", "EkfStep", "ReferenceFilter", "StartShape", "JumpShape"]

#: Per-run registers of the kernel's interpreter, in index order.
REGISTERS = ("theta_m", "theta_dot_m", "r", "r_dot", "r_ddot", "e", "e_dot", "S", "d_hat", "k_s",
             "k_i", "tau_s", "tau_inf", "tau", "u", "ff", "alpha_hat", "theta_raw", "d_hat_obs", "theta_dot_meas")
_REG = {name: i for i, name in enumerate(REGISTERS)}

#: Opcodes (``code[:, 0]``); the kernel dispatches on these numbers.
OPS = {"surface": 1, "estimate": 2, "fused": 3, "weights": 4, "smc_printed": 5, "smc_equivalent": 6,
       "hinf_static": 7, "hinf_synthesised": 8, "hybrid": 9, "copy": 10, "add": 11,
       "observer_begin": 12, "observer_end": 13, "lti": 14, "feedforward": 15,
       "feedforward_midrange": 16, "ekf_update": 17, "ekf_step": 18, "ref_filter": 19,
       "start_shape": 20, "jump_shape": 21}

#: Columns of a code row: opcode, three register indices, parameter offset, state offset, two ints.
CODE_WIDTH = 8


def _reg(name: str) -> int:
    if name not in _REG:
        raise ValueError(f"unknown kernel register {name!r}; known: {', '.join(REGISTERS)}")
    return _REG[name]


@dataclass
class _Asm:
    """What :func:`assemble` accumulates: code rows, parameters, the state count, and the
    registers that already hold an estimate (so a second identical estimate is not recomputed)."""

    rows: list = field(default_factory=list)
    par: list = field(default_factory=list)
    n_states: int = 0
    known: dict = field(default_factory=dict)
    owners: dict = field(default_factory=dict)  # id(object) -> its first state (states shared by blocks)

    def op(self, name: str, params: list[float], *, r0: int = -1, r1: int = -1, r2: int = -1,
           states: int = 0, i0: int = 0, i1: int = 0) -> int:
        off = len(self.par)
        self.par.extend(float(v) for v in params)
        st = self.n_states
        self.n_states += states
        self.rows.append((OPS[name], r0, r1, r2, off, st, i0, i1))
        return st

    def clobber(self, *regs: int) -> None:
        """Forget estimates held in registers about to be overwritten, or computed from them."""
        self.known = {k: v for k, v in self.known.items() if v not in regs and k[1] not in regs}


@dataclass(frozen=True)
class Program:
    """An assembled controller: ``code`` (n_ops, 8) int64, ``par`` float64, ``n_states``."""

    code: np.ndarray
    par: np.ndarray
    n_states: int


def assemble(blocks: tuple) -> Program:
    """Assemble a tuple of blocks (module docstring) into a :class:`Program`.

    Raises
    ------
    ValueError
        For an unknown register or an empty tuple.
    """
    if not blocks:
        raise ValueError("a kernel program needs at least one block")
    asm = _Asm()
    for b in blocks:
        b.emit(asm)
    code = np.array(asm.rows, dtype=np.int64).reshape(-1, CODE_WIDTH)
    return Program(code, np.array(asm.par, dtype=np.float64), asm.n_states)


def kernel_blocks(policy: Any) -> tuple | None:
    """The policy's blocks if it declares them (``policy.kernel_blocks()``), else None."""
    fn = getattr(policy, "kernel_blocks", None)
    if fn is None:
        return None
    blocks = fn()
    return tuple(blocks) if blocks else None


# --------------------------------------------------------------------------- the study's blocks
@dataclass(frozen=True)
class Surface:
    """``e = r - theta_m``, ``e_dot = r_dot - theta_dot_m``, ``S = lam e + e_dot`` (eq. 12;
    :func:`design.controllers._surface`)."""

    lam: float

    def emit(self, asm: _Asm) -> None:
        asm.clobber(_REG["e"], _REG["e_dot"], _REG["S"])
        asm.op("surface", [self.lam])


def _fuzzy_params(centres, nhp, x_min: float, x_max: float) -> list[float]:
    return [float(x_min), float(x_max), *np.asarray(centres, float).tolist(),
            *np.asarray(nhp, float).tolist()]


@dataclass(frozen=True, eq=False)
class Estimate:
    """``output = d_hat(clip(input))`` of eq. 11 (:class:`design.fuzzy.FuzzyEstimator`):
    ``z_l = (u - c_l)^2 nhp_l``, ``w_l = exp(z_l - max_l z_l)``, ``sum_l w_l y_l / sum_l w_l``.

    An identical estimate of the same register already computed in the program (and not
    overwritten since) is reused instead.
    """

    estimator: Any
    input: str = "theta_dot_m"
    output: str = "d_hat"

    def emit(self, asm: _Asm) -> None:
        src, dst = _reg(self.input), _reg(self.output)
        key = (id(self.estimator), src)
        if key in asm.known:
            if asm.known[key] != dst:
                asm.clobber(dst)
                asm.op("copy", [], r0=asm.known[key], r2=dst)
            return
        est = self.estimator
        asm.clobber(dst)
        asm.op("estimate", _fuzzy_params(est.centres, est._nhp, est.x_min, est.x_max)
               + np.asarray(est.consequents, float).tolist(), r0=src, r2=dst, i0=est.n_rules)
        asm.known[key] = dst


@dataclass(frozen=True, eq=False)
class FusedWeights:
    """``d_hat, k_s, k_i`` from one membership evaluation (:class:`design.fuzzy.FusedFuzzy`):
    ``v_k = sum_l w_l P_lk`` (P's columns: y, omega_s, omega_i, 1), ``d_hat = v_0 / v_3``,
    ``omega_sf = v_1 / v_3``, ``omega_if = v_2 / v_3``, then eq. 21 (:class:`Weights`)."""

    fused: Any
    input: str = "theta_dot_m"

    def emit(self, asm: _Asm) -> None:
        f, est = self.fused, self.fused.estimator
        src = _reg(self.input)
        asm.clobber(_REG["d_hat"], _REG["k_s"], _REG["k_i"])
        asm.op("fused", _fuzzy_params(est.centres, est._nhp, est.x_min, est.x_max)
               + np.asarray(f.P, float).ravel().tolist(), r0=src, i0=est.n_rules,
               i1=int(not f.shift_free) + 2 * int(f.normalise))
        asm.known[(id(est), src)] = _REG["d_hat"]


@dataclass(frozen=True, eq=False)
class Weights:
    """``k_s, k_i`` of eq. 20-22 (:class:`design.fuzzy.NeuroFuzzyWeights`) at ``theta_dot_m`` and
    ``d_hat``: max-shifted memberships ``w``, ``omega = sum w p / sum w``, ``f = tanh(0.5 omega
    d_hat)``; normalised ``k_s = f_s / (f_s + f_i)`` (``omega_s / (omega_s + omega_i)`` where
    ``f_s + f_i = 0``), ``k_i = 1 - k_s``."""

    weights: Any
    input: str = "theta_dot_m"

    def emit(self, asm: _Asm) -> None:
        w = self.weights
        asm.clobber(_REG["k_s"], _REG["k_i"])
        asm.op("weights", _fuzzy_params(w.centres, w._nhp, w.x_min, w.x_max)
               + np.asarray(w.omega_s, float).tolist() + np.asarray(w.omega_i, float).tolist(),
               r0=_reg(self.input), i0=w.centres.size, i1=2 * int(w.normalise))


@dataclass(frozen=True)
class SmcPrinted:
    """Eq. 16 as printed: ``tau_s = S - k sat(S inv_phi)``, ``sat(x) = min(max(x, -1), 1)``."""

    k: float
    inv_phi: float

    def emit(self, asm: _Asm) -> None:
        asm.op("smc_printed", [self.k, self.inv_phi])


@dataclass(frozen=True)
class SmcEquivalent:
    """Equivalent control: ``tau_s = ((J lam e_dot + J r_ddot) - d_hat) + k sat(S inv_phi)``."""

    J: float
    J_lam: float
    k: float
    inv_phi: float

    def emit(self, asm: _Asm) -> None:
        asm.op("smc_equivalent", [self.J_lam, self.J, self.k, self.inv_phi])


#: What the paper's static gain multiplies (``controller.K_multiplies``), as a code.
MULTIPLIES = {"e": 0, "-theta": 1, "S": 2, "e_dot": 3}


@dataclass(frozen=True)
class HinfStatic:
    """``tau_inf = K e``, ``-K theta_m``, ``K S`` or ``K e_dot``."""

    K: float
    multiplies: str

    def emit(self, asm: _Asm) -> None:
        asm.op("hinf_static", [self.K], i0=MULTIPLIES[self.multiplies])


@dataclass(frozen=True)
class HinfSynthesised:
    """The synthesised branch, one state v: ``v+ = ad v + bd (k_e e + k_ed e_dot)``,
    ``tau_inf = scale v (+ (J r_ddot - d_hat) with the feedforward)``."""

    k_e: float
    k_ed: float
    ad: float
    bd: float
    scale: float
    J: float
    feedforward: bool

    def emit(self, asm: _Asm) -> None:
        asm.op("hinf_synthesised", [self.k_e, self.k_ed, self.ad, self.bd, self.scale, self.J],
               states=1, i0=int(self.feedforward))


@dataclass(frozen=True)
class Hybrid:
    """``tau = k_s tau_s + k_i tau_inf`` (eq. 20)."""

    def emit(self, asm: _Asm) -> None:
        asm.clobber(_REG["tau"])
        asm.op("hybrid", [])


@dataclass(frozen=True)
class Copy:
    """``output = source``."""

    source: str
    output: str = "tau"

    def emit(self, asm: _Asm) -> None:
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("copy", [], r0=_reg(self.source), r2=dst)


@dataclass(frozen=True)
class Add:
    """``output = a + b``."""

    a: str
    b: str
    output: str = "tau"

    def emit(self, asm: _Asm) -> None:
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("add", [], r0=_reg(self.a), r1=_reg(self.b), r2=dst)


@dataclass(frozen=True, eq=False)
class Observer:
    """The rate observer of :mod:`design.observer` around ``inner``; states ``[theta_hat,
    omega_hat, inner's]``. The inner blocks see ``theta_m = theta_hat``, ``theta_dot_m =
    omega_hat``; then ``u = (tau + d_hat(omega_hat)) / J`` (``d_hat = 0`` without an
    estimator) and ``x_hat+ = Phi x_hat + Gam [theta_m, u]``, each row summed left to right."""

    phi: np.ndarray
    gam: np.ndarray
    J: float
    estimator: Any
    inner: tuple

    def emit(self, asm: _Asm) -> None:
        asm.clobber(*(_REG[r] for r in ("theta_raw", "theta_m", "theta_dot_m")))
        st = asm.op("observer_begin", [], states=2)
        for b in self.inner:
            b.emit(asm)
        dh = -1
        if self.estimator is not None:
            Estimate(self.estimator, "theta_dot_m", "d_hat_obs").emit(asm)
            dh = _REG["d_hat_obs"]
        ph, gm = np.asarray(self.phi, float), np.asarray(self.gam, float)
        asm.op("observer_end", [ph[0, 0], ph[0, 1], gm[0, 0], gm[0, 1], ph[1, 0], ph[1, 1],
                                gm[1, 0], gm[1, 1], self.J], r0=dh, i0=st)


# --------------------------------------------------------------------------- LTI + feedforward
@dataclass(frozen=True, eq=False)
class LTI:
    """A discrete LTI law on ``y = [theta_m - r, theta_dot_m - r_dot]``
    (:class:`design.lti.LTIController`): ``output = (y_0 D_0 + y_1 D_1) + sum_l C_l z_l``,
    ``z+_i = sum_l Ad_il z_l + (y_0 Bd_i0 + y_1 Bd_i1)`` (sums left to right). An integrator
    pole at z = 1 is an ordinary state."""

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    output: str = "tau"

    def emit(self, asm: _Asm) -> None:
        Ad = np.asarray(self.Ad, float)
        nz = Ad.shape[0] if Ad.size else 0
        Bd = np.asarray(self.Bd, float).reshape(nz, 2)
        C = np.asarray(self.C, float).reshape(nz)
        D = np.asarray(self.D, float).reshape(2)
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("lti", [*D.tolist(), *C.tolist(), *Ad.reshape(-1).tolist(), *Bd.reshape(-1).tolist()],
               r2=dst, states=nz, i0=nz)


@dataclass(frozen=True)
class Feedforward:
    """``output = J r_ddot - d(r_dot; alpha)`` with ``d = ((0 + a) + b exp(-alpha r_dot)) + c r_dot``
    (:meth:`design.params.DisturbanceParams.torque`), alpha a constant or a register."""

    J: float
    disturbance: Any
    alpha: float = 0.0
    alpha_from: str | None = None
    output: str = "ff"

    def emit(self, asm: _Asm) -> None:
        d = self.disturbance
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("feedforward", [self.J, d.a, d.b, d.c, self.alpha],
               r0=_reg(self.alpha_from) if self.alpha_from else -1, r2=dst)


@dataclass(frozen=True, eq=False)
class ReferenceFilter:
    """The model-inverse feedforward's filter on r_ddot (:class:`design.inverse.InverseFeedforward`):
    ``output = output + sum_l C_l w_l``, then ``w+_i = sum_l Ad_il w_l + Bd_i r_ddot`` (sums left to
    right). Its direct term ``D r_ddot`` is the inertia of the :class:`Feedforward` before it."""

    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    output: str = "ff"

    def emit(self, asm: _Asm) -> None:
        Ad = np.asarray(self.Ad, float)
        nw = Ad.shape[0] if Ad.size else 0
        if nw == 0:
            return
        Bd = np.asarray(self.Bd, float).reshape(nw)
        C = np.asarray(self.C, float).reshape(nw)
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("ref_filter", [*C.tolist(), *Ad.reshape(-1).tolist(), *Bd.tolist()], r2=dst, states=nw, i0=nw)


@dataclass(frozen=True)
class StartShape:
    """The start-up trajectory (:class:`design.startup.StartUp`), first in a program (after a
    :class:`JumpShape`, if there is one): its three
    states are [count, theta_d(0), theta_d'(0)] (the reference captured at count 0); it replaces
    ``r``, ``r_dot``, ``r_ddot`` by ``r - delta``, ``r_dot - delta'``, ``r_ddot - delta''``, in the
    order of :meth:`design.startup.StartUp.delta`."""

    T: float
    h: float

    def emit(self, asm: _Asm) -> None:
        asm.clobber(_reg("r"), _reg("r_dot"), _reg("r_ddot"))
        asm.op("start_shape", [self.T, self.h], states=3)


@dataclass(frozen=True)
class JumpShape:
    """The blend of the reference's jumps (:meth:`design.startup.StartUp.step` with ``jump_T > 0``),
    first in a program, before :class:`StartShape`: its six states are [seen, count, p, q, r and
    r_dot of the sample before]; it replaces ``r``, ``r_dot``, ``r_ddot`` by the blended
    reference's, in the order of ``design.startup.StartUp._jump_step``."""

    T: float
    h: float
    tol: float

    def emit(self, asm: _Asm) -> None:
        asm.clobber(_reg("r"), _reg("r_dot"), _reg("r_ddot"))
        asm.op("jump_shape", [self.T, self.h, self.tol], states=6)


@dataclass(frozen=True)
class FeedforwardMidrange:
    """``output = J r_ddot - d_mid(r_dot)``, ``d_mid = (a + c r_dot) + (0.5 b) (exp(-alpha_min r_dot)
    + exp(-alpha_max r_dot))`` (:func:`design.sampled_loop.feedforward_torque`, ``"midrange"``)."""

    J: float
    disturbance: Any
    output: str = "ff"

    def emit(self, asm: _Asm) -> None:
        d = self.disturbance
        dst = _reg(self.output)
        asm.clobber(dst)
        asm.op("feedforward_midrange", [self.J, d.a, 0.5 * d.b, d.c, -d.alpha_min, -d.alpha_max], r2=dst)


@dataclass(frozen=True, eq=False)
class Ekf:
    """The alpha estimator of :mod:`design.adaptive` as data: its nine states (theta, omega,
    alpha, P11, P12, P13, P22, P23, P33) are owned by the :class:`EkfUpdate` of it, which must
    come first; :class:`EkfStep` advances the same states."""

    params: Any  # design.adaptive.EKFParams
    disturbance: Any

    def constants(self) -> list[float]:
        """[R, alpha_min, alpha_max, alpha_0, var_0, h, J, a, b, c, q22, q33], each as
        design.adaptive computes it."""
        p, d = self.params, self.disturbance
        lo, hi = d.alpha_min, d.alpha_max
        return [p.angle_power / p.h, lo, hi, 0.5 * (lo + hi), (hi - lo) ** 2 / 12.0, p.h, p.J, d.a, d.b,
                d.c, (p.torque_power + p.model_power) * p.h / p.J**2, p.alpha_drift * p.h]


@dataclass(frozen=True, eq=False)
class EkfUpdate:
    """``output = clip(alpha+, alpha_min, alpha_max)`` with ``alpha+`` the measurement update of
    alpha with ``theta_m`` (the prior mean if not finite) (:func:`design.adaptive._update_only`);
    the states are not changed."""

    ekf: Ekf
    output: str = "alpha_hat"

    def emit(self, asm: _Asm) -> None:
        dst = _reg(self.output)
        asm.clobber(dst)
        st = asm.n_states
        asm.op("ekf_update", self.ekf.constants()[:4], r2=dst, states=9, i0=st)
        asm.owners[id(self.ekf)] = st


@dataclass(frozen=True, eq=False)
class EkfStep:
    """One sample of the estimator (:func:`design.adaptive._ekf_step`): the update with
    ``theta_m``, projection, the Euler prediction with the torque in register ``torque``, the
    reset of a non-finite state to the prior."""

    ekf: Ekf
    torque: str = "tau"

    def emit(self, asm: _Asm) -> None:
        if id(self.ekf) not in asm.owners:
            raise ValueError("EkfStep needs the EkfUpdate of the same Ekf before it")
        asm.op("ekf_step", self.ekf.constants(), r0=_reg(self.torque), i0=asm.owners[id(self.ekf)])
