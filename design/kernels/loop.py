"""The compiled closed loop: :func:`run_chunk` advances tiles of runs over a range of samples
(``kernel_run_chunk`` of kernel.c, called through ctypes; this module lays out its arguments).

The loop is :func:`design.simulate._simulate`'s, sample by sample and in the same order (the
divergence check and parking, the sensor, the policy, torque noise and the torque check,
recording, the zero-order hold, ETDRK4 with its sub-steps, the linear rows ``Y = P x``), but
for one *tile* of at most :data:`TILE` consecutive runs at a time, every sample of the range
before the next tile: a tile's states, registers and scratch stay in the first-level cache.
Runs are independent, so the order of tiles changes no number. A tile never spans two policy
blocks; its controller is the program of its block (:mod:`design.kernels.blocks`).

A tile works on its own contiguous copies of the batch's arrays (state, rows, controller
states, noise, per-run plant data), rows of :data:`TILE` doubles, so that every loop over the
tile's runs is a unit-stride loop the compiler vectorises. The copies go back after the range.

Plant data come in both layouts, ``per_run`` choosing: one plant for every run (``P1`` (rows,
n), ``W1`` (n, 3), ``sh1 = [s_half, q_half - s_half, 2 s_half]``), or one per run (``Pc``
(rows, n, nb), ``Wc`` (n, 3, nb), ``shc`` (3, nb)); the other may be a dummy. Either way a
run's arithmetic is the same, so a run gives the same bits alone, in a batch, in a block or
with its own plant.
"""

from __future__ import annotations

import ctypes

import numpy as np

from design.kernels.build import library

__all__ = ["TILE", "run_chunk"]

#: Runs per tile (kernel.c's TILE: a multiple of the 8 doubles of an AVX-512 register).
TILE = 32

_I64, _D = ctypes.c_int64, ctypes.c_double
_P = ctypes.c_void_p


class _Batch(ctypes.Structure):
    """kernel.c's ``Batch``, field for field."""

    _fields_ = [(n, _I64) for n in ("nx", "rows", "nz", "nb", "nn")] + \
        [(n, _P) for n in ("P1", "W1", "sh1", "Pc", "Wc", "shc")] + \
        [(n, _I64) for n in ("per_run", "sel", "n_sub")] + [("neg_alpha", _P)] + \
        [(n, _D) for n in ("a", "b", "fa", "fb")] + [("use_filter", _I64), ("noise", _P), ("noise_kind", _I64),
                                                     ("jidx", _P)] + \
        [(n, _P) for n in ("r", "rd", "rdd", "XB", "Y", "yf", "thprev", "Z", "active", "kdiv", "xfinal",
                            "R_out", "R_m")]


_DTYPES = {"jidx": np.int64, "kdiv": np.int64, "active": np.bool_}


def _ptr(name: str, a: np.ndarray) -> int:
    want = _DTYPES.get(name, np.float64)
    if a.dtype != want or not a.flags.c_contiguous:
        raise TypeError(f"kernel argument {name}: expected a C-contiguous {np.dtype(want)} array, "
                        f"got {a.dtype} {'C' if a.flags.c_contiguous else 'non-C'}-ordered")
    if name in ("XB", "Y", "yf", "thprev", "Z", "active", "kdiv", "xfinal", "R_out", "R_m") and not a.flags.writeable:
        raise TypeError(f"kernel argument {name} must be writeable")
    return a.ctypes.data


def run_chunk(k0, k1, n_steps, rec, rec_base, tiles, code, par, prog,
              P1, W1, sh1, Pc, Wc, shc, per_run, sel, n_sub, neg_alpha, a, b,
              fa, fb, use_filter, noise, noise_kind, jidx, r, rd, rdd, max_rules,
              XB, Y, yf, thprev, Z, active, kdiv, xfinal, R_out, R_m):
    """Advance every tile over samples ``k0 .. k1 - 1`` (module docstring).

    ``XB`` (2, n, nb): the state of sample k is ``XB[k % 2]``, the other buffer the state of
    k - 1 (what a run that fails the check at k keeps as its final state). ``Y`` holds
    ``P x_k0`` on entry (computed here when ``k0 == 0``). Records go to ``R_out[k // rec -
    rec_base]`` (theta, theta_dot, tip) and ``R_m[...]`` (theta_dot_m, tau).
    ``noise_kind``: 0 none, 1 on theta, 2 on the torque (``noise[jidx[k]]``). The arrays must
    be C-contiguous float64 (``jidx``, ``kdiv``, ``tiles``, ``code``, ``prog`` int64, ``active``
    bool); tiles are at most :data:`TILE` runs wide.

    Raises
    ------
    TypeError
        For an array of the wrong type or layout (nothing is written then).
    MemoryError
        If the kernel's scratch cannot be allocated.
    """
    tiles, code, prog = (np.ascontiguousarray(v, dtype=np.int64) for v in (tiles, code, prog))
    if tiles.size and int((tiles[:, 1] - tiles[:, 0]).max()) > TILE:
        raise ValueError(f"a tile may hold at most {TILE} runs")
    arrays = dict(P1=P1, W1=W1, sh1=sh1, Pc=Pc, Wc=Wc, shc=shc, neg_alpha=neg_alpha, noise=noise, jidx=jidx,
                  r=r, rd=rd, rdd=rdd, XB=XB, Y=Y, yf=yf, thprev=thprev, Z=Z, active=active, kdiv=kdiv,
                  xfinal=xfinal, R_out=R_out, R_m=R_m)
    ptrs = {k: _ptr(k, v) for k, v in arrays.items()}
    par = np.ascontiguousarray(par, dtype=np.float64)
    nx, rows, nz, nb = XB.shape[1], Y.shape[0], Z.shape[0], XB.shape[2]
    batch = _Batch(nx=nx, rows=rows, nz=nz, nb=nb, nn=noise.shape[0], per_run=int(bool(per_run)), sel=int(sel),
                   n_sub=int(n_sub), a=float(a), b=float(b), fa=float(fa), fb=float(fb),
                   use_filter=int(bool(use_filter)), noise_kind=int(noise_kind), **ptrs)
    rc = library().kernel_run_chunk(int(k0), int(k1), int(n_steps), int(rec), int(rec_base),
                                    tiles.ctypes.data, tiles.shape[0], code.ctypes.data, par.ctypes.data,
                                    prog.ctypes.data, int(max_rules), ctypes.byref(batch))
    if rc != 0:
        raise MemoryError("the compiled simulator could not allocate its scratch")
