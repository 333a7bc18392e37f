"""The Ray executor: ``K`` Ray actors, each a stacked population of a contiguous shard of the members.

Ray Core only (``ray.remote`` actors and the object store; no Tune). The driver loop in
``assistrl.driver.experiment`` is the same as for a local run and makes every decision; this executor fans
each call out to the shards and gathers their answers in member order:

* ``train_iteration`` and ``evaluate`` run on every shard at once; the per-member arrays come back
  concatenated.
* an exploit between shards moves the member's state through the driver (fetched from the source
  shard, sent to the destination shard), so the driver holds what it needs to redo the move;
* ``state_dict`` gathers the shards' states into the one checkpoint a local run writes
  (:func:`assistrl.trainer.shards.merge_states`), so a checkpoint resumes on either executor.

A member's randomness is keyed by its id (``trainer/rng.py``), not by its position in a shard, so the
numbers do not depend on ``K``.

Which Ray: the cluster that ``--address`` (:class:`~assistrl.executors.ExecutorSpec`'s ``address``)
names, else the one the ``RAY_ADDRESS`` environment variable names, else a new Ray started on this
machine for this run alone (``ray.init(address="local")``), which ends with it. A Ray cluster has no
authentication: whoever reaches its port runs code on it, and it runs theirs. So a run never joins a
cluster it was not told to join, not even one that ``ray start`` left on this machine (``--address
auto`` joins that one). :func:`_ray_address` is the choice.

Devices: with the spec's ``device`` ``cpu`` the actors reserve no GPU. With ``cuda`` (or ``cuda:N``) or
``auto`` on a cluster that has GPUs, each actor reserves an equal share of them (``num_gpus``, a
fraction or one) and trains on the GPU Ray gives it (``cuda`` inside the actor); ``auto`` on a cluster
without GPUs is ``cpu``, and ``cuda`` there is refused in one line. Member states and checkpoints cross
the object store as CPU tensors.

Faults. The executor keeps every shard's state from the last ``state_dict`` (the driver takes one per
iteration for ``checkpoint.pt``) and the calls made to the shard since. When a shard's actor dies (its
process killed, its machine lost), the executor starts a new actor, loads that state, replays the
calls, and repeats the call that failed: every call is a pure function of the state, so the run ends
with the same ``results.csv``. A dead actor's environment workers die with it (``PR_SET_PDEATHSIG``).
An actor that cannot build its members (the spec's plugin, algorithm or environment raises there) is
not restarted, since another would fail the same way: the run stops with :class:`ShardLost`, one line
naming the shard and the cause; so does a shard that died :data:`MAX_RESTARTS` + 1 times in one call.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from ..run.holdpoint import before_hold, hold_named
from ..spec.config import ExperimentConfig
from ..system import cores_available
from .shards import Call, ShardedExecutor, shard_sizes

__all__ = ["RayExecutor", "RayUnavailable", "ShardActor", "check_address", "check_resources",
           "divert_core_log", "require_ray", "shard_sizes", "shutdown"]

#: how often one shard may be restarted within one call before the run gives up
MAX_RESTARTS = 3


class RayUnavailable(RuntimeError):
    """Ray is not installed (the message has the install command)."""


def require_ray() -> Any:
    """The ``ray`` module, or RayUnavailable with the install command."""
    try:
        import ray
    except ImportError:
        raise RayUnavailable("--backend ray needs Ray: pip install 'assistrl[ray]' "
                             "(or pip install 'ray>=2.40')") from None
    return ray


def _ray_address(cli_address: str | None, environ: Mapping[str, str]) -> str:
    """The address to give ``ray.init``: ``cli_address`` (``--address``) if given, else ``RAY_ADDRESS`` of
    ``environ`` if set, else ``"local"``, a new Ray on this machine (never a cluster nobody named).

    >>> _ray_address(None, {}), _ray_address("10.0.0.1:6379", {"RAY_ADDRESS": "auto"})
    ('local', '10.0.0.1:6379')
    >>> _ray_address(None, {"RAY_ADDRESS": "10.0.0.2:6379"}), _ray_address("", {"RAY_ADDRESS": " "})
    ('10.0.0.2:6379', 'local')
    """
    if cli_address and cli_address.strip():
        return cli_address.strip()
    env = (environ.get("RAY_ADDRESS") or "").strip()
    return env or "local"


def _joins(address: str) -> bool:
    """Whether ``ray.init(address=address)`` joins a running cluster (else it starts Ray here)."""
    return address != "local"


def check_address(address: str | None, timeout: float = 5.0) -> None:
    """Refuse, within ``timeout`` seconds, a cluster address where nothing listens (``ray.init`` would
    otherwise retry for minutes): ``address`` (``--address``), else ``RAY_ADDRESS`` (:func:`_ray_address`).
    A Ray started here (neither given) and ``"auto"`` (the one ``ray start`` left on this machine) pass."""
    resolved = _ray_address(address, os.environ)
    if resolved in ("auto", "local"):
        return
    said = f"--address {resolved!r}" if address and address.strip() else f"RAY_ADDRESS = {resolved!r}"
    target = resolved.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"{said} is not allowed: give HOST:PORT of a Ray head node "
                         "(e.g. 10.0.0.1:6379, as printed by `ray start --head`), or auto")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ValueError(f"{said}: nothing answers there ({exc.strerror or exc}); start the head "
                         "node with `ray start --head` and pass the address it prints") from None


def check_resources(actors: int | None, cpus_per_actor: float | None, address: str | None) -> None:
    """Refuse actors that need more CPUs than the Ray cluster has (Ray would wait for them for ever), for
    a cluster whose size is known before connecting: Ray in this process, or started here."""
    if not cpus_per_actor or _joins(_ray_address(address, os.environ)):
        return
    ray = require_ray()
    total = float(ray.cluster_resources().get("CPU", 0)) if ray.is_initialized() else float(cores_available())
    _check_fit(actors or 1, float(cpus_per_actor), total)


def _check_fit(actors: int, cpus: float, total: float) -> None:
    if cpus * actors > total + 1e-9:
        raise ValueError(f"--actors {actors} x --cpus-per-actor {cpus:g} = {cpus * actors:g} CPUs, but the Ray cluster "
                         f"has {total:g}; lower either, or add machines (ray start --address=...)")


#: whether :class:`RayExecutor` called ``ray.init`` in this process (then :func:`shutdown` ends that Ray)
_STARTED_RAY = False
#: the watchdog that ends the Ray this process started when this process ends (``reaper.py``)
_REAPER: Any = None


@contextlib.contextmanager
def _keep_sigterm_handler() -> Iterator[None]:
    """Keep this process's Python SIGTERM handler through ``ray.init``.

    ``ray.init`` replaces it twice: with a Python handler, and with the C++ core's failure handler,
    which prints a stack dump and aborts the driver (exit 134) with nothing kept and nothing said. A
    handler of the caller's (``assistrl train`` installs one: the run unwinds, keeps its last
    checkpoint, stops the actors and prints the resume command) is installed again afterwards; a process
    without one keeps Ray's.
    """
    before = signal.getsignal(signal.SIGTERM) if threading.current_thread() is threading.main_thread() else None
    try:
        yield
    finally:
        if callable(before):
            signal.signal(signal.SIGTERM, before)


#: while a stopping run's core log is diverted: the terminal's stderr (a duplicate of descriptor 2), the
#: Python stream ``sys.stderr`` was before, and the stream on that duplicate ``sys.stderr`` now is (None:
#: it was left alone); :func:`shutdown` puts them back
_DIVERTED: list[tuple[int, Any, Any]] = []

#: the file, in Ray's log folder, that receives what Ray's C++ core prints while the run stops
STOP_LOG = "assistrl-driver-stop.err"


def divert_core_log(folder: str | os.PathLike[str] | None = None) -> Path | None:
    """From now until :func:`shutdown`, what is written to file descriptor 2 goes to ``folder/STOP_LOG``
    (default: the log folder of the Ray this process started), while Python's ``sys.stderr``, if it wrote
    to descriptor 2, still reaches the terminal (another stream, such as a test's capture, is left as it
    is). Returns that file, or None when nothing was diverted (no Ray started here, or the file cannot be
    written: the terminal is then left as it was).

    A signal that stops a run (SIGTERM to the process group) also stops Ray's GCS and raylet, and the
    driver's C++ core then prints ERROR lines about calls the stop itself cancelled (``Failed to report
    actor out of scope: RpcError: ... CANCELLED``), at moments that depend on the machine's load. They go
    to Ray's own logs, beside its other files, so the user's terminal keeps the one line that says what
    was kept and how to resume. Called once per stop; a second call does nothing.
    """
    if _DIVERTED:
        return None
    if folder is None:
        if not _STARTED_RAY:
            return None
        try:
            from ray._private import worker

            folder = worker._global_node.get_logs_dir_path()  # type: ignore[attr-defined]
        except Exception:  # Ray is not up (any more): nothing of its is left to print
            return None
    target = Path(folder) / STOP_LOG
    saved = None
    try:  # this runs inside a signal handler: whatever goes wrong, the stop itself must go on
        if sys.stderr is not None:
            sys.stderr.flush()
        saved = os.dup(2)
        with open(target, "ab") as f:
            os.dup2(f.fileno(), 2)
    except Exception:  # an unwritable log folder, no descriptor 2: leave the terminal as it is
        if saved is not None:
            os.close(saved)
        return None
    old, wrapper = sys.stderr, None
    if _on_descriptor_2(old):  # a stream that is not descriptor 2 (a capture, a StringIO) is left alone
        wrapper = open(saved, "w", buffering=1, closefd=False, encoding=getattr(old, "encoding", None),
                       errors="backslashreplace")  # as Python's own stderr
        sys.stderr = wrapper
    _DIVERTED.append((saved, old, wrapper))
    return target


def _on_descriptor_2(stream: Any) -> bool:
    try:
        return stream is not None and stream.fileno() == 2
    except Exception:  # no file descriptor behind it (io.UnsupportedOperation, a closed stream)
        return False


def _restore_stderr() -> None:
    while _DIVERTED:
        saved, stream, wrapper = _DIVERTED.pop()
        try:
            if wrapper is not None:
                wrapper.close()  # flushes it; a writer that kept it now gets an error, not another file
            os.dup2(saved, 2)
            os.close(saved)
        finally:
            if wrapper is not None:
                sys.stderr = stream


def shutdown() -> None:
    """``ray.shutdown()`` if :class:`RayExecutor` started Ray in this process (its raylet, object store and
    workers then stop), after the watchdog that would have ended them had this process died
    (:mod:`assistrl.executors.reaper`); a Ray the caller started or joined is left running. A core log
    diverted by :func:`divert_core_log` comes back to the terminal once Ray is down."""
    global _STARTED_RAY
    try:
        if not _STARTED_RAY:
            return
        _STARTED_RAY = False
        _stop_reaper()  # Ray is stopped here, in order: the watchdog has nothing to end
        import ray

        if ray.is_initialized():
            ray.shutdown()
    finally:
        _restore_stderr()


def _scan_reaper() -> None:
    """Make the watchdog of the Ray this process started record Ray's processes as they are now."""
    from .reaper import scan

    scan(_REAPER)


def _stop_reaper() -> None:
    """Stop the watchdog of the Ray this process started, if there is one (it then kills nothing)."""
    global _REAPER
    if _REAPER is None:
        return
    reaper, _REAPER = _REAPER, None
    reaper.terminate()
    try:
        reaper.wait(timeout=5)
    except subprocess.TimeoutExpired:
        reaper.kill()
        reaper.wait()
    for pipe in (reaper.stdin, reaper.stdout):
        if pipe is not None:
            pipe.close()


def _quiet_sigterm(signum: int, frame: FrameType | None) -> None:  # pragma: no cover - runs inside a Ray actor
    """An actor's SIGTERM (its raylet stopping, or the whole process group signalled): end at once and
    quietly. The actor holds nothing to save (the driver writes every checkpoint), and its environment
    workers die with it (``PR_SET_PDEATHSIG``); Ray's own handler would print a traceback per actor."""
    os._exit(143)


def _in_ray_actor() -> bool:
    """Whether this code runs inside a Ray actor (not in a test that builds :class:`ShardActor` directly)."""
    try:
        import ray

        return ray.is_initialized() and ray.get_runtime_context().get_actor_id() is not None
    except Exception:  # no Ray, or no runtime context: not an actor
        return False


def _gpu_share(device: str, cluster_gpus: float, actors: int) -> tuple[float, str]:
    """(GPUs each actor reserves, the device it trains on) for the spec's ``device`` on a cluster with
    ``cluster_gpus`` GPUs.

    >>> _gpu_share("cpu", 4, 2), _gpu_share("auto", 0, 2), _gpu_share("auto", 1, 4)
    ((0.0, 'cpu'), (0.0, 'cpu'), (0.25, 'cuda'))
    """
    if device == "cpu" or (device == "auto" and cluster_gpus <= 0):
        return 0.0, "cpu"
    if cluster_gpus <= 0:
        raise ValueError(f"device = {device!r} is not allowed here: the Ray cluster has no GPU; use cpu or auto")
    # at most one GPU each (an actor trains on one device; Ray wants whole numbers above 1); inside an
    # actor, the GPU Ray assigned is cuda:0
    return min(1.0, cluster_gpus / actors), "cuda"


class ShardLost(RuntimeError):
    """A Ray actor cannot build its members, or died again after its restarts (one line: which shard, and
    why, as far as Ray says)."""


def _cause_line(exc: BaseException) -> str:
    """The last ``SomeError: message`` line of a Ray error's text (the actor's own exception, when Ray
    carried it), else the error's first line."""
    import re

    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    found = [ln for ln in lines if re.match(r"^[A-Za-z_][\w.]*(Error|Exception|Exit): ", ln)]
    return (found[-1] if found else (lines[0] if lines else type(exc).__name__))[:500]


class ShardActor:
    """The body of one Ray actor: a stacked population of members ``members`` (a public class so that
    tests can run it without Ray)."""

    def __init__(self, cfg_dict: dict[str, Any], seed: int, members: Sequence[int], num_workers: int,
                 threads: int, device: str | None = None) -> None:
        import torch

        from .local import make_population

        if _in_ray_actor() and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, _quiet_sigterm)
        torch.set_num_threads(max(1, int(threads)))
        self.pop: Any = None
        #: why the members could not be built here (``SomeError: message``), None when they were; kept and
        #: told by :meth:`failure` rather than raised, which Ray would print as the actor's traceback
        self.failed: str | None = None
        try:
            cfg = ExperimentConfig.from_dict(cfg_dict, source="ray executor")
            self.pop = make_population(cfg, seed, members=list(members), num_workers=num_workers, device=device)
        except (Exception, SystemExit) as exc:  # the spec's plugin, the algorithm or its environment
            text = " ".join(str(exc).split()) or "(no message)"
            self.failed = f"{type(exc).__name__}: {text}"[:500]

    def pid(self) -> int:
        return os.getpid()

    def failure(self) -> str | None:
        """Why this actor could not build its members (None: it did)."""
        return self.failed

    def call(self, method: str, *args: Any) -> Any:
        return getattr(self.pop, method)(*args)

    def close(self) -> None:
        if self.pop is not None:
            self.pop.close()


class RayExecutor(ShardedExecutor):
    """The members of ``cfg`` on ``actors`` Ray actors (see the module docstring).

    :param cfg: the experiment spec (an :class:`~assistrl.spec.config.ExperimentConfig`)
    :param seed: the population's seed (``run.folder.population_seed(cfg.seed, repeat)``)
    :param actors: number of actors ``K`` (1 to ``cfg.population``)
    :param cpus_per_actor: CPUs each actor reserves; its torch threads and, when above 1, its env workers
    :param address: a Ray cluster to join (``HOST:PORT`` or ``"auto"``); None: the one ``RAY_ADDRESS``
        names, else a new Ray on this machine (:func:`_ray_address`), unless Ray already runs in this process
    """

    def __init__(self, cfg: ExperimentConfig, seed: int, actors: int = 1, cpus_per_actor: float | None = None,
                 address: str | None = None) -> None:
        ray = self.ray = require_ray()
        super().__init__(cfg.population, actors, cfg.algo_config().num_envs)
        if not ray.is_initialized():
            check_address(address)
            target = _ray_address(address, os.environ)
            kwargs: dict[str, Any] = dict(include_dashboard=False, logging_level="ERROR", log_to_driver=True,
                                          configure_logging=True)
            global _STARTED_RAY, _REAPER
            if not _joins(target):  # a Ray of this run's own: its processes end with this one
                # (executors/reaper.py), watched from before ray.init starts the first of them
                from .reaper import start_reaper

                _stop_reaper()  # one watchdog per Ray (a caller may have stopped the last one with ray.shutdown)
                _REAPER = start_reaper()
                before_hold(_scan_reaper)
            try:
                with _keep_sigterm_handler():
                    if _joins(target):
                        ray.init(address=target, **kwargs)
                    else:  # "local": a new Ray, whatever cluster runs on this machine
                        ray.init(address="local", num_cpus=cores_available(), **kwargs)
            except BaseException:
                _stop_reaper()
                raise
            _STARTED_RAY = True
            hold_named("ray-started")  # a no-op unless ASSISTRL_HOLD asks for it (run/holdpoint.py)
        total = float(ray.cluster_resources().get("CPU", cores_available()))
        #: CPUs each actor reserves (default: the cluster's CPUs shared evenly, possibly a fraction)
        self.cpus = float(cpus_per_actor) if cpus_per_actor else total / actors
        _check_fit(actors, self.cpus, total)  # Ray would wait for ever for CPUs that do not exist
        whole = max(1, int(self.cpus))
        # an actor with two or more CPUs steps its environments on worker processes, as a local run does
        self._workers = whole if whole > 1 and max(self.sizes) * cfg.algo_config().num_envs >= 8 else 0
        self._threads = whole
        #: GPUs each actor reserves, and the device the actors train on
        self.gpus, self.device = _gpu_share(cfg.device, float(ray.cluster_resources().get("GPU", 0)), actors)
        self._cfg_dict = cfg.to_dict()
        self._seed = int(seed)
        self._remote = ray.remote(ShardActor)
        self._actors = [self._start(k) for k in range(actors)]
        #: per shard, its state at the last state_dict()/load_state_dict() (None: as built) and the calls since
        self._base: list[dict[str, Any] | None] = [None] * actors
        self._log: list[list[tuple[str, tuple[Any, ...]]]] = [[] for _ in range(actors)]
        self.restarts = 0
        # fail now, in one line (ShardLost), if an actor cannot be placed or cannot build its members
        try:
            for k in range(actors):
                self._get(k, None, "pid", ())
        except BaseException:
            self.close()
            raise

    # -- actors ------------------------------------------------------------------------------------
    def _start(self, k: int) -> Any:
        return self._remote.options(num_cpus=self.cpus, num_gpus=self.gpus, max_restarts=0).remote(
            self._cfg_dict, self._seed, self._members[k], self._workers, self._threads, self.device)

    def actor_pids(self) -> list[int]:
        """The process id of every actor (tests kill one to play a lost machine)."""
        return [self.ray.get(a.pid.remote()) for a in self._actors]

    def _dead(self, exc: BaseException) -> bool:
        ex = self.ray.exceptions
        kinds = tuple(getattr(ex, n) for n in ("RayActorError", "ActorDiedError", "ActorUnavailableError",
                                               "WorkerCrashedError", "LocalRayletDiedError") if hasattr(ex, n))
        return isinstance(exc, kinds)

    def _restart(self, k: int) -> None:
        """A new actor for shard ``k`` in the state the old one had before the failed call."""
        try:
            self.ray.kill(self._actors[k], no_restart=True)
        except Exception:  # it is already gone
            pass
        self.restarts += 1
        actor = self._start(k)
        refs = []
        if self._base[k] is not None:
            refs.append(actor.call.remote("load_state_dict", self._base[k]))
        for method, args in self._log[k]:
            refs.append(actor.call.remote(method, *args))
        self._actors[k] = actor
        self._check_built(k)
        if refs:
            self.ray.get(refs)

    def _check_built(self, k: int) -> None:
        """Refuse (:class:`ShardLost`, one line naming the cause) shard ``k``'s actor if it could not build
        its members: the same spec fails the same way on any actor, so it is not restarted."""
        failed = self.ray.get(self._actors[k].failure.remote())
        if failed is not None:
            raise ShardLost(f"the Ray actor of shard {k} cannot build its members: {failed}")

    def _get(self, k: int, ref: Any, method: str, args: tuple[Any, ...]) -> Any:
        """The result of ``ref`` (shard ``k``'s ``method(*args)``; None: ``pid``, after checking that the
        actor built its members), restarting the shard if it died; :class:`ShardLost` once it died
        :data:`MAX_RESTARTS` + 1 times."""
        for attempt in range(MAX_RESTARTS + 1):
            try:
                if attempt:
                    time.sleep(0.5 * attempt)
                    self._restart(k)
                if ref is None or attempt:
                    if method == "pid":
                        self._check_built(k)
                        ref = self._actors[k].pid.remote()
                    else:
                        ref = self._actors[k].call.remote(method, *args)
                return self.ray.get(ref)
            except Exception as exc:  # Ray wraps the actor's failure
                if not self._dead(exc):
                    raise
                if attempt == MAX_RESTARTS:
                    raise ShardLost(f"the Ray actor of shard {k} died {MAX_RESTARTS + 1} times in {method}() and "
                                    f"is not restarted again: {_cause_line(exc)}") from exc
        raise AssertionError("unreachable")

    def _gather(self, calls: Sequence[Call]) -> list[Any]:
        """Run ``(shard, method, args, logged)`` calls side by side; their results in order."""
        refs = [self._actors[k].call.remote(m, *a) for k, m, a, _ in calls]
        out = [self._get(k, r, m, a) for (k, m, a, _), r in zip(calls, refs)]
        for k, m, a, logged in calls:
            if logged:
                self._log[k].append((m, a))
        return out

    def _saved(self, parts: list[dict[str, Any]]) -> None:
        # the state a restarted actor starts from; the calls since are replayed after it
        self._base = list(parts)
        self._log = [[] for _ in range(self.K)]

    def close(self) -> None:
        for a in self._actors:
            try:
                self.ray.get(a.close.remote(), timeout=30)
            except Exception:  # a dead actor has nothing left to close
                pass
            try:
                self.ray.kill(a, no_restart=True)
            except Exception:
                pass
        self._actors = []
