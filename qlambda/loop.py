"""The compiled loops shared by every learner: max-random action selection, the paper's
whole-run loop and a replay of recorded experience.

Every learner has the same six state arrays (learners/common.py), so one kernel holds all
five kinds (Fast Q(lambda)'s two rescales are two), chosen by ``kind`` (a branch that is
perfectly predicted). Everything in the step is
inlined (``inline="always"``: a call that is not inlined costs more than a whole Q-learning
step) and the kernels run without reference counting (``_nrt=False``: they allocate
nothing), each compiled once and cached on disk.
"""

import itertools

import numpy as np
from numba import njit

from . import rng
from .learners import fast, fast_sweep, naive, pw, q

# The 24 orders of four actions: taking the first maximum in a uniformly drawn order breaks
# ties uniformly at random in one pass (counting ties first made selection twice as slow).
ORDERS_OF_FOUR = np.array(list(itertools.permutations(range(4))), dtype=np.int64)


@njit(cache=True, inline="always")
def greedy_action(Q, s, n_actions, u):
    """argmax_a Q(s, a), ties broken uniformly at random by u, a uniform number in [0, 1).

    u is drawn by the caller so the common case has no call in it.
    """
    base = s * n_actions
    if n_actions == 4:  # the mazes: first maximum in a random order, without branches (which
        order = np.int64(u * 24)  # action wins is a coin flip a branch predictor loses)
        arg = ORDERS_OF_FOUR[order, 0]
        best = Q[base + arg]
        for i in range(1, 4):
            b = ORDERS_OF_FOUR[order, i]
            value = Q[base + b]
            better = value > best
            best = value if better else best
            arg = b if better else arg
        return arg
    best = Q[base]  # any other action count: count the ties, then pick one of them
    arg = 0
    for b in range(1, n_actions):
        if Q[base + b] > best:
            best = Q[base + b]
            arg = b
    ties = 0
    for b in range(n_actions):
        if Q[base + b] == best:
            ties += 1
    if ties == 1:
        return arg
    pick = np.int64(u * ties)
    for b in range(n_actions):
        if Q[base + b] == best:
            if pick == 0:
                return b
            pick -= 1
    return arg


@njit(cache=True, inline="always")
def max_random_action(Q, s, n_actions, p_max, state_rng):
    """Greedy with probability P_max, else a uniformly random action (two draws a step)."""
    explore = rng.uniform(state_rng) >= p_max
    u = rng.uniform(state_rng)
    greedy = greedy_action(Q, s, n_actions, u)
    return np.int64(u * n_actions) if explore else greedy  # a select, not a branch


@njit(cache=True, inline="always")
def prepare(kind, Q, F, I, H, G, C, s):
    """The learner's work before an action is selected in s (Fast Q(lambda)'s Local Updates)."""
    if kind == fast.KIND:
        fast.prepare(Q, F, I, H, G, C, s)
    elif kind == fast_sweep.KIND:
        fast_sweep.prepare(Q, F, I, H, G, C, s)


@njit(cache=True, inline="always")
def update(kind, Q, F, I, H, G, C, s, a, r, s_next, terminal):
    """One learning step of the learner `kind`."""
    if kind == q.KIND:
        q.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)
    elif kind == fast.KIND:
        fast.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)
    elif kind == fast_sweep.KIND:
        fast_sweep.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)
    elif kind == pw.KIND:
        pw.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)
    else:
        naive.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)


@njit(cache=True, inline="always")
def run_steps(kind, st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
              p_start, p_end, step_reward, goal_reward, episodic, s):
    """Run steps [t_begin, t_begin + n_steps) from state s; return (reward, goals, s)."""
    Q, F, I, H, G, C = st
    n_actions = next_state.shape[1]
    reward = 0.0
    goals = 0
    slope = (p_end - p_start) / total_steps
    for t in range(t_begin, t_begin + n_steps):
        prepare(kind, Q, F, I, H, G, C, s)  # Fast Q(lambda): Local Update Q(s, .) first
        a = max_random_action(Q, s, n_actions, p_start + slope * t, state_rng)
        s_next = next_state[s, a]
        if s_next == goal:
            reward += goal_reward
            goals += 1
            if episodic:  # the trial ends: no bootstrap from G, traces reset
                update(kind, Q, F, I, H, G, C, s, a, goal_reward, s_next, True)
            else:  # one endless trial: G leads back to S like any other move
                update(kind, Q, F, I, H, G, C, s, a, goal_reward, start, False)
            s = start
        else:
            reward += step_reward
            update(kind, Q, F, I, H, G, C, s, a, step_reward, s_next, False)
            s = s_next
    return reward, goals, s


@njit(cache=True, inline="always")
def replay_steps(kind, st, states, actions, rewards, next_states, terminals):
    """Feed a recorded experience sequence to a learner, exactly as Learner.update does one
    experience at a time."""
    Q, F, I, H, G, C = st
    for i in range(states.shape[0]):
        prepare(kind, Q, F, I, H, G, C, states[i])
        update(kind, Q, F, I, H, G, C, states[i], actions[i], rewards[i], next_states[i],
               terminals[i])


@njit(cache=True)
def walk(next_state, start, goal, actions, step_reward, goal_reward):
    """The experience of a walk taking ``actions``, in replay_steps' arrays; the goal ends
    the trial and the walk goes on from the start."""
    steps = actions.shape[0]
    states = np.empty(steps, np.int64)
    next_states = np.empty(steps, np.int64)
    rewards = np.full(steps, step_reward)
    terminals = np.zeros(steps, np.bool_)
    s = start
    for i in range(steps):
        states[i] = s
        next_states[i] = next_state[s, actions[i]]
        if next_states[i] == goal:
            rewards[i], terminals[i] = goal_reward, True
            s = start
        else:
            s = next_states[i]
    return states, actions, rewards, next_states, terminals


# One compiled kernel per learner kind, each inlining run_steps with its kind as a constant,
# so the compiler drops the other kinds' code (one kernel for all, choosing by a variable,
# ran Fast Q(lambda) twice as slow). Module-level functions, so numba caches them on disk.
@njit(cache=True, _nrt=False, error_model="numpy")
def run_block_q(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                p_start, p_end, step_reward, goal_reward, episodic, s):
    return run_steps(q.KIND, st, next_state, start, goal, state_rng, t_begin, n_steps,
                     total_steps, p_start, p_end, step_reward, goal_reward, episodic, s)


@njit(cache=True, _nrt=False, error_model="numpy")
def run_block_pw(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                 p_start, p_end, step_reward, goal_reward, episodic, s):
    return run_steps(pw.KIND, st, next_state, start, goal, state_rng, t_begin, n_steps,
                     total_steps, p_start, p_end, step_reward, goal_reward, episodic, s)


@njit(cache=True, _nrt=False, error_model="numpy")
def run_block_fast(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                   p_start, p_end, step_reward, goal_reward, episodic, s):
    return run_steps(fast.KIND, st, next_state, start, goal, state_rng, t_begin, n_steps,
                     total_steps, p_start, p_end, step_reward, goal_reward, episodic, s)


@njit(cache=True, _nrt=False, error_model="numpy")
def run_block_fast_sweep(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                         p_start, p_end, step_reward, goal_reward, episodic, s):
    return run_steps(fast_sweep.KIND, st, next_state, start, goal, state_rng, t_begin, n_steps,
                     total_steps, p_start, p_end, step_reward, goal_reward, episodic, s)


@njit(cache=True, _nrt=False, error_model="numpy")
def run_block_naive(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                    p_start, p_end, step_reward, goal_reward, episodic, s):
    return run_steps(naive.KIND, st, next_state, start, goal, state_rng, t_begin, n_steps,
                     total_steps, p_start, p_end, step_reward, goal_reward, episodic, s)


@njit(cache=True, _nrt=False, error_model="numpy")
def replay_q(st, states, actions, rewards, next_states, terminals):
    replay_steps(q.KIND, st, states, actions, rewards, next_states, terminals)


@njit(cache=True, _nrt=False, error_model="numpy")
def replay_pw(st, states, actions, rewards, next_states, terminals):
    replay_steps(pw.KIND, st, states, actions, rewards, next_states, terminals)


@njit(cache=True, _nrt=False, error_model="numpy")
def replay_fast(st, states, actions, rewards, next_states, terminals):
    replay_steps(fast.KIND, st, states, actions, rewards, next_states, terminals)


@njit(cache=True, _nrt=False, error_model="numpy")
def replay_fast_sweep(st, states, actions, rewards, next_states, terminals):
    replay_steps(fast_sweep.KIND, st, states, actions, rewards, next_states, terminals)


@njit(cache=True, _nrt=False, error_model="numpy")
def replay_naive(st, states, actions, rewards, next_states, terminals):
    replay_steps(naive.KIND, st, states, actions, rewards, next_states, terminals)


_RUN_BLOCK = {q.KIND: run_block_q, pw.KIND: run_block_pw, fast.KIND: run_block_fast,
              fast_sweep.KIND: run_block_fast_sweep, naive.KIND: run_block_naive}
_REPLAY = {q.KIND: replay_q, pw.KIND: replay_pw, fast.KIND: replay_fast,
           fast_sweep.KIND: replay_fast_sweep, naive.KIND: replay_naive}


def run_block(kind, st, *args):
    """The whole-run loop of learner `kind` for one block (see run_steps)."""
    return _RUN_BLOCK[kind](st, *args)


def replay(kind, st, *experience):
    """Replay recorded experience into learner `kind` (see replay_steps)."""
    _REPLAY[kind](st, *experience)
