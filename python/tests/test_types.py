"""The package's types: its Python half checks under `mypy --strict`, and the stubs of the
native module (`_core.pyi`) agree with what the module exports (`stubtest`)."""

import subprocess
import sys

import hexa_mpc as h


def test_the_package_checks_under_mypy_strict(root):
    r = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--cache-dir", "/dev/null", "hexa_mpc"],
        cwd=root / "python", capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_native_stubs_match_the_module(tmp_path):
    # From another directory, so that the installed package (with its compiled module)
    # is the one checked, not the sources.
    r = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "hexa_mpc._core"], cwd=tmp_path, capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_names_come_from_the_library():
    assert h.STATE_NAMES == ("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
    assert h.THRUST_NAMES == tuple(f"T{i}" for i in range(1, 7))


def test_a_sweep_is_a_dataframe(root):
    import pytest

    pd = pytest.importorskip("pandas")
    s = h.sweep(h.Problem.load(root / "problems" / "figure8.toml").with_duration(1.0), runs=3)
    df = s.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == 3
    assert list(df.columns) == s.rows[0].split(",")
