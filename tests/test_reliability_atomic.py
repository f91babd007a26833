"""Every granxr writer is atomic: SIGKILL it at a random moment and the target is the old
complete file, or absent, never half-written.

The writers run in a forked child of a helper process (``tests/_writer_child.py``) that has
imported granxr once. For each writer the test first lets one write finish (the *old* file, and
how long the write took), then starts a second write of other data into the same target and
kills it with SIGKILL at a random point while its temporary file exists. The target must be
byte for byte the old file (or, with no old file, absent); what is left behind has a hidden
temporary name that no granxr reader picks up.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

import granxr
from granxr.io.dump.index import sidecar_path

HELPER = Path(__file__).with_name("_writer_child.py")

# particles x frames per writer: big enough that a write takes a noticeable time here
SIZES = {
    "netcdf": (20000, 20),
    "convert": (0, 0),
    "amber": (20000, 30),
    "h5md": (20000, 40),
    "vtk": (10000, 20),
    "dump": (2000, 20),
    "system": (20000, 30),
    "ingest": (20000, 40),
    "sidecar": (0, 0),
    "deck": (1000, 1000),  # 1M lines of deck text (~25 MB)
}
TARGETS = {
    "netcdf": "out.nc",
    "convert": "out.nc",
    "amber": "out.amber.nc",
    "h5md": "out.h5md",
    "vtk": "out_vtk",
    "dump": "out.dump",
    "system": "system.nc",
    "ingest": "run.nc",
    "sidecar": None,
    "deck": "in.granxr",
}


class Helper:
    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, str(HELPER)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )

    def start(self, **request) -> int:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())["pid"]

    def result(self) -> dict:
        return json.loads(self.proc.stdout.readline())

    def close(self):
        try:
            self.proc.stdin.write("\n")
            self.proc.stdin.flush()
        except OSError:
            pass
        self.proc.wait(timeout=10)
        self.proc.stdin.close()
        self.proc.stdout.close()


@pytest.fixture(scope="module")
def helper():
    h = Helper()
    yield h
    h.close()


@pytest.fixture(scope="module")
def source_dumps(tmp_path_factory):
    """Two different input dumps for ``granxr convert`` and index building (~1.6 MB each)."""
    folder = tmp_path_factory.mktemp("source")
    return [
        Path(
            granxr.testing.write_dump(
                granxr.testing.make_trajectory(n_particles=1000, n_frames=10, seed=seed),
                folder / f"source{seed}.dump",
            )
        )
        for seed in (1, 2)
    ]


def _snapshot(path: Path) -> dict[str, str] | None:
    """Hashes of a file, or of every file in a folder; None when absent."""
    if not path.exists():
        return None
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    return {
        str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in files
        if f.is_file()
    }


def _temporaries(folder: Path, before: set[str]) -> list[str]:
    return [name for name in os.listdir(folder) if name not in before]


def _write(helper, writer, target: Path, seed: int, source: Path, kill_after=None):
    """Run one write; with ``kill_after`` (seconds after its temporary appears; for the index
    sidecar, after the start of index building), SIGKILL it.

    Returns (result, seconds from the temporary appearing to the end, killed while the
    temporary existed)."""
    folder = target.parent
    before = set(os.listdir(folder))
    if writer == "sidecar":
        before.discard(Path(sidecar_path(source)).name)
    n, f = SIZES[writer]
    pid = helper.start(
        writer=writer, target=str(target), seed=seed, particles=n, frames=f, source=str(source)
    )
    seen = None
    killed_mid_write = False
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        new = _temporaries(folder, before)
        if seen is None and new:
            seen = time.monotonic()
        if kill_after is not None and seen is not None and time.monotonic() >= seen + kill_after:
            killed_mid_write = bool(_temporaries(folder, before))
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                killed_mid_write = False
            break
        if not _alive(pid):  # it finished (the helper, its parent, reaps it)
            break
        time.sleep(0.002)
    result = helper.result()
    took = time.monotonic() - (seen if seen is not None else time.monotonic())
    return result, took, killed_mid_write


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in (b"Z", b"X")


def _target(writer: str, tmp_path: Path, source: Path) -> Path:
    if writer == "sidecar":
        return Path(sidecar_path(source))
    return tmp_path / TARGETS[writer]


def _leftovers_are_hidden(folder: Path, keep: set[str]):
    for name in os.listdir(folder):
        if name not in keep:
            assert name.startswith("."), f"a temporary under a visible name: {name}"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("mode", ["replace", "fresh"])
@pytest.mark.parametrize("writer", sorted(SIZES))
def test_a_killed_writer_leaves_the_old_file_or_none(helper, source_dumps, tmp_path, writer, mode):
    # convert reads source 1 then source 2; index building works on a copy that then grows
    sources = {1: source_dumps[0], 2: source_dumps[1]}
    if writer == "sidecar":
        sources[1] = sources[2] = tmp_path / "source.dump"
        sources[1].write_bytes(source_dumps[0].read_bytes())
    target = _target(writer, tmp_path, sources[1])
    rng = np.random.default_rng(zlib.crc32(f"{writer}-{mode}".encode()))  # reproducible

    # a complete write: the old file, and how long writing takes
    result, took, _ = _write(helper, writer, target, seed=1, source=sources[1])
    assert result == {"code": 0, "signal": None}, f"{writer}: the first write failed"
    old = _snapshot(target)
    assert old, f"{writer}: nothing was written"
    if mode == "fresh":
        if target.is_dir():
            import shutil

            shutil.rmtree(target)
        else:
            target.unlink()
        old = None
    keep = set(os.listdir(target.parent))

    killed = False
    for attempt in range(4):  # a kill can come too late on a fast write: try earlier
        fraction = rng.uniform(0.05, 0.9) / (2**attempt)
        if writer == "sidecar":  # the dump grows: the rebuilt index differs from the old one
            with open(sources[2], "ab") as fh:
                fh.write(source_dumps[1].read_bytes())
        seen = set(os.listdir(target.parent))
        result, _, mid = _write(
            helper, writer, target, seed=2, source=sources[2], kill_after=fraction * took
        )
        left = [n for n in os.listdir(target.parent) if n not in seen | {target.name}]
        now = _snapshot(target)
        if result["signal"] == signal.SIGKILL and left:  # killed before its rename
            if now is None and old is not None and writer == "vtk":
                # killed between moving the old folder aside and moving the new one in:
                # the old export is intact under a hidden name
                pattern = f".{target.name}.granxr-old-*"
                aside = [p / target.name for p in target.parent.glob(pattern)]
                assert [_snapshot(p) for p in aside] == [old]
            else:
                assert now == old, f"{writer}: the target changed after a kill"
            killed = killed or mid
        elif result["signal"] == signal.SIGKILL and now == old:
            # killed before its temporary existed: index building scans first, then saves
            killed = killed or writer == "sidecar"
        else:  # it finished (perhaps killed just after its rename): a complete new file
            assert result["code"] in (0, None), result
            assert now is not None and now != old, f"{writer}: no new complete file"
            old = now
        if killed:
            break
    assert killed, f"{writer}: never killed while its temporary file existed"
    _leftovers_are_hidden(target.parent, keep | {target.name})
    # what is left behind is never mistaken for data
    if writer == "dump" and old is not None:
        ds = granxr.open_trajectory(str(tmp_path / "*.dump"), dt=1e-5)
        assert ds.attrs["source"] == str(target)
