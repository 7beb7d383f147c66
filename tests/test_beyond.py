"""Beyond the paper (issue 19): Fast Watkins Q(lambda), Fast Sarsa(lambda) and lazy true online
Sarsa(lambda) are exact: each equals its dense reference (learners/naive_sarsa.py,
learners/naive_true_online.py, written from the textbook) to 1e-8 relative after 10^5
steps, on random MDPs and maze walks with trial ends, for both trace kinds (true online:
dutch), and Watkins on experience drawn epsilon-greedily by the dense learner itself at
exploration rates 0.05, 0.2 and 0.5 (so that its cuts are the policy's); plus hypothesis
over random MDPs; and the step API refuses a missing or bad a_next with nothing updated."""

import numba
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import qlambda
from qlambda import loop, rng
from qlambda.experiment import random_walk
from qlambda.learners import make_learner, naive_sarsa, naive_true_online, options_of, sarsa0
from qlambda.learners import q as q_module
from tests.mdp import random_mdp_experience, relative_error

LAMBDAS = (0.3, 0.7, 0.95, 0.99, 1.0)
GAMMAS = (0.9, 0.99, 1.0)
TRACES = ("accumulating", "replacing")
EXPLORATION = (0.05, 0.2, 0.5)
TOLERANCE = 1e-8  # relative to max |Q|
STEPS = 100_000
EXACT = dict(trace_floor=0.0)  # no trace dropped: the lazy learners' one approximation
N_STATES, N_ACTIONS = 20, 4


def dense_state(name, n_states, n_actions, **options):
    """The dense reference's state for learner `name`, from the same validated options."""
    params = options_of(name, **options)
    replacing = params["trace"] == "replacing"
    if name == "true_online_sarsa":
        return naive_true_online, naive_true_online.new_state(n_states, n_actions, **params)
    return naive_sarsa, naive_sarsa.new_state(n_states, n_actions, replacing=replacing,
                                              watkins=name == "watkins", **params)


def dense(name, n_states, n_actions, experience, **options):
    module, state = dense_state(name, n_states, n_actions, **options)
    loop.kernels(module).replay(state, *experience)
    return state[0].reshape(n_states, n_actions).copy()


def lazy(name, n_states, n_actions, experience, **options):
    learner = make_learner(name, n_states, n_actions, **options)
    learner.replay(*experience)
    return learner.q_table()


def with_next_actions(experience):
    """A random stream's a_next column: the action taken at the next step (which is in
    s_{t+1} wherever the step is not terminal; unused where it is)."""
    actions = experience[1]
    return (*experience, np.append(actions[1:], 0))


@numba.njit
def record(st, next_state, start, goal, n_states, p_terminal, epsilon, steps, seed,
           state_rng):
    """Experience (with its a_next column) drawn by the dense Sarsa/Watkins learner `st`
    itself, epsilon-greedily (max-random, ties broken at random), learning as it goes: on
    the maze `next_state` (-1 a step, 100 and a trial's end at `goal`) or, if next_state is
    empty, on a random MDP of n_states (uniform transitions, N(0, 1) rewards, a trial ends
    with p_terminal)."""
    Q, F, I, H, G, C = st  # noqa: E741 (the learners' state names)
    n_actions = C[0]
    np.random.seed(seed)
    out_s = np.empty(steps, np.int64)
    out_a = np.empty(steps, np.int64)
    out_r = np.empty(steps)
    out_s2 = np.empty(steps, np.int64)
    out_t = np.zeros(steps, np.bool_)
    out_a2 = np.zeros(steps, np.int64)
    s = start
    a = loop.max_random_action(Q, s, n_actions, 1.0 - epsilon, state_rng)
    for t in range(steps):
        if next_state.shape[0] > 0:
            s2 = next_state[s, a]
            terminal = s2 == goal
            r = 100.0 if terminal else -1.0
        else:
            s2 = np.random.randint(n_states)
            r = np.random.normal()
            terminal = np.random.random() < p_terminal
        out_s[t], out_a[t], out_r[t], out_s2[t], out_t[t] = s, a, r, s2, terminal
        if terminal:
            naive_sarsa.update(Q, F, I, H, G, C, s, a, r, s2, True, 0)
            s = start
            a = loop.max_random_action(Q, s, n_actions, 1.0 - epsilon, state_rng)
        else:
            a2 = loop.max_random_action(Q, s2, n_actions, 1.0 - epsilon, state_rng)
            out_a2[t] = a2
            naive_sarsa.update(Q, F, I, H, G, C, s, a, r, s2, False, a2)
            s, a = s2, a2
    return out_s, out_a, out_r, out_s2, out_t, out_a2


NO_MAZE = np.zeros((0, 4), np.int64)


def recorded(name, world, epsilon, steps, seed, **options):
    """(experience, the dense learner's Q-table after it) for `world`: "mdp" or a Maze."""
    if world == "mdp":
        n_states, args = N_STATES, (NO_MAZE, 0, -1, N_STATES, 0.05)
    else:
        n_states, args = world.n_states, (world.next_state, world.start_state,
                                          world.goal_state, world.n_states, 0.0)
    _, state = dense_state(name, n_states, N_ACTIONS, **options)
    experience = record(state, *args, epsilon, steps, seed, rng.make_rng(seed))
    return experience, state[0].reshape(n_states, N_ACTIONS).copy(), n_states


@pytest.fixture(scope="module")
def mdp_stream():
    return with_next_actions(random_mdp_experience(N_STATES, N_ACTIONS, STEPS, seed=1))


@pytest.fixture(scope="module")
def maze():
    return qlambda.generate_maze(0, size=10, blocked=0.2, seed=3)


@pytest.fixture(scope="module")
def maze_stream(maze):
    return with_next_actions(random_walk(maze, steps=STEPS, seed=2, goal_reward=100.0))


def kinds():
    """(learner, trace) pairs: Sarsa both trace kinds; true online dutch only."""
    return [("sarsa", t) for t in TRACES] + [("true_online_sarsa", "accumulating")]


# --- Sarsa and true online Sarsa: any experience sequence ---------------------------------


@pytest.mark.parametrize("name, trace", kinds())
@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_sarsa_and_true_online_equal_their_dense_references(mdp_stream, maze_stream, maze,
                                                            name, trace, lam, gamma):
    params = dict(gamma=gamma, lam=lam, alpha0=0.05, trace=trace, **EXACT)
    for world, n_states, stream in (("random MDP", N_STATES, mdp_stream),
                                    ("maze walk", maze.n_states, maze_stream)):
        reference = dense(name, n_states, N_ACTIONS, stream, **params)
        assert np.abs(reference).max() > 0.1, f"{name} on the {world}: nothing learnt"
        err = relative_error(lazy(name, n_states, N_ACTIONS, stream, **params), reference)
        assert err <= TOLERANCE, (f"{name} ({trace}) on the {world}, lambda={lam}, "
                                  f"gamma={gamma}: {err:.2e} from the dense reference")


# --- Watkins: its cuts are the policy's ---------------------------------------------------


WATKINS_ALPHA = 0.02  # a greedy walk bumping into a wall piles up an accumulating trace (to
# ~50 at gamma lambda = 1): with alpha l > 1 the learning is chaotic, and any two correct
# implementations part at their rounding's growth (alpha0 = 0.1 at gamma = lambda = 1: the dense
# learner and itself with alpha0 (1 + 1e-15) part by 6e-9 relative in 2,600 steps), not a bug


@pytest.mark.parametrize("epsilon", EXPLORATION)
@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_watkins_equals_dense_watkins_on_epsilon_greedy_experience(maze, lam, gamma, trace,
                                                                   epsilon):
    params = dict(gamma=gamma, lam=lam, alpha0=WATKINS_ALPHA, trace=trace, **EXACT)
    for world, seed in (("mdp", 5), (maze, 6)):
        label = "random MDP" if world == "mdp" else "maze walk"
        experience, reference, n_states = recorded("watkins", world, epsilon, STEPS, seed,
                                                   **params)
        explored = int((experience[5] != experience[1]).sum())
        assert experience[4].sum() >= 10, f"{label}: too few trial ends"
        err = relative_error(lazy("watkins", n_states, N_ACTIONS, experience, **params),
                             reference)
        assert err <= TOLERANCE, (f"Watkins ({trace}) on the {label}, lambda={lam}, "
                                  f"gamma={gamma}, exploration {epsilon}: {err:.2e} from the "
                                  f"dense Watkins Q(lambda) ({explored} steps of {STEPS} "
                                  "changed action)")


def test_watkins_cuts_with_the_exploration_rate():
    """The cut must happen, and more often with more exploration: the dense learner's traces
    are reset, so its Q-values differ from Sarsa's on the same stream; at exploration 0.5
    Watkins and dense Sarsa differ, and a greedy-only stream makes them equal."""
    params = dict(gamma=0.99, lam=0.9, alpha0=0.1, **EXACT)
    experience, watkins_q, n = recorded("watkins", "mdp", 0.5, 20_000, 7, **params)
    sarsa_q = dense("sarsa", n, N_ACTIONS, experience, **params)
    assert relative_error(watkins_q, sarsa_q) > 1e-3, "Watkins never cut its traces"
    greedy_stream, watkins_greedy, n = recorded("watkins", "mdp", 0.0, 20_000, 7, **params)
    # all greedy: no cut, and V(s') = Q(s', a'), so Watkins is Sarsa on it
    sarsa_greedy = dense("sarsa", n, N_ACTIONS, greedy_stream, **params)
    assert relative_error(watkins_greedy, sarsa_greedy) <= TOLERANCE, \
        "on a greedy stream Watkins Q(lambda) must be Sarsa(lambda)"
    lazy_q = lazy("watkins", n, N_ACTIONS, greedy_stream, **params)
    assert relative_error(lazy_q, watkins_greedy) <= TOLERANCE, "lazy Watkins, greedy stream"


@settings(max_examples=40, deadline=None)
@given(
    n_states=st.integers(1, 12), n_actions=st.integers(1, 5), seed=st.integers(0, 2**31),
    lam=st.floats(0.0, 1.0), gamma=st.floats(0.0, 1.0), alpha0=st.floats(0.01, 0.5),
    trace=st.sampled_from(TRACES), p_terminal=st.floats(0.0, 0.5),
    epsilon=st.sampled_from(EXPLORATION), beta=st.sampled_from([0.0, 0.3]),
    rescale_threshold=st.sampled_from([1e-3, 1e-4, 1e-6]),
)
def test_every_new_learner_equals_its_dense_reference_on_any_random_mdp(
        n_states, n_actions, seed, lam, gamma, alpha0, trace, p_terminal, epsilon, beta,
        rescale_threshold):
    params = dict(gamma=gamma, lam=lam, alpha0=alpha0, trace=trace,
                  rescale_threshold=rescale_threshold, beta=beta, **EXACT)
    stream = with_next_actions(random_mdp_experience(n_states, n_actions, 3000, seed,
                                                     p_terminal))
    for name in ("sarsa", "watkins", "true_online_sarsa"):
        options = dict(params)
        if name == "true_online_sarsa":
            options.update(beta=0.0, trace="accumulating")
        reference = dense(name, n_states, n_actions, stream, **options)
        # accumulating traces with alpha times the summed trace above 1 diverge (lambda = gamma
        # = 1 in one state, say): the textbook learner itself overflows, nothing to compare
        assume(np.isfinite(reference).all())
        err = relative_error(lazy(name, n_states, n_actions, stream, **options), reference)
        assert err <= TOLERANCE, f"{name} differs from its dense reference by {err:.2e}"
    # Watkins on experience its own policy drew (the cuts where the policy explored)
    _, state = dense_state("watkins", n_states, n_actions, **params)
    experience = record(state, np.zeros((0, n_actions), np.int64), 0, -1, n_states,
                        p_terminal, epsilon, 3000, seed, rng.make_rng(seed))
    reference = state[0].reshape(n_states, n_actions)
    assume(np.isfinite(reference).all())
    err = relative_error(lazy("watkins", n_states, n_actions, experience, **params), reference)
    assert err <= TOLERANCE, f"Watkins on epsilon-greedy experience differs by {err:.2e}"


# --- one step, lambda = 0, each SAP's own rate -------------------------------------------


def test_lambda_zero_runs_one_step_sarsa_and_q_learning(mdp_stream):
    """gamma lambda = 0: Sarsa(0) and true online Sarsa(0) run one-step Sarsa, Watkins Q(0)
    runs Q-learning (the paper's rule for Fast Q(0)); and each equals the dense reference."""
    assert make_learner("sarsa", 4, 4, gamma=0.9, lam=0.0).kernel is sarsa0
    assert make_learner("true_online_sarsa", 4, 4, gamma=0.9, lam=0.0).kernel is sarsa0
    assert make_learner("watkins", 4, 4, gamma=0.9, lam=0.0).kernel is q_module
    params = dict(gamma=0.9, lam=0.0, alpha0=0.1, beta=0.3)
    stream = tuple(c[:20_000] for c in mdp_stream)
    for name in ("sarsa", "watkins"):
        err = relative_error(lazy(name, N_STATES, N_ACTIONS, stream, **params),
                             dense(name, N_STATES, N_ACTIONS, stream, **params))
        assert err <= 1e-12, f"{name} at lambda 0 differs from its dense reference: {err:.2e}"


@pytest.mark.parametrize("name", ["sarsa", "watkins"])
@pytest.mark.parametrize("trace", TRACES)
def test_each_saps_own_rate_is_exact(maze_stream, maze, name, trace):
    """beta > 0 (Table 1's 0.3 at lambda 0.95): each SAP's own rate, Fast Q(lambda)'s rule,
    in the lazy learner and the dense reference."""
    params = dict(gamma=0.99, lam=0.95, beta=0.3, alpha0=1.0, trace=trace, **EXACT)
    err = relative_error(lazy(name, maze.n_states, N_ACTIONS, maze_stream, **params),
                         dense(name, maze.n_states, N_ACTIONS, maze_stream, **params))
    assert err <= TOLERANCE, f"{name} ({trace}) with beta 0.3 differs by {err:.2e}"


def test_default_trace_floor_stays_close(maze_stream, maze):
    """At the defaults (trace_floor = rescale_threshold**2 drops traces below it) the lazy
    learners stay within 1e-8 of the exact dense ones over 10^5 steps."""
    for name in ("sarsa", "true_online_sarsa"):
        params = dict(gamma=0.99, lam=0.95, alpha0=0.1)
        err = relative_error(lazy(name, maze.n_states, N_ACTIONS, maze_stream, **params),
                             dense(name, maze.n_states, N_ACTIONS, maze_stream, **params))
        assert err <= TOLERANCE, f"{name} at its default trace_floor drifted {err:.2e}"


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["sarsa", "watkins", "true_online_sarsa"])
@pytest.mark.parametrize("a_next", [None, -1, 4, 99])
def test_a_missing_or_bad_a_next_is_refused_with_nothing_updated(name, a_next):
    learner = make_learner(name, 3, 4, gamma=0.9, lam=0.8, alpha0=0.5)
    learner.update(0, 1, 1.0, 1, a_next=2)
    before, updates = learner.q_table(), learner.updates
    with pytest.raises(ValueError, match=r"\ba_next\b"):
        learner.update(1, 2, 5.0, 2, a_next=a_next)
    assert learner.updates == updates, f"{name}: the refused update was counted"
    assert np.array_equal(learner.q_table(), before), f"{name}: the refused update learnt"
    with pytest.raises(ValueError, match=r"\bnext_actions\b"):
        learner.replay(np.array([0]), np.array([1]), np.array([1.0]), np.array([1]),
                       np.array([False]))
    learner.update(1, 2, 5.0, 2, True)  # a trial's end needs no a_next
    assert not np.array_equal(learner.q_table(), before), f"{name}: the terminal step learnt"


def test_a_next_is_not_required_by_the_papers_learners():
    learner = make_learner("fast", 3, 4, gamma=0.9, lam=0.8)
    learner.update(0, 1, 1.0, 1)
    assert learner.q_table()[0, 1] != 0


def test_true_online_refuses_beta_and_replacing_traces_naming_them():
    with pytest.raises(ValueError, match=r"\bbeta\b"):
        make_learner("true_online_sarsa", 4, 4, gamma=0.9, lam=0.9, beta=0.3)
    with pytest.raises(ValueError, match=r"\btrace\b"):
        make_learner("true_online_sarsa", 4, 4, gamma=0.9, lam=0.9, trace="replacing")


@pytest.mark.parametrize("name, display", [("watkins", "Fast Watkins Q(0.95)"),
                                           ("sarsa", "Fast Sarsa(0.95)"),
                                           ("true_online_sarsa", "True online Sarsa(0.95)")])
def test_registry_names_the_new_systems(name, display):
    assert qlambda.learners.entry(name).system(0.95) == display
    assert name in qlambda.ALGORITHMS, f"{name} is not one of qlambda.ALGORITHMS"
