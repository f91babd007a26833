"""Mixing measures on a fully segregated and a random binary mixture (known limits)."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from granxr.analysis.mixing import lacey_index, scale_of_segregation, segregation_intensity
from granxr.testing import cubic_lattice

RANGE = [(0.0, 1.0)] * 3


def mixture(kind, n=20000, p=0.3, seed=0, frames=2):
    """Uniform points in the unit cube; types random (``p`` of type 1) or split at x = 0.5."""
    rng = np.random.default_rng(seed)
    pos = rng.random((frames, n, 3))
    if kind == "random":
        types = np.where(rng.random((frames, n)) < p, 1, 2)
    else:
        types = np.where(pos[..., 0] < 0.5, 1, 2)
    dims = ("frame", "particle")
    ds = xr.Dataset({a: (dims, pos[..., k]) for k, a in enumerate("xyz")})
    ds["type"] = (dims, types.astype(np.int32))
    ds["radius"] = (dims, np.where(types == 1, 0.002, 0.004))
    return ds


def test_fully_segregated_limits():
    ds = mixture("segregated")
    for by in ("number", "volume"):
        np.testing.assert_allclose(segregation_intensity(ds, bins=4, range=RANGE, by=by), 1.0)
        np.testing.assert_allclose(lacey_index(ds, bins=4, range=RANGE, by=by), 0.0, atol=1e-12)


def test_random_mixture_limits():
    ds = mixture("random", frames=10)
    bins = 5
    n_per_cell = 20000 / bins**3
    intensity = segregation_intensity(ds, bins=bins, range=RANGE)
    # binomial sampling: sigma^2 = p (1 - p) / n, so I = 1/n on average over realisations;
    # one frame (125 cells) scatters by 0.16 (measured over 40 frames), the mean of 10 frames
    # by 0.05: the tolerance 0.25 is 5 sigma
    assert float((intensity * n_per_cell).mean()) == pytest.approx(1.0, abs=0.25)
    np.testing.assert_allclose(lacey_index(ds, bins=bins, range=RANGE), 1.0, atol=0.05)


def test_partial_mixing_is_between_the_limits():
    seg, rnd = mixture("segregated", seed=1), mixture("random", seed=1, p=0.5)
    half = seg.copy()
    mixed = np.random.default_rng(2).random(seg.sizes["particle"]) < 0.5
    half["type"] = seg.type.where(~xr.DataArray(mixed, dims="particle"), rnd.type)
    m = float(lacey_index(half, bins=4, range=RANGE)[0])
    i = float(segregation_intensity(half, bins=4, range=RANGE)[0])
    assert 0.2 < m < 0.9 and 0.1 < i < 0.8


def test_lattice_mixture_by_volume_counts_sphere_volumes():
    ds = cubic_lattice("sc", cells=4, spacing=0.25, boundary="ff ff ff")
    ds["type"] = xr.where(ds.x < 0.5, 1, 2)
    ds["radius"] = xr.where(ds.type == 1, 0.1, 0.05)
    # one cell over the two middle layers has no variance; one cell per layer is segregated
    cut = [(0.25, 0.75), (0, 1), (0, 1)]
    np.testing.assert_allclose(segregation_intensity(ds, bins=(1, 1, 1), range=cut), 0.0)
    by_volume = lacey_index(ds, bins=(2, 1, 1), range=cut, by="volume")
    np.testing.assert_allclose(by_volume, 0.0, atol=1e-12)


def test_min_count_drops_sparse_cells_and_single_component_is_nan():
    ds = mixture("random", n=200, frames=1)
    dense = segregation_intensity(ds, bins=10, range=RANGE, min_count=5)
    assert np.isnan(dense[0])  # no cell holds 5 of 200 particles spread over 1000 cells
    one = ds.assign(type=xr.ones_like(ds.type))
    assert np.isnan(segregation_intensity(one, bins=2, range=RANGE)[0])
    with pytest.raises(ValueError, match="by"):
        lacey_index(ds, bins=2, range=RANGE, by="colour")


def test_scale_of_segregation_limits():
    seg = scale_of_segregation(mixture("segregated"), bins=10, range=RANGE)
    rnd = scale_of_segregation(mixture("random"), bins=10, range=RANGE)
    cell = 0.1
    # random: concentrations of neighbouring cells are uncorrelated
    assert np.all(np.abs(rnd.correlation.isel(r=slice(0, 3))) < 0.1)
    assert np.all(rnd.scale < 0.6 * cell)
    # two halves: strongly correlated over distances comparable with the half width
    assert np.all(seg.correlation.isel(r=0) > 0.8)
    assert np.all(seg.scale > 2.5 * cell)
    assert seg.correlation.dims == ("frame", "r") and seg.scale.attrs["units"] == "m"


def test_scale_of_segregation_of_stripes_grows_with_stripe_width():
    scales = []
    for width in (0.1, 0.25, 0.5):
        ds = mixture("random", seed=3, frames=1)
        ds["type"] = xr.where((ds.x // width) % 2 == 0, 1, 2)
        scales.append(float(scale_of_segregation(ds, bins=20, range=RANGE).scale[0]))
    assert scales[0] < scales[1] < scales[2]


def test_scale_of_segregation_of_thin_stripes_is_half_their_width():
    """Stripes of width w: R(r) is a triangle wave along x; averaged over directions it is
    1 - r/w up to its first zero at r = w, so the scale is w/2."""
    width = 0.1
    ds = mixture("random", seed=3, frames=1, n=40000)
    ds["type"] = xr.where((ds.x // width) % 2 == 0, 1, 2)
    out = scale_of_segregation(ds, bins=40, range=RANGE)
    assert float(out.scale[0]) == pytest.approx(width / 2, rel=0.1)
    r = out.r.values
    expected = 1 - r / width
    near = r < 0.6 * width
    np.testing.assert_allclose(out.correlation[0].values[near], expected[near], atol=0.08)
