"""Read ``log.liggghts`` files: thermo output, timestep, loop times, warnings.

A LIGGGHTS log echoes the input deck and, for every ``run`` command, prints a
thermo header (names stripped of ``c_``/``f_`` and cut to 8 characters), the
thermo rows (with ``INFO:`` insertion messages between them) and a
``Loop time of ...`` line followed by the Pair/Neigh/Comm/Outpt/Other table.

:func:`read_log` gives one Dataset whose rows are indexed by ``step`` (what
``ds.sel(step=5000)`` and ``ds.KinEng.plot()`` want), with a ``block(step)``
coordinate giving the run block of each row, and per-run variables on a ``run``
dimension (``run`` = block index). :func:`timestep_from_log` only finds the timestep size.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Iterator

import numpy as np
import xarray as xr

from granxr.errors import LogFormatError

__all__ = ["read_log", "timestep_from_log", "units_from_log"]

_TIMESTEP = re.compile(r"^\s*timestep\s+(\S+)")
_UNITS = re.compile(rb"^[ \t]*units[ \t]+([A-Za-z]\w*)[ \t]*(?:#[^\n]*)?\r?$", re.MULTILINE)
_LOOP = re.compile(
    r"^Loop time of\s+(\S+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms"
)
_BREAKDOWN = re.compile(r"^(\w+)\s+time \(%\) =\s+(\S+)\s+\((\S+)\)")
_MEMORY = ("Memory usage per processor", "Per MPI rank memory")
_SKIP_PREFIXES = ("INFO:", " - ", "WARNING:")
_INT = re.compile(r"^[+-]?\d+$")
_INSERTED = re.compile(
    r"^INFO: Particle insertion (\S+): inserted (\d+) particle templates .*at step (\d+)"
)


def _lines(path: str | os.PathLike) -> Iterator[tuple[int, str]]:
    with open(path, encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            yield number, line.rstrip("\n")


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _timestep_settings(path: str | os.PathLike) -> list[float]:
    """Numeric values of every echoed ``timestep`` command, in order.

    An echoed ``timestep ${dt}`` is followed by its substituted copy, so the
    non-numeric one is skipped.
    """
    values = []
    for _, line in _lines(path):
        match = _TIMESTEP.match(line)
        if match:
            value = _float(match.group(1))
            if value is not None:
                values.append(value)
    return values


def timestep_from_log(path: str | os.PathLike) -> float | None:
    """Return the timestep size (seconds in ``units si``) set in a LIGGGHTS log.

    Parameters
    ----------
    path : str or path-like
        The ``log.liggghts`` file.

    Returns
    -------
    float or None
        The value of the ``timestep`` command, or ``None`` when the log sets
        none, or when it sets different values (then ``time = step * dt`` would
        be wrong, and a ``UserWarning`` says so).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> log = pathlib.Path(tempfile.mkdtemp()) / "log.liggghts"
    >>> _ = log.write_text("units si\\ntimestep ${dt}\\ntimestep 1e-05\\nrun 10\\n")
    >>> timestep_from_log(log)
    1e-05
    """
    values = _timestep_settings(path)
    if not values:
        return None
    if len(set(values)) > 1:
        warnings.warn(
            f"{path}: the timestep changes between runs ({sorted(set(values))}); "
            "no single timestep size",
            UserWarning,
            stacklevel=2,
        )
        return None
    return values[0]


def units_from_log(path: str | os.PathLike) -> tuple[str, int] | None:
    """The ``units`` style a LIGGGHTS log (or input deck) sets, and its line.

    LIGGGHTS echoes the deck into its log, so ``units cgs`` there is the run's unit
    system. A ``units ${u}`` line (a variable) is not a style; LIGGGHTS echoes its
    substituted copy after it.

    Parameters
    ----------
    path : str or path-like
        A ``log.liggghts`` (any name) or an input deck.

    Returns
    -------
    (str, int) or None
        The style as written (``"si"``, ``"cgs"``, ``"micro"``, ``"lj"``, ...) and its
        one-based line; None when the file sets none (LIGGGHTS' default is ``lj``, and
        a run that starts with ``read_restart`` has the units of its restart file).

    Raises
    ------
    granxr.errors.UnitsError
        The file sets different styles (the message names both lines).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> log = pathlib.Path(tempfile.mkdtemp()) / "log.liggghts"
    >>> _ = log.write_text("units ${u}\\nunits\\tcgs\\nregion r block 0 1 0 1 0 1 units box\\n")
    >>> units_from_log(log)
    ('cgs', 2)
    """
    import mmap

    from granxr.errors import UnitsError

    found: tuple[str, int] | None = None
    with open(path, "rb") as fh:
        if os.fstat(fh.fileno()).st_size == 0:
            return None
        # one regex pass over the mapped bytes: a long log costs a scan, not a parse
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as text:
            for match in _UNITS.finditer(text):
                style = match.group(1).decode("ascii")
                if found is not None and style == found[0]:
                    continue
                number = text[: match.start()].count(b"\n") + 1
                if found is None:
                    found = (style, number)
                else:
                    raise UnitsError(
                        f"{os.fspath(path)}: sets different unit styles ('units {found[0]}' "
                        f"at line {found[1]}, 'units {style}' at line {number}); say which "
                        "one the files are in with source_units="
                    )
    return found


class _Block:
    """One run block: thermo header, rows and the loop-time summary."""

    def __init__(self, header: list[str], line: int, timestep: float) -> None:
        self.header = header
        self.line = line
        self.timestep = timestep
        self.rows: list[list[float]] = []
        self.integral = [True] * len(header)
        self.loop: tuple[float, int, int, int] | None = None
        self.breakdown: dict[str, float] = {}


def _dedupe(names: list[str], path, line: int) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        if name in seen:
            seen[name] += 1
            new = f"{name}_{seen[name]}"
            warnings.warn(
                f"{path} (line {line}): thermo column {name!r} appears twice "
                f"(names are cut to 8 characters); the second is read as {new!r}",
                UserWarning,
                stacklevel=3,
            )
            out.append(new)
        else:
            seen[name] = 1
            out.append(name)
    return out


def _parse(path) -> tuple[list[_Block], list[tuple[int, str]], str, list[tuple[str, int, int]]]:
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if b"\x00" in head:
        raise LogFormatError("binary or UTF-16 content, not a text log", path=str(path))
    blocks: list[_Block] = []
    messages: list[tuple[int, str]] = []
    insertions: list[tuple[str, int, int]] = []
    version = ""
    dt = math.nan
    block: _Block | None = None
    want_header = False
    in_breakdown = False
    after_info = False
    all_lines = list(_lines(path))
    last_number = all_lines[-1][0] if all_lines else 0

    for number, line in all_lines:
        stripped = line.strip()
        if number == 1 and stripped.startswith(("LIGGGHTS", "LAMMPS")):
            version = stripped
        if line.startswith(("WARNING", "ERROR")):
            messages.append((number, stripped))
        elif line.startswith("INFO: Particle insertion"):
            inserted = _INSERTED.match(line)
            if inserted:
                insertions.append((inserted.group(1), int(inserted.group(2)),
                                   int(inserted.group(3))))  # fmt: skip
        if block is None:
            match = _TIMESTEP.match(line)
            if match and _float(match.group(1)) is not None:
                dt = float(match.group(1))
            if line.startswith(_MEMORY):
                want_header = True
                continue
            if want_header:
                if not stripped or line.startswith(_SKIP_PREFIXES):
                    continue
                want_header = False
                if line.startswith("ERROR"):
                    continue  # the run stopped during its setup
                if stripped.startswith("-----"):
                    warnings.warn(
                        f"{path} (line {number}): thermo_style multi is not read; "
                        "this run block is skipped",
                        UserWarning,
                        stacklevel=3,
                    )
                    continue
                header = _dedupe(stripped.split(), path, number)
                block = _Block(header, number, dt)
                blocks.append(block)
                in_breakdown = False
                continue
            if in_breakdown and blocks:
                match = _BREAKDOWN.match(line)
                if match:
                    blocks[-1].breakdown[match.group(1)] = float(match.group(2))
                elif stripped.startswith("Nlocal"):
                    in_breakdown = False
            continue

        # inside a thermo block
        loop = _LOOP.match(line)
        if loop:
            block.loop = (
                float(loop.group(1)),
                int(loop.group(2)),
                int(loop.group(3)),
                int(loop.group(4)),
            )
            block = None
            in_breakdown = True
            continue
        if not stripped:
            continue
        if line.startswith(_SKIP_PREFIXES):
            after_info = True
            continue
        if line.startswith("ERROR"):
            block = None  # the run stopped here
            continue
        tokens = stripped.split()
        values = [_float(t) for t in tokens]
        if any(v is None for v in values):
            # a thermo row starts with a number; other text comes from fixes,
            # or continues an INFO message ("  6000 particles (mass ...)")
            if values[0] is None or after_info:
                continue
            bad = tokens[values.index(None)]
            raise LogFormatError(
                f"thermo row has a non-numeric value {bad!r}", path=str(path), line=number
            )
        after_info = False
        if len(values) != len(block.header):
            if number == last_number:
                warnings.warn(
                    f"{path} (line {number}): last thermo row is incomplete "
                    "(run still writing?); it is left out",
                    UserWarning,
                    stacklevel=3,
                )
                continue
            raise LogFormatError(
                f"thermo row has {len(values)} values, the header at line "
                f"{block.line} has {len(block.header)}",
                path=str(path),
                line=number,
            )
        block.rows.append(values)
        for k, token in enumerate(tokens):
            if block.integral[k] and not _INT.match(token):
                block.integral[k] = False
    return blocks, messages, version, insertions


def read_log(path: str | os.PathLike) -> xr.Dataset:
    """Read the thermo output, timesteps, loop times and warnings of a LIGGGHTS log.

    Parameters
    ----------
    path : str or path-like
        A ``log.liggghts`` (or ``log.lammps``) file.

    Returns
    -------
    xarray.Dataset
        - dimension ``step``: one row per thermo step, all run blocks in file
          order. A run starts by printing the step the previous run ended on;
          that repeated row is kept once, from the later run (the state after
          the commands between the runs). Coordinates ``step`` (int64),
          ``block(step)`` (index of the run block, the ``run`` coordinate of
          the per-run variables) and, when the timestep size is known,
          ``time(step)`` in seconds (summed run by run, so a changed
          ``timestep`` between runs is honoured).
        - one variable per thermo column, named as in the header (``Atoms``,
          ``KinEng``, ``1``, ``cad[1]``, ``Volume``, ...); integer columns
          (``Atoms``) are int64 when present in every block, else float64
          with NaN where a block lacks the column.
        - dimension ``run``: ``timestep(run)`` (the ``timestep`` in effect),
          ``first_step(run)``, ``last_step(run)``, ``loop_time(run)`` (s),
          ``nprocs(run)``, ``loop_steps(run)``, ``loop_atoms(run)`` and
          ``time_breakdown(run, task)`` (Pair, Neigh, Comm, Outpt, Other, s).
          A run that stopped without a ``Loop time`` line has NaN / -1 there.
        - dimension ``message``: ``message_text(message)``, the text of each
          ``WARNING``/``ERROR`` line and ``message_line(message)``.
        - dimension ``insertion``: one entry per ``INFO: Particle insertion <fix>:
          inserted N particle templates ... at step S`` line: ``insertion_fix``,
          ``insertion_count`` (N) and ``insertion_step`` (S).

    Raises
    ------
    granxr.errors.LogFormatError
        When a thermo row does not match its header (file and line named),
        or when the file holds no thermo output at all.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> text = '''timestep 1e-05
    ... run 2000
    ... Memory usage per processor = 4.8 Mbytes
    ...     Step    Atoms         KinEng
    ...        0        0              0
    ... INFO: Particle insertion ins: inserted 10 particle templates (mass 1e-05) at step 1
    ...     1000       10          0.05
    ...     2000       10          0.06
    ... Loop time of 0.5 on 1 procs for 2000 steps with 10 atoms
    ... '''
    >>> log = pathlib.Path(tempfile.mkdtemp()) / "log.liggghts"
    >>> _ = log.write_text(text)
    >>> ds = read_log(log)
    >>> ds.KinEng.sel(step=2000).item()
    0.06
    >>> ds.time.values.tolist()
    [0.0, 0.01, 0.02]
    >>> int(ds.insertion_count.sum()), ds.insertion_step.values.tolist()
    (10, [1])
    """
    blocks, messages, version, insertions = _parse(path)
    blocks = [b for b in blocks if b.rows or b.loop is not None]
    if not blocks:
        raise LogFormatError("no thermo output found", path=str(path))

    # rows, with the step repeated at a run boundary kept from the later run
    steps: list[int] = []
    run_of_row: list[int] = []
    rows_per_block: list[list[list[float]]] = []
    for r, block in enumerate(blocks):
        step_col = _step_column(block.header)
        rows = block.rows
        if steps and rows and step_col is not None and int(rows[0][step_col]) == steps[-1]:
            steps.pop()
            run_of_row.pop()
            rows_per_block[-1] = rows_per_block[-1][:-1]
        rows_per_block.append(rows)
        for row in rows:
            steps.append(int(row[step_col]) if step_col is not None else len(steps))
            run_of_row.append(r)

    step = np.asarray(steps, dtype=np.int64)
    run_index = np.asarray(run_of_row, dtype=np.int64)
    if step.size > 1 and np.any(np.diff(step) <= 0):
        warnings.warn(
            f"{path}: thermo steps are not increasing (reset_timestep?); "
            "the step index has repeated values",
            UserWarning,
            stacklevel=2,
        )

    # thermo columns: union over blocks, in first-seen order
    names: list[str] = []
    for block in blocks:
        names += [n for n in block.header if n != "Step" and n not in names]
    data_vars = {}
    for name in names:
        column = np.full(step.size, np.nan)
        integral, everywhere = True, True
        start = 0
        for block, rows in zip(blocks, rows_per_block, strict=True):
            n = len(rows)
            if name in block.header:
                k = block.header.index(name)
                if n:
                    column[start : start + n] = np.asarray(rows, dtype=float)[:, k]
                integral &= block.integral[k]
            elif n:
                everywhere = False
            start += n
        values = column.astype(np.int64) if (integral and everywhere) else column
        data_vars[name] = ("step", values, {"long_name": f"thermo output {name}"})

    coords = {
        "step": ("step", step),
        "block": ("step", run_index, {"long_name": "run block of the row (see dim run)"}),
        "run": ("run", np.arange(len(blocks), dtype=np.int64)),
    }
    dts = np.asarray([b.timestep for b in blocks])
    if step.size and np.all(np.isfinite(dts)):
        coords["time"] = ("step", _time(step, run_index, blocks), {"units": "s"})

    tasks = ["Pair", "Neigh", "Comm", "Outpt", "Other"]
    for block in blocks:
        tasks += [t for t in block.breakdown if t not in tasks]
    loops = [b.loop or (math.nan, -1, -1, -1) for b in blocks]
    first = [_block_steps(b)[0] if b.rows else -1 for b in blocks]
    last = [_block_steps(b)[-1] if b.rows else -1 for b in blocks]
    data_vars.update(
        timestep=("run", dts, {"units": "s", "long_name": "timestep size"}),
        first_step=("run", np.asarray(first, dtype=np.int64)),
        last_step=("run", np.asarray(last, dtype=np.int64)),
        loop_time=("run", np.asarray([x[0] for x in loops]), {"units": "s"}),
        nprocs=("run", np.asarray([x[1] for x in loops], dtype=np.int64)),
        loop_steps=("run", np.asarray([x[2] for x in loops], dtype=np.int64)),
        loop_atoms=("run", np.asarray([x[3] for x in loops], dtype=np.int64)),
        time_breakdown=(
            ("run", "task"),
            np.asarray([[b.breakdown.get(t, math.nan) for t in tasks] for b in blocks]),
            {"units": "s", "long_name": "loop time per task"},
        ),
        message_text=("message", np.asarray([m for _, m in messages], dtype=str)),
        message_line=("message", np.asarray([n for n, _ in messages], dtype=np.int64)),
        insertion_fix=("insertion", np.asarray([f for f, _, _ in insertions], dtype=str)),
        insertion_count=(
            "insertion",
            np.asarray([n for _, n, _ in insertions], dtype=np.int64),
            {"long_name": "particles inserted"},
        ),
        insertion_step=("insertion", np.asarray([t for _, _, t in insertions], dtype=np.int64)),
    )
    coords["task"] = ("task", np.asarray(tasks, dtype=str))
    attrs = {"source": os.fspath(path), "format": "liggghts-log"}
    if version:
        attrs["program"] = version
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def _step_column(header: list[str]) -> int | None:
    return header.index("Step") if "Step" in header else None


def _block_steps(block: _Block) -> list[int]:
    k = _step_column(block.header)
    return [int(row[k]) if k is not None else n for n, row in enumerate(block.rows)]


def _time(step: np.ndarray, run_index: np.ndarray, blocks: list[_Block]) -> np.ndarray:
    """Elapsed time of each row, summed run by run (the timestep may change)."""
    time = np.empty(step.size)
    end_time, end_step = None, None
    for r, block in enumerate(blocks):
        if not block.rows:
            continue
        steps = _block_steps(block)
        if end_time is None:
            start_time = steps[0] * block.timestep
        else:
            start_time = end_time + (steps[0] - end_step) * block.timestep
        mask = run_index == r
        time[mask] = start_time + (step[mask] - steps[0]) * block.timestep
        end_time = start_time + (steps[-1] - steps[0]) * block.timestep
        end_step = steps[-1]
    return time
