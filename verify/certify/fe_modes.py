"""Every mode of the finite-element link, enclosed in ball arithmetic (issue 19).

The study's link is the hub-beam finite-element model of
:func:`design.plant.fe_matrices` (``n_elements`` Hermite-cubic elements, the hub
free to rotate): mass and stiffness ``M, K`` over ``[theta, beam nodal DOFs]``
(:func:`design.plant._hub_beam`), ``1 + 2 n_elements`` modes. Its matrices are
binary64 floats, i.e. exact rationals; this module encloses *all* of its modes
rigorously, so that a certificate can keep some of them exactly and bound the rest:

* ``omega_i^2`` (balls): the eigenvalues of ``M^-1 K`` (exact rational product),
  isolated by Rump's method in complex ball arithmetic (``flint.acb_mat.eig``,
  ``algorithm="rump"``): every ball holds exactly one eigenvalue, so their order
  is proved (the balls are disjoint);
* ``theta_i^2`` (balls): the hub participation of the mass-normalised mode,
  ``|v_0|^2 / (v^H M v)`` for the enclosed eigenvector ``v`` (scale-invariant, so
  the enclosure's normalisation does not matter); the rigid mode is ``e_0 / sqrt(J)``
  exactly (``K e_0 = 0``), ``theta_0^2 = 1 / M_00``;
* the sum rule ``sum_i theta_i^2 = (M^-1)_00`` exactly (``Phi Phi' = M^-1`` for the
  M-orthonormal modes), from the exact rational inverse.

What this is *not*: the continuum beam. The FE frequencies are upper bounds of the
continuum's (Rayleigh-Ritz) and its participations differ; certificates built on these
enclosures are about the FE link with every one of its modes, and say so.

The damping of mode i is the study's assumption (:func:`design.plant.modal_damping`):
``zeta`` for every mode (modal), or ``zeta omega_i / omega_1`` (Kelvin-Voigt, omega_1 the
first flexible frequency of the 24-element model as there), capped below 1.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

from flint import acb_mat, arb, arb_mat, ctx, fmpq

from design.params import PlantParams
from design.plant import _hub_beam, fe_matrices, pinned_frequencies
from verify.certify.balls import ball, qmat

__all__ = ["FEModes", "fe_modes", "EIG_PREC"]

#: Working precision [bits] of the eigen-enclosure (raised once if isolation fails).
EIG_PREC = 200


@dataclass(frozen=True, eq=False)
class FEModes:
    """Enclosures of every mode of the FE link (ascending frequency).

    Attributes
    ----------
    plant : PlantParams
    n_elements : int
    omega2 : tuple of arb
        omega_i^2 [rad^2/s^2], i = 0 (rigid, exactly 0) .. n_dof - 1.
    theta2 : tuple of arb
        theta_i^2, hub rotation of the mass-normalised mode [1/(kg m^2)].
    total : fmpq
        (M^-1)_00 = sum_i theta_i^2, exactly.
    """

    plant: PlantParams
    n_elements: int
    omega2: tuple
    theta2: tuple
    total: fmpq

    @property
    def n(self) -> int:
        """Number of modes (rigid included), 1 + 2 n_elements."""
        return len(self.omega2)

    def omega(self, i: int) -> arb:
        """omega_i [rad/s] (ball)."""
        return self.omega2[i].sqrt() if i else arb(0)

    def theta(self, i: int) -> arb:
        """theta_i >= 0 (the mode's sign is chosen so) [1/sqrt(kg m^2)]."""
        t2 = self.theta2[i]
        return t2.sqrt() if t2 > 0 else arb(0).union(t2.upper().sqrt()) if t2.upper() > 0 else arb(0)

    def zeta(self, i: int) -> arb:
        """Damping ratio of flexible mode i >= 1 (the study's damping model), a ball."""
        p = self.plant
        if p.zeta == 0.0:
            return arb(0)
        if p.damping_model == "modal":
            z = ball(p.zeta)
        else:
            w1 = ball(float(pinned_frequencies(p, 24, 1)[0]))
            z = ball(p.zeta) * self.omega(i) / w1
        cap = ball(1.0 - 1e-9)
        return z if z < cap else cap if z > cap else z.union(cap)

    def zeta_omega(self, i: int) -> arb:
        """zeta_i omega_i [1/s] (half the modal damping coefficient)."""
        return self.zeta(i) * self.omega(i)

    def tail_sum(self, n_kept: int) -> arb:
        """sum_{i > n_kept} theta_i^2 (a ball): the tail's hub participation.

        The smaller (at its upper end) of two enclosures, each rigorous: the sum of the
        tail's balls, and the sum rule minus the kept balls.
        """
        direct = sum((self.theta2[i] for i in range(n_kept + 1, self.n)), arb(0))
        rule = arb(self.total) - sum((self.theta2[i] for i in range(n_kept + 1)), arb(0))
        if direct.upper() <= rule.upper():
            return direct
        return rule

    def tail_mobility(self, n_kept: int) -> arb:
        """sum_{i > n_kept} theta_i^2 / (2 zeta_i omega_i) [s/(kg m^2)]: the inverse of the
        residual's output-strict passivity index (:mod:`verify.certify.truncation`)."""
        s = arb(0)
        for i in range(n_kept + 1, self.n):
            s += self.theta2[i] / (2 * self.zeta_omega(i))
        return s


def _enclose(A, prec: int):
    with ctx.workprec(prec):
        return acb_mat(arb_mat(A)).eig(right=True, algorithm="rump")


def fe_modes(plant: PlantParams, n_elements: int) -> FEModes:
    """Enclose every mode of the FE link of ``n_elements`` elements.

    The enclosures do not depend on the damping assumption: they are cached per geometry
    (the damping of ``plant`` is applied by :meth:`FEModes.zeta`).

    Raises
    ------
    ArithmeticError
        If the eigenvalues cannot be isolated (a multiple eigenvalue), or an enclosure
        is not real and positive where it must be.
    """
    geo = _enclosed(replace(plant, zeta=0.0, damping_model="modal"), int(n_elements))
    return FEModes(plant, int(n_elements), geo.omega2, geo.theta2, geo.total)


@functools.lru_cache(maxsize=16)
def _enclosed(plant: PlantParams, n_elements: int) -> FEModes:
    fe = fe_matrices(plant, n_elements)
    M, K = _hub_beam(fe)
    Mq, Kq = qmat(M), qmat(K)
    Minv = Mq.inv()
    A = Minv * Kq
    n = M.shape[0]
    try:
        E, R = _enclose(A, EIG_PREC)
    except ValueError:
        try:
            E, R = _enclose(A, 2 * EIG_PREC)
        except ValueError as exc:
            raise ArithmeticError(f"the FE link's modes cannot be isolated ({exc})") from exc
    with ctx.workprec(EIG_PREC):
        order = sorted(range(n), key=lambda i: float(E[i].real.mid()))
        Ma = arb_mat(Mq)
        om2, th2 = [], []
        for k, i in enumerate(order):
            e = E[i]
            if not e.imag.contains(0):
                raise ArithmeticError(f"eigenvalue {k} of M^-1 K is not real: {e}")
            lam = e.real
            if k == 0:
                if not lam.contains(0):
                    raise ArithmeticError(f"the smallest eigenvalue {lam} is not the rigid mode's 0")
                om2.append(arb(0))
                th2.append(arb(fmpq(1) / Mq[0, 0]))
                continue
            if not lam > 0:
                raise ArithmeticError(f"flexible eigenvalue {k} is not proved > 0: {lam}")
            v = [R[j, i] for j in range(n)]
            num = (v[0] * v[0].conjugate()).real
            den = arb(0)
            for a in range(n):
                row = arb(0) * 0
                for b in range(n):
                    if M[a, b] != 0.0:
                        row = row + Ma[a, b] * v[b]
                den = den + (v[a].conjugate() * row).real
            om2.append(lam)
            th2.append(num / den)
        for k in range(1, n - 1):
            if not om2[k] < om2[k + 1]:
                raise ArithmeticError(f"the enclosures of modes {k} and {k + 1} overlap")
    return FEModes(plant, int(n_elements), tuple(om2), tuple(th2), fmpq(Minv[0, 0]))
