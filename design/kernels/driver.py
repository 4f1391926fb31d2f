"""From :func:`design.simulate._simulate`'s set-up to the compiled loop and back.

:func:`programs` says whether every policy of a batch is kernel-capable (it declares its
blocks, :mod:`design.kernels.blocks`); :func:`run` lays the batch out as the kernel's arrays,
advances it in chunks of samples (:func:`design.kernels.loop.run_chunk`; between chunks a
progress bar moves, ``on_record`` is called for the chunk's samples, and Ctrl-C is seen) and
returns the recorded arrays in :class:`design.simulate._Recorder`'s layout.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from design.kernels.blocks import OPS, Program, assemble, kernel_blocks

__all__ = ["programs", "run", "KernelRun", "CHUNK_RUN_STEPS"]

#: Run-steps per chunk (runs x samples): ~0.05-0.1 s of work, so Ctrl-C and progress are prompt.
CHUNK_RUN_STEPS = 2_000_000
_FUZZY = (OPS["estimate"], OPS["fused"], OPS["weights"])


def programs(parts: list[tuple[object, slice]]) -> list[Program] | None:
    """One assembled program per (policy, columns) part, or None if a policy is not kernel-capable.

    Raises
    ------
    ValueError
        If a policy's blocks own a different number of states than its ``n_states``.
    """
    out = []
    for p, _ in parts:
        blocks = kernel_blocks(p)
        if blocks is None:
            return None
        prog = assemble(blocks)
        if prog.n_states != int(p.n_states):
            raise ValueError(f"policy {p!r} declares {int(p.n_states)} states but its kernel blocks own "
                             f"{prog.n_states}")
        out.append(prog)
    return out


@dataclass
class KernelRun:
    """What :func:`run` returns: records (``R_out`` (nt, 3, nb), ``R_m`` (nt, 2, nb)), the final
    state ``X`` (n, nb), ``k_div`` (-1: never diverged), ``x_final`` (nb, n), ``active``."""

    R_out: np.ndarray
    R_m: np.ndarray
    X: np.ndarray
    k_div: np.ndarray
    x_final: np.ndarray
    active: np.ndarray


def _plant_arrays(integ) -> tuple:
    """(P1, W1, sh1, Pc, Wc, shc, per_run) for the kernel from an Etdrk4 or Etdrk4Stack."""
    from design.expint import Etdrk4Stack

    if not isinstance(integ, Etdrk4Stack):
        sh1 = np.array([integ.s_half, integ.q_half - integ.s_half, 2.0 * integ.s_half])
        return (np.ascontiguousarray(integ.P), np.ascontiguousarray(integ.W), sh1,
                np.zeros((1, 1, 1)), np.zeros((1, 1, 1)), np.zeros((1, 1)), False)
    g = integ.groups
    Pc = np.ascontiguousarray(np.tile(integ.P.transpose(1, 2, 0), (1, 1, g)))
    Wc = np.ascontiguousarray(np.tile(integ.W.transpose(1, 2, 0), (1, 1, g)))
    sh, qh = np.tile(integ.s_half, g), np.tile(integ.q_half, g)
    shc = np.ascontiguousarray(np.stack([sh, qh - sh, 2.0 * sh]))
    return (np.zeros((1, 1)), np.zeros((1, 3)), np.zeros(3), Pc, Wc, shc, True)


def run(parts: list[tuple[object, slice]], progs: list[Program], integ, n_sub: int, X0: np.ndarray,
        tdi: int, alphas: np.ndarray, a: float, b: float, filt: tuple[float, float] | None,
        noise_theta: np.ndarray | None, noise_torque: np.ndarray | None, jidx: np.ndarray | None,
        ref, n_steps: int, rec: int, on_record: Callable | None, bar=None) -> KernelRun:
    """Simulate the batch in the kernel (module docstring); arguments as ``_simulate`` has them.

    ``filt``: the derivative filter's ``(a_f, b_f)``, or None to measure the true rate.
    """
    from design.kernels.loop import TILE, run_chunk

    nx, nb = X0.shape
    # the programs, concatenated; every block's states start at row 0 of Z (its own columns)
    code = np.concatenate([p.code for p in progs])
    offs = np.cumsum([0] + [p.par.size for p in progs])
    starts = np.cumsum([0] + [p.code.shape[0] for p in progs])
    code[:, 4] += np.repeat(offs[:-1], [p.code.shape[0] for p in progs])
    par = np.concatenate([p.par for p in progs] + [np.zeros(1)])
    prog = np.stack([starts[:-1], starts[1:]], axis=1).astype(np.int64)
    nz = max([p.n_states for p in progs] + [0])
    Z = np.zeros((nz, nb))
    for (pol, sl), pr in zip(parts, progs, strict=True):
        z0 = pol.initial_state(sl.stop - sl.start)
        shape = (sl.stop - sl.start, pr.n_states)
        if getattr(z0, "shape", None) != shape:
            raise ValueError(f"policy.initial_state({shape[0]}) must have shape {shape}, got "
                             f"{getattr(z0, 'shape', type(z0))}")
        Z[:pr.n_states, sl] = np.asarray(z0, dtype=float).T
    tiles = np.array([(c, min(c + TILE, sl.stop), i) for i, (_, sl) in enumerate(parts)
                      for c in range(sl.start, sl.stop, TILE)], dtype=np.int64).reshape(-1, 3)
    fuzzy = np.isin(code[:, 0], _FUZZY)
    max_rules = int(code[fuzzy, 6].max()) if fuzzy.any() else 1

    P1, W1, sh1, Pc, Wc, shc, per_run = _plant_arrays(integ)
    XB = np.empty((2, nx, nb))
    XB[0] = X0
    Y = np.empty((integ.n_rows, nb))
    yf = X0[tdi].copy()
    thprev = np.zeros(nb)
    active = np.ones(nb, dtype=np.bool_)
    kdiv = np.full(nb, -1, dtype=np.int64)
    xfinal = np.full((nx, nb), np.nan)
    if noise_theta is not None:
        noise, kind = np.ascontiguousarray(noise_theta), 1
    elif noise_torque is not None:
        noise, kind = np.ascontiguousarray(noise_torque), 2
    else:
        noise, kind = np.zeros((1, nb)), 0
    jx = np.ascontiguousarray(jidx, dtype=np.int64) if jidx is not None else np.zeros(n_steps + 1, np.int64)
    r, rd, rdd = (np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (n_steps + 1,)))
                  for v in (ref.r, ref.r_dot, ref.r_ddot))
    fa, fb = filt if filt is not None else (0.0, 0.0)
    neg_alpha = -np.asarray(alphas, dtype=float)

    nt = n_steps // rec + 1 if on_record is None else 0
    # whole chunks of records: a chunk is a multiple of rec samples
    chunk = max(rec, (CHUNK_RUN_STEPS // max(nb, 1)) // rec * rec)
    if on_record is None:
        # every recorded sample of every run is written by the kernel: no fill pass (160 MB for
        # 201 runs of 20 s); the pages are touched first by the kernel's writes
        R_out, R_m = np.empty((nt, 3, nb)), np.empty((nt, 2, nb))
    else:
        nrec = chunk // rec + 1
        R_out, R_m = np.full((nrec, 3, nb), np.nan), np.full((nrec, 2, nb), np.nan)
    k0 = 0
    while k0 <= n_steps:
        k1 = min(k0 + chunk, n_steps + 1)
        base = 0 if on_record is None else -(-k0 // rec)
        run_chunk(k0, k1, n_steps, rec, base, tiles, code, par, prog,
                  P1, W1, sh1, Pc, Wc, shc, per_run, tdi, int(n_sub), neg_alpha, float(a), float(b),
                  float(fa), float(fb), filt is not None, noise, kind, jx, r, rd, rdd, max_rules,
                  XB, Y, yf, thprev, Z, active, kdiv, xfinal, R_out, R_m)
        if on_record is not None:
            for k in range(-(-k0 // rec) * rec, k1, rec):
                jr = k // rec - base
                on_record(k, R_out[jr], R_m[jr, 0], R_m[jr, 1])
        if bar is not None:
            bar.update(min(k1, n_steps) - bar.n)
        k0 = k1
    return KernelRun(R_out if on_record is None else R_out[:0], R_m if on_record is None else R_m[:0],
                     XB[n_steps % 2], kdiv, np.ascontiguousarray(xfinal.T), active)

