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
    """The release CLI (`HEXA_MPC_RELEASE`, else built once here, where cargo builds)."""
    import common

    return common.release_cli()
