"""Structure, temporal and imaging analyses on real LIGGGHTS output (tests/data/traj)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.analysis.imaging import slice_image
from granxr.analysis.structure import density_profile, packing_fraction, rdf
from granxr.analysis.temporal import kinetic_energy, wall_collisions

DATA = Path(__file__).parent / "data" / "traj"


@pytest.fixture(scope="module")
def packing():
    return granxr.open_trajectory(DATA / "packing" / "dump.packing")


@pytest.fixture(scope="module")
def chute():
    return granxr.open_trajectory(DATA / "chute_wear" / "dump.chute")


def test_packing_reaches_the_deck_volume_fraction(packing):
    """The deck grows radii (fix adapt) to alphatarget = 0.67 in its 0.1 x 0.1 x 0.15 box."""
    phi = packing_fraction(packing)
    assert np.all(np.diff(phi.values[:7]) > 0)  # growing
    assert float(phi[-1]) == pytest.approx(0.67, abs=0.01)
    naive = (4 / 3 * np.pi * packing.radius**3).sum("particle") / (0.1 * 0.1 * 0.15)
    # spheres pressed into the walls stick out a little: the exact cut counts only the inside
    assert np.all(phi.values <= naive.values + 1e-12)
    assert float(naive[-1] - phi[-1]) > 1e-3


def test_plane_sections_average_to_the_volume_fraction(packing):
    """Delesse: the mean solid area fraction of plane sections is the volume fraction."""
    last = packing.isel(frame=-1)
    heights = np.linspace(0.0, 0.15, 61)[1:-1]
    areas = [float(slice_image(last, z, z, resolution=5e-4).mean()) for z in heights]
    profile = density_profile(last, "z", bins=1, quantity="volume_fraction")
    assert np.mean(areas) == pytest.approx(float(profile[0]), rel=0.02)


def test_rdf_of_the_packing_has_a_contact_peak(packing):
    g = rdf(packing.isel(frame=-1), r_max=0.04, bins=40)
    small = 2 * float(packing.radius.isel(frame=-1).min())
    peak = float(g.r[int(g.argmax("r"))])
    assert small * 0.9 < peak < 2 * float(packing.radius.isel(frame=-1).max()) * 1.1
    assert float(g.sel(r=slice(0, 0.75 * small)).max()) == 0.0  # soft grains overlap, not deeply


def test_kinetic_energy_equals_liggghts_ke_atom(chute):
    ke = kinetic_energy(chute)
    np.testing.assert_allclose(
        ke.translational.values, chute.c_ke.sum("particle").values, rtol=2e-5
    )


def test_wall_collisions_on_the_chute_floor(chute):
    walls = wall_collisions(chute)  # box faces: the chute box is "ff ff ff"
    floor = walls.in_contact.sel(wall="zmin")
    direct = ((chute.z - chute.radius) <= float(chute.box_lo[0, 2])).sum("particle")
    np.testing.assert_array_equal(floor.values, direct.values)
    assert int(floor[0]) == 0 and int(floor.max()) > 0  # grains reach the floor late
