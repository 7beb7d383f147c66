"""Experience streams for the exactness tests: random MDPs, as arrays (a maze walk is
qlambda.experiment.random_walk)."""

import numpy as np

import qlambda


def random_mdp_experience(n_states, n_actions, steps, seed, p_terminal=0.05):
    """Uniformly random transitions with N(0, 1) rewards; a trial ends with p_terminal."""
    rng = np.random.default_rng(seed)
    states = np.empty(steps, np.int64)
    actions = rng.integers(n_actions, size=steps)
    rewards = rng.normal(size=steps)
    next_states = rng.integers(n_states, size=steps)
    terminals = rng.random(steps) < p_terminal
    s = 0
    for i in range(steps):
        states[i] = s
        s = 0 if terminals[i] else next_states[i]
    return states, actions, rewards, next_states, terminals


def replay(name, n_states, n_actions, experience, **params):
    """Q-table of learner `name` after the compiled replay of `experience`."""
    learner = qlambda.make_learner(name, n_states, n_actions, **params)
    learner.replay(*experience)
    return learner.q_table()


def relative_error(q, reference):
    return float(np.abs(q - reference).max() / max(np.abs(reference).max(), 1e-300))
