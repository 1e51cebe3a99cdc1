"""Condensed blocks of several intervals, factorised through their intervals.

A block of the condensed NLP (:mod:`.condensing`) may span several collocation intervals: the
collocation coordinates y_P of each interval and the interval-start states y_Q between them (the
*links*, fixed by their continuity rows) are eliminated together, so the KKT system the solver
factorises keeps the states of every few stages only. Ordered (P, Q), the block's matrix is

    C = [[C_PP, C_PQ],      C_PP block-diagonal: one collocation block per interval (m x m),
         [C_QP, C_QQ]],     C_QQ, C_QP: the continuity rows of the links,

and it is factorised by the Schur complement on the links: the intervals' LU factorisations,
W = C_PP^{-1} C_PQ and S = C_QQ - C_QP W (q x q, q the links' size), so that

    C z = r:    z_Q = S^{-1} (r_Q - C_QP C_PP^{-1} r_P),   z_P = C_PP^{-1} r_P - W z_Q,
    C^T z = r:  z_Q = S^{-T} (r_Q - W^T r_P),               z_P = C_PP^{-T} (r_P - C_QP^T z_Q).

That costs the s intervals' factorisations (s m^3 / 3 multiply-adds) and q solves with each, where
a dense LU of the whole block would cost (s m + q)^3 / 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .block_sparse import BlockSparse


@dataclass(frozen=True)
class ChainMaps:
    """A group's blocks (B of n variables) split into s intervals of m and q links: the local positions
    (into the block's rows ``c`` and variables ``y``) of the intervals' rows and variables, interval
    by interval (B, s m), and of the links' (B, q) — each one row (1, .) where all blocks share it;
    the full Jacobian's nonzero index (-1: a structural zero) of C_PP per interval (B s, m, m), of
    C_PQ on the links each interval reads (B s, m, k; ``pq_cols`` (s, k) those links, -1 padding: an
    interval reads the link before it only) and of C_QQ (B, q, q); C_QP (B, q, s m) sparse (a
    continuity row reads one interval)."""

    p_rows: np.ndarray
    p_cols: np.ndarray
    q_rows: np.ndarray
    q_cols: np.ndarray
    pp: np.ndarray
    pq: np.ndarray
    pq_cols: np.ndarray
    qp: BlockSparse
    qq: np.ndarray


def chain_maps(block_c: np.ndarray, block_y: np.ndarray, row_interval: np.ndarray, var_interval: np.ndarray,
               jacobian) -> ChainMaps | None:
    """The :class:`ChainMaps` of a group of blocks (``block_c``, ``block_y``: (B, n) g rows and x
    indices), ``row_interval`` / ``var_interval`` the interval of each g row / x index (-1: a link),
    ``jacobian(rows, cols)`` the nonzero index of J's entries; None where the blocks have no links or
    their intervals are not all of one size and count (then a dense LU serves)."""
    B, n = block_y.shape
    lab_c, lab_y = row_interval[block_c], var_interval[block_y]
    q = int(np.count_nonzero(lab_y[0] < 0))
    if q == 0 or np.any(np.count_nonzero(lab_y < 0, axis=1) != q) or np.any(np.count_nonzero(lab_c < 0, axis=1) != q):
        return None
    # each block's intervals in the order of their labels, their rows and variables in block order
    order_c, order_y = np.argsort(lab_c, axis=1, kind="stable"), np.argsort(lab_y, axis=1, kind="stable")
    sorted_c, sorted_y = np.take_along_axis(lab_c, order_c, 1)[:, q:], np.take_along_axis(lab_y, order_y, 1)[:, q:]
    if not np.array_equal(sorted_c, sorted_y):
        return None  # (an interval not square)
    starts = np.flatnonzero(np.diff(sorted_y[0]) != 0) + 1
    sizes = np.diff(np.concatenate([[0], starts, [n - q]]))
    m, s = int(sizes[0]), len(sizes)
    chunks = sorted_y.reshape(B, s, m) if np.all(sizes == m) else None
    if chunks is None or np.any(np.diff(chunks, axis=2) != 0) or np.any(np.diff(chunks[:, :, 0], axis=1) <= 0):
        return None  # (the blocks' intervals not all of one size and count)
    p_rows, p_cols = order_c[:, q:], order_y[:, q:]
    q_rows, q_cols = order_c[:, :q], order_y[:, :q]
    rows_p, cols_p = np.take_along_axis(block_c, p_rows, 1), np.take_along_axis(block_y, p_cols, 1)
    rows_q, cols_q = np.take_along_axis(block_c, q_rows, 1), np.take_along_axis(block_y, q_cols, 1)
    rp, cp = rows_p.reshape(B * s, m), cols_p.reshape(B * s, m)
    pq = jacobian(rp[:, :, None], np.repeat(cols_q, s, axis=0)[:, None, :]).reshape(B, s, m, q)
    reads = [np.flatnonzero((pq[:, j] >= 0).any(axis=(0, 1))) for j in range(s)]
    width = max(1, max(len(r) for r in reads))
    pq_cols, compact = np.full((s, width), -1), np.full((B, s, m, width), -1)
    for j, r in enumerate(reads):
        pq_cols[j, :len(r)], compact[:, j, :, :len(r)] = r, pq[:, j][:, :, r]
    shared = [a[:1] if np.all(a == a[:1]) else a for a in (p_rows, p_cols, q_rows, q_cols)]
    return ChainMaps(*shared, pp=jacobian(rp[:, :, None], cp[:, None, :]), pq=compact.reshape(B * s, m, width),
                     pq_cols=pq_cols, qp=BlockSparse(jacobian(rows_q[:, :, None], cols_p[:, None, :])),
                     qq=jacobian(rows_q[:, :, None], cols_q[:, None, :]))


def take(r: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """r[b, pos[b]] for every block b (r (B, n, k); pos (B, p), or (1, p) shared)."""
    return r[:, pos[0]] if len(pos) == 1 else np.take_along_axis(r, pos[:, :, None], 1)


def put(out: np.ndarray, pos: np.ndarray, values: np.ndarray) -> None:
    """out[b, pos[b]] = values[b] for every block b (as :func:`take`)."""
    if len(pos) == 1:
        out[:, pos[0]] = values
    else:
        np.put_along_axis(out, pos[:, :, None], values, 1)


class ChainLU:
    """The factorisation of a group of chained blocks (see the module docstring) from the full
    Jacobian's nonzeros ``values``; ``factor(values, index)`` factorises a stack of the intervals'
    blocks (an object with ``solve(rhs, transposed)``, e.g. :class:`.condensing.BlockLU`).
    :meth:`solve` and :meth:`solve_gathered` as the dense blocks' factorisations."""

    def __init__(self, maps: ChainMaps, values: np.ndarray, factor):
        self.maps = maps
        ve = np.append(values, 0.0)  # (index -1 reads the trailing zero)
        self.B, self.q, self.s_m = maps.qq.shape[0], maps.qq.shape[1], maps.p_cols.shape[1]
        self.m = maps.pp.shape[1]
        self.inner = factor(values, maps.pp)
        self.W = self.links_solve(values, ve)
        self.cqp = maps.qp.matrix(ve)
        schur = ve[maps.qq] - self.qp_times(self.W)
        try:
            self.s_inv = np.linalg.inv(schur)
        except np.linalg.LinAlgError as exc:
            raise np.linalg.LinAlgError("a chained collocation block is singular (its links' Schur complement)") from exc

    def links_solve(self, values: np.ndarray, ve: np.ndarray) -> np.ndarray:
        """W = C_PP^{-1} C_PQ (B, s m, q), each interval solved for the links it reads only."""
        mp = self.maps
        s, width = mp.pq_cols.shape
        compact = self.inner_gathered(values, ve, mp.pq).reshape(self.B, s, self.m, width)
        W = np.zeros((self.B, s, self.m, self.q))
        for j, cols in enumerate(mp.pq_cols):
            read = cols >= 0
            W[:, j][:, :, cols[read]] = compact[:, j][:, :, read]
        return W.reshape(self.B, self.s_m, self.q)

    def inner_gathered(self, values: np.ndarray, ve: np.ndarray, index: np.ndarray) -> np.ndarray:
        """C_PP^{-1} R, R[i, j] = values[index[., i, j]] (index (B s, m, k)): gathered in the solve's
        pass where the intervals' factorisation offers it (the compiled kernels)."""
        if hasattr(self.inner, "solve_gathered"):
            return self.inner.solve_gathered(values, index)
        return self.inner.solve(ve[index])

    def qp_times(self, right: np.ndarray) -> np.ndarray:
        """C_QP right, right (B, s m, k)."""
        k = right.shape[2]
        return (self.cqp @ right.reshape(-1, k)).reshape(self.B, self.q, k)

    def qp_transposed_times(self, right: np.ndarray) -> np.ndarray:
        """C_QP^T right, right (B, q, k)."""
        k = right.shape[2]
        return (self.cqp.T @ right.reshape(-1, k)).reshape(self.B, self.s_m, k)

    def inner_solve(self, rhs: np.ndarray, transposed: bool) -> np.ndarray:
        """C_PP^{-1} rhs (or C_PP^{-T}), rhs (B, s m, k)."""
        k = rhs.shape[2]
        out = self.inner.solve(np.ascontiguousarray(rhs).reshape(-1, self.m, k), transposed=transposed)
        return out.reshape(self.B, self.s_m, k)

    def solve(self, rhs: np.ndarray, transposed: bool = False) -> np.ndarray:
        """C_b^{-1} rhs_b (or C_b^{-T} rhs_b) for every block; rhs (B, n) or (B, n, k)."""
        rhs = np.asarray(rhs, dtype=float)
        vector = rhs.ndim == 2
        r = rhs[:, :, None] if vector else rhs
        mp = self.maps
        into_p, into_q = (mp.p_cols, mp.q_cols) if transposed else (mp.p_rows, mp.q_rows)
        out_p, out_q = (mp.p_rows, mp.q_rows) if transposed else (mp.p_cols, mp.q_cols)
        r_p, r_q = take(r, into_p), take(r, into_q)
        if transposed:
            z_q = np.swapaxes(self.s_inv, 1, 2) @ (r_q - np.swapaxes(self.W, 1, 2) @ r_p)
            z_p = self.inner_solve(r_p - self.qp_transposed_times(z_q), True)
        else:
            z_p = self.inner_solve(r_p, False)
            z_q = self.finish(z_p, r_q)
        return self.assemble(r.shape, z_p, z_q, out_p, out_q, vector)

    def finish(self, z_p: np.ndarray, r_q: np.ndarray) -> np.ndarray:
        """z_Q = S^{-1} (r_Q - C_QP z_P) from z_P = C_PP^{-1} r_P; z_P becomes z_P - W z_Q in place."""
        z_q = self.s_inv @ (r_q - self.qp_times(z_p))
        z_p -= self.W @ z_q
        return z_q

    @staticmethod
    def assemble(shape, z_p, z_q, out_p, out_q, vector: bool) -> np.ndarray:
        out = np.empty(shape)
        put(out, out_p, z_p)
        put(out, out_q, z_q)
        return out[:, :, 0] if vector else out

    def solve_gathered(self, values: np.ndarray, index: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """scale C_b^{-1} R_b, R_b[i, j] = values[index[b, i, j]] (0 where negative); the intervals'
        right-hand sides gathered in their solve's pass where the factorisation offers it."""
        mp, ve = self.maps, np.append(values, 0.0)
        k = index.shape[2]
        index_p = take(index, mp.p_rows).reshape(-1, self.m, k)
        z_p = self.inner_gathered(values, ve, index_p).reshape(self.B, self.s_m, k)
        z_q = self.finish(z_p, ve[take(index, mp.q_rows)])
        out = self.assemble(index.shape, z_p, z_q, mp.p_cols, mp.q_cols, False)
        return out if scale == 1.0 else scale * out
