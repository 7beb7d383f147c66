"""The load benchmark: ``python -m jobs.bench_load [--runs 1000] [--workers 2] [--keep DIR]``.

Runs ``python -m jobs.sweep`` as a user would, on a grid of ``--runs`` short runs (12x12
mazes, 10,000 steps each, 5 systems x 10 mazes x runs/50 seeds; local Ray with ``--workers``
CPUs, the default SQLite store in a fresh directory), checks that the store holds every run
exactly once, then times ``python -m jobs.table1`` over them. It prints

  orchestration overhead per run = (sweep wall time - sum of the runs' CPU / workers) / runs

(scheduling, Ray round trips, MLflow writes: everything beyond the runs' own work), also
without the one-off Ray start and kernel warm-up, and the table's time. Targets: <= 30 ms per
run with the SQLite default, table1 <= 10 s. Run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mlflow.tracking import MlflowClient

from jobs import vocab
from jobs.ops.bench_sweep import latest_sweep

SYSTEMS = ["systems.lambdas=[0.7,0.9]", "systems.betas=[0.2]"]  # Q + Fast/PW at 2 lambdas: 5
MAZES = 10
TARGET_MS, TABLE_TARGET_S = 30.0, 10.0


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m jobs.bench_load", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=1000, help="grid size (a multiple of 50)")
    parser.add_argument("--workers", type=int, default=2, help="local Ray CPUs (= actors)")
    parser.add_argument("--steps", type=int, default=10_000, help="steps per run")
    parser.add_argument("--keep", metavar="DIR", help="run in DIR and keep the store there")
    parser.add_argument("overrides", nargs="*", help="more jobs.sweep overrides")
    return parser.parse_args(argv)


def grid_overrides(args: argparse.Namespace) -> list[str]:
    seeds = max(1, args.runs // (5 * MAZES))
    return ["experiment=smoke", "preset=load", "report=false", f"maze.count={MAZES}",
            f"seeds=[{','.join(map(str, range(seeds)))}]", *SYSTEMS,
            f"run.steps={args.steps}", "run.monitor_every=10000", "run.final_window=10000",
            f"cluster.num_cpus={args.workers}", *args.overrides]


def store_numbers(uri: str) -> tuple[Any, int, int]:
    """The newest sweep's parent run; its FINISHED child runs and their distinct keys."""
    client = MlflowClient(tracking_uri=uri)
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    parent = latest_sweep(client, exp.experiment_id)
    keys, token = [], None
    while True:
        page = client.search_runs([exp.experiment_id], f"tags.`{vocab.TAG_ROLE}` = "
                                  f"'{vocab.ROLE_POINT}' and attributes.status = 'FINISHED'",
                                  max_results=1000, page_token=token)
        keys += [r.data.tags[vocab.TAG_RUN_KEY] for r in page]
        token = page.token
        if not token:
            break
    return parent, len(keys), len(set(keys))


def timed(cmd: list[str], cwd: Path) -> tuple[float, subprocess.CompletedProcess]:
    started = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    return time.perf_counter() - started, proc


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="qlambda-load-"))
    workdir.mkdir(parents=True, exist_ok=True)
    store = workdir / vocab.DEFAULT_STORE_DIR
    uri = vocab.local_store_uri(store)
    cmd = [sys.executable, "-m", "jobs.sweep", *grid_overrides(args)]
    print(f"bench_load: {' '.join(cmd[1:])}\n  in {workdir} on {os.cpu_count()} cores",
          flush=True)
    wall, proc = timed(cmd, workdir)
    if proc.returncode != 0:
        print(proc.stdout[-2000:], proc.stderr[-2000:], sep="\n", file=sys.stderr)
        print(f"bench_load: the sweep exited {proc.returncode} after {wall:.1f} s",
              file=sys.stderr)
        return proc.returncode
    parent, finished, distinct = store_numbers(uri)
    m, params = parent.data.metrics, parent.data.params
    runs, workers = int(m.get("runs_finished", 0)), int(params.get("workers", args.workers))
    sweep_wall, cpu = m["wall_time_s"], m["runs_cpu_s"]
    startup = m.get("ray_start_s", 0.0) + m.get("workers_ready_s", 0.0)
    per_run = (sweep_wall - cpu / workers) / max(runs, 1) * 1000
    steady = (sweep_wall - startup - cpu / workers) / max(runs, 1) * 1000
    once = finished == distinct == int(params.get("runs", -1))
    print(f"bench_load: {finished} FINISHED child runs, {distinct} distinct run keys "
          f"(grid: {params.get('runs')}): {'all recorded once' if once else 'MISMATCH'}")
    print(f"bench_load: command {wall:.1f} s; sweep {sweep_wall:.1f} s = Ray start "
          f"{m.get('ray_start_s', 0):.1f} s + first warm worker {m.get('workers_ready_s', 0):.1f}"
          f" s + runs; runs' CPU {cpu:.2f} s on {workers} workers; MLflow writes "
          f"{m.get('tracking_write_s', 0):.1f} s")
    print(f"bench_load: orchestration overhead per run: {per_run:.1f} ms "
          f"(without Ray start and warm-up: {steady:.1f} ms); target <= {TARGET_MS:g} ms: "
          f"{'MET' if per_run <= TARGET_MS else 'MISSED'}")
    table_s, table = timed([sys.executable, "-m", "jobs.table1", "--tracking-uri", uri,
                            "--parent-run", parent.info.run_id, "--out", str(workdir / "table1")],
                           workdir)
    status = "ok" if table.returncode == 0 else f"exit {table.returncode}: {table.stderr[-500:]}"
    print(f"bench_load: python -m jobs.table1 over {runs} runs: {table_s:.1f} s ({status}); "
          f"target <= {TABLE_TARGET_S:g} s: {'MET' if table_s <= TABLE_TARGET_S else 'MISSED'}")
    ok = once and per_run <= TARGET_MS and table_s <= TABLE_TARGET_S
    return 0 if ok and table.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
