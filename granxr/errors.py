"""Exceptions raised by granxr.

Every error about bad input names the file and, where it applies, the frame
and the line, so a user can open the file at the right place::

    DumpFormatError: traj.dump frame 7 (line 90233): expected 19 values, found 17

All classes subclass a built-in exception (``ValueError``, ``RuntimeError``,
``OSError``) so generic handlers keep working.
"""

from __future__ import annotations

__all__ = [
    "GranxrError",
    "FormatError",
    "DumpFormatError",
    "VTKFormatError",
    "STLFormatError",
    "LocalFormatError",
    "LogFormatError",
    "SceneError",
    "DeckValueError",
    "SimulationError",
    "SimulationTimeout",
    "SweepError",
    "ContactModelError",
    "ExportError",
    "QueryError",
    "ConcatError",
    "MissingVariableError",
    "UnitsError",
    "UnitsWarning",
]


class GranxrError(Exception):
    """Base class of every granxr exception."""


class FormatError(GranxrError, ValueError):
    """A file does not follow the format it claims to have.

    Parameters
    ----------
    message : str
        What is wrong.
    path : str, optional
        The file.
    frame : int, optional
        Zero-based frame index within the file (or series).
    line : int, optional
        One-based line number in the (decompressed) text.

    Examples
    --------
    >>> err = FormatError("expected 19 values, found 17", path="traj.dump", frame=7, line=90233)
    >>> str(err)
    'traj.dump frame 7 (line 90233): expected 19 values, found 17'
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        frame: int | None = None,
        line: int | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.frame = frame
        self.line = line
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.path is not None:
            where.append(self.path)
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        if self.line is not None:
            where.append(f"(line {self.line})")
        prefix = " ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message

    def __reduce__(self):  # picklable across dask processes
        return (
            _rebuild_format_error,
            (type(self), self.message, self.path, self.frame, self.line),
        )


def _rebuild_format_error(cls, message, path, frame, line):
    return cls(message, path=path, frame=frame, line=line)


class DumpFormatError(FormatError):
    """A LIGGGHTS/LAMMPS text or binary dump (``dump custom``, ``dump local``) is malformed."""


class VTKFormatError(FormatError):
    """A legacy or XML VTK file is malformed or of an unsupported kind."""


class STLFormatError(FormatError):
    """An STL file is malformed."""


class LocalFormatError(DumpFormatError):
    """A ``dump local`` contact file is malformed."""


class LogFormatError(FormatError):
    """A ``log.liggghts`` file is malformed."""


class SceneError(GranxrError, ValueError):
    """A simulation scene is invalid (checked on construction)."""


class DeckValueError(SceneError):
    """A value would be unsafe or invalid in a LIGGGHTS input deck."""


class SimulationError(GranxrError, RuntimeError):
    """LIGGGHTS exited with an error.

    Attributes
    ----------
    returncode : int or None
        The process exit code.
    log_tail : str
        The last lines of the LIGGGHTS output.
    workdir : str or None
        The run directory (kept, with its log).
    """

    def __init__(
        self,
        message: str,
        *,
        returncode: int | None = None,
        log_tail: str = "",
        workdir: str | None = None,
    ) -> None:
        self.returncode = returncode
        self.log_tail = log_tail
        self.workdir = workdir
        text = message
        if log_tail:
            text += "\n--- last lines of the LIGGGHTS output ---\n" + log_tail
        super().__init__(text)

    def __reduce__(self):
        return (
            _rebuild_sim_error,
            (type(self), self.args[0], self.returncode, self.log_tail, self.workdir),
        )


def _rebuild_sim_error(cls, text, returncode, log_tail, workdir):
    err = cls.__new__(cls)
    Exception.__init__(err, text)
    err.returncode, err.log_tail, err.workdir = returncode, log_tail, workdir
    return err


class SimulationTimeout(SimulationError):
    """LIGGGHTS ran past its timeout and was killed."""


class SweepError(GranxrError, RuntimeError):
    """Some runs of a parameter sweep failed (the others finished)."""


class ContactModelError(GranxrError, ValueError):
    """Invalid contact-model parameters."""


class ExportError(GranxrError, ValueError):
    """A Dataset cannot be written in the requested convention."""


class QueryError(GranxrError, ValueError):
    """A selection query string is not a condition over the Dataset's variables."""


class ConcatError(GranxrError, ValueError):
    """Particle Datasets cannot be concatenated (variables, frames or ids do not fit)."""


class MissingVariableError(GranxrError, KeyError, ValueError):
    """A Dataset lacks variables (or coordinates) an analysis needs.

    A ``KeyError`` (a failed lookup, like ``ds["radius"]``) and a ``ValueError``
    (bad input), so handlers of either keep working. Raised through
    ``granxr.analysis._frames.require_variables``.

    Parameters
    ----------
    what : str
        The analysis that needs them (``"packing_fraction"``).
    missing : sequence of str
        The names that are absent.
    available : sequence of str
        The names the Dataset has.
    path : str, optional
        The file(s) the Dataset was read from (its ``source`` attribute).
    hint : str, optional
        What else would do (``"or give cutoff="``).

    Examples
    --------
    >>> err = MissingVariableError("packing_fraction", ["radius"], ["x", "y", "z"],
    ...                            path="traj.dump")
    >>> str(err)
    "traj.dump: packing_fraction needs ['radius'] (missing); the Dataset has ['x', 'y', 'z']"
    >>> isinstance(err, KeyError) and isinstance(err, ValueError)
    True
    """

    def __init__(
        self,
        what: str,
        missing,
        available=(),
        *,
        path: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.what = what
        self.missing = [str(n) for n in missing]
        self.available = [str(n) for n in available]
        self.path = None if path is None else str(path)
        self.hint = hint
        text = f"{what} needs {self.missing} (missing)"
        if hint:
            text += f", {hint}"
        text += f"; the Dataset has {self.available}"
        if self.path is not None:
            text = f"{self.path}: {text}"
        super().__init__(text)

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])

    def __reduce__(self):
        return (
            _rebuild_missing,
            (type(self), self.what, self.missing, self.available, self.path, self.hint),
        )


def _rebuild_missing(cls, what, missing, available, path, hint):
    return cls(what, missing, available, path=path, hint=hint)


class OptionError(GranxrError, ValueError):
    """An unknown option name or an invalid value given to :class:`granxr.set_options`."""


class UnitsError(GranxrError, ValueError):
    """The unit system of a run's output is ambiguous or contradicted.

    For example, ``open_trajectory(..., source_units="si")`` on a dump whose LIGGGHTS log
    says ``units cgs``; the message names the files and the line.
    """


class UnitsWarning(UserWarning):
    """Variables that a unit conversion left as they were (no units, or units it cannot read).

    Issued with :func:`warnings.warn` by :func:`granxr.units.to_units`; the message names
    the variables. A warning, not an error: the other variables are converted.
    """
