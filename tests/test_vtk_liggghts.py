"""End to end: LIGGGHTS writes VTK and text dumps of one run; both read the same."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import granxr

DATA = Path(__file__).parent / "data" / "vtk"


@pytest.mark.liggghts
def test_fresh_liggghts_run_vtk_equals_text_dump(tmp_path):
    shutil.copy(DATA / "triclinic/in.tric", tmp_path / "in.tric")
    (tmp_path / "post").mkdir()
    proc = subprocess.run(
        ["liggghts", "-in", "in.tric", "-log", "log.liggghts"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout[-2000:]
    text = granxr.open_trajectory(tmp_path / "post/dump.tric")
    for pattern in ("tric_*.vtk", "tric_*.vtu"):
        vtk = granxr.open_trajectory(str(tmp_path / "post" / pattern))
        assert vtk.timestep.values.tolist() == text.timestep.values.tolist() == [0, 50, 100]
        for name in ("x", "y", "z", "vz", "radius"):
            np.testing.assert_allclose(
                vtk[name].values,
                text[name].values,
                rtol=6e-6,
                atol=1e-12,
                err_msg=f"{pattern} {name}",
            )
        np.testing.assert_allclose(vtk.box_tilt.values, text.box_tilt.values, rtol=1e-6)
        assert float(vtk.time[-1]) == pytest.approx(100 * 1e-5)  # dt from the new log
