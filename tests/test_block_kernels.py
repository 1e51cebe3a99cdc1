"""The condensed solve's compiled block kernels (hoist_ocp.planning.block_kernels): the same
factorisations and solves as SciPy's LAPACK block by block, on one thread or two."""

import numpy as np
import pytest

from hoist_ocp.planning.block_kernels import block_kernels
from hoist_ocp.planning.condensing import BlockLU
from hoist_ocp.simulation.compiled import compiler_found

pytestmark = pytest.mark.skipif(compiler_found() is None, reason="no C compiler")


def stack(count=37, n=9, seed=0):
    """Blocks read from a nonzero vector through an index with structural zeros (-1)."""
    rng = np.random.default_rng(seed)
    index = np.arange(count * n * n).reshape(count, n, n)
    index[rng.random(index.shape) < 0.3] = -1
    index[:, np.arange(n), np.arange(n)] = np.arange(count * n * n).reshape(count, n, n)[:, np.arange(n), np.arange(n)]
    values = rng.standard_normal(count * n * n)
    values[index[:, np.arange(n), np.arange(n)]] += 5.0  # (well conditioned)
    return values, index


@pytest.mark.parametrize("threads", [1, 2])
def test_the_same_numbers_as_lapack_block_by_block(threads):
    values, index = stack()
    reference = BlockLU(np.append(values, 0.0)[index])
    lu = block_kernels(threads).factor(values, index)
    rng = np.random.default_rng(1)
    for rhs in (rng.standard_normal(index.shape[:2]), rng.standard_normal((*index.shape[:2], 4))):
        for transposed in (False, True):
            assert np.array_equal(lu.solve(rhs, transposed), reference.solve(rhs, transposed))
    blocks = np.append(values, 0.0)[index]
    x = lu.solve(np.ones(index.shape[:2]))
    assert np.allclose(np.einsum("bij,bj->bi", blocks, x), 1.0, atol=1e-12)


def test_a_singular_block_is_named():
    values, index = stack()
    values[index[20, 3, :][index[20, 3, :] >= 0]] = 0.0  # row 3 of block 20 vanishes
    with pytest.raises(np.linalg.LinAlgError, match="block 20 is singular"):
        block_kernels(2).factor(values, index)


def test_the_gathered_solve_is_the_solve_of_the_gathered_blocks():
    values, index = stack()
    rng = np.random.default_rng(2)
    rhs_index = rng.integers(-1, values.size, (index.shape[0], index.shape[1], 5))
    lu = block_kernels(2).factor(values, index)
    gathered = np.append(values, 0.0)[rhs_index]
    assert np.array_equal(lu.solve_gathered(values, rhs_index, -1.0), -lu.solve(gathered))
