"""H-infinity / L-infinity norms in both methods: lightly damped, non-square, static, at infinity (issue 12).

References are independent of the code: closed forms (the resonance peak of a
second-order system, sigma_max of a constant vector), a number computed in
MATLAB (python-control's own test, control/tests/sysnorm_test.py), and the
other method.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from verify.certify.norms import NORM_RTOL, SystemDimensionError, hinf_norm, linf_norm, peak_gain

METHODS = ("slycot", "scipy")
EPS = np.finfo(float).eps


def _resonance(w: float, zeta: float) -> tuple[control.TransferFunction, float]:
    """1/(s^2 + 2 zeta w s + w^2) and its H-inf norm 1/(2 zeta w^2 sqrt(1 - zeta^2)) (peak at w sqrt(1 - 2 zeta^2))."""
    return control.tf([1.0], [1.0, 2 * zeta * w, w * w]), 1.0 / (2 * zeta * w * w * math.sqrt(1 - zeta**2))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("w", [1.0, 330.0])  # 330 rad/s: the link's undamped flexible mode
@pytest.mark.parametrize("zeta", [1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7])
def test_lightly_damped_resonance_peak_is_found_never_low(method, w, zeta):
    G, exact = _resonance(w, zeta)
    rel = (hinf_norm(G, method=method) - exact) / exact
    assert rel <= 1e-6
    # never low beyond what the float realisation itself carries: an entry of A
    # rounded by eps moves Re p = -zeta w by ~eps w, i.e. the peak by ~eps / zeta
    assert rel >= -(NORM_RTOL + 10 * EPS / zeta), rel


def test_python_control_scipy_method_is_low_where_ours_is_not():
    # the hazard this module avoids: control.norm(method="scipy") stops early
    G, exact = _resonance(1.0, 1e-7)
    theirs = control.norm(G, "inf", tol=1e-10, method="scipy", print_warning=False)
    assert theirs < exact * (1 - 1e-5)
    assert hinf_norm(G, method="scipy") == pytest.approx(exact, rel=1e-8)


@pytest.mark.parametrize("method", METHODS)
def test_two_close_resonances(method):
    # modes at 1 and 1.002 rad/s, zeta = 1e-4: their half-power bands (2e-4 wide)
    # are apart, so the peak is the first mode's, ~1/(2 zeta) = 5000, raised a
    # little by the second; reference: a dense grid around each mode, refined
    s = control.tf("s")
    G = 1 / (s**2 + 2e-4 * s + 1) + 1 / (s**2 + 2e-4 * 1.002 * s + 1.002**2)
    ws = np.concatenate([np.linspace(0.999, 1.001, 20001), np.linspace(1.001, 1.003, 20001)])
    grid = np.abs(G(1j * ws))
    assert grid.max() > 5000
    v = hinf_norm(G, method=method)
    assert grid.max() <= v * (1 + 1e-12)               # at least what the grid sees
    assert v == pytest.approx(grid.max(), rel=1e-6)    # a 1e-7 rad/s grid is that close to the top


@pytest.mark.parametrize("method", METHODS)
def test_mimo_value_computed_in_matlab(method):
    # python-control's control/tests/sysnorm_test.py: random 3-state 2x2 system, norm from MATLAB
    A = [[-1.017041847539126, -0.224182952826418, 0.042538079149249],
         [-0.310374015319095, -0.516461581407780, -0.119195790221750],
         [-1.452723568727942, 1.7995860837102088, -1.491935830615152]]
    B = [[0.312858596637428, -0.164879019209038], [-0.864879917324456, 0.627707287528727],
         [-0.030051296196269, 1.093265669039484]]
    C = [[1.109273297614398, 0.077359091130425, -1.113500741486764],
         [-0.863652821988714, -1.214117043615409, -0.006849328103348]]
    G = control.ss(A, B, C, np.zeros((2, 2)))
    assert hinf_norm(G, method=method) == pytest.approx(4.276759162964244, rel=1e-9)


NON_SQUARE = [
    # G(jw) = v / (jw + 1): sigma_max = |v| / |jw + 1|, largest at w = 0: |v|
    (control.ss([[-1.0]], [[1.0]], [[1.0], [2.0]], [[0.0], [0.0]]), math.sqrt(5.0)),   # 2x1
    (control.ss([[-1.0]], [[1.0, 2.0]], [[1.0]], [[0.0, 0.0]]), math.sqrt(5.0)),       # 1x2
    # [1/(s+1), 0.5]: sigma^2 = 1/(1 + w^2) + 0.25, largest at w = 0
    (control.ss([[-1.0]], [[1.0, 0.0]], [[1.0]], [[0.0, 0.5]]), math.sqrt(1.25)),     # 1x2, D != 0
    # 3x2 with two resonances on different channels: the larger peak, 1/(2 zeta) = 50 at w = 2
    (control.ss([[0, 1, 0, 0], [-1, -0.1, 0, 0], [0, 0, 0, 1], [0, 0, -4, -0.04]],
                [[0, 0], [1, 0], [0, 0], [0, 4]],
                [[1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]], np.zeros((3, 2))),
     1 / (2 * 0.01 * math.sqrt(1 - 0.01**2))),
]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("G", "exact"), NON_SQUARE)
def test_non_square_systems(method, G, exact):
    assert hinf_norm(G, method=method) == pytest.approx(exact, rel=1e-9)
    assert linf_norm(G, method=method) == pytest.approx(exact, rel=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_peak_at_infinity_is_the_feedthrough(method):
    # (2s + 1)/(s + 1): |G(jw)|^2 = (4 w^2 + 1)/(w^2 + 1) rises to 4 as w -> inf
    G = control.tf([2.0, 1.0], [1.0, 1.0])
    assert hinf_norm(G, method=method) == pytest.approx(2.0, rel=1e-9)
    assert peak_gain(*control.ssdata(control.ss(G)))[1] == math.inf


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("G", "exact"), [
    (control.ss([], [], [], [[3.0, 4.0]]), 5.0),      # dt = None, sigma_max([3, 4]) = 5
    (control.tf(2.0, 1.0), 2.0),                      # static transfer function, dt = None
])
def test_static_gains_with_timebase_none(method, G, exact):
    assert G.dt is None
    assert hinf_norm(G, method=method) == exact
    assert linf_norm(G, method=method) == exact


def test_unclear_timebases_are_refused_naming_them():
    with pytest.raises(ValueError, match=r"expected a continuous-time system \(dt = 0\), found dt = None "
                                         r"\(timebase unspecified\) for a system with 1 state"):
        hinf_norm(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]], dt=None))
    with pytest.raises(ValueError, match=r"expected a continuous-time system \(dt = 0\), found dt = 0.1"):
        hinf_norm(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1))


def test_peak_gain_refuses_inconsistent_shapes_and_rtol():
    with pytest.raises(SystemDimensionError, match=r"D must have shape \(2, 1\), found \(1, 1\)"):
        peak_gain([[-1.0]], [[1.0]], [[1.0], [1.0]], [[0.0]])
    with pytest.raises(ValueError, match=r"rtol must be in \[1e-15, 1e-2\], found 0.5"):
        peak_gain([[-1.0]], [[1.0]], [[1.0]], [[0.0]], rtol=0.5)
