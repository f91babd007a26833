"""The ``granxr`` command line.

Each area registers its own subcommands (``register(subparsers)`` in the
modules listed in ``_COMMAND_MODULES``), so this file only wires them up.
The command line is the one place that prints and sets an exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from granxr.errors import GranxrError

# modules that define `register(subparsers)`; each adds its subcommands with
# `set_defaults(func=handler)`, where handler(args) -> int exit status
_COMMAND_MODULES = (
    "granxr.io.cli",  # info, convert
    "granxr.simulation.cli",  # run, sweep, ingest
)


def echo(text: str = "", *, file=None) -> None:
    """Write one line of command output (the only place granxr prints; stdout by default)."""
    print(text, file=file or sys.stdout, flush=True)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="granxr", description="LIGGGHTS DEM output as xarray Datasets, and LIGGGHTS runs."
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    _register_demo(sub)
    _register_compile_kernels(sub)
    return parser


def _register_demo(sub) -> None:
    demo = sub.add_parser(
        "demo",
        help="run a small LIGGGHTS simulation, ingest it and plot it (the bundled sample "
        "without LIGGGHTS)",
    )
    demo.add_argument("--out", default="demo-output", help="output folder")
    demo.add_argument(
        "--no-liggghts",
        action="store_true",
        help="analyse the bundled sample even if LIGGGHTS is installed",
    )
    demo.set_defaults(func=_demo)


def _demo(args) -> int:
    from granxr.demo import run_demo

    run_demo(
        args.out,
        use_liggghts=False if args.no_liggghts else None,
        report=echo,
        progress=True,
    )
    return 0


def _register_compile_kernels(sub) -> None:
    compile_kernels = sub.add_parser(
        "compile-kernels",
        help="compile the numba contact-model kernels into numba's cache, so their first use "
        "in a new process loads them instead (run once after an install); the C pair search "
        "is only loaded and reported",
    )
    compile_kernels.set_defaults(func=_compile_kernels)


def _compile_kernels(args) -> int:
    import time

    from granxr.analysis import _cells

    if not _cells.numba_available():
        echo("granxr: error: numba is not installed: no kernels to compile", file=sys.stderr)
        return 1
    from granxr.simulation.contact import _numba_kernels

    for area, compile_area in (
        ("pair search", _cells.compile_kernels),
        ("contact models", _numba_kernels.compile_kernels),
    ):
        start = time.perf_counter()
        done = compile_area()
        counts = {what: list(done.values()).count(what) for what in sorted(set(done.values()))}
        summary = ", ".join(f"{n} {what}" for what, n in counts.items())
        echo(f"{area}: {len(done)} kernels ({summary}) in {time.perf_counter() - start:.1f} s")
    return 0


def _version() -> str:
    from granxr import __version__

    return f"granxr {__version__}"


def main(argv: list[str] | None = None) -> int:
    """Run the ``granxr`` command with ``argv`` (default: ``sys.argv[1:]``).

    Returns the exit status: 0 on success, 1 for a granxr error or a missing or unreadable
    file (one line on stderr, no traceback), 2 without a command, 130 when interrupted.

    Examples
    --------
    >>> main(["run", "no-such-scene.toml"])
    1
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except GranxrError as exc:
        print(f"granxr: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a missing or unreadable input file: one line, not a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"granxr: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("granxr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
