"""Stacks of small sparse blocks read from a matrix's nonzeros, multiplied as one block-diagonal matrix."""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_matrix


class BlockSparse:
    """A stack of blocks (B, n, m) read from a full matrix's nonzeros by ``index`` (B, n, m; -1 for a
    structural zero), as one block-diagonal CSR matrix: products with it skip the zeros (the blocks
    dg_r/dy and the Hessian's y parts are mostly zero: a continuity row reads one state's
    coordinates)."""

    def __init__(self, index: np.ndarray):
        b, i, j = np.nonzero(index >= 0)
        self.setup(index.shape, b, i, j, index[b, i, j])

    @classmethod
    def from_entries(cls, shape: tuple, b: np.ndarray, i: np.ndarray, j: np.ndarray, src: np.ndarray) -> "BlockSparse":
        """The stack of ``shape`` (B, n, m) with the entries [b, i, j] = values[src] (each at most once)."""
        out = cls.__new__(cls)
        out.setup(shape, b, i, j, src)
        return out

    def setup(self, shape: tuple, b: np.ndarray, i: np.ndarray, j: np.ndarray, src: np.ndarray) -> None:
        self.blocks, self.n, self.m = shape
        order = csr_matrix((np.arange(1, len(b) + 1), (b * self.n + i, b * self.m + j)),
                           shape=(self.blocks * self.n, self.blocks * self.m))
        order.sort_indices()
        self.src, self.indices, self.indptr = np.asarray(src)[order.data - 1], order.indices, order.indptr
        self.rows = np.unique(i)  # the block rows with any nonzero

    def matrix(self, values: np.ndarray) -> csr_matrix:
        """The block-diagonal matrix with the nonzeros ``values[index]``."""
        return csr_matrix((values[self.src], self.indices, self.indptr), shape=(self.blocks * self.n, self.blocks * self.m))

    def times(self, values: np.ndarray, right: np.ndarray) -> np.ndarray:
        """block_b · right_b for every block: right (B, m, k) -> (B, n, k)."""
        k = right.shape[2]
        return (self.matrix(values) @ right.reshape(self.blocks * self.m, k)).reshape(self.blocks, self.n, k)

    def transposed_times(self, values: np.ndarray, right: np.ndarray) -> np.ndarray:
        """block_b^T · right_b for every block: right (B, n) -> (B, m), or (B, n, k) -> (B, m, k)."""
        k = right.shape[2:]
        return (self.matrix(values).T @ right.reshape(self.blocks * self.n, *k)).reshape(self.blocks, self.m, *k)
