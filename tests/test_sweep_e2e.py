"""End to end on a real local Ray and a real MLflow SQLite store: the smoke preset records
the parent and child runs with every param, metric, curve and tag; a second invocation
starts nothing; a deleted child run is redone, alone; results are bit-identical on any
worker, in any order, and equal to what the core computes in this process."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SMOKE, runs_in

import qlambda
from jobs import sweep as sweep_mod
from jobs import vocab
from jobs.ops import nightly
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.run.grid import RunSpec
from jobs.run.worker import WorkerCore

pytestmark = pytest.mark.usefixtures("ray_local")
DETERMINISTIC = ("curve", "block_ends", "final_performance", "total_performance", "updates",
                 "goals", "steps", "updates_per_step")  # everything but the measured CPU time


def by_key(runs) -> dict[str, object]:
    return {r.data.tags[vocab.TAG_RUN_KEY]: r for r in runs}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """One smoke sweep into a fresh store, shared by the checks below."""
    from conftest import Store

    store = Store(tmp_path_factory.mktemp("e2e") / "qlambda-runs")
    code = sweep_mod.main([*SMOKE, *store.overrides])
    assert code == 0, "the smoke sweep must succeed"
    return store, load_sweep([*SMOKE, *store.overrides])


def test_parent_run_records_the_sweep(smoke):
    store, sweep = smoke
    parents = runs_in(store.uri, role=vocab.ROLE_SWEEP)
    assert len(parents) == 1, "one parent run per invocation"
    parent = parents[0]
    tags, params = parent.data.tags, parent.data.params
    assert parent.info.status == "FINISHED"
    assert tags[vocab.TAG_PRESET] == "smoke" and tags[vocab.TAG_SWEEP_ID] == sweep.sweep_id
    assert tags[vocab.TAG_RESULTS_VERSION] == str(qlambda.RESULTS_VERSION)
    assert tags[vocab.TAG_CODE_VERSION].startswith(qlambda.__version__)
    assert vocab.TAG_GIT_COMMIT in tags and "qlambda.host" in tags
    assert params[vocab.P_RUNS] == "6" and params["runs_to_start"] == "6"
    assert params["pkg.numpy"] == np.__version__, "package versions on the parent"
    assert parent.data.metrics["runs_finished"] == 6
    client = store.client()
    names = {f.path for f in client.list_artifacts(parent.info.run_id)}
    assert {"config.yaml", "provenance.json", vocab.A_RUNS} <= names, names
    config = client.download_artifacts(parent.info.run_id, "config.yaml")
    assert "preset: smoke" in open(config).read(), "the full resolved config"
    listing = json.load(open(client.download_artifacts(parent.info.run_id, vocab.A_RUNS)))
    assert {r["key"] for r in listing["runs"]} == set(sweep.keys)


def test_child_runs_carry_every_param_metric_curve_and_tag(smoke):
    store, sweep = smoke
    parent = runs_in(store.uri, role=vocab.ROLE_SWEEP)[0]
    children = by_key(runs_in(store.uri, role=vocab.ROLE_POINT))
    assert set(children) == set(sweep.keys), "one child run per grid point, keyed"
    client = store.client()
    for spec in sweep.specs:
        run = children[spec.key]
        tags, params, metrics = run.data.tags, run.data.params, run.data.metrics
        assert run.info.status == "FINISHED"
        assert tags[vocab.TAG_PARENT] == parent.info.run_id
        assert tags[vocab.TAG_ROLE] == vocab.ROLE_POINT
        assert tags[vocab.TAG_SYSTEM] == spec.system and tags[vocab.TAG_PRESET] == "smoke"
        for tag in (vocab.TAG_CODE_VERSION, vocab.TAG_RESULTS_VERSION, vocab.TAG_GIT_COMMIT,
                    vocab.TAG_SWEEP_ID):
            assert tags.get(tag), f"child run lacks tag {tag}"
        missing = set(vocab.POINT_PARAMS) - set(params)
        assert not missing, f"child run lacks params {missing}"
        assert params["algorithm"] == spec.algorithm and float(params["lam"]) == spec.lam
        assert int(params["shortest_path"]) > 0
        missing = set(vocab.POINT_METRICS) - set(metrics)
        assert not missing, f"child run lacks metrics {missing}"
        blocks = spec.steps // spec.monitor_every
        for curve in vocab.CURVES:
            history = client.get_metric_history(run.info.run_id, curve)
            assert [m.step for m in history] == \
                [spec.monitor_every * (i + 1) for i in range(blocks)], \
                f"{curve}: the smoke preset logs every block, step = environment steps"
        reward = [m.value for m in client.get_metric_history(run.info.run_id, vocab.C_REWARD)]
        cumulative = [m.value for m in client.get_metric_history(run.info.run_id,
                                                                 vocab.C_CUMULATIVE)]
        assert cumulative == pytest.approx(np.cumsum(reward).tolist(), rel=1e-12)
        assert metrics[vocab.M_TOTAL] == pytest.approx(cumulative[-1], rel=1e-12)


def test_recorded_results_equal_the_core_computed_here(smoke):
    """Determinism across processes: what an actor computed is what run_one gives here."""
    store, sweep = smoke
    children = by_key(runs_in(store.uri, role=vocab.ROLE_POINT))
    core = WorkerCore()
    for spec in sweep.specs:
        mine = core.run(spec.to_dict())["result"]
        logged = children[spec.key].data.metrics
        assert logged[vocab.M_FINAL] == mine["final_performance"], spec.label()
        assert logged[vocab.M_TOTAL] == mine["total_performance"], spec.label()
        assert logged[vocab.M_GOALS] == mine["goals"], spec.label()
        assert logged[vocab.M_UPDATES_PER_STEP] == mine["updates_per_step"], spec.label()


def test_same_point_is_bit_identical_on_any_worker_in_any_order(smoke, ray_local):
    _, sweep = smoke
    ray = ray_local
    actor = ray.remote(num_cpus=0)(WorkerCore)  # the sweeps' warm pool holds the CPUs
    a, b = actor.remote(), actor.remote()
    specs = [s.to_dict() for s in sweep.specs]
    forward = ray.get([a.run.remote(s) for s in specs])
    backward = ray.get([b.run.remote(s) for s in reversed(specs)])[::-1]
    assert ray.get(a.ready.remote())["pid"] != ray.get(b.ready.remote())["pid"]
    for one, two in zip(forward, backward, strict=True):
        for field in DETERMINISTIC:
            assert one["result"][field] == two["result"][field], \
                f"{field} differs between workers for {RunSpec.from_dict(specs[0]).label()}"


def newest_sweep(store):
    return max(runs_in(store.uri, role=vocab.ROLE_SWEEP), key=lambda r: r.info.start_time)


def test_a_sweep_that_reused_every_run_has_the_same_table_for_the_nightly(smoke):
    store, _ = smoke

    def table(run):
        night = nightly.night_from_store(store.uri, run.info.run_id)
        return [(r.system, r.n_runs, r.total.mean) for r in night.rows]

    first = newest_sweep(store)
    assert sweep_mod.main([*SMOKE, *store.overrides]) == 0  # starts nothing: reuses all 6
    assert table(newest_sweep(store)) == table(first) != [], \
        "a nightly baseline must count reused runs"


def test_second_invocation_starts_nothing_and_deleted_run_is_redone_alone(smoke, capsys):
    store, sweep = smoke
    before = by_key(runs_in(store.uri, role=vocab.ROLE_POINT))
    assert sweep_mod.main([*SMOKE, *store.overrides]) == 0
    after = by_key(runs_in(store.uri, role=vocab.ROLE_POINT))
    assert {k: r.info.run_id for k, r in after.items()} == \
        {k: r.info.run_id for k, r in before.items()}, "a second invocation must start nothing"
    newest = newest_sweep(store)
    assert newest.data.params["runs_to_start"] == "0" and newest.data.params["runs_skipped"] == "6"
    assert "0 finished, 6 skipped" in capsys.readouterr().out

    victim = sweep.specs[2]
    store.client().delete_run(before[victim.key].info.run_id)
    assert sweep_mod.main([*SMOKE, *store.overrides]) == 0
    runs = runs_in(store.uri, role=vocab.ROLE_POINT)
    keys = [r.data.tags[vocab.TAG_RUN_KEY] for r in runs if r.info.status == "FINISHED"]
    assert sorted(keys) == sorted(sweep.keys), "every grid point exactly once"
    redone = {r.data.tags[vocab.TAG_RUN_KEY]: r.info.run_id for r in runs}
    changed = {k for k in sweep.keys if redone[k] != before[k].info.run_id}
    assert changed == {victim.key}, "exactly the deleted run must be redone"
    assert by_key(runs)[victim.key].data.metrics[vocab.M_FINAL] == \
        before[victim.key].data.metrics[vocab.M_FINAL], "and give the same result"


def test_rerun_true_runs_every_point_again(smoke):
    store, sweep = smoke
    before = len(runs_in(store.uri, role=vocab.ROLE_POINT))
    result = {}
    again = load_sweep([*SMOKE, *store.overrides, "rerun=true", "maze.count=1"])
    assert driver.run_sweep(again, result=result) == 0
    children = runs_in(store.uri, role=vocab.ROLE_POINT)
    assert len(children) == before + 3
    mine = [r for r in children if r.data.tags[vocab.TAG_PARENT] == result["parent_run_id"]]
    assert len(mine) == 3, "run_sweep tells the caller its parent run"


def test_curve_resolution_is_deliberate(tmp_store):
    """curve_every subsamples the blocks, always keeping the last one."""
    assert sweep_mod.main([*SMOKE, *tmp_store.overrides, "maze.count=1", "seeds=[3]",
                           "tracking.curve_every=3000"]) == 0
    client = tmp_store.client()
    for run in runs_in(tmp_store.uri, role=vocab.ROLE_POINT):
        steps = [m.step for m in client.get_metric_history(run.info.run_id, vocab.C_REWARD)]
        assert steps == [3000, 6000, 9000, 12000, 15000, 18000, 20000], steps


def test_the_table1_report_is_called_with_the_parent_run(tmp_store, monkeypatch):
    from jobs.report import results

    calls = []

    def prepare(uri, exp, parent, *, out_dir=None):
        calls.append((uri, exp, parent, {"out_dir": out_dir}))
        raise RuntimeError("not built here")  # a report that fails is a warning

    monkeypatch.setattr(results, "prepare", prepare)
    assert sweep_mod.main(["experiment=smoke", "maze.count=1", "seeds=[5]",
                           *tmp_store.overrides]) == 0
    parent = runs_in(tmp_store.uri, role=vocab.ROLE_SWEEP)[0]
    assert len(calls) == 1, "the report runs once at the end of every sweep"
    uri, exp, parent_id, kw = calls[0]
    assert (uri, exp, parent_id) == (tmp_store.uri, "qlambda", parent.info.run_id)
    assert str(kw["out_dir"]).startswith(str(tmp_store.dir)), "report files stay in the store"
