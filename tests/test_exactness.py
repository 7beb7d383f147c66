"""Exactness: with no cutoff, PW and Fast Q(lambda) are the dense textbook Q(lambda), on
random MDPs and maze walks, for both trace kinds, across trial ends: with a constant learning
rate, and with each SAP's own rate alpha_k = 1/k^beta (Table 1's beta = 0.1-0.4), where PW's
pw_rate="own" follows Fast Q(lambda)'s rule and both equal an independent dense own-rate
Q(lambda) written here (dense_own_rate), also over 10^6 steps at Table 1's settings."""

import math

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qlambda
from qlambda import loop
from qlambda.experiment import random_walk
from qlambda.learners import fast, options_of
from qlambda.learners.fast import EPOCH_RING, MAX_LIVE_EPOCHS
from qlambda.learners.fast_sweep import TRIAL_RING
from qlambda.learners.registry import NEGLIGIBLE_GAMMA_LAMBDA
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


TINY_GAMMA_LAMBDA = 1e-100  # far below any trace that matters, above the registry's switch
# to Q-learning (NEGLIGIBLE_GAMMA_LAMBDA), so the Fast kernel itself runs


@pytest.mark.parametrize("gamma", GAMMAS)
def test_the_fast_kernel_with_a_vanishing_lambda_is_q_learning(mdp_stream, gamma):
    """The Fast Q(lambda) kernel itself (qlambda.learners.fast through loop.kernels, not the
    registry, which runs Fast Q(0) as Q-learning) at gamma lambda = 1e-100: every trace is
    1e-100 of the current SAP's, so its Q-table is Q-learning's to rounding (its B + A Delta
    with A ~ 1/phi is not bit for bit)."""
    assert TINY_GAMMA_LAMBDA > NEGLIGIBLE_GAMMA_LAMBDA
    params = options_of("fast", gamma=gamma, lam=TINY_GAMMA_LAMBDA / gamma, alpha0=0.3,
                        beta=0.4)
    state = fast.new_state(20, 4, replacing=False, **params)
    loop.kernels(fast).replay(state, *mdp_stream)
    fast.settle(*state)
    q = replay("q", 20, 4, mdp_stream, gamma=gamma, alpha0=0.3, beta=0.4)
    err = relative_error(state[0].reshape(20, 4), q)
    assert err <= 1e-12, f"the Fast kernel at gamma lambda = 1e-100 differs from Q-learning " \
                         f"by {err:.2e} (relative)"
    assert np.abs(q).max() > 0.1, "nothing was learnt"


def test_fast_q0_is_run_as_q_learning():
    """The registry's rule (the paper's: if gamma lambda = 0, use Q-learning): Fast Q(0) runs
    the Q-learning kernel, so its runs are Q-learning's, bit for bit. This is the registry's
    mapping, not the Fast kernel (see the test above)."""
    assert qlambda.make_learner("fast", 4, 4, gamma=0.99, lam=0.0).kernel is \
        qlambda.make_learner("q", 4, 4, gamma=0.99).kernel
    maze = qlambda.generate_maze(0, size=12, seed=5)
    q = qlambda.run_one(maze, "q", 0.0, 0.0, 50_000, seed=4).to_dict()
    fast0 = qlambda.run_one(maze, "fast", 0.0, 0.0, 50_000, seed=4).to_dict()
    for key in ("curve", "total_performance", "final_performance", "goals", "updates"):
        assert fast0[key] == q[key], f"Fast Q(0) and Q-learning runs differ in {key}"


# --- each SAP's own learning rate (beta > 0) ---------------------------------------------


@numba.njit
def dense_own_rate(n_states, n_actions, states, actions, rewards, next_states, terminals,
                   gamma, lam, alpha0, beta, replacing):
    """Dense Q(lambda) in Peng & Williams' order with each SAP's own rate: every trace decays
    and every traced SAP moves by e_t times its trace at the rate of its latest occurrence
    (alpha_k = alpha0 / k^beta, k its occurrences so far); then the current SAP takes its
    one-step error at its new rate. Written from the paper's equations, sharing no code with
    qlambda's learners."""
    n = n_states * n_actions
    q = np.zeros(n)
    trace = np.zeros(n)
    rate = np.full(n, alpha0)
    visits = np.zeros(n, np.int64)
    for t in range(states.shape[0]):
        s, a, s_next = states[t], actions[t], next_states[t]
        sa = s * n_actions + a
        v_next, v = q[s_next * n_actions], q[s * n_actions]
        for b in range(1, n_actions):
            v_next = max(v_next, q[s_next * n_actions + b])
            v = max(v, q[s * n_actions + b])
        target = rewards[t] if terminals[t] else rewards[t] + gamma * v_next
        e_prime = target - q[sa]
        e = target - v
        for i in range(n):
            trace[i] *= gamma * lam
            q[i] += rate[i] * e * trace[i]
        visits[sa] += 1
        rate[sa] = alpha0 / visits[sa] ** beta
        q[sa] += rate[sa] * e_prime
        if replacing:
            for b in range(n_actions):
                trace[s * n_actions + b] = 0.0
            trace[sa] = 1.0
        else:
            trace[sa] += 1.0
        if terminals[t]:
            trace[:] = 0.0
    return q.reshape(n_states, n_actions)


OWN_RATE = {"pw (own rate)": ("pw", dict(pw_rate="own")), "fast": ("fast", {}),
            "fast (sweep)": ("fast", dict(rescale="sweep"))}
TABLE1_BETAS = ((0.7, 0.1), (0.9, 0.2), (0.95, 0.3), (0.99, 0.4))  # (lambda, its paper beta)


@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("lam, beta", TABLE1_BETAS)
def test_pw_own_rate_and_fast_equal_dense_own_rate_q_lambda(mdp_stream, lam, beta, trace):
    """PW's pw_rate="own" is Fast Q(lambda)'s rule: with beta > 0 and no cutoff, PW, Fast (both
    rescales) and the dense own-rate Q(lambda) agree; PW's printed rule (the current SAP's
    rate for every trace) is the dense current-rate learner (naive) instead."""
    params = dict(gamma=0.99, lam=lam, beta=beta, alpha0=1.0, trace=trace, **NO_CUTOFF)
    dense = dense_own_rate(20, 4, *mdp_stream, 0.99, lam, 1.0, beta, trace == "replacing")
    for label, (name, options) in OWN_RATE.items():
        err = relative_error(replay(name, 20, 4, mdp_stream, **params, **options), dense)
        assert err <= TOLERANCE, f"{label} differs from dense own-rate Q(lambda) by {err:.2e}"
    current = replay("pw", 20, 4, mdp_stream, pw_rate="current", **params)
    naive = replay("naive", 20, 4, mdp_stream, **params)
    assert relative_error(current, naive) <= TOLERANCE, "PW's printed rate != dense naive"
    assert relative_error(naive, dense) > 1e-6, \
        "the two rates should differ at beta > 0 (else this test cannot tell them apart)"


LONG_STEPS = 1_000_000


@pytest.fixture(scope="module")
def long_maze_walk():
    maze = qlambda.generate_maze(0, size=8, blocked=0.2, seed=3)
    return maze, random_walk(maze, steps=LONG_STEPS, seed=5)


@pytest.mark.parametrize("lam, beta", TABLE1_BETAS)
def test_a_million_steps_at_table1_settings_stay_exact(long_maze_walk, lam, beta):
    """Table 1's settings over 10^6 steps of a small maze's walk (~3,000 trials): gamma 0.99,
    alpha0 = 1, the paper's beta for lambda, and Fast Q(lambda)'s defaults (rescale_threshold
    1e-6, trace_floor 1e-12: traces below it dropped), against the dense own-rate Q(lambda)
    without any cutoff; PW (own rate) with cutoff 0 too."""
    maze, walk = long_maze_walk
    assert walk[0].size >= 10**6 and walk[4].sum() > 1000, "the walk should span many trials"
    dense = dense_own_rate(maze.n_states, 4, *walk, 0.99, lam, 1.0, beta, False)
    params = dict(gamma=0.99, lam=lam, beta=beta, alpha0=1.0)
    fast_default = replay("fast", maze.n_states, 4, walk, **params)
    err = relative_error(fast_default, dense)
    assert err <= 1e-10, f"Fast Q(lambda) at its defaults drifted {err:.2e} from dense " \
                         f"own-rate Q(lambda) over {LONG_STEPS:,} steps"
    pw = replay("pw", maze.n_states, 4, walk, cutoff=0.0, pw_rate="own", **params)
    err = relative_error(pw, dense)
    assert err <= TOLERANCE, f"PW (own rate, cutoff 0) differs by {err:.2e} over 10^6 steps"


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
