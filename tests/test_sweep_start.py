"""A sweep's start: the kernels compile once (the driver, on a local Ray) before the actors
start, a warm-up is not bounded by cluster.start_timeout_s, a kernel that does not compile
and a local Ray that does not start are one line and exit 3; and the runs go out longest
first (the parallel efficiency of the default sweep)."""

from __future__ import annotations

import math
import re

import pytest
import ray
from conftest import SMOKE, assert_one_line_error, runs_in
from fault_workers import FaultyWorker, set_faults

import qlambda
from jobs import sweep as sweep_mod
from jobs import vocab
from jobs.cli import cli_errors
from jobs.errors import SetupError
from jobs.ops import bench_sweep
from jobs.run import executor, local_ray
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.run.worker import learners_of
from jobs.vocab import EXIT_INTERNAL

COMPILE_ERROR = "numba 0.0 could not compile the pw kernel: Failed in nopython mode pipeline"


def test_a_kernel_that_does_not_compile_in_the_driver_is_one_line_and_exit_3(
        tmp_store, monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise qlambda.KernelCompileError(COMPILE_ERROR)

    monkeypatch.setattr(qlambda, "warm_up", broken)
    monkeypatch.delenv("QLAMBDA_DEBUG", raising=False)
    code = sweep_mod.main([*SMOKE, *tmp_store.overrides])
    err = capsys.readouterr().err
    assert code == EXIT_INTERNAL, f"a kernel that does not compile must exit 3, got {code}: {err}"
    assert_one_line_error(err, "numba 0.0", "pw kernel")
    assert not runs_in(tmp_store.uri, role=vocab.ROLE_SWEEP), "no parent run may be created"


def test_the_driver_says_it_compiles_and_how_long(monkeypatch, capsys):
    def slow(learners, *, step_api, progress, load):
        assert step_api is False, "the sweep needs the whole-run kernels only"
        assert load is False, "the driver runs no kernel: cached ones are not loaded in it"
        progress("compiling kernels (once per code version): q, fast, pw")
        return 41.2

    monkeypatch.setattr(qlambda, "warm_up", slow)
    assert driver.compile_kernels([("q", {})]) == 41.2
    err = capsys.readouterr().err
    assert err == "compiling kernels (once per code version): q, fast, pw ... 41 s\n", err
    monkeypatch.setattr(qlambda, "warm_up", lambda *a, **k: 0.0)
    driver.compile_kernels([("q", {})])
    assert capsys.readouterr().err == "", "kernels loaded from the cache: nothing to say"


def test_the_grid_learners_are_its_kernel_modules():
    table1 = load_sweep([])
    assert sorted(name for name, _ in learners_of(table1.specs)) == ["fast", "pw", "q"], \
        "Table 1 needs the q, fast and pw kernels, each once"


def test_a_local_ray_that_does_not_start_is_tried_once_more_then_reported(monkeypatch,
                                                                          capsys):
    calls = []

    def init(**kwargs):
        calls.append(kwargs)
        raise Exception("The current node timed out during startup. This could happen "
                        "because some of the raylet failed to startup.")

    monkeypatch.setattr(executor.ray, "init", init)
    monkeypatch.setattr(executor.ray, "shutdown", lambda: None)  # a test's Ray may be up
    cluster = executor.RayCluster(load_sweep(SMOKE).cluster)
    with pytest.raises(SetupError) as raised:
        cluster._start_local()
    message = str(raised.value)
    assert len(calls) == 2, f"ray.init must be tried twice, was tried {len(calls)} times"
    assert "timed out during startup" in message, f"Ray's own cause is missing: {message}"
    assert "logs" in message and "raylet.out" in message, f"no log folder named: {message}"
    assert "starting it once more" in capsys.readouterr().err, "the retry must be announced"
    assert [c["log_to_driver"] for c in calls] == [False, True], \
        "the lean head first, then Ray's own full start (its log monitor copies to the driver)"

    calls.clear()

    def flaky(**kwargs):
        if not calls:
            init(**kwargs)
        calls.append(kwargs)

    monkeypatch.setattr(executor.ray, "init", flaky)
    cluster._start_local()
    assert len(calls) == 2, "a second start that works is the end of it"


def test_longest_runs_go_first():
    table1 = load_sweep([])
    # Table 1's measured CPU per run (README): Q < Fast (any lambda) < PW, growing with lambda
    order = ["Q-learning", "Fast Q(0.5)", "PW Q(0.5)", "PW Q(0.7)", "PW Q(0.9)",
             "PW Q(0.95)", "PW Q(0.99)"]
    cost = {s.system: executor.run_cost(s) for s in table1.specs}
    ranked = sorted((name for name in order), key=cost.get)
    assert ranked == order, f"the cost model ranks the systems {ranked}"
    assert max(v for k, v in cost.items() if k.startswith("Fast")) < cost["PW Q(0.5)"]


def test_bench_sweep_efficiency_is_run_cpu_over_workers_times_the_run_phase():
    efficiency = bench_sweep.parallel_efficiency({"runs_cpu_s": 158.0, "run_phase_s": 87.8},
                                                 {"workers": "2"})
    assert math.isclose(efficiency, 158.0 / (2 * 87.8)), efficiency
    assert math.isnan(bench_sweep.parallel_efficiency({}, {"workers": "2"})), \
        "no run phase: no efficiency"


# --- on the module's local Ray (tests/conftest.py: ray_local) -----------------------------------
def test_a_kernel_that_does_not_compile_in_a_worker_is_one_line_and_exit_3(
        ray_local, tmp_store, capsys):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    set_faults(compile_error="pw")
    code = cli_errors(lambda _: driver.run_sweep(sweep, worker_cls=FaultyWorker), [],
                      sweep_mod.PROG)
    err = capsys.readouterr().err
    assert code == EXIT_INTERNAL, f"a worker's compile error must exit 3, got {code}: {err}"
    ours = [line for line in err.splitlines() if line.startswith(sweep_mod.PROG)]
    assert len(ours) == 1, f"expected one error line, got: {err}"
    assert "numba" in ours[0] and "pw kernel" in ours[0], f"must name numba, the kernel: {ours}"
    assert "Traceback" not in err, f"a traceback leaked: {err}"


def test_a_slow_warm_up_is_not_bounded_by_the_start_timeout(ray_local, tmp_path, capsys):
    """The first sweep places the actors (the pool stays warm in the caller's Ray); the
    second one (its store exists: nothing to overlap the warm-up with) warms for 3 s, beyond
    cluster.start_timeout_s, and must not fail for it."""
    set_faults()
    store = [*SMOKE, f"tracking.store_dir={tmp_path}"]
    assert driver.run_sweep(load_sweep(store), worker_cls=FaultyWorker) == 0
    set_faults(warm_delay_s=3.0)
    second = load_sweep([*store, "rerun=true", "cluster.start_timeout_s=1"])
    assert driver.run_sweep(second, worker_cls=FaultyWorker) == 0, \
        "a warm-up longer than cluster.start_timeout_s failed the sweep"
    err = capsys.readouterr().err
    assert re.search(r"workers loading kernels \.\.\. \d+ s", err), \
        f"a long warm-up must be announced, with its seconds: {err}"
    set_faults()


def test_the_lean_start_leaves_ray_alone_with_a_dashboard_or_a_moved_private_api(monkeypatch):
    plain = ray._private.node.Node
    with local_ray.lean_head(dashboard=True) as lean:
        assert lean is False and ray._private.node.Node is plain, \
            "cluster.dashboard=true must get Ray's full start"
    with pytest.raises(RuntimeError), local_ray.lean_head(dashboard=False) as lean:
        assert lean and issubclass(ray._private.node.Node, plain), "no lean head swapped in"
        raise RuntimeError("ray.init failed")
    assert ray._private.node.Node is plain, "Ray's own Node must be back after a failed start"
    monkeypatch.setattr(ray._private.node, "Node", object)  # a Ray whose Node has moved on
    with local_ray.lean_head(dashboard=False) as lean:
        assert lean is False and ray._private.node.Node is object, "the plain start, untouched"
