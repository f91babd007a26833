"""Per-frame analyses stay lazy on dask and give the numpy answers, also on a LocalCluster."""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

from granxr.analysis import mixing, structure, temporal
from granxr.regions import Box, Plane
from granxr.testing import make_trajectory


class _RaiseOnCompute:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed something that should have stayed lazy")


def raise_if_dask_computes():
    return dask.config.set(scheduler=_RaiseOnCompute())


def _traj():
    return make_trajectory(
        n_particles=80, n_frames=6, seed=5, boundary="pp pp ff", insert_over_time=True
    )


CASES = {
    "msd": lambda ds: temporal.msd(ds),
    "msd_minimum_image": lambda ds: temporal.msd(ds, method="minimum_image"),
    "kinetic_energy": lambda ds: temporal.kinetic_energy(ds),
    "granular_temperature": lambda ds: temporal.granular_temperature(ds, weights="mass"),
    "flow_rate": lambda ds: temporal.flow_rate(ds, Plane([0, 0, 0.005], "z")),
    "series": lambda ds: temporal.series(ds, "z", "median"),
    "series_callable": lambda ds: temporal.series(ds, "z", np.max),
    "wall_collisions": lambda ds: temporal.wall_collisions(ds),
    "rdf": lambda ds: structure.rdf(ds, r_max=0.003, bins=6),
    "packing_fraction": lambda ds: structure.packing_fraction(ds, Box([0, 0, 0], [5e-3] * 3)),
    "center_of_mass": lambda ds: structure.center_of_mass(ds),
    "radius_of_gyration": lambda ds: structure.radius_of_gyration(ds),
    "density_profile": lambda ds: structure.density_profile(ds, "z", bins=4, range=(0, 0.01)),
    "angle_of_repose": lambda ds: structure.angle_of_repose(ds, bins=5),
    "segregation_intensity": lambda ds: mixing.segregation_intensity(
        ds, bins=2, range=[(0, 0.01)] * 3
    ),
    "lacey_index": lambda ds: mixing.lacey_index(ds, bins=2, range=[(0, 0.01)] * 3),
    "scale_of_segregation": lambda ds: mixing.scale_of_segregation(
        ds, bins=4, range=[(0, 0.01)] * 3
    ),
}


def _as_dataset(obj):
    return obj if isinstance(obj, xr.Dataset) else obj.to_dataset(name="result")


@pytest.mark.parametrize("name", sorted(CASES))
def test_lazy_and_equal_to_numpy(name):
    ds = _traj()
    eager = _as_dataset(CASES[name](ds))
    with raise_if_dask_computes():
        lazy = _as_dataset(CASES[name](ds.chunk({"frame": 2})))
    for var in eager.data_vars:
        assert lazy[var].chunks is not None, var
    xr.testing.assert_allclose(lazy.compute(), eager)


def test_on_a_local_cluster():
    distributed = pytest.importorskip("distributed")
    ds = _traj().chunk({"frame": 3})
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        distributed.Client(cluster),
    ):
        ke = temporal.kinetic_energy(ds).compute()
        g = structure.rdf(ds, r_max=0.003, bins=6).compute()
        phi = structure.packing_fraction(ds).compute()
    local = _traj()
    xr.testing.assert_allclose(ke, temporal.kinetic_energy(local))
    xr.testing.assert_allclose(g, structure.rdf(local, r_max=0.003, bins=6))
    xr.testing.assert_allclose(phi, structure.packing_fraction(local))
