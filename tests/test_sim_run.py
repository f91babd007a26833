"""run(): success, LIGGGHTS errors, MPI, timeouts that really kill."""

import os
import time
from pathlib import Path

import pytest

from granxr.errors import SimulationError, SimulationTimeout
from granxr.simulation.runner import DECK, is_complete, run
from granxr.simulation.scene import Stage, example_scene

pytestmark = pytest.mark.liggghts


def processes_in(workdir: Path) -> list[int]:
    """PIDs of processes whose current directory is ``workdir``."""
    pids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                if os.readlink(f"/proc/{entry}/cwd") == str(workdir):
                    pids.append(int(entry))
            except OSError:
                pass
    return pids


def test_run_scene(tmp_path):
    cwd = os.getcwd()
    result = run(example_scene(), tmp_path / "a", progress=False)
    assert os.getcwd() == cwd
    assert result.returncode == 0 and result.workdir == tmp_path / "a"
    assert (tmp_path / "a" / DECK).read_text() == example_scene().to_deck()
    assert (tmp_path / "a" / "scene.toml").exists()
    assert [p.name for p in result.files] == ["particles_fill.dump"]
    log = result.log
    assert int(log["Atoms"][-1]) == 50 and int(log["step"][-1]) == 3000
    assert is_complete(result.workdir, example_scene().to_deck())
    assert not is_complete(result.workdir, example_scene(seed=8).to_deck())
    text = result.files[0].read_text()
    assert text.count("ITEM: TIMESTEP") == 7


def test_run_deck_text_and_path_with_mpi(tmp_path):
    deck = example_scene().to_deck()
    r1 = run(deck, tmp_path / "text", nprocs=2, progress=False)
    assert int(r1.log["nprocs"][0]) == 2
    (tmp_path / "my.in").write_text(deck)
    r2 = run(tmp_path / "my.in", tmp_path / "path", progress=False)
    assert int(r2.log["Atoms"][-1]) == 50
    assert r2.outputs["particles"][0].name == "particles_fill.dump"


@pytest.mark.parametrize("nprocs", [1, 2])
def test_failing_deck_raises_with_liggghts_error_text(tmp_path, nprocs):
    deck = example_scene().to_deck().replace("pair_coeff * *", "pair_coeff * * bogus")
    with pytest.raises(SimulationError) as info:
        run(deck, tmp_path, nprocs=nprocs, progress=False)
    err = info.value
    assert not isinstance(err, SimulationTimeout)
    assert err.returncode != 0
    assert "ERROR: Incorrect args for pair coefficients" in str(err)
    assert "Incorrect args" in err.log_tail
    assert err.workdir == str(tmp_path)
    assert (tmp_path / "liggghts.out").exists()  # the output is kept
    assert not is_complete(tmp_path)


def test_unknown_command_error(tmp_path):
    deck = (
        example_scene()
        .to_deck()
        .replace("neigh_modify delay 0", "neigh_modify delay 0\nfrobnicate 1")
    )
    with pytest.raises(SimulationError, match="Unknown command"):
        run(deck, tmp_path, progress=False)


@pytest.mark.parametrize("nprocs", [1, 2])
def test_timeout_really_kills(tmp_path, nprocs):
    scene = example_scene(stages=(Stage("insert", 10**9),))
    start = time.monotonic()
    with pytest.raises(SimulationTimeout) as info:
        run(scene, tmp_path, nprocs=nprocs, timeout=1.5, progress=False)
    assert time.monotonic() - start < 10
    assert info.value.returncode == -9
    time.sleep(0.2)
    assert processes_in(tmp_path) == []
    assert not is_complete(tmp_path)


def test_progress_bar(tmp_path, capsys):
    run(example_scene(), tmp_path, progress=True)
    err = capsys.readouterr().err
    assert "3000/3000" in err


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError):
        run(example_scene(), tmp_path, nprocs=0)
    with pytest.raises(SimulationError, match="does not exist"):
        run(str(tmp_path / "missing.in"), tmp_path)
