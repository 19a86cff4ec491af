"""Count issue 18's bad-input suite: cases tried and how each ends (the README's reliability paragraph).

Runs the suite's test files under pytest with a small plugin that records
every test case's outcome, and prints two tables:

* the deterministic cases (one parametrized test case = one hostile input or
  interruption): ``clean error`` (the test asserts one ``faceskin: error:``
  line or a typed error naming the file, status 2 or 130, nothing replaced),
  ``accepted on purpose`` (marked ``accepted``: read as valid, the test says
  why no check can tell), ``control`` (marked ``control``: the valid
  neighbour of the cases still works), and failures;
* the fuzz mutations of ``tests/io/test_fuzz.py`` per file kind: ended in a
  ``FaceskinError`` or in a read (no checksum or bound covers the changed
  byte or value), and any other exception (the test fails on the first).

Usage::

    PYTHONPATH=src .venv/bin/python benchmarks/bad_input_tally.py              # as in `make test`
    PYTHONPATH=src .venv/bin/python benchmarks/bad_input_tally.py --fuzz-scale 10   # the longer fuzz run

``--fuzz-scale N`` multiplies the number of seeded mutations (the longer
run of issue 18 §5); the deterministic cases are the same either way.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUITE = [
    "tests/cli/test_data_safety.py",
    "tests/cli/test_exit_status.py",
    "tests/cli/test_bad_arguments.py",
    "tests/cli/test_bad_input_commands.py",
    "tests/io/test_bad_input.py",
    "tests/io/test_fuzz.py",
    "tests/io/test_model_bundle.py::test_killed_writer",
]
"""The bad-input suite of issue 18 (the README's reliability paragraph names the same files)."""


class Tally:
    """pytest plugin: each case's outcome by kind, and the fuzz module's per-file counts at the end."""

    def __init__(self) -> None:
        self.cases: collections.Counter = collections.Counter()
        self.failed: list[str] = []
        self.fuzz: collections.Counter = collections.Counter()
        self._kind: dict[str, str] = {}
        self._fuzz_module = None

    def pytest_collection_modifyitems(self, items) -> None:
        for item in items:
            if item.get_closest_marker("control"):
                kind = "control"
            elif item.get_closest_marker("accepted"):
                kind = "accepted on purpose"
            elif item.module.__name__.endswith("test_fuzz"):
                kind = "fuzz test"
                self._fuzz_module = item.module
            else:
                kind = "clean error"
            self._kind[item.nodeid] = kind

    def pytest_runtest_logreport(self, report) -> None:
        if report.failed or report.skipped:
            self.failed.append(f"{report.nodeid} ({report.when}: {report.outcome})")
        elif report.when == "call":
            self.cases[self._kind[report.nodeid]] += 1

    def pytest_sessionfinish(self) -> None:
        if self._fuzz_module is not None:
            self.fuzz.update(self._fuzz_module.TALLY)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fuzz-scale", type=int, default=1, help="multiply the fuzz mutations (default 1: make test's)")
    args = ap.parse_args(argv)
    if args.fuzz_scale < 1:
        ap.error("--fuzz-scale must be >= 1")
    os.environ["FACESKIN_FUZZ_SCALE"] = str(args.fuzz_scale)
    import pytest

    tally = Tally()
    t0 = time.perf_counter()
    code = pytest.main(["-q", "-p", "no:cacheprovider", *[str(ROOT / f) for f in SUITE]], plugins=[tally])
    seconds = time.perf_counter() - t0
    c = tally.cases
    tried = c["clean error"] + c["accepted on purpose"] + len(tally.failed)
    print(f"\nbad-input suite ({len(SUITE)} files, {seconds:.0f} s; fuzz scale {args.fuzz_scale})")
    print("| cases tried | clean error | accepted on purpose | failed | controls (valid neighbours) | fuzz tests |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: |")
    print(f"| {tried} | {c['clean error']} | {c['accepted on purpose']} | {len(tally.failed)} | {c['control']} "
          f"| {c['fuzz test']} |")
    kinds = sorted({name for name, _ in tally.fuzz})
    print("\n| fuzzed file | mutations | FaceskinError | read (accepted) | other exception |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name in kinds:
        e, r = tally.fuzz[name, "error"], tally.fuzz[name, "read"]
        print(f"| {name} | {e + r} | {e} | {r} | 0 |")
    e = sum(v for (_, o), v in tally.fuzz.items() if o == "error")
    r = sum(v for (_, o), v in tally.fuzz.items() if o == "read")
    other = "0" if not any("test_fuzz" in f for f in tally.failed) else "see failures"
    print(f"| all | {e + r} | {e} | {r} | {other} |")
    for f in tally.failed:
        print(f"FAILED {f}")
    return int(code)


if __name__ == "__main__":
    sys.exit(main())
