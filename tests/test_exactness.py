"""Exactness: with a constant learning rate and no cutoff, PW and Fast Q(lambda) are the dense
textbook Q(lambda), on random MDPs and maze walks, for both trace kinds, across trial ends."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qlambda
from qlambda.experiment import random_walk
from qlambda.learners.fast import EPOCH_RING, MAX_LIVE_EPOCHS
from qlambda.learners.fast_sweep import TRIAL_RING
from tests.mdp import random_mdp_experience, relative_error, replay

LAMBDAS = (0.3, 0.7, 0.95, 0.99, 1.0)
GAMMAS = (0.9, 0.99, 1.0)
TRACES = ("accumulating", "replacing")
TOLERANCE = 1e-8  # relative to max |Q|
NO_CUTOFF = dict(cutoff=0.0, trace_floor=0.0)
# the learners compared with the dense Q(lambda): name, make_learner options
EXACT = {"pw": ("pw", {}), "fast": ("fast", {}), "fast (sweep)": ("fast", dict(rescale="sweep"))}


@pytest.fixture(scope="module")
def mdp_stream():
    return random_mdp_experience(n_states=20, n_actions=4, steps=100_000, seed=1)


@pytest.fixture(scope="module")
def maze_stream():
    maze = qlambda.generate_maze(0, size=10, blocked=0.2, seed=3)
    return maze, random_walk(maze, steps=100_000, seed=2)


@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_pw_and_fast_equal_dense_q_lambda_on_a_random_mdp(mdp_stream, lam, gamma, trace):
    params = dict(gamma=gamma, lam=lam, alpha0=0.05, trace=trace, **NO_CUTOFF)
    dense = replay("naive", 20, 4, mdp_stream, **params)
    for label, (name, options) in EXACT.items():
        err = relative_error(replay(name, 20, 4, mdp_stream, **params, **options), dense)
        assert err <= TOLERANCE, f"{label} differs from dense Q(lambda) by {err:.2e} (relative)"


@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_pw_and_fast_equal_dense_q_lambda_on_a_maze_walk(maze_stream, lam, gamma, trace):
    maze, stream = maze_stream
    params = dict(gamma=gamma, lam=lam, alpha0=0.1, trace=trace, **NO_CUTOFF)
    dense = replay("naive", maze.n_states, 4, stream, **params)
    assert np.abs(dense).max() > 1.0, "the walk should have reached the goal and learnt"
    for label, (name, options) in EXACT.items():
        err = relative_error(replay(name, maze.n_states, 4, stream, **params, **options), dense)
        assert err <= TOLERANCE, f"{label} differs from dense Q(lambda) by {err:.2e} on a maze"


@settings(max_examples=40, deadline=None)
@given(
    n_states=st.integers(1, 12), n_actions=st.integers(1, 5), seed=st.integers(0, 2**31),
    lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 1.0), alpha0=st.floats(0.01, 0.5),
    trace=st.sampled_from(TRACES), p_terminal=st.floats(0.0, 0.5),
    rescale_threshold=st.sampled_from([1e-3, 1e-4, 1e-6]),
)
def test_fast_and_pw_equal_dense_on_any_random_mdp(n_states, n_actions, seed, lam, gamma,
                                                    alpha0, trace, p_terminal,
                                                    rescale_threshold):
    stream = random_mdp_experience(n_states, n_actions, 3000, seed, p_terminal)
    params = dict(gamma=gamma, lam=lam, alpha0=alpha0, trace=trace, **NO_CUTOFF)
    dense = replay("naive", n_states, n_actions, stream, **params)
    pw = replay("pw", n_states, n_actions, stream, **params)
    assert relative_error(pw, dense) <= TOLERANCE, "PW differs from dense Q(lambda)"
    for rescale in ("lazy", "sweep"):
        fast = replay("fast", n_states, n_actions, stream, rescale_threshold=rescale_threshold,
                      rescale=rescale, **params)
        assert relative_error(fast, dense) <= TOLERANCE, \
            f"Fast Q(lambda), {rescale} rescale, differs from dense"


@pytest.mark.parametrize("gamma", GAMMAS)
def test_fast_with_lambda_zero_is_q_learning_bit_for_bit(mdp_stream, gamma):
    params = dict(gamma=gamma, alpha0=0.3, beta=0.4)
    q = replay("q", 20, 4, mdp_stream, **params)
    fast = replay("fast", 20, 4, mdp_stream, lam=0.0, **params)
    assert np.array_equal(fast, q), "Fast Q(0) must be Q-learning exactly"


def test_fast_lambda_zero_run_is_the_q_learning_run():
    maze = qlambda.generate_maze(0, size=12, seed=5)
    q = qlambda.run_one(maze, "q", 0.0, 0.0, 50_000, seed=4).to_dict()
    fast = qlambda.run_one(maze, "fast", 0.0, 0.0, 50_000, seed=4).to_dict()
    for key in ("curve", "total_performance", "final_performance", "goals", "updates"):
        assert fast[key] == q[key], f"Fast Q(0) and Q-learning runs differ in {key}"


@pytest.mark.parametrize("name, rescale", [("q", "lazy"), ("pw", "lazy"), ("fast", "lazy"),
                                           ("fast", "sweep"), ("naive", "lazy")])
def test_step_api_and_compiled_replay_give_the_same_table(name, rescale):
    stream = random_mdp_experience(n_states=8, n_actions=3, steps=3000, seed=7)
    params = dict(gamma=0.95, lam=0.9, alpha0=0.2, beta=0.3, trace="replacing", cutoff=0.01,
                  rescale=rescale)
    compiled = replay(name, 8, 3, stream, **params)
    learner = qlambda.make_learner(name, 8, 3, **params)
    for s, a, r, s2, done in zip(*stream, strict=True):
        learner.update(s, a, r, s2, done)
    assert np.array_equal(learner.q_table(), compiled), f"{name}: step API != compiled replay"


def test_values_are_exact_while_updates_are_pending():
    stream = random_mdp_experience(n_states=6, n_actions=3, steps=500, seed=8, p_terminal=0.1)
    params = dict(gamma=0.9, lam=0.9, alpha0=0.2, **NO_CUTOFF)
    fast = qlambda.make_learner("fast", 6, 3, **params)
    dense = qlambda.make_learner("naive", 6, 3, **params)
    for s, a, r, s2, done in zip(*stream, strict=True):
        fast.update(s, a, r, s2, done)
        dense.update(s, a, r, s2, done)
        probe = (s2 + 1) % 6
        np.testing.assert_allclose(fast.values(probe), dense.values(probe), rtol=0,
                                   atol=1e-9, err_msg="values(s) must apply pending updates")


def test_fast_stays_exact_with_more_live_epochs_than_it_keeps():
    """A rescale at every step (threshold 0.9 > gamma lambda) and no trace floor: every trace
    stays live for ~1,000 epochs, more than MAX_LIVE_EPOCHS, so the states are settled."""
    stream = random_mdp_experience(n_states=6, n_actions=3, steps=3000, seed=9, p_terminal=0.0)
    params = dict(gamma=0.9, lam=0.6, alpha0=0.2, **NO_CUTOFF)
    assert 0.9 * 0.6 < 0.9 and math.log(1e-280) / math.log(0.9) > MAX_LIVE_EPOCHS
    dense = replay("naive", 6, 3, stream, **params)
    err = relative_error(replay("fast", 6, 3, stream, rescale_threshold=0.9, **params), dense)
    assert err <= TOLERANCE, f"Fast Q(lambda) with ~1,000 live epochs differs by {err:.2e}"


@pytest.mark.parametrize("rescale, ring", [("lazy", EPOCH_RING), ("sweep", TRIAL_RING)])
def test_a_state_left_for_more_trials_than_the_delta_ring_holds_keeps_its_value(rescale, ring):
    """A state whose updates are still pending when its trial ends, not seen again for more
    trials than fast's ring (of epochs; of per-trial Deltas for the sweep) holds, reads its
    exact value afterwards."""
    trials = 2 * ring + 5
    # trial 0: 0 -> 1 -> 2 -> goal (state 0's trace collects the errors of the later steps);
    # then one-step trials from state 3 only; last, a look at state 0
    states = np.array([0, 1, 2] + [3] * trials + [0])
    actions = np.array([1, 2, 0] + [1] * trials + [0])
    rewards = np.array([-1.0, -1.0, 10.0] + [1.0] * trials + [-1.0])
    next_states = np.array([1, 2, 4] + [4] * trials + [1])
    terminals = np.array([False, False, True] + [True] * trials + [False])
    stream = (states, actions, rewards, next_states, terminals)
    params = dict(gamma=0.9, lam=0.9, alpha0=0.5, **NO_CUTOFF)
    dense = replay("naive", 5, 3, stream, **params)
    assert dense[0, 1] != -0.5, "state 0's first action should have learnt from its trace"
    err = relative_error(replay("fast", 5, 3, stream, rescale=rescale, **params), dense)
    assert err <= TOLERANCE, (f"Fast Q(lambda), {rescale} rescale, lost a pending update "
                              f"across {trials} trials (its ring wraps every {ring}): {err:.2e}")
