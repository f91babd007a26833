"""Contacts from dumped positions against LIGGGHTS' own pair list and contact/atom count."""

from __future__ import annotations

import numpy as np
import pytest

import granxr


@pytest.fixture
def real(data_dir):
    path = data_dir / "neighbors"
    return (
        granxr.open_trajectory(path / "dump.newModels"),
        granxr.open_contacts(path / "pairs.local", progress=False),
    )


def test_pairs_equal_liggghts_pair_gran_local(real):
    particles, pairs = real
    frame = particles.frame[particles.timestep == 5000].item()
    mine = particles.isel(frame=[frame]).gran.contacts(progress=False)
    ref = pairs.isel(contact=np.flatnonzero(pairs.timestep.values == 5000))
    key = list(zip(mine.i.values.tolist(), mine.j.values.tolist(), strict=True))
    ref_key = list(
        zip(ref.i.values.astype(int).tolist(), ref.j.values.astype(int).tolist(), strict=True)
    )
    assert len(key) == 159 and sorted(key) == sorted(ref_key)
    order = np.argsort([ref_key.index(k) for k in key])
    # positions are dumped with 6 digits: overlaps agree to ~1e-7 m (they are ~1e-4 m)
    assert np.allclose(mine.overlap.values[order], ref.overlap.values, atol=5e-7)
    assert np.allclose(mine.normal.values[order], ref.normal.values, atol=1e-3)


def test_coordination_equals_liggghts_contact_atom(real):
    particles, _ = real
    z = particles.gran.coordination()
    assert np.array_equal(z.values, particles["c_cn"].values)
    assert particles["c_cn"].sum() > 5000  # a settled bed, not a trivial check


def test_same_on_dask_chunks(real):
    particles, _ = real
    lazy = particles.chunk({"frame": 1})
    z = lazy.gran.coordination()
    assert z.chunks is not None
    assert np.array_equal(z.values, particles["c_cn"].values)
