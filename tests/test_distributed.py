"""Dask: per-target fields as tasks on a local cluster, written into one field store."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import EXAMPLES

from windgraph import Roadmap, load_scenario
from windgraph.fields.distributed import dask_roadmap

distributed = pytest.importorskip("distributed", reason="needs dask.distributed (pip install "
                                  "'windgraph[distributed]')")
pytestmark = pytest.mark.needs_dask


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


@pytest.mark.parametrize("method", [
    "dijkstra", pytest.param("implicit", marks=pytest.mark.needs_numba)])
def test_dask_store_matches_local_roadmap(client, tmp_path, method):
    problem = load_scenario(EXAMPLES / "fuel_s4.toml").problem
    targets = np.random.default_rng(5).choice(problem.grid.n_nodes, 37, replace=False)
    local = Roadmap.build(problem, targets, workers=1)
    seen = []
    r = dask_roadmap(problem, targets, tmp_path / "fields", method=method, client=client,
                     chunk=5, dtype=np.float64, progress=lambda d, t: seen.append((d, t)))
    assert isinstance(r.cost_to_go, np.memmap)
    np.testing.assert_array_equal(r.roots, local.roots)
    np.testing.assert_array_equal(r.cost_to_go, local.cost_to_go)
    assert seen[-1] == (37, 37)
    again = Roadmap.load(tmp_path / "fields", mmap=True)
    again.check_matches(problem, targets)
    np.testing.assert_array_equal(again.next_hop >= 0, np.isfinite(local.cost_to_go))


def test_dask_scheduler_address(client, tmp_path):
    """A scheduler given by address (here the local one) and float32 storage."""
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    targets = [0, 100, 2600]
    r = dask_roadmap(problem, targets, tmp_path / "f32", scheduler=client.scheduler.address,
                     chunk=2)
    local = Roadmap.build(problem, targets)
    assert r.cost_to_go.dtype == np.float32
    np.testing.assert_array_equal(r.cost_to_go, local.cost_to_go.astype(np.float32))


def test_a_failed_dask_build_leaves_nothing_behind(client, tmp_path):
    """A dtype the store cannot hold failed on a worker once the cluster was up, and every
    failure left a hidden half-written store beside the output."""
    from windgraph import WindgraphError

    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    with pytest.raises(WindgraphError, match="dtype must be float32 or float64"):
        dask_roadmap(problem, [0], tmp_path / "s", dtype=np.int32, client=client)

    def stop(done, total):
        raise RuntimeError("stopped by the caller")

    with pytest.raises(RuntimeError, match="stopped by the caller"):
        dask_roadmap(problem, [0, 100, 2600], tmp_path / "s", client=client, chunk=1,
                     progress=stop)
    assert list(tmp_path.iterdir()) == []
