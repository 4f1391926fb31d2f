"""Sampled-data linearisation of the simulated closed loop (ZOH, discrete derivative filter).

The LMI certificates (:mod:`verify.pipeline.stages.certificates`) are posed on the
continuous-time linearisation :func:`design.controllers.closed_loop_linear`,
which ignores the sampling. The simulator (:func:`design.simulate.simulate`)
runs the controller at ``f_s = sim.sample_rate_hz`` with a zero-order hold and
measures theta_dot with a *discrete* filtered derivative
(:func:`design.sensor.derivative_filter_coefficients`). With zero structural
damping the flexible modes are close to marginal, and the sample-and-hold can
move them across the unit circle while the continuous loop stays stable. This
module builds the exact one-sample linear map of what the simulator computes,
so that the question "is the sampled loop stable?" has its own answer.

One sample
----------
At sample ``k`` (t_k = k / f_s) the simulator, without noise, does, in order:

1. ``theta_m,k = x_k[0]`` (the hub angle);
2. ``theta_dot_m,k = a_f theta_dot_m,k-1 + b_f (theta_m,k - theta_m,k-1)`` with
   ``(a_f, b_f) = derivative_filter_coefficients(1 / f_s, tau_f)``, ``tau_f =
   sim.derivative_tau``; at ``k = 0`` the filter output is the true theta_dot
   of ``x_0``; with ``tau_f = 0`` it is the true ``x_k[theta_dot_index]``;
3. ``tau_k, z_k+1 = policy(t_k, theta_m,k, theta_dot_m,k, ref_k, z_k)``;
4. ``x_k+1`` = the plant over ``[t_k, t_k+1)`` with ``tau_k`` held.

Linearised about the origin (theta = theta_d = 0, theta_dot = 0, z = 0, the
point of :func:`~design.controllers.closed_loop_linear`), step 4 is the exact
ZOH discretisation ``x_k+1 = Phi x_k + Gam tau_k`` of ``x_dot = A(alpha) x + G
tau`` (``A = model.A(alpha)``, eq. 18, which contains the linearised
disturbance ``(c - b alpha) theta_dot``; the constant ``a + b`` and the
policy's constant torque ``tau0`` drop out of the map), and step 3 is the
policy's Jacobian at the origin (:func:`policy_jacobian`). The sampled state is

    s_k = [x_k (n), theta_m,k-1, theta_dot_m,k-1, z_k (n_z)]

(the two filter entries only when ``tau_f > 0``), and ``s_k+1 = T s_k``.
:func:`sampled_initial_state` gives the ``s_0`` that reproduces the
simulator's start.

What it is not
--------------
* The simulator integrates the plant with ETDRK4 (:mod:`design.expint`), which
  is exact for the linear part and fourth-order for the exponential term; T
  uses the exact ZOH matrix exponential, i.e. it is the linearisation of the
  physical sampled-data loop. About an exact equilibrium the simulated
  perturbation follows ``T^k`` to O(|perturbation|) plus a floor below 1e-9
  relative after 2000 samples at 1 kHz (measured; tests/unit/test_sampled.py).
* The origin is an equilibrium only when ``a + b + tau0 = 0``. The loop's true
  equilibrium is a constant offset (theta* != 0, v* != 0); where the policy
  is not affine in theta and z there (sat outside its linear zone, as for the
  ``paper`` reading with its offset; the hybrid's weights multiply the branch
  torques) the Jacobian there differs from the one at the origin. T is,
  like the continuous-time certificates, the linearisation at the origin.
* Noise is additive and does not enter T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from design.params import SimulationParams
from design.plant import FlexibleLink
from design.sensor import derivative_filter_coefficients
from design.simulate import Policy, RefSample, check_policy_timing

__all__ = [
    "FD_STEP",
    "PolicyJacobian",
    "policy_jacobian",
    "plant_zoh",
    "sampled_closed_loop",
    "sampled_initial_state",
    "sampled_growth",
]

#: Central-difference step of :func:`policy_jacobian`, in the units of each input
#: (rad, rad/s, controller state).
FD_STEP = 1e-6
#: A Jacobian entry whose step-2h and step-h central differences disagree by more
#: than this (relative to 1 + |entry|) means the policy is not smooth within 2 FD_STEP
#: of the origin (a kink of sat or of a clip): refused.
_FD_AGREE = 1e-6


@dataclass(frozen=True)
class PolicyJacobian:
    """Jacobian of one policy call at the origin, zero reference.

    Attributes
    ----------
    tau : ndarray, (2 + n_z,)
        d tau / d [theta_m, theta_dot_m, z] [N m/rad, N m s/rad, N m per unit z].
    z : ndarray, (n_z, 2 + n_z)
        d z_next / d [theta_m, theta_dot_m, z].
    tau0 : float
        Torque at the origin [N m] (not part of the linear map).
    """

    tau: np.ndarray
    z: np.ndarray
    tau0: float

    @property
    def n_z(self) -> int:
        """Controller states."""
        return self.z.shape[0]


def _check_policy(policy: Policy) -> int:
    if not callable(policy) or not hasattr(policy, "initial_state") \
            or not hasattr(policy, "n_states"):
        raise TypeError("policy must be callable and have initial_state(nb) and n_states")
    nz = policy.n_states
    if isinstance(nz, bool) or not isinstance(nz, (int, np.integer)) or nz < 0:
        raise ValueError(f"policy.n_states must be an integer >= 0, got {nz!r}")
    return int(nz)


def policy_jacobian(policy: Policy, *, step: float = FD_STEP) -> PolicyJacobian:
    """Jacobian of ``policy`` at theta_m = theta_dot_m = 0, z = 0, reference zero.

    Central differences with steps ``h = step`` and ``2 h``, combined by
    Richardson extrapolation ``(4 D_h - D_2h) / 3`` (error O(h^4) for a smooth
    policy, rounding ~ 1e-16 |tau| / h). All ``4 (2 + n_z) + 1`` points are
    one batched call, as in the simulator.

    Parameters
    ----------
    policy : Policy
        Batched controller (:class:`design.simulate.Policy`); called with
        ``t = 0`` and ``RefSample(0, 0, 0)``.
    step : float
        ``h`` [rad, rad/s, controller-state units], > 0.

    Returns
    -------
    PolicyJacobian

    Raises
    ------
    ValueError
        If the two differences disagree by more than 1e-6 (1 + |entry|): the
        policy has a kink (sat, clip) within ``2 step`` of the origin (a clip
        at any ``c < 2 step`` gives slopes ``min(c, h)/h != min(c, 2h)/(2h)``;
        only a kink exactly at the origin, like ``|x|``, passes unseen). For the
        controllers of :mod:`design.controllers` the step is safe: the
        sliding-mode sat(S / phi) is linear for ``|S| < phi`` and one input is
        perturbed at a time, so ``|S| <= 2 step max(lam, 1) = 4e-5 rad/s`` at
        lam = 20, 300 times below the narrowest
        boundary layer of configs/paper.toml (phi = 0.0121 rad/s, corrected);
        the fuzzy clip of theta_dot is at +-1 rad/s.
    """
    nz = _check_policy(policy)
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a finite float > 0, got {step!r}")
    m = 2 + nz
    offsets = np.array([step, -step, 2 * step, -2 * step])
    nb = 1 + 4 * m
    U = np.zeros((nb, m))
    for j in range(m):
        U[1 + 4 * j:5 + 4 * j, j] = offsets
    z_in = U[:, 2:].copy()  # the origin z = 0 (Controller.initial_state), perturbed
    th, td = U[:, 0].copy(), U[:, 1].copy()
    th.flags.writeable = False
    td.flags.writeable = False
    tau, z_next = policy(0.0, th, td, RefSample(0.0, 0.0, 0.0), z_in)
    tau = np.asarray(tau, dtype=float)
    z_next = np.asarray(z_next, dtype=float).reshape(nb, nz)
    if tau.shape != (nb,) or not np.all(np.isfinite(tau)) or not np.all(np.isfinite(z_next)):
        raise ValueError(f"policy returned a non-finite torque/state or tau of shape {tau.shape} "
                         f"near the origin, expected ({nb},) finite")
    out = np.column_stack([tau, z_next])  # (nb, 1 + nz)
    D = np.empty((1 + nz, m))
    for j in range(m):
        p1, m1, p2, m2 = out[1 + 4 * j:5 + 4 * j]
        d1 = (p1 - m1) / (2 * step)
        d2 = (p2 - m2) / (4 * step)
        if np.any(np.abs(d1 - d2) > _FD_AGREE * (1.0 + np.abs(d1))):
            raise ValueError(f"policy is not smooth within {2 * step:g} of the origin in input {j} "
                             f"(central differences at h and 2h: {d1!r} vs {d2!r})")
        D[:, j] = (4.0 * d1 - d2) / 3.0
    return PolicyJacobian(D[0].copy(), D[1:].copy(), float(out[0, 0]))


def plant_zoh(model: FlexibleLink, alpha: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of the linearised plant over one period.

    ``[[Phi, Gam], [0, 1]] = expm([[A h, G h], [0, 0]])`` with ``A =
    model.A(alpha)`` (eq. 18) and ``G = model.G``.

    Parameters
    ----------
    model : FlexibleLink
    alpha : float
        Disturbance parameter [s/rad], in the model's range.
    h : float
        Sample period [s], > 0.

    Returns
    -------
    Phi : ndarray, (n, n)
    Gam : ndarray, (n,)
        State change per held N m over one period [state units / (N m)].
    """
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"sample period h must be > 0 s, got {h!r}")
    alpha = model.disturbance.check_alpha(alpha)
    A, G = model.A(alpha), model.G
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * h
    M[:n, n] = G * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n].copy()


def _filter(sim: SimulationParams) -> tuple[bool, float, float]:
    tau_f = float(sim.derivative_tau)
    if tau_f > 0:
        fa, fb = derivative_filter_coefficients(1.0 / float(sim.sample_rate_hz), tau_f)
        return True, fa, fb
    return False, 0.0, 0.0


def _check(model: FlexibleLink, sim: SimulationParams) -> None:
    if not isinstance(model, FlexibleLink):
        raise TypeError(f"model must be a FlexibleLink, got {type(model).__name__}")
    if not isinstance(sim, SimulationParams):
        raise TypeError(f"sim must be a SimulationParams, got {type(sim).__name__}")


def sampled_closed_loop(model: FlexibleLink, ctrl: Policy, alpha: float, sim: SimulationParams,
                        *, jacobian: PolicyJacobian | None = None) -> np.ndarray:
    """One-sample linear map ``s_k+1 = T s_k`` of the simulated loop at ``alpha``.

    Parameters
    ----------
    model : FlexibleLink
        The plant the simulator integrates.
    ctrl : Policy
        The controller as the simulator calls it (e.g. a
        :class:`design.controllers.Controller`); its discrete behaviour,
        including a controller state advanced at its own sample period, enters
        through :func:`policy_jacobian`.
    alpha : float
        Disturbance parameter [s/rad], in the model's range.
    sim : SimulationParams
        Sample rate ``sample_rate_hz`` [Hz] and derivative filter
        ``derivative_tau`` [s] (0: the true theta_dot is measured), as used by
        :func:`design.simulate.simulate`.
    jacobian : PolicyJacobian, optional
        ``policy_jacobian(ctrl)``, to reuse over many alphas.

    Returns
    -------
    ndarray, (n + n_f + n_z, n + n_f + n_z)
        ``T`` (dimensionless map on the mixed-unit state ``s`` of the module
        docstring; ``n_f = 2`` when ``derivative_tau > 0``, else 0). The loop is
        asymptotically stable iff every eigenvalue of T has modulus < 1.

    Raises
    ------
    TypeError
        If ``model`` or ``sim`` is not of the expected kind.
    ValueError
        For ``alpha`` outside the model's range, a policy that is not smooth
        at the origin (see :func:`policy_jacobian`), or a policy built for another
        sample period or derivative filter than ``sim``'s
        (:func:`design.simulate.check_policy_timing`).
    """
    _check(model, sim)
    check_policy_timing(ctrl, sim)  # the period and tau_f are the simulation's, not a second copy
    J = policy_jacobian(ctrl) if jacobian is None else jacobian
    nz = J.n_z
    if nz != _check_policy(ctrl):
        raise ValueError(f"jacobian has {nz} controller states, the policy {ctrl.n_states}")
    h = 1.0 / float(sim.sample_rate_hz)
    Phi, Gam = plant_zoh(model, alpha, h)
    n, tdi = model.n_states, model.theta_dot_index
    filt, fa, fb = _filter(sim)
    nf = 2 if filt else 0
    N = n + nf + nz
    # rows (over s_k) of this sample's measurements theta_m,k and theta_dot_m,k
    th = np.zeros(N)
    th[0] = 1.0
    td = np.zeros(N)
    if filt:
        td[0] = fb
        td[n] = -fb
        td[n + 1] = fa
    else:
        td[tdi] = 1.0
    zsel = np.zeros((nz, N))
    zsel[:, n + nf:] = np.eye(nz)
    tau_row = J.tau[0] * th + J.tau[1] * td + J.tau[2:] @ zsel
    T = np.zeros((N, N))
    T[:n, :n] = Phi
    T[:n] += np.outer(Gam, tau_row)
    if filt:
        T[n] = th
        T[n + 1] = td
    if nz:
        T[n + nf:] = np.outer(J.z[:, 0], th) + np.outer(J.z[:, 1], td) + J.z[:, 2:] @ zsel
    return T


def sampled_initial_state(model: FlexibleLink, x0: ArrayLike, sim: SimulationParams,
                          z0: ArrayLike | None = None, n_z: int = 0) -> np.ndarray:
    """The sampled state ``s_0`` that reproduces the simulator's start from ``x0``.

    The simulator starts the filter at the true theta_dot of ``x0``, i.e. as if
    ``theta_m,-1 = theta_0`` and ``a_f theta_dot_m,-1 = theta_dot_0``.

    Parameters
    ----------
    model : FlexibleLink
    x0 : array_like, (n,)
        Initial plant state (deviation from the origin).
    sim : SimulationParams
    z0 : array_like, (n_z,), optional
        Initial controller state; default zero (``Controller.initial_state``).
    n_z : int
        Controller states (used when ``z0`` is None).

    Returns
    -------
    ndarray, (n + n_f + n_z,)
    """
    _check(model, sim)
    x = np.asarray(x0, dtype=float)
    if x.shape != (model.n_states,):
        raise ValueError(f"x0 must have shape ({model.n_states},), got {x.shape}")
    z = np.zeros(int(n_z)) if z0 is None else np.asarray(z0, dtype=float).ravel()
    filt, fa, _ = _filter(sim)
    parts = [x]
    if filt:
        parts.append(np.array([x[0], x[model.theta_dot_index] / fa]))
    parts.append(z)
    return np.concatenate(parts)


def sampled_growth(model: FlexibleLink, ctrl: Policy, alphas: ArrayLike,
                   sim: SimulationParams) -> np.ndarray:
    """Largest growth rate of the sampled-data loop, ``max_i ln|lambda_i(T)| f_s``, per alpha.

    Parameters
    ----------
    model, ctrl, sim
        As for :func:`sampled_closed_loop`.
    alphas : array_like, (m,)
        Disturbance parameters [s/rad].

    Returns
    -------
    ndarray, (m,)
        Growth rate [1/s]: negative means the sampled-data loop is
        asymptotically stable at that alpha (it is the continuous-time
        equivalent ``Re s = ln|z| / h`` of the slowest-decaying eigenvalue
        ``z`` of T; ``-inf`` if T is nilpotent). Eigenvalues come from LAPACK
        ``geev`` (balanced); for the recommended design on the 4-mode link at
        1 kHz they agree with 200-bit eigenvalues of the same T to ~3e-16 in
        modulus, ~1e-12 1/s (tests/unit/test_sampled.py), and the rate changes
        by ~1e-12 1/s when the Jacobian's finite-difference step is varied
        from 1e-7 to 3e-5.

    Notes
    -----
    One matrix exponential per alpha (:func:`plant_zoh`) and one
    :func:`policy_jacobian` per call.
    """
    _check(model, sim)
    a = np.atleast_1d(np.asarray(alphas, dtype=float))
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"alphas must be a non-empty 1-D array, got shape {np.shape(alphas)}")
    J = policy_jacobian(ctrl)
    fs = float(sim.sample_rate_hz)
    out = np.empty(a.size)
    with np.errstate(divide="ignore"):
        for i, al in enumerate(a):
            lam = np.linalg.eigvals(sampled_closed_loop(model, ctrl, float(al), sim, jacobian=J))
            out[i] = float(np.max(np.log(np.abs(lam)))) * fs
    return out
