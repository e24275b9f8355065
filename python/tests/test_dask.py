"""The distributed sweep of examples/python/sweep_dask.py: a LocalCluster of 2 worker
processes runs 4 shards of a 12-run sweep; the merged result is the single-process
sweep's (measured solve times aside); failed shards are reported with their errors."""
import sys

import numpy as np
import pytest

import hexa_mpc as h

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


@pytest.fixture(scope="module")
def sweep_dask(root):
    sys.path.insert(0, str(root / "examples" / "python"))
    import sweep_dask

    return sweep_dask


def test_four_shards_on_two_workers_merge_into_the_single_process_sweep(client, sweep_dask, root, tmp_path):
    text = (root / "problems" / "figure8.toml").read_text().replace("duration = 24.0", "duration = 3.0")
    path = tmp_path / "figure8_short.toml"
    path.write_text(text)
    merged = sweep_dask.run(client, str(path), runs=12, shards=4)
    single = h.sweep(path, runs=12)
    for c in single.table:
        if c not in ("solve_us_p50", "solve_us_p99"):
            assert np.array_equal(merged.table[c], single.table[c], equal_nan=True), c
    assert len(merged.rows) == 13


def test_a_failed_shard_is_reported(client, sweep_dask, tmp_path):
    with pytest.raises(sweep_dask.ShardFailed) as e:
        sweep_dask.run(client, str(tmp_path / "missing.toml"), runs=4, shards=2)
    assert len(e.value.failures) == 2
    assert "missing.toml" in str(e.value)
