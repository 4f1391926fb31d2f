"""Any python-control LTI controller, and any linear arm, in the study's machinery (issue 13).

:class:`LTIController` turns a python-control ``StateSpace`` or ``TransferFunction``
(continuous or discrete) from the measurements to the torque into what the study's tools
take: a batched :class:`design.simulate.Policy` (its discrete-time form, ZOH at the
simulator's sample period) and the :class:`design.controllers.LinearController` that
:func:`design.controllers.closed_loop_linear` closes the loop with (its continuous-time form).
The two forms are the same controller: one is the ZOH discretisation of the other, exactly
as for the study's own controllers (whose synthesised state is advanced by
``exp(k_v h)``, the ZOH of ``k_v``).

:class:`LinearArm` is the other half: a user's own plant, given as a family
``alpha -> control.StateSpace`` (torque in; hub angle and rate out) affine in alpha, in the
form the closed-loop builder reads from :class:`design.plant.FlexibleLink`.

Sign convention: the controller acts on the *deviation* of the measurements from the
reference, ``tau = K [theta_m - theta_d, theta_dot_m - theta_d_dot]``; about the origin
(theta_d = 0) it is ``tau = K [theta_m, theta_dot_m]``. A stabilising PD is then
``K = -[kp, kd]``, i.e. ``tau = -(kp theta + kd theta_dot)`` as the study writes it. This is
the negative of python-control's habit ``u = K (r - y)``: a K designed that way is passed as
``-K``. The tracking error the study reports, ``e = theta_d - theta``, is python-control's
``r - y``; the controller's input is ``theta_m - theta_d``, minus it (plus the noise).

Inputs by name: a K whose inputs carry python-control's default names (``u[0]``, ``u[1]``)
is read in that order, [angle, rate]; a K with named inputs is read by name
(:data:`ANGLE_NAMES`, :data:`RATE_NAMES`), in any order, and any other name is refused (an
input called ``e`` or ``error`` would leave the sign in doubt).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from functools import cached_property
from typing import Any

import control
import numpy as np
import scipy.linalg

from design.controllers import LinearController
from design.params import DisturbanceParams, SimulationParams

__all__ = ["LTIController", "LinearArm", "continuous_equivalent", "ANGLE_NAMES", "RATE_NAMES"]

#: Relative tolerance of the round trip continuous -> ZOH -> continuous.
_ROUND_TRIP_RTOL = 1e-9
#: A discrete pole this close to z = 0 is z = 0 (its continuous equivalent, ln|z| / h, would
#: lie beyond -20 f_s and be decided by rounding).
_ZERO_POLE = 1e-9
#: Input names read as the angle deviation theta_m - theta_d [rad].
ANGLE_NAMES = ("theta_m", "theta", "dtheta_m", "theta_m - theta_d")
#: Input names read as the rate deviation theta_dot_m - theta_d_dot [rad/s].
RATE_NAMES = ("theta_dot_m", "theta_dot", "dtheta_dot_m", "theta_dot_m - theta_d_dot")


def _input_columns(sys: control.StateSpace) -> list[int]:
    """Which measurement (0: angle, 1: rate) each input of ``sys`` is (module docstring)."""
    labels = list(sys.input_labels)
    if all(re.fullmatch(r"u\[\d+\]", lab) for lab in labels):
        return list(range(len(labels)))
    cols = []
    for lab in labels:
        if lab in ANGLE_NAMES:
            cols.append(0)
        elif lab in RATE_NAMES:
            cols.append(1)
        else:
            raise ValueError(f"controller input {lab!r} is not a measurement this API feeds: name the inputs "
                             f"{ANGLE_NAMES[0]!r} (theta_m - theta_d, rad) and {RATE_NAMES[0]!r} (theta_dot_m - "
                             f"theta_d_dot, rad/s), in any order, or leave python-control's default names "
                             f"u[0], u[1] (read in that order); got inputs {labels}")
    if len(set(cols)) != len(cols):
        raise ValueError(f"controller inputs {labels} name the same measurement twice")
    return cols


def _as_statespace(K: Any) -> control.StateSpace:
    if isinstance(K, control.TransferFunction):
        return control.ss(K)
    if isinstance(K, control.StateSpace):
        return K
    raise TypeError(f"controller must be a control.StateSpace or control.TransferFunction, got "
                    f"{type(K).__name__}")


def continuous_equivalent(Ad: np.ndarray, Bd: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) whose ZOH discretisation over ``h`` is (Ad, Bd): the inverse of the ZOH.

    ``[[A, B], [0, 0]] h = logm([[Ad, Bd], [0, I]])`` (principal logarithm).

    Raises
    ------
    ValueError
        If Ad has an eigenvalue within 1e-9 of z = 0, or that logarithm is not real or does not
        reproduce (Ad, Bd) to 1e-9 (e.g. an eigenvalue of Ad on the negative real axis): no
        continuous-time ZOH equivalent.

    Examples
    --------
    >>> A, B = continuous_equivalent(np.array([[math.exp(-0.5)]]), np.array([[1 - math.exp(-0.5)]]), 0.5)
    >>> np.round(A, 12), np.round(B, 12)  # x_dot = -x + u
    (array([[-1.]]), array([[1.]]))
    """
    n, m = Bd.shape
    if n and float(np.min(np.abs(np.linalg.eigvals(Ad)))) <= _ZERO_POLE:
        # log(z) -> -inf: a pure delay or a backward difference; within rounding of z = 0 the
        # logarithm would give an arbitrary pole near ln(1e-16) / h, decided by rounding
        raise ValueError("the discrete controller has no continuous-time ZOH equivalent (a pole at z = 0, "
                         "as of a pure delay or a backward difference); certify it with the sampled-data "
                         "certificate only")
    E = np.zeros((n + m, n + m))
    E[:n, :n], E[:n, n:], E[n:, n:] = Ad, Bd, np.eye(m)
    L = scipy.linalg.logm(E) / h if n else np.zeros((n + m, n + m))
    scale = max(1.0, float(np.max(np.abs(E))))
    ok = np.all(np.isfinite(L)) and float(np.max(np.abs(np.imag(L)), initial=0.0)) <= 1e-9 * scale / h
    L = np.real(L)
    if ok and n:
        back = scipy.linalg.expm(L * h)
        ok = float(np.max(np.abs(back - E))) <= _ROUND_TRIP_RTOL * scale
    if not ok:
        raise ValueError("the discrete controller has no continuous-time ZOH equivalent (an eigenvalue "
                         "of its A on or near the negative real axis); certify it with the sampled-data "
                         "certificate only")
    return L[:n, :n], L[:n, n:]


class LTIController:
    """A python-control LTI controller as a batched policy and a linearised controller.

    Parameters
    ----------
    K : control.StateSpace or control.TransferFunction
        One output, the torque [N m]; one input, ``theta_m - theta_d`` [rad], or two,
        ``[theta_m - theta_d, theta_dot_m - theta_d_dot]`` [rad, rad/s] (by name when named:
        module docstring). Continuous time (``dt = 0`` or None), or discrete with ``dt``
        equal to the simulator's sample period (``dt=True``, python-control's "unspecified",
        is refused: the period is part of the controller).
    sim : SimulationParams
        The simulation it runs in: the sample period (ZOH of a continuous K) and the
        derivative filter tau_f of theta_dot_m, recorded as :attr:`sample_period` and
        :attr:`derivative_tau` (the simulator and the sampled-data map check them).
    name : str
        Label in tables (``closed_loop_linear`` names the loop ``cl_<name>``).

    Attributes
    ----------
    linear : LinearController
        The continuous-time controller (K itself, or the inverse ZOH of a discrete K).
        Reading it raises ValueError for a discrete K without a continuous-time equivalent
        (a pole at z = 0 or on the negative real axis): only the sampled-data certificate and
        the simulator apply to that K.
    discrete : control.StateSpace
        What the policy runs: the ZOH of a continuous K, or K itself.
    inputs : tuple of str
        The measurement each input of K was read as (``"theta_m"`` or ``"theta_dot_m"``).
    n_states, kp, kd, sample_period, derivative_tau, name

    Raises
    ------
    TypeError
        If ``K`` is not a python-control LTI system.
    ValueError
        For the wrong number of inputs or outputs, inputs named other than the measurements
        (or one measurement twice), or a discrete ``dt`` other than the sample period.

    Examples
    --------
    A filtered PD from the measured angle alone, ``tau = -(kp + kd s / (T s + 1)) theta_m``:

    >>> import control
    >>> from design.params import SimulationParams
    >>> kp, kd, T = 1.0, 0.5, 0.01
    >>> pd = LTIController(-control.tf([kd + kp * T, kp], [T, 1]), SimulationParams(), name="pd")
    >>> pd.n_states, round(pd.kp, 12), round(pd.kd, 12)  # the DC-equivalent gains
    (1, 1.0, 0.0)
    >>> pd.discrete.dt
    0.001
    """

    def __init__(self, K: Any, sim: SimulationParams, *, name: str = "lti") -> None:
        if not isinstance(sim, SimulationParams):
            raise TypeError(f"sim must be a SimulationParams, got {type(sim).__name__}")
        sys = _as_statespace(K)
        if sys.noutputs != 1 or sys.ninputs not in (1, 2):
            raise ValueError(f"the controller must map 1 or 2 measurements (theta_m [, theta_dot_m]) to "
                             f"1 torque, got {sys.ninputs} input(s) and {sys.noutputs} output(s)")
        h = 1.0 / float(sim.sample_rate_hz)
        cols = _input_columns(sys)
        A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (sys.A, sys.B, sys.C, sys.D))
        n = A.shape[0] if A.size else 0
        A, B, C = A.reshape(n, n), B.reshape(n, sys.ninputs), C.reshape(1, n)
        # the columns of B and D in measurement order [angle, rate]; a measurement K ignores: zero
        B2, D2 = np.zeros((n, 2)), np.zeros((1, 2))
        B2[:, cols], D2[:, cols] = B, D.reshape(1, sys.ninputs)
        B, D = B2, D2
        self.inputs = tuple(("theta_m", "theta_dot_m")[c] for c in cols)
        self._no_continuous = ""
        if sys.dt is True:
            raise ValueError(f"the discrete controller has dt = True (python-control's 'unspecified'); give its "
                             f"sample period, dt = {h:g} s (1 / simulation.sample_rate_hz): e.g. "
                             f"z = control.tf([1, 0], [1], dt={h:g}) instead of control.tf('z')")
        if sys.dt is None or sys.dt == 0:
            Ad, Bd = _zoh(A, B, h)
            Ac, Bc = A, B
        else:
            dt = float(sys.dt)
            if not math.isclose(dt, h, rel_tol=1e-12):
                raise ValueError(f"the discrete controller has dt = {dt:g} s; the simulation samples at "
                                 f"{h:g} s (simulation.sample_rate_hz = {sim.sample_rate_hz:g} Hz)")
            Ad, Bd = A, B
            try:
                Ac, Bc = continuous_equivalent(A, B, h)
            except ValueError as exc:  # the policy still runs; the continuous kinds cannot be posed
                Ac, Bc, self._no_continuous = None, None, str(exc)
        self.name = str(name)
        self.sample_period = h
        self.derivative_tau = float(sim.derivative_tau)
        self.n_states = n
        self._linear = None if Ac is None else LinearController(Ac, Bc, C, D, 0.0)
        self.discrete = control.ss(Ad, Bd, C, D, h, inputs=["dtheta_m", "dtheta_dot_m"],
                                   outputs=["tau"], name=f"{self.name}_zoh")
        dc = np.full(2, np.nan)
        if Ac is not None and (n == 0 or np.all(np.linalg.eigvals(Ac) != 0)):
            dc = self._linear.dc_gain()
        self.kp, self.kd = float(-dc[0]) + 0.0, float(-dc[1]) + 0.0  # (+ 0.0: no -0.0)
        # batched products: rows are runs
        self._AdT, self._BdT, self._CT, self._D = Ad.T.copy(), Bd.T.copy(), C.T.copy(), D[0].copy()

    @property
    def linear(self) -> LinearController:
        """The continuous-time controller (class docstring); ValueError if K has none."""
        if self._linear is None:
            raise ValueError(self._no_continuous)
        return self._linear

    def initial_state(self, nb: int) -> np.ndarray:
        """Zero controller states, (nb, n_states)."""
        return np.zeros((int(nb), self.n_states))

    def __call__(self, t: float, theta_m: np.ndarray, theta_dot_m: np.ndarray, ref: Any,
                 z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``tau_k = C z_k + D y_k``, ``z_k+1 = Ad z_k + Bd y_k`` with ``y = [theta_m - r, theta_dot_m - r_dot]``."""
        y = np.stack([theta_m - ref.r, theta_dot_m - ref.r_dot], axis=1)  # (nb, 2)
        tau = y @ self._D
        if not self.n_states:
            return tau, z
        tau += (z @ self._CT)[:, 0]
        return tau, z @ self._AdT + y @ self._BdT

    def __repr__(self) -> str:
        return (f"LTIController({self.name!r}, n_states={self.n_states}, h={self.sample_period:g} s, "
                f"inputs={list(self.inputs)})")


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation: ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] h)``."""
    n, m = B.shape
    if n == 0:
        return A.copy(), B.copy()
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


class LinearArm:
    """A user's linear arm: a family ``alpha -> control.StateSpace``, affine in alpha.

    It stands in for :class:`design.plant.FlexibleLink` in the continuous-time closed loop
    (:func:`design.controllers.closed_loop_linear`) and so in the LMI certificates; the
    simulator and the sampled-data and truncation certificates need the study's model.

    Parameters
    ----------
    family : callable
        ``alpha -> control.StateSpace`` with one input, the hub torque [N m] (the
        disturbance torque w enters the same way), and outputs the hub angle theta [rad]
        and rate theta_dot [rad/s] (the first two outputs, or those named ``theta`` and
        ``theta_dot``), strictly proper. A(alpha) must be affine in alpha; B and C constant.
    alpha_lo, alpha_hi : float
        The interval of alpha [s/rad].
    disturbance : DisturbanceParams, optional
        The disturbance the family linearises (its b sets the circle criterion's sector);
        default the paper's, with the interval above.
    name : str

    Examples
    --------
    The rigid link of the paper, ``J theta'' = tau + (c - b alpha) theta'``:

    >>> import control
    >>> d = DisturbanceParams()
    >>> arm = LinearArm(lambda a: control.ss([[0, 1], [0, d.slope(a) / 0.75]], [[0], [1 / 0.75]],
    ...                                      [[1, 0], [0, 1]], 0), -1.0, 1.0)
    >>> arm.n_states, round(float(arm.A(-1.0)[1, 1]), 6)
    (2, 0.293333)
    """

    n_modes = 0

    def __init__(self, family: Callable[[float], Any], alpha_lo: float, alpha_hi: float, *,
                 disturbance: DisturbanceParams | None = None, name: str = "arm") -> None:
        base = disturbance or DisturbanceParams()
        self.disturbance = DisturbanceParams(base.a, base.b, base.c, float(alpha_lo), float(alpha_hi))
        self.name = name
        self._family = family
        lo = self._ss(self.disturbance.alpha_min)
        hi = self._ss(self.disturbance.alpha_max)
        rows = self._rows(lo)
        for nm, a, b in (("B", lo.B, hi.B), ("C", lo.C[rows], hi.C[rows])):
            if not np.allclose(a, b, rtol=0, atol=1e-12 * max(1.0, float(np.max(np.abs(a)))) if a.size else 0):
                raise ValueError(f"the arm's {nm} depends on alpha; only A(alpha) may")
        if lo.ninputs != 1:
            raise ValueError(f"the arm must have one input (the hub torque), got {lo.ninputs}")
        if np.any(np.asarray(lo.D)[rows] != 0):
            raise ValueError("the arm must be strictly proper (D = 0 from torque to theta, theta_dot)")
        self._A_lo, self._A_hi = np.asarray(lo.A, float), np.asarray(hi.A, float)
        self.G = np.asarray(lo.B, float)[:, 0].copy()
        C = np.zeros((3, self._A_lo.shape[0]))
        C[:2] = np.asarray(lo.C, float)[rows]
        self.C = C  # theta, theta_dot, tip deflection (none: zero)
        self.n_states = self._A_lo.shape[0]

    def _ss(self, alpha: float) -> control.StateSpace:
        sys = self._family(float(alpha))
        if not isinstance(sys, control.StateSpace):
            sys = _as_statespace(sys)
        return sys

    @staticmethod
    def _rows(sys: control.StateSpace) -> list[int]:
        labels = list(sys.output_labels)
        if "theta" in labels and "theta_dot" in labels:
            return [labels.index("theta"), labels.index("theta_dot")]
        if sys.noutputs < 2:
            raise ValueError(f"the arm needs the outputs theta and theta_dot, got {sys.noutputs} output(s)")
        return [0, 1]

    def A(self, alpha: float) -> np.ndarray:
        """A(alpha) of the family itself (the closed-loop builder checks the interval)."""
        return np.asarray(self._ss(self.disturbance.check_alpha(alpha)).A, dtype=float)

    def damping_coefficient(self, alpha: float) -> float:
        """The linearised disturbance's rate coefficient c - b alpha (residual port only)."""
        return self.disturbance.slope(alpha)

    @cached_property
    def theta_dot_index(self) -> int:
        """Not defined for a general arm (its states need not contain theta_dot)."""
        raise AttributeError("a LinearArm has no theta_dot state index")
