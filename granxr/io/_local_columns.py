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

__all__ = ["contact_layout", "ALL_KEYWORDS", "DEFAULT_KEYWORDS"]

# the order LIGGGHTS writes the groups in, whatever the order of the keywords
ALL_KEYWORDS = (
    "pos", "vel", "id", "force", "force_normal", "force_tangential",
    "torque", "history", "contactArea", "delta", "heatFlux",
)
# what a compute with no keywords writes (compute_pair_gran_local.cpp: fn, ft,
# delta and heat flux only on request)
DEFAULT_KEYWORDS = ("pos", "vel", "id", "force", "torque", "history", "contactArea")
# columns per group; None = history, whose length depends on the model
GROUP_SIZE = {
    "pos": 6, "vel": 6, "id": 3, "force": 3, "force_normal": 3, "force_tangential": 3,
    "torque": 3, "history": None, "contactArea": 1, "delta": 1, "heatFlux": 1,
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
    kind: str
    keywords: tuple[str, ...] | None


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
        if words[0] == "compute" and len(words) >= 4 and words[3] in (
            "pair/gran/local", "wall/gran/local"
        ):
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
    ids = {m.group(1) for c in columns or () if (m := re.match(r"c_(\w+)\[\d+\]$", c))}
    if len(ids) == 1 and (cid := ids.pop()) in computes:
        return computes[cid]
    name = os.path.basename(path)
    for words in dumps:
        pattern = os.path.basename(words[4]).replace("%", "*")
        if fnmatch.fnmatch(name, pattern):
            cid = words[5] if words[3] == "local/gran/vtk" else None
            if cid is None:
                m = re.match(r"c_(\w+)\[\d+\]$", words[5])
                cid = m.group(1) if m else None
            if cid in computes:
                return computes[cid]
    if len(computes) == 1:
        return next(iter(computes.values()))
    return None


# -- without deck or keywords --------------------------------------------------


def guess_keywords(columns: Sequence[str], kind: str | None) -> tuple[str, tuple[str, ...]]:
    """Kind and keywords of a file read without deck or keywords, from its column count."""
    total = total_columns(columns)
    if kind in (None, "wall") and total == 18:
        return "wall", ("pos", "vel", "id", "force")  # what the tutorials use
    if total is not None and 22 <= total < 29:
        return kind or "pair", DEFAULT_KEYWORDS  # a compute without keywords
    return kind or "pair", ALL_KEYWORDS[:-1]  # all keywords but heatFlux: 29 + H columns


def total_columns(columns: Sequence[str]) -> int | None:
    ks = [int(m.group(1)) for c in columns if (m := re.match(r"c_\w+\[(\d+)\]$", c))]
    return max(ks) if ks and sorted(ks) == list(range(1, max(ks) + 1)) else None
