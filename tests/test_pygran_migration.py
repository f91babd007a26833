"""Every row of the main table of docs/coming-from-pygran.md, run (issue 18, item 9).

The granxr call of each row runs on real LIGGGHTS output kept in tests/data (the chute_wear dump:
7 frames, 64 to 853 spheres of two radii in a closed box, and the periodic bed for the empty
first frame). PyGran 1.4's call runs against the installed ``pygran`` where it works, on the
same bytes (a copy named ``*.dump``, the only names PyGran reads); the test asserts that the
numbers agree (tolerances stated), or the difference the table's notes state. Where PyGran's
call fails, the test asserts it raises, and that the notes quote the error. A last test checks
that every row of the table has its test here, and no test a row that is gone.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import io
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.regions import Box

PAGE = Path(__file__).parent.parent / "docs" / "coming-from-pygran.md"

# PyGran leaves its dump files open when its objects are garbage collected
pytestmark = [
    pytest.mark.filterwarnings("ignore::ResourceWarning"),
    pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning"),
]

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    pygran = pytest.importorskip("pygran")
    from pygran import analysis, params
    from pygran import simulation as pgsim
    from pygran_analysis import dynamics, equilibrium, imaging

ROWS: dict[str, str] = {}  # PyGran cell of the table -> the test that runs the row


def row(cell: str):
    """Register the test of the table row whose PyGran cell is ``cell``."""

    def register(test):
        assert cell not in ROWS, cell
        ROWS[cell] = test.__name__
        return test

    return register


def _table() -> dict[str, str]:
    """PyGran cell -> notes cell of the main table (the "Call by call" section)."""
    text = PAGE.read_text()
    section = text[text.index("## Call by call") :]
    end = section.find("\n## ", 1)
    section = section if end < 0 else section[:end]
    rows = {}
    for line in section.splitlines():
        if not line.startswith("|") or line.startswith("|---") or line.startswith("| PyGran |"):
            continue
        cells = line.split("|")
        rows[cells[1].strip()] = "|".join(cells[3:])
    return rows


def quiet(call, *args, **kwargs):
    """Run a PyGran call without its prints and numpy warnings on the test's output."""
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return call(*args, **kwargs)


def assert_broken(cell: str, error: type[BaseException], call, *args, **kwargs) -> None:
    """PyGran's call raises ``error``, and the table's notes of ``cell`` quote it (the type and
    message; only the type for a RecursionError, whose message varies)."""
    with pytest.raises(error) as info:
        quiet(call, *args, **kwargs)
    name = type(info.value).__name__
    quoted = f"`{name}`" if error is RecursionError else f"{name}: {info.value}"
    assert quoted in _table()[cell], quoted


@pytest.fixture(scope="module", autouse=True)
def _collect_pygran_files():
    """Collect PyGran's open files before the module ends: left for later, their
    ResourceWarning surfaces in another module's test (where it is an error)."""
    yield
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gc.collect()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """The real dumps, and copies PyGran can read: the whole chute run, its last frame alone,
    that frame as a binary mixture (type 2 = the larger spheres), and the periodic bed."""
    src = Path(__file__).parent / "data" / "traj"
    tmp = tmp_path_factory.mktemp("pygran")
    shutil.copy(src / "chute_wear" / "dump.chute", tmp / "chute.dump")
    shutil.copy(src / "periodic_bed" / "dump.periodic_bed", tmp / "bed.dump")
    ds = granxr.open_trajectory(src / "chute_wear" / "dump.chute").load()  # time from its log
    last = ds.isel(frame=[-1])
    last.gran.to_dump(tmp / "last.dump", progress=False)
    big = last.radius > float(last.radius.median())
    binary = last.assign(type=xr.where(big, 2, last.type).astype("int32"))
    binary.gran.to_dump(tmp / "binary.dump", progress=False)
    return {
        "ds": ds,
        "last": ds.isel(frame=-1).dropna("particle", subset=["x"]),
        "binary": binary.isel(frame=0).dropna("particle", subset=["x"]),
        "bed": granxr.open_trajectory(src / "periodic_bed" / "dump.periodic_bed"),
        **{f"{n}_file": str(tmp / f"{n}.dump") for n in ("chute", "last", "binary", "bed")},
    }


def system(path: str, **kwargs):
    return quiet(analysis.System, Particles=path, **kwargs)


def by_id(frame: xr.Dataset, particles, name: str) -> np.ndarray:
    """granxr's values of ``name`` in PyGran's row order."""
    return frame[name].sel(particle=np.asarray(particles.id, dtype=np.int64)).values


# --------------------------------------------------------------------------- reading


@row("`analysis.System(Particles='traj.dump')`")
def test_open(data):
    ds = data["ds"]
    assert ds.sizes["frame"] == 7
    sys_ = system(data["chute_file"])
    p = sys_.Particles
    assert p.natoms == int(ds.natoms[0])
    for name in ("x", "vz", "radius", "mass", "c_ke"):
        np.testing.assert_array_equal(getattr(p, name), by_id(ds.isel(frame=0), p, name))
    with pytest.raises(OSError, match="valid LAMMPS/LIGGGHTS"):
        system(data["chute_file"].replace(".dump", ".liggghts"))  # other names are refused


@row("`for ts in Traj: ...`")
def test_loop(data):
    ds = data["ds"]
    sys_ = system(data["chute_file"])
    seen = quiet(lambda: [(ts, sys_.Particles.natoms) for ts in sys_])
    # PyGran's loop body first sees frame 1: frame 0 is the state before the loop
    assert seen == [(k, int(ds.natoms[k])) for k in range(1, 7)]
    assert [int(ds.isel(frame=k).x.count()) for k in range(ds.sizes["frame"])] == (
        ds.natoms.values.tolist()
    )


@row("`Traj.goto(k)`")
def test_goto(data):
    ds = data["ds"]
    sys_ = system(data["chute_file"])
    assert quiet(sys_.goto, 3) == 3
    p = sys_.Particles
    np.testing.assert_array_equal(p.x, by_id(ds.isel(frame=3), p, "x"))
    assert p.timestep is None  # forwards: the right frame, no timestep
    assert int(ds.swap_dims(frame="timestep").sel(timestep=50000).natoms) == p.natoms
    assert_broken("`Traj.goto(k)`", RecursionError, sys_.goto, 1)


@row("`Traj.skip()`")
def test_skip(data):
    bed = data["bed"]
    sys_ = system(data["bed_file"])
    assert sys_.Particles.natoms == 0 == int(bed.natoms[0])  # step 0, before the insertion
    quiet(sys_.skip)
    kept = bed.sel(frame=bed.natoms > 0)
    assert sys_.frame == int(kept.frame[0]) == 1
    assert sys_.Particles.natoms == int(kept.natoms[0]) == 634
    assert kept.sizes["frame"] == bed.sizes["frame"] - 1


@row("`System(..., units='micro')`")
def test_units(data, tmp_path):
    last = data["last"]
    with pytest.warns(granxr.errors.UnitsWarning, match=r"c_ke \(no units\)"):
        last.gran.to_units("micro_pygran")  # c_ke (J) has no units in the dump: named, kept
    micro_pg = last.drop_vars("c_ke").gran.to_units("micro_pygran")
    micro = last.drop_vars("c_ke").gran.to_units("micro")
    p = system(data["last_file"], units="micro").Particles
    assert p.units() == "micro"
    for name in ("x", "radius", "vx", "omegax", "fx"):  # what PyGran converts: the same numbers
        np.testing.assert_allclose(getattr(p, name), by_id(micro_pg, p, name), rtol=1e-13)
    np.testing.assert_array_equal(p.mass, by_id(last, p, "mass"))  # mass: left in kg
    assert micro_pg.vx.attrs["units"] == "um s-1" and micro_pg.fx.attrs["units"] == "ug um s-2"
    moving = np.abs(last.vx.values) > 0
    np.testing.assert_allclose((micro_pg.vx / micro.vx).values[moving], 1e6, rtol=1e-12)
    pushed = np.abs(last.fx.values) > 0
    np.testing.assert_allclose((micro_pg.fx / micro.fx).values[pushed], 1e12, rtol=1e-12)
    # only the frame in memory is converted: the next one is read in SI
    sys_ = system(data["chute_file"], units="micro")
    quiet(sys_.goto, 2)
    assert sys_.units() == "micro"
    frame2 = data["ds"].isel(frame=2)
    np.testing.assert_array_equal(sys_.Particles.x, by_id(frame2, sys_.Particles, "x"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", granxr.errors.UnitsWarning)  # c_ke, as above
        lazy = granxr.open_trajectory(data["chute_file"], units="micro_pygran")
    np.testing.assert_allclose(lazy.x.isel(frame=2), data["ds"].x.isel(frame=2) * 1e6, rtol=1e-14)


def _mesh_file() -> Path:
    return Path(__file__).parent / "data" / "vtk" / "chute_wear" / "post" / "meshall_100000.vtk"


def _vtk_missing() -> bool:
    try:
        importlib.import_module("vtk")
    except ImportError:
        return True
    return False


@row("`analysis.System(Particles=..., Mesh='mesh*.vtk')`")
def test_system_with_mesh(data):
    tree = granxr.open_system(particles=data["chute_file"], meshes={"wall": str(_mesh_file())})
    assert "particles" in tree.children and "wall" in tree["meshes"].children
    if _vtk_missing():
        cell = "`analysis.System(Particles=..., Mesh='mesh*.vtk')`"
        assert_broken(cell, Exception, analysis.System, Particles=data["chute_file"],
                      Mesh=str(_mesh_file()))  # fmt: skip


@row("`System(Mesh=...).Mesh` (VTK arrays as attributes)")
def test_mesh(data):
    mesh = granxr.open_mesh(_mesh_file())
    assert float(mesh.area.sum()) > 0
    assert mesh.gran.wall_force().sizes["frame"] == 1 and mesh.gran.mean_pressure().size == 1
    assert not hasattr(analysis.Mesh, "Stress")
    if _vtk_missing():
        with pytest.raises(Exception, match="VTK library not available"):
            quiet(analysis.System, Mesh=str(_mesh_file()))


# --------------------------------------------------------------------------- selection


@row("`Particles.x`, `Particles.radius`")
def test_attributes(data):
    last = data["last"]
    p = system(data["last_file"]).Particles
    for name in ("x", "radius"):
        np.testing.assert_array_equal(getattr(p, name), by_id(last, p, name))
    assert data["ds"].x.dims == ("frame", "particle")
    assert bool(data["ds"].x.isel(frame=0).isnull().any())  # absent particles are NaN


@row("`Particles[Particles.radius > 1e-3]`")
def test_select_condition(data):
    last = data["last"]
    cut = float(last.radius.median()) * 1.01  # between the two radii
    p = system(data["last_file"]).Particles
    picked = p[p.radius > cut]
    a = last.gran.select(f"radius > {cut!r}")
    b = last.gran.select(last.radius > cut)
    assert picked.natoms == int(a.x.count()) == int(b.x.count()) > 0
    assert set(picked.id.astype(int)) == set(a.particle[a.x.notnull()].values)


@row("`Particles[(Particles.x > a) & (Particles.x < b) & ...]` (no region objects in PyGran)")
def test_select_region(data):
    last = data["last"]
    lo, hi = (-0.1, -0.1, -0.2), (0.1, 0.1, 0.0)
    p = system(data["last_file"]).Particles
    inside = p[(p.x > lo[0]) & (p.x < hi[0]) & (p.y > lo[1]) & (p.y < hi[1]) & (p.z > lo[2])
               & (p.z < hi[2])]  # fmt: skip
    picked = last.gran.select(Box(lo, hi))
    assert inside.natoms == int(picked.x.count()) > 0  # by centre


@row("`for p in Particles: ...`")
def test_iterate_particles(data):
    first = data["ds"].isel(frame=0)
    p = system(data["chute_file"]).Particles
    pg_ids = sorted(int(np.ravel(one.id)[0]) for one in quiet(lambda: list(p)))
    ours = [int(one.particle) for one in first.gran.iter_particles()]
    assert pg_ids == ours and len(ours) == int(first.natoms)


@row("`Particles + Particles2`")
def test_add(data):
    last = data["ds"].isel(frame=[-1])
    p = system(data["last_file"]).Particles
    both = granxr.concat([last, last])
    assert (p + p).natoms == int(both.natoms[0]) == 2 * int(last.natoms[0])
    assert int(last.gran.concat(last).natoms[0]) == 2 * int(last.natoms[0])


@row("`Particles += Particles2`")
def test_add_in_place(data):
    last = data["ds"].isel(frame=[-1])
    both = last.gran.concat(last, mode="+=")
    assert int(both.natoms[0]) == 2 * int(last.natoms[0])
    p = system(data["last_file"]).Particles
    other = p.copy()

    def add_in_place():
        q = p
        q += other

    assert_broken("`Particles += Particles2`", TypeError, add_in_place)


# --------------------------------------------------------------------------- neighbours


@pytest.fixture(scope="module")
def neighbors(data):
    p = system(data["last_file"]).Particles
    return p, quiet(equilibrium.Neighbors, p)


@row("`analysis.equilibrium.Neighbors(Particles).overlaps`")
def test_overlaps(data, neighbors):
    _, nb = neighbors
    ours = data["last"].gran.overlaps()
    assert len(nb.overlaps) == ours.size > 0
    # the same overlaps to 1e-15 m (r_i + r_j - d rounds differently in the two codes)
    theirs = np.sort(nb.overlaps[:, 0].astype(float))
    np.testing.assert_allclose(theirs, np.sort(ours.values), rtol=0, atol=1e-15)
    assert not hasattr(analysis, "Neighbors")
    with pytest.raises(ModuleNotFoundError, match="pygran_analysis.models"):
        quiet(importlib.import_module, "pygran_analysis.contacts")


@row("`equilibrium.Neighbors(Particles).coon()`")
def test_coordination(data, neighbors):
    p, nb = neighbors
    last = data["last"]
    r_max = float(last.radius.max())
    z = last.gran.coordination(cutoff=2 * r_max)
    coon = quiet(nb.coon)
    np.testing.assert_array_equal(coon, by_id(z.to_dataset(name="z"), p, "z"))
    touching = by_id(last.gran.coordination().to_dataset(name="z"), p, "z")
    assert (touching <= coon).all() and (touching < coon).any()  # contacts are fewer
    assert not hasattr(nb, "coordination")


@row("`equilibrium.Neighbors(Particles).pairs`, `.distances`")
def test_pairs(data, neighbors):
    p, nb = neighbors
    last = data["last"]
    c = last.gran.contacts(cutoff=2 * float(last.radius.max()))
    ids = np.asarray(p.id, dtype=np.int64)
    theirs = {tuple(sorted((ids[i], ids[j]))) for i, j in nb.pairs}
    ours = {(int(i), int(j)) for i, j in zip(c.i.values, c.j.values, strict=True)}
    assert theirs == ours and len(ours) > 0
    np.testing.assert_allclose(np.sort(nb.distances), np.sort(c.distance.values), rtol=1e-12)


# --------------------------------------------------------------------------- structure


@row("`Particles.computeRDF()`")
def test_rdf(data):
    last = data["last"]
    g = last.gran.rdf()
    assert g.dims == ("r",) and bool((g >= 0).all())
    p = system(data["last_file"]).Particles
    g_pg, radii, refs = quiet(p.computeRDF)
    # PyGran's recipe, as the notes state it, from the positions granxr read
    pos = np.stack([by_id(last, p, a) for a in "xyz"], -1)
    pos = pos - pos.mean(0)
    s = pos.max(0).min()
    r_max, dr = s / 2, s / 2 / 100
    inner = np.all(np.abs(pos) < s - r_max, axis=1)
    np.testing.assert_array_equal(np.flatnonzero(inner), refs)
    edges = np.arange(0.0, r_max + 1.1 * dr, dr)
    d = np.linalg.norm(pos[inner][:, None] - pos[None], axis=-1)
    d[d == 0] = 2 * r_max
    counts = np.array([np.histogram(row_, bins=edges)[0] for row_ in d]).mean(0)
    shell = 4 / 3 * np.pi * (edges[1:] ** 3 - edges[:-1] ** 3)
    np.testing.assert_allclose(g_pg, counts / shell / (inner.sum() / s**3), rtol=1e-10)


@row("`Particles.computeROG()`")
def test_radius_of_gyration(data):
    last = data["last"]
    p = system(data["last_file"]).Particles
    ours = float(last.gran.radius_of_gyration(weights=None, unwrap=False))
    assert math.isclose(quiet(p.computeROG), ours, rel_tol=1e-12)
    assert not math.isclose(float(last.gran.radius_of_gyration()), ours, rel_tol=1e-3)


@row("`Particles.computeCOM()`")
def test_center_of_mass(data):
    last = data["last"]
    p = system(data["last_file"]).Particles
    ours = last.gran.center_of_mass(weights="volume", unwrap=False).values
    np.testing.assert_allclose(quiet(p.computeCOM), ours, rtol=1e-12)


@row("`Particles.computeDensity(tdensity)`")
def test_density(data):
    last = data["last"]
    rho = 2500.0
    p = system(data["last_file"]).Particles
    pos = np.stack([last[a].values for a in "xyz"], -1)
    lo, hi = pos.min(0), pos.max(0)
    whole = rho * float((4 / 3 * np.pi * last.radius**3).sum()) / np.prod(hi - lo)
    assert math.isclose(quiet(p.computeDensity, rho), whole, rel_tol=1e-12)
    ours = float(last.gran.packing_fraction(Box(lo, hi))) * rho
    assert ours < whole  # the parts of the spheres outside the box of centres are not counted


@row("`Particles.computeDensityLocal(tdensity, dr, axis)`")
def test_density_local(data):
    last = data["last"]
    rho, dr = 2500.0, 0.05
    p = system(data["last_file"]).Particles
    edges, theirs = quiet(p.computeDensityLocal, rho, dr, "z")
    ours = last.gran.density_profile("z", bins=edges, quantity="mass")
    assert ours.sizes["z_bin"] == len(theirs) == len(edges) - 1
    pos = np.stack([last[a].values for a in "xyz"], -1)
    mass = rho * 4 / 3 * np.pi * last.radius.values**3
    for k, value in enumerate(theirs):  # PyGran: slab mass over the box of its centres
        inside = (pos[:, 2] >= edges[k]) & (pos[:, 2] <= edges[k + 1])
        box = np.prod(pos[inside].max(0) - pos[inside].min(0))
        assert math.isclose(value, mass[inside].sum() / box, rel_tol=1e-9)
    area = float(np.prod(last.box_hi[:2] - last.box_lo[:2]))
    slab = (pos[:, 2] >= edges[0]) & (pos[:, 2] < edges[1])
    # granxr: over the slab (box cross-section x thickness); the dump's mass column
    assert math.isclose(float(ours[0]), float(last.mass[slab].sum()) / (area * dr), rel_tol=1e-6)


@row("`Particles.computeAngleRepose()`")
def test_angle_of_repose(data):
    last = data["last"]
    p = system(data["last_file"]).Particles
    span = {a: float(last[a].max() - last[a].min()) for a in "xyz"}
    h = span["z"] - float(last.radius.mean())
    formula = math.degrees(math.atan(h / (0.25 * span["x"] + 0.25 * span["y"])))
    assert math.isclose(quiet(p.computeAngleRepose), formula, rel_tol=1e-12)
    ours = float(last.gran.angle_of_repose())
    assert 0 < ours < 90 and abs(ours - formula) > 1  # a fit, not the extent


def _pygran_intensity(frame: xr.Dataset) -> float:
    """PyGran's computeIntensitySegregation as the notes state it: cells of 3 r_min, volume
    per cell, each type's grid starting at that type's own minimum."""
    resol = 3 * float(frame.radius.min())
    pos = np.stack([frame[a].values for a in "xyz"], -1)
    n = ((pos.max(0) - pos.min(0)) / resol).astype(int) + 1
    total = np.zeros(n)
    for k, t in enumerate(np.unique(frame.type.values)):
        mine = frame.type.values == t
        cell = ((pos[mine] - pos[mine].min(0)) / resol).astype(int)
        np.add.at(total, tuple(cell.T), frame.radius.values[mine] ** 3)
        if k == 0:
            first = total.copy()
    a = first[total > 0] / total[total > 0]
    return a.std() ** 2 / (a.mean() * (1 - a.mean()))


@row("`Particles.computeIntensitySegregation()`")
def test_intensity_of_segregation(data):
    binary = data["binary"]
    p = system(data["binary_file"]).Particles
    theirs = quiet(p.computeIntensitySegregation)[0]
    assert math.isclose(theirs, _pygran_intensity(binary), rel_tol=1e-12)
    ours = binary.gran.segregation_intensity(by="volume")
    assert 0 <= float(ours) <= 1


@row("`Particles.computeScaleSegregation()`")
def test_scale_of_segregation(data):
    binary = data["binary"]
    p = system(data["binary_file"]).Particles
    state = np.random.get_state()  # noqa: NPY002 (PyGran draws from the legacy global state)
    try:
        runs = []
        for seed in (1, 2):
            np.random.seed(seed)  # noqa: NPY002
            # PyGran's default cells (r_min) leave its unbounded sampling loop no occupied pair
            # to find on this sparse chute: it does not return. Coarse cells, as the notes say
            runs.append(quiet(p.computeScaleSegregation, nTrials=200, resol=0.05)[0])
    finally:
        np.random.set_state(state)  # noqa: NPY002
    assert not np.array_equal(runs[0], runs[1])  # random cell pairs: another run, another answer
    a = binary.gran.scale_of_segregation(by="volume")
    b = binary.gran.scale_of_segregation(by="volume")
    xr.testing.assert_identical(a, b)
    assert np.isfinite(float(binary.gran.lacey_index()))


# --------------------------------------------------------------------------- temporal


@row("`dynamics.Temporal(Traj).flow(density, dt)`")
def test_flow(data):
    ds = data["ds"]
    rho, dt = 2500.0, 1e-5
    theirs = quiet(dynamics.Temporal(system(data["chute_file"])).flow, density=rho, dt=dt)
    mass = rho * 4 / 3 * np.pi * (ds.radius**3).sum("particle")
    n = ds.natoms
    t = (ds.timestep - ds.timestep[0]) * dt
    formula = (-(n - n[0]) * mass / t).values[1:]  # from the second frame
    np.testing.assert_allclose(theirs, formula, rtol=1e-12)
    ours = ds.gran.flow_rate(([0.0, 0.0, -0.1], "z"), density=rho)
    assert np.isnan(ours.number[0]) and (ours.number[1:] <= 0).all()  # falling through z=-0.1
    assert not hasattr(dynamics.Temporal, "computeFlow")


@row("`dynamics.Temporal(Traj).series(attr)`")
def test_series(data):
    ds = data["ds"]
    temporal = dynamics.Temporal(system(data["chute_file"]))
    assert quiet(temporal.series, "natoms").tolist() == ds.natoms.values[1:].tolist()
    with pytest.raises(ValueError, match="inhomogeneous"):
        quiet(dynamics.Temporal(system(data["chute_file"])).series, "x")
    mean_x = ds.gran.series("x", "mean")
    np.testing.assert_allclose(mean_x, ds.x.mean("particle"), rtol=1e-14)


@row("`dynamics.Temporal(Traj).wallCollision(zmin=...)`")
def test_wall_collisions(data):
    ds = data["ds"]
    hits = ds.gran.wall_collisions(zmin=-0.4)
    assert hits.collisions.sizes["frame"] == 7 and float(hits.collisions.sum()) > 0
    temporal = dynamics.Temporal(system(data["chute_file"]))
    assert_broken("`dynamics.Temporal(Traj).wallCollision(zmin=...)`", AttributeError,
                  temporal.wallCollision, zmin=-0.4)  # fmt: skip


@row("(none: PyGran 1.4 has no mean squared displacement)")
def test_msd(data):
    msd = data["ds"].gran.msd()
    assert bool((msd.isel(frame=0) == 0).all()) and float(msd.isel(frame=-1).max()) > 0
    assert not [n for n in dir(dynamics.Temporal) if "msd" in n.lower()]


@row("(none: PyGran 1.4 has no kinetic energy)")
def test_kinetic_energy(data):
    ds = data["ds"]
    ke = ds.gran.kinetic_energy()
    # against the dump's own c_ke (LIGGGHTS compute ke/atom, translational): 6 digits printed
    np.testing.assert_allclose(ke.translational, ds.c_ke.sum("particle"), rtol=1e-5)
    assert not hasattr(dynamics.Temporal, "computeKE")
    assert not hasattr(analysis.Particles, "kinetic_energy")


@row("(none: PyGran 1.4 has no granular temperature)")
def test_granular_temperature(data):
    assert bool((data["ds"].gran.granular_temperature() > 0).all())
    assert not [n for n in dir(dynamics.Temporal) if "temp" in n.lower()]


# --------------------------------------------------------------------------- imaging, writing


@row("`analysis.imaging.slice(Particles, zmin, zmax, 'z', resol=1e-6)`")
def test_slice_image(data):
    last = data["last"]
    image = last.gran.slice_image(-0.2, -0.19, axis="z", resolution=2e-3)
    assert image.ndim == 2 and float(image.max()) > 0
    p = system(data["last_file"]).Particles
    cell = "`analysis.imaging.slice(Particles, zmin, zmax, 'z', resol=1e-6)`"
    assert_broken(cell, ValueError, imaging.slice, p, -0.2, -0.19, "z", resol=2e-3)


@row("`Particles.write('out.dump')`")
def test_write(data, tmp_path):
    last = data["ds"].isel(frame=[-1])
    p = system(data["last_file"]).Particles
    out = tmp_path / "pygran.dump"
    quiet(p.write, str(out))
    back = granxr.open_trajectory(out)  # granxr reads PyGran's file: the same values
    expected = last.x.isel(frame=0).sel(particle=back.particle)
    np.testing.assert_array_equal(back.x.isel(frame=0), expected)
    quiet(p.write, str(out))
    assert granxr.open_trajectory(out, refresh_index=True).sizes["frame"] == 2  # appended
    last.gran.to_dump(tmp_path / "ours.dump", progress=False)
    again = system(str(tmp_path / "ours.dump")).Particles  # PyGran reads granxr's
    np.testing.assert_array_equal(again.x, by_id(last.isel(frame=0), again, "x"))


@row("(none: PyGran has no NetCDF export)")
def test_netcdf(data, tmp_path):
    last = data["ds"].isel(frame=[-1])
    last.gran.to_netcdf(tmp_path / "t.nc")
    with xr.open_dataset(tmp_path / "t.nc") as back:
        xr.testing.assert_identical(back.load(), last)
    assert not [n for n in dir(analysis.Particles) if "netcdf" in n.lower()]


# --------------------------------------------------------------------------- simulation


def _tiny_scene(**changes):
    from granxr.simulation.scene import Output, Stage, example_scene

    stage = Stage("insert", 200, outputs=(Output("particles", 100),), name="fill")
    return example_scene(stages=(stage,), **changes)


@row("`simulation.DEM(**param)`")
def test_dem(tmp_path, monkeypatch):
    deck = _tiny_scene().to_deck()
    assert "run" in deck and "insert/pack" in deck
    # PyGran: HOME holds a config naming the library, so DEM does not walk "/" looking for it
    (tmp_path / ".config" / "PyGran").mkdir(parents=True)
    (tmp_path / ".config" / "PyGran" / "liggghts.ini").write_text(f"library={__file__}")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)  # DEM changes directory when it gets that far
    try:
        importlib.import_module("mpi4py")
    except ImportError:
        species = ({"material": params.glass, "radius": ("constant", 1e-3)},)
        cell = "`simulation.DEM(**param)`"
        assert_broken(cell, RuntimeError, pgsim.DEM, box=(0, 1, 0, 1, 0, 1), species=species)
    else:
        pytest.skip("mpi4py is installed: PyGran's DEM would run a simulation")


@row("`sim.insert(...)`")
def test_insert():
    from granxr.simulation.scene import Insertion

    scene = _tiny_scene()
    assert isinstance(scene.insertion, Insertion) and "insert/pack" in scene.to_deck()
    assert hasattr(pgsim.DEM, "insert")  # PyGran: a DEM method (DEM needs mpi4py, above)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from granxr.simulation import run

    return run(_tiny_scene(), tmp_path_factory.mktemp("run") / "a", progress=False)


@pytest.mark.liggghts
@row("`sim.run(steps, dt)`")
def test_run(tiny_run):
    assert tiny_run.returncode == 0
    ds = granxr.open_trajectory(tiny_run.files[0])
    assert int(ds.natoms[-1]) == 50 and ds.sizes["frame"] == 3
    assert hasattr(pgsim.DEM, "run")


@pytest.mark.liggghts
@row("many runs from one script (MPI `-partition`)")
def test_sweep(tmp_path):
    from granxr.simulation import sweep

    tree = sweep(_tiny_scene(), {"seed": [3, 4]}, workers=2, root=tmp_path, progress=False)
    assert [str(s) for s in tree.ds.status.values] == ["ok", "ok"]


@pytest.mark.liggghts
@row("(post-processing of a run)")
def test_ingest(tiny_run, tmp_path):
    from granxr.simulation import ingest

    path = ingest(tiny_run.workdir, tmp_path / "run.nc", progress=False)
    tree = xr.open_datatree(path)
    assert int(tree["particles"].ds.natoms[-1]) == 50


@row("`params.stearicAcid`, `params.glass`, ...")
def test_params():
    from granxr import params as ours

    fields = {
        "youngsModulus": "youngs_modulus",
        "poissonsRatio": "poisson_ratio",
        "coefficientFriction": "friction",
        "coefficientRollingFriction": "rolling_friction",
        "cohesionEnergyDensity": "cohesion_energy_density",
        "coefficientRestitution": "restitution",
        "coefficientRollingViscousDamping": "rolling_damping",
        "yieldPress": "yield_stress",
        "characteristicVelocity": "characteristic_velocity",
        "density": "density",
    }
    names = {"glass": "glass", "stearicAcid": "stearic_acid", "organic": "organic",
             "cohesionless": "cohesionless", "cohesive": "cohesive", "steel": "steel"}  # fmt: skip
    for theirs, mine in names.items():
        material = getattr(ours, mine)
        assert isinstance(material, ours.Material)
        given = {fields[k]: v for k, v in getattr(params, theirs).items()}
        # every value PyGran gives; a value PyGran leaves out is 0 (cohesionless: no cohesion)
        assert {f: given.get(f, 0.0) for f in fields.values()} == {
            f: getattr(material, f) for f in fields.values()
        }, theirs
        assert len(given) >= 9
    assert ours.glass.replace(restitution=0.5).restitution == 0.5


def _models():
    from granxr.simulation.contact import HertzMindlin, SpringDashpot, ThorntonNing

    return {"SpringDashpot": SpringDashpot, "HertzMindlin": HertzMindlin,
            "ThorntonNing": ThorntonNing}  # fmt: skip


def _pygran_model(name):
    return quiet(getattr(pgsim.models, name), material=dict(params.glass, radius=1e-3))


@pytest.mark.parametrize(
    ("cell", "name"),
    [
        ("`simulation.models.SpringDashpot(material=...)`", "SpringDashpot"),
        ("`simulation.models.HertzMindlin(...)`", "HertzMindlin"),
        ("`simulation.models.ThorntonNing(...)`", "ThorntonNing"),
    ],
)
def test_contact_models(cell, name):
    from granxr import params as ours
    from granxr.simulation.contact import collide

    soft = ours.glass.replace(youngs_modulus=1e8, yield_stress=2e6)  # ThorntonNing yields
    model = _models()[name](soft, radius=1e-3)
    out = collide(model, 0.5, wall=True, steps_per_contact=200)
    assert 0 < float(out.restitution) < 1
    if name == "SpringDashpot":
        assert_broken(cell, AttributeError, lambda: _pygran_model(name).displacement())
    else:
        assert_broken(cell, AttributeError, _pygran_model, name)


for _cell in (
    "`simulation.models.SpringDashpot(material=...)`",
    "`simulation.models.HertzMindlin(...)`",
    "`simulation.models.ThorntonNing(...)`",
):
    ROWS[_cell] = "test_contact_models"


@row("`model.displacement()`")
def test_displacement():
    from granxr.simulation.contact import Hertz, collide

    out = collide(Hertz(radius=1e-3, youngs_modulus=1e8, restitution=0.5, tangential=None), 1.0)
    assert math.isclose(float(out.restitution), 0.5, abs_tol=0.02)
    with pytest.raises(AttributeError, match="has no attribute 'radius'"):
        quiet(lambda: _pygran_model("SpringDashpot").displacement())


@row("DEM time step `0.25 * model.contactTime()`")
def test_timestep():
    from granxr import params as ours
    from granxr.simulation import recommend_timestep

    dt, report = recommend_timestep(ours.glass.replace(youngs_modulus=1e8), 1e-3, 0.5)
    assert 0 < dt < report["contact_time"] / 4  # more than PyGran's 4 steps per contact
    with pytest.raises(AttributeError, match="has no attribute 'radius'"):
        quiet(lambda: _pygran_model("SpringDashpot").contactTime())


# --------------------------------------------------------------------------- the table


def test_every_row_of_the_table_has_its_test():
    rows = _table()
    assert len(rows) >= 40
    assert set(rows) - set(ROWS) == set(), "rows without a test"
    assert set(ROWS) - set(rows) == set(), "tests of rows that are not in the table"
