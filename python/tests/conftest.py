"""Shared fixtures: the repository root, the CLI the bindings are compared with, and the
validation folder's independent CasADi model."""
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "validation"))


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def cli():
    """The CLI the bindings are compared with (`HEXA_MPC`, else the dev profile's build,
    made once here where cargo builds: the same code as the package's)."""
    import common

    return common.cli()
