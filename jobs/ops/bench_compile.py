"""Cold-start cost of the kernels: compile time and peak memory from an empty kernel cache.

    python -m jobs.bench_compile [--json out.json]

Each measurement is a fresh Python process with a kernel cache of its own (a tmp
QLAMBDA_KERNEL_CACHE), as a fresh clone, CI or a new node sees it:

- ``table1``: the whole-run kernels the Table 1 preset runs (Q-learning, PW, Fast Q(lambda));
- ``all``: every kernel of the package (every learner's whole-run, replay and step-API
  kernels, the maze walk);
- ``warm``: ``all`` again on the cache the previous process left: the load time.

Targets (issue 17): table1 <= 60 s, all <= 120 s, a compiling process <= 1 GB resident.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

TARGETS = {"table1_s": 60.0, "all_s": 120.0, "peak_mb": 1024.0}
TABLE1 = ("q", "pw", "fast")

CHILD = """
import json, resource, sys, time
started = time.perf_counter()
import qlambda
imported = time.perf_counter()
names = json.loads(sys.argv[1])
qlambda.warm_up(None if names is None else [(n, {}) for n in names],
                step_api=names is None)
print(json.dumps({"import_s": imported - started,
                  "compile_s": time.perf_counter() - imported,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def measure_once(names, cache: str) -> dict:
    env = dict(os.environ, QLAMBDA_KERNEL_CACHE=cache)
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(names)], env=env,
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure() -> dict:
    with tempfile.TemporaryDirectory(prefix="qlambda-bench-compile-") as tmp:
        table1 = measure_once(list(TABLE1), os.path.join(tmp, "table1"))
        every = measure_once(None, os.path.join(tmp, "all"))
        warm = measure_once(None, os.path.join(tmp, "all"))
    return {"table1": table1, "all": every, "warm": warm}


def verdicts(rows: dict) -> dict:
    peak = max(rows["table1"]["peak_mb"], rows["all"]["peak_mb"])
    checks = {
        f"table1 kernels, cold (<= {TARGETS['table1_s']:g} s)":
            (rows["table1"]["compile_s"], rows["table1"]["compile_s"] <= TARGETS["table1_s"]),
        f"every kernel, cold (<= {TARGETS['all_s']:g} s)":
            (rows["all"]["compile_s"], rows["all"]["compile_s"] <= TARGETS["all_s"]),
        f"peak resident MB of a compiling process (<= {TARGETS['peak_mb']:g})":
            (peak, peak <= TARGETS["peak_mb"]),
        "every kernel, loaded from the cache (s)": (rows["warm"]["compile_s"], "report"),
    }
    return {k: {"value": v, "ok": ok} for k, (v, ok) in checks.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m jobs.bench_compile",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    rows = measure()
    checks = verdicts(rows)
    print(f"{'measurement':10} {'import s':>9} {'compile s':>10} {'peak MB':>8}")
    for name, row in rows.items():
        print(f"{name:10} {row['import_s']:9.1f} {row['compile_s']:10.1f} {row['peak_mb']:8.0f}")
    print()
    for name, check in checks.items():
        verdict = "" if check["ok"] == "report" else ("PASS" if check["ok"] else "FAIL")
        print(f"{name:58} {check['value']:7.1f}  {verdict}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"measurements": rows, "checks": checks}, f, indent=2)
    return 0 if all(c["ok"] for c in checks.values() if c["ok"] != "report") else 1


if __name__ == "__main__":
    sys.exit(main())
