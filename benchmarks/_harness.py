"""What every benchmark script shares: timing with spread, fresh-process timing, README sections.

One place for these, so every table in ``benchmarks/README.md`` is timed and written the same
way: medians with their min-max spread, whole fresh processes beside warm in-process figures
(labelled), and a README section replaced atomically by its ``## heading``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

README = Path(__file__).resolve().parent / "README.md"


@dataclass(frozen=True)
class Timing:
    """Median and spread of repeated timings (seconds)."""

    median: float
    low: float
    high: float
    repeats: int

    def ms(self) -> str:
        """``median (low-high)`` in milliseconds, for a table cell."""
        return f"{self.median * 1e3:.1f} ({self.low * 1e3:.1f}-{self.high * 1e3:.1f})"


def spread(times: Sequence[float]) -> Timing:
    """The median, minimum and maximum of ``times``."""
    times = list(times)
    return Timing(statistics.median(times), min(times), max(times), len(times))


def time_repeats(fn: Callable[[], object], repeat: int, warmup: int = 1) -> Timing:
    """Warm in-process timing: ``warmup`` calls not counted, then ``repeat`` counted ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return spread(times)


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """The median of ``repeat`` timed calls (no warm-up), in seconds."""
    return time_repeats(fn, repeat, warmup=0).median


def time_fresh_process(code: str, repeat: int, warmup: int = 1) -> Timing:
    """Whole-process timing of ``python -c code``: imports and first use included."""
    argv = [sys.executable, "-c", code]
    for _ in range(warmup):
        subprocess.run(argv, check=True, capture_output=True)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return spread(times)


def replace_section(text: str, heading: str, section: str) -> str:
    """``text`` with the section under ``heading`` (up to the next ``## ``) set to ``section``.

    ``section`` starts with ``heading``; a missing section is appended.
    """
    section = section.rstrip("\n") + "\n"
    start = text.find(heading + "\n")
    if start < 0:
        return text.rstrip("\n") + "\n\n" + section
    nxt = text.find("\n## ", start + len(heading))
    rest = text[nxt + 1 :] if nxt >= 0 else ""
    return text[:start] + section + ("\n" + rest if rest else "")


def update_readme(heading: str, section: str, readme: Path = README) -> None:
    """Replace (or append) one ``## heading`` section of ``benchmarks/README.md`` atomically."""
    from granxr._atomic import write_atomic

    text = readme.read_text() if readme.exists() else "# Benchmarks\n"
    write_atomic(readme, replace_section(text, heading, section))
