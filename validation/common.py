"""Shared helpers: find the CLI, call it, compare arrays with stated tolerances."""
import functools
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def target_dir():
    """Where cargo builds: `target/` in the repository unless CARGO_TARGET_DIR or a
    cargo config says otherwise, so it is asked, never assumed."""
    out = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )
    return Path(json.loads(out.stdout)["target_directory"])


@functools.lru_cache(maxsize=None)
def release_cli():
    """The release CLI, for timing: `HEXA_MPC_RELEASE`, else built here (`cargo build
    --release`)."""
    exe = os.environ.get("HEXA_MPC_RELEASE")
    if not exe:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "hexa-mpc"], cwd=ROOT, check=True)
        exe = str(target_dir() / "release" / "hexa-mpc")
    return exe


@functools.lru_cache(maxsize=None)
def cli():
    """The CLI the checks compare with: `HEXA_MPC`, else the dev profile's build (the
    profile `cargo test` builds with: optimised, debug assertions on), built here if it
    is not yet."""
    exe = os.environ.get("HEXA_MPC")
    if not exe:
        # Every binary of the workspace: features unify as in `cargo test --workspace`,
        # whose build this reuses.
        subprocess.run(["cargo", "build", "-q", "--workspace", "--bins"], cwd=ROOT, check=True)
        exe = str(target_dir() / "debug" / "hexa-mpc")
    if not Path(exe).exists():
        sys.exit(f"validation: {exe} not found (build it with `cargo build -p hexa-mpc`, or set HEXA_MPC)")
    return exe


def vec(v):
    return ",".join(repr(float(a)) for a in v)


def call_json(args):
    out = subprocess.run([cli(), *args], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"validation: hexa-mpc {' '.join(args)} failed: {out.stderr.strip()}")
    return json.loads(out.stdout)


class Checker:
    """Counts comparisons and failures; entry-wise |a - b| <= max(abs_tol, rel_tol * max(|a|, |b|))."""

    def __init__(self, name, rel_tol, abs_tol, abs_note=None):
        self.name, self.rel, self.abs = name, rel_tol, abs_tol
        self.abs_note = abs_note or f"{abs_tol:g} absolute"
        self.compared = 0
        self.failures = []
        self.worst = 0.0

    def compare(self, label, ours, theirs):
        import numpy as np
        a = np.asarray(ours, dtype=float)
        b = np.asarray(theirs, dtype=float)
        if a.shape != b.shape:
            self.failures.append(f"{label}: shape {a.shape} vs {b.shape}")
            return
        tol = np.maximum(self.abs, self.rel * np.maximum(abs(a), abs(b)))
        err = abs(a - b)
        self.compared += a.size
        scale = np.maximum(abs(b), self.abs / self.rel)
        self.worst = max(self.worst, float((err / scale).max()))
        bad = np.argwhere(err > tol)
        for idx in bad[:3]:
            i = tuple(int(k) for k in idx)
            self.failures.append(f"{label}{list(i)}: hexa-mpc {a[i]!r} vs reference {b[i]!r}")

    def finish(self):
        status = "ok" if not self.failures else "FAILED"
        print(f"{self.name}: {self.compared} entries compared, worst relative error {self.worst:.2e} "
              f"(tolerance {self.rel:g} relative, {self.abs_note}): {status}")
        for f in self.failures[:20]:
            print("  " + f)
        return not self.failures
