"""One executor for every layer that runs many independent tasks: dask.distributed.

:func:`run_tasks` runs :class:`Task` s (a module-level function and small picklable
arguments, named by a content hash) on a ``LocalCluster`` of worker processes started
for the call, on an existing dask scheduler (``ExecutorConfig.scheduler`` /
``scheduler_file``: workers on other machines), or, with ``workers == 1`` and no
scheduler, in this process (no cluster start-up cost). In every case the caller sees the
same thing: one :class:`TaskOutcome` per task, handed to ``on_outcome`` in this process as
each task finishes, in any order.

Rules for tasks, so that a killed client or worker loses nothing already finished:

- a task writes its own output files, in the worker, atomically
  (:func:`alight.runtime.atomic_path`), and returns only something small (records, a
  summary); ``on_outcome`` may write small index files;
- a task is a pure function of its arguments as far as its outputs go: a task whose
  worker died is run again (``retries``), possibly on another machine, so it must give
  the same files again;
- state that is expensive to build (a compiled renderer) may be kept between tasks in
  :func:`worker_cache`, keyed by what it was built from.

Worker processes of a ``LocalCluster`` start with their numeric libraries' thread pools
limited to ``threads_per_worker`` through environment variables set before they start
(:data:`THREAD_ENV_VARS`: OpenMP, OpenBLAS, MKL, Accelerate, numexpr, numba, OpenCV, and
:data:`THREADS_ENV` for alight itself). Dr.Jit reads no environment variable for its
pool: code that renders passes ``threads=`` to ``render.backend.load_mitsuba`` (datasets
always use 1, for bit-reproducible renders). Workers of an existing scheduler are
started by whoever started them: give them ``--nthreads 1`` (one task at a time per
process, which :func:`worker_cache` assumes) and those variables.
"""

from __future__ import annotations

import _thread
import contextlib
import os
import pickle
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from . import is_interrupt, sigint_handler

#: alight's own "threads per worker process" variable, set in every LocalCluster worker.
THREADS_ENV = "ALIGHT_THREADS_PER_WORKER"
#: Environment variables that limit a worker process's library thread pools.
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                   "NUMEXPR_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENCV_FOR_THREADS_NUM", THREADS_ENV)


@dataclass(frozen=True)
class Task:
    """One unit of work. ``key``: a content hash, the task's identity across runs and
    machines (unique within one :func:`run_tasks` call); ``fn``: a module-level function
    (pickled by reference); ``args``: small picklable arguments."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()


@dataclass(frozen=True)
class TaskOutcome:
    """What became of one task: ``result`` is ``fn``'s return value when ``ok``;
    otherwise ``error`` is ``"ExceptionType: message"`` and ``traceback`` its traceback.
    ``worker``: the address of the worker that ran it (None in-process or when no worker
    finished it); ``wall_s``: seconds ``fn`` ran (0.0 when it never finished)."""

    key: str
    ok: bool
    result: Any | None
    error: str | None
    traceback: str | None
    worker: str | None
    wall_s: float


# A plain frozen dataclass checked in __post_init__ rather than config.configclass:
# runtime sits on config's layer, and the house rules forbid imports between modules of
# one layer. config.from_dict still builds it from TOML (and names the key of a bad
# value: the messages start with the field name).
@dataclass(frozen=True)
class ExecutorConfig:
    """Where tasks run. ``workers``: local worker processes (0: the CPU count; 1 with no
    scheduler: in this process); ignored with a scheduler. ``scheduler``:
    ``"tcp://HOST:PORT"`` of an existing dask scheduler; ``scheduler_file``: its
    scheduler file (``dask scheduler --scheduler-file``). ``threads_per_worker``: the
    library threads (Dr.Jit, OpenMP, OpenCV, BLAS) of each LocalCluster worker process;
    every worker runs one task at a time. ``retries``: re-runs of a task whose WORKER
    died mid-task (a task that raises is not retried); with an existing scheduler its
    own ``distributed.scheduler.allowed-failures`` applies instead."""

    workers: int = 0
    scheduler: str | None = None
    scheduler_file: str | None = None
    threads_per_worker: int = 1
    retries: int = 2

    def __post_init__(self):
        for name, lo in (("workers", 0), ("threads_per_worker", 1), ("retries", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name}: {v!r} is out of range (allowed: an integer >= {lo})")
        if self.scheduler is not None and self.scheduler_file is not None:
            raise ValueError("scheduler: give scheduler or scheduler_file, not both")
        if self.scheduler is not None and "://" not in self.scheduler:
            raise ValueError(f"scheduler: {self.scheduler!r} is not an address like 'tcp://HOST:PORT'")

    @property
    def in_process(self) -> bool:
        """Runs in the calling process: one worker and no scheduler."""
        return self.scheduler is None and self.scheduler_file is None and local_workers(self) == 1


def local_workers(cfg: ExecutorConfig) -> int:
    """The number of LocalCluster worker processes ``cfg`` asks for (0: the CPUs this
    process may use)."""
    if cfg.workers > 0:
        return cfg.workers
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# One dict per process, and a worker process runs one task at a time (one dask thread),
# so this is "the worker's cache" without any locking. Module-level on purpose: it is
# the state that outlives a task, and is keyed by what it was built from.
_CACHE: dict = {}


def worker_cache() -> dict:
    """A dict that lives as long as the current worker process, for expensive state kept
    between tasks (key it by what it was built from); in a non-worker process (the
    in-process executor) a process-wide dict."""
    return _CACHE


# ---------------------------------------------------------------- running one task
def _pack(t: Task) -> bytes:
    """The task's function and arguments as opaque bytes (dask never looks inside them,
    and a function that is not module-level fails here, in the client, naming the task)."""
    if not isinstance(t.key, str) or not t.key:
        raise ValueError(f"Task.key must be a non-empty string, got {t.key!r}")
    try:
        return pickle.dumps((t.fn, tuple(t.args)), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError) as e:
        raise TypeError(f"task {t.key}: fn must be a module-level function and args picklable ({e})") from e


def _call(payload: bytes, in_worker: bool = True) -> tuple:
    """Run one packed task; never raises for the task's own error (so dask does not retry
    it): returns ``(ok, result, error, traceback, worker, wall_s)``."""
    worker = None
    if in_worker:
        from distributed import get_worker

        worker = get_worker().address
    t0 = time.perf_counter()
    try:
        fn, args = pickle.loads(payload)
        result = fn(*args)
    except BaseException as e:  # noqa: BLE001 - the task's error is data for the client
        if not in_worker and is_interrupt(e):
            raise KeyboardInterrupt from e
        return False, None, f"{type(e).__name__}: {e}", traceback.format_exc(), worker, time.perf_counter() - t0
    return True, result, None, None, worker, time.perf_counter() - t0


def run_tasks(tasks: Iterable[Task], cfg: ExecutorConfig, on_outcome: Callable[[TaskOutcome], None],
              progress: Callable[[int, int], None] | None = None) -> None:
    """Run every task in ``tasks`` (any order) where ``cfg`` says; call ``on_outcome``
    with each one's :class:`TaskOutcome` in this process as it finishes, then
    ``progress(done, total)``.

    A task that raises gives ``ok=False`` (with its error and traceback) and the others
    go on; a task whose worker process dies is run again, up to ``cfg.retries`` times
    (then ``ok=False``, error ``KilledWorker: ...``). With ``cfg.workers == 1`` and no
    scheduler the tasks run one after another in this process, through the same
    packing (so a task that would not pickle fails the same way), with no cluster.
    Ctrl-C cancels what is left, closes the cluster and raises KeyboardInterrupt; an
    exception from ``on_outcome`` does the same and propagates. Raises ValueError for
    two tasks with the same key.
    """
    tasks = list(tasks)
    seen: set[str] = set()
    for t in tasks:
        if t.key in seen:
            raise ValueError(f"two tasks have the key {t.key!r}; a key names one task")
        seen.add(t.key)
    packed = [(t.key, _pack(t), getattr(t.fn, "__name__", "task")) for t in tasks]
    if not packed:
        return
    with _ctrl_c_not_lost() as answered:   # (it is set on leaving the block too)
        if cfg.in_process:
            _run_in_process(packed, on_outcome, progress)
            return
        from ._dask import dask_client, run_on_client

        with dask_client(cfg.scheduler, cfg.scheduler_file, local_workers(cfg),
                         _thread_env(cfg.threads_per_worker), cfg.retries) as (client, local):
            try:
                run_on_client(client, _call, packed, TaskOutcome, on_outcome, progress, cancel=not local)
            except BaseException:
                answered.set()   # before the cluster's clean-up: no more re-raising from here on
                raise


@contextlib.contextmanager
def _ctrl_c_not_lost(every_s: float = 1.0):
    """Ctrl-C raises KeyboardInterrupt as usual; if this process has not acted on it
    ``every_s`` later (Python drops a KeyboardInterrupt raised inside a finalizer, and a
    dask client runs many), it is raised in the main thread again, until the caller sets
    the yielded event (it saw an exception), and no later than the block's end. Off the
    main thread: nothing is changed."""
    answered = threading.Event()
    watching: list[threading.Thread] = []

    def again() -> None:
        while not answered.wait(every_s):
            if not answered.is_set():
                _thread.interrupt_main()   # calls handler() in the main thread, as a Ctrl-C does

    def handler(signum, frame):
        if not watching and not answered.is_set():
            watching.append(threading.Thread(target=again, daemon=True, name="alight-ctrl-c"))
            watching[0].start()
        raise KeyboardInterrupt

    try:
        with sigint_handler(handler):
            yield answered
    finally:
        answered.set()


def _thread_env(n: int) -> dict[str, str]:
    return {v: str(n) for v in THREAD_ENV_VARS}


def _run_in_process(packed, on_outcome, progress) -> None:
    for n, (key, payload, _) in enumerate(packed, 1):
        on_outcome(TaskOutcome(key, *_call(payload, in_worker=False)))
        if progress is not None:
            progress(n, len(packed))
