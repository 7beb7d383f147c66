"""Fast Watkins Q(lambda)'s step for four actions (learners/watkins.py: the cut without a
branch, s_{t+1}'s values read from Q) gives lazy_td's step's bits (tests/lazy_watkins.py):
every Q-value and the update count, over the whole-run loop on maze walks at exploration
0.05 and 0.5, both trace kinds, with rescales and older live epochs (lambda 0.5) and past
the epoch ring's settle (EPOCH_RING epochs). lazy_td's step is held to the dense textbook
Watkins Q(lambda) by tests/test_beyond.py."""

import numpy as np
import pytest

import qlambda
from qlambda import loop, rng
from qlambda.learners import options_of, watkins
from qlambda.learners.common import C_UPDATES
from qlambda.learners.fast import C_EPOCH, EPOCH_RING
from tests import lazy_watkins

STEPS = 200_000


@pytest.fixture(scope="module")
def maze():
    return qlambda.generate_maze(0, size=10, blocked=0.2, seed=3)


def run(module, maze, exploration, **options):
    """The module's whole-run kernel, STEPS steps at a constant exploration rate; returns its
    state, settled, and the goals reached."""
    params = options_of("watkins", gamma=0.99, **options)
    st = module.new_state(maze.n_states, maze.n_actions,
                          replacing=params["trace"] == "replacing", **params)
    p_max = 1.0 - exploration
    _, goals, _ = loop.kernels(module).run_block(
        st, maze.next_state, maze.start_state, maze.goal_state, rng.make_rng(5), 0, STEPS,
        STEPS, p_max, p_max, -1.0, 100.0, True, maze.start_state)
    module.settle(*st)
    return st, goals


@pytest.mark.parametrize("exploration", [0.05, 0.5])
@pytest.mark.parametrize("trace", ["accumulating", "replacing"])
@pytest.mark.parametrize("lam, beta", [(0.5, 0.0), (0.95, 0.3)])
def test_the_step_without_a_branch_gives_lazy_tds_bits(maze, exploration, trace, lam, beta):
    options = dict(lam=lam, beta=beta, alpha0=0.5, trace=trace)
    label = f"lambda {lam}, {trace}, exploration {exploration}"
    new, goals = run(watkins, maze, exploration, **options)
    old, old_goals = run(lazy_watkins, maze, exploration, **options)
    assert goals == old_goals and goals >= 10, f"{label}: the walks part ({goals}, {old_goals})"
    assert new[5][C_EPOCH] == old[5][C_EPOCH], f"{label}: another number of epochs"
    if exploration == 0.5:
        assert new[5][C_EPOCH] > EPOCH_RING, f"{label}: the ring was not settled"
    assert new[5][C_UPDATES] == old[5][C_UPDATES], f"{label}: the update counts differ"
    assert np.abs(old[0]).max() > 1.0, f"{label}: nothing learnt"
    differ = int((new[0] != old[0]).sum())
    assert new[0].tobytes() == old[0].tobytes(), f"{label}: {differ} Q-values differ in bits"
