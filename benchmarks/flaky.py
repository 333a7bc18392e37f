"""How often the timing-sensitive tests pass: each run N times alone, then N times beside a CPU hog.

    python benchmarks/flaky.py [--runs 5] [--hog-runs 3] [--hogs 2] [-k EXPR] [TEST ...]

The tests are those that kill, interrupt or wait on a run (:data:`TESTS`, or the node ids given). Each is
run as a pytest process of its own, ``--runs`` times on an otherwise idle machine, then ``--hog-runs``
times while ``--hogs`` busy-looping processes (started and ended by this script) take the cores. Prints
one line per test, ``passed A/N alone, B/M beside the hog``, and exits 1 if any run failed. Run it on an
idle machine, and before committing a test that signals, kills or waits on a process (CONTRIBUTING.md).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the tests that kill, interrupt or wait on a run, by node id
TESTS = [
    "tests/test_ray_executor.py::test_sigkill_of_the_driver_then_resume_gives_the_uninterrupted_results",
    "tests/test_experiment.py::test_sigkill_mid_iteration_then_resume_matches_uninterrupted_run",
    "tests/test_signals.py",
    "tests/test_bad_input.py::test_sigterm_and_sigint_keep_the_last_checkpoint_and_say_how_to_resume",
    "tests/test_bad_input.py::test_workers_die_with_their_parent",
    "tests/test_bad_input.py::test_a_second_writer_is_refused_at_once_naming_the_holder",
    "tests/test_chaos.py",
    "tests/test_shards.py",
]


def _hog() -> None:  # pragma: no cover - a child process
    signal.signal(signal.SIGTERM, lambda *_: os._exit(0))
    x = 0
    while True:
        x = (x * 1103515245 + 12345) % 2**31


def run_once(test: str, k: str | None) -> tuple[bool, float]:
    """One pytest process of ``test``: ``(passed, seconds)``."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test]
    if k:
        cmd += ["-k", k]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return done.returncode == 0, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tests", nargs="*", help="pytest node ids (default: the timing-sensitive tests)")
    ap.add_argument("--runs", type=int, default=5, help="runs of each test alone (default 5)")
    ap.add_argument("--hog-runs", type=int, default=3, help="runs of each test beside the hog (default 3)")
    ap.add_argument("--hogs", type=int, default=os.cpu_count() or 2, help="busy processes (default: one per core)")
    ap.add_argument("-k", help="pytest -k expression applied to every test")
    args = ap.parse_args(argv)
    for name in ("runs", "hog_runs", "hogs"):
        if getattr(args, name) < 0:
            ap.error(f"--{name.replace('_', '-')} {getattr(args, name)} is not allowed: must be an integer >= 0")
    tests = args.tests or TESTS
    counts = {t: [0, 0] for t in tests}
    for t in tests:
        for _ in range(args.runs):
            counts[t][0] += run_once(t, args.k)[0]
    hogs = [mp.Process(target=_hog, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    try:
        for t in tests:
            for _ in range(args.hog_runs):
                counts[t][1] += run_once(t, args.k)[0]
    finally:
        for h in hogs:
            h.terminate()
            h.join()
    bad = False
    for t, (a, b) in counts.items():
        busy = f"{args.hogs} busy process" + ("" if args.hogs == 1 else "es")
        print(f"{t}: passed {a}/{args.runs} alone, {b}/{args.hog_runs} beside {busy}")
        bad |= a < args.runs or b < args.hog_runs
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
