"""The learner registry is the one home of a learner: its kernel module, its options (defaults
and checks), its system names; and every learner gives the same Q-table bits whichever way
its experience is fed: step by step, by the compiled replay, or by the whole-run kernel."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import subprocess_env

import qlambda
from qlambda import loop, rng
from qlambda.compile import variants
from qlambda.experiment import Schedule, run_learner
from qlambda.learners import OPTIONS, REGISTRY, entry, make_learner, options_of
from qlambda.learners import q as q_module
from qlambda.learners.registry import COMMON, REQUIRED

TINY = dict(gamma=0.9, lam=0.5)  # a variant's options may override these (Sarsa's lam=0)
KERNEL_FUNCTIONS = ("new_state", "prepare", "update", "settle")
# one value each option refuses (a new option must add its own here)
BAD = {"gamma": 1.5, "lam": -0.1, "beta": -1.0, "alpha0": 0.0, "trace": "dutch",
       "rescale_threshold": 1.0, "trace_floor": 2.0, "rescale": "eager", "cutoff": 1.5,
       "pw_rate": "mine"}


def owner(option: str) -> str:
    """A learner that takes `option` as its own (any learner for the common ones)."""
    return next(e.name for e in REGISTRY.values()
                if option in {o.name for o in (*COMMON, *e.options)})


def names(message: str, option: str) -> bool:
    return re.search(rf"\b{re.escape(option)}\b", message) is not None


# --- the entries -----------------------------------------------------------------------


def test_the_package_exposes_the_registrys_learners():
    assert qlambda.ALGORITHMS == tuple(REGISTRY), "qlambda.ALGORITHMS is not the registry"
    assert set(REGISTRY) >= {"q", "fast", "pw", "naive"}, sorted(REGISTRY)
    for name, e in REGISTRY.items():
        assert e.name == name, f"registry key {name!r} holds the entry of {e.name!r}"


def test_the_registry_and_what_reads_it_import_no_numba():
    """A sweep's driver and its report's standby read the registry, plan runs and record
    them; numba's import (most of a second of CPU) is for the processes that run kernels."""
    readers = ["qlambda", "qlambda.learners", "jobs.vocab", "jobs.run.grid", "jobs.run.sweep",
               "jobs.report.table1"]
    script = (f"import importlib, sys\nfor name in {readers!r}:\n"
              "    importlib.import_module(name)\n"
              "    assert 'numba' not in sys.modules, f'importing {name} imported numba'\n"
              "import qlambda\nassert qlambda.REGISTRY['fast'].kernel_module_name("
              "qlambda.learners.options_of('fast', gamma=0.9, lam=0.5)) == 'fast'\n"
              "assert 'numba' not in sys.modules, 'choosing a kernel module imported numba'\n"
              "assert qlambda.make_learner('q', 2, 2, gamma=0.9).name == 'q'\n"
              "assert 'numba' in sys.modules\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, env=subprocess_env())
    assert done.returncode == 0, done.stderr[-3000:]


@pytest.mark.parametrize("name, options", variants(), ids=lambda v: str(v))
def test_every_kernel_module_of_an_entry_has_the_kernel_functions(name, options):
    params = options_of(name, **{**TINY, **options})
    for module in {entry(name).module, entry(name).kernel_module(params)}:
        missing = [f for f in KERNEL_FUNCTIONS if not callable(getattr(module, f, None))]
        assert not missing, f"{name}: kernel module {module.__name__} lacks {missing}"


def test_the_variants_cover_distinct_kernel_modules():
    modules = [entry(n).kernel_module(options_of(n, **{**TINY, **o})).__name__
               for n, o in variants()]
    assert len(modules) == len(set(modules)), f"two variants share a kernel module: {modules}"
    assert {m.rsplit(".", 1)[-1] for m in modules} >= {
        "q", "fast", "fast_sweep", "pw", "naive", "watkins", "sarsa", "sarsa0",
        "true_online_sarsa"}, modules


def test_entries_have_distinct_places_colours_and_names():
    entries = list(REGISTRY.values())
    for field in ("order", "color", "colormap", "legend", "display"):
        values = [getattr(e, field) for e in entries]
        assert len(values) == len(set(values)), f"two learners share their {field}: {values}"
    assert min(entries, key=lambda e: e.order).name == "q", "Q-learning must come first"


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_every_option_has_a_default_that_passes_its_own_check(option):
    spec = OPTIONS[option]
    if spec.default is REQUIRED:
        assert option == "gamma", f"{option} has no default (only gamma is required)"
        return
    assert spec.check(option, spec.default) == spec.default, (
        f"the default of {option} ({spec.default!r}) does not pass its own check")


def test_every_option_has_a_bad_value_in_this_test():
    assert set(BAD) == set(OPTIONS), (f"add a refused value to BAD for "
                                      f"{sorted(set(OPTIONS) - set(BAD))}")


# --- options: checked, defaulted ----------------------------------------------------------


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_options_of_fills_in_every_default(name):
    e = entry(name)
    params = options_of(name, gamma=0.9)
    expected = {"gamma": 0.9, **e.defaults()}
    assert params == expected, f"{name}: options_of gave {params}, expected {expected}"
    own = {o.name for o in (*COMMON, *e.options)}
    assert set(params) == own, f"{name}: options {sorted(params)}, its own are {sorted(own)}"


def test_options_of_keeps_a_given_value_and_requires_gamma():
    assert options_of("pw", gamma=0.5, lam=0.8, cutoff=0.2)["cutoff"] == 0.2
    with pytest.raises(ValueError, match=r"\bgamma\b"):
        options_of("q")


def test_an_option_of_another_learner_is_checked_but_not_passed_on():
    assert "cutoff" not in options_of("q", gamma=0.9, cutoff=0.5), "q got PW's cutoff"
    with pytest.raises(ValueError) as error:
        make_learner("q", 4, 4, gamma=0.9, cutoff=2.0)
    assert names(str(error.value), "cutoff"), f"the error does not name cutoff: {error.value}"


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_make_learner_rejects_an_unknown_option_naming_it(name):
    with pytest.raises(ValueError) as error:
        make_learner(name, 4, 4, gamma=0.9, lambda_=0.5)
    assert names(str(error.value), "lambda_"), f"{name}: not named in {error.value}"


@pytest.mark.parametrize("option", sorted(BAD))
def test_make_learner_rejects_a_bad_value_naming_the_option(option):
    name = owner(option)
    given = {"gamma": 0.9, option: BAD[option]}
    with pytest.raises(ValueError) as error:
        make_learner(name, 4, 4, **given)
    assert names(str(error.value), option), (
        f"make_learner({name!r}, {option}={BAD[option]!r}): the error does not name "
        f"{option}: {error.value}")


def test_an_unknown_learner_is_refused_naming_the_choices():
    with pytest.raises(ValueError) as error:
        make_learner("tree_backup", 4, 4, gamma=0.9)
    assert "tree_backup" in str(error.value) and "'fast'" in str(error.value), str(error.value)


# --- the paper's names ----------------------------------------------------------------


@pytest.mark.parametrize("name, lam, system", [
    ("q", 0.0, "Q-learning"), ("fast", 0.95, "Fast Q(0.95)"), ("pw", 0.95, "PW Q(0.95)"),
    ("fast", 0.0, "Q-learning"), ("fast", 0.99, "Fast Q(0.99)"), ("pw", 0.5, "PW Q(0.5)")])
def test_system_names_are_the_papers(name, lam, system):
    assert entry(name).system(lam) == system, (
        f"{name} at lambda={lam}: {entry(name).system(lam)!r}, the paper's is {system!r}")


def test_fast_with_lambda_zero_runs_q_learnings_kernels():
    learner = make_learner("fast", 4, 4, gamma=0.9, lam=0.0)
    assert learner.kernel is q_module, f"Fast Q(0) runs {learner.kernel.__name__}"


# --- one experience, three ways: step API, replay, whole-run kernel ---------------------


MAZE = dict(index=0, size=6, blocked=0.2, seed=3)
STEPS = 3000
PARAMS = dict(gamma=0.95, lam=0.9, alpha0=0.5, beta=0.3, rescale_threshold=1e-3)
OWN_PARAMS = {"true_online_sarsa": dict(beta=0.0)}  # exact with a constant alpha only


def step_like_run_block(learner, maze, schedule: Schedule):
    """run_block's loop (qlambda/loop.py) in Python, over the step API: each action chosen by
    the same compiled max_random_action, from the same generator; returns the experience
    (states, actions, rewards, next states, terminals), the reward and the goals."""
    if learner.needs_next_action:
        return step_like_next_action_run_block(learner, maze, schedule)
    state_rng = rng.make_rng(schedule.seed)
    slope = (schedule.p_max_end - schedule.p_max_start) / schedule.steps
    experience = [], [], [], [], []
    s, reward, goals = maze.start_state, 0.0, 0
    for t in range(schedule.steps):
        learner.kernels.prepare(learner.state, s)
        a = int(loop.max_random_action(learner.state[0], s, maze.n_actions,
                                       schedule.p_max_start + slope * t, state_rng))
        s_next = int(maze.next_state[s, a])
        if s_next == maze.goal_state:
            r, goals = schedule.goal_reward, goals + 1
            after, terminal = (s_next, True) if schedule.episodic else (maze.start_state, False)
            following = maze.start_state
        else:
            r = schedule.step_reward
            after, terminal, following = s_next, False, s_next
        learner.update(s, a, r, after, terminal)
        for column, value in zip(experience, (s, a, r, after, terminal), strict=True):
            column.append(value)
        reward += r
        s = following
    dtypes = (np.int64, np.int64, np.float64, np.int64, np.bool_)
    return tuple(np.array(c, dtype=d) for c, d in zip(experience, dtypes, strict=True)), \
        reward, goals


def step_like_next_action_run_block(learner, maze, schedule: Schedule):
    """The next-action run_block (loop._build_next_action) in Python, over the step API:
    a_{t+1} is selected in s_{t+1} (P_max of step t + 1) before update(..., a_next); after a
    trial's end the first action is selected in S. The experience has a sixth column, the
    a_next of each step (0 at a trial's end)."""
    state_rng = rng.make_rng(schedule.seed)
    slope = (schedule.p_max_end - schedule.p_max_start) / schedule.steps
    experience = [], [], [], [], [], []
    s, reward, goals, a = maze.start_state, 0.0, 0, None

    def select(state, t):
        learner.kernels.prepare(learner.state, state)
        return int(loop.max_random_action(learner.state[0], state, maze.n_actions,
                                          schedule.p_max_start + slope * t, state_rng))

    for t in range(schedule.steps):
        if a is None:
            a = select(s, t)
        s_next = int(maze.next_state[s, a])
        r = schedule.step_reward
        if s_next == maze.goal_state:
            r, goals = schedule.goal_reward, goals + 1
            if schedule.episodic:
                learner.update(s, a, r, s_next, True)  # a_next may be left out at a trial end
                row = (s, a, r, s_next, True, 0)
                s, a = maze.start_state, None
                reward += r
                for column, value in zip(experience, row, strict=True):
                    column.append(value)
                continue
            s_next = maze.start_state
        a_next = select(s_next, t + 1)
        learner.update(s, a, r, s_next, False, a_next=a_next)
        for column, value in zip(experience, (s, a, r, s_next, False, a_next), strict=True):
            column.append(value)
        reward += r
        s, a = s_next, a_next
    dtypes = (np.int64, np.int64, np.float64, np.int64, np.bool_, np.int64)
    return tuple(np.array(c, dtype=d) for c, d in zip(experience, dtypes, strict=True)), \
        reward, goals


def bits(table: np.ndarray) -> bytes:
    return np.ascontiguousarray(table, dtype=np.float64).tobytes()


@pytest.mark.parametrize("episodic", [True, False], ids=["episodic", "endless"])
@pytest.mark.parametrize("name, options", variants(), ids=lambda v: str(v))
def test_step_api_replay_and_whole_run_kernel_give_the_same_bits(name, options, episodic):
    maze = qlambda.generate_maze(**MAZE)
    schedule = Schedule(steps=STEPS, seed=11, monitor_every=1000, final_window=1000,
                        episodic=episodic)
    params = {**PARAMS, **OWN_PARAMS.get(name, {}), **options}
    label = f"{name} {options or ''} ({'episodic' if episodic else 'endless'})"

    whole = make_learner(name, maze.n_states, maze.n_actions, **params)
    result = run_learner(whole, maze, schedule)
    stepped = make_learner(name, maze.n_states, maze.n_actions, **params)
    experience, reward, goals = step_like_run_block(stepped, maze, schedule)
    assert (reward, goals) == (result.total_performance, result.goals), (
        f"{label}: the stepped walk (reward {reward}, {goals} goals) left the whole-run "
        f"kernel's (reward {result.total_performance}, {result.goals} goals)")
    assert goals >= 3, f"{label}: only {goals} goals; the walk should cross trial ends"
    replayed = make_learner(name, maze.n_states, maze.n_actions, **params)
    replayed.replay(*experience)

    counts = {"whole-run kernel": whole.updates, "step API": stepped.updates,
              "replay": replayed.updates}
    assert len(set(counts.values())) == 1, f"{label}: update counts differ: {counts}"
    tables = {"whole-run kernel": whole.q_table(), "step API": stepped.q_table(),
              "replay": replayed.q_table()}
    assert np.abs(tables["step API"]).max() > 0, f"{label}: nothing learnt"
    for way in ("whole-run kernel", "replay"):
        differ = int((tables[way] != tables["step API"]).sum())
        assert bits(tables[way]) == bits(tables["step API"]), (
            f"{label}: the {way}'s Q-table differs from the step API's in {differ} entries "
            f"(bits; max |diff| {np.abs(tables[way] - tables['step API']).max():.3g})")
