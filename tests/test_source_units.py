"""The unit system a LIGGGHTS run wrote its dumps in (``source_units``, issue 18 item 5).

A run made with ``units cgs`` (or ``micro``/``nano``) writes centimetres (micrometres, ...):
the readers find the style in the run's log (or deck), label the variables with it and
convert from it; ``source_units=`` says it by hand and is checked against the log.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import warnings

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.conventions import COLUMNS, register_column
from granxr.errors import UnitsError, UnitsWarning
from granxr.io.export._common import units_of
from granxr.testing import make_trajectory, write_dump
from granxr.units import to_units

LOG_HEAD = "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled 2026-01-01)\n"


def _run_folder(tmp_path, log_text: str | None, seed: int = 0, name: str = "run", foo=False):
    """A synthetic run: post/t.dump (columns as LIGGGHTS writes them; with ``foo``, a
    column c_foo granxr has no units for) and, when given, a log.liggghts beside post/."""
    ds = make_trajectory(n_particles=5, n_frames=3, seed=seed)
    if foo:
        ds["c_foo"] = ds.vx.copy()
        ds.c_foo.attrs = {}
    folder = tmp_path / name
    (folder / "post").mkdir(parents=True)
    path = pathlib.Path(write_dump(ds, folder / "post" / "t.dump"))
    if log_text is not None:
        (folder / "log.liggghts").write_text(LOG_HEAD + log_text)
    return ds, path


@pytest.mark.parametrize("seed", [0, 1])
def test_a_cgs_log_labels_and_converts(tmp_path, seed):
    raw, path = _run_folder(tmp_path, "units\t\tcgs\ntimestep 1e-05\nrun 2000\n", seed)
    cgs = granxr.open_trajectory(path, units="cgs")  # the run's own system: values as written
    assert cgs.attrs["source_units"] == "cgs" and cgs.attrs["units_system"] == "cgs"
    assert cgs.attrs["source_units_from"].endswith("log.liggghts (line 2)")
    assert (cgs.x.attrs["units"], cgs.vx.attrs["units"], cgs.mass.attrs["units"]) == (
        "cm",
        "cm s-1",
        "g",
    )
    assert cgs.fx.attrs["units"] == "g cm s-2" and cgs.box_hi.attrs["units"] == "cm"
    for name in ("x", "vx", "fx", "mass", "radius", "omegax"):
        np.testing.assert_array_equal(cgs[name].values, raw[name].values)
    si = granxr.open_trajectory(path)  # default: SI, converted from cgs
    assert si.attrs["source_units"] == "cgs" and si.x.attrs["units"] == "m"
    np.testing.assert_allclose(si.x.values, raw.x.values * 1e-2, rtol=1e-15)
    np.testing.assert_allclose(si.fx.values, raw.fx.values * 1e-5, rtol=1e-15)
    np.testing.assert_allclose(si.mass.values, raw.mass.values * 1e-3, rtol=1e-15)
    np.testing.assert_allclose(si.omegax.values, raw.omegax.values, rtol=0)
    np.testing.assert_allclose(si.box_hi.values, raw.box_hi.values * 1e-2, rtol=1e-15)
    np.testing.assert_allclose(si.time.values, raw.timestep.values * 1e-5)  # cgs time is s
    xr.testing.assert_allclose(to_units(cgs, "si"), si)


def test_a_micro_log_is_liggghts_micro_picograms(tmp_path):
    raw, path = _run_folder(tmp_path, "units micro\ntimestep 1e-3\n")
    own = granxr.open_trajectory(path, units="micro_liggghts")
    assert own.mass.attrs["units"] == "pg" and own.fx.attrs["units"] == "pg um us-2"
    np.testing.assert_array_equal(own.mass.values, raw.mass.values)
    si = granxr.open_trajectory(path)
    np.testing.assert_allclose(si.mass.values, raw.mass.values * 1e-15, rtol=1e-15)
    np.testing.assert_allclose(si.fx.values, raw.fx.values * 1e-9, rtol=1e-15)  # nN
    np.testing.assert_allclose(si.vx.values, raw.vx.values, rtol=1e-15)  # um/us = m/s
    np.testing.assert_allclose(si.time.values, raw.timestep.values * 1e-3 * 1e-6)  # us
    assert si.time.attrs["units"] == "s"
    # granxr's own micro (ug) is another system: 1e6 in mass from LIGGGHTS' micro
    np.testing.assert_allclose(
        granxr.open_trajectory(path, units="micro").mass.values, raw.mass.values * 1e-6
    )
    # dt= stays seconds whatever the run's units
    timed = granxr.open_trajectory(path, dt=2e-9)
    np.testing.assert_allclose(timed.time.values, raw.timestep.values * 2e-9)


def test_source_units_must_agree_with_the_log(tmp_path):
    _, path = _run_folder(tmp_path, "units cgs\n")
    with pytest.raises(UnitsError, match=r"source_units='si'.*log\.liggghts \(line 2\).*cgs"):
        granxr.open_trajectory(path, source_units="si")
    same = granxr.open_trajectory(path, source_units="cgs")
    assert same.attrs["source_units_from"].startswith("log ")


def test_no_log_is_si_unless_told(tmp_path):
    raw, path = _run_folder(tmp_path, None)
    si = granxr.open_trajectory(path)
    assert si.attrs["source_units"] == "si"
    assert si.attrs["source_units_from"].startswith("assumed: no LIGGGHTS log")
    np.testing.assert_array_equal(si.x.values, raw.x.values)
    told = granxr.open_trajectory(path, source_units="nano")
    assert told.attrs["source_units_from"] == "source_units="
    np.testing.assert_allclose(told.x.values, raw.x.values * 1e-9, rtol=1e-15)
    np.testing.assert_allclose(told.mass.values, raw.mass.values * 1e-21, rtol=1e-15)  # ag


def test_a_log_without_units_is_si(tmp_path):
    # LIGGGHTS' default is lj (the deck's numbers); granxr's decks always say units si
    _, path = _run_folder(tmp_path, "timestep 1e-5\nrun 10\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = granxr.open_trajectory(path)
    assert ds.attrs["source_units"] == "si" and ds.attrs["source_units_from"].startswith("assumed")


def test_lj_warns_and_reads_si_unless_told(tmp_path):
    raw, path = _run_folder(tmp_path, "units lj\n")
    with pytest.warns(UnitsWarning, match="units lj"):
        ds = granxr.open_trajectory(path)
    assert ds.attrs["source_units"] == "si" and "units lj" in ds.attrs["source_units_from"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        told = granxr.open_trajectory(path, source_units="cgs")  # the numbers are cgs
    np.testing.assert_allclose(told.x.values, raw.x.values * 1e-2, rtol=1e-15)


def test_styles_granxr_does_not_read_and_changing_styles_are_errors(tmp_path):
    _, path = _run_folder(tmp_path, "units real\n")
    with pytest.raises(UnitsError, match="units real"):
        granxr.open_trajectory(path)
    _, path = _run_folder(tmp_path, "units si\nclear\nunits cgs\n", name="two")
    with pytest.raises(UnitsError, match=r"line 2.*line 4"):
        granxr.open_trajectory(path)


def test_the_deck_when_there_is_no_log(tmp_path):
    raw, path = _run_folder(tmp_path, None)
    folder = path.parent.parent
    (folder / "in.run").write_text("atom_style granular\nunits cgs # centimetres\n")
    ds = granxr.open_trajectory(path)
    assert ds.attrs["source_units"] == "cgs" and "in.run (line 2)" in ds.attrs["source_units_from"]
    np.testing.assert_allclose(ds.x.values, raw.x.values * 1e-2, rtol=1e-15)
    (folder / "in.other").write_text("units si\n")
    with pytest.raises(UnitsError, match="different unit styles"):
        granxr.open_trajectory(path)
    chosen = granxr.open_trajectory(path, source_units="si")
    assert "in.other" in chosen.attrs["source_units_from"]


# every reader honours source_units or refuses it (as the other options)
@pytest.mark.parametrize("kind", ["dump", "vtk", "engine", "h5md", "netcdf"])
def test_every_reader_honours_or_refuses_source_units(tmp_path, kind):
    import granxr.io.vtk.write  # noqa: F401  (to_vtk)

    raw, dump = _run_folder(tmp_path, "units cgs\n")
    if kind in ("dump", "engine"):
        path = dump
    elif kind == "vtk":
        path = granxr.io.vtk.write.to_vtk(raw, dump.parent.parent / "vtk", progress=False)
    elif kind == "h5md":
        path = raw.gran.to_h5md(tmp_path / "t.h5md", progress=False)
    else:
        path = tmp_path / "t.nc"
        raw.gran.to_netcdf(path)
    with pytest.raises(ValueError, match="'lj'"):
        granxr.open_trajectory(path, source_units="lj")  # not a system granxr reads
    if kind in ("h5md", "netcdf"):
        with pytest.raises(UnitsError, match="carries its own units") as err:
            granxr.open_trajectory(path, source_units="cgs")
        assert str(path) in str(err.value)
        return
    if kind == "engine":
        ds = xr.open_dataset(path, engine="liggghts", source_units="cgs")
        with pytest.raises(UnitsError):
            xr.open_dataset(path, engine="liggghts", source_units="micro")
    else:
        ds = granxr.open_trajectory(path, source_units="cgs")
        with pytest.raises(UnitsError):
            granxr.open_trajectory(path, source_units="micro")
    assert ds.attrs["source_units"] == "cgs" and ds.x.attrs["units"] == "m"
    np.testing.assert_allclose(ds.x.values, raw.x.values * 1e-2, rtol=1e-6)  # VTK: float32


# one rule for a variable without units: to_units and the exporters' units_of agree
def test_a_variable_without_units_is_in_its_own_or_its_datasets_system():
    ds = make_trajectory(n_particles=3, n_frames=2, seed=0)
    cgs = to_units(ds, "cgs")
    cgs.vx.attrs.pop("units")  # no units: the Dataset's system (cgs)
    assert units_of(cgs, "vx") == "cm s-1"
    back = to_units(cgs, "si")
    np.testing.assert_allclose(back.vx.values, ds.vx.values, rtol=1e-15)
    assert back.vx.attrs["units"] == "m s-1"
    cgs.vx.attrs["units_system"] = "si"  # its own system wins
    assert units_of(cgs, "vx") == "m s-1"
    np.testing.assert_allclose(to_units(cgs, "si").vx.values, cgs.vx.values, rtol=0)
    da = cgs.vx  # a DataArray on its own: its attrs
    assert to_units(da, "cgs").attrs["units"] == "cm s-1"


def test_a_column_left_as_read_is_marked_and_converts_once_declared(tmp_path):
    raw, path = _run_folder(tmp_path, "units cgs\n", foo=True)
    with pytest.warns(UnitsWarning, match=r"c_foo \(no units\)"):
        ds = granxr.open_trajectory(path)  # SI, but c_foo stays in cgs: marked so
    assert ds.c_foo.attrs["units_system"] == "cgs" and "units" not in ds.c_foo.attrs
    np.testing.assert_array_equal(ds.c_foo.values, raw.c_foo.values)
    assert units_of(ds, "c_foo") is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        to_units(ds.c_foo, "cgs")  # already there: nothing to convert
    try:
        register_column("c_foo", dimension="velocity")
        assert units_of(ds, "c_foo") == "cm s-1"
        si = to_units(ds, "si")
        np.testing.assert_allclose(si.c_foo.values, raw.c_foo.values * 1e-2, rtol=1e-15)
        assert si.c_foo.attrs["units"] == "m s-1" and "units_system" not in si.c_foo.attrs
        np.testing.assert_allclose(to_units(ds.c_foo, "si").values, si.c_foo.values)
    finally:
        COLUMNS.pop("c_foo", None)
    # a NetCDF round trip keeps the mark (and says again that c_foo is not SI)
    ds.gran.to_netcdf(tmp_path / "t.nc")
    with pytest.warns(UnitsWarning, match="c_foo"):
        back = granxr.open_trajectory(tmp_path / "t.nc")
    assert back.c_foo.attrs["units_system"] == "cgs"
    np.testing.assert_array_equal(back.c_foo.values, raw.c_foo.values)


# ------------------------------------------------------------------ real LIGGGHTS runs

DECK = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units {units}
region reg block {lo} {hi} {lo} {hi} 0 {top} units box
create_box 1 reg
neighbor {skin} bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype {young}
fix m2 all property/global poissonsRatio peratomtype 0.45
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.5
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 0.00001
fix gravi all gravity {gravity} vector 0.0 0.0 -1.0
fix zw all wall/gran model hertz tangential history primitive type 1 zplane 0.0
region bc block {ilo} {ihi} {ilo} {ihi} {ibottom} {itop} units box
fix pts1 all particletemplate/sphere 15485863 atom_type 1 density constant {density} &
    radius constant {radius}
fix pdd1 all particledistribution/discrete 32452843 1 pts1 1.0
fix ins all insert/pack seed 32452867 distributiontemplate pdd1 insert_every once &
    overlapcheck yes all_in yes particles_in_region 10 region bc
fix integr all nve/sphere
thermo 100
dump d all custom 100 post/dump.t id type x y z vx vy vz fx fy fz omegax radius mass
run 300
"""


def _liggghts_run(folder, units: str):
    """The same scene (same seeds) in SI or in cgs numbers: 10 grains falling."""
    length, mass = {"si": (1.0, 1.0), "cgs": (100.0, 1000.0)}[units]
    values = {
        "lo": -0.01, "hi": 0.01, "top": 0.04, "skin": 0.0005, "ilo": -0.009, "ihi": 0.009,
        "ibottom": 0.001, "itop": 0.039, "radius": 0.001, "gravity": 9.81,
    }  # fmt: skip
    numbers = {k: repr(v * length) for k, v in values.items()}
    numbers["young"] = repr(5e6 * mass / length)  # Pa -> g cm-1 s-2
    numbers["density"] = repr(2500 * mass / length**3)
    (folder / "post").mkdir(parents=True)
    (folder / "in.t").write_text(DECK.format(units=units, **numbers))
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    subprocess.run(
        [shutil.which("liggghts") or "liggghts", "-in", "in.t", "-log", "log.liggghts"],
        cwd=folder, env=env, check=True, timeout=120,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    return folder / "post" / "dump.t"


@pytest.fixture(scope="module")
def real_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("source_units")
    return {units: _liggghts_run(root / units, units) for units in ("si", "cgs")}


@pytest.mark.liggghts
def test_a_real_cgs_run_equals_the_si_run(real_runs):
    si = granxr.open_trajectory(real_runs["si"])
    raw = granxr.open_trajectory(real_runs["cgs"], units="cgs")
    assert raw.attrs["source_units"] == "cgs" and raw.attrs["source_units_from"].startswith("log")
    assert raw.x.attrs["units"] == "cm" and raw.fz.attrs["units"] == "g cm s-2"
    assert si.attrs["source_units"] == "si"
    # the cgs numbers are the SI ones times 100 (cm), 1e3 (g), 1e5 (dyn)
    np.testing.assert_allclose(raw.x.values, si.x.values * 100, rtol=1e-12)
    assert float(raw.z.max()) > 1  # centimetres indeed (the box is 4 cm tall)
    converted = raw.gran.to_units("si")
    opened = granxr.open_trajectory(real_runs["cgs"])
    assert si.sizes == converted.sizes and si.natoms.values.tolist()[-1] == 10
    for name in ("x", "y", "z", "vx", "vz", "fz", "omegax", "radius", "mass", "box_hi"):
        for ds in (converted, opened):
            assert ds[name].attrs["units"] == si[name].attrs["units"], name
            np.testing.assert_allclose(ds[name].values, si[name].values, rtol=1e-9, atol=0)
    np.testing.assert_allclose(opened.time.values, si.time.values, rtol=1e-15)
    # fz is gravity on each grain: m g in N from the cgs run (6 digits in the dump)
    last = opened.isel(frame=-1)
    np.testing.assert_allclose(last.fz.values, -last.mass.values * 9.81, rtol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_opening_reads_each_candidate_log_once(tmp_path, seed, monkeypatch):
    # the units and the timestep come from the same search: a run logged to run.txt (found by
    # content among other files, in any listing order) is read for both, each file checked once
    from granxr.io import sniff

    rng = np.random.default_rng(seed)
    ds, path = _run_folder(tmp_path, None, seed=seed)
    folder = path.parent.parent
    names = [f"note{k}.txt" for k in range(int(rng.integers(3, 9)))]
    for name in names:
        (folder / name).write_text("not a log\n")
    dt = float(rng.choice([1e-5, 2.5e-6]))
    (folder / "run.txt").write_text(LOG_HEAD + f"units cgs\ntimestep {dt!r}\n")
    checked: list[str] = []
    real = sniff.is_log
    monkeypatch.setattr(sniff, "is_log", lambda p: checked.append(str(p)) or real(p))
    got = granxr.open_trajectory(path)
    assert (
        got.attrs["source_units_from"].startswith("log ")
        and "run.txt" in got.attrs["source_units_from"]
    )
    np.testing.assert_allclose(got.time.values, ds.timestep.values * dt)
    assert checked and len(checked) == len(set(checked))  # no file checked twice
    assert str(folder / "run.txt") in checked


def test_a_log_search_replays_and_ends():
    from granxr.io.run_logs import LogSearch

    search = LogSearch([__file__])
    first = list(search)
    assert list(search) == first  # replayed, not searched again
    assert all(os.path.isfile(p) for p in first)
