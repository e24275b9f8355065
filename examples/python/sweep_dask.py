"""A hexa-mpc sweep on a Dask cluster: each shard of the sweep is one task, the shards are
merged when all are back.

    python examples/python/sweep_dask.py problems/figure8.toml --runs 200 --shards 8
    python examples/python/sweep_dask.py problems/figure8.toml --runs 200 --scheduler tcp://host:8786

Dask rather than Ray: its `distributed` scheduler is a pip install, runs the same code on
a laptop (`LocalCluster`), a running scheduler (`Client("tcp://...")`) or a batch system
(`dask_jobqueue.SLURMCluster`), and needs no object store: a shard's result is a few kB of
CSV rows. On Slurm without Python workers, use `hexa-mpc sweep` in an array job instead
(examples/slurm/sweep.sbatch).

Each task runs one shard on one thread (`jobs=1`), so a worker process with one thread is
one core. A shard that fails is reported with its error, never dropped: the merge refuses
an incomplete sweep.

On a SLURMCluster (pip install dask-jobqueue):

    from dask_jobqueue import SLURMCluster
    cluster = SLURMCluster(cores=1, processes=1, memory="2GB", walltime="01:00:00")
    cluster.scale(jobs=16)
    result = run(Client(cluster), "problems/figure8.toml", runs=2000, shards=64)
"""
from __future__ import annotations

import argparse
import sys
from typing import List, Tuple

import hexa_mpc


class ShardFailed(RuntimeError):
    """Some shards did not come back; `failures` lists (shard, error)."""

    def __init__(self, failures: List[Tuple[Tuple[int, int], str]]) -> None:
        self.failures = failures
        lines = ", ".join(f"shard {i}/{n}: {e}" for (i, n), e in failures)
        super().__init__(f"{len(failures)} shard(s) failed: {lines}")


def run(client, problem: str, runs: int, shards: int) -> hexa_mpc.SweepResult:
    """The merged sweep of `runs` runs of `problem`, in `shards` tasks on `client`'s
    cluster (a path the workers can read). Raises ShardFailed naming every shard that
    failed, after all have finished."""
    from distributed import wait

    shards = max(1, min(shards, runs))
    # hexa_mpc.sweep itself is the task (the workers import hexa_mpc, not this script).
    futures = [
        client.submit(hexa_mpc.sweep, str(problem), runs=runs, shard=(i, shards), jobs=1, pure=False)
        for i in range(1, shards + 1)
    ]
    wait(futures)
    parts, failures = [], []
    for i, f in enumerate(futures, start=1):
        if f.status == "finished":
            parts.append(f.result())
        else:
            failures.append(((i, shards), repr(f.exception())))
    if failures:
        raise ShardFailed(failures)
    return hexa_mpc.merge(parts, runs=runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem")
    ap.add_argument("--runs", type=int, required=True)
    ap.add_argument("--shards", type=int, default=None, help="tasks (default: 4 per worker)")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    ap.add_argument("--scheduler", default=None, help="address of a running scheduler instead")
    ap.add_argument("--out", default=None, help="write the merged runs.csv here")
    a = ap.parse_args(argv)
    from distributed import Client, LocalCluster

    if a.scheduler:
        client = Client(a.scheduler)
    else:
        client = Client(LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True))
    with client:
        workers = len(client.scheduler_info()["workers"]) or 1
        result = run(client, a.problem, a.runs, a.shards or 4 * workers)
    agg = result.aggregate()
    r = agg["rms_position_error_m"]
    print(f"{agg['problem']}: {agg['runs']} runs; RMS p50 {r['p50']:.4f} m, max {r['max']:.4f} m; diverged {100 * agg['divergence_rate']:.1f} %")
    if a.out:
        with open(a.out, "w") as f:
            f.write(result.csv())
    return 0


if __name__ == "__main__":
    sys.exit(main())
