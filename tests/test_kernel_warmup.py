"""compile_kernels (``granxr compile-kernels``): each numba contact kernel gets the one
specialisation the real calls use, a new process loads it from numba's cache, results equal
numpy; the C pair search kernels are reported loaded (nothing to compile)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from granxr import cli
from granxr.analysis import _cells
from granxr.analysis.geometry import SimulationBox
from granxr.analysis.neighbors import find_pairs

pytestmark = pytest.mark.skipif(not _cells.numba_available(), reason="numba is not installed")

OUTCOMES = {"compiled", "loaded", "in memory"}


def read_only(a):
    a = np.array(a)
    a.flags.writeable = False
    return a


@pytest.mark.parametrize("seed", range(3))
def test_search_kernels_are_reported_and_real_searches_equal_numpy(seed):
    # the pair search is C (compiled at install): compile-kernels only reports it loaded
    done = _cells.compile_kernels()
    assert set(done) == {"bin_points", "pair_scan", "gather"}
    assert set(done.values()) == {"loaded" if _cells.c_available() else "not built"}
    if not _cells.c_available():
        return
    rng = np.random.default_rng(seed)
    box = SimulationBox.from_lohi([0, 0, 0], [4, 3, 5], [0.3, -0.2, 0.1], "pp ff pp")
    # read-only inputs (a frozen box, a read-only view) work as writeable ones
    box = SimulationBox(read_only(box.origin), read_only(box.vectors), box.periodic)
    points = read_only(box.to_cartesian(rng.random((500, 3))))
    radii = read_only(rng.uniform(0.1, 0.3, 500))
    for kwargs in ({}, {"radii": radii}, {"sort": False}):
        got = find_pairs(points, box, 0.6, backend="c", return_vectors=True, **kwargs)
        ref = find_pairs(points, box, 0.6, backend="numpy", return_vectors=True, **kwargs)
        if kwargs.get("sort") is False:  # the same pairs, each in its kernel's order
            got, ref = ([a[np.lexsort((r[1], r[0]))] for a in r] for r in (got, ref))
        for a, b in zip(got, ref, strict=True):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("wall", [False, True])
def test_contact_kernels_cover_every_combination_the_models_use(wall):
    from granxr.simulation.contact import Hertz, Hooke, _numba_kernels

    done = _numba_kernels.compile_kernels()
    assert len(done) == 16 and set(done.values()) <= OUTCOMES
    assert "hertz+limit_force+wall+damping" in done and "hooke" in done
    rng = np.random.default_rng(int(wall))
    n = 200
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    args = [
        read_only(rng.uniform(-5e-6, 2e-5, n)),
        read_only(normal),
        rng.normal(0, 0.5, (n, 3)),
        rng.normal(0, 50, (n, 3)),
        rng.normal(0, 50, (n, 3)),
        {"xi": read_only(rng.normal(0, 1e-6, (n, 3)))},
    ]
    base = dict(radius=1e-3, youngs_modulus=1e8, friction=0.3, characteristic_velocity=1.0)
    restitution = read_only(rng.uniform(0.3, 0.9, n))  # one value per contact
    for cls in (Hooke, Hertz):
        for limit_force in (False, True):
            for damping in (False, True):
                law = _numba_kernels.HOOKE if cls is Hooke else _numba_kernels.HERTZ
                dispatcher = _numba_kernels.compiled(law, limit_force, wall, damping)
                assert len(dispatcher.signatures) == 1
                m = cls(
                    limit_force=limit_force,
                    tangential_damping=damping,
                    restitution=restitution,
                    **base,
                )
                a = m.kernel(wall=wall)(*args, 1e-6)
                b = m.kernel(wall=wall, backend="numba")(*args, 1e-6)
                assert len(dispatcher.signatures) == 1
                assert np.array_equal(a.touching, b.touching)
                for x, y in (
                    (a.force, b.force),
                    (a.torque_i, b.torque_i),
                    (a.torque_j, b.torque_j),
                    (a.normal_force, b.normal_force),
                    (a.history["xi"], b.history["xi"]),
                ):
                    np.testing.assert_allclose(y, x, rtol=0, atol=1e-14 * np.max(np.abs(x)))


def test_a_new_process_loads_every_kernel_from_the_cache():
    from granxr.simulation.contact import _numba_kernels

    _numba_kernels.compile_kernels()
    out = subprocess.run(
        [sys.executable, "-m", "granxr", "compile-kernels"],
        capture_output=True,
        text=True,
        check=True,
    )
    lines = out.stdout.splitlines()
    assert [line.split(" in ")[0] for line in lines] == [
        "pair search: 3 kernels (3 loaded)"
        if _cells.c_available()
        else "pair search: 3 kernels (3 not built)",
        "contact models: 16 kernels (16 loaded)",
    ]


def test_compile_kernels_without_numba_is_an_error(monkeypatch, capsys):
    monkeypatch.setattr(_cells, "numba_available", lambda: False)
    assert cli.main(["compile-kernels"]) == 1
    assert "numba is not installed" in capsys.readouterr().err
