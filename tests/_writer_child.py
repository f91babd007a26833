"""Helper process for ``test_atomic_writes.py``: runs granxr writers so they can be killed.

It imports every writer once, then reads JSON requests from stdin, one per line::

    {"writer": "netcdf", "target": "/tmp/x/out.nc", "seed": 1, "particles": 2000,
     "frames": 20, "source": "/tmp/x/src.dump"}

For each request it builds the data, then forks a child that does only the write (so a test can
SIGKILL the writer at any moment without paying an interpreter start-up per case). It prints
``{"pid": ...}`` as soon as the child exists and ``{"code": ..., "signal": ...}`` once the
child has ended. An empty line ends it.
"""

from __future__ import annotations

import json
import os
import sys
import traceback

import granxr
from granxr.cli import main as cli_main
from granxr.io import system
from granxr.io.dump.index import index_file
from granxr.io.dump.write import to_dump
from granxr.io.export.amber import write_amber
from granxr.io.export.h5md import to_h5md
from granxr.io.export.netcdf import to_netcdf
from granxr.io.vtk.write import to_vtk
from granxr.simulation.ingestion import ingest
from granxr.simulation.scene import write_atomic


def _deck_text(seed: int, n_lines: int) -> str:
    # a (huge) deck: the writer is the same whatever the text
    return f"variable v{seed} equal {seed * 0.5}\n" * n_lines


WRITERS = {
    "netcdf": lambda ds, req: to_netcdf(ds, req["target"], overwrite=True),
    "convert": lambda ds, req: cli_main(
        ["convert", req["source"], req["target"], "-q", "--overwrite"]
    ),
    "amber": lambda ds, req: write_amber(ds, req["target"], overwrite=True, progress=False),
    "h5md": lambda ds, req: to_h5md(ds, req["target"], overwrite=True, progress=False),
    "vtk": lambda ds, req: to_vtk(ds, req["target"], overwrite=True, progress=False),
    "dump": lambda ds, req: to_dump(ds, req["target"], overwrite=True, progress=False),
    "system": lambda ds, req: system.to_netcdf(
        granxr.open_system(particles=ds), req["target"], overwrite=True
    ),
    "ingest": lambda ds, req: ingest(
        {"particles": ds}, req["target"], overwrite=True, progress=False
    ),
    "sidecar": lambda ds, req: index_file(req["source"], refresh=True),
    "deck": lambda text, req: write_atomic(req["target"], text),
}


def _data(req: dict):
    if req["writer"] == "deck":
        return _deck_text(req["seed"], req["particles"] * req["frames"])
    if req["writer"] in ("convert", "sidecar"):
        return None
    return granxr.testing.make_trajectory(
        n_particles=req["particles"], n_frames=req["frames"], seed=req["seed"]
    )


def _warm_up() -> None:
    """Load the numba row parser once here, not in every forked writer."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        ds = granxr.testing.make_trajectory(n_particles=3, n_frames=1, seed=0)
        path = granxr.testing.write_dump(ds, os.path.join(folder, "warm.dump"))
        granxr.open_trajectory(path, dt=1e-5).load()


def serve() -> None:
    _warm_up()
    for line in sys.stdin:
        if not line.strip():
            return
        req = json.loads(line)
        data = _data(req)
        pid = os.fork()
        if pid == 0:  # the writer
            code = 0
            try:
                result = WRITERS[req["writer"]](data, req)
                code = int(result) if isinstance(result, int) else 0
            except BaseException:
                traceback.print_exc()
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        print(json.dumps({"pid": pid}), flush=True)
        _, status = os.waitpid(pid, 0)
        print(
            json.dumps(
                {
                    "code": os.WEXITSTATUS(status) if os.WIFEXITED(status) else None,
                    "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None,
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    serve()
