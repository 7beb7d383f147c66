"""The compiled loops shared by every learner: max-random action selection, the paper's
whole-run loop, a replay of recorded experience and one step of the step API.

Each learner gets kernels of its own (``kernels(module)``), built from its module's
``prepare`` and ``update`` alone: a kernel compiles only its learner's code, in seconds, and
a new learner makes no other learner's kernels slower to compile. The learners' helpers are
``jit.inlined``, so LLVM inlines the whole step into the loop (a call that is not inlined
costs more than a whole Q-learning step). Every kernel is cached on disk
(qlambda/_cache.py): the closures are keyed by the learner module they are built for.

A learner whose update needs a_{t+1}, the action that will be taken in s_{t+1} (Sarsa,
Watkins: a module constant ``NEEDS_NEXT_ACTION = True``), gets kernels of another closure
(``_build_next_action``): the action in s_{t+1} is selected before the update, which takes
it as ``a_next``; every other learner's kernels are built by ``_build`` exactly as before.
"""

import itertools
from collections.abc import Callable
from types import ModuleType
from typing import NamedTuple

import numpy as np

from . import rng
from .jit import compiled, kernel, small_inlined

# The 24 orders of four actions: taking the first maximum in a uniformly drawn order breaks
# ties uniformly at random in one pass (counting ties first made selection twice as slow).
ORDERS_OF_FOUR = np.array(list(itertools.permutations(range(4))), dtype=np.int64)


@small_inlined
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


@small_inlined
def max_random_action(Q, s, n_actions, p_max, state_rng):
    """Greedy with probability P_max, else a uniformly random action (two draws a step)."""
    explore = rng.uniform(state_rng) >= p_max
    u = rng.uniform(state_rng)
    greedy = greedy_action(Q, s, n_actions, u)
    return np.int64(u * n_actions) if explore else greedy  # a select, not a branch


@compiled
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


class Kernels(NamedTuple):
    """One learner's compiled entry points; each takes the learner's state tuple first."""

    run_block: Callable  # (st, next_state, start, goal, rng, t_begin, n_steps, total_steps,
    # p_start, p_end, step_reward, goal_reward, episodic, s) -> (reward, goals, s)
    replay: Callable  # (st, states, actions, rewards, next_states, terminals)
    step: Callable  # (st, s, a, r, s_next, terminal): one update of the step API
    prepare: Callable  # (st, s): Q(s, .) current, as before an action is selected in s


_KERNELS: dict[str, Kernels] = {}


def kernels(learner: ModuleType) -> Kernels:
    """The compiled kernels of a learner module (built once a process; numba compiles each
    on its first call, or loads it from the disk cache)."""
    built = _KERNELS.get(learner.__name__)
    if built is None:
        build = _build_next_action if needs_next_action(learner) else _build
        built = _KERNELS[learner.__name__] = build(learner)
    return built


def needs_next_action(learner: ModuleType) -> bool:
    """Whether the learner module's update takes a_next (Sarsa, Watkins)."""
    return bool(getattr(learner, "NEEDS_NEXT_ACTION", False))


def _build(learner: ModuleType) -> Kernels:
    """The kernels of one learner: the module is a constant of each closure, so its
    prepare and update are called directly and inlined."""

    @kernel
    def run_block(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                  p_start, p_end, step_reward, goal_reward, episodic, s):
        """Run steps [t_begin, t_begin + n_steps) from state s; return (reward, goals, s)."""
        Q, F, I, H, G, C = st  # unpacked once: a tuple in the step costs per-step work
        n_actions = next_state.shape[1]
        reward = 0.0
        goals = 0
        slope = (p_end - p_start) / total_steps
        for t in range(t_begin, t_begin + n_steps):
            learner.prepare(Q, F, I, H, G, C, s)  # Fast Q(lambda): Local Update Q(s, .) first
            a = max_random_action(Q, s, n_actions, p_start + slope * t, state_rng)
            s_next = next_state[s, a]
            if s_next == goal:
                reward += goal_reward
                goals += 1
                if episodic:  # the trial ends: no bootstrap from G, traces reset
                    learner.update(Q, F, I, H, G, C, s, a, goal_reward, s_next, True)
                else:  # one endless trial: G leads back to S like any other move
                    learner.update(Q, F, I, H, G, C, s, a, goal_reward, start, False)
                s = start
            else:
                reward += step_reward
                learner.update(Q, F, I, H, G, C, s, a, step_reward, s_next, False)
                s = s_next
        return reward, goals, s

    @kernel
    def replay(st, states, actions, rewards, next_states, terminals):
        """Feed a recorded experience sequence to the learner, as step() does one at a time."""
        Q, F, I, H, G, C = st
        for i in range(states.shape[0]):
            learner.prepare(Q, F, I, H, G, C, states[i])
            learner.update(Q, F, I, H, G, C, states[i], actions[i], rewards[i],
                           next_states[i], terminals[i])

    @kernel
    def step(st, s, a, r, s_next, terminal):
        Q, F, I, H, G, C = st
        learner.prepare(Q, F, I, H, G, C, s)
        learner.update(Q, F, I, H, G, C, s, a, r, s_next, terminal)

    @kernel
    def prepare(st, s):
        Q, F, I, H, G, C = st
        learner.prepare(Q, F, I, H, G, C, s)

    return Kernels(run_block, replay, step, prepare)



def _build_next_action(learner: ModuleType) -> Kernels:
    """The kernels of a learner whose update takes a_{t+1} (``NEEDS_NEXT_ACTION``):
    ``update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next)``.

    The whole-run loop selects the action in s_{t+1} (with P_max of step t + 1) before the
    update of step t and takes it at step t + 1; at a trial end (terminal) there is no
    a_{t+1} (the update ignores a_next), and the next trial's first action is selected in
    S after the update. The action selected last, not yet taken, is kept in the learner's
    C[C_PENDING] with its state in C[C_PENDING + 1], so a run cut into blocks selects the
    same actions as one block. step and replay take a_next (a column of it for replay).
    """
    pending = learner.C_PENDING  # a module constant of the learner

    @kernel
    def run_block(st, next_state, start, goal, state_rng, t_begin, n_steps, total_steps,
                  p_start, p_end, step_reward, goal_reward, episodic, s):
        """Run steps [t_begin, t_begin + n_steps) from state s; return (reward, goals, s)."""
        Q, F, I, H, G, C = st
        n_actions = next_state.shape[1]
        reward = 0.0
        goals = 0
        slope = (p_end - p_start) / total_steps
        for t in range(t_begin, t_begin + n_steps):
            if C[pending + 1] == s and C[pending] >= 0:
                a = C[pending]  # selected at the end of the last step (or block)
            else:
                learner.prepare(Q, F, I, H, G, C, s)
                a = max_random_action(Q, s, n_actions, p_start + slope * t, state_rng)
            s_next = next_state[s, a]
            r = step_reward
            if s_next == goal:
                r = goal_reward
                reward += goal_reward
                goals += 1
                if episodic:  # the trial ends: no a_{t+1}, no bootstrap, traces reset
                    learner.update(Q, F, I, H, G, C, s, a, goal_reward, s_next, True, 0)
                    C[pending] = -1
                    s = start
                    continue
                s_next = start  # one endless trial: G leads back to S like any other move
            else:
                reward += step_reward
            learner.prepare(Q, F, I, H, G, C, s_next)  # a_{t+1} is selected first
            a_next = max_random_action(Q, s_next, n_actions, p_start + slope * (t + 1),
                                       state_rng)
            learner.update(Q, F, I, H, G, C, s, a, r, s_next, False, a_next)
            C[pending] = a_next
            C[pending + 1] = s_next
            s = s_next
        return reward, goals, s

    @kernel
    def replay(st, states, actions, rewards, next_states, terminals, next_actions):
        """Feed a recorded experience sequence to the learner, as step() does one at a time."""
        Q, F, I, H, G, C = st
        for i in range(states.shape[0]):
            learner.prepare(Q, F, I, H, G, C, states[i])
            learner.update(Q, F, I, H, G, C, states[i], actions[i], rewards[i],
                           next_states[i], terminals[i], next_actions[i])

    @kernel
    def step(st, s, a, r, s_next, terminal, a_next):
        Q, F, I, H, G, C = st
        learner.prepare(Q, F, I, H, G, C, s)
        learner.update(Q, F, I, H, G, C, s, a, r, s_next, terminal, a_next)

    @kernel
    def prepare(st, s):
        Q, F, I, H, G, C = st
        learner.prepare(Q, F, I, H, G, C, s)

    return Kernels(run_block, replay, step, prepare)
