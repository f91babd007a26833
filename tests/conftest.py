"""Shared test fixtures and markers.

Tests that need LIGGGHTS are marked ``liggghts``. They skip only when the
binary is missing *and* the ``CI`` environment variable is unset; in CI a
missing binary is a failure.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import settings

DATA = Path(__file__).parent / "data"

# Hypothesis runs the same examples on every run (no random search, no example database), with
# no per-example deadline (no timing assertions) and a bounded number of examples; a test's own
# @settings (max_examples) inherit the rest. HYPOTHESIS_PROFILE=explore searches at random.
settings.register_profile(
    "granxr", derandomize=True, database=None, deadline=None, max_examples=100
)
settings.register_profile("explore", deadline=None, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "granxr"))


def liggghts_available() -> bool:
    return shutil.which("liggghts") is not None


def pytest_collection_modifyitems(config, items):
    if liggghts_available():
        return
    if os.environ.get("CI"):
        # in CI the binary must be there: let the tests run and fail loudly
        return
    skip = pytest.mark.skip(reason="LIGGGHTS is not installed (and CI is unset)")
    for item in items:
        if "liggghts" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def data_dir() -> Path:
    """Folder of the small real LIGGGHTS files kept with the tests."""
    return DATA


@pytest.fixture(scope="session")
def slurm_cluster(tmp_path_factory):
    """A one-node SLURM cluster (munged, slurmctld, slurmd; 2 CPUs) for the session, its
    ``SLURM_CONF`` in the environment; stopped after the session. Skips only when SLURM
    cannot be started and ``CI`` is unset (``tests/slurm_cluster.py``)."""
    from slurm_cluster import ClusterUnavailable, start_cluster

    try:
        cluster = start_cluster(tmp_path_factory.mktemp("slurm"))
    except ClusterUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"SLURM is required in CI: {exc}")
        pytest.skip(f"SLURM cannot be started here: {exc}")
    previous = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(cluster.conf)
    try:
        yield cluster
    finally:
        if previous is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = previous
        cluster.stop()
