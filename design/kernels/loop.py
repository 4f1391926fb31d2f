"""The compiled closed loop: :func:`run_chunk` advances tiles of runs over a range of samples.

The loop is :func:`design.simulate._simulate`'s, sample by sample and in the same order (the
divergence check and parking, the sensor, the policy, torque noise and the torque check,
recording, the zero-order hold, ETDRK4 with its sub-steps, the linear rows ``Y = P x``), but
for one *tile* of at most :data:`TILE` consecutive runs at a time, every sample of the range
before the next tile: a tile's states, registers and scratch stay in the first-level cache.
Runs are independent, so the order of tiles changes no number. A tile never spans two policy
blocks; its controller is the program of its block (:mod:`design.kernels.blocks`).

A tile works on its own contiguous copies of the batch's arrays (state, rows, controller
states, noise, per-run plant data), indexed from 0: LLVM then knows every index is >= 0, drops
numba's negative-index wrap-around and vectorises the loops over the tile's runs (with global
column indices it did neither: measured 5x slower). The copies go back after the range.

Plant data come in both layouts, ``per_run`` choosing: one plant for every run (``P1`` (rows,
n), ``W1`` (n, 3), ``sh1 = [s_half, q_half - s_half, 2 s_half]``), or one per run (``Pc``
(rows, n, nb), ``Wc`` (n, 3, nb), ``shc`` (3, nb)); the other may be a dummy. Either way a
run's arithmetic is the same, so a run gives the same bits alone, in a batch, in a block or
with its own plant.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit

from design.kernels import ops
from design.kernels.blocks import OPS, REGISTERS
from design.kernels.mathfn import fma, vexp

__all__ = ["TILE", "run_chunk", "N_REGISTERS", "ensure_fresh_cache"]

#: Runs per tile (a multiple of the 8 doubles of an AVX-512 register).
TILE = 64
N_REGISTERS = len(REGISTERS)
_O = OPS
_SURF, _EST, _FUSED, _WTS, _SMCP, _SMCE = (_O[k] for k in ("surface", "estimate", "fused", "weights",
                                                          "smc_printed", "smc_equivalent"))
_HST, _HSY, _HYB, _COPY, _ADD = (_O[k] for k in ("hinf_static", "hinf_synthesised", "hybrid", "copy",
                                                 "add"))
_OBS0, _OBS1, _LTI, _FF = (_O[k] for k in ("observer_begin", "observer_end", "lti", "feedforward"))
_THM, _TDM, _R, _RD, _RDD, _TAU = ops.THM, ops.TDM, ops.R, ops.RD, ops.RDD, ops.TAU
_TDMR = REGISTERS.index("theta_dot_meas")  # what the sensor gave, recorded (an observer rewrites theta_dot_m)

_JIT = dict(error_model="numpy", boundscheck=False, nogil=True)


@njit(inline="always", **_JIT)
def _program(code, p0, p1, par, reg, n, Z, m, acc):
    """Run ops ``code[p0:p1]`` on the tile's registers and states."""
    for q in range(p0, p1):
        op, r0, r1, r2, off, st, i0, i1 = (code[q, 0], code[q, 1], code[q, 2], code[q, 3], code[q, 4],
                                           code[q, 5], code[q, 6], code[q, 7])
        if op == _SURF:
            ops.surface(reg, n, par, off)
        elif op == _FUSED:
            ops.fused(reg, n, par, off, i0, r0, i1, m, acc)
        elif op == _EST:
            ops.estimate(reg, n, par, off, i0, r0, r2, m, acc)
        elif op == _WTS:
            ops.weights(reg, n, par, off, i0, r0, i1, m, acc)
        elif op == _SMCP:
            ops.smc_printed(reg, n, par, off)
        elif op == _SMCE:
            ops.smc_equivalent(reg, n, par, off)
        elif op == _HST:
            ops.hinf_static(reg, n, par, off, i0)
        elif op == _HSY:
            ops.hinf_synthesised(reg, n, par, off, Z, st, i0)
        elif op == _HYB:
            ops.hybrid(reg, n)
        elif op == _COPY:
            ops.copy(reg, n, r0, r2)
        elif op == _ADD:
            ops.add(reg, n, r0, r1, r2)
        elif op == _OBS0:
            ops.observer_begin(reg, n, Z, st)
        elif op == _OBS1:
            ops.observer_end(reg, n, par, off, Z, i0, r0)
        elif op == _LTI:
            ops.lti(reg, n, par, off, Z, st, i0, r2, acc)
        elif op == _FF:
            ops.feedforward(reg, n, par, off, r0, r2)


@njit(inline="always", **_JIT)
def _linear(P1, Pt, X, Y, n, per_run):
    """Y = P X over the tile (rows of exp(hL), the half-step row, outputs, checks)."""
    rows, nx = Y.shape[0], X.shape[0]
    for i in range(rows):
        if per_run:
            for j in range(n):
                Y[i, j] = Pt[i, 0, j] * X[0, j]
            for l in range(1, nx):
                for j in range(n):
                    Y[i, j] = fma(Pt[i, l, j], X[l, j], Y[i, j])
        else:
            p = P1[i, 0]
            for j in range(n):
                Y[i, j] = p * X[0, j]
            for l in range(1, nx):
                p = P1[i, l]
                for j in range(n):
                    Y[i, j] = fma(p, X[l, j], Y[i, j])


@njit(inline="always", **_JIT)
def _forcing(y, na, b, tpa):
    """(tau + a) + b exp(-alpha y): DisturbanceParams.held_forcing's order."""
    return vexp(y * na) * b + tpa


@njit(inline="always", **_JIT)
def _stages(X, Y, n, sel, s, ch, tsh, na, b, tpa, w):
    """The four forcing evaluations of an ETDRK4 step (design.expint._stepper), into w's rows
    N(x_n), N(a) + N(b), N(c). ``s, ch, tsh``: 1-D arrays of the tile (per-run data) or of
    length 1 (one plant): indexed ``[j * stride]``."""
    nx = X.shape[0]
    st = 1 if s.shape[0] > 1 else 0
    for j in range(n):
        yh = Y[nx, j]
        tp = tpa[j]
        f0 = _forcing(X[sel, j], na[j], b, tp)                          # N(x_n)
        f1 = _forcing(yh + f0 * s[j * st], na[j], b, tp)                # N(a)
        f3 = _forcing(f1 * s[j * st] + yh, na[j], b, tp)                # N(b)
        f2 = _forcing((Y[sel, j] + f0 * ch[j * st]) + f3 * tsh[j * st], na[j], b, tp)  # N(c)
        w[0, j] = f0
        w[1, j] = f1 + f3
        w[2, j] = f2


@njit(inline="always", **_JIT)
def _advance(X, Y, Xout, n, sel, W1, Wt, sh1, sht, per_run, na, b, tpa, w):
    """One ETDRK4 step of the tile (design.expint._stepper), from X with Y = P X, into Xout."""
    nx = X.shape[0]
    if b == 0.0:  # no exponential: every stage forcing is tau + a
        for j in range(n):
            w[0, j] = tpa[j]
            w[1, j] = tpa[j] + tpa[j]
            w[2, j] = tpa[j]
    elif per_run:
        _stages(X, Y, n, sel, sht[0], sht[1], sht[2], na, b, tpa, w)
    else:
        _stages(X, Y, n, sel, sh1[0:1], sh1[1:2], sh1[2:3], na, b, tpa, w)
    for i in range(nx):
        if per_run:
            for j in range(n):
                Xout[i, j] = fma(Wt[i, 2, j], w[2, j], fma(Wt[i, 1, j], w[1, j], Wt[i, 0, j] * w[0, j])) \
                    + Y[i, j]
        else:
            a0, a1, a2 = W1[i, 0], W1[i, 1], W1[i, 2]
            for j in range(n):
                Xout[i, j] = fma(a2, w[2, j], fma(a1, w[1, j], a0 * w[0, j])) + Y[i, j]  # W w (BLAS order)


@njit(cache=True, **_JIT)
def run_chunk(k0, k1, n_steps, rec, rec_base, tiles, code, par, prog,
              P1, W1, sh1, Pc, Wc, shc, per_run, sel, n_sub, neg_alpha, a, b,
              fa, fb, use_filter, noise, noise_kind, jidx, r, rd, rdd, max_rules,
              XB, Y, yf, thprev, Z, active, kdiv, xfinal, R_out, R_m):
    """Advance every tile over samples ``k0 .. k1 - 1`` (module docstring).

    ``XB`` (2, n, nb): the state of sample k is ``XB[k % 2]``, the other buffer the state of
    k - 1 (what a run that fails the check at k keeps as its final state). ``Y`` holds
    ``P x_k0`` on entry (computed here when ``k0 == 0``). Records go to ``R_out[k // rec -
    rec_base]`` (theta, theta_dot, tip) and ``R_m[...]`` (theta_dot_m, tau).
    ``noise_kind``: 0 none, 1 on theta, 2 on the torque (``noise[jidx[k]]``).
    """
    T = TILE
    nx, rows, nz = XB.shape[1], Y.shape[0], Z.shape[0]
    reg = np.empty((N_REGISTERS, T))
    acc = np.empty((4 + nz, T))
    m = np.empty((max_rules + 1, T))
    w = np.empty((3, T))
    tpa = np.empty(T)
    Xt = np.empty((2, nx, T))
    Xs = np.empty((nx, T))
    Yt = np.empty((rows, T))
    Zt = np.empty((max(nz, 1), T))
    yft, tht, nat = np.empty(T), np.empty(T), np.empty(T)
    act = np.empty(T, dtype=np.bool_)
    kdt = np.empty(T, dtype=np.int64)
    xft = np.empty((nx, T))
    nn = noise.shape[0]
    nzt = np.empty((nn, T))
    Pt = np.empty((Pc.shape[0], Pc.shape[1], T if per_run else 1))
    Wt = np.empty((Wc.shape[0], Wc.shape[1], T if per_run else 1))
    sht = np.empty((3, T if per_run else 1))
    for t in range(tiles.shape[0]):
        c0, c1, blk = tiles[t, 0], tiles[t, 1], tiles[t, 2]
        n = c1 - c0
        p0, p1 = prog[blk, 0], prog[blk, 1]
        # the tile's copies
        Xt[:, :, :n] = XB[:, :, c0:c1]
        Yt[:, :n] = Y[:, c0:c1]
        Zt[:nz, :n] = Z[:, c0:c1]
        yft[:n] = yf[c0:c1]
        tht[:n] = thprev[c0:c1]
        nat[:n] = neg_alpha[c0:c1]
        act[:n] = active[c0:c1]
        kdt[:n] = kdiv[c0:c1]
        xft[:, :n] = xfinal[:, c0:c1]
        if noise_kind != 0:
            nzt[:, :n] = noise[:, c0:c1]
        if per_run:
            Pt[:, :, :n] = Pc[:, :, c0:c1]
            Wt[:, :, :n] = Wc[:, :, c0:c1]
            sht[:, :n] = shc[:, c0:c1]
        if k0 == 0:
            _linear(P1, Pt, Xt[0], Yt, n, per_run)
        for k in range(k0, k1):
            X, Xprev = Xt[k % 2], Xt[(k + 1) % 2]
            # divergence check of sample k, and parking (design.simulate._Divergence)
            for j in range(n):
                if act[j]:
                    ok = True
                    for i in range(nx + 4, nx + 7):
                        v = Yt[i, j]
                        ok = ok and (-1.0 <= v <= 1.0)
                    if not ok:
                        kdt[j] = k
                        for i in range(nx):
                            xft[i, j] = Xprev[i, j] if k > 0 else X[i, j]
                        act[j] = False
                if not act[j]:
                    for i in range(nx):
                        X[i, j] = 0.0
                    for i in range(rows):
                        Yt[i, j] = 0.0
            # the sensor (design.simulate._Sensor); branches outside the loops, so each vectorises
            jk = jidx[k]
            rk, rdk, rddk = r[k], rd[k], rdd[k]
            if noise_kind == 1:
                for j in range(n):
                    reg[_THM, j] = X[0, j] + nzt[jk, j]
            else:
                for j in range(n):
                    reg[_THM, j] = X[0, j]
            if not use_filter:
                for j in range(n):
                    reg[_TDM, j] = X[sel, j]
            elif k > 0:
                for j in range(n):
                    yft[j] = yft[j] * fa + (reg[_THM, j] - tht[j]) * fb
                    reg[_TDM, j] = yft[j]
            else:
                for j in range(n):
                    reg[_TDM, j] = yft[j]
            for j in range(n):
                tht[j] = reg[_THM, j]
                reg[_R, j] = rk
                reg[_RD, j] = rdk
                reg[_RDD, j] = rddk
                reg[_TDMR, j] = reg[_TDM, j]
            # the policy, then torque noise and the torque check
            _program(code, p0, p1, par, reg, n, Zt, m, acc)
            if noise_kind == 2:
                for j in range(n):
                    reg[_TAU, j] = reg[_TAU, j] + nzt[jk, j]
            for j in range(n):
                if not act[j]:
                    reg[_TAU, j] = 0.0
                elif not (np.abs(reg[_TAU, j]) < np.inf):
                    kdt[j] = k
                    for i in range(nx):
                        xft[i, j] = X[i, j]
                    act[j] = False
                    reg[_TAU, j] = 0.0
            for j in range(n):
                tpa[j] = reg[_TAU, j] + a  # the hold: tau + a of the forcing
            if k % rec == 0:
                jr = k // rec - rec_base
                R_out[jr, 0, c0:c1] = Yt[nx + 1, :n]
                R_out[jr, 1, c0:c1] = Yt[nx + 2, :n]
                R_out[jr, 2, c0:c1] = Yt[nx + 3, :n]
                R_m[jr, 0, c0:c1] = reg[_TDMR, :n]
                R_m[jr, 1, c0:c1] = reg[_TAU, :n]
            if k == n_steps:
                break
            # ETDRK4 over the sample, with sub-steps (each from the Y of its start); the state of
            # k - 1 is no longer needed, so its buffer takes the result
            for q in range(n_sub):
                if q == 0:
                    _advance(X, Yt, Xprev, n, sel, W1, Wt, sh1, sht, per_run, nat, b, tpa, w)
                else:
                    _linear(P1, Pt, Xs, Yt, n, per_run)
                    _advance(Xs, Yt, Xprev, n, sel, W1, Wt, sh1, sht, per_run, nat, b, tpa, w)
                if q < n_sub - 1:
                    Xs[:, :n] = Xprev[:, :n]
            _linear(P1, Pt, Xprev, Yt, n, per_run)
        # back into the batch
        XB[:, :, c0:c1] = Xt[:, :, :n]
        Y[:, c0:c1] = Yt[:, :n]
        Z[:, c0:c1] = Zt[:nz, :n]
        yf[c0:c1] = yft[:n]
        thprev[c0:c1] = tht[:n]
        active[c0:c1] = act[:n]
        kdiv[c0:c1] = kdt[:n]
        xfinal[:, c0:c1] = xft[:, :n]


# --------------------------------------------------------------------------- the on-disk cache
def _source_digest() -> int:
    h = hashlib.sha256()
    for name in ("mathfn.py", "ops.py", "blocks.py", "loop.py"):
        h.update((Path(__file__).with_name(name)).read_bytes())
    return int.from_bytes(h.digest()[:7], "little")


#: Digest of the kernel's sources, frozen into the compiled code by :func:`_compiled_digest`.
SOURCE_DIGEST = _source_digest()


@njit(cache=True)
def _compiled_digest():
    return SOURCE_DIGEST


def ensure_fresh_cache() -> None:
    """Drop a stale on-disk compilation before the kernel runs.

    numba's cache (``cache=True``) is keyed on the source file of the cached function only
    (loop.py); the kernel also compiles in the code and constants of ops.py, mathfn.py and
    blocks.py. A cached :func:`_compiled_digest` returning another digest than the sources'
    means the cache predates a change there: both entries are flushed and recompiled.
    """
    if _compiled_digest() == SOURCE_DIGEST:
        return
    for disp in (_compiled_digest, run_chunk):
        disp._cache.flush()  # numba's FunctionCache.flush: forget the on-disk index
    _compiled_digest.recompile()
