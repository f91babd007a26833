import subprocess
import sys

import pytest

import granxr
from granxr import errors


def test_import_is_light():
    # importing granxr must not pull in numba, matplotlib or the simulation stack
    code = (
        "import sys, granxr; "
        "bad = [m for m in ('numba', 'matplotlib', 'granxr.simulation.runner')"
        " if m in sys.modules]; "
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# granxr itself imports none of these for a small read (xarray may import dask)
_HEAVY = ("matplotlib", "netCDF4", "h5py", "numba")


def test_import_and_small_open_leave_numba_and_the_writers_unimported(tmp_path):
    # a small dump is read by the plain parser: numba, the NetCDF/HDF5 writers and
    # matplotlib load only when used; dask arrays made afterwards work as usual
    import shutil
    from pathlib import Path

    src = Path(__file__).parent / "data" / "traj" / "packing" / "dump.packing"
    path = shutil.copy(src, tmp_path / "dump.packing")
    heavy = f"print(','.join(m for m in {_HEAVY!r} if m in sys.modules))"
    lines = [
        "import sys",
        "import granxr",
        heavy,
        f"ds = granxr.open_trajectory({str(path)!r}).load()",
        "ds.gran.to_units('micro')",
        heavy,
        "import dask.array as da, xarray as xr",
        "from xarray.namedarray.utils import is_duck_dask_array",
        "v = xr.Variable(('a',), da.zeros(4, chunks=2))",
        "assert is_duck_dask_array(v.data) and v.chunks == ((2, 2),)",
        "ch = ds.chunk({'frame': 1})",
        "assert ch['x'].chunks is not None and is_duck_dask_array(ch['x'].data)",
        "assert ch.load().identical(ds)",
        heavy,
    ]
    code = "\n".join(lines)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    after_import, after_open, after_dask = out.stdout.split("\n")[:3]
    assert after_import == "" and after_open == ""
    assert after_dask == ""  # chunking used dask, not numba or the writers


def test_format_error_names_file_frame_line():
    err = errors.DumpFormatError("expected 19 values, found 17", path="t.dump", frame=7, line=9)
    assert str(err) == "t.dump frame 7 (line 9): expected 19 values, found 17"
    assert isinstance(err, ValueError)


def test_errors_pickle():
    import pickle

    err = errors.DumpFormatError("bad", path="a", frame=1, line=2)
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is errors.DumpFormatError and str(back) == str(err)
    sim = errors.SimulationError("failed", returncode=3, log_tail="ERROR: x", workdir="w")
    back = pickle.loads(pickle.dumps(sim))
    assert back.returncode == 3 and back.log_tail == "ERROR: x" and "ERROR: x" in str(back)


def test_options_validate_and_restore():
    with granxr.set_options(progress=False):
        assert granxr.get_options()["progress"] is False
    assert granxr.get_options()["progress"] is True
    with pytest.raises(ValueError, match="unknown option"):
        with granxr.set_options(colour=True):
            pass


def test_unknown_attribute():
    with pytest.raises(AttributeError):
        granxr.does_not_exist  # noqa: B018


def test_synthetic_trajectory_is_seeded():
    a = granxr.testing.make_trajectory(20, 2, seed=3)
    b = granxr.testing.make_trajectory(20, 2, seed=3)
    c = granxr.testing.make_trajectory(20, 2, seed=4)
    assert a.identical(b)
    assert not a.identical(c)


def test_simulation_functions_are_not_shadowed_by_their_submodules():
    import granxr.simulation.ingestion  # noqa: F401
    import granxr.simulation.runner  # noqa: F401
    import granxr.simulation.sweeps  # noqa: F401
    from granxr import simulation

    for name in ("run", "sweep", "ingest"):
        assert callable(getattr(simulation, name)), name
        assert getattr(simulation, name).__name__ == name


def _io_import_graph() -> dict[str, set[str]]:
    """granxr.io module -> the granxr.io modules it imports (top level and inside functions)."""
    import ast
    from pathlib import Path

    root = Path(granxr.__file__).parent
    modules = {}
    for path in (root / "io").rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
    graph = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    targets.add(sub if sub in modules else node.module)
            elif isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import cycles: a path back to its start, found by depth-first search."""
    found, done = [], set()

    def visit(node, path, on_path):
        for nxt in sorted(graph[node]):
            if nxt in on_path:
                found.append(path[path.index(nxt) :] + [nxt])
            elif nxt not in done:
                visit(nxt, [*path, nxt], on_path | {nxt})
        done.add(node)

    for start in sorted(graph):
        if start not in done:
            visit(start, [start], {start})
    return found


def test_cycle_finder_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles_in_io():
    graph = _io_import_graph()
    assert "granxr.io.dump.index" in graph and "granxr.io.vtk.xml" in graph
    assert "granxr.io.dump.text" in graph["granxr.io.dump.index"]  # the edges are seen
    assert _cycles(graph) == [], " ; ".join(" -> ".join(c) for c in _cycles(graph))
