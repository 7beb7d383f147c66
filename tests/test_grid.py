"""The plan step is pure: config -> RunSpecs with stable keys -> runs to start and to skip."""

from __future__ import annotations

import dataclasses
import json

import pytest

import qlambda
from jobs.errors import UserError
from jobs.run.grid import RunSpec, parse_sweep, plan, run_key, sweep_id
from jobs.run.sweep import compose_config, load_sweep, resolve

TABLE1_SYSTEMS = {("q", 0.0, 0.0)} | {
    (a, lam, beta) for a in ("fast", "pw")
    for lam, beta in ((0.5, 0.0), (0.7, 0.1), (0.9, 0.2), (0.95, 0.3), (0.99, 0.4))}


def systems(sweep) -> set[tuple[str, float, float]]:
    return {(s.algorithm, s.lam, s.beta) for s in sweep.specs}


def test_default_is_table1_of_the_paper():
    sweep = load_sweep([])
    assert sweep.preset == "table1", "the default preset must be table1"
    assert len(sweep.specs) == 220, "Table 1 is 20 mazes x 11 systems x 1 seed"
    assert systems(sweep) == TABLE1_SYSTEMS, "the 11 systems with the paper's beta per lambda"
    assert {s.maze_index for s in sweep.specs} == set(range(20))
    one = sweep.specs[0]
    assert (one.steps, one.gamma, one.maze_size, one.maze_blocked, one.cutoff) == \
        (5_000_000, 0.99, 100, 0.2, 0.01), "the paper's settings"
    assert {s.seed for s in sweep.specs} == {0}


def test_smoke_and_lambda_beta_presets():
    smoke = load_sweep(["experiment=smoke"])
    assert systems(smoke) == {("q", 0.0, 0.0), ("fast", 0.9, 0.2), ("pw", 0.9, 0.2)}
    assert len(smoke.specs) == 6 and smoke.specs[0].steps == 20_000, "smoke: seconds, not minutes"
    grid = load_sweep(["experiment=lambda_beta"])
    fast = systems(grid) - {("q", 0.0, 0.0)}
    lambdas, betas = {lam for _, lam, _ in fast}, {b for _, _, b in fast}
    assert len(lambdas) == 5 and len(betas) == 6, "lambda_beta: 5 lambdas, 6 betas"
    assert fast == {("fast", lam, b) for lam in lambdas for b in betas}, "the full product"


def test_command_line_overrides_reach_the_grid():
    sweep = load_sweep(["experiment=smoke", "seeds=[0,1,2]", "maze.size=50"])
    assert len(sweep.specs) == 18, "3 seeds x 2 mazes x 3 systems"
    assert {s.seed for s in sweep.specs} == {0, 1, 2}
    assert {s.maze_size for s in sweep.specs} == {50}


def test_null_options_record_the_cores_defaults():
    spec = load_sweep(["experiment=smoke"]).specs[0]
    default = qlambda.learners.OPTIONS["rescale_threshold"].default  # the registry's
    assert default == qlambda.learners.fast.DEFAULT_RESCALE_THRESHOLD
    assert spec.rescale_threshold == default, "rescale_threshold=null must record the real value"


def test_run_key_is_stable_and_ignores_spelling():
    a = load_sweep(["experiment=smoke"]).specs
    b = load_sweep(["experiment=smoke", "systems.betas=[0.2]", "run.gamma=0.99",
                    "systems.baseline.beta=0"]).specs
    assert [s.key for s in a] == [s.key for s in b], "0 and 0.0 must give the same key"
    assert len(a[0].key) == 16 and all(c in "0123456789abcdef" for c in a[0].key)
    canonical = a[0].canonical_json()
    assert json.loads(canonical) == a[0].to_dict() and " " not in canonical
    assert list(json.loads(canonical)) == sorted(json.loads(canonical)), "sorted keys"


@pytest.mark.parametrize("field", [f.name for f in dataclasses.fields(RunSpec)])
def test_every_field_of_a_spec_changes_its_key(field):
    spec = load_sweep(["experiment=smoke"]).specs[1]
    value = getattr(spec, field)
    changed = {bool: lambda v: not v, int: lambda v: v + 1, float: lambda v: v / 2 + 0.01,
               str: lambda v: v + "x", tuple: lambda v: (v[0] + 1, v[1]),
               type(None): lambda v: (2, 2) if "maze" in field else 0.5}[type(value)](value)
    other = dataclasses.replace(spec, **{field: changed})
    assert other.key != spec.key, f"{field} determines the result, so it must be in the key"


def test_results_version_is_in_the_key_and_code_version_is_not(monkeypatch):
    spec = load_sweep(["experiment=smoke"]).specs[0]
    before = run_key(spec)
    monkeypatch.setattr(qlambda, "__version__", "9.9.9")
    assert run_key(spec) == before, "a refactor (new code version) must reuse runs"
    monkeypatch.setattr(qlambda, "RESULTS_VERSION", qlambda.RESULTS_VERSION + 1)
    assert run_key(spec) != before, "a new RESULTS_VERSION must change every key"


def test_spec_round_trips_through_a_plain_dict():
    spec = load_sweep(["experiment=smoke", "maze.start=[1,2]"]).specs[0]
    again = RunSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert again == spec and again.key == spec.key, "what crosses Ray must come back equal"


def test_plan_skips_finished_keys_and_rerun_forces():
    specs = load_sweep(["experiment=smoke"]).specs
    finished = {specs[0].key: "run-a", specs[3].key: "run-b"}
    p = plan(specs, finished)
    assert [s.key for s in p.todo] == [s.key for i, s in enumerate(specs) if i not in (0, 3)]
    assert [(s.key, rid) for s, rid in p.skip] == [(specs[0].key, "run-a"), (specs[3].key, "run-b")]
    forced = plan(specs, finished, rerun=True)
    assert len(forced.todo) == len(specs) and not forced.skip, "rerun=true runs everything"


def test_duplicate_points_are_one_run_and_sweep_id_ignores_order():
    once = load_sweep(["experiment=smoke", "seeds=[0]"])
    twice = load_sweep(["experiment=smoke", "seeds=[0,0]"])
    assert twice.keys == once.keys, "the same grid point twice must be one run"
    assert sweep_id(reversed(once.keys)) == once.sweep_id


def _reject(overrides, *needles):
    with pytest.raises(UserError) as info:
        parse_sweep(resolve(compose_config(overrides)))
    message = str(info.value)
    assert "\n" not in message, f"error must be one line: {message!r}"
    for needle in needles:
        assert needle in message, f"error must name {needle!r}: {message}"


@pytest.mark.parametrize("overrides, needles", [
    (["systems.lambdas=[1.5]"], ["systems.lambdas", "1.5", "[0, 1]"]),
    (["systems.lambdas=[-0.1]"], ["systems.lambdas"]),
    (["systems.betas=[0.1,0.2]"], ["systems.betas", "systems.lambdas"]),
    (["run.steps=0"], ["run.steps"]),
    (["run.steps=-5"], ["run.steps"]),
    (["run.steps=abc"], ["run.steps", "integer"]),
    (["run.gamma=1.5"], ["run.gamma"]),
    (["seeds=[]"], ["empty", "seeds"]),
    (["maze.count=0"], ["empty", "maze.count"]),
    (["systems.baseline=null", "systems.algorithms=[]"], ["empty", "systems"]),
    (["+bogus=1"], ["bogus"]),
    (["+maze.colour=red"], ["maze.colour"]),
    (["systems.algorithms=[tree_backup]"], ["tree_backup"]),  # not a learner here
    (["systems.trace=dutch"], ["systems.trace", "dutch"]),
    (["maze.blocked=0.95"], ["maze.blocked"]),
    (["maze.size=2"], ["maze.size"]),
    (["maze.start=[0,0]"], ["maze.start"]),
    (["tracking.uri=nowhere"], ["tracking.uri"]),
    (["cluster.address=not an address"], ["cluster.address"]),
    (["cluster.address=auto", "cluster.num_cpus=2"], ["cluster.num_cpus"]),
    (["maze.count=4000"], ["12000 runs", "max_runs", "confirm=true"]),
])
def test_bad_values_are_rejected_naming_the_key(overrides, needles):
    _reject(["experiment=smoke", *overrides], *needles)


def test_a_big_grid_runs_with_confirmation():
    sweep = load_sweep(["experiment=smoke", "maze.count=4000", "confirm=true"])
    assert len(sweep.specs) == 12000
