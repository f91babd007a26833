"""Scenes as plain data: parameter paths (``"species[0].radius.radius"``, for
:meth:`~granxr.simulation.scene.Scene.replace_path` and
:meth:`~granxr.simulation.scene.Scene.get_path`), dataclasses to plain ``dict``/``list``
values (:meth:`~granxr.simulation.scene.Scene.to_dict`) and TOML text (:func:`toml_dumps`,
re-exported by :mod:`granxr.simulation.scene`).

Examples
--------
>>> from granxr.simulation._scene_data import toml_dumps
>>> toml_dumps({"a": 1}).strip()
'a = 1'
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

from granxr.analysis.regions import Box, Cylinder
from granxr.errors import SceneError
from granxr.params import MATERIALS, Material
from granxr.simulation._validate import Region, region_table, scene_region
from granxr.simulation.meshes import Mesh

__all__ = ["toml_dumps"]


def _region_field(data: dict) -> dict:
    data = dict(data)
    if "region" in data:
        data["region"] = scene_region(data["region"], "insertion region")
    return data


_PATH_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?")


def _parse_path(path: str) -> list[tuple[str, int | None]]:
    tokens = []
    for part in str(path).split("."):
        m = _PATH_TOKEN.fullmatch(part)
        if not m:
            raise SceneError(f"invalid parameter path {path!r} (e.g. 'species[0].radius.radius')")
        tokens.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return tokens


def _height(region: Region) -> float:
    """The z extent of a box, the axial length of a cylinder (for the free-fall speed)."""
    if isinstance(region, Box):
        return float(region.hi[2] - region.lo[2])
    _, _, lo, hi = region.axis_bounds()
    return hi - lo


def _region_fields(region: Region) -> dict[str, Any]:
    # a region's parameters as paths see them: its TOML table, sequences as tuples
    table = region_table(region)
    del table["kind"]
    return {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}


def _get_field(obj: Any, name: str, path: str) -> Any:
    if isinstance(obj, (Box, Cylinder)):
        fields = _region_fields(obj)
        if name not in fields:
            raise SceneError(f"parameter path {path!r}: {type(obj).__name__} has no field "
                             f"{name!r} (fields: {', '.join(fields)})")  # fmt: skip
        return fields[name]
    if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
        raise SceneError(f"parameter path {path!r}: {type(obj).__name__} has no field {name!r}")
    return getattr(obj, name)


def _index(seq: Any, index: int, path: str) -> Any:
    if not isinstance(seq, tuple) or index >= len(seq):
        raise SceneError(f"parameter path {path!r}: index {index} out of range")
    return seq[index]


def _set_path(obj: Any, tokens: list[tuple[str, int | None]], value: Any, path: str) -> Any:
    (name, index), rest = tokens[0], tokens[1:]
    child = _get_field(obj, name, path)
    if index is not None:
        items = list(child) if isinstance(child, tuple) else None
        _index(child, index, path)
        items[index] = _set_path(items[index], rest, value, path) if rest else value
        new = tuple(items)
    else:
        if rest and child is None:
            raise SceneError(f"parameter path {path!r}: {name!r} is not set")
        new = _set_path(child, rest, value, path) if rest else value
    if isinstance(obj, Material):
        return obj.replace(**{name: new})
    if isinstance(obj, (Box, Cylinder)):
        return scene_region({**region_table(obj), name: new}, f"parameter path {path!r}")
    return dataclasses.replace(obj, **{name: new})


def _to_plain(obj: Any) -> Any:
    if isinstance(obj, Material):
        for name, m in MATERIALS.items():
            if m == obj:
                return name
        return obj.to_dict()
    if isinstance(obj, (Box, Cylinder)):
        return region_table(obj)
    if dataclasses.is_dataclass(obj):
        out: dict[str, Any] = {}
        kind = getattr(type(obj), "kind", None)
        if isinstance(kind, str) and "kind" not in {f.name for f in dataclasses.fields(obj)}:
            out["kind"] = kind
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is None:
                continue
            if isinstance(obj, Mesh) and f.name == "rotate":
                out["rotate"] = {"axis": list(value[0]), "angle": value[1]}
                continue
            out[f.name] = _to_plain(value)
        return out
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    if isinstance(obj, dict):  # Stage.motion: mesh name -> Motion
        return {k: _to_plain(v) for k, v in obj.items()}
    return obj


def toml_dumps(data: dict[str, Any]) -> str:
    """Serialise a :meth:`Scene.to_dict`-like ``dict`` as TOML (with :mod:`tomli_w`).

    Read back with :mod:`tomllib` (:func:`load_scene`).

    Raises
    ------
    SceneError
        For a value TOML cannot hold, or a non-finite number.

    Examples
    --------
    >>> print(toml_dumps({"a": 1, "b": {"c": "x"}}).strip())
    a = 1
    <BLANKLINE>
    [b]
    c = "x"
    """
    import tomli_w

    _check_finite(data)
    try:
        return tomli_w.dumps(data)
    except TypeError as exc:
        raise SceneError(f"cannot write the scene as TOML: {exc}") from None


def _check_finite(value: Any) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(f"cannot write non-finite number {value!r} to TOML")
    if isinstance(value, dict):
        for v in value.values():
            _check_finite(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            _check_finite(v)
