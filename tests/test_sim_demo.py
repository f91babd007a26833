"""granxr demo: with LIGGGHTS, and with the bundled sample."""

import pytest
import xarray as xr

from granxr import demo
from granxr.cli import main


def _check(out, capsys):
    printed = capsys.readouterr().out
    for name in ("demo.nc", "overlap_histogram.png", "kinetic_energy.png", "snapshot.png"):
        assert (out / name).stat().st_size > 1000
        assert str(out / name) in printed
    return xr.open_datatree(out / "demo.nc"), printed


def test_demo_without_liggghts_uses_the_bundled_sample(tmp_path, capsys):
    assert demo.sample_files()["particles"].stat().st_size < 300_000
    assert main(["demo", "--out", str(tmp_path), "--no-liggghts"]) == 0
    tree, printed = _check(tmp_path, capsys)
    assert "bundled real LIGGGHTS sample" in printed
    assert tree["particles"].sizes["particle"] == 338


@pytest.mark.liggghts
def test_demo_with_liggghts(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    tree, printed = _check(tmp_path, capsys)
    assert "LIGGGHTS finished" in printed
    assert tree["particles"].sizes["particle"] == 400
    assert tree["contacts"].sizes["contact"] > 0
    assert (tmp_path / "run" / "log.liggghts").exists()
