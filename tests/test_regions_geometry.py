"""Regions: containment and volumes against known answers; combination; laziness."""

from __future__ import annotations

import dask
import numpy as np
import pytest

import granxr
from granxr.regions import Box, Cylinder, Plane, Slab, Sphere
from granxr.testing import make_trajectory


class RaiseIfComputes:
    def __call__(self, dsk, keys, **kwargs):
        raise AssertionError("dask computed although the result should stay lazy")


def monte_carlo_volume(region, lo, hi, n=400_000, seed=0):
    pts = np.random.default_rng(seed).uniform(lo, hi, (n, 3))
    return region.contains_points(pts).mean() * np.prod(np.subtract(hi, lo))


def assert_monte_carlo_volume(region, lo, hi, expected):
    """The Monte Carlo volume agrees within 5 binomial sigma (fails for < 1e-6 of the seeds);
    ``lo``/``hi`` hug the region so that 5 sigma stays below 3 % of the volume."""
    box = np.prod(np.subtract(hi, lo))
    p = expected / box
    sigma = box * np.sqrt(p * (1 - p) / 400_000)
    assert 5 * sigma < 0.03 * expected
    assert monte_carlo_volume(region, lo, hi) == pytest.approx(expected, abs=5 * sigma)


@pytest.mark.parametrize(
    "region, expected, lo, hi",
    [
        (Box([0, 0, 0], [1, 2, 3]), 6.0, [-0.5] * 3, [1.5, 2.5, 3.5]),
        (
            Sphere([0.1, -0.2, 0.3], 0.7),
            4 / 3 * np.pi * 0.7**3,
            [-0.9, -1.2, -0.7],
            [1.1, 0.8, 1.3],
        ),
        (
            Cylinder([0, 0, 0], 0.5, "x", 2.0),
            np.pi * 0.25 * 2.0,
            [-1.5, -0.8, -0.8],
            [1.5, 0.8, 0.8],
        ),
        (
            Cylinder([0.2, 0.1, 0], 0.4, [1, 1, 1], 1.0),
            np.pi * 0.16,
            [-0.7, -0.8, -0.9],
            [1.1, 1.0, 0.9],
        ),
    ],
)
def test_exact_volume_and_monte_carlo_containment(region, expected, lo, hi):
    assert region.volume == pytest.approx(expected, rel=1e-12)
    assert_monte_carlo_volume(region, lo, hi, expected)


def test_combinations_follow_set_algebra():
    a = Sphere([0, 0, 0], 1.0)
    b = Box([0, -2, -2], [2, 2, 2])
    lo, hi = [-2, -2, -2], [2, 2, 2]
    half_ball = 2 / 3 * np.pi
    assert_monte_carlo_volume(a & b, [-0.2, -1.2, -1.2], [1.2, 1.2, 1.2], half_ball)
    assert_monte_carlo_volume(a | b, lo, hi, 32 + half_ball)
    assert_monte_carlo_volume(b & ~a, lo, hi, 32 - half_ball)
    with pytest.raises(TypeError, match="closed-form"):
        _ = (a & b).volume
    with pytest.raises(TypeError):
        _ = a & "not a region"


def test_boundaries_are_inside():
    assert Box([0, 0, 0], [1, 1, 1]).contains_points([[1, 1, 1], [0, 0, 0]]).all()
    assert Sphere([0, 0, 0], 1).contains_points([[0, 1, 0]]).all()
    assert Slab("y", 0, 1).contains_points([[9, 1, 9], [9, 0, 9]]).all()
    assert Plane([0, 0, 0], "x").contains_points([[0, 5, 5]]).all()
    assert not Plane([0, 0, 0], "x").contains_points([[-1e-12, 5, 5]]).any()


def test_slab_and_plane_with_oblique_normals():
    s = Slab([1, 1, 0], 0.0, np.sqrt(2))
    assert s.contains_points([[0.5, 0.5, 7], [1, 1, 0]]).tolist() == [True, True]
    assert s.contains_points([[1.1, 1, 0]]).tolist() == [False]
    p = Plane([1, 1, 1], [0, 0, -2])
    assert p.contains_points([[0, 0, 0.9], [0, 0, 1.1]]).tolist() == [True, False]
    assert p.signed_distance([[0, 0, 0]]).tolist() == [1.0]


def test_cylinder_from_bounds_like_liggghts():
    c = Cylinder.from_bounds("y", (0.5, 0.5), 0.25, 0.0, 2.0)  # x=0.5, z=0.5 axis along y
    assert c.contains_points([[0.5, 1.9, 0.7], [0.5, 2.1, 0.5], [0.8, 1, 0.5]]).tolist() == [
        True,
        False,
        False,
    ]
    assert c.volume == pytest.approx(np.pi * 0.0625 * 2)
    with pytest.raises(ValueError, match="finite"):
        Cylinder.from_bounds("z", (0, 0), 1.0, 0.0, np.inf)


def test_bad_parameters():
    with pytest.raises(ValueError, match="lo <= hi"):
        Box([0, 0, 0], [1, -1, 1])
    with pytest.raises(ValueError, match="radius"):
        Sphere([0, 0, 0], -1)
    with pytest.raises(ValueError, match="axis"):
        Slab("w", 0, 1)
    with pytest.raises(ValueError, match="non-zero"):
        Plane([0, 0, 0], [0, 0, 0])


def test_contains_on_dataset_excludes_absent_particles_even_for_complements():
    ds = make_trajectory(n_particles=60, n_frames=3, seed=1, insert_over_time=True)
    inside = Sphere([0.005] * 3, 0.003).contains(ds)
    outside = (~Sphere([0.005] * 3, 0.003)).contains(ds)
    present = ds.x.notnull()
    assert inside.dims == ("frame", "particle") and inside.dtype == bool
    assert bool(((inside | outside) == present).all())
    assert not bool((inside & outside).any())
    pts = np.stack([ds[c].values for c in "xyz"], axis=-1)
    assert np.array_equal(inside.values, Sphere([0.005] * 3, 0.003).contains_points(pts))


def test_contains_is_lazy_on_dask():
    ds = make_trajectory(n_particles=50, n_frames=4, seed=1).chunk({"frame": 2})
    region = (Box([0, 0, 0], [0.005, 0.01, 0.01]) | Cylinder([0, 0, 0], 0.004)) & ~Slab(
        "z", 0, 1e-3
    )
    with dask.config.set(scheduler=RaiseIfComputes()):
        mask = region.contains(ds)
        assert mask.chunks is not None
    assert mask.compute().dtype == bool


def test_public_module():
    assert granxr.regions.Box is Box
    assert "Box" in repr(Box([0, 0, 0], [1, 1, 1]) & ~Sphere([0, 0, 0], 1))
