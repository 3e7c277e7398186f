"""Executor benchmark (runtime/executor.py on dask.distributed): what running work on a
LocalCluster costs, and what it buys a dataset.

Cases (wall clock, medians of ``--repeat`` runs):

- *cluster*: ``run_tasks`` with one empty task on a LocalCluster of 2 workers (start the
  scheduler and 2 spawned worker processes, run, close): the fixed cost of a run;
- *per task*: ``run_tasks`` with ``--tasks`` empty tasks on the same cluster size, minus
  the one-task run, per task (scheduler round trip, pickling, ``on_outcome``); and the
  in-process executor's per-task cost (``workers=1``: no dask at all);
- *dataset*: ``alight dataset`` in a fresh process (imports, scene builds and the
  cluster included) on a small dataset, 2 sequences x ``--frames`` (40) frames at
  320x240, 16 spp (about 0.25 s a frame; each worker also pays Mitsuba's import and one
  scene build per sequence, about 2 s), with ``--workers 1`` (in that process) and ``--workers 2``
  (LocalCluster): with the physical sensor's auto-exposure (one task per sequence) and
  with metered exposure (each sequence split into tasks across the workers). Same
  bytes in every case (checked). The load average is printed: on 2 shared cores the
  numbers mean something only when nothing else runs.

    .venv/bin/python bench/bench_executor.py [--repeat 3] [--tasks 500] [--frames 40]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from alight.runtime.executor import ExecutorConfig, Task, run_tasks


def empty() -> None:
    return None


def _run_empty(n: int, workers: int) -> float:
    t0 = time.perf_counter()
    run_tasks([Task(f"e{i}", empty) for i in range(n)], ExecutorConfig(workers=workers), lambda o: None)
    return time.perf_counter() - t0


def _digest(d: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(d.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(d)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _dataset_cfg(exposure: str, frames: int):
    """2 sequences (bw, blue/green print) of ``frames`` frames at 10 Hz, 320x240, 16 spp."""
    from alight.config import from_dict
    from alight.render.dataset import DatasetConfig

    return from_dict(DatasetConfig, {
        "name": "bench", "seed": 7, "rate_hz": 10.0,
        "scenario": {"duration": frames / 10.0, "sun": {"model": "directional"},
                     "approach": {"kind": "glide", "start_offset": [0.0, 0.0, 2.2], "end_offset": [0.0, 0.0, 2.0]},
                     "platform": {"motion": {"speed": 0.5}}},
        "camera": {"width_px": 320, "height_px": 240, "fov_deg": 70.0, "sensor": {"exposure": exposure}},
        "render": {"spp": 16},
        "sweep": [{"key": "scenario.tag.print", "values": ["bw", "bluegreen"]}],
    })


def dataset_case(exposure: str, frames: int, workers: int, repeat: int) -> tuple[float, str]:
    """``alight dataset --workers N`` in a fresh process (imports, scene builds and, for
    N > 1, the cluster included): median wall time and the dataset's digest."""
    import subprocess

    from alight import config

    times, digests = [], set()
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            cfg = Path(tmp) / "bench.toml"
            cfg.write_text(config.dumps_toml(_dataset_cfg(exposure, frames)))
            cmd = [sys.executable, "-m", "alight.cli", "dataset", "--config", str(cfg), "--out", f"{tmp}/ds",
                   "--workers", str(workers), "--quiet"]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
            digests.add(_digest(Path(tmp) / "ds"))
    assert len(digests) == 1
    return statistics.median(times), digests.pop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tasks", type=int, default=500)
    ap.add_argument("--frames", type=int, default=40, help="frames per sequence of the dataset case")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    one = statistics.median(_run_empty(1, 2) for _ in range(args.repeat))
    print(f"cluster: run_tasks, 1 empty task, LocalCluster of 2 workers (start + run + close): {one:.2f} s")
    many = statistics.median(_run_empty(args.tasks, 2) for _ in range(args.repeat))
    print(f"per task: {args.tasks} empty tasks on 2 workers {many:.2f} s -> {(many - one) / args.tasks * 1e3:.2f} ms "
          "per task over the one-task run")
    local = statistics.median(_run_empty(args.tasks, 1) for _ in range(args.repeat))
    print(f"per task, in-process executor (workers=1): {local / args.tasks * 1e6:.1f} us")
    for exposure in ("auto", "metered"):
        base, digest = dataset_case(exposure, args.frames, 1, args.repeat)
        two, digest2 = dataset_case(exposure, args.frames, 2, args.repeat)
        assert digest == digest2, "worker count changed the bytes"
        print(f"dataset, 2 x {args.frames} frames 320x240 16 spp, exposure {exposure}: workers=1 {base:.2f} s, "
              f"workers=2 {two:.2f} s (x{base / two:.2f}); same bytes")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
