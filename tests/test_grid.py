"""The plan step is pure: config -> RunSpecs with stable keys -> runs to start and to skip."""

from __future__ import annotations

import dataclasses
import json

import pytest

import qlambda
from jobs import sweep as sweep_entry
from jobs.errors import UserError
from jobs.run.config import compose_config, load_sweep, resolve
from jobs.run.grid import RunSpec, parse_sweep, plan, run_key, sweep_id
from jobs.vocab import EXIT_USAGE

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
    pw = next(s for s in sweep.specs if s.algorithm == "pw")
    assert (one.steps, one.gamma, one.maze_size, one.maze_blocked, pw.option("cutoff")) == \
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
    spec = next(s for s in load_sweep(["experiment=smoke"]).specs if s.algorithm == "fast")
    default = qlambda.learners.OPTIONS["rescale_threshold"].default  # the registry's
    assert default == qlambda.learners.rules.DEFAULT_RESCALE_THRESHOLD
    assert spec.option("rescale_threshold") == default, "null must record the real value"
    assert spec.to_dict()["rescale_threshold"] == default


# Table 1's run keys as the sweep computed them before the learners' options moved into the
# registry (commit cc12a27): the RunSpec changed shape, its keys must not.
TABLE1_KEYS = {("q", 0.0, 0.0): "ee308ab8912ade8d", ("fast", 0.5, 0.0): "0da253028e722689",
               ("fast", 0.99, 0.4): "dff35004a56176d5", ("pw", 0.9, 0.2): "a79c029f661fc0e2",
               ("pw", 0.99, 0.4): "154a98500b4aa6c3"}
PRESET_SWEEP_IDS = {"table1": "051150c1d8252774", "lambda_beta": "20432bfc8d1fa74e",
                    "smoke": "53c3b4f1cc9d3d02"}


def test_the_run_keys_of_recorded_runs_are_unchanged():
    specs = {(s.algorithm, s.lam, s.beta): s for s in load_sweep([]).specs if s.maze_index == 0}
    assert {system: specs[system].key for system in TABLE1_KEYS} == TABLE1_KEYS
    for preset, expected in PRESET_SWEEP_IDS.items():  # every key of the three presets
        assert load_sweep([f"experiment={preset}"]).sweep_id == expected, preset


def test_a_spec_holds_its_learners_options_as_the_registry_declares_them():
    common = {o.name for o in qlambda.learners.COMMON}
    assert common <= {f.name for f in dataclasses.fields(RunSpec)}, "COMMON are fields"
    for spec in load_sweep(["experiment=smoke"]).specs:
        own = qlambda.learners.entry(spec.algorithm).options
        assert [name for name, _ in spec.options] == sorted(o.name for o in own), spec.label()
        learner = qlambda.make_learner(spec.algorithm, 4, 4, **spec.learner_options())
        assert learner.params == {**spec.learner_options()}, "the spec is what the core takes"


def test_rescale_is_a_sweep_option():
    lazy = load_sweep(["experiment=smoke"]).specs
    swept = load_sweep(["experiment=smoke", "systems.rescale=sweep"]).specs
    for a, b in zip(lazy, swept, strict=True):
        if a.algorithm == "fast":
            assert (a.option("rescale"), b.option("rescale")) == ("lazy", "sweep")
            assert "rescale" not in a.to_dict() and b.to_dict()["rescale"] == "sweep"
            assert a.key != b.key and b.run_kwargs()["rescale"] == "sweep"
        else:
            assert a.key == b.key, f"{a.algorithm} takes no rescale: its key must not move"
    with pytest.raises(UserError, match="systems.rescale"):
        load_sweep(["experiment=smoke", "systems.rescale=eager"])


@pytest.mark.parametrize("extra, owner", [
    ("{algorithm: sarsa, lam: 0.9, beta: 0.0, cutoff: 0.05}", "pw"),
    ("{algorithm: pw, lam: 0.9, beta: 0.0, rescale: sweep}", "fast"),
    ("{algorithm: q, beta: 0.0, pw_rate: own}", "pw"),
])
def test_an_option_of_another_learner_is_refused_in_one_line(extra, owner, capsys):
    with pytest.raises(UserError) as error:
        load_sweep(["experiment=smoke", f"systems.extra=[{extra}]"])
    message = str(error.value)
    option = extra.rsplit(", ", 1)[1].split(":")[0]
    assert message.startswith(f"systems.extra[0].{option}: an option of {owner}"), message
    assert "\n" not in message
    assert sweep_entry.main(["--dry-run", "experiment=smoke", f"systems.extra=[{extra}]"]) == \
        EXIT_USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"systems.extra[0].{option}" in err, err


def test_an_explicit_system_may_set_its_own_learners_options():
    sweep = load_sweep(["experiment=smoke",
                        "systems.extra=[{algorithm: pw, lam: 0.8, beta: 0.0, cutoff: 0.001}]"])
    extra = next(s for s in sweep.specs if (s.algorithm, s.lam) == ("pw", 0.8))
    assert extra.option("cutoff") == 0.001 and extra.to_dict()["cutoff"] == 0.001
    shared = next(s for s in sweep.specs if (s.algorithm, s.lam) == ("pw", 0.9))
    assert shared.option("cutoff") == 0.01, "the systems-level value for the others"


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
               type(None): lambda v: (2, 2) if "maze" in field else 0.5}[type(value)] \
        if field != "options" else lambda v: tuple((k, x / 2 if isinstance(x, float) else x)
                                                   for k, x in v)
    changed = changed(value)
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
