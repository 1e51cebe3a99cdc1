"""Chained blocks (hoist_ocp.planning.chained_blocks): the Schur-complement factorisation against
numpy's dense solve of the same block matrices, on random chains of intervals and links."""

import numpy as np
import pytest

from hoist_ocp.planning.block_kernels import block_kernels
from hoist_ocp.planning.chained_blocks import ChainLU, chain_maps
from hoist_ocp.planning.condensing import BlockLU


def random_chains(B=5, s=3, m=4, q_each=2, seed=3, shuffle=True):
    """B blocks of s intervals (m x m, dense) and s - 1 links of q_each states: interval j + 1's rows
    read link j, link j's rows read interval j and the link before it (the continuity's pattern).
    Returns (values, jacobian lookup, block rows, block variables, row and variable interval labels,
    the dense matrices (B, n, n) in the blocks' local order)."""
    rng = np.random.default_rng(seed)
    q = q_each * (s - 1)
    n = s * m + q
    dense = np.zeros((B, n, n))
    for b in range(B):
        for j in range(s):
            P = slice(j * m, (j + 1) * m)
            dense[b, P, P] = rng.standard_normal((m, m)) + 3 * np.eye(m)
            if j > 0:  # interval j reads link j - 1 (sparsely: one entry a row)
                cols = s * m + (j - 1) * q_each + rng.integers(0, q_each, m)
                dense[b, np.arange(j * m, (j + 1) * m), cols] = rng.standard_normal(m)
        for j in range(s - 1):
            Q = slice(s * m + j * q_each, s * m + (j + 1) * q_each)
            dense[b, Q, Q] = np.eye(q_each)
            dense[b, Q, j * m:(j + 1) * m] = rng.standard_normal((q_each, m)) * (rng.random((q_each, m)) < 0.5)
            if j > 0:
                dense[b, Q, s * m + (j - 1) * q_each:s * m + j * q_each] = -np.eye(q_each)
    # every block's rows and variables numbered globally, in a shuffled local order
    row_of = np.stack([rng.permutation(n) if shuffle else np.arange(n) for _ in range(B)]) + n * np.arange(B)[:, None]
    var_of = np.stack([rng.permutation(n) if shuffle else np.arange(n) for _ in range(B)]) + n * np.arange(B)[:, None]
    index = np.full((B * n, B * n), -1)
    values = []
    for b in range(B):
        for i, j in zip(*np.nonzero(dense[b])):
            index[row_of[b, i], var_of[b, j]] = len(values)
            values.append(dense[b, i, j])
    label = np.concatenate([np.repeat(np.arange(s), m), np.full(q, -1)])
    row_interval, var_interval = np.full(B * n, -1), np.full(B * n, -1)
    for b in range(B):
        row_interval[row_of[b]] = np.where(label >= 0, label + s * b, -1)
        var_interval[var_of[b]] = np.where(label >= 0, label + s * b, -1)
    # the blocks as the condensing sees them: rows and variables sorted by their global number
    block_c, block_y = np.sort(row_of, axis=1), np.sort(var_of, axis=1)
    local = np.stack([dense[b][np.ix_(np.argsort(row_of[b]), np.argsort(var_of[b]))] for b in range(B)])

    def jacobian(rows, cols):
        rows, cols = np.broadcast_arrays(rows, cols)
        return index[rows, cols]
    return np.array(values), jacobian, block_c, block_y, row_interval, var_interval, local


def block_factor(values, index):
    return BlockLU(np.append(values, 0.0)[index])


@pytest.mark.parametrize("factor", ["scipy", "compiled"])
@pytest.mark.parametrize("shuffle", [False, True])
def test_chained_factorisation_solves_as_the_dense_blocks(factor, shuffle):
    """C z = r and C^T z = r, one and several right-hand sides, and the gathered solve, to 1e-12 of
    numpy's dense solves of the whole blocks."""
    values, jacobian, block_c, block_y, row_interval, var_interval, dense = random_chains(shuffle=shuffle)
    maps = chain_maps(block_c, block_y, row_interval, var_interval, jacobian)
    assert maps is not None and maps.qq.shape[1:] == (4, 4)
    if factor == "compiled":
        kernels = block_kernels()
        if kernels is None:
            pytest.skip("no C compiler")
        lu = ChainLU(maps, values, kernels.factor)
    else:
        lu = ChainLU(maps, values, block_factor)
    rng = np.random.default_rng(1)
    B, n = block_y.shape
    r, R = rng.standard_normal((B, n)), rng.standard_normal((B, n, 3))
    scale = np.abs(np.linalg.solve(dense, r[:, :, None])).max()
    assert np.abs(lu.solve(r) - np.linalg.solve(dense, r[:, :, None])[:, :, 0]).max() < 1e-12 * scale
    assert np.abs(lu.solve(R) - np.linalg.solve(dense, R)).max() < 1e-12 * np.abs(np.linalg.solve(dense, R)).max()
    Dt = np.swapaxes(dense, 1, 2)
    assert np.abs(lu.solve(r, transposed=True) - np.linalg.solve(Dt, r[:, :, None])[:, :, 0]).max() < 1e-11 * scale
    index = rng.integers(-1, len(values), (B, n, 2))
    gathered = np.where(index >= 0, values[np.maximum(index, 0)], 0.0)
    expected = -2.0 * np.linalg.solve(dense, gathered)
    assert np.abs(lu.solve_gathered(values, index, -2.0) - expected).max() < 1e-12 * np.abs(expected).max()


def test_blocks_without_links_or_of_unequal_intervals_are_left_to_the_dense_lu():
    values, jacobian, block_c, block_y, row_interval, var_interval, _ = random_chains(shuffle=False)
    assert chain_maps(block_c, block_y, np.maximum(row_interval, 0), np.maximum(var_interval, 0), jacobian) is None
    uneven_rows, uneven_vars = row_interval.copy(), var_interval.copy()
    uneven_rows[block_c[:, 0]], uneven_vars[block_y[:, 0]] = 1, 1  # (interval 0 loses a row and a variable)
    assert chain_maps(block_c, block_y, uneven_rows, uneven_vars, jacobian) is None


def test_a_singular_links_schur_complement_is_named():
    values, jacobian, block_c, block_y, row_interval, var_interval, _ = random_chains(s=2, shuffle=False)
    maps = chain_maps(block_c, block_y, row_interval, var_interval, jacobian)
    zeroed = values.copy()
    zeroed[maps.qq[maps.qq >= 0]] = 0.0  # the links' own entries: S = -C_QP C_PP^{-1} C_PQ of rank <= ...
    zeroed[maps.qp.src] = 0.0            # ... and nothing else: S = 0
    with pytest.raises(np.linalg.LinAlgError, match="links' Schur complement"):
        ChainLU(maps, zeroed, block_factor)
