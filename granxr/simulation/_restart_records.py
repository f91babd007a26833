"""The records of a run and its parts: the parts list, the scene (with every continuation's
stage), the stage ends, the segment directories, and logs a kill may have cut.

Shared by :mod:`granxr.simulation.restart` and the modules it re-exports from.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

from granxr.errors import SimulationError
from granxr.simulation.runner import PARTS
from granxr.simulation.scene import Scene, Stage, load_scene


def _parts(workdir: Path) -> list[dict[str, Any]]:
    try:
        parts = json.loads((workdir / PARTS).read_text())
    except OSError:
        return []
    except ValueError:
        raise SimulationError(f"{workdir / PARTS}: damaged parts record") from None
    return parts if isinstance(parts, list) else []


def _scene(workdir: Path) -> Scene:
    path = workdir / "scene.toml"
    if not path.is_file():
        raise SimulationError(f"{workdir} has no scene.toml: only runs made from a Scene "
                              "can be continued or resumed")  # fmt: skip
    return load_scene(path)


def _full_scene(workdir: Path) -> Scene:
    """The run's scene with every continuation's stage appended (what has been asked)."""
    scene = _scene(workdir)
    extra = tuple(Stage(**p["stage"]) for p in _parts(workdir) if p.get("stage"))
    return scene.replace(stages=scene.stages + extra) if extra else scene


def _stage_ends(scene: Scene) -> dict[str, int]:
    ends, step = {}, 0
    for name, stage in zip(scene.stage_names(), scene.stages, strict=True):
        step += stage.steps
        ends[name] = step
    return ends


def _segment_dirs(workdir: Path) -> list[Path]:
    return [workdir, *(workdir / p["dir"] for p in _parts(workdir))]


_CUT_LOG_LOCK = threading.Lock()


def _read_cut_log(path: Path):
    """:func:`granxr.read_log` of a log whose last row a kill may have cut (that row is left
    out, without read_log's warning: expected here). ``warnings.catch_warnings`` changes the
    process's filters, so threads (a sweep resumes runs side by side) take turns here: one
    thread leaving it would otherwise drop the filter of another still inside."""
    import warnings

    from granxr.io.log import read_log

    with _CUT_LOG_LOCK, warnings.catch_warnings():
        warnings.filterwarnings("ignore", ".*last thermo row is incomplete", UserWarning)
        return read_log(path)
