"""Vectorised golden-section search: many bounded 1-D minimisations advanced together.

Every problem p minimises f_p on [lo_p, hi_p]. Each iteration keeps, per problem, the bracket [a, b]
and its two interior points c < d at the golden ratios, compares f(c) with f(d), drops the outer part
beyond the worse one and places one new interior point — so an iteration asks for exactly one new value
per still-running problem, and the caller's `objective(problems, xs)` computes all of them in one call
(for the fit: one batched engine pass over every subject's trials). A problem stops when its bracket is
at most `xatol` wide; its result is the better of its two interior points (the minimiser of a unimodal
f lies in the final bracket, within `xatol` of it). The sequence of points of one problem depends only
on its own values, so a problem's result does not depend on which other problems run beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sa_cli.data import FloatArray, IntArray

INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0
"""1/φ ≈ 0.618: each iteration shrinks a bracket by this factor."""

Objective = Callable[[IntArray, FloatArray], FloatArray]
"""``objective(problems, xs)``: f_p(x) for each (problem index p, point x) pair, one call per iteration."""


@dataclass(frozen=True, eq=False)
class GoldenResult:
    """Per problem: the minimiser `x`, its value `fun` and the number of objective values `nfev`."""

    x: FloatArray
    fun: FloatArray
    nfev: IntArray


def golden_iterations(width: float, xatol: float) -> int:
    """Iterations after the first two points until a bracket of `width` is at most `xatol` wide."""
    if width <= xatol:
        return 0
    return max(0, math.ceil(math.log(xatol / width) / math.log(INV_PHI) - 1e-12))


def golden_section(lo: FloatArray, hi: FloatArray, objective: Objective, xatol: float) -> GoldenResult:
    """Minimise every problem on its bracket [lo_p, hi_p] by golden-section search, all in lock-step.

    Args:
        lo / hi: (P,) bracket ends (lo ≤ hi).
        objective: values of several problems at once (see `Objective`); called once for the two first
            interior points of every problem, then once per iteration for the still-running problems.
        xatol: a problem stops when its bracket is at most this wide.

    Returns:
        The `GoldenResult` (x, fun, nfev per problem).
    """
    a = np.asarray(lo, dtype=float).copy()
    b = np.asarray(hi, dtype=float).copy()
    n = a.size
    nfev = np.zeros(n, dtype=np.int64)
    if n == 0:
        return GoldenResult(np.zeros(0), np.zeros(0), nfev)
    c = b - INV_PHI * (b - a)
    d = a + INV_PHI * (b - a)
    every = np.arange(n, dtype=np.int64)
    both = np.asarray(objective(np.concatenate([every, every]), np.concatenate([c, d])), dtype=float)
    fc, fd = both[:n].copy(), both[n:].copy()
    nfev += 2
    running = (b - a) > xatol
    while running.any():
        p = np.nonzero(running)[0]
        left = fc[p] < fd[p]  # the minimum lies in [a, d]: drop (d, b]
        pl, pr = p[left], p[~left]
        b[pl], d[pl], fd[pl] = d[pl], c[pl], fc[pl]
        c[pl] = b[pl] - INV_PHI * (b[pl] - a[pl])
        a[pr], c[pr], fc[pr] = c[pr], d[pr], fd[pr]
        d[pr] = a[pr] + INV_PHI * (b[pr] - a[pr])
        xs = np.where(left, c[p], d[p])
        values = np.asarray(objective(p.astype(np.int64), xs), dtype=float)
        fc[pl] = values[left]
        fd[pr] = values[~left]
        nfev[p] += 1
        running[p] = (b[p] - a[p]) > xatol
    take_c = fc <= fd
    return GoldenResult(np.where(take_c, c, d), np.where(take_c, fc, fd), nfev)
