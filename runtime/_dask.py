"""The dask.distributed side of :mod:`alight.runtime.executor` (imported only when tasks
run on a cluster: importing distributed costs about half a second).

It knows nothing of alight's task types: :func:`run_on_client` is given the function
that runs a packed task in a worker and the constructor of the outcome, so this module
imports nothing of the executor's and the two form no cycle.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import traceback
import uuid

import dask
from distributed import Client, LocalCluster, WorkerPlugin, as_completed


class LocalWorkerSetup(WorkerPlugin):
    """For OUR LocalCluster's workers only. A terminal's Ctrl-C reaches the whole
    process group, and the client alone handles it (closes the cluster): a worker
    killed by it would only print a traceback, so workers ignore SIGINT. Closing a
    worker that is busy in a task logs "Async instruction ... ended with
    CancelledError" (which dask says happens only in Worker.close): at the end of an
    interrupted run that is expected, so that logger says errors only. Pickled by
    reference to every worker, restarted ones included."""

    name = "alight-local-worker-setup"

    def setup(self, worker):
        import signal

        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
        with contextlib.suppress(ValueError):  # not the main thread: nothing to set
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _outcome_of(fut, result, key: str, make):
    """``result``: what as_completed gathered for ``fut`` (used when it finished)."""
    if fut.status == "finished":
        return make(key, *result)
    if fut.status == "cancelled":
        return make(key, False, None, "CancelledError: the scheduler cancelled the task", None, None, 0.0)
    exc, tb = fut.exception(), fut.traceback()  # erred: a worker died (KilledWorker), or a result would not pickle
    tb_text = "".join(traceback.format_tb(tb)) if tb is not None else None
    return make(key, False, None, f"{type(exc).__name__}: {exc}", tb_text, None, 0.0)


def run_on_client(client: Client, call, packed, make, on_outcome, progress, cancel: bool = True) -> None:
    """Submit ``call(payload)`` for every ``(key, payload, name)`` of ``packed``; hand
    ``make(key, *call's result)`` to ``on_outcome`` as each finishes (futures that
    erred or were cancelled: ``make(key, False, ...)``). Any exception, Ctrl-C
    included, propagates; with ``cancel`` it first cancels what is left (a cluster
    about to be closed needs no cancelling: that only adds a warning per task)."""
    # Dask keys unique to this call: a key shared with another client's tasks on the
    # same scheduler would share (or inherit) their result.
    token = uuid.uuid4().hex[:8]
    names = [f"{name}-{key}-{token}" for key, _, name in packed]
    key_of = {n: key for n, (key, _, _) in zip(names, packed)}
    futures = client.map(call, [p for _, p, _ in packed], key=names, retries=0)
    try:
        # with_results: each result is fetched in the client's event loop as its task ends
        done = as_completed(futures, loop=client.loop, with_results=True, raise_errors=False)
        for n, (fut, result) in enumerate(done, 1):
            on_outcome(_outcome_of(fut, result, key_of[fut.key], make))
            fut.release()
            if progress is not None:
                progress(n, len(packed))
    except BaseException:
        if cancel:
            with contextlib.suppress(Exception):
                client.cancel(futures)
        raise


@contextlib.contextmanager
def _quiet():
    """dask's loggers at WARNING for the call, and its temporary files (worker spaces,
    spill) in a temporary folder removed after: never in the working directory."""
    loggers = [logging.getLogger(n) for n in ("distributed", "dask", "tornado")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(max(lg.getEffectiveLevel(), logging.WARNING))
    try:
        with tempfile.TemporaryDirectory(prefix="alight-dask-", ignore_cleanup_errors=True) as tmp, \
                dask.config.set({"temporary-directory": tmp}):
            yield tmp
    finally:
        for lg, lvl in zip(loggers, levels):
            lg.setLevel(lvl)


@contextlib.contextmanager
def dask_client(scheduler: str | None, scheduler_file: str | None, n_workers: int, env: dict[str, str],
                allowed_failures: int):
    """Yield ``(client, local)``: a Client connected to the scheduler at ``scheduler`` /
    in ``scheduler_file`` (``local`` False), or to a LocalCluster (``local`` True) of
    ``n_workers`` processes (one dask thread each, environment ``env`` set before they
    start, ``allowed_failures`` re-runs of a task whose worker died) started for the
    call and closed after."""
    with _quiet() as tmp:
        if scheduler or scheduler_file:
            client = Client(scheduler, scheduler_file=scheduler_file, set_as_default=False)
            try:
                yield client, False
            finally:
                client.close()
            return
        with _local_cluster(n_workers, env, allowed_failures, tmp) as cluster:
            client = Client(cluster, set_as_default=False)
            try:
                client.register_plugin(LocalWorkerSetup())
                yield client, True
            finally:
                client.close()


@contextlib.contextmanager
def _local_cluster(n_workers: int, env: dict[str, str], allowed_failures: int, tmp: str):
    """The client's environment is restored after: dask's Nanny writes its spawn
    variables (OMP_NUM_THREADS, ...) into the process that starts it."""
    saved = dict(os.environ)
    try:
        # spawn (dask's default, pinned against a user config): Dr.Jit's threads do not
        # survive a fork.
        with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures,
                              "distributed.nanny.pre-spawn-environ": env,
                              "distributed.worker.multiprocessing-method": "spawn"}):
            # No dashboard, and the scheduler's HTTP routes (health, metrics) on a free
            # loopback port rather than 8787 (taken by any other cluster on the machine).
            cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                                   local_directory=tmp, silence_logs=logging.WARNING, env=env)
        try:
            yield cluster
        except BaseException:
            # Stopped mid-run (Ctrl-C, an error): a worker busy in a task is killed after
            # the Nanny's 4 s grace, which it reports as a warning. Expected here.
            nanny = logging.getLogger("distributed.nanny")
            level = nanny.level
            nanny.setLevel(logging.ERROR)
            try:
                cluster.close()
            finally:
                nanny.setLevel(level)
            raise
        cluster.close()
    finally:
        os.environ.clear()
        os.environ.update(saved)
