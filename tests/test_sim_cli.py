"""granxr run / sweep / ingest on the command line."""

import argparse

import pytest

from granxr.cli import main
from granxr.simulation.cli import parse_param
from granxr.simulation.scene import example_scene


def test_parse_param():
    assert parse_param("dt=1e-6,2e-6") == ("dt", [1e-6, 2e-6])
    assert parse_param("species[0].material=glass,steel") == (
        "species[0].material",
        ["glass", "steel"],
    )
    with pytest.raises(argparse.ArgumentTypeError):
        parse_param("nothing")


def test_commands_are_registered(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for command in ("run", "sweep", "ingest"):
        assert command in out


@pytest.mark.liggghts
def test_run_and_sweep_from_toml(tmp_path, capsys):
    toml = example_scene().save(tmp_path / "scene.toml")
    assert main(["run", str(toml), "--workdir", str(tmp_path / "one"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "post/particles_fill.dump" in out
    assert (tmp_path / "one" / "log.liggghts").exists()

    args = ["sweep", str(toml), "--param", "species[0].material.friction=0.2,0.6",
            "--root", str(tmp_path / "runs"), "--no-progress"]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "friction=0.2  ok" in out and "2 of 2 runs ok" in out
    assert main(args) == 0
    assert "cached" in capsys.readouterr().out
    # a value LIGGGHTS rejects: a failed run gives exit status 1 and its error
    bad = ["sweep", str(toml), "--param", "thermo_every=100,1000000000000",
           "--root", str(tmp_path / "bad"), "--no-progress"]  # fmt: skip
    assert main(bad) == 1
    out = capsys.readouterr().out
    assert "1 of 2 runs ok" in out and "ERROR" in out


def test_bad_scene_file(tmp_path, capsys):
    (tmp_path / "s.toml").write_text("not toml [")
    assert main(["run", str(tmp_path / "s.toml")]) == 1
    assert "s.toml" in capsys.readouterr().err


def test_a_missing_scene_file_is_one_line_not_a_traceback(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    for command in (["run", str(missing)], ["sweep", str(missing), "--param", "seed=1,2"]):
        assert main(command) == 1
        err = capsys.readouterr().err
        assert err.splitlines() == [f"granxr: error: {missing}: No such file or directory"]


def test_python_dash_m_granxr(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "granxr", "run", "missing.toml"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert done.stderr.strip() == "granxr: error: missing.toml: No such file or directory"
    version = subprocess.run([sys.executable, "-m", "granxr", "--version"], capture_output=True,
                             text=True, timeout=60)  # fmt: skip
    assert version.returncode == 0 and version.stdout.startswith("granxr ")
