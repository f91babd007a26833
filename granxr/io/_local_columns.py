"""Column layouts of ``compute pair/gran/local`` and ``wall/gran/local``.

The recognition half of :mod:`granxr.io.local`: what column ``c_ID[k]`` of a
``dump local`` means for a set of compute keywords (the table in
:mod:`granxr.io.local`), the computes and dumps of an input deck, and the
layout guessed from the column count when there is neither deck nor keywords.
The reader, :func:`granxr.io.local.open_contacts`, turns the columns into a
Dataset.
"""

from __future__ import annotations

import fnmatch
import os
import re
import shlex
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from granxr.errors import LocalFormatError

__all__ = ["contact_layout", "ALL_KEYWORDS", "DEFAULT_KEYWORDS"]

# the order LIGGGHTS writes the groups in, whatever the order of the keywords
ALL_KEYWORDS = (
    "pos",
    "vel",
    "id",
    "force",
    "force_normal",
    "force_tangential",
    "torque",
    "history",
    "contactArea",
    "delta",
    "heatFlux",
)
# what a compute with no keywords writes (compute_pair_gran_local.cpp: fn, ft,
# delta and heat flux only on request)
DEFAULT_KEYWORDS = ("pos", "vel", "id", "force", "torque", "history", "contactArea")
# columns per group; None = history, whose length depends on the model
GROUP_SIZE = {
    "pos": 6,
    "vel": 6,
    "id": 3,
    "force": 3,
    "force_normal": 3,
    "force_tangential": 3,
    "torque": 3,
    "history": None,
    "contactArea": 1,
    "delta": 1,
    "heatFlux": 1,
}
# what each column of a group means: (variable, component or None)
VEC = ("x", "y", "z")
PAIR_NAMES = {
    "pos": [("position_i", c) for c in VEC] + [("position_j", c) for c in VEC],
    "vel": [("velocity_i", c) for c in VEC] + [("velocity_j", c) for c in VEC],
    "id": [("i", None), ("j", None), ("periodic", None)],
}
WALL_NAMES = {
    "pos": [("contact_point", c) for c in VEC] + [("position_i", c) for c in VEC],
    "vel": [("velocity_wall", c) for c in VEC] + [("velocity_i", c) for c in VEC],
    "id": [("wall", None), ("triangle", None), ("i", None)],
}
COMMON_NAMES = {
    "force": [("force", c) for c in VEC],
    "force_normal": [("force_normal", c) for c in VEC],
    "force_tangential": [("force_tangential", c) for c in VEC],
    "torque": [("torque", c) for c in VEC],
    "contactArea": [("contact_area", None)],
    "delta": [("overlap", None)],
    "heatFlux": [("heat_flux", None)],
}


# -- the compute layout --------------------------------------------------------


def contact_layout(
    keywords: Sequence[str] | str | None = None,
    *,
    kind: str = "pair",
    n_history: int = 3,
) -> list[tuple[str, str | None]]:
    """Meaning of each column of a ``pair/gran/local`` or ``wall/gran/local`` compute.

    Parameters
    ----------
    keywords : sequence of str or str, optional
        The compute keywords (``"pos id force"``); their order does not matter.
        ``None`` means a compute without keywords, which writes
        :data:`DEFAULT_KEYWORDS` (``pos vel id force torque history
        contactArea``: 25 columns with 3 history values).
    kind : {"pair", "wall"}
        ``compute pair/gran/local`` or ``compute wall/gran/local``.
    n_history : int
        Number of history values (3 for ``tangential history``).

    Returns
    -------
    list of (variable, component)
        Column ``k`` (1-based in the dump, ``c_ID[k]``) is entry ``k - 1``;
        ``component`` is ``"x"``/``"y"``/``"z"`` for vectors, an int index for
        history values, else ``None``.

    Examples
    --------
    >>> contact_layout("id force pos")[6:9]
    [('i', None), ('j', None), ('periodic', None)]
    >>> len(contact_layout()), len(contact_layout(ALL_KEYWORDS[:-1]))
    (25, 32)
    >>> len(contact_layout("pos vel id force", kind="wall"))
    18
    """
    if kind not in ("pair", "wall"):
        raise ValueError(f"kind must be 'pair' or 'wall', not {kind!r}")
    if keywords is None:
        keywords = DEFAULT_KEYWORDS
    elif isinstance(keywords, str):
        keywords = keywords.split()
    unknown = sorted(set(keywords) - set(GROUP_SIZE))
    if unknown:
        raise ValueError(f"unknown gran/local keyword(s) {unknown}; known: {list(GROUP_SIZE)}")
    names = {**COMMON_NAMES, **(PAIR_NAMES if kind == "pair" else WALL_NAMES)}
    names["history"] = [("history", k) for k in range(n_history)]
    layout: list[tuple[str, str | None]] = []
    for keyword in ALL_KEYWORDS:  # fixed order, whatever the keyword order
        if keyword in keywords:
            layout += names[keyword]
    return layout


def n_history(keywords: Sequence[str], n_columns: int) -> int:
    """History length from the total column count (3 for ``tangential history``)."""
    if "history" not in keywords:
        return 0
    fixed = sum(GROUP_SIZE[k] or 0 for k in keywords)
    return n_columns - fixed if n_columns > fixed else 3


# -- the input deck ------------------------------------------------------------


@dataclass
class Compute:
    kind: str  # "pair" or "wall"; for any other compute its style ("multisphere", ...)
    keywords: tuple[str, ...] | None


CONTACT_STYLES = ("pair/gran/local", "wall/gran/local")
# a column of a compute: c_ID[k] (local array) or c_ID (local vector)
COMPUTE_COLUMN = re.compile(r"c_(\w+)(?:\[(\d+)\])?$")
PER_BODY = (
    "compute multisphere writes per-body (clump) data, one compute per property: xcm, vcm, "
    "omega, ... as c_ID[1..3], quat as c_ID[1..4], masstotal or id_multisphere as c_ID; "
    "one row per body, not per contact (open it with granxr.open_bodies)"
)


def deck_commands(deck: str | os.PathLike) -> list[list[str]]:
    text = Path(deck).read_text(encoding="utf-8", errors="replace")
    text = re.sub(r"&[ \t]*\n", " ", text)  # continuation lines
    commands = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            try:
                commands.append(shlex.split(line))
            except ValueError:
                commands.append(line.split())
    return commands


def computes_from_deck(deck) -> tuple[dict[str, Compute], list[list[str]]]:
    computes: dict[str, Compute] = {}
    dumps = []
    for words in deck_commands(deck):
        if words[0] == "compute" and len(words) >= 4 and words[3] not in CONTACT_STYLES:
            computes[words[1]] = Compute(words[3], tuple(words[4:]))
        elif words[0] == "compute" and len(words) >= 4:
            kws = tuple(w for w in words[4:] if w in GROUP_SIZE) or None
            unknown = [w for w in words[4:] if w not in GROUP_SIZE]
            if unknown:
                warnings.warn(
                    f"{deck}: compute {words[1]} has keyword(s) {unknown} that granxr does not "
                    "know; the columns may be misread",
                    UserWarning,
                    stacklevel=4,
                )
            computes[words[1]] = Compute(words[3].split("/")[0], kws)
        elif words[0] == "dump" and len(words) >= 6 and words[3] in ("local", "local/gran/vtk"):
            dumps.append(words)
    return computes, dumps


def compute_for_file(deck, path: str, columns: Sequence[str] | None) -> Compute | None:
    """The compute a file was written from, found by its column names or its dump command."""
    computes, dumps = computes_from_deck(deck)
    ids = {m.group(1) for c in columns or () if (m := COMPUTE_COLUMN.match(c))}
    if len(ids) == 1 and (cid := ids.pop()) in computes:
        return _contact_compute(deck, path, cid, computes[cid])
    name = os.path.basename(path)
    for words in dumps:
        pattern = os.path.basename(words[4]).replace("%", "*")
        if fnmatch.fnmatch(name, pattern):
            cid = words[5] if words[3] == "local/gran/vtk" else None
            if cid is None:
                m = COMPUTE_COLUMN.match(words[5])
                cid = m.group(1) if m else None
            if cid in computes:
                return _contact_compute(deck, path, cid, computes[cid])
    contact = [c for c in computes.values() if c.kind in ("pair", "wall")]
    if len(contact) == 1:
        return contact[0]
    return None


def _contact_compute(deck, path: str, cid: str, compute: Compute) -> Compute:
    """The compute, or a clear error when the deck says it is not a contact compute."""
    if compute.kind in ("pair", "wall"):
        return compute
    style = " ".join((compute.kind, *(compute.keywords or ())))
    why = f": {PER_BODY}" if compute.kind.startswith(("multisphere", "rigid")) else ""
    raise LocalFormatError(
        f"written from compute {cid} ({style}) of {deck}, not from pair/gran/local or "
        f"wall/gran/local: not a contact dump{why}",
        path=path,
    )


# -- without deck or keywords --------------------------------------------------


def guess_keywords(columns: Sequence[str], kind: str | None) -> tuple[str, tuple[str, ...]]:
    """Kind and keywords of a file read without deck or keywords, from its column count."""
    total = total_columns(columns)
    if kind in (None, "wall") and total == 18:
        return "wall", ("pos", "vel", "id", "force")  # what the tutorials use
    if total is not None and 22 <= total < 29:
        return kind or "pair", DEFAULT_KEYWORDS  # a compute without keywords
    return kind or "pair", ALL_KEYWORDS[:-1]  # all keywords but heatFlux: 29 + H columns


def layout_for_columns(
    columns: Sequence[str], kind: str, keywords: Sequence[str]
) -> list[tuple[str, str | None]]:
    """The compute layout a file with these columns is read with (history length from them)."""
    total = total_columns(columns)
    n_hist = 3 if total is None else n_history(keywords, total)
    return contact_layout(keywords, kind=kind, n_history=n_hist)


def check_contact_columns(
    path: str, columns: Sequence[str], *, kind: str, keywords: Sequence[str], guessed: bool
) -> None:
    """Refuse the columns of a ``dump local`` that no contact compute writes.

    A ``pair/gran/local`` or ``wall/gran/local`` compute is one local array:
    its columns are ``c_ID[k]`` of one compute ``ID``. Columns of several
    computes, or a local vector ``c_ID``, are what per-body ``compute
    multisphere`` dumps look like. Without deck and keywords (``guessed``)
    the layout is a guess, and a guess that would cut a 3-vector (four columns
    ``c_ID[1..4]``, a quaternion: ``position_i`` and the x of ``position_j``)
    is refused too; with a deck or keywords a subset of a vector is the user's
    choice and is read (NaN for the components not written).

    Raises
    ------
    granxr.errors.LocalFormatError
        Naming the file and what its columns are.

    Examples
    --------
    >>> check_contact_columns("pairs.local", ["index", "c_pgl[13]", "c_pgl[14]"],
    ...                       kind="pair", keywords=ALL_KEYWORDS[:-1], guessed=True)
    >>> quat = [f"c_msq[{k}]" for k in range(1, 5)]
    >>> check_contact_columns("bodies.local", quat, kind="pair",
    ...                       keywords=ALL_KEYWORDS[:-1], guessed=True)
    Traceback (most recent call last):
    ...
    granxr.errors.LocalFormatError: bodies.local: columns c_msq[1] ... c_msq[4] ...
    """
    found = [(m.group(1), m.group(2), c) for c in columns if (m := COMPUTE_COLUMN.match(c))]
    ids = list(dict.fromkeys(cid for cid, _, _ in found))
    if len(ids) > 1:
        raise LocalFormatError(
            f"columns of {len(ids)} computes ({', '.join(ids)}): a contact dump has the columns "
            f"of one pair/gran/local or wall/gran/local compute; {PER_BODY}",
            path=path,
        )
    vectors = [c for _, k, c in found if k is None]
    if vectors:
        raise LocalFormatError(
            f"column {vectors[0]} is a local vector (no [k]): pair/gran/local and "
            f"wall/gran/local always write arrays c_ID[k]; {PER_BODY}",
            path=path,
        )
    if not guessed or not found:
        return
    layout = layout_for_columns(columns, kind, keywords)
    parts: dict[str, list[str]] = {}
    for _, k, c in found:
        if int(k) <= len(layout) and layout[int(k) - 1][1] in VEC:
            parts.setdefault(layout[int(k) - 1][0], []).append(c)
    cut = {var: cols for var, cols in parts.items() if len(cols) < len(VEC)}
    if cut:
        var, cols = next(iter(cut.items()))
        quat = [int(k) for _, k, _ in found] == [1, 2, 3, 4]
        what = "a quaternion, " if quat else ""
        raise LocalFormatError(
            f"columns {found[0][2]} ... {found[-1][2]} do not fit a contact compute: read "
            f"without deck or keywords, {' '.join(cols)} would be only part of the vector "
            f"{var}. This looks like a per-body dump ({what}{PER_BODY}); for a subset of a "
            "pair/gran/local or wall/gran/local compute pass deck= or keywords=",
            path=path,
        )


def total_columns(columns: Sequence[str]) -> int | None:
    ks = [int(m.group(1)) for c in columns if (m := re.match(r"c_\w+\[(\d+)\]$", c))]
    return max(ks) if ks and sorted(ks) == list(range(1, max(ks) + 1)) else None
