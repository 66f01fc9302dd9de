"""``infra.cluster``: the tile executor on threads and on a local Dask cluster of two workers."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from infra.cluster import TileExecutor, close_client, open_client, tile_executor


class _Tiles:
    """A tile function holding a large array (what a warp's inverse grid is to it)."""

    def __init__(self) -> None:
        self.table = np.arange(2_000_000, dtype=np.float64)

    def __call__(self, k: int) -> float:
        if k < 0:
            raise ValueError(f"tile {k} cannot be made")
        return float(self.table[k] * 2)


def test_without_a_client_tiles_run_on_threads() -> None:
    with tile_executor(None) as executor:
        assert isinstance(executor, ThreadPoolExecutor)
        assert list(executor.map(_Tiles(), range(5))) == [0.0, 2.0, 4.0, 6.0, 8.0]


def test_on_a_local_cluster_tiles_come_back_in_order_and_the_function_goes_once() -> None:
    pytest.importorskip("distributed")
    client, cluster = open_client(2, None, tasks=2)
    try:
        fn = _Tiles()
        with tile_executor(client) as executor:
            assert isinstance(executor, TileExecutor) and executor._max_workers == 2
            items = [7, 3, 1_999_999, 0, 11]
            assert list(executor.map(fn, items)) == [2.0 * k for k in items]
            assert list(executor.map(fn, [5])) == [10.0]
            assert len(executor._sent) == 1  # the 16 MB function was scattered once, for both maps
            with pytest.raises(ValueError, match="tile -1"):
                list(executor.map(fn, [1, -1]))
            assert executor.submit(sum, [1, 2]).result() == 3
    finally:
        close_client(client, cluster)
