"""A collocation NLP solved in its condensed form: the collocation states eliminated interval by interval.

The NLP min f(x) s.t. lbg <= g(x) <= ubg of :mod:`hoist_ocp.planning.transcription` has, per
interval, collocation coordinates y_b and as many collocated dynamics rows c_b(w, y) = 0 that are
linear in y_b (the internal model is linear in its coordinates; the profile w enters its
matrices).  Partitioning x = (w, y), g = (g_r, c), the condensed NLP is

    min_w  f(w, y(w))   s.t.  lbg_r <= g_r(w, y(w)) <= ubg_r,     c(w, y(w)) = 0,

with y(w) by one exact Newton step per block, y_b = y0_b - C_b^{-1} c_b(w, y0), C_b = dc_b/dy_b.  Its
derivatives come from the full NLP's (the chain-rule Jacobian and Hessian, evaluated at (w, y(w))):

    Y_w   = -C^{-1} dc/dw                          (block by block),
    J_r   = dg_r/dw + dg_r/dy Y_w,                 grad f_r = df/dw + Y_w^T df/dy,
    eta   = -C^{-T} (lam_f df/dy + dg_r/dy^T lam_r),
    H_r   = Z^T ∇²(lam_f f + lam_r^T g_r + eta^T c) Z,    Z = [I; Y_w],

the reduced-space form of the same KKT conditions: the same optimum, multipliers (lam_r, eta), but a
KKT system without the collocation states (a third of the rows here) for the solver to factorise.  The blocks (C_b) are found from the sparsity (connected components), each square and
all of one size; the products run batched over the blocks in numpy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import lapack
from scipy.sparse import coo_matrix, csc_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components

from .block_sparse import BlockSparse
from .chained_blocks import ChainLU, ChainMaps, chain_maps


def triplets(sparsity: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of a CasADi sparsity in its nonzero order (column-major)."""
    rows, cols = sparsity.get_triplet()
    return np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)


class Lookup:
    """The nonzero index of entries (row, column) of a pattern of ``count`` nonzeros; -1 where it has none
    (or for negative, i.e. padding, indices); ``symmetric``: an upper-triangular pattern read at (i, j)
    or (j, i)."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, symmetric: bool = False):
        self.count = len(rows)
        size = int(max(rows.max(initial=0), cols.max(initial=0))) + 1
        index = np.arange(1, len(rows) + 1, dtype=np.int64)  # 0 reads as "no entry"
        if symmetric:
            off = rows != cols
            rows, cols, index = (np.concatenate([rows, cols[off]]), np.concatenate([cols, rows[off]]),
                                 np.concatenate([index, index[off]]))
        self.size = size
        self.matrix = csr_matrix((index, (rows, cols)), shape=(size, size))
        self.matrix.sort_indices()

    def __call__(self, rows, cols) -> np.ndarray:
        rows, cols = np.broadcast_arrays(np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64))
        out = np.full(rows.shape, -1, dtype=np.int64)
        valid = (rows >= 0) & (cols >= 0) & (rows < self.size) & (cols < self.size)
        if valid.any():  # CSR sampling: a binary search in each row's sorted columns
            out[valid] = np.asarray(self.matrix[rows[valid], cols[valid]]).ravel() - 1
        return out


def padded(groups: list) -> np.ndarray:
    """Lists of indices as rows of one array, padded with -1."""
    width = max((len(g) for g in groups), default=0)
    out = np.full((len(groups), width), -1, dtype=np.int64)
    for k, g in enumerate(groups):
        out[k, :len(g)] = g
    return out


def grouped(labels: np.ndarray, values: np.ndarray, n_groups: int) -> list:
    """The sorted distinct ``values`` per label 0..n_groups-1."""
    order = np.lexsort((values, labels))
    labels, values = labels[order], values[order]
    keep = np.ones(len(labels), bool)
    keep[1:] = (labels[1:] != labels[:-1]) | (values[1:] != values[:-1])
    labels, values = labels[keep], values[keep]
    bounds = np.searchsorted(labels, np.arange(n_groups + 1))
    return [values[bounds[k]:bounds[k + 1]] for k in range(n_groups)]


class BlockLU:
    """LU factorisations of a stack of square blocks (B, n, n), LAPACK's getrf block by block (for
    these sizes several times faster than numpy's batched inverse); :meth:`solve` with C or C^T."""

    def __init__(self, blocks: np.ndarray):
        self.factors = []
        for k, block in enumerate(blocks):
            lu, piv, info = lapack.dgetrf(block)
            if info != 0:
                raise np.linalg.LinAlgError(f"the collocation block {k} is singular (getrf info {info})")
            self.factors.append((lu, piv))

    def solve(self, rhs: np.ndarray, transposed: bool = False) -> np.ndarray:
        """C_b^{-1} rhs_b (or C_b^{-T} rhs_b) for every block; rhs (B, n) or (B, n, k)."""
        out = np.empty_like(rhs)
        for k, (lu, piv) in enumerate(self.factors):
            out[k] = lapack.dgetrs(lu, piv, rhs[k], trans=1 if transposed else 0)[0]
        return out


@dataclass(frozen=True)
class FullNlp:
    """The full NLP's Functions: ``f`` (x, p) -> f; ``g`` (x, p) -> g; ``jac_g`` (x, p) -> (g, dg/dx); ``grad_f``
    (x, p) -> (f, df/dx); ``hess_lag`` (x, p, lam_f, lam_g) -> the Lagrangian's Hessian, upper triangle.
    ``products``: optionally ``jac_g`` and ``hess_lag`` as :class:`.chain_rule.LinearProducts` (of the
    same signatures and patterns), their sparse products then evaluated in scipy."""

    f: ca.Function
    g: ca.Function
    jac_g: ca.Function
    grad_f: ca.Function
    hess_lag: ca.Function
    products: dict | None = None


class Buffered:
    """A CasADi Function called on numpy arrays through its buffers (no conversion of the nonzeros);
    ``calls`` and ``seconds`` count its evaluations."""

    def __init__(self, fn: ca.Function):
        self.calls, self.seconds = 0, 0.0
        self.buffer, self.run = fn.buffer()
        self.out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        for i, a in enumerate(self.args):
            self.buffer.set_arg(i, memoryview(a))
        for i, o in enumerate(self.out):
            self.buffer.set_res(i, memoryview(o))

    def __call__(self, *args) -> list:
        started = time.perf_counter()
        for target, value in zip(self.args, args):
            target[:] = value
        self.run()
        self.calls, self.seconds = self.calls + 1, self.seconds + time.perf_counter() - started
        return [o.copy() for o in self.out]


class Assembled:
    """A matrix Function evaluated from its :class:`.chain_rule.LinearProducts` (the CasADi part through
    its buffers, the product T · blocks in scipy), called and counted like :class:`Buffered`."""

    def __init__(self, products):
        self.products, self.parts = products, Buffered(products.parts)
        self.calls, self.seconds = 0, 0.0

    def __call__(self, *args) -> list:
        started = time.perf_counter()
        *leading, blocks = self.parts(*args)
        base = self.products.base
        if base is None:
            *leading, base = leading
        out = [*leading, self.products.assemble(base, blocks)]
        self.calls, self.seconds = self.calls + 1, self.seconds + time.perf_counter() - started
        return out


@dataclass(frozen=True)
class Blocks:
    """The eliminated blocks, one row per block (indices padded with -1): ``y`` the x indices of its
    collocation variables, ``c`` the g rows of its dynamics (as many), ``w`` the kept variables its
    dynamics read, ``r`` the other g rows reading its y, ``u`` the kept variables coupled to its y
    (w and the Hessian's couplings), ``wpos`` the position of each ``w`` in ``u``."""

    y: np.ndarray
    c: np.ndarray
    w: np.ndarray
    r: np.ndarray
    u: np.ndarray
    wpos: np.ndarray


def find_blocks(jac: tuple, hess: tuple, y_idx: np.ndarray, c_idx: np.ndarray, nx: int, ng: int) -> list:
    """The blocks of dc/dy (its connected components) and what couples to each, as one
    :class:`Blocks` per block size (a hold's blocks can split where the drive's zero velocity leaves
    structural zeros); ValueError if a block is not square or the Hessian couples two blocks."""
    (jr, jc), (hr, hc) = jac, hess
    ny = len(y_idx)
    pos_y, pos_c = np.full(nx, -1), np.full(ng, -1)
    pos_y[y_idx], pos_c[c_idx] = np.arange(ny), np.arange(ny)
    m = (pos_c[jr] >= 0) & (pos_y[jc] >= 0)
    graph = coo_matrix((np.ones(int(m.sum())), (pos_c[jr[m]], ny + pos_y[jc[m]])), shape=(2 * ny, 2 * ny))
    n_blocks, labels = connected_components(graph, directed=False)
    ys, cs = grouped(labels[ny:], y_idx, n_blocks), grouped(labels[:ny], c_idx, n_blocks)
    if any(len(a) != len(b) for a, b in zip(ys, cs)):
        sizes = sorted({(len(a), len(b)) for a, b in zip(ys, cs)})
        raise ValueError(f"the eliminated blocks are not square: (variables, rows) {sizes}")
    block_y, block_c = np.full(nx, -1), np.full(ng, -1)
    block_y[y_idx], block_c[c_idx] = labels[ny:], labels[:ny]
    m = (block_c[jr] >= 0) & (block_y[jc] < 0)
    ws = grouped(block_c[jr[m]], jc[m], n_blocks)
    m = (block_y[jc] >= 0) & (block_c[jr] < 0)
    rs = grouped(block_y[jc[m]], jr[m], n_blocks)
    both = (block_y[hr] >= 0) & (block_y[hc] >= 0)
    if np.any(block_y[hr[both]] != block_y[hc[both]]):
        raise ValueError("the Hessian couples the collocation variables of two blocks: not condensable block by block")
    a, b = (block_y[hr] >= 0) & (block_y[hc] < 0), (block_y[hc] >= 0) & (block_y[hr] < 0)
    us = grouped(np.concatenate([block_y[hr[a]], block_y[hc[b]], np.repeat(np.arange(n_blocks), [len(w) for w in ws])]),
                 np.concatenate([hc[a], hr[b], np.concatenate(ws) if ws else np.zeros(0, np.int64)]), n_blocks)
    groups = []
    for size in sorted({len(y) for y in ys}):
        k = [i for i, y in enumerate(ys) if len(y) == size]
        groups.append(Blocks(y=padded([ys[i] for i in k]), c=padded([cs[i] for i in k]), w=padded([ws[i] for i in k]),
                             r=padded([rs[i] for i in k]), u=padded([us[i] for i in k]),
                             wpos=padded([np.searchsorted(us[i], ws[i]) for i in k])))
    return groups


@dataclass(frozen=True)
class ReducedPattern:
    """A reduced matrix's sparsity, and where its nonzeros come from: ``base_src`` (nonzeros of the
    full matrix) add into ``base_pos``; the block products' entries add into ``prod_pos`` (the
    trash slot ``nnz`` for padding)."""

    sparsity: ca.Sparsity
    base_src: np.ndarray
    base_pos: np.ndarray
    prod_pos: np.ndarray

    def assemble(self, full: np.ndarray, products: np.ndarray) -> np.ndarray:
        nnz = self.sparsity.nnz()
        weights = np.concatenate([full[self.base_src], products.ravel()])
        return np.bincount(np.concatenate([self.base_pos, self.prod_pos.ravel()]), weights=weights,
                           minlength=nnz + 1)[:nnz]


def reduced_pattern(n_rows: int, n_cols: int, base: tuple, prod: tuple, upper: bool = False) -> ReducedPattern:
    """The pattern of a reduced matrix from its full matrix's entries ``base`` = (source nonzero,
    reduced row, reduced column; -1 where dropped) and the block products' entries ``prod`` =
    (reduced rows, reduced columns; arrays of one shape, -1 for none); ``upper``: keep row <= column."""
    src, br, bc = base
    keep = (br >= 0) & (bc >= 0)
    src, br, bc = src[keep], br[keep], bc[keep]
    pr, pc = prod
    valid = (pr >= 0) & (pc >= 0) & ((pr <= pc) if upper else True)
    rows, cols = np.concatenate([br, pr[valid]]), np.concatenate([bc, pc[valid]])
    union = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_rows, n_cols)).tocsc()
    union.sum_duplicates()  # (sorted: column-major, CasADi's nonzero order)
    sparsity = ca.Sparsity(n_rows, n_cols, union.indptr.tolist(), union.indices.tolist())
    index = csc_matrix((np.arange(1, union.nnz + 1), union.indices, union.indptr), shape=(n_rows, n_cols)).tocsr()
    pos_base = np.asarray(index[br, bc]).ravel() - 1
    pos_prod = np.full(pr.shape, union.nnz, dtype=np.int64)
    pos_prod[valid] = np.asarray(index[pr[valid], pc[valid]]).ravel() - 1
    return ReducedPattern(sparsity, src, pos_base, pos_prod)


#: Newton steps with the last factorisations for y(w) at most; the dynamics residual they stop at
#: (relative to the largest other constraint value, at least 1): well below IPOPT's tolerances; and
#: the residual's largest ratio step to step before an exact step (a Jacobian) is cheaper.
REFINEMENTS = 12
REFINED = 1e-10
CONTRACTION = 0.5


def hessian_yy(hess: tuple, block_y: np.ndarray, nx: int) -> BlockSparse:
    """The Hessian's y-y parts of a group's blocks (B, n, n) from its upper triangle's (rows, columns),
    entry by entry (a lookup of every (i, j) would cost n^2 a block)."""
    hr, hc = hess
    B, n = block_y.shape
    block, local = np.full(nx, -1), np.full(nx, -1)
    valid = block_y >= 0
    block[block_y[valid]] = np.broadcast_to(np.arange(B)[:, None], (B, n))[valid]
    local[block_y[valid]] = np.broadcast_to(np.arange(n)[None, :], (B, n))[valid]
    k = np.flatnonzero((block[hr] >= 0) & (block[hr] == block[hc]))
    off = k[hr[k] != hc[k]]  # (the lower triangle's mirror)
    return BlockSparse.from_entries((B, n, n), np.concatenate([block[hr[k]], block[hr[off]]]),
                                    np.concatenate([local[hr[k]], local[hc[off]]]),
                                    np.concatenate([local[hc[k]], local[hr[off]]]), np.concatenate([k, off]))


@dataclass(frozen=True)
class BlockMaps:
    """Where a group's block matrices sit in the full Jacobian's and Hessian's nonzeros (-1: a
    structural zero): C = dc/dy and dc/dw (dense), dg_r/dy and the Hessian's y-y and u-y parts
    (:class:`BlockSparse`); blocks of several intervals: C through its intervals (``chain``, then
    ``cyy`` None)."""

    cyy: np.ndarray | None
    cyw: np.ndarray
    jry: BlockSparse
    hyy: BlockSparse
    huy: BlockSparse
    chain: ChainMaps | None = None


class CondensedNlp:
    """The condensed NLP of a :class:`FullNlp` (see the module docstring): variables x[w_idx],
    constraints g[r_idx]; ``y_idx`` (x indices) eliminated by the rows ``c_idx`` of g, linear in them.

    ``values(w)``, ``gradient``, ``jacobian``, ``hessian`` evaluate it; the full point x and the full
    multipliers (eta on the rows c) are :meth:`full_x` and :meth:`full_multipliers`.  The blocks come
    in groups of one size each (:func:`find_blocks`); every operation runs batched per group.
    ``kernels``: a :class:`.block_kernels.BlockKernels` for the blocks' factorisations and solves.
    ``links``: (x indices, g rows) among y_idx and c_idx that chain several intervals into one block
    (interval-start states and their continuity rows); such blocks are factorised through their
    intervals (:mod:`.chained_blocks`).
    """

    def __init__(self, nlp: FullNlp, nx: int, ng: int, y_idx, c_idx, x0, p=(), kernels=None, links=None):
        self.nlp, self.nx, self.ng, self.kernels = nlp, nx, ng, kernels
        self.y_idx, self.c_idx = np.asarray(y_idx, np.int64), np.asarray(c_idx, np.int64)
        if len(self.y_idx) != len(self.c_idx):
            raise ValueError(f"{len(self.y_idx)} eliminated variables, {len(self.c_idx)} rows: must be equal")
        self.w_idx = np.setdiff1d(np.arange(nx), self.y_idx)
        self.r_idx = np.setdiff1d(np.arange(ng), self.c_idx)
        self.p = np.asarray(p, dtype=float).ravel()
        jac, hess = triplets(nlp.jac_g.sparsity_out(1)), triplets(nlp.hess_lag.sparsity_out(0))
        self.groups = find_blocks(jac, hess, self.y_idx, self.c_idx, nx, ng)
        J, H = Lookup(*jac), Lookup(*hess, symmetric=True)
        chains = self.chains(links, jac, hess, J)
        self.maps = [BlockMaps(cyy=J(b.c[:, :, None], b.y[:, None, :]) if chain is None else None,
                               cyw=J(b.c[:, :, None], b.w[:, None, :]),
                               jry=BlockSparse(J(b.r[:, :, None], b.y[:, None, :])),
                               hyy=hessian_yy(hess, b.y, nx),
                               huy=BlockSparse(H(b.u[:, :, None], b.y[:, None, :])), chain=chain)
                     for b, chain in zip(self.groups, chains)]
        self.new_w, new_r = np.full(nx + 1, -1), np.full(ng + 1, -1)  # (index -1, padding, stays -1)
        self.new_w[self.w_idx], new_r[self.r_idx] = np.arange(len(self.w_idx)), np.arange(len(self.r_idx))
        self.jac_pattern = reduced_pattern(len(self.r_idx), len(self.w_idx),
                                           (np.arange(len(jac[0])), new_r[jac[0]], self.new_w[jac[1]]),
                                           self.block_entries([(new_r[b.r], self.new_w[b.w]) for b in self.groups]))
        self.hess_pattern = reduced_pattern(len(self.w_idx), len(self.w_idx),
                                            (np.arange(len(hess[0])), self.new_w[hess[0]], self.new_w[hess[1]]),
                                            self.block_entries([(self.new_w[b.u],) * 2 for b in self.groups]),
                                            upper=True)
        self.f_fn, self.g_fn, self.grad_fn = Buffered(nlp.f), Buffered(nlp.g), Buffered(nlp.grad_f)
        products = nlp.products or {}
        self.jac_fn = Assembled(products["jac_g"]) if "jac_g" in products else Buffered(nlp.jac_g)
        self.hess_fn = Assembled(products["hess_lag"]) if "hess_lag" in products else Buffered(nlp.hess_lag)
        self.x = np.asarray(x0, dtype=float).ravel().copy()
        self.state, self.inverse, self.linear, self.jac_columns = None, None, None, None
        self.evaluations = {"points": 0, "exact points": 0, "jacobians": 0, "hessians": 0}

    def chains(self, links, jac: tuple, hess: tuple, J: Lookup) -> list:
        """Per group, the :class:`.chained_blocks.ChainMaps` of its blocks (None: no links, a dense LU)."""
        if links is None or len(links[0]) == 0:
            return [None] * len(self.groups)
        link_x, link_g = (np.asarray(a, dtype=np.int64) for a in links)
        inner_y, inner_c = np.setdiff1d(self.y_idx, link_x), np.setdiff1d(self.c_idx, link_g)
        var_interval, row_interval = np.full(self.nx, -1), np.full(self.ng, -1)
        first = 0
        for b in find_blocks(jac, hess, inner_y, inner_c, self.nx, self.ng):
            label = np.broadcast_to(first + np.arange(len(b.y))[:, None], b.y.shape)
            var_interval[b.y[b.y >= 0]], row_interval[b.c[b.c >= 0]] = label[b.y >= 0], label[b.c >= 0]
            first += len(b.y)
        return [chain_maps(b.c, b.y, row_interval, var_interval, J) for b in self.groups]

    @staticmethod
    def block_entries(pairs) -> tuple:
        """(rows, columns) of every block's dense product (rows_b x columns_b), all groups flattened in order."""
        rows = [np.broadcast_to(r[:, :, None], (*r.shape, c.shape[1])).ravel() for r, c in pairs]
        cols = [np.broadcast_to(c[:, None, :], (*r.shape, c.shape[1])).ravel() for r, c in pairs]
        return np.concatenate(rows), np.concatenate(cols)

    @property
    def n_w(self) -> int:
        return len(self.w_idx)

    @property
    def n_r(self) -> int:
        return len(self.r_idx)

    def factorise(self, J: np.ndarray) -> list:
        """The blocks' LU factorisations from the full Jacobian's nonzeros (C depends on w only): by
        the compiled ``kernels`` (:mod:`.block_kernels`) when given, else block by block here."""
        return [self.factor_stack(J, m.cyy) if m.chain is None else ChainLU(m.chain, J, self.factor_stack)
                for m in self.maps]

    def factor_stack(self, J: np.ndarray, index: np.ndarray):
        """The LU factorisations of the blocks B_k[i, j] = J[index[k, i, j]] (0 where negative)."""
        if self.kernels is not None:
            return self.kernels.factor(J, index)
        return BlockLU(np.append(J, 0.0)[index])

    def newton_step(self, x, g, inverse) -> None:
        """y <- y - C^{-1} c(w, y), block by block, in place."""
        for b, lu in zip(self.groups, inverse):
            x[b.y] -= lu.solve(g[b.c])

    def point(self, w) -> dict:
        """The state at w: the full x with y(w); cached.  y(w) by Newton steps with the blocks'
        factorisations of the last derivative point from y's first-order prediction (C depends on the
        profile only, so near it the steps contract fast; each costs one evaluation of g), or, where
        they do not contract, by one step with the exact C(w) of a Jacobian evaluation."""
        w = np.asarray(w, dtype=float).ravel()
        if self.state is not None and np.array_equal(w, self.state["w"]):
            return self.state
        x = self.x.copy()
        x[self.w_idx] = w
        state = {"w": w.copy()}
        self.evaluations["points"] += 1
        if self.linear is not None:  # y's first-order change since the last derivative point
            w_d, x_d, Yws = self.linear
            dw = np.zeros(self.nx + 1)
            dw[self.w_idx] = w - w_d
            for b, Yw in zip(self.groups, Yws):
                x[b.y] = x_d[b.y] + np.einsum("bik,bk->bi", Yw, dw[b.w])
        if self.inverse is not None:
            g = self.g_fn(x, self.p)[0]
            scale, previous = max(np.abs(g[self.r_idx]).max(initial=0.0), 1.0), np.inf
            for _ in range(REFINEMENTS):
                residual = np.abs(g[self.c_idx]).max(initial=0.0)
                if residual <= REFINED * scale:
                    self.x, state["x"], state["g"] = x, x, g
                    self.state = state
                    return state
                if residual > CONTRACTION * previous:  # contracting too slowly: the exact C
                    break
                previous = residual
                self.newton_step(x, g, self.inverse)
                g = self.g_fn(x, self.p)[0]
        g, J = self.jac_fn(x, self.p)
        state["Cinv"] = self.inverse = self.factorise(J)
        self.newton_step(x, g, self.inverse)
        self.x, state["x"] = x, x
        self.evaluations["exact points"] += 1
        self.state = state
        return state

    def derivatives(self, w) -> dict:
        """The state at w with the full Jacobian, the gradient, the blocks' factorisations, Y_w and
        dg_r/dy per group."""
        s = self.point(w)
        if "J" not in s:
            g, J = self.jac_fn(s["x"], self.p)
            f, grad = self.grad_fn(s["x"], self.p)
            if "Cinv" not in s:
                s["Cinv"] = self.inverse = self.factorise(J)
            Je = np.append(J, 0.0)
            s.update(g=g, J=J, Je=Je, f=float(f[0]), grad=grad, Yw=[self.sensitivity(lu, m, J, Je)
                                                                 for lu, m in zip(s["Cinv"], self.maps)])
            self.linear = (s["w"], s["x"], s["Yw"])
            self.evaluations["jacobians"] += 1
        return s

    def sensitivity(self, lu, maps: BlockMaps, J: np.ndarray, Je: np.ndarray) -> np.ndarray:
        """Y_w = -C^{-1} dc/dw of a group (the compiled kernels gather dc/dw in the solve's pass)."""
        if self.kernels is not None:
            return lu.solve_gathered(J, maps.cyw, -1.0)
        return -lu.solve(Je[maps.cyw])

    def values(self, w) -> tuple[float, np.ndarray]:
        """(f, g_r) at w."""
        s = self.point(w)
        if "g" not in s:
            s["g"] = self.g_fn(s["x"], self.p)[0]
        if "f" not in s:
            s["f"] = float(self.f_fn(s["x"], self.p)[0][0])
        return s["f"], s["g"][self.r_idx]

    def gradient(self, w) -> np.ndarray:
        """grad f_r = df/dw + Y_w^T df/dy."""
        s = self.derivatives(w)
        out = np.append(s["grad"][self.w_idx], 0.0)  # (a trash slot for the padding)
        for b, Yw in zip(self.groups, s["Yw"]):
            np.add.at(out, self.new_w[b.w].ravel(), np.einsum("bik,bi->bk", Yw, s["grad"][b.y]).ravel())
        return out[:-1]

    def jacobian(self, w) -> np.ndarray:
        """The nonzeros of J_r = dg_r/dw + dg_r/dy Y_w."""
        s = self.derivatives(w)
        products = np.concatenate([m.jry.times(s["Je"], Yw).ravel() for m, Yw in zip(self.maps, s["Yw"])])
        return self.jac_pattern.assemble(s["J"], products)

    def lagrangian_gradient(self, w, lam_f: float, lam_r) -> np.ndarray:
        """lam_f grad f_r + J_r^T lam_r (J_r in scipy on its pattern's compressed columns)."""
        if self.jac_columns is None:
            colind, row = self.jac_pattern.sparsity.get_ccs()
            self.jac_columns = (np.asarray(row, dtype=np.int64), np.asarray(colind, dtype=np.int64))
        J = csc_matrix((self.jacobian(w), *self.jac_columns), shape=(self.n_r, self.n_w))
        return lam_f * self.gradient(w) + J.T @ np.asarray(lam_r, dtype=float)

    def full_multipliers(self, w, lam_f: float, lam_r) -> np.ndarray:
        """The full NLP's constraint multipliers: lam_r on the kept rows and on the dynamics rows
        eta = -C^{-T} (lam_f df/dy + dg_r/dy^T lam_r), block by block."""
        s = self.derivatives(w)
        lam = np.zeros(self.ng + 1)
        lam[self.r_idx] = lam_r
        for b, m, lu in zip(self.groups, self.maps, s["Cinv"]):
            rhs = lam_f * s["grad"][b.y] + m.jry.transposed_times(s["Je"], lam[b.r])
            lam[b.c] = -lu.solve(rhs, transposed=True)
        return lam[:-1]

    def hessian(self, w, lam_f: float, lam_r) -> np.ndarray:
        """The nonzeros (upper triangle) of H_r = Z^T ∇²L Z, Z = [I; Y_w]."""
        s = self.derivatives(w)
        lam = self.full_multipliers(w, lam_f, lam_r)
        H = np.append(self.hess_fn(s["x"], self.p, lam_f, lam)[0], 0.0)
        self.evaluations["hessians"] += 1
        blocks = []
        for b, m, Yw in zip(self.groups, self.maps, s["Yw"]):
            Yu = np.zeros((*b.y.shape, b.u.shape[1]))  # Y_w on the block's u columns
            rows = np.broadcast_to(np.arange(b.y.shape[0])[:, None], b.w.shape)
            valid = b.w >= 0
            Yu[rows[valid], :, b.wpos[valid]] = Yw.transpose(0, 2, 1)[valid]
            Huy_Y = m.huy.times(H, Yu)
            active = m.hyy.rows  # (H_yy Y_u is zero on the other rows)
            YHY = Yu[:, active, :].transpose(0, 2, 1) @ m.hyy.times(H, Yu)[:, active, :]
            blocks.append((Huy_Y + Huy_Y.transpose(0, 2, 1) + YHY).ravel())
        return self.hess_pattern.assemble(H[:-1], np.concatenate(blocks))

    def timings(self) -> dict:
        """Counts of the evaluations (points, of them with an exact C; derivative points; Hessians) and
        the calls and seconds of each full-NLP Function."""
        functions = {"f": self.f_fn, "g": self.g_fn, "jac_g": self.jac_fn, "grad_f": self.grad_fn, "hess_lag": self.hess_fn}
        return {"evaluations": dict(self.evaluations),
                "functions": {k: {"calls": b.calls, "seconds": b.seconds} for k, b in functions.items()}}

    def full_x(self, w) -> np.ndarray:
        return self.point(w)["x"].copy()


class Oracle(ca.Callback):
    """A CasADi Function evaluated by ``evaluate(*inputs) -> outputs`` on numpy arrays of nonzeros,
    for the solver's calls into the condensed NLP."""

    def __init__(self, name: str, inputs: list, outputs: list, evaluate, names=None):
        ca.Callback.__init__(self)
        self.inputs, self.outputs, self.evaluate = inputs, outputs, evaluate
        self.names = names or ([f"i{k}" for k in range(len(inputs))], [f"o{k}" for k in range(len(outputs))])
        self.construct(name, {})

    def get_n_in(self):
        return len(self.inputs)

    def get_n_out(self):
        return len(self.outputs)

    def get_sparsity_in(self, i):
        return self.inputs[i]

    def get_sparsity_out(self, i):
        return self.outputs[i]

    def get_name_in(self, i):
        return self.names[0][i]

    def get_name_out(self, i):
        return self.names[1][i]

    def has_eval_buffer(self):
        return True

    def eval_buffer(self, arg, res):
        # (a NULL input is zero, a NULL output not wanted)
        values = self.evaluate(*[np.zeros(s.nnz()) if a is None else np.frombuffer(a, dtype=float)
                                 for a, s in zip(arg, self.inputs)])
        for r, v in zip(res, values):
            if r is not None:
                np.frombuffer(r, dtype=float)[:] = v
        return 0


def solver_functions(cn: CondensedNlp) -> dict:
    """The condensed NLP's Functions in the signatures of CasADi's IPOPT interface: ``f``, ``g``
    (x, p) and the options ``grad_f``, ``jac_g``, ``hess_lag``."""
    x, p, s = ca.Sparsity.dense(cn.n_w), ca.Sparsity.dense(len(cn.p)), ca.Sparsity.dense(1)
    gs = ca.Sparsity.dense(cn.n_r)
    return {
        "f": Oracle("condensed_f", [x, p], [s], lambda w, _: [cn.values(w)[0]]),
        "g": Oracle("condensed_g", [x, p], [gs], lambda w, _: [cn.values(w)[1]]),
        "grad_f": Oracle("condensed_grad_f", [x, p], [s, x], lambda w, _: [cn.values(w)[0], cn.gradient(w)],
                         (["x", "p"], ["f", "grad_f_x"])),
        "jac_g": Oracle("condensed_jac_g", [x, p], [gs, cn.jac_pattern.sparsity],
                        lambda w, _: [cn.values(w)[1], cn.jacobian(w)], (["x", "p"], ["g", "jac_g_x"])),
        "hess_lag": Oracle("condensed_hess_lag", [x, p, s, gs], [cn.hess_pattern.sparsity],
                           lambda w, _, lf, lr: [cn.hessian(w, float(lf[0]), lr)],
                           (["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])),
        # the Lagrangian's gradient, which the interface builds for itself (from the cache, see condensed_solver)
        "nlp_grad": Oracle("nlp_grad", [x, p, s, gs], [s, gs, x, p], lambda w, _, lf, lr: lagrangian_gradient(cn, w, lf, lr),
                           (["x", "p", "lam_f", "lam_g"], ["f", "g", "grad_gamma_x", "grad_gamma_p"])),
    }


def lagrangian_gradient(cn: CondensedNlp, w, lam_f, lam_r) -> list:
    """(f, g_r, lam_f grad f_r + J_r^T lam_r, the parameters' part: zero)."""
    f, g = cn.values(w)
    return [f, g, cn.lagrangian_gradient(w, float(lam_f[0]), lam_r), np.zeros(len(cn.p))]


def symmetric_pattern(upper: ca.Sparsity) -> tuple:
    """(the full symmetric pattern of an upper-triangular one, for each of its nonzeros the index of the
    upper one holding its value)."""
    rows, cols = triplets(upper)
    off = rows != cols
    full = ca.Sparsity.triplet(upper.size1(), upper.size2(), np.concatenate([rows, cols[off]]).tolist(),
                               np.concatenate([cols, rows[off]]).tolist())
    return full, Lookup(rows, cols, symmetric=True)(*triplets(full))


def fatrop_functions(cn: CondensedNlp) -> dict:
    """The condensed NLP's derivatives in the signatures CasADi's FATROP plugin takes from its function
    cache (as :func:`.chain_rule.fatrop_cache` for the full NLP): ``nlp_grad_f`` (x, p) -> grad f;
    ``nlp_jac_g`` (x, p) -> (g, jac_g); ``nlp_hess_l`` (x, p, lam_f, lam_g) -> (the Lagrangian's gradient,
    its full symmetric Hessian)."""
    x, p, s, gs = (ca.Sparsity.dense(n) for n in (cn.n_w, len(cn.p), 1, cn.n_r))
    full, index = symmetric_pattern(cn.hess_pattern.sparsity)

    def hess_l(w, _, lam_f, lam_r):
        lf = float(lam_f[0])
        return [cn.lagrangian_gradient(w, lf, lam_r), cn.hessian(w, lf, lam_r)[index]]
    return {"nlp_grad_f": Oracle("nlp_grad_f", [x, p], [x], lambda w, _: [cn.gradient(w)], (["x", "p"], ["grad_f_x"])),
            "nlp_jac_g": Oracle("nlp_jac_g", [x, p], [gs, cn.jac_pattern.sparsity],
                                lambda w, _: [cn.values(w)[1], cn.jacobian(w)], (["x", "p"], ["g", "jac_g_x"])),
            "nlp_hess_l": Oracle("nlp_hess_l", [x, p, s, gs], [x, full], hess_l,
                                 (["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"]))}


def condensed_solver(cn: CondensedNlp, options: dict, plugin_options: dict | None = None, solver: str = "ipopt"):
    """An nlpsol of ``solver`` (IPOPT, or FATROP on the stage-declared NLP) on the condensed NLP (w, p)
    -> (f, g_r); ``options``: the solver's own.  Returns (solver, the Functions it calls, which must be
    kept alive with it)."""
    fns = solver_functions(cn)
    w, p = ca.MX.sym("w", cn.n_w), ca.MX.sym("p", len(cn.p))
    nlp = {"x": w, "p": p, "f": fns["f"](w, p), "g": fns["g"](w, p)}
    if solver == "fatrop":
        # FATROP's plugin has no options for the derivatives: it takes them from the cache by name
        fns.update(fatrop_functions(cn))
        cache = {name: fns[name] for name in ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")}
        return ca.nlpsol("condensed", "fatrop", nlp, dict(plugin_options or {}, cache=cache, fatrop=options)), fns
    opts = dict(plugin_options or {}, grad_f=fns["grad_f"], jac_g=fns["jac_g"], hess_lag=fns["hess_lag"],
                cache={"nlp_grad": fns["nlp_grad"]}, ipopt=options)
    return ca.nlpsol("condensed", "ipopt", nlp, opts), fns


class IterationReport(ca.Callback):
    """nlpsol's ``iteration_callback``: ``report(iteration, f, w, g)`` after every iteration."""

    def __init__(self, solver_outputs: list, report):
        ca.Callback.__init__(self)
        self.sparsities, self.report, self.count = solver_outputs, report, 0
        self.construct("iteration_report", {})

    def get_n_in(self):
        return len(self.sparsities)

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_sparsity_in(self, i):
        return self.sparsities[i]

    def eval(self, arg):
        values = dict(zip([ca.nlpsol_out(i) for i in range(len(arg))], arg))
        self.report(self.count, float(values["f"]), np.asarray(values["x"]).ravel(), np.asarray(values["g"]).ravel())
        self.count += 1
        return [0]


def initial_values(opti) -> list:
    """The initial values of an Opti problem's variables, as ``Opti.value`` takes them (an empty
    variable's, e.g. no hold's states, is no equality, which it refuses: left out)."""
    return [e for e in opti.initial() if e.is_op(ca.OP_EQ)]


class OptiCondensed:
    """An :class:`casadi.Opti` problem solved condensed by IPOPT, or by FATROP (``solver``; the NLP
    declared stage by stage, whose order the condensed NLP keeps).

    ``derivatives``: the full NLP's ``jac_g`` and ``hess_lag`` (e.g. the chain rule's), and optionally
    ``products`` (see :class:`FullNlp`);
    ``eliminated``: pairs (variables, rows of opti.g) — each a block family of collocation states
    and the dynamics rows that fix them (linear in them); ``options``: the solver's; ``duals``: the full
    NLP's constraint multipliers to start from (IPOPT's warm start); ``report(iteration, f, x,
    infeasibility)`` after every iteration (x the full point; IPOPT only); ``kernels``: see
    :class:`CondensedNlp`.  :meth:`solve` returns (a
    :class:`Values` of the solution or last iterate, the solver's statistics).
    ``links``: pairs (variables, rows of opti.g) eliminated with the blocks that chain them (see
    :class:`CondensedNlp`).
    """

    def __init__(self, opti, derivatives: dict, eliminated: list, options: dict, duals=None, report=None,
                 solver: str = "ipopt", kernels=None, links=()):
        x, p, f, g = opti.x, opti.p, opti.f, opti.g
        self.opti, self.options, self.duals, self.report, self.solver = opti, options, duals, report, solver
        full = FullNlp(f=ca.Function("nlp_f", [x, p], [f]), g=ca.Function("nlp_g", [x, p], [g]),
                       jac_g=derivatives["jac_g"], grad_f=ca.Function("nlp_grad_f", [x, p], [f, ca.gradient(f, x)]),
                       hess_lag=derivatives["hess_lag"], products=derivatives.get("products"))

        def indices(pairs):
            variables = ca.veccat(*[ca.vec(v) for vs, _ in pairs for v in vs])
            return (np.sort(triplets(ca.jacobian(variables, x).sparsity())[1]),
                    np.concatenate([np.asarray(rows, dtype=np.int64) for _, rows in pairs]))
        y_idx, c_idx = indices(eliminated)
        link_x, link_g = indices(links) if links else (np.zeros(0, np.int64),) * 2
        y_idx, c_idx = np.sort(np.concatenate([y_idx, link_x])), np.concatenate([c_idx, link_g])
        initial = initial_values(opti)
        self.x0 = np.asarray(opti.debug.value(x, initial), dtype=float).ravel()
        self.p0 = np.asarray(opti.debug.value(p, initial), dtype=float).ravel() if p.numel() else np.zeros(0)
        self.nlp = CondensedNlp(full, opti.nx, opti.ng, y_idx, c_idx, self.x0, self.p0, kernels, (link_x, link_g))
        self.lbg = np.asarray(ca.evalf(opti.lbg), dtype=float).ravel()
        self.ubg = np.asarray(ca.evalf(opti.ubg), dtype=float).ravel()

    def solve(self):
        cn = self.nlp
        plugin = {"print_time": False}
        if self.report is not None:
            sizes = {"x": cn.n_w, "lam_x": cn.n_w, "g": cn.n_r, "lam_g": cn.n_r, "lam_p": len(cn.p), "f": 1}
            sparsities = [ca.Sparsity.dense(sizes[name], 1) for name in ca.nlpsol_out()]
            lo, hi = self.lbg[cn.r_idx], self.ubg[cn.r_idx]

            def report(k, f, w, g):
                violation = float(np.max(np.maximum(np.maximum(lo - g, g - hi), 0.0), initial=0.0))
                self.report(k, f, cn.full_x(w), violation)
            callback = IterationReport(sparsities, report)
            plugin["iteration_callback"] = callback
        if self.solver == "fatrop":
            # structure_detection "auto": the stages from the order of the declaration (kept by the
            # condensed NLP) and the equality rows; expand=False: the callbacks are no SX
            plugin.update(structure_detection="auto", expand=False, debug=False,
                          equality=[bool(e) for e in self.lbg[cn.r_idx] == self.ubg[cn.r_idx]])
        solver, self.functions = condensed_solver(cn, self.options, plugin, self.solver)
        args = {"x0": self.x0[cn.w_idx], "p": self.p0, "lbg": self.lbg[cn.r_idx], "ubg": self.ubg[cn.r_idx]}
        if self.duals is not None:
            args["lam_g0"] = np.asarray(self.duals, dtype=float).ravel()[cn.r_idx]
        result = solver(**args)
        stats = dict(solver.stats(), condensing=cn.timings())
        w = np.asarray(result["x"], dtype=float).ravel()
        lam = cn.full_multipliers(w, 1.0, np.asarray(result["lam_g"], dtype=float).ravel())
        return Values(self.opti, cn.full_x(w), self.p0, lam), stats


class Values:
    """Expressions of an Opti problem evaluated at a point (x, p) with multipliers lam_g, as
    ``OptiSol.value`` does."""

    def __init__(self, opti, x, p, lam_g):
        self.opti, self.x, self.p, self.lam_g = opti, x, p, lam_g
        self.symbols = [opti.x, opti.p, opti.lam_g]  # (each of Opti's properties assembles its vector anew)

    def value(self, expr):
        if not isinstance(expr, (ca.MX, ca.SX, ca.DM)):
            return expr
        fn = ca.Function("value", self.symbols, [expr])
        out = fn(self.x, self.p, self.lam_g)
        return float(out) if out.numel() == 1 else np.squeeze(out.full())
