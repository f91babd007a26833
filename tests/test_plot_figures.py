"""Plots draw what they are given (Agg backend, no display)."""

from __future__ import annotations

import subprocess
import sys

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from granxr.analysis import plot  # noqa: E402
from granxr.analysis.imaging import slice_image  # noqa: E402
from granxr.analysis.temporal import kinetic_energy, wall_collisions  # noqa: E402
from granxr.testing import cubic_lattice, make_trajectory  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def test_histogram_counts_finite_values_only():
    ds = make_trajectory(n_particles=30, n_frames=3, seed=0, insert_over_time=True)
    ax = plot.histogram(ds.radius, bins=5)
    heights = [p.get_height() for p in ax.patches]
    assert sum(heights) == int(ds.radius.notnull().sum())  # NaN (absent) dropped
    assert ax.get_xlabel() == "particle radius (m)" and ax.get_ylabel() == "count"
    ax = plot.histogram(np.array([1.0, 2.0, np.nan]), bins=2, density=True)
    assert ax.get_ylabel() == "probability density"


def test_time_series_lines_and_axis():
    ds = make_trajectory(n_particles=10, n_frames=5, seed=1)
    ke = kinetic_energy(ds)
    ax = plot.time_series(ke)
    assert [line.get_label() for line in ax.lines] == ["translational", "rotational", "total"]
    np.testing.assert_allclose(ax.lines[2].get_ydata(), ke.total.values)
    np.testing.assert_allclose(ax.lines[0].get_xdata(), ds.time.values)
    ax = plot.time_series(ke.total, x="frame")
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), np.arange(5))
    assert ax.get_ylabel() == "total kinetic energy (J)"
    walls = wall_collisions(ds)
    assert len(plot.time_series(walls.in_contact).lines) == 6
    with pytest.raises(ValueError, match="coordinate"):
        plot.time_series(ke.total, x="timestep2")


def test_snapshot_draws_circles_of_the_particle_radii():
    ds = make_trajectory(n_particles=12, n_frames=2, seed=2)
    frame = ds.isel(frame=1)
    fig, ax = plt.subplots()
    out = plot.snapshot(frame, axis="x", color="vz", ax=ax)
    assert out is ax
    circles = ax.collections[0]
    assert len(circles.get_offsets()) == 12
    # offsets in data units: (y, z) of the particles, drawn far (small x) to near
    order = np.argsort(frame.x.values)
    np.testing.assert_allclose(
        circles.get_offsets(), np.stack([frame.y.values[order], frame.z.values[order]], axis=1)
    )
    np.testing.assert_allclose(circles._widths, frame.radius.values[order])  # half-widths
    np.testing.assert_allclose(circles.get_array(), frame.vz.values[order])
    slab = plot.snapshot(frame, slab=(0.0, 0.005))
    in_slab = int(((frame.z >= 0) & (frame.z <= 0.005)).sum())
    assert len(slab.collections[0].get_offsets()) == in_slab
    with pytest.raises(ValueError, match="one frame"):
        plot.snapshot(ds)


def test_image_extent_in_physical_units():
    img = slice_image(cubic_lattice("sc", cells=2).isel(frame=0), 0.25, 0.25, resolution=0.1)
    ax = plot.image(img)
    np.testing.assert_allclose(ax.images[0].get_extent(), [0, 2, 0, 2], atol=1e-12)
    np.testing.assert_array_equal(ax.images[0].get_array(), img.values.astype(float))
    assert ax.get_xlabel() == "x (m)"
    with pytest.raises(ValueError, match="2-D"):
        plot.image(img.expand_dims(frame=1))


def test_importing_plot_does_not_import_matplotlib():
    code = (
        "import sys, granxr, granxr.analysis.plot, granxr.analysis.imaging;"
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
