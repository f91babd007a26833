"""concat / concat_pair: PyGran + and += semantics, id-clash rule, frames, laziness."""

from __future__ import annotations

import dask
import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.analysis.concat import concat, concat_pair
from granxr.errors import ConcatError
from granxr.testing import INT_FILL, make_trajectory


class RaiseIfComputes:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed although the result should stay lazy")


def test_plus_keeps_common_variables_and_offsets_clashing_ids():
    a = make_trajectory(n_particles=4, n_frames=2, seed=0)
    b = make_trajectory(n_particles=3, n_frames=2, seed=1, columns=("x", "y", "z", "radius", "vx"))
    out = granxr.concat([a, b])
    per_particle = {n for n in out.data_vars if "particle" in out[n].dims}
    assert per_particle == {"x", "y", "z", "radius", "vx"}
    assert out.particle.values.tolist() == [1, 2, 3, 4, 5, 6, 7]
    assert out.original_id.values.tolist() == [1, 2, 3, 4, 1, 2, 3]
    assert out.source.values.tolist() == [0, 0, 0, 0, 1, 1, 1]
    assert np.array_equal(out.x.sel(particle=[5, 6, 7]).values, b.x.values)
    assert out.natoms.values.tolist() == [7, 7]


def test_no_clash_keeps_ids():
    a = make_trajectory(n_particles=3, n_frames=1, seed=0)
    b = make_trajectory(n_particles=2, n_frames=1, seed=1).assign_coords(particle=[10, 11])
    assert concat([a, b]).particle.values.tolist() == [1, 2, 3, 10, 11]
    assert concat([a, b], ids="error").particle.values.tolist() == [1, 2, 3, 10, 11]
    with pytest.raises(ConcatError, match="repeats particle ids"):
        concat([a, a], ids="error")


def test_plus_equal_refuses_missing_variables_and_drops_extras():
    full = make_trajectory(n_particles=3, n_frames=1, seed=0)
    few = make_trajectory(n_particles=3, n_frames=1, seed=1, columns=("x", "y", "z"))
    with pytest.raises(ConcatError, match="lacks variables"):
        concat_pair(full, few, mode="+=")
    out = concat_pair(few, full, mode="+=")
    assert {n for n in out.data_vars if "particle" in out[n].dims} == {"x", "y", "z"}
    assert out.sizes["particle"] == 6


def test_integer_fill_and_attrs_survive():
    a = make_trajectory(n_particles=4, n_frames=3, seed=0, insert_over_time=True)
    b = make_trajectory(n_particles=2, n_frames=3, seed=1)
    out = a.gran.concat(b)
    assert out.type.dtype == a.type.dtype
    assert out.type.encoding.get("_FillValue") == INT_FILL
    assert out.x.attrs == a.x.attrs
    assert out.type.values[0, 3] == INT_FILL


def test_frames_must_match():
    a = make_trajectory(n_particles=2, n_frames=2, seed=0)
    with pytest.raises(ConcatError, match="frames"):
        concat([a, make_trajectory(n_particles=2, n_frames=3, seed=0)])
    shifted = make_trajectory(n_particles=2, n_frames=2, seed=0, steps_per_frame=7)
    with pytest.raises(ConcatError, match="timesteps"):
        concat([a, shifted])
    with pytest.raises(ConcatError, match="particles Dataset"):
        concat([a, a.x])
    with pytest.raises(ConcatError, match="at least one"):
        concat([])


def test_box_is_the_union():
    a = make_trajectory(n_particles=2, n_frames=1, seed=0, box=(0, 1, 0, 1, 0, 1))
    b = make_trajectory(n_particles=2, n_frames=1, seed=1, box=(-1, 0.5, 0, 2, 0, 1))
    out = concat([a, b])
    assert out.box_lo.values.tolist() == [[-1, 0, 0]]
    assert out.box_hi.values.tolist() == [[1, 2, 1]]
    t1 = make_trajectory(n_particles=2, n_frames=1, seed=0, tilt=(0.1, 0, 0))
    t2 = make_trajectory(n_particles=2, n_frames=1, seed=0, tilt=(0.2, 0, 0))
    with pytest.raises(ConcatError, match="triclinic"):
        concat([t1, t2])


def test_different_boundaries_warn():
    a = make_trajectory(n_particles=2, n_frames=1, seed=0, boundary="pp pp ff")
    b = make_trajectory(n_particles=2, n_frames=1, seed=1)
    with pytest.warns(UserWarning, match="boundaries"):
        out = concat([a, b])
    assert out.attrs["boundary"] == "pp pp ff"


def test_many_inputs_and_laziness():
    parts = [
        make_trajectory(n_particles=3, n_frames=2, seed=s).chunk({"frame": 1}) for s in range(3)
    ]
    with dask.config.set(scheduler=RaiseIfComputes()):
        out = concat(parts)
        assert out.x.chunks is not None
    assert out.particle.values.tolist() == list(range(1, 10))
    assert out.source.values.tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    eager = concat([p.compute() for p in parts])
    xr.testing.assert_identical(out.compute(), eager)
