"""Atomic writes: build a file or folder under a hidden temporary name beside the
target, then move it into place with one ``os.replace``.

A reader, a crash or a killed process never sees a half-written file under the
final name: it sees the old file (or none) until the rename, then the complete
new one. Whatever a killed writer leaves behind has a hidden name
(``.<name>.granxr-tmp-XXXXXXXX``) that no granxr reader picks up.

The finished file gets the mode a plain ``open(path, "w")`` would have given it
(``0o666 & ~umask``; folders ``0o777 & ~umask``) rather than the private 0600 /
0700 of :func:`tempfile.mkstemp` / :func:`tempfile.mkdtemp`. The umask is read
without changing it where the system allows (Linux: ``/proc/self/status``), so
other threads creating files meanwhile are not affected.

Private to granxr: writers use :func:`atomic_path` and :func:`atomic_folder`
(text files: :func:`write_atomic`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = [
    "TMP_TAG",
    "atomic_folder",
    "atomic_path",
    "current_umask",
    "default_dir_mode",
    "default_file_mode",
    "write_atomic",
]

TMP_TAG = ".granxr-tmp-"  # in every temporary name: ".<name>.granxr-tmp-XXXXXXXX"
_OLD_TAG = ".granxr-old-"  # an old folder moved aside during atomic_folder's swap
_PROC_STATUS = "/proc/self/status"  # has a "Umask:" line since Linux 4.7
_UMASK_LOCK = threading.Lock()


# ------------------------------------------------------------------- modes


def _umask_from_proc() -> int | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        with open(_PROC_STATUS, encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return None


def current_umask() -> int:
    """The process umask, read without changing it where possible.

    On Linux it is read from ``/proc/self/status``. Elsewhere (or on old
    kernels) the only way is to set a umask and put the old one back; that is
    done under a module lock, with the private ``0o077`` as the value set
    meanwhile, so a file another thread creates in that instant is at worst too
    private, never too open.

    Returns
    -------
    int
        The umask, e.g. ``0o022``.

    Examples
    --------
    >>> import os
    >>> old = os.umask(0o027)
    >>> oct(current_umask())
    '0o27'
    >>> _ = os.umask(old)
    """
    mask = _umask_from_proc()
    if mask is not None:
        return mask
    with _UMASK_LOCK:
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


def default_file_mode() -> int:
    """Mode a new file gets from a plain ``open(path, "w")``: ``0o666 & ~umask``.

    Examples
    --------
    >>> import os
    >>> old = os.umask(0o022)
    >>> oct(default_file_mode())
    '0o644'
    >>> _ = os.umask(old)
    """
    return 0o666 & ~current_umask()


def default_dir_mode() -> int:
    """Mode a new folder gets from a plain ``os.mkdir(path)``: ``0o777 & ~umask``.

    Examples
    --------
    >>> import os
    >>> old = os.umask(0o077)
    >>> oct(default_dir_mode())
    '0o700'
    >>> _ = os.umask(old)
    """
    return 0o777 & ~current_umask()


# ------------------------------------------------------------------- files


def refuse_existing(path: str | os.PathLike, overwrite: bool) -> None:
    """Raise :class:`FileExistsError` naming ``path`` if it exists (a dangling symlink
    too) and ``overwrite`` is false: the one existing-target rule of the writers.

    :func:`atomic_path` applies it; a writer calls it too when it wants to refuse
    before doing expensive work.

    Examples
    --------
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> refuse_existing(folder, overwrite=True)
    >>> refuse_existing(folder, overwrite=False)
    Traceback (most recent call last):
    ...
    FileExistsError: ... exists; pass overwrite=True to replace it
    """
    target = Path(path)
    if not overwrite and (target.exists() or target.is_symlink()):
        raise FileExistsError(f"{target} exists; pass overwrite=True to replace it")


def _folder_of(target: Path) -> Path:
    folder = target.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"folder {folder} does not exist")
    return folder


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike, *, overwrite: bool = False, suffix: str = ""
) -> Iterator[Path]:
    """Yield a temporary file path beside ``path``; it becomes ``path`` on success.

    The temporary is an empty file named ``.<name>.granxr-tmp-XXXXXXXX<suffix>``
    in the target's folder (same file system, so the final ``os.replace`` is
    atomic). The caller writes it (opening it with ``"w"``/``"wb"`` or handing
    the path to a library). When the block ends normally the file gets the
    usual mode (:func:`default_file_mode`) and replaces ``path``; when it raises
    anything (``KeyboardInterrupt`` too) the temporary is removed and ``path``
    is left as it was.

    Parameters
    ----------
    path : str or path-like
        The final file.
    overwrite : bool
        Replace an existing ``path``. Without it an existing target is refused,
        both before the block and again just before the rename (a file that
        appeared meanwhile is not clobbered; the check and the rename are two
        steps, so a writer racing in between can still lose).
    suffix : str
        End of the temporary name, for libraries that pick a format by it
        (``".vtu"``). Empty by default, so globs such as ``*.nc`` never match a
        temporary.

    Yields
    ------
    pathlib.Path
        The temporary file to write.

    Raises
    ------
    FileExistsError
        If ``path`` exists and ``overwrite`` is false.
    FileNotFoundError
        If the folder of ``path`` does not exist.

    Examples
    --------
    >>> import os, pathlib, tempfile
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(folder / "a.txt") as tmp:
    ...     _ = tmp.write_text("hello")
    ...     tmp.name.startswith(".a.txt.granxr-tmp-")
    True
    >>> (folder / "a.txt").read_text(), os.listdir(folder)
    ('hello', ['a.txt'])
    >>> with atomic_path(folder / "a.txt") as tmp:
    ...     pass
    Traceback (most recent call last):
    ...
    FileExistsError: ... exists; pass overwrite=True to replace it
    >>> with atomic_path(folder / "a.txt", overwrite=True) as tmp:
    ...     _ = tmp.write_text("half")
    ...     raise RuntimeError("disk full")
    Traceback (most recent call last):
    ...
    RuntimeError: disk full
    >>> (folder / "a.txt").read_text(), os.listdir(folder)
    ('hello', ['a.txt'])
    """
    target = Path(path)
    refuse_existing(target, overwrite)
    folder = _folder_of(target)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}{TMP_TAG}", suffix=suffix, dir=folder)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        refuse_existing(target, overwrite)  # someone may have created it meanwhile
        os.chmod(tmp, default_file_mode())  # mkstemp made it 0600
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# ----------------------------------------------------------------- folders


def _check_folder(folder: Path, overwrite: bool, replaceable: Sequence[str]) -> None:
    if not folder.exists():
        return
    if not folder.is_dir():
        raise FileExistsError(f"{folder} exists and is not a folder")
    content = list(folder.iterdir())
    if content and not overwrite:
        raise FileExistsError(f"{folder} is not empty; pass overwrite=True to replace it")
    foreign = [p.name for p in content if not p.name.endswith(tuple(replaceable))]
    if foreign:
        from granxr.errors import ExportError

        raise ExportError(
            f"{folder} holds files that this export did not write "
            f"({', '.join(sorted(foreign)[:5])}); refusing to delete them"
        )


@contextlib.contextmanager
def atomic_folder(
    path: str | os.PathLike, *, overwrite: bool = False, replaceable: Sequence[str] = ()
) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; it becomes ``path`` on success.

    The temporary folder (``.<name>.granxr-tmp-XXXXXXXX``) gets the usual mode
    (:func:`default_dir_mode`) and is renamed to ``path`` when the block ends
    normally; on any exception it is deleted with its content. An existing
    empty folder is replaced. An existing non-empty one is replaced only with
    ``overwrite=True`` and only if every entry in it ends with one of
    ``replaceable`` (what an earlier run of the same export writes), so a
    user's other files are never deleted. It is first moved aside to a hidden
    ``.<name>.granxr-old-XXXXXXXX/`` folder, so a kill between the two renames
    leaves the old content intact there.

    Parameters
    ----------
    path : str or path-like
        The final folder.
    overwrite : bool
        Replace an existing non-empty folder (see above).
    replaceable : sequence of str
        Name endings (``".vtu"``, ``".pvd"``) of the entries that may be deleted
        with an old folder. Empty: only an empty folder is replaced.

    Yields
    ------
    pathlib.Path
        The temporary folder to fill.

    Raises
    ------
    FileExistsError
        If ``path`` is a file, or a non-empty folder and ``overwrite`` is false.
    granxr.errors.ExportError
        If the folder holds entries not matching ``replaceable``.
    FileNotFoundError
        If the parent folder of ``path`` does not exist.

    Examples
    --------
    >>> import os, pathlib, tempfile
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_folder(root / "out") as tmp:
    ...     _ = (tmp / "a.vtu").write_text("1")
    >>> os.listdir(root), os.listdir(root / "out")
    (['out'], ['a.vtu'])
    >>> with atomic_folder(root / "out", overwrite=True, replaceable=[".vtu"]) as tmp:
    ...     _ = (tmp / "b.vtu").write_text("2")
    >>> os.listdir(root), os.listdir(root / "out")
    (['out'], ['b.vtu'])
    """
    folder = Path(path)
    parent = _folder_of(folder)
    _check_folder(folder, overwrite, replaceable)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}{TMP_TAG}", dir=parent))
    old = None
    try:
        yield tmp
        _check_folder(folder, overwrite, replaceable)  # it may have changed meanwhile
        os.chmod(tmp, default_dir_mode())  # mkdtemp made it 0700
        if folder.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{folder.name}{_OLD_TAG}", dir=parent))
            os.replace(folder, old / folder.name)
        os.replace(tmp, folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
        if old is not None:
            shutil.rmtree(old)


# ------------------------------------------------------------------- text


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` (replacing it) through :func:`atomic_path`, synced to disk.

    A reader (or a crash) never sees a half-written file under the final name; the
    content is on disk before the rename makes it visible.

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = write_atomic(pathlib.Path(tempfile.mkdtemp()) / "a.txt", "hello")
    >>> p.read_text()
    'hello'
    """
    path = Path(path)
    with atomic_path(path, overwrite=True) as tmp:  # decks and markers are rewritten
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path
