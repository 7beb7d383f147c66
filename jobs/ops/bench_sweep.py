"""Time the default sweep end to end: ``python -m jobs.bench_sweep [overrides...]``.

Runs ``python -m jobs.sweep`` exactly as a user would (default: the full Table 1, 220 runs of
5M steps, local Ray, SQLite store, the Table 1 report at the end) in a fresh temporary
directory, and prints the wall time of the whole command and where it went, from the
numbers the sweep records on its parent run. Target: under 3 minutes on a 2-core laptop.
Run it on a quiet machine; ``--keep DIR`` keeps the store for a look in the MLflow UI.

It also reports the parallel efficiency (target: at least 0.9), of the run phase and of the
whole command:

    efficiency = sum of the runs' CPU seconds / (workers x wall seconds of the run phase)
    whole-command efficiency = the same sum / (workers x wall seconds of the command)

where a run's CPU seconds are its own thread-CPU time (the learning loop; what Table 1
reports), and the run phase lasts from the first run handed to an actor until the last
result is recorded in MLflow: Ray's start, the kernels' warm-up, the imports and the
Table 1 report are outside it (and inside the whole command's). 1.0 is every worker
computing a run all the time; what is
missing went to the driver (dispatching, MLflow writes: its CPU is shown), Ray's own
processes, per-run overhead in the actors (mazes, results), other programs on the machine,
and idle workers at the end.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mlflow.tracking import MlflowClient

from jobs import vocab


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m jobs.bench_sweep", description=__doc__)
    parser.add_argument("--keep", metavar="DIR", help="run in DIR and keep the store there")
    parser.add_argument("overrides", nargs="*", help="passed to jobs.sweep (default: none)")
    return parser.parse_args(argv)


def latest_sweep(client, experiment_id: str):
    """The newest sweep's parent run in the experiment, or None."""
    runs = client.search_runs([experiment_id], f"tags.`{vocab.TAG_ROLE}` = "
                              f"'{vocab.ROLE_SWEEP}'", order_by=["attributes.start_time DESC"],
                              max_results=1)
    return runs[0] if runs else None


def parent_numbers(store: Path) -> dict[str, float]:
    client = MlflowClient(tracking_uri=vocab.local_store_uri(store))
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    run = latest_sweep(client, exp.experiment_id)
    return dict(run.data.metrics) | {"params": run.data.params} if run else {}


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.keep:
        Path(args.keep).mkdir(parents=True, exist_ok=True)
        return bench(args, Path(args.keep))
    workdir = Path(tempfile.mkdtemp(prefix="qlambda-bench-"))
    try:
        return bench(args, workdir)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
        print(f"bench: removed {workdir} (--keep DIR keeps the store and the report)")


def bench(args: argparse.Namespace, workdir: Path) -> int:
    cmd = [sys.executable, "-m", "jobs.sweep", *args.overrides]
    print(f"bench: {' '.join(cmd[1:])} in {workdir} on {os.cpu_count()} cores", flush=True)
    started = time.perf_counter()
    proc = subprocess.run(cmd, cwd=workdir, stdout=subprocess.PIPE, text=True)
    wall = time.perf_counter() - started
    sys.stdout.write(proc.stdout[-3000:])
    if proc.returncode != 0:
        print(f"bench: the sweep exited {proc.returncode} after {wall:.1f} s", file=sys.stderr)
        return proc.returncode
    n = parent_numbers(workdir / vocab.DEFAULT_STORE_DIR)
    params = n.pop("params", {})
    sweep_wall = n.get("wall_time_s", float("nan"))
    print(f"\nbench: wall time of `python -m jobs.sweep {' '.join(args.overrides)}`: "
          f"{wall:.1f} s ({wall / 60:.2f} min) for {params.get('runs', '?')} runs "
          f"({n.get('runs_finished', 0):.0f} finished, {n.get('runs_skipped', 0):.0f} skipped)")
    print(f"bench:   sweep (plan .. parent run ended): {sweep_wall:.1f} s, of which Ray start "
          f"{n.get('ray_start_s', 0):.1f} s, first warm worker "
          f"{n.get('workers_ready_s', 0):.1f} s, "
          f"MLflow writes {n.get('tracking_write_s', 0):.1f} s")
    print(f"bench:   kernels: compiled by the driver in {n.get('kernels_compile_s', 0):.1f} s "
          f"(0: loaded from the cache), loaded by the first worker in "
          f"{n.get('workers_warm_s', 0):.1f} s")
    print(f"bench:   CPU of the runs themselves: {n.get('runs_cpu_s', 0):.1f} s over "
          f"{params.get('workers', '?')} workers")
    efficiency = parallel_efficiency(n, params)
    if math.isnan(efficiency):
        print("bench: no run phase recorded (nothing ran, or a sweep older than the "
              "run-phase account): no parallel efficiency")
    else:
        phase, machine = n["run_phase_s"], n.get("machine_cpu_s", float("nan"))
        runs, actors = n.get("runs_cpu_s", 0.0), n.get("actors_cpu_s", 0.0)
        driver, ray_own = n.get("driver_cpu_s", 0.0), n.get("ray_cpu_s", 0.0)
        print(f"bench: run phase (first run handed to a worker .. last result recorded): "
              f"{phase:.1f} s wall; in it the machine's {os.cpu_count()} cores were busy "
              f"{machine:.1f} of {os.cpu_count() * phase:.1f} CPU-s: the runs {runs:.1f}, "
              f"the actors around their runs {actors - runs:.1f}, the driver {driver:.1f}, "
              f"Ray's own processes {ray_own:.1f}, other programs "
              f"{machine - actors - driver - ray_own:.1f}")
        print(f"bench: parallel efficiency = run CPU / (workers x run phase) = {runs:.1f} / "
              f"({params.get('workers', '?')} x {phase:.1f}) = {efficiency:.3f} (target "
              f">= 0.9: {'MET' if efficiency >= 0.9 else 'MISSED'})")
        before = n.get("run_phase_start_s", float("nan"))
        print(f"bench: outside the run phase, {wall - phase:.1f} s: from the sweep's start to "
              f"the first run {before:.1f} s (kernels {n.get('kernels_compile_s', 0):.1f}, "
              f"Ray start {n.get('ray_start_s', 0):.1f}, the store and the actors' warm-up "
              f"meanwhile), and {wall - phase - before:.1f} s before and after the sweep "
              f"(Python, imports, the config; the Table 1 report, Ray's shutdown, exit)")
        whole = parallel_efficiency(n, params, over_s=wall)
        print(f"bench: whole-command efficiency = run CPU / (workers x command wall) = "
              f"{runs:.1f} / ({params.get('workers', '?')} x {wall:.1f}) = {whole:.3f} "
              f"(target >= 0.9: {'MET' if whole >= 0.9 else 'MISSED'})")
    print(f"bench: wall time target < 180 s: {'MET' if wall < 180 else 'MISSED'}")
    return 0


def parallel_efficiency(metrics: dict[str, float], params: dict[str, str],
                        over_s: float | None = None) -> float:
    """Sum of the runs' CPU seconds / (workers x wall seconds of the run phase, or of
    ``over_s``: the whole command's); NaN when the sweep recorded no run phase (nothing
    ran)."""
    try:
        workers = int(params.get("workers", 0))
    except (TypeError, ValueError):
        workers = 0
    phase = metrics.get("run_phase_s", 0.0)
    if workers <= 0 or not phase:
        return float("nan")
    return metrics.get("runs_cpu_s", 0.0) / (workers * (over_s or phase))


if __name__ == "__main__":
    sys.exit(main())
