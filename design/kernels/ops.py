"""The compiled operations of a controller program (:mod:`design.kernels.blocks`), one per block.

Each works on a tile of ``n`` runs: ``reg`` (registers, n_registers x tile) holds the per-run
signals, ``par[off:]`` the block's parameters in the layout its ``emit`` wrote, ``Z[st:, c0:c0+n]``
its controller states (the tile's copy, rows from ``st``). Every loop is over the runs of the
tile with a straight-line body, so LLVM vectorises it (exp and tanh are
:mod:`design.kernels.mathfn`'s). The arithmetic and its order are the numpy definitions'
(each block's docstring); where numpy multiplies by a matrix (BLAS), the products are summed
left to right with one fused multiply-add per term, the order of OpenBLAS's kernels.
"""

from __future__ import annotations

from numba import njit

from design.kernels.blocks import REGISTERS
from design.kernels.mathfn import fma, vexp, vtanh

_R = {name: i for i, name in enumerate(REGISTERS)}
THM, TDM, R, RD, RDD = _R["theta_m"], _R["theta_dot_m"], _R["r"], _R["r_dot"], _R["r_ddot"]
E, ED, S, DH, KS, KI = _R["e"], _R["e_dot"], _R["S"], _R["d_hat"], _R["k_s"], _R["k_i"]
TS, TI, TAU, THR = _R["tau_s"], _R["tau_inf"], _R["tau"], _R["theta_raw"]
AH = _R["alpha_hat"]

_JIT = dict(error_model="numpy", boundscheck=False)


@njit(inline="always", **_JIT)
def _sat(x):
    x = -1.0 if x < -1.0 else x  # NaN stays NaN, as numpy's minimum(maximum(x, -1), 1)
    return 1.0 if x > 1.0 else x


@njit(**_JIT)
def surface(reg, n, par, off):
    lam = par[off]
    for j in range(n):
        e = reg[R, j] - reg[THM, j]
        ed = reg[RD, j] - reg[TDM, j]
        reg[E, j] = e
        reg[ED, j] = ed
        reg[S, j] = lam * e + ed


@njit(**_JIT)
def _memberships(reg, n, par, off, nr, src, m, shift):
    """m[l, :n] = exp(z_l - max_l z_l) (or exp(z_l)), z_l = (clip(u) - c_l)^2 nhp_l."""
    lo, hi = par[off], par[off + 1]
    for l in range(nr):
        c, q = par[off + 2 + l], par[off + 2 + nr + l]
        for j in range(n):
            u = reg[src, j]
            u = lo if u < lo else u
            u = hi if u > hi else u
            d = u - c
            m[l, j] = d * d * q
    if shift:
        mx = m[nr]  # spare row: the running maximum
        for j in range(n):
            mx[j] = m[0, j]
        for l in range(1, nr):
            for j in range(n):
                v = m[l, j]
                mx[j] = v if not mx[j] >= v else mx[j]  # NaN wins, as numpy's maximum
        for l in range(nr):
            for j in range(n):
                m[l, j] = vexp(m[l, j] - mx[j])
    else:
        for l in range(nr):
            for j in range(n):
                m[l, j] = vexp(m[l, j])


@njit(**_JIT)
def estimate(reg, n, par, off, nr, src, dst, m, acc):
    _memberships(reg, n, par, off, nr, src, m, True)
    y = off + 2 + 2 * nr
    num, den = acc[0], acc[1]
    for j in range(n):
        num[j] = m[0, j] * par[y]
        den[j] = m[0, j]
    for l in range(1, nr):
        yl = par[y + l]
        for j in range(n):
            num[j] = fma(m[l, j], yl, num[j])  # BLAS's order: one fused multiply-add per term
            den[j] = den[j] + m[l, j]
    for j in range(n):
        reg[dst, j] = num[j] / den[j]


@njit(**_JIT)
def _eq21(reg, n, om_s, om_i, normalise):
    """k_s, k_i from omega_sf, omega_if and d_hat (eq. 21; design.fuzzy._eq21)."""
    for j in range(n):
        dh = reg[DH, j]
        reg[KS, j] = vtanh(0.5 * om_s[j] * dh)
        reg[KI, j] = vtanh(0.5 * om_i[j] * dh)
    if normalise:
        for j in range(n):
            fs, fi, os_, oi = reg[KS, j], reg[KI, j], om_s[j], om_i[j]
            tot = fs + fi
            ok = tot != 0.0
            ks = (fs if ok else os_) / (tot if ok else os_ + oi)
            reg[KS, j] = ks
            reg[KI, j] = 1.0 - ks


@njit(**_JIT)
def fused(reg, n, par, off, nr, src, flags, m, acc):
    _memberships(reg, n, par, off, nr, src, m, (flags & 1) != 0)
    P = off + 2 + 2 * nr  # (nr, 4) row-major: y, omega_s, omega_i, 1
    v0, v1, v2, v3 = acc[0], acc[1], acc[2], acc[3]
    for j in range(n):
        w = m[0, j]
        v0[j] = w * par[P]
        v1[j] = w * par[P + 1]
        v2[j] = w * par[P + 2]
        v3[j] = w * par[P + 3]
    for l in range(1, nr):
        p0, p1, p2, p3 = par[P + 4 * l], par[P + 4 * l + 1], par[P + 4 * l + 2], par[P + 4 * l + 3]
        for j in range(n):
            w = m[l, j]
            v0[j] = fma(w, p0, v0[j])  # the matrix product's order (design.fuzzy.FusedFuzzy)
            v1[j] = fma(w, p1, v1[j])
            v2[j] = fma(w, p2, v2[j])
            v3[j] = fma(w, p3, v3[j])
    for j in range(n):
        reg[DH, j] = v0[j] / v3[j]
        v1[j] = v1[j] / v3[j]
        v2[j] = v2[j] / v3[j]
    _eq21(reg, n, v1, v2, (flags & 2) != 0)


@njit(**_JIT)
def weights(reg, n, par, off, nr, src, flags, m, acc):
    _memberships(reg, n, par, off, nr, src, m, True)
    ps = off + 2 + 2 * nr
    pi = ps + nr
    s, i, den = acc[0], acc[1], acc[2]
    for j in range(n):
        w = m[0, j]
        s[j] = w * par[ps]
        i[j] = w * par[pi]
        den[j] = w
    for l in range(1, nr):
        a, b = par[ps + l], par[pi + l]
        for j in range(n):
            w = m[l, j]
            s[j] = fma(w, a, s[j])
            i[j] = fma(w, b, i[j])
            den[j] = den[j] + w
    for j in range(n):
        s[j] = s[j] / den[j]
        i[j] = i[j] / den[j]
    _eq21(reg, n, s, i, (flags & 2) != 0)


@njit(**_JIT)
def smc_printed(reg, n, par, off):
    k, inv_phi = par[off], par[off + 1]
    for j in range(n):
        s = reg[S, j]
        reg[TS, j] = s - _sat(s * inv_phi) * k


@njit(**_JIT)
def smc_equivalent(reg, n, par, off):
    Jl, J, k, inv_phi = par[off], par[off + 1], par[off + 2], par[off + 3]
    for j in range(n):
        out = Jl * reg[ED, j] + J * reg[RDD, j]
        out = out - reg[DH, j]
        reg[TS, j] = out + _sat(reg[S, j] * inv_phi) * k


@njit(**_JIT)
def hinf_static(reg, n, par, off, which):
    K = par[off]
    src = E if which == 0 else (THM if which == 1 else (S if which == 2 else ED))
    Ks = -K if which == 1 else K
    for j in range(n):
        reg[TI, j] = Ks * reg[src, j]


@njit(**_JIT)
def hinf_synthesised(reg, n, par, off, Z, st, ff):
    ke, ked, ad, bd, scale, J = par[off], par[off + 1], par[off + 2], par[off + 3], par[off + 4], \
        par[off + 5]
    for j in range(n):
        v = Z[st, j]
        u = (ke * reg[E, j] + ked * reg[ED, j]) * bd
        Z[st, j] = ad * v + u
        reg[TI, j] = scale * v
    if ff:
        for j in range(n):
            reg[TI, j] = reg[TI, j] + (J * reg[RDD, j] - reg[DH, j])


@njit(**_JIT)
def hybrid(reg, n):
    for j in range(n):
        reg[TAU, j] = reg[KS, j] * reg[TS, j] + reg[KI, j] * reg[TI, j]


@njit(**_JIT)
def copy(reg, n, src, dst):
    for j in range(n):
        reg[dst, j] = reg[src, j]


@njit(**_JIT)
def add(reg, n, a, b, dst):
    for j in range(n):
        reg[dst, j] = reg[a, j] + reg[b, j]


@njit(**_JIT)
def observer_begin(reg, n, Z, st):
    for j in range(n):
        reg[THR, j] = reg[THM, j]
        reg[THM, j] = Z[st, j]
        reg[TDM, j] = Z[st + 1, j]


@njit(**_JIT)
def observer_end(reg, n, par, off, Z, st, dh):
    p00, p01, g00, g01 = par[off], par[off + 1], par[off + 2], par[off + 3]
    p10, p11, g10, g11, J = par[off + 4], par[off + 5], par[off + 6], par[off + 7], par[off + 8]
    src = dh if dh >= 0 else THR  # a register that exists: loaded always, used only if dh >= 0
    for j in range(n):
        v = reg[src, j]
        d = v if dh >= 0 else 0.0
        u = (reg[TAU, j] + d) / J
        a, b, y = Z[st, j], Z[st + 1, j], reg[THR, j]
        Z[st, j] = p00 * a + p01 * b + g00 * y + g01 * u
        Z[st + 1, j] = p10 * a + p11 * b + g10 * y + g11 * u


@njit(**_JIT)
def lti(reg, n, par, off, Z, st, nz, dst, acc):
    D0, D1 = par[off], par[off + 1]
    Cc, A, B = off + 2, off + 2 + nz, off + 2 + nz + nz * nz
    y0, y1 = acc[0], acc[1]
    for j in range(n):
        y0[j] = reg[THM, j] - reg[R, j]
        y1[j] = reg[TDM, j] - reg[RD, j]
        reg[dst, j] = y0[j] * D0 + y1[j] * D1
    for l in range(nz):
        c = par[Cc + l]
        for j in range(n):
            reg[dst, j] = reg[dst, j] + Z[st + l, j] * c
    for i in range(nz):  # z+ into acc rows 2.., then copied (every row reads the old z)
        zi = acc[2 + i]
        for j in range(n):
            zi[j] = Z[st, j] * par[A + i * nz]
        for l in range(1, nz):
            a = par[A + i * nz + l]
            for j in range(n):
                zi[j] = zi[j] + Z[st + l, j] * a
        b0, b1 = par[B + 2 * i], par[B + 2 * i + 1]
        for j in range(n):
            zi[j] = zi[j] + (y0[j] * b0 + y1[j] * b1)
    for i in range(nz):
        for j in range(n):
            Z[st + i, j] = acc[2 + i, j]


@njit(**_JIT)
def feedforward(reg, n, par, off, src, dst):
    J, a, b, c, alpha = par[off], par[off + 1], par[off + 2], par[off + 3], par[off + 4]
    s = src if src >= 0 else RD  # a register that exists; read only when src >= 0
    for j in range(n):
        v = reg[s, j]  # loaded always (a load under a condition stops vectorisation)
        al = v if src >= 0 else alpha
        rd = reg[RD, j]
        d = (0.0 + a) + b * vexp(-al * rd) + c * rd
        reg[dst, j] = J * reg[RDD, j] - d
