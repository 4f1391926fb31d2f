"""The hub-beam model of the single-link flexible manipulator (paper Section II).

Hub angle theta plus an Euler-Bernoulli link clamped to the hub in the rotating
frame, point tip mass m, horizontal plane (no gravity). Kinetic and potential
energy are those of eq. 1-2 (with the hub term read as 1/2 I_h theta_dot^2 and
the strain energy as 1/2 EI w_xx^2; the paper's text has theta_dot and
omega_dot there), which lead to eq. 8-10:

    I_h theta_ddot = tau + d + EI w_xx(0, t),
    rho (x theta_ddot + w_tt) = -EI w_xxxx,
    w(0) = w_x(0) = 0,  w_xx(L) = 0,  EI w_xxx(L) = m (L theta_ddot + w_tt(L)).

The link is discretised with Hermite-cubic finite elements and reduced onto
N assumed modes (``discretisation.basis``): by default the beam part of the
first N flexible modes of the whole hub-beam system (hub free to rotate with
inertia I_h, "pinned"), so that the reduced model's poles are exactly the FE
model's first N modes and the omitted part is exactly its remaining modes
(what :mod:`verify.certify.truncation` bounds); or the link's clamped modes (the
classical assumed modes of the rotating frame). Generalised coordinates
``q = [theta, eta_1..eta_N]`` and state ``x = [q, q_dot]``:

    M q_ddot + D q_dot + K q = e_1 (tau + d(theta_dot; alpha)),

with ``d = a + b exp(-alpha theta_dot) + c theta_dot`` (eq. 4, 28), K = diag(0,
omega_i^2) and structural damping D = diag(0, 2 zeta_i omega_i) (the damping
assumption of ``plant.zeta`` / ``plant.damping_model``; for the pinned basis
this is classical modal damping of the system's modes). The rigid-link model
is the same code with N = 0 (M = J = I_h + rho L^3/3 + m L^2).

Centrifugal stiffening and terms quadratic in w are neglected, as in the paper.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from functools import cached_property

import control
import numpy as np
import scipy.linalg

from design.params import ConfigError, DiscretisationParams, DisturbanceParams, PlantParams

__all__ = [
    "FEMatrices",
    "FlexibleLink",
    "build_model",
    "clamped_frequencies",
    "fe_matrices",
    "pinned_frequencies",
    "pinned_modes",
    "modal_damping",
    "resolution_error",
    "RESOLUTION_TOL",
    "paper_eq30_tf",
    "rigid_tf",
    "OUTPUTS",
]

#: Output names of :meth:`FlexibleLink.linearise`, in order.
OUTPUTS = ("theta", "theta_dot", "tip_deflection", "root_moment")

# 4-point Gauss-Legendre on [0, 1]: exact to degree 7, enough for every
# element integral below (mass: degree 6, coupling: 4, stiffness: 2).
_GX, _GW = np.polynomial.legendre.leggauss(4)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


def _hermite(xi: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Hermite-cubic shape functions and their second x-derivatives.

    Returns arrays of shape (len(xi), 4) for DOFs (w_0, w'_0, w_1, w'_1).
    """
    xi = np.asarray(xi, dtype=float)
    n = np.stack(
        [
            1 - 3 * xi**2 + 2 * xi**3,
            h * (xi - 2 * xi**2 + xi**3),
            3 * xi**2 - 2 * xi**3,
            h * (-(xi**2) + xi**3),
        ],
        axis=-1,
    )
    nxx = np.stack(
        [(-6 + 12 * xi) / h**2, (-4 + 6 * xi) / h, (6 - 12 * xi) / h**2, (-2 + 6 * xi) / h],
        axis=-1,
    )
    return n, nxx


@dataclass(frozen=True)
class FEMatrices:
    """Finite-element matrices of the clamped link (node 0 removed).

    Attributes
    ----------
    M : ndarray, (2n, 2n)
        Beam mass matrix incl. the tip mass, rho int N^T N + m N(L)^T N(L) [kg].
    K : ndarray, (2n, 2n)
        Bending stiffness matrix EI int N''^T N'' [N/m].
    coupling : ndarray, (2n,)
        Hub-beam inertial coupling rho int x N + m L N(L) [kg m].
    J : float
        Rigid inertia I_h + rho L^3/3 + m L^2 [kg m^2].
    tip : ndarray, (2n,)
        Row giving w(L) from the nodal DOFs.
    root_curvature : ndarray, (2n,)
        Row giving w_xx(0) from the nodal DOFs [1/m^2 per m].
    """

    M: np.ndarray
    K: np.ndarray
    coupling: np.ndarray
    J: float
    tip: np.ndarray
    root_curvature: np.ndarray


@functools.lru_cache(maxsize=64)
def fe_matrices(plant: PlantParams, n_elements: int) -> FEMatrices:
    """Assemble the Hermite-cubic FE matrices of the clamped link with tip mass.

    Cached (the arguments are hashable; building a model asks for the same mesh more than
    once); the returned arrays are read-only.

    Parameters
    ----------
    plant : PlantParams
        Physical parameters (SI).
    n_elements : int
        Number of equal elements (>= 1).
    """
    DiscretisationParams(n_elements=n_elements, n_modes=0)  # validates the count
    L, EI, rho, m = plant.L, plant.EI, plant.rho, plant.m
    h = L / n_elements
    ndof = 2 * (n_elements + 1)
    M = np.zeros((ndof, ndof))
    K = np.zeros((ndof, ndof))
    cpl = np.zeros(ndof)
    Ng, Nxxg = _hermite(_GX, h)
    Me = rho * h * (Ng.T * _GW) @ Ng
    Ke = EI * h * (Nxxg.T * _GW) @ Nxxg
    # the even elements, then the odd ones: within each set the 4 x 4 blocks are disjoint, and an
    # entry gets at most two contributions (a + b == b + a), so this is the element loop exactly
    for parity in (0, 1):
        first = 2 * np.arange(parity, n_elements, 2)
        rows = (first[:, None] + np.arange(4))[:, :, None]
        cols = (first[:, None] + np.arange(4))[:, None, :]
        M[rows, cols] += Me
        K[rows, cols] += Ke
    Ce = rho * h * (Ng.T * _GW)  # element coupling: Ce @ x at the element's Gauss points x
    for e in range(n_elements):
        cpl[2 * e:2 * e + 4] += Ce @ (e * h + h * _GX)
    tip = np.zeros(ndof)
    tip[-2] = 1.0
    M += m * np.outer(tip, tip)
    cpl += m * L * tip
    _, nxx0 = _hermite(np.array([0.0]), h)
    root = np.zeros(ndof)
    root[:4] = nxx0[0]
    free = slice(2, None)  # clamped root: w(0) = w_x(0) = 0
    out = FEMatrices(
        M=M[free, free],
        K=K[free, free],
        coupling=cpl[free],
        J=plant.J_rigid,
        tip=tip[free],
        root_curvature=root[free],
    )
    for a in (out.M, out.K, out.coupling, out.tip, out.root_curvature):
        a.flags.writeable = False
    return out


def _lowest_modes(
    K: np.ndarray, M: np.ndarray, k: int, shift: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``k`` eigenpairs of ``K v = lam M v``, by shift-and-invert.

    Solving ``M v = mu (K + shift M) v`` for the largest mu gives the low end of
    the spectrum to relative accuracy; a direct ``eigh(K, M)`` resolves it only
    to ``eps * lam_max``, which is ~1e-6 relative for mode 1 at 80 elements.

    Returns eigenvalues (ascending) and M-orthonormal eigenvectors.
    """
    n = K.shape[0]
    k = min(k, n)
    mu, V = scipy.linalg.eigh(M, K + shift * M, subset_by_index=[n - k, n - 1])
    lam = 1.0 / mu[::-1] - shift
    V = V[:, ::-1]
    V = V / np.sqrt(np.einsum("ij,ik,kj->j", V, M, V))
    return lam, V


def clamped_frequencies(plant: PlantParams, n_elements: int, k: int = 5) -> np.ndarray:
    """First ``k`` natural frequencies of the link clamped at the hub [rad/s]."""
    fe = fe_matrices(plant, n_elements)
    w2, _ = _lowest_modes(fe.K, fe.M, k)
    return np.sqrt(np.maximum(w2, 0.0))


def _after_zero(B: np.ndarray) -> np.ndarray:
    """``block_diag(0, B)``: the hub's zero row and column before ``B`` (scipy's block_diag
    costs ~0.25 ms a call through its array-API layer, a tenth of a plant built in the
    worst-case search and the Monte Carlo tasks)."""
    n = B.shape[0]
    out = np.zeros((n + 1, n + 1), dtype=float)
    out[1:, 1:] = B
    return out


def _hub_beam(fe: FEMatrices) -> tuple[np.ndarray, np.ndarray]:
    """Mass and stiffness of the whole system, DOFs ``[theta, beam nodal DOFs]``."""
    M = np.block([[np.array([[fe.J]]), fe.coupling[None, :]], [fe.coupling[:, None], fe.M]])
    K = _after_zero(fe.K)
    return M, K


@functools.lru_cache(maxsize=64)
def pinned_modes(plant: PlantParams, n_elements: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Rigid mode and the first ``k`` flexible modes of the hub-beam FE model (hub free).

    Cached (the arguments are hashable); the returned arrays are read-only.

    Returns
    -------
    omega : ndarray, (k + 1,)
        Natural frequencies [rad/s]; ``omega[0] = 0`` (rigid-body rotation).
    Phi : ndarray, (1 + 2 n_elements, k + 1)
        Mass-normalised mode shapes over ``[theta, beam DOFs]``; row 0 is the
        hub rotation theta_i of each mode. Each flexible mode is signed so that
        its tip deflection is positive, the rigid mode so that theta_0 > 0.
    """
    fe = fe_matrices(plant, n_elements)
    M, K = _hub_beam(fe)
    # The shift makes K + shift M definite despite the rigid mode; the shift is
    # the first clamped eigenvalue, so the low modes stay well separated.
    shift = float(_lowest_modes(fe.K, fe.M, 1)[0][0])
    w2, V = _lowest_modes(K, M, min(k, fe.M.shape[0]) + 1, shift=shift)
    w2[0] = 0.0  # the rigid mode, exactly
    sign = np.sign(np.concatenate([[V[0, 0]], fe.tip @ V[1:, 1:]]))
    sign[sign == 0] = 1.0
    omega, Phi = np.sqrt(np.maximum(w2, 0.0)), V * sign
    omega.flags.writeable = False
    Phi.flags.writeable = False
    return omega, Phi


def pinned_frequencies(plant: PlantParams, n_elements: int, k: int = 5) -> np.ndarray:
    """First ``k`` flexible frequencies with the hub free to rotate (inertia I_h) [rad/s].

    The zero-frequency rigid-body mode is dropped.
    """
    return pinned_modes(plant, n_elements, k)[0][1:]


def modal_damping(plant: PlantParams, omega: np.ndarray) -> np.ndarray:
    """Damping ratio of flexible modes of frequencies ``omega`` [rad/s] under ``plant``'s model.

    ``"modal"``: ``zeta`` for every mode. ``"kelvin_voigt"``: ``zeta omega_i / omega_1``,
    with omega_1 the first flexible frequency of the FE model (stiffness-proportional
    damping D = (2 zeta / omega_1) K). Ratios are capped just below 1 (critically damped).
    """
    omega = np.asarray(omega, dtype=float)
    if plant.zeta == 0.0 or omega.size == 0:
        return np.zeros(omega.shape)
    if plant.damping_model == "modal":
        z = np.full(omega.shape, plant.zeta)
    else:
        w1 = pinned_frequencies(plant, 24, 1)[0]
        z = plant.zeta * omega / w1
    return np.minimum(z, 1.0 - 1e-9)


def resolution_error(plant: PlantParams, n_elements: int, n_modes: int, basis: str = "pinned"
                     ) -> float:
    """Estimated relative error of the highest kept mode's FE frequency.

    Richardson estimate from the meshes of ``n_elements`` and ``2 n_elements``
    elements (Hermite cubics converge as h^4): ``(omega_n - omega_2n) / omega_2n * 16/15``.
    0 for ``n_modes = 0``.
    """
    if n_modes == 0:
        return 0.0
    f = pinned_frequencies if basis == "pinned" else clamped_frequencies
    w1 = f(plant, n_elements, n_modes)[-1]
    w2 = f(plant, 2 * n_elements, n_modes)[-1]
    return float(abs(w1 - w2) / w2 * 16.0 / 15.0)


#: Largest allowed :func:`resolution_error` of the highest kept mode.
RESOLUTION_TOL = 1e-3


@dataclass(frozen=True)
class FlexibleLink:
    """Reduced hub-beam model ``M q_ddot + D q_dot + K q = e_1 (tau + d)``.

    Build with :func:`build_model`. State ``x = [theta, eta, theta_dot, eta_dot]``
    of size ``2 (N + 1)``. In first-order form ``x_dot = F x + G (tau + d)``,
    which is what the simulator integrates and what :meth:`linearise` perturbs.

    Attributes
    ----------
    plant, disturbance : PlantParams, DisturbanceParams
    n_elements, n_modes : int
    M, D, K : ndarray, (N+1, N+1)
        Reduced mass [kg m^2 / kg], structural damping and stiffness matrices.
    omega_modes : ndarray, (N,)
        Natural frequencies of the kept assumed modes [rad/s]: the system's
        flexible frequencies (pinned basis) or the clamped link's (clamped basis).
    tip_row, moment_row : ndarray, (N+1,)
        Rows giving w(L, t) [m] and the elastic root moment EI w_xx(0, t) [N m] from q.
    basis : str
        ``"pinned"`` or ``"clamped"`` (:class:`~design.params.DiscretisationParams`).
    zeta_modes : ndarray, (N,)
        Damping ratio of each kept mode's coordinate [-].
    """

    plant: PlantParams
    disturbance: DisturbanceParams
    n_elements: int
    n_modes: int
    M: np.ndarray
    D: np.ndarray
    K: np.ndarray
    omega_modes: np.ndarray
    tip_row: np.ndarray
    moment_row: np.ndarray
    basis: str = "pinned"
    zeta_modes: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        """Number of first-order states, 2 (N + 1)."""
        return 2 * (self.n_modes + 1)

    @property
    def theta_dot_index(self) -> int:
        """Index of theta_dot in the state vector."""
        return self.n_modes + 1

    @cached_property
    def F(self) -> np.ndarray:
        """State matrix without the disturbance, (n_states, n_states)."""
        nq = self.n_modes + 1
        Minv = np.linalg.inv(self.M)
        return np.block([[np.zeros((nq, nq)), np.eye(nq)], [-Minv @ self.K, -Minv @ self.D]])

    @cached_property
    def G(self) -> np.ndarray:
        """Input column for a hub torque (tau or d), (n_states,)."""
        nq = self.n_modes + 1
        return np.concatenate([np.zeros(nq), np.linalg.solve(self.M, np.eye(nq)[:, 0])])

    def tip_for_hub_motion(self, omega: float) -> float:
        """Steady-state tip deflection amplitude |w(L)| [m] per rad of a prescribed hub motion
        theta = sin(omega t) (perfect tracking of a sine at ``omega`` [rad/s]).

        The flexible rows of ``M q'' + D q' + K q = e_1 (tau + d)`` with theta given are
        ``M_ff f'' + D_ff f' + K_ff f = -(M_f0 theta'' + D_f0 theta' + K_f0 theta)``; solved at
        ``omega`` as a phasor. ``w(L)`` is the elastic deflection (``tip_row``), so a rigid
        rotation gives 0; as omega -> 0 it tends to the static cantilever deflection under the
        inertial load of the hub acceleration, omega^2 (m L^4 / (3 EI) + 11 rho L^5 / (120 EI)).
        """
        if not (math.isfinite(omega) and omega >= 0):
            raise ValueError(f"omega must be a finite frequency >= 0 rad/s, got {omega!r}")
        if self.n_modes == 0:
            return 0.0
        w2, jw = omega**2, 1j * omega
        Z = -w2 * self.M[1:, 1:] + jw * self.D[1:, 1:] + self.K[1:, 1:]
        f = np.linalg.solve(Z, -(-w2 * self.M[1:, 0] + jw * self.D[1:, 0] + self.K[1:, 0]))
        return float(abs(self.tip_row[0] + self.tip_row[1:] @ f))

    @cached_property
    def C(self) -> np.ndarray:
        """Output matrix for :data:`OUTPUTS`, (4, n_states)."""
        nq = self.n_modes + 1
        C = np.zeros((4, self.n_states))
        C[0, 0] = 1.0
        C[1, nq] = 1.0
        C[2, :nq] = self.tip_row
        C[3, :nq] = self.moment_row
        return C

    def disturbance_torque(self, theta_dot: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """d(theta_dot; alpha) [N m] (eq. 4): :meth:`DisturbanceParams.torque`."""
        return self.disturbance.torque(theta_dot, alpha)

    def rhs(self, x: np.ndarray, tau: np.ndarray, alpha: np.ndarray) -> np.ndarray:
        """Nonlinear right-hand side, batched over leading axes.

        Parameters
        ----------
        x : ndarray, (..., n_states)
        tau : ndarray, (...)
            Joint torque [N m].
        alpha : ndarray, (...)
            Disturbance uncertainty parameter [s/rad].
        """
        x = np.asarray(x, dtype=float)
        u = tau + self.disturbance_torque(x[..., self.theta_dot_index], alpha)
        return x @ self.F.T + np.asarray(u)[..., None] * self.G

    def damping_coefficient(self, alpha: float) -> float:
        """theta_dot coefficient of the linearised disturbance, c - b alpha [N m s/rad]
        (:meth:`DisturbanceParams.slope`). Positive means the disturbance feeds energy in."""
        return self.disturbance.slope(alpha)

    def A(self, alpha: float) -> np.ndarray:
        """Linearised state matrix at theta_dot = 0 (eq. 18): F + G (c - b alpha) e_td^T."""
        A = self.F.copy()
        A[:, self.theta_dot_index] += self.G * self.damping_coefficient(alpha)
        return A

    def A_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A0, A1)`` with ``A(alpha) = A0 + alpha A1`` exactly."""
        A0 = self.A(0.0)
        A1 = np.zeros_like(A0)
        A1[:, self.theta_dot_index] = self.disturbance.slope_affine()[1] * self.G
        return A0, A1

    @property
    def offset_torque(self) -> float:
        """Constant part of the linearised disturbance, a + b [N m] (eq. 18)."""
        return self.disturbance.offset

    def linearise(self, alpha: float, *, disturbance_input: bool = False) -> control.StateSpace:
        """Linearisation about theta_dot = 0 (eq. 18) as a ``control.StateSpace``.

        Parameters
        ----------
        alpha : float
            Must lie in the disturbance's alpha range.
        disturbance_input : bool
            If True, add a second input ``w``: an external torque entering
            where tau and d do. The constant part a + b of d is not an input;
            see :attr:`offset_torque`.

        Returns
        -------
        control.StateSpace
            Inputs ``tau`` (and ``w``); outputs :data:`OUTPUTS`.
        """
        alpha = self.disturbance.check_alpha(alpha)
        B = self.G[:, None]
        inputs = ["tau"]
        if disturbance_input:
            B = np.hstack([B, B])
            inputs.append("w")
        nq = self.n_modes + 1
        states = ["theta"] + [f"eta{i + 1}" for i in range(self.n_modes)]
        states = states + [f"{s}_dot" for s in states]
        assert len(states) == 2 * nq
        return control.ss(
            self.A(alpha),
            B,
            self.C,
            np.zeros((4, B.shape[1])),
            inputs=inputs,
            outputs=list(OUTPUTS),
            states=states,
            name=f"link_N{self.n_modes}",
        )

    #: python-control's (and MATLAB's) spelling of :meth:`linearise`.
    linearize = linearise


def build_model(
    plant: PlantParams | None = None,
    disturbance: DisturbanceParams | None = None,
    discretisation: DiscretisationParams | None = None,
    *,
    check_resolution: bool = True,
) -> FlexibleLink:
    """Build the reduced flexible-link model (defaults: the paper's example).

    The FE model of ``discretisation.n_elements`` elements is projected onto
    the beam part of its first ``discretisation.n_modes`` modes in
    ``discretisation.basis`` (pinned: modes of the whole hub-beam system;
    clamped: modes with the hub held), mass-normalised and signed so that the
    tip deflection is positive. The generalised coordinates stay
    ``q = [theta, eta]`` (theta the hub angle). Damping: ``plant.zeta`` and
    ``plant.damping_model`` (:func:`modal_damping`) on the kept modes' own
    coordinates, which for the pinned basis is exactly modal (classical)
    damping of the system's modes.

    ``check_resolution=False`` skips the mesh check below (it solves the eigenproblem of a
    twice finer mesh, most of the cost of a model): for a caller that builds many plants of a
    box it has checked itself (:func:`verify.study.box.check_box_resolution`).

    Raises
    ------
    ConfigError
        If the mesh does not resolve the highest kept mode to
        :data:`RESOLUTION_TOL` (relative frequency error, Richardson estimate).
    """
    plant = plant or PlantParams()
    disturbance = disturbance or DisturbanceParams()
    disc = discretisation or DiscretisationParams()
    fe = fe_matrices(plant, disc.n_elements)
    N = disc.n_modes
    if N > 0 and check_resolution:
        err = resolution_error(plant, disc.n_elements, N, disc.basis)
        if not err <= RESOLUTION_TOL:
            raise ConfigError(
                f"discretisation.n_elements = {disc.n_elements} resolves mode {N} "
                f"(discretisation.n_modes) only to a relative frequency error of {err:.2g}; "
                f"allowed at most {RESOLUTION_TOL:g}: use more elements (about 3 per kept mode)")
    if N > 0 and disc.basis == "pinned":
        w_all, V = pinned_modes(plant, disc.n_elements, N)
        omega, Phi = w_all[1:], V[1:, 1:]
    elif N > 0:
        w2, Phi = _lowest_modes(fe.K, fe.M, N)
        sign = np.sign(fe.tip @ Phi)
        sign[sign == 0] = 1.0
        Phi = Phi * sign
        omega = np.sqrt(np.maximum(w2, 0.0))
    else:
        Phi = np.zeros((fe.M.shape[0], 0))
        omega = np.zeros(0)
    c = fe.coupling @ Phi
    Mbb = Phi.T @ fe.M @ Phi
    M = np.block([[np.array([[fe.J]]), c[None, :]], [c[:, None], 0.5 * (Mbb + Mbb.T)]])
    # both bases diagonalise the beam stiffness: Phi' K Phi = diag(omega^2)
    K = _after_zero(np.diag(omega**2))
    zeta = modal_damping(plant, omega)
    D = _after_zero(np.diag(2.0 * zeta * omega))
    tip_row = np.concatenate([[0.0], fe.tip @ Phi])
    moment_row = np.concatenate([[0.0], plant.EI * (fe.root_curvature @ Phi)])
    return FlexibleLink(
        plant=plant,
        disturbance=disturbance,
        n_elements=disc.n_elements,
        n_modes=N,
        M=M,
        D=D,
        K=K,
        omega_modes=omega,
        tip_row=tip_row,
        moment_row=moment_row,
        basis=disc.basis,
        zeta_modes=zeta,
    )


def rigid_tf(plant: PlantParams, disturbance: DisturbanceParams, alpha: float) -> control.TransferFunction:
    """Hand-derived rigid-link transfer function theta/tau at theta_dot = 0.

    From J theta_ddot = tau + a + b (1 - alpha theta_dot) + c theta_dot with
    J = I_h + rho L^3/3 + m L^2:  theta/tau = 1 / (J s^2 + (b alpha - c) s).
    """
    J = plant.J_rigid
    return control.tf([1.0], [J, -disturbance.slope(alpha), 0.0])


def paper_eq30_tf(alpha: float, disturbance: DisturbanceParams | None = None) -> control.TransferFunction:
    """The paper's linearised transfer function of eq. 30, as printed.

    ``s / (s^2 + 0.2 alpha - 0.02)``; with the paper's numbers 0.2 = b and
    0.02 = c, i.e. ``s / (s^2 + b alpha - c)``.
    """
    d = disturbance or DisturbanceParams()
    return control.tf([1.0, 0.0], [1.0, 0.0, -d.slope(alpha)])
