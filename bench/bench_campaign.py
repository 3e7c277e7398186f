"""Campaign throughput: trials per minute with 1 and 2 workers, the executor's overhead, and
a projection of the full `envelope` preset.

Cases (each a fresh campaign folder, the trials flown through ``run_tasks`` exactly as
``alight campaign`` does):

- geometric: the fast-geometric scenario at 3 m/s, N seeds;
- rendered: the default scenario (Mitsuba 320x240, 2 spp, one Dr.Jit thread per trial),
  N seeds (one scene layout: the workers reuse their renderer after the first trial);
- with 1 worker (in this process) and 2 (a LocalCluster started for the call);
- the machine's own ceiling: a CPU-bound pure-Python loop in one process, then in two at
  once (on this VM two processes do not run at twice the speed of one).

Per case: wall time from the call to the last outcome (cluster start included), trials
per minute (also counted from each worker's first outcome on: the steady rate), the
mean trial time in its worker (``TaskOutcome.wall_s``) and the overhead
per trial: worker-seconds not spent in a trial, ``(workers * wall - sum(trial s)) /
N``, with and without the cluster's start (timed alone with a no-op task).

Projection: a sample of the envelope preset's own trials (spread over its design) is
flown on 2 workers; its mean cost per trial gives the envelope's wall time on 2 cores
(with the measured 2-worker efficiency) and on a 64-core cluster (64 one-thread workers:
ceil(trials / 64) rounds of the mean trial, plus the start and the longest trial's tail).

    .venv/bin/python bench/bench_campaign.py [--geometric 12] [--rendered 6] [--envelope-sample 8]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from pathlib import Path

from alight import config
from alight.eval import campaign as cp
from alight.runtime.executor import ExecutorConfig, Task, run_tasks


def noop() -> None:
    return None


def spin(n: int = 20_000_000) -> float:
    """CPU-bound pure Python, timed: the machine's own 2-process ceiling."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_ceiling() -> str:
    """Two CPU-bound processes at once against one alone: what 2 workers can reach on this
    machine at best (a VM's cores may share a physical core or its caches)."""
    import multiprocessing as mp

    one = spin()
    with mp.get_context("spawn").Pool(2) as pool:
        two = pool.map(spin, [20_000_000, 20_000_000])
    return (f"machine ceiling: one CPU-bound process {one:.2f} s alone, {max(two):.2f} s with a second beside it: "
            f"2 processes reach at best {2 * one / max(two):.2f}x one")


def _trials(scenario: str, n: int, overrides: dict) -> list[cp.Trial]:
    cfg = config.from_dict(cp.CampaignConfig, {"name": f"bench-{scenario}", "trials_per_cell": n,
                                               "base": {"scenario": scenario, "overrides": overrides}})
    return cp.expand(cfg, "<bench>")


def fly(trials: list[cp.Trial], workers: int, out: Path) -> dict:
    """Fly ``trials`` on ``workers``; wall time, outcomes' own times, the cluster start."""
    ex = ExecutorConfig(workers=workers)
    t0 = time.perf_counter()
    run_tasks([Task("noop", noop)], ex, lambda o: None)
    start_s = time.perf_counter() - t0 if workers > 1 else 0.0
    outcomes, arrived = [], []

    def got(o) -> None:
        outcomes.append(o)
        arrived.append(time.perf_counter())

    t0 = time.perf_counter()
    run_tasks([Task(t.key, cp.run_trial, (t, str(out), {"tag_view": True, "trajectory": False})) for t in trials],
              ex, got)
    wall = time.perf_counter() - t0
    # steady rate: after each worker's first trial (imports, scene build, kernel compile)
    steady = 60.0 * (len(trials) - workers) / (arrived[-1] - arrived[workers - 1]) if len(trials) > workers else None
    bad = [o for o in outcomes if not o.ok]
    if bad:
        raise RuntimeError(f"{len(bad)} task(s) failed: {bad[0].error}")
    trial_s = [o.wall_s for o in outcomes]
    sim_s = [o.result["sim_time_s"] for o in outcomes]
    return {"workers": workers, "n": len(trials), "wall_s": wall, "start_s": start_s, "trial_s": trial_s,
            "sim_s": sim_s, "per_min": 60.0 * len(trials) / wall, "steady_per_min": steady,
            "overhead_s": (workers * wall - sum(trial_s)) / len(trials),
            "overhead_no_start_s": (workers * (wall - start_s) - sum(trial_s)) / len(trials),
            "landed": sum(o.result["landed"] for o in outcomes)}


def _row(name: str, r: dict) -> str:
    mean = sum(r["trial_s"]) / r["n"]
    return (f"| {name} | {r['workers']} | {r['n']} | {r['wall_s']:.1f} | {r['per_min']:.1f} | "
            f"{r['steady_per_min']:.1f} | {mean:.2f} | "
            f"{r['overhead_s']:.2f} ({100 * r['overhead_s'] / mean:.0f}%) | {r['overhead_no_start_s']:.2f} "
            f"({100 * r['overhead_no_start_s'] / mean:.1f}%) | {r['start_s']:.1f} | {r['landed']}/{r['n']} |")


def envelope_projection(sample: int, tmp: Path, efficiency2: float) -> list[str]:
    cfg, src = cp.load_campaign("envelope")
    trials = cp.expand(cfg, src)
    step = len(trials) / sample
    picked = [dataclasses.replace(trials[int(i * step)], index=i) for i in range(sample)]
    r = fly(picked, 2, tmp / "envelope")
    mean, longest = sum(r["trial_s"]) / r["n"], max(r["trial_s"])
    n = len(trials)
    two = n * mean / (2 * efficiency2)
    big = r["start_s"] + math.ceil(n / 64) * mean + (longest - mean)
    return [f"envelope sample: {sample} of its {n} trials on 2 workers: mean trial {mean:.1f} s (longest "
            f"{longest:.1f} s), mean simulated {sum(r['sim_s']) / r['n']:.1f} s, landed {r['landed']}/{sample}",
            f"projected envelope wall time: 2 cores {two / 60:.0f} min ({two / 3600:.2f} h; 2-worker efficiency "
            f"{efficiency2:.2f}); 64-core cluster (64 one-thread workers) {big / 60:.1f} min "
            f"(ceil({n}/64) = {math.ceil(n / 64)} rounds of {mean:.1f} s + start {r['start_s']:.1f} s + tail)"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--geometric", type=int, default=12, help="geometric trials per case")
    ap.add_argument("--rendered", type=int, default=6, help="rendered trials per case")
    ap.add_argument("--envelope-sample", type=int, default=8, help="envelope trials flown for the projection (0: skip)")
    a = ap.parse_args()
    print(machine_ceiling(), flush=True)
    cases = [("geometric", _trials("fast-geometric", a.geometric, {"scenario.platform.motion.speed": 3.0,
                                                                    "max_time_s": 20.0})),
             ("rendered", _trials("default", a.rendered, {}))]
    print("| case | workers | trials | wall s | trials/min | trials/min after each worker's first | trial s (mean, "
          "in worker) | overhead s/trial (% of trial) | same without the cluster start | cluster start s | landed |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, trials in cases:
            for w in (1, 2):
                results[(name, w)] = r = fly(trials, w, Path(tmp) / f"{name}-{w}")
                print(_row(name, r), flush=True)
        for name, _ in cases:
            r1, r2 = results[(name, 1)], results[(name, 2)]
            print(f"{name}: 2 workers / 1 worker = {r2['per_min'] / r1['per_min']:.2f}x "
                  f"({r2['steady_per_min'] / r1['steady_per_min']:.2f}x after each worker's first trial)")
        eff = results[("rendered", 2)]["per_min"] / results[("rendered", 1)]["per_min"] / 2
        if a.envelope_sample:
            for line in envelope_projection(a.envelope_sample, Path(tmp), eff):
                print(line, flush=True)


if __name__ == "__main__":
    main()
