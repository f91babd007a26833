"""The sidecar cache of a dump's frame index: ``.<name>.granxr-index.npz`` beside the file.

Written atomically (a temporary file moved into place with ``os.replace``, so concurrent
builders never see a half-written index), read with ``allow_pickle=False``, and trusted only
when its structure and arrays are consistent, its digest matches, and the file has the same
size, modification time and content fingerprint (a hash of its first and last 4 kB and of
each frame header); anything else means "rebuild" (:func:`load` returns None), never an
error.

Examples
--------
>>> sidecar_path("post/dump.chute")
'post/.dump.chute.granxr-index.npz'
"""

from __future__ import annotations

import hashlib
import json
import os

import numpy as np

from granxr._atomic import atomic_path
from granxr.io.dump.model import FileIndex

__all__ = ["ARRAYS", "INDEX_VERSION", "load", "save", "sidecar_path"]

INDEX_VERSION = 2
ARRAYS = (
    "offsets",
    "ends",
    "counts",
    "timesteps",
    "box",
    "tilt",
    "ids",
    "first_lines",
    "headers",
)
_INT_ARRAYS = ("offsets", "ends", "counts", "timesteps", "ids", "first_lines", "headers")


def sidecar_path(path: str | os.PathLike) -> str:
    """Where the index of ``path`` is cached: ``.<name>.granxr-index.npz`` beside it.

    Examples
    --------
    >>> sidecar_path("post/dump.chute")
    'post/.dump.chute.granxr-index.npz'
    """
    folder, name = os.path.split(os.fspath(path))
    return os.path.join(folder, f".{name}.granxr-index.npz")


_EDGE = 4096  # bytes of the start and the end of a file in its fingerprint
_AT_HEADER = 64  # bytes of each frame header in the fingerprint


def _fingerprint(path: str, headers: np.ndarray) -> str:
    """A cheap hash of a file's content: its first and last 4 kB and each frame header.

    Size and mtime alone trust a file replaced by one of the same size and
    time (``touch -r``, some copy tools); these bytes hold the timesteps and
    boxes, so such a file is seen as changed. Short reads (a file shrinking)
    just give another hash.
    """
    digest = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        digest.update(fh.read(_EDGE))
        fh.seek(max(0, size - _EDGE))
        digest.update(fh.read(_EDGE))
        for pos in headers.tolist():
            fh.seek(pos)
            digest.update(fh.read(_AT_HEADER))
    return digest.hexdigest()


def _arrays_digest(arrays: dict[str, np.ndarray]) -> str:
    """Hash of the index arrays (dtype, shape and bytes): a sidecar edited or damaged is seen."""
    digest = hashlib.blake2b(digest_size=16)
    for name in ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def save(index: FileIndex, fingerprint: str | None = None) -> bool:
    target = sidecar_path(index.path)
    arrays = {name: getattr(index, name) for name in ARRAYS}
    if fingerprint is None:
        try:
            fingerprint = _fingerprint(index.path, index.headers)
        except OSError:
            return False
    meta = {
        "version": INDEX_VERSION,
        "size": index.size,
        "mtime_ns": index.mtime_ns,
        "compression": index.compression,
        "kind": index.kind,
        "columns": list(index.columns),
        "boundary": index.boundary,
        "triclinic": index.triclinic,
        "label": index.label,
        "truncated": index.truncated,
        "fingerprint": fingerprint,
        "digest": _arrays_digest(arrays),
    }
    try:
        with atomic_path(target, overwrite=True) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    except OSError:
        return False  # read-only folder or full disk: the in-memory index is enough
    return True


_META_TYPES = {
    "version": int,
    "size": int,
    "mtime_ns": int,
    "compression": (str, type(None)),
    "kind": str,
    "columns": list,
    "boundary": str,
    "triclinic": bool,
    "label": (str, type(None)),
    "truncated": bool,
    "fingerprint": str,
    "digest": str,
}


def _valid_meta(meta, st: os.stat_result) -> bool:
    if not isinstance(meta, dict) or set(meta) != set(_META_TYPES):
        return False
    for key, kind in _META_TYPES.items():
        value = meta[key]
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            return False
    return (
        meta["version"] == INDEX_VERSION
        and meta["size"] == st.st_size
        and meta["mtime_ns"] == st.st_mtime_ns
        and meta["compression"] in (None, "gz", "bz2", "bin")
        and meta["kind"] in ("ATOMS", "ENTRIES")
        and len(meta["columns"]) > 0
        and all(isinstance(c, str) and c for c in meta["columns"])
    )


def _valid_arrays(a: dict[str, np.ndarray], meta: dict, size: int) -> bool:
    """Shapes, dtypes and consistency of the index arrays (cheap: O(frames + ids))."""
    for name in _INT_ARRAYS:
        if a[name].dtype != np.int64 or a[name].ndim != 1:
            return False
    n = len(a["timesteps"])
    if a["box"].dtype != np.float64 or a["box"].shape != (n, 3, 2):
        return False
    if a["tilt"].dtype != np.float64 or a["tilt"].shape != (n, 3):
        return False
    if not all(len(a[k]) == n for k in ("offsets", "ends", "counts", "first_lines")):
        return False
    if not (np.isfinite(a["box"]).all() and np.isfinite(a["tilt"]).all()):
        return False
    offsets, ends, counts = a["offsets"], a["ends"], a["counts"]
    if n and (offsets[0] < 0 or (counts < 0).any() or (ends < offsets).any()):
        return False
    if n and (np.diff(offsets) <= 0).any():
        return False
    compressed = meta["compression"] in ("gz", "bz2")
    if n and not compressed and ends[-1] > size:
        return False
    if meta["compression"] != "bin":
        # a row is at least one character and one separator per column
        need = np.where(counts > 0, counts * 2 * len(meta["columns"]) - 1, 0)
        if ((ends - offsets) < need).any() or (n and (np.diff(a["first_lines"]) <= 0).any()):
            return False
        if n and (ends[:-1] > offsets[1:]).any():
            return False
    if meta["compression"] is None:
        headers = a["headers"]
        if len(headers) != n or (n and ((headers >= offsets).any() or headers[0] < 0)):
            return False
        if n and (headers[1:] < ends[:-1]).any():
            return False
    ids = a["ids"]
    if len(ids) > 1 and (np.diff(ids) <= 0).any():
        return False
    if meta["kind"] == "ATOMS" and "id" in meta["columns"] and n:
        return len(ids) >= int(counts.max())
    return True


def load(path: str, st: os.stat_result) -> FileIndex | None:
    """The cached index of ``path``, or None when there is none or it cannot be trusted.

    Anything unreadable, inconsistent or stale means "rebuild": this never raises.
    """
    try:
        return _load_checked(path, st)
    except Exception:  # a damaged sidecar (zip, npy, JSON, ...) is never an error
        return None


def _load_checked(path: str, st: os.stat_result) -> FileIndex | None:
    target = sidecar_path(path)
    if not os.path.isfile(target):
        return None
    # our own handle: np.load leaks its file when the zip is damaged
    with open(target, "rb") as fh, np.load(fh, allow_pickle=False) as npz:
        if not isinstance(npz, np.lib.npyio.NpzFile) or set(npz.files) != {"meta", *ARRAYS}:
            return None
        raw = npz["meta"]
        if raw.shape != () or raw.dtype.kind != "U":
            return None
        meta = json.loads(str(raw))
        if not _valid_meta(meta, st):
            return None
        arrays = {name: npz[name] for name in ARRAYS}
    if not _valid_arrays(arrays, meta, st.st_size):
        return None
    if _arrays_digest(arrays) != meta["digest"]:
        return None
    if _fingerprint(path, arrays["headers"]) != meta["fingerprint"]:
        return None
    return FileIndex(
        path=path,
        size=st.st_size,
        mtime_ns=st.st_mtime_ns,
        compression=meta["compression"],
        kind=meta["kind"],
        columns=tuple(meta["columns"]),
        boundary=meta["boundary"],
        triclinic=meta["triclinic"],
        label=meta["label"],
        truncated=meta["truncated"],
        **arrays,
    )
