"""read_log / timestep_from_log on real LIGGGHTS logs and on broken ones."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import granxr
from granxr.errors import LogFormatError
from granxr.io.log import read_log, timestep_from_log

HEADER = "Memory usage per processor = 4.5 Mbytes\n"
LOOP = "Loop time of 0.5 on 1 procs for {n} steps with 10 atoms\n\nPair  time (%) = 0.1 (20)\n"

DATA = Path(__file__).parent / "data"


def _thermo_rows(path):
    """Every numeric thermo row of a log, found independently of the reader."""
    rows = []
    for line in path.read_text().splitlines():
        tokens = line.split()
        if tokens and re.fullmatch(r"\d+", tokens[0]) and len(tokens) >= 5:
            try:
                rows.append([float(t) for t in tokens])
            except ValueError:
                pass
    return rows


def test_chute_wear_log(data_dir):
    path = data_dir / "contacts" / "log.chute_wear"
    ds = read_log(path)
    assert list(ds.data_vars)[:6] == ["Atoms", "KinEng", "1", "cad[1]", "cad[2]", "cad[3]"]
    # every thermo row of the file is there once (the step repeated at the run start once)
    rows = _thermo_rows(path)
    steps = [int(r[0]) for r in rows]
    assert ds.sizes["step"] == len(set(steps)) == len(steps) - 1
    assert ds.Atoms.dtype == np.int64
    assert ds.Atoms.sel(step=100000).item() == 827
    assert ds["cad[3]"].sel(step=100000).item() == pytest.approx(-0.42970225)
    assert ds.KinEng.sel(step=95000).item() == pytest.approx(0.050875276)
    # run blocks: `run 1` then `run 100000 upto`
    assert ds.sizes["run"] == 2
    assert ds.block.sel(step=0).item() == 0 and ds.block.sel(step=1).item() == 1
    assert ds.run.values.tolist() == [0, 1]
    assert ds.loop_time.values.tolist() == pytest.approx([0.0112322, 14.994])
    assert ds.loop_steps.values.tolist() == [1, 99999]
    assert ds.loop_atoms.values.tolist() == [13, 827]
    neigh = ds.time_breakdown.sel(task="Neigh").values.tolist()
    assert neigh == pytest.approx([0.00211324, 3.52261])
    assert ds.timestep.values.tolist() == [1e-5, 1e-5]
    np.testing.assert_allclose(ds.time.values, ds.step.values * 1e-5)
    assert ds.time.attrs["units"] == "s"
    assert ds.sizes["message"] == 0


def test_run_boundary_row_comes_from_later_run(data_dir):
    ds = read_log(data_dir / "contacts" / "log.newModels")
    assert ds.block.sel(step=5000).item() == 1
    assert ds.loop_steps.sel(run=1).item() == 45000
    assert ds.first_step.values.tolist() == [0, 5000]
    assert ds.last_step.values.tolist() == [5000, 50000]
    assert ds.rke.sel(step=1000).item() == pytest.approx(2.899229e-05)
    assert bool((ds.step.diff("step") > 0).all())


def test_timestep_from_real_log(data_dir):
    assert timestep_from_log(data_dir / "contacts" / "log.chute_wear") == 1e-5


def test_timestep_changes_between_runs(tmp_path):
    text = (
        "timestep 0.001\nrun 10\n"
        + HEADER
        + "Step Atoms\n0 10\n10 10\n"
        + LOOP.format(n=10)
        + "timestep ${dt}\ntimestep 0.01\nrun 10\n"
        + HEADER
        + "Step Atoms\n10 10\n20 10\n"
        + LOOP.format(n=10)
    )
    log = tmp_path / "log.liggghts"
    log.write_text(text)
    with pytest.warns(UserWarning, match="timestep changes"):
        assert timestep_from_log(log) is None
    ds = read_log(log)
    assert ds.timestep.values.tolist() == [0.001, 0.01]
    # 10 steps of 1 ms, then 10 steps of 10 ms
    np.testing.assert_allclose(ds.time.values, [0.0, 0.01, 0.11])


def test_no_timestep(tmp_path):
    log = tmp_path / "log.liggghts"
    log.write_text("run 10\n" + HEADER + "Step Atoms\n0 10\n")
    assert timestep_from_log(log) is None
    assert "time" not in read_log(log).coords


def test_warnings_and_info_lines(tmp_path):
    text = (
        "timestep 1e-5\nrun 2000\n" + HEADER + "Step Atoms KinEng\n0 0 0\n"
        "INFO: Particle insertion ins: inserted 10 particle templates\n"
        " - a total of 10 particle templates inserted so far.\n"
        "WARNING: Particle lost (fix_wall.cpp:10)\n"
        "1000 10 0.5\n2000 10 0.25\n" + LOOP.format(n=2000)
    )
    log = tmp_path / "log.liggghts"
    log.write_text(text)
    ds = read_log(log)
    assert ds.step.values.tolist() == [0, 1000, 2000]
    assert ds.message_text.values.tolist() == ["WARNING: Particle lost (fix_wall.cpp:10)"]
    assert ds.message_line.values.tolist() == [8]


def test_run_that_fails_in_setup(tmp_path):
    text = (
        "run 10\n"
        + HEADER
        + "Step Atoms\n0 1\n10 1\n"
        + LOOP.format(n=10)
        + "run 10\n"
        + HEADER
        + "ERROR: Lost atoms: original 1 current 0 (thermo.cpp:389)\n"
    )
    log = tmp_path / "log.liggghts"
    log.write_text(text)
    ds = read_log(log)
    assert ds.step.values.tolist() == [0, 10] and ds.sizes["run"] == 1
    assert ds.message_text.values.tolist()[0].startswith("ERROR: Lost atoms")


def test_columns_change_between_runs(tmp_path):
    text = (
        "run 1\n"
        + HEADER
        + "Step Atoms KinEng\n0 0 0\n1 5 0.5\n"
        + LOOP.format(n=1)
        + "run 1\n"
        + HEADER
        + "Step Atoms Volume\n1 5 2.0\n2 5 2.0\n"
        + LOOP.format(n=1)
    )
    log = tmp_path / "log.liggghts"
    log.write_text(text)
    ds = read_log(log)
    assert ds.Atoms.dtype == np.int64
    np.testing.assert_array_equal(ds.KinEng.values, [0.0, np.nan, np.nan])
    np.testing.assert_array_equal(ds.Volume.values, [np.nan, 2.0, 2.0])


def test_duplicate_truncated_names_are_renamed(tmp_path):
    log = tmp_path / "log.liggghts"
    log.write_text("run 1\n" + HEADER + "Step heattran heattran\n0 1 2\n")
    with pytest.warns(UserWarning, match="appears twice"):
        ds = read_log(log)
    assert ds["heattran_2"].item() == 2


def test_incomplete_last_row_is_dropped_with_warning(tmp_path):
    log = tmp_path / "log.liggghts"
    log.write_text("run 100\n" + HEADER + "Step Atoms KinEng\n0 0 0\n1000 10 0.5\n2000 1")
    with pytest.warns(UserWarning, match="incomplete"):
        ds = read_log(log)
    assert ds.step.values.tolist() == [0, 1000]
    assert np.isnan(ds.loop_time.item())


def test_netcdf_round_trip(data_dir, tmp_path):
    ds = read_log(data_dir / "contacts" / "log.chute_wear")
    ds.to_netcdf(tmp_path / "log.nc")
    # the backend class itself, so that no other installed engine is loaded
    with xr.open_dataset(tmp_path / "log.nc", engine=xr.backends.NetCDF4BackendEntrypoint) as back:
        xr.testing.assert_identical(back.load(), ds)


def test_public_name():
    assert granxr.read_log is read_log


def _bad_logs(data_dir_path):
    manifest = json.loads((data_dir_path / "bad" / "manifest.json").read_text())
    return sorted(k for k, v in manifest["cases"].items() if v["kind"] == "log")


@pytest.mark.parametrize("name", _bad_logs(DATA))
def test_bad_logs_raise_naming_the_file(name):
    path = DATA / "bad" / name
    with pytest.raises(LogFormatError, match=re.escape(str(path))):
        read_log(path)


def test_bad_log_seed_reads():
    ds = read_log(DATA / "bad" / "log" / "log.seed.liggghts")
    assert ds.Atoms.values.tolist() == [0, 100, 200]
