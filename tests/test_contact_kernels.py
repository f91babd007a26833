"""Kernels: one specialised stage list per combination; fused numba kernel against numpy."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from granxr.errors import ContactModelError
from granxr.simulation.contact import Hertz, Hooke, collide

BASE = dict(
    radius=1e-3, youngs_modulus=1e8, restitution=0.5, friction=0.3, characteristic_velocity=1.0
)


def contacts(n=5000, seed=1):
    rng = np.random.default_rng(seed)
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return (
        rng.uniform(-5e-6, 2e-5, n),
        normal,
        rng.normal(0, 0.5, (n, 3)),
        rng.normal(0, 50, (n, 3)),
        rng.normal(0, 50, (n, 3)),
        {"xi": rng.normal(0, 1e-6, (n, 3))},
    )


def test_features_only_what_is_used():
    assert Hertz(tangential=None).kernel().features == ("hertz",)
    k = Hertz(rolling="cdt", cohesion="sjkr2", limit_force=True).kernel()
    assert k.features == ("hertz", "limit_force", "sjkr2", "history", "cdt")
    assert len(Hooke(tangential=None).kernel()._vector_stages) == 0
    assert Hooke(tangential=None).kernel().history_keys() == ()


@pytest.mark.parametrize("cls", [Hooke, Hertz])
@pytest.mark.parametrize("limit_force", [False, True])
@pytest.mark.parametrize("wall", [False, True])
def test_numba_kernel_equals_numpy(cls, limit_force, wall):
    pytest.importorskip("numba")
    m = cls(limit_force=limit_force, **BASE)
    args = contacts()
    a = m.kernel(wall=wall)(*args, 1e-6)
    b = m.kernel(wall=wall, backend="numba")(*args, 1e-6)
    assert np.array_equal(a.touching, b.touching)
    for x, y in (
        (a.force, b.force),
        (a.torque_i, b.torque_i),
        (a.torque_j, b.torque_j),
        (a.normal_force, b.normal_force),
        (a.history["xi"], b.history["xi"]),
        (a.rates["xi"], b.rates["xi"]),
    ):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-14 * np.max(np.abs(x)))


def test_numba_collide_matches_numpy():
    pytest.importorskip("numba")
    m = Hertz(**BASE)
    phase = xr.DataArray(np.linspace(0, 0.9, 10), dims="phase")
    a = collide(m, 1.0, angle=0.5, spin=100.0, phase=phase, steps_per_contact=20)
    b = collide(m, 1.0, angle=0.5, spin=100.0, phase=phase, steps_per_contact=20, backend="numba")
    for key in ("restitution", "tangential_restitution", "contact_time", "max_force"):
        np.testing.assert_allclose(b[key], a[key], rtol=1e-12)


def test_numba_backend_scope():
    with pytest.raises(ContactModelError, match="numba backend"):
        Hertz(rolling="epsd", **BASE).kernel(backend="numba")
    with pytest.raises(ContactModelError, match="backend"):
        Hertz(**BASE).kernel(backend="cuda")
    with pytest.raises(ContactModelError, match="backend"):
        collide(Hertz(**BASE), 1.0, backend="cuda")


def test_subset_keeps_per_contact_constants():
    e = np.array([0.3, 0.6, 0.9])
    k = Hooke(
        restitution=e, tangential=None, **{k: v for k, v in BASE.items() if k != "restitution"}
    ).kernel()
    sub = k.subset(np.array([2]))
    assert sub.constants["gamma_n"].shape == (1,)
    assert sub.constants["gamma_n"][0] == k.constants["gamma_n"][2]


def test_contact_imports_stay_light():
    import subprocess
    import sys

    code = (
        "import sys; from granxr.simulation.contact import Hertz, collide; "
        "collide(Hertz(tangential=None), 1.0, steps_per_contact=10); "
        "print(','.join(m for m in ('numba', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
