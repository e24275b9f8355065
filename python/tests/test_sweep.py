"""`sweep` and `merge` against the CLI: the same rows (measured solve times aside), shards
that merge into the single-process sweep, and the refusals."""
import subprocess

import numpy as np
import pytest

import hexa_mpc as h

TIMED = {"solve_us_p50", "solve_us_p99"}


def untimed(result):
    return {c: v for c, v in result.table.items() if c not in TIMED}


def same(a, b):
    assert a.keys() == b.keys()
    for c in a:
        assert np.array_equal(a[c], b[c], equal_nan=True), c


@pytest.fixture(scope="module")
def short(root, tmp_path_factory):
    """figure8.toml (its [sweep] table) flown for 4 s a run."""
    text = (root / "problems" / "figure8.toml").read_text().replace("duration = 24.0", "duration = 4.0")
    path = tmp_path_factory.mktemp("sweep") / "figure8_short.toml"
    path.write_text(text)
    return path


def test_shards_merge_into_the_whole_sweep_and_match_the_cli(cli, short, tmp_path):
    whole = h.sweep(short, runs=12)
    parts = [h.sweep(short, runs=12, shard=(i, 4)) for i in range(1, 5)]
    merged = h.merge(parts, runs=12)
    same(untimed(merged), untimed(whole))
    subprocess.run([cli, "sweep", str(short), "--runs", "12", "--out", str(tmp_path), "--quiet"], check=True)
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    same(untimed(h.SweepResult(whole.problem, whole.control_period, rows)), untimed(whole))
    agg = merged.aggregate()
    assert agg["runs"] == 12 and agg["divergence_rate"] == 0.0


def test_merge_refuses_doubled_and_missing_shards(short):
    a = h.sweep(short, runs=6, shard=(1, 3))
    with pytest.raises(ValueError, match="appears twice"):
        h.merge([a, a])
    with pytest.raises(ValueError, match="2 of 6 runs present"):
        h.merge([a], runs=6)
    with pytest.raises(ValueError, match="shard"):
        h.sweep(short, runs=6, shard=(4, 3))
