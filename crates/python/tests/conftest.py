"""Fixtures: a small Two-Room dataset and two 2-step runs (Fast-LeWM and LeWM), made by the
project's own CLI (``target/release/fastlewm``, built by ``cargo build --release``; the
``FASTLEWM_BIN`` environment variable names another binary)."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]


def fastlewm_bin() -> str:
    b = os.environ.get("FASTLEWM_BIN") or str(ROOT / "target" / "release" / "fastlewm")
    if not os.path.exists(b):
        pytest.fail(f"{b}: the fastlewm binary is missing; build it with `cargo build --release`")
    return b


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([fastlewm_bin(), *args], check=True, capture_output=True, text=True)


@pytest.fixture(scope="session")
def workdir(tmp_path_factory) -> pathlib.Path:
    return tmp_path_factory.mktemp("fastlewm")


@pytest.fixture(scope="session")
def dataset_dir(workdir) -> pathlib.Path:
    out = workdir / "two-room"
    cli("collect", "--env", "two-room", "--episodes", "20", "--image-size", "64", "--seed", "0", "--out", str(out))
    return out


def _train(workdir, dataset_dir, model: str) -> pathlib.Path:
    out = workdir / f"run-{model}"
    cli("train", "--data", str(dataset_dir), "--model", model, "--preset", "tiny", "--steps", "2", "--batch-size", "8", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def run_dir(workdir, dataset_dir) -> pathlib.Path:
    return _train(workdir, dataset_dir, "fast-lewm")


@pytest.fixture(scope="session")
def lewm_run_dir(workdir, dataset_dir) -> pathlib.Path:
    return _train(workdir, dataset_dir, "lewm")


def need(module: str):
    """Imports an optional package: skipped where it is not installed, but a failure under
    CI (``CI=true``, set by .ci/run, which installs it), so a missing tool never passes."""
    if os.environ.get("CI") == "true":
        return __import__(module)
    return pytest.importorskip(module)


@pytest.fixture(scope="session")
def imported_lewm_run(workdir, lewm_run_dir, dataset_dir) -> pathlib.Path:
    """The LeWM run exported to LeWM's own checkpoint format (weights.pt) and imported back:
    a run as `import-lewm` makes them from LeWM's released checkpoints."""
    exported, out = workdir / "lewm-export", workdir / "run-imported-lewm"
    cli("export-lewm", str(lewm_run_dir), "--out", str(exported))
    cli("import-lewm", "--weights", str(exported / "weights.pt"), "--config", str(exported / "config.json"),
        "--data", str(dataset_dir), "--out", str(out))
    return out
