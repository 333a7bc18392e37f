"""Whether this tree's trainer gives the same numbers as an earlier revision's, on a set of small runs.

    python benchmarks/identity.py --against REV [--keep DIR] [--only RUN ...]

Runs the same small ``assistrl train`` experiments (below) with the package of git revision ``REV``
(checked out in a temporary worktree) and with this tree's, then compares what each pair wrote:
``results.csv``, ``metrics.csv`` (all columns but the wall-clock ones), ``episodes.csv``, ``lineage.csv``,
``selection.csv`` and the final population state (every tensor bit for bit), over every column and state
entry the earlier revision wrote (one that only this tree writes is named, not compared: a new column moves
no old number). Prints one line per run and file, ``same`` or ``DIFFERS``, and exits with status 1 if
anything differs. A change that claims to
leave a member's numbers alone (a speed-up, a refactoring) is checked with it; the runs cover PPO on
LunarLander-v3 in one process, in two shards and with environment workers, PPO with observation
normalisation on FetchReach-v4 and on FetchPush-v4 (time-limit truncations, the staged assist),
TD3 + HER and DDPG + HER on FetchReach-v4, PPO on MountainCarContinuous-v0 (continuous actions), and PPO and TD3 on
FetchPush-v4 under the jump-start guide (hidden guide steps, executed replay). About three minutes
per side on 2 cores.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from revision import REPO, tree_label, worktree

#: the runs, as ``assistrl train`` arguments (each gets ``--quiet --no-tensorboard --out``)
RUNS: dict[str, list[str]] = {
    "lunarlander": ["--population", "4", "--iterations", "3", "--steps-per-iteration", "512", "--eval-episodes", "4",
                    "--shards", "1"],
    "lunarlander-shards": ["--population", "4", "--iterations", "3", "--steps-per-iteration", "512",
                           "--eval-episodes", "4", "--shards", "2", "--num-workers", "0"],
    "lunarlander-workers": ["--population", "4", "--iterations", "2", "--steps-per-iteration", "512",
                            "--eval-episodes", "4", "--shards", "1", "--num-workers", "2"],
    "fetchreach": ["--env", "FetchReach-v4", "--population", "4", "--iterations", "2", "--steps-per-iteration", "200",
                   "--eval-episodes", "4", "--set", "ppo.normalize_obs=true"],
    "fetchpush": ["--env", "FetchPush-v4", "--population", "4", "--iterations", "2", "--steps-per-iteration", "200",
                  "--eval-episodes", "4", "--alpha-high", "20"],
    "td3-her": ["--env", "FetchReach-v4", "--algo", "td3", "--population", "2", "--iterations", "2",
                "--steps-per-iteration", "200", "--eval-episodes", "4", "--set", "td3.her=true",
                "--set", "td3.learning_starts=100", "--set", "td3.batch_size=32"],
    "ddpg-her": ["--env", "FetchReach-v4", "--algo", "ddpg", "--population", "2", "--iterations", "2",
                 "--steps-per-iteration", "200", "--eval-episodes", "4", "--set", "ddpg.her=true",
                 "--set", "ddpg.learning_starts=100", "--set", "ddpg.batch_size=32"],
    "mountaincar-continuous": ["--env", "MountainCarContinuous-v0", "--population", "4", "--iterations", "2",
                               "--steps-per-iteration", "256", "--eval-episodes", "4", "--alpha-high", "1"],
    # the jump-start guide: PPO, whose guide steps run inside its resets, and TD3, which stores what ran
    **{f"fetchpush-jumpstart-{algo}": ["--env", "FetchPush-v4", "--algo", algo, "--population", "4",
                                       "--iterations", "2", "--steps-per-iteration", "200", "--eval-episodes", "4",
                                       "--set", "env_kwargs.mode=jumpstart", "--alpha-high", "1",
                                       "--set", "pbt.alpha_scale=uniform", "--set", "pbt.init_low=0.5",
                                       "--set", "pbt.low=0", *extra]
       for algo, extra in (("ppo", []), ("td3", ["--set", "td3.learning_starts=100", "--set", "td3.batch_size=32"]))},
}
TABLES = ("results.csv", "metrics.csv", "episodes.csv", "lineage.csv", "selection.csv")
#: columns that hold the wall clock, not a member's numbers
CLOCK = {"wall_time_s", "steps_per_s"}


def train(src: Path, out: Path, args: list[str]) -> None:
    cmd = [sys.executable, "-c", "import sys; from assistrl.cli import main; sys.exit(main(sys.argv[1:]))",
           "train", *args, "--quiet", "--no-tensorboard", "--out", str(out)]
    subprocess.run(cmd, env={**os.environ, "PYTHONPATH": str(src)}, check=True, stdout=subprocess.DEVNULL)


def _rows(path: Path, columns: list[str] | None = None) -> list[dict[str, str]]:
    """The rows of a table without its clock columns (and only ``columns``, when given)."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in CLOCK and (columns is None or k in columns)}
                for row in csv.DictReader(f)]


def _header(path: Path) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f), [])


def _same(a, b) -> bool:
    import torch

    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    return bool(a == b)


def compare(old: Path, new: Path) -> list[tuple[str, bool, list[str]]]:
    """``(file, same, added)`` for every table and final state the two run folders hold: ``same`` compares
    every column (state entry) the earlier revision wrote; ``added`` names those only this tree writes (a
    new column moves no number of the old ones)."""
    from assistrl.run.checkpoint import load_checkpoint

    out = []
    for name in TABLES:
        a, b = old / name, new / name
        if a.exists() or b.exists():
            if not (a.exists() and b.exists()):
                out.append((name, False, []))
                continue
            columns = _header(a)
            same = set(columns) <= set(_header(b)) and _rows(a) == _rows(b, columns)
            out.append((name, same, [c for c in _header(b) if c not in columns]))
    for f in sorted(old.glob("final_*.pt")):
        g = new / f.name
        if not g.exists():
            out.append((f.name, False, []))
            continue
        was, now = load_checkpoint(f)["population"], load_checkpoint(g)["population"]
        same = set(was) <= set(now) and _same(was, {k: now[k] for k in was})
        out.append((f.name, same, sorted(k for k in now if k not in was)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", metavar="REV", required=True, help="the earlier trainer's git revision")
    ap.add_argument("--keep", metavar="DIR", default=None, help="write the run folders here (default: a temporary one)")
    ap.add_argument("--ignore", metavar="COLUMN", action="append", default=[],
                    help="leave this column out of every comparison (repeatable): a diagnostic a change redefines "
                         "on purpose, named in the line it prints")
    ap.add_argument("--only", metavar="RUN", nargs="+", choices=sorted(RUNS), default=None,
                    help="run only these of the runs (default: all)")
    args = ap.parse_args()
    this = tree_label()
    CLOCK.update(args.ignore)
    differs = 0
    with tempfile.TemporaryDirectory() as tmp, worktree(args.against) as wt:
        base = Path(args.keep) if args.keep else Path(tmp)
        for name, run_args in RUNS.items():
            if args.only is not None and name not in args.only:
                continue
            train(wt / "src", base / args.against / name, run_args)
            train(REPO / "src", base / "this" / name, run_args)
            for f, same, added in compare(base / args.against / name, base / "this" / name):
                differs += not same
                extra = f" (and new: {', '.join(added)})" if added else ""
                print(f"{name:24} {f:18} {'same' if same else 'DIFFERS'}{extra}", flush=True)
    ignored = f" (not compared: {', '.join(args.ignore)})" if args.ignore else ""
    print(f"{args.against} against {this}: {'identical' if not differs else f'{differs} file(s) differ'}{ignored}")
    return 1 if differs else 0


if __name__ == "__main__":
    sys.exit(main())
