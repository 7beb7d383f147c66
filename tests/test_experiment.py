"""The paper's experiment loop: determinism, the compiled run equals the step API driven from
Python, fidelity on small mazes, a long run stays finite, and bad input is refused."""

import subprocess
import sys

import numpy as np
import pytest

import qlambda
from qlambda import loop, rng
from qlambda.experiment import Schedule, run_learner

SYSTEMS = [("q", 0.0, 0.0), ("fast", 0.9, 0.2), ("pw", 0.9, 0.2), ("naive", 0.9, 0.2)]


@pytest.fixture(scope="module")
def small_maze():
    return qlambda.generate_maze(0, size=20, blocked=0.2, seed=0)


def python_run(learner, maze, schedule):
    """The whole-run loop written out in Python over the step API (values + update)."""
    state_rng = rng.make_rng(schedule.seed)
    s, total = maze.start_state, 0.0
    slope = (schedule.p_max_end - schedule.p_max_start) / schedule.steps
    for t in range(schedule.steps):
        q_s = learner.values(s)
        a = loop.max_random_action(q_s, 0, len(q_s), schedule.p_max_start + slope * t,
                                   state_rng)
        s2 = maze.next_state[s, a]
        if s2 == maze.goal_state:
            learner.update(s, a, schedule.goal_reward, s2, True)
            total += schedule.goal_reward
            s = maze.start_state
        else:
            learner.update(s, a, schedule.step_reward, s2, False)
            total += schedule.step_reward
            s = s2
    return total


@pytest.mark.parametrize("name,lam,beta", SYSTEMS)
def test_compiled_run_equals_the_step_api_driven_from_python(name, lam, beta):
    maze = qlambda.generate_maze(1, size=8, blocked=0.2, seed=1)
    schedule = Schedule(steps=4000, seed=3, monitor_every=1000, final_window=1000)
    params = dict(gamma=0.99, lam=lam, beta=beta)
    compiled = qlambda.make_learner(name, maze.n_states, 4, **params)
    result = run_learner(compiled, maze, schedule)
    stepped = qlambda.make_learner(name, maze.n_states, 4, **params)
    total = python_run(stepped, maze, schedule)
    assert total == result.total_performance, f"{name}: rewards of the two loops differ"
    assert np.array_equal(stepped.q_table(), compiled.q_table()), f"{name}: Q-tables differ"


def test_same_inputs_give_the_same_bits_in_another_process(small_maze):
    here = qlambda.run_one(small_maze, "fast", 0.9, 0.2, 30_000, seed=11).to_dict()
    code = (
        "import json, qlambda; m = qlambda.generate_maze(0, size=20, blocked=0.2, seed=0);"
        "r = qlambda.run_one(m, 'fast', 0.9, 0.2, 30_000, seed=11).to_dict();"
        "print(json.dumps({k: r[k] for k in ('curve', 'total_performance', 'goals', 'updates')}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    there = __import__("json").loads(out)
    for key, value in there.items():
        assert here[key] == value, f"{key} differs between processes"
    other_seed = qlambda.run_one(small_maze, "fast", 0.9, 0.2, 30_000, seed=12)
    assert other_seed.total_performance != here["total_performance"], "seed must matter"


def test_result_bookkeeping_is_consistent(small_maze):
    r = qlambda.run_one(small_maze, "pw", 0.7, 0.1, 25_000, seed=0, monitor_every=10_000,
                        final_window=10_000)
    assert list(r.block_ends) == [10_000, 20_000, 25_000]
    assert r.curve.sum() == r.total_performance
    assert r.cpu_time_s == pytest.approx(r.cpu_curve.sum())
    assert (r.cpu_curve > 0).all(), "every block takes some CPU time"
    assert r.updates_per_step > 1, "PW touches its traced SAPs every step"
    back = qlambda.RunResult.from_dict(r.to_dict())
    assert np.array_equal(back.curve, r.curve) and back.goals == r.goals


def test_final_window_is_the_reward_of_the_last_steps(small_maze):
    r = qlambda.run_one(small_maze, "q", steps=30_000, seed=2, monitor_every=10_000,
                        final_window=10_000)
    assert r.final_performance == r.curve[-1], "final window = last monitoring block here"
    r2 = qlambda.run_one(small_maze, "q", steps=30_000, seed=2, monitor_every=10_000,
                         final_window=5_000)
    assert r2.total_performance == r.total_performance, "the window does not change the run"
    assert r2.final_performance != r.final_performance


@pytest.mark.parametrize("name", ["fast", "pw"])
def test_q_lambda_collects_more_reward_than_q_learning(name):
    # On a 20x20 maze Q-learning converges within 30,000 steps and the head start of
    # Q(lambda) is soon spent; a 40x40 maze leaves room for it, as 100x100 does in the paper.
    # One run's total varies by several percent with its seed: the mean of three is compared.
    maze = qlambda.generate_maze(0, size=40, blocked=0.2, seed=0)
    seeds = (0, 1, 2)
    q = sum(qlambda.run_one(maze, "q", 0.0, 0.0, 500_000, seed=s).total_performance
            for s in seeds) / len(seeds)
    q_lambda = sum(qlambda.run_one(maze, name, 0.9, 0.2, 500_000, seed=s,
                                   pw_rate="own").total_performance for s in seeds) / len(seeds)
    assert q_lambda > 1.05 * q, (
        f"{name} Q(0.9)'s mean total {q_lambda:.0f} over seeds {seeds} should beat "
        f"Q-learning's {q:.0f} by 5%")


@pytest.mark.parametrize("name,lam,beta", SYSTEMS)
def test_final_performance_is_near_the_optimum(small_maze, name, lam, beta):
    steps = 200_000 if name == "naive" else 400_000
    r = qlambda.run_one(small_maze, name, lam, beta, steps, seed=1)
    optimum = small_maze.optimum(10_000)
    assert r.final_performance >= 0.9 * optimum, (
        f"{name}: final {r.final_performance:.0f} is not within 10% of optimum {optimum:.0f}")


@pytest.mark.parametrize("name", ["fast", "pw"])
def test_a_five_million_step_run_at_lambda_099_stays_finite(name):
    maze = qlambda.generate_maze(0)
    learner = qlambda.make_learner(name, maze.n_states, 4, gamma=0.99, lam=0.99, beta=0.4)
    result = run_learner(learner, maze, Schedule(steps=5_000_000, seed=0))
    assert np.isfinite(learner.q_table()).all(), f"{name}: Q went non-finite"
    assert np.isfinite(result.curve).all()


BAD_LEARNER_ARGS = [
    (dict(lam=1.5), "lam"), (dict(lam=-0.1), "lam"), (dict(gamma=1.01), "gamma"),
    (dict(gamma=-0.5), "gamma"), (dict(beta=-1.0), "beta"), (dict(trace="dutch"), "trace"),
    (dict(alpha0=0.0), "alpha0"), (dict(cutoff=2.0), "cutoff"),
    (dict(rescale_threshold=0.0), "rescale_threshold"), (dict(lam=float("nan")), "lam"),
]


@pytest.mark.parametrize("kwargs,param", BAD_LEARNER_ARGS)
def test_make_learner_refuses_bad_parameters_by_name(kwargs, param):
    args = dict(gamma=0.9) | kwargs
    with pytest.raises(ValueError, match=param):
        qlambda.make_learner("fast", 10, 4, **args)


def test_make_learner_refuses_an_unknown_name():
    with pytest.raises(ValueError, match="name"):
        qlambda.make_learner("tree_backup", 10, 4, gamma=0.9)


@pytest.mark.parametrize("kwargs,param", [
    (dict(steps=0), "steps"), (dict(steps=-5), "steps"), (dict(lam=2.0), "lam"),
    (dict(beta=-0.1), "beta"), (dict(algorithm="dyna"), "name"), (dict(seed=-1), "seed"),
    (dict(steps=5000, final_window=10_000), "final_window"),
])
def test_run_one_refuses_bad_input_before_running(small_maze, kwargs, param):
    args = dict(maze=small_maze, algorithm="fast", steps=10_000) | kwargs
    with pytest.raises(ValueError, match=param):
        qlambda.run_one(**args)


def test_step_api_refuses_states_outside_the_table():
    learner = qlambda.make_learner("fast", 5, 2, gamma=0.9, lam=0.5)
    with pytest.raises(ValueError, match="s_next"):
        learner.update(0, 1, -1.0, 5)
    with pytest.raises(ValueError, match="a must"):
        learner.update(0, 2, -1.0, 1)
