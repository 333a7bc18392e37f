"""The local sharded executor: ``K`` processes on this machine, each a stacked population of a shard.

``assistrl train --shards K`` (``ExecutorSpec(shards=K)``). Each shard process holds a contiguous part
of the members, steps their environments in-process (or on worker processes of its own when it has
cores to spare) and runs their inference and updates single-threaded; the driver only decides. This
puts both halves of the serial work, the stacked forward passes and the updates, on every core at
once: the shape of the Ray executor's actors without Ray, and the way an off-policy population's
compute-bound update runs on more than one core.

Numbers: a member's random streams are keyed by its id and every shard runs torch on one thread, so a
member trains bit for bit as in a single population (``tests/test_shards.py``); the checkpoint is the
same merged state, so a run may be resumed with another ``--shards``, or on another executor.

Devices: each shard builds its population on the spec's ``device`` (resolved in the shard), and the
member states and checkpoints that cross the pipes are CPU tensors. A spec whose device is not ``cpu``
starts its shards with ``spawn``: CUDA cannot be used in a child forked from a process that has asked
the CUDA runtime anything (``torch.cuda.is_available()`` does).

Processes: started with ``fork`` where available (as the environment workers), they ignore SIGINT and
SIGTERM (the driver handles a signal once and stops them) and die with the driver
(``PR_SET_PDEATHSIG``). An interrupted driver (Ctrl-C, SIGTERM) stops at once and kills the
shards: what they did since the last checkpoint is redone on resume. A shard that dies ends the run
with one line naming its members; the run
resumes from its last checkpoint with ``--resume``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import traceback
from collections.abc import Sequence
from typing import Any

from ..system import cores_available
from .shards import Call, ShardedExecutor

__all__ = ["ProcessExecutor", "ShardDied"]


class ShardDied(RuntimeError):
    """A shard process ended while the driver waited for it."""


def _arm_death_signal(parent_pid: int) -> None:
    """End this process when the driver ends (Linux: the kernel sends SIGKILL)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - exotic libc
            pass
    if os.getppid() != parent_pid:  # the driver died before the signal was armed
        os._exit(0)


def _serve(conn: Any, cfg_dict: dict[str, Any], seed: int, members: list[int], num_workers: int, parent_pid: int,
           inherited: Sequence[Any]) -> None:
    """The body of one shard process: build the shard, then answer ``(method, args)`` requests."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _arm_death_signal(parent_pid)
    for c in inherited:  # the driver's ends of the other shards' pipes, copied by fork
        c.close()
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import torch

        from ..spec.config import ExperimentConfig
        from .local import make_population

        torch.set_num_threads(1)
        cfg = ExperimentConfig.from_dict(cfg_dict, source="process executor")
        pop = make_population(cfg, seed, members=members, num_workers=num_workers)
    except BaseException as exc:  # reported to the driver, which raises it
        conn.send(("error", _portable(exc), traceback.format_exc()))
        return
    conn.send(("ok", os.getpid(), ""))
    while True:
        try:
            method, args = conn.recv()
        except (EOFError, OSError):
            break
        if method == "close":
            pop.close()
            conn.send(("ok", None, ""))
            break
        try:
            attr = getattr(pop, method)
            conn.send(("ok", attr(*args) if callable(attr) else attr, ""))
        except BaseException as exc:  # reported to the driver, which raises it
            conn.send(("error", _portable(exc), traceback.format_exc()))


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError with its message."""
    import pickle

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # any exception that does not round-trip
        return RuntimeError(f"{type(exc).__name__}: {exc}")


class ProcessExecutor(ShardedExecutor):
    """The members of ``cfg`` on ``shards`` processes of this machine (see the module docstring).

    :param cfg: the experiment spec (an :class:`~assistrl.spec.config.ExperimentConfig`)
    :param seed: the population's seed (``run.folder.population_seed(cfg.seed, repeat)``)
    :param shards: the number of shard processes ``K`` (2 to ``cfg.population``)
    :param num_workers: environment worker processes per shard (default: the cores beyond one per shard,
        shared out, when a shard has at least 8 environments; else 0, stepping in the shard's process)
    :param start_method: multiprocessing start method (default: ``fork`` where available and the spec's
        device is ``cpu``, else ``spawn``)
    """

    def __init__(self, cfg: Any, seed: int, shards: int, num_workers: int | None = None,
                 start_method: str | None = None):
        from ..trainer.device import resolve_device

        num_envs = cfg.algo_config().num_envs
        super().__init__(cfg.population, shards, num_envs)
        #: the device every shard trains on (each shard resolves the spec's device on this machine too)
        self.device = resolve_device(cfg.device)
        if num_workers is None:
            spare = cores_available() // self.K
            num_workers = spare if spare > 1 and max(self.sizes) * num_envs >= 8 else 0
        self.num_workers = int(num_workers)
        if start_method is None:
            fork = "fork" in mp.get_all_start_methods() and cfg.device == "cpu"
            start_method = "fork" if fork else "spawn"
        ctx: Any = mp.get_context(start_method)
        cfg_dict = cfg.to_dict()
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        self._interrupted = False
        try:
            for members in self._members:
                parent_end, child_end = ctx.Pipe()
                inherited = list(self._conns) if start_method == "fork" else []
                p = ctx.Process(target=_serve, daemon=True, name=f"assistrl-shard-{members[0]}-{members[-1]}",
                                args=(child_end, cfg_dict, int(seed), members, self.num_workers, os.getpid(),
                                      inherited))
                p.start()
                child_end.close()
                self._conns.append(parent_end)
                self._procs.append(p)
            self.pids = [self._receive(k) for k in range(self.K)]
        except BaseException:
            self.close()
            raise

    def _receive(self, k: int) -> Any:
        try:
            status, value, tb = self._conns[k].recv()
        except (EOFError, OSError):
            members = self._members[k]
            code = self._procs[k].exitcode if self._procs[k].join(timeout=5) is None else None
            raise ShardDied(f"the shard process of members {members[0]}-{members[-1]} ended unexpectedly (exit code "
                            f"{code}); resume the run from its last checkpoint with --resume") from None
        if status == "error":
            if os.environ.get("ASSISTRL_DEBUG"):
                print(tb, file=sys.stderr)
            raise value
        return value

    def _gather(self, calls: Sequence[Call]) -> list[Any]:
        for k, method, args, _ in calls:
            self._conns[k].send((method, args))
        out: list[Any] = []
        error: BaseException | None = None
        for k, *_ in calls:  # every answer is read, so that the pipes stay in step after an error
            try:
                out.append(self._receive(k))
            except ShardDied:
                raise
            except Exception as exc:  # raised once all shards have answered
                error = error or exc
                out.append(None)
            except BaseException:  # Ctrl-C, SIGTERM: at once; close() then stops the shards without waiting
                self._interrupted = True
                raise
        if error is not None:
            raise error
        return out

    @property
    def timings(self) -> dict[str, float]:
        """Seconds per phase (``Population.timings``), averaged over the shards: each shard spends the
        whole iteration on its own members, so the mean is the share of the wall time."""
        parts = self._gather([(k, "timings", (), False) for k in range(self.K)])
        return {key: sum(p[key] for p in parts) / self.K for key in parts[0]}

    def close(self) -> None:
        if getattr(self, "_interrupted", False):  # a shard may be mid-call: its state is the checkpoint's
            for p in getattr(self, "_procs", []):
                p.kill()
        for k, conn in enumerate(getattr(self, "_conns", [])):
            try:
                if self._procs[k].is_alive():
                    conn.send(("close", ()))
                    if conn.poll(30):
                        conn.recv()
            except (EOFError, OSError, BrokenPipeError):
                pass
            conn.close()
        for p in getattr(self, "_procs", []):
            p.join(timeout=10)
            if p.is_alive():
                p.kill()
                p.join()
        self._conns, self._procs = [], []
