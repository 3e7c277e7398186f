"""The executor (runtime/executor.py) on small LocalClusters: outcomes of tasks that
return and raise, the worker cache, a killed worker's task run again, Ctrl-C."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from alight.runtime.executor import THREAD_ENV_VARS, ExecutorConfig, Task, TaskOutcome, run_tasks, worker_cache

# The task functions below are pickled by reference as ``tests.test_executor.<name>``
# (pytest's module name for this file): the worker processes import it from here.
_ROOT = Path(__file__).resolve().parents[len(__name__.split(".")) - 1]


@pytest.fixture
def importable(monkeypatch):
    """Worker processes (spawned: they inherit the environment) can import this module."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(_ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))


def _wait_for(cond, timeout_s: float = 60.0, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def square(x):
    return x * x


def fail(msg):
    raise ValueError(msg)


def count_in_cache(_i):
    c = worker_cache()
    c["n"] = c.get("n", 0) + 1
    return os.getpid(), c["n"]


def started_then_wait(folder):
    """Announce this process (``started-<pid>``), then wait for ``go-<pid>``."""
    folder = Path(folder)
    (folder / f"started-{os.getpid()}").touch()
    _wait_for(lambda: (folder / f"go-{os.getpid()}").exists(), 120.0, "go file")
    return os.getpid()


def _run(tasks, cfg):
    out: list[TaskOutcome] = []
    steps = []
    run_tasks(tasks, cfg, out.append, progress=lambda d, n: steps.append((d, n)))
    return {o.key: o for o in out}, steps


def test_outcomes_of_returning_and_raising_tasks(importable):
    tasks = [Task(f"sq{i}", square, (i,)) for i in range(5)] + [Task("bad", fail, ("no luck",))]
    got, steps = _run(tasks, ExecutorConfig(workers=2))
    assert set(got) == {t.key for t in tasks}
    for i in range(5):
        o = got[f"sq{i}"]
        assert o.ok and o.result == i * i and o.error is None and o.traceback is None
        assert o.worker.startswith("tcp://127.0.0.1:") and o.wall_s >= 0.0
    bad = got["bad"]
    assert not bad.ok and bad.result is None and bad.error == "ValueError: no luck"
    assert "in fail" in bad.traceback and bad.worker is not None
    assert steps == [(d, 6) for d in range(1, 7)]


def test_in_process_with_one_worker():
    got, steps = _run([Task("a", square, (3,)), Task("b", fail, ("x",))], ExecutorConfig(workers=1))
    assert got["a"].ok and got["a"].result == 9 and got["a"].worker is None
    assert not got["b"].ok and got["b"].error == "ValueError: x"
    assert steps == [(1, 2), (2, 2)]
    # The process-wide cache: the in-process executor's "worker" is this process.
    worker_cache().pop("n", None)
    got, _ = _run([Task(f"c{i}", count_in_cache, (i,)) for i in range(3)], ExecutorConfig(workers=1))
    assert sorted(o.result for o in got.values()) == [(os.getpid(), 1), (os.getpid(), 2), (os.getpid(), 3)]
    worker_cache().pop("n")


def test_worker_cache_lives_as_long_as_the_worker(importable):
    got, _ = _run([Task(f"c{i}", count_in_cache, (i,)) for i in range(8)], ExecutorConfig(workers=2))
    by_pid: dict[int, list[int]] = {}
    for o in got.values():
        assert o.ok
        by_pid.setdefault(o.result[0], []).append(o.result[1])
    assert os.getpid() not in by_pid and len(by_pid) <= 2
    for counts in by_pid.values():  # each worker counted its own tasks 1, 2, ...: the dict outlived each task
        assert sorted(counts) == list(range(1, len(counts) + 1))
    assert max(max(c) for c in by_pid.values()) >= 4  # 8 tasks on at most 2 workers


def test_bad_tasks_are_refused_before_anything_runs():
    with pytest.raises(ValueError, match="'k'"):
        run_tasks([Task("k", square, (1,)), Task("k", square, (2,))], ExecutorConfig(workers=2), print)
    with pytest.raises(TypeError, match="task lam: fn must be a module-level function"):
        run_tasks([Task("lam", lambda: 1)], ExecutorConfig(workers=1), print)
    with pytest.raises(ValueError, match="threads_per_worker"):
        ExecutorConfig(threads_per_worker=0)
    with pytest.raises(ValueError, match="scheduler"):
        ExecutorConfig(scheduler="localhost:8786")


def test_config_loads_from_toml_and_names_a_bad_key():
    from alight.config import ConfigError, from_dict

    assert from_dict(ExecutorConfig, {"workers": 3, "retries": 0}) == ExecutorConfig(workers=3, retries=0)
    with pytest.raises(ConfigError, match="^retries"):
        from_dict(ExecutorConfig, {"retries": -1})


def _pid_of(started: Path) -> int:
    return int(started.name.split("-")[1])


def _kill_the_first_run(folder: Path, killed: list, release_rerun: bool) -> None:
    """The test's side of :func:`started_then_wait`: SIGKILL the worker process that
    started the task first; with ``release_rerun``, let the next run (another process:
    the task started again) finish."""
    first = _wait_for(lambda: sorted(folder.glob("started-*")), what="the task to start")[0]
    killed.append(_pid_of(first))
    os.kill(killed[0], signal.SIGKILL)
    if release_rerun:
        again = _wait_for(lambda: [p for p in folder.glob("started-*") if p != first], what="the task to rerun")[0]
        (folder / f"go-{_pid_of(again)}").touch()


@pytest.mark.parametrize("retries", [2, 0])
def test_a_killed_workers_task_runs_again(importable, tmp_path, retries):
    import threading

    killed: list[int] = []
    side = threading.Thread(target=_kill_the_first_run, args=(tmp_path, killed, retries > 0), daemon=True)
    side.start()
    got, _ = _run([Task("victim", started_then_wait, (str(tmp_path),)), Task("other", square, (4,))],
                  ExecutorConfig(workers=2, retries=retries))
    side.join(timeout=60)
    assert killed and killed[0] != os.getpid()
    assert got["other"].ok and got["other"].result == 16
    victim, runs = got["victim"], sorted(tmp_path.glob("started-*"))
    if retries:
        assert victim.ok and victim.result != killed[0] and len(runs) == 2
    else:
        assert not victim.ok and victim.error.startswith("KilledWorker") and len(runs) == 1


def thread_env():
    return {v: os.environ.get(v) for v in THREAD_ENV_VARS}


def test_worker_thread_pools_are_limited_and_the_client_environment_kept(importable):
    before = dict(os.environ)
    got, _ = _run([Task("env", thread_env)], ExecutorConfig(workers=2, threads_per_worker=3))
    assert got["env"].result == {v: "3" for v in THREAD_ENV_VARS}
    assert dict(os.environ) == before  # dask's Nanny writes its spawn variables here; undone


def test_tasks_run_on_an_existing_scheduler(importable, tmp_path):
    """``scheduler`` and ``scheduler_file`` reach a cluster someone else started (and
    leave it running)."""
    from distributed import Client, LocalCluster

    sched_file = tmp_path / "scheduler.json"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0",
                                        "scheduler_file": str(sched_file)}, local_directory=str(tmp_path),
                      silence_logs=40) as cluster, Client(cluster, set_as_default=False) as client:
        workers = set(client.scheduler_info()["workers"])
        for cfg in (ExecutorConfig(scheduler=cluster.scheduler_address),
                    ExecutorConfig(scheduler_file=str(sched_file))):
            got, _ = _run([Task(f"sq{i}", square, (i,)) for i in range(4)] + [Task("bad", fail, ("x",))], cfg)
            assert all(got[f"sq{i}"].ok and got[f"sq{i}"].result == i * i for i in range(4))
            assert {o.worker for o in got.values()} <= workers and got["bad"].error == "ValueError: x"
        assert set(client.scheduler_info()["workers"]) == workers  # still there, untouched


_CTRL_C_SCRIPT = """
import sys
from alight.runtime.executor import ExecutorConfig, Task, run_tasks
from tests.test_executor import started_then_wait
try:
    run_tasks([Task("block", started_then_wait, (sys.argv[1],))], ExecutorConfig(workers=2), print)
except KeyboardInterrupt:
    print("INTERRUPTED", flush=True)
    sys.exit(130)
print("FINISHED")
"""


def test_ctrl_c_cancels_closes_the_cluster_and_raises(importable, tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the whole process group (client and
    workers). The client raises KeyboardInterrupt, its workers are gone, and dask left no
    folder behind (in the working directory or the temporary one)."""
    work, tmp = tmp_path / "work", tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.Popen([sys.executable, "-c", _CTRL_C_SCRIPT, str(work)], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        started = _wait_for(lambda: list(work.glob("started-*")), what="the task to start")
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and "INTERRUPTED" in out, (out, err)
    worker_pid = int(started[0].name.split("-")[1])
    _wait_for(lambda: not Path(f"/proc/{worker_pid}").exists(), 30.0, "the worker process to end")
    assert sorted(p.name for p in work.iterdir()) == [started[0].name]
    assert list(tmp.iterdir()) == []
    assert "Traceback" not in err, err


_SWALLOWED_SCRIPT = """
import gc, os, signal, sys
from alight.runtime.executor import ExecutorConfig, Task, run_tasks
from tests.test_executor import started_then_wait

class CtrlCOnDel:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)   # raised inside a finalizer: Python drops it

def on_outcome(o):
    print(o.key, flush=True)
    if o.key == "first":
        CtrlCOnDel()
        gc.collect()

try:
    run_tasks([Task("first", str, (1,)), Task("block", started_then_wait, (sys.argv[1],))],
              ExecutorConfig(workers=int(sys.argv[2])), on_outcome)
except KeyboardInterrupt:
    print("INTERRUPTED", flush=True)
    sys.exit(130)
print("FINISHED")
"""


@pytest.mark.parametrize("workers", [1, 2])
def test_a_ctrl_c_python_dropped_is_raised_again(importable, tmp_path, workers):
    """A Ctrl-C that arrives while a finalizer runs is dropped by Python ('Exception
    ignored in ...'); the executor raises it again a second later, so the run still stops
    (the blocking task would otherwise wait 120 s for its go file)."""
    proc = subprocess.run([sys.executable, "-c", _SWALLOWED_SCRIPT, str(tmp_path), str(workers)],
                          capture_output=True, text=True, timeout=90)
    assert proc.returncode == 130 and "INTERRUPTED" in proc.stdout, (proc.stdout, proc.stderr[-2000:])
    assert "Exception ignored" in proc.stderr   # the first KeyboardInterrupt was indeed dropped
