"""The one path expander of granxr: a file, a ``*`` glob, a ``%`` pattern, a folder or a list.

Every opener turns its ``paths`` argument into files with :func:`expand`, so
they all follow one sort rule (:func:`sort_key`): files whose name holds a
timestep (the last integer of the name, extensions such as ``.vtk``, ``.h5``
or ``.gz`` left out) come first, in timestep order; the others follow in
natural order (``dump2`` before ``dump10``). A list keeps the order it is
given in (each pattern inside it is expanded and sorted).

Per-processor files: LIGGGHTS replaces a ``%`` in a dump file name by the
processor rank (``dump.%.*.txt`` -> ``dump.0.5000.txt``, ``dump.1.5000.txt``).
A ``%`` in the pattern marks such files (``merge=True``: frames with the same
timestep are one frame). A plain glob over such a set (``dump.*.txt``) is
recognised from the names (one integer field runs over 0..P-1 for every
value of the others) and flagged the same way (``per_processor=True``), so
a dump reader merges it exactly as the ``%`` pattern would, and a reader
without per-processor support refuses it.

Hidden files (``.dump.granxr-index.npz`` sidecars) never match.

Examples
--------
>>> import os, tempfile, pathlib
>>> folder = tempfile.mkdtemp()
>>> for name in ["dump.10000", "dump.5000", "dump.0"]:
...     _ = pathlib.Path(folder, name).write_text("x")
>>> [os.path.basename(f) for f in expand(os.path.join(folder, "dump.*")).files]
['dump.0', 'dump.5000', 'dump.10000']
"""

from __future__ import annotations

import glob
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Expanded", "expand", "sort_key", "step_from_name"]

_EXT = re.compile(r"\.[A-Za-z][A-Za-z0-9]*$")
_LAST_INT = re.compile(r"(\d+)(?!.*\d)")
_INTS = re.compile(r"\d+")


@dataclass(frozen=True)
class Expanded:
    """Files found by :func:`expand`.

    Attributes
    ----------
    files : list of str
        The files, in the order to read them.
    merge : bool
        The files are per-processor pieces: frames with the same timestep are
        one frame (a ``%`` pattern, or a glob recognised as one).
    per_processor : bool
        ``merge`` was recognised from the names of a plain glob (no ``%``).

    Examples
    --------
    >>> Expanded(["a"], False, False).files
    ['a']
    """

    files: list[str]
    merge: bool = False
    per_processor: bool = False


def step_from_name(path: str | os.PathLike) -> int | None:
    """The timestep in a file name: its last integer, extensions left out (``None`` if none).

    Examples
    --------
    >>> step_from_name("post/chute_005000.vtk"), step_from_name("run.h5"), step_from_name("d.5")
    (5000, None, 5)
    """
    name = os.path.basename(os.fspath(path))
    while (m := _EXT.search(name)) and m.start() > 0:
        name = name[: m.start()]
    m = _LAST_INT.search(name)
    return int(m.group(1)) if m else None


def _natural(text: str) -> list:
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", text)]


def sort_key(path: str | os.PathLike) -> tuple:
    """The one sort rule: timestep from the name when there is one, else natural order.

    Examples
    --------
    >>> sorted(["b_20.vtk", "b_3.vtk", "log", "b.vtk", "a_10.vtk"], key=sort_key)
    ['b_3.vtk', 'a_10.vtk', 'b_20.vtk', 'b.vtk', 'log']
    """
    text = os.fspath(path)
    step = step_from_name(text)
    return (step is None, step or 0, _natural(os.path.basename(text)), _natural(text))


def _per_processor(files: Sequence[str]) -> bool:
    """Whether the names look like LIGGGHTS ``%`` output: one field is the rank 0..P-1."""
    if len(files) < 2:
        return False
    names = [os.path.basename(f) for f in files]
    skeletons = {_INTS.sub("#", n) for n in names}
    if len(skeletons) != 1:
        return False
    fields = [tuple(int(t) for t in _INTS.findall(n)) for n in names]
    width = len(fields[0])
    if width < 2:
        return False
    for j in range(width):
        groups: dict[tuple, set] = {}
        for f in fields:
            groups.setdefault(f[:j] + f[j + 1 :], set()).add(f[j])
        ranks = {frozenset(g) for g in groups.values()}
        if len(ranks) == 1:
            only = next(iter(ranks))
            if len(only) >= 2 and only == frozenset(range(len(only))):
                return True
    return False


def _glob(pattern: str) -> list[str]:
    found = [f for f in glob.glob(pattern) if not os.path.basename(f).startswith(".")]
    return sorted((f for f in found if os.path.isfile(f)), key=sort_key)


def expand(paths, *, what: str = "file") -> Expanded:
    """Expand a path, ``*`` glob, ``%`` pattern, folder or list into files.

    Parameters
    ----------
    paths : path-like, str pattern or sequence of those
        ``"post/dump.chute"``, ``"post/dump.*.liggghts"``, ``"post/dump.%.*.txt"``,
        ``"post"`` (every visible file in the folder, sorted) or a list.
    what : str
        What the files are, for the error message (``"dump"``, ``"VTK file"``).

    Returns
    -------
    Expanded

    Raises
    ------
    FileNotFoundError
        Nothing matches (the message names the pattern).
    ValueError
        An empty list.

    Examples
    --------
    >>> import os, tempfile, pathlib
    >>> folder = tempfile.mkdtemp()
    >>> for step in (0, 1000):
    ...     for rank in (0, 1):
    ...         _ = pathlib.Path(folder, f"dump.{rank}.{step}.txt").write_text("x")
    >>> e = expand(os.path.join(folder, "dump.*.txt"))
    >>> e.merge, e.per_processor, len(e.files)
    (True, True, 4)
    >>> expand(os.path.join(folder, "dump.%.*.txt")).per_processor
    False
    """
    if isinstance(paths, (str, os.PathLike)):
        text = os.fspath(paths)
        if os.path.isdir(text):
            found = _glob(os.path.join(text, "*"))
            if not found:
                raise FileNotFoundError(f"no {what}s in the folder {text!r}")
            return Expanded(found, False, _per_processor(found))
        if os.path.exists(text):
            return Expanded([text])
        merge = "%" in os.path.basename(text)
        pattern = text.replace("%", "*") if merge else text
        if glob.has_magic(pattern):
            found = _glob(pattern)
            if not found:
                raise FileNotFoundError(f"no {what}s match {text!r}")
            if merge:
                return Expanded(found, True, False)
            detected = _per_processor(found)
            return Expanded(found, detected, detected)
        raise FileNotFoundError(f"no such {what}: {text}")
    items = list(paths)
    if not items:
        raise ValueError("no paths given")
    files: list[str] = []
    merge = detected = False
    for item in items:
        part = expand(item, what=what)
        files.extend(part.files)
        merge |= part.merge
        detected |= part.per_processor
    return Expanded(files, merge, detected)
