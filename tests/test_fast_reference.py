"""The plain-Python Fast Q(lambda) of the paper (learners/fast_reference.py, its four traps
fixed) is the dense textbook Q(lambda) (naive) with a constant alpha, and the compiled Fast
Q(lambda) (both rescales) with each SAP's own alpha_k too: on random MDPs and maze walks with
trial ends, both trace kinds, several lambda and gamma, to 1e-8 relative to max |Q|. Pure
Python is slow, so the streams are a few thousand steps."""

import numpy as np
import pytest

import qlambda
from qlambda.experiment import random_walk
from qlambda.learners.fast_reference import FastQReference
from tests.mdp import random_mdp_experience, relative_error, replay

LAMBDAS = (0.3, 0.7, 0.95, 1.0)
GAMMAS = (0.9, 0.99, 1.0)
TRACES = ("accumulating", "replacing")
TOLERANCE = 1e-8  # relative to max |Q|
STEPS = 3000
NO_CUTOFF = dict(trace_floor=0.0)


@pytest.fixture(scope="module")
def streams():
    """name: (n_states, n_actions, experience): a random MDP with 3 actions (the compiled
    learner's general path) and a 6x6 maze walk (its four-action path), both with trial
    ends."""
    maze = qlambda.generate_maze(0, size=6, blocked=0.2, seed=3)
    walk = random_walk(maze, steps=STEPS, seed=2)
    assert walk[4].sum() >= 3, "the walk should cross trial ends"
    mdp = random_mdp_experience(n_states=10, n_actions=3, steps=STEPS, seed=1, p_terminal=0.01)
    return {"random MDP": (10, 3, mdp), "maze walk": (maze.n_states, 4, walk)}


def reference(n_states, n_actions, experience, rescales=1, **params):
    """The reference's Q-table after `experience`, which should have rescaled at least
    `rescales` times."""
    learner = FastQReference(n_states, n_actions, **params)
    learner.replay(*experience)
    assert learner.rescales >= rescales, f"only {learner.rescales} rescales: the test is weak"
    return np.array(learner.q_table())


@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("gamma", GAMMAS)
@pytest.mark.parametrize("lam", LAMBDAS)
def test_the_papers_fast_q_lambda_is_dense_q_lambda(streams, lam, gamma, trace):
    """A constant alpha (trap 2: naive applies the current SAP's rate to every trace) and no
    cutoff; rescale_threshold 1e-3, so that the rescale runs every few steps."""
    params = dict(gamma=gamma, lam=lam, alpha0=0.2, trace=trace)
    for label, (n_states, n_actions, experience) in streams.items():
        dense = replay("naive", n_states, n_actions, experience, **params)
        assert np.abs(dense).max() > 0.5, f"{label}: nothing was learnt"
        for threshold in (1e-3, 1e-6):
            ours = reference(n_states, n_actions, experience, rescale_threshold=threshold,
                             rescales=int(gamma * lam < 0.99 and threshold == 1e-3),
                             **NO_CUTOFF, **params)
            err = relative_error(ours, dense)
            assert err <= TOLERANCE, (f"{label}: the paper's Fast Q(lambda) (rescale below "
                                      f"{threshold:g}) differs from dense Q(lambda) by {err:.2e}")


@pytest.mark.parametrize("trace", TRACES)
@pytest.mark.parametrize("lam, beta", [(0.7, 0.1), (0.95, 0.3), (0.99, 0.4)])
def test_the_papers_fast_q_lambda_is_the_compiled_one(streams, lam, beta, trace):
    """Each SAP's own alpha_k (Table 1's beta), against the compiled learner's lazy rescale
    and the paper's sweep (without a trace floor, and the sweep with its default floor,
    which drops traces by the same rule as the reference)."""
    params = dict(gamma=0.99, lam=lam, alpha0=1.0, beta=beta, trace=trace,
                  rescale_threshold=0.1)  # a rescale every 6 to 115 steps
    for label, (n_states, n_actions, experience) in streams.items():
        ours = reference(n_states, n_actions, experience, rescales=1, **NO_CUTOFF, **params)
        for rescale in ("lazy", "sweep"):
            compiled = replay("fast", n_states, n_actions, experience, rescale=rescale,
                              **NO_CUTOFF, **params)
            err = relative_error(ours, compiled)
            assert err <= TOLERANCE, (f"{label}: the paper's Fast Q(lambda) differs from the "
                                      f"compiled one ({rescale} rescale) by {err:.2e}")
        floor = 1e-8
        ours = reference(n_states, n_actions, experience, rescales=1, trace_floor=floor,
                         **params)
        compiled = replay("fast", n_states, n_actions, experience, rescale="sweep",
                          trace_floor=floor, **params)
        err = relative_error(ours, compiled)
        assert err <= TOLERANCE, (f"{label}: with trace_floor {floor:g} the paper's Fast "
                                  f"Q(lambda) differs from the compiled sweep by {err:.2e}")


def test_values_apply_the_pending_updates():
    """values(s) is the exact current Q(s, .) at every step (the dense learner's)."""
    stream = random_mdp_experience(n_states=6, n_actions=3, steps=500, seed=8, p_terminal=0.1)
    params = dict(gamma=0.9, lam=0.9, alpha0=0.2)
    ours = FastQReference(6, 3, **params)
    dense = qlambda.make_learner("naive", 6, 3, **params)
    for s, a, r, s2, done in zip(*stream, strict=True):
        ours.update(s, a, r, s2, done)
        dense.update(s, a, r, s2, done)
        probe = (s2 + 1) % 6
        np.testing.assert_allclose(ours.values(probe), dense.values(probe), rtol=0, atol=1e-9)


def test_gamma_lambda_zero_is_refused():
    with pytest.raises(ValueError, match="gamma lambda"):
        FastQReference(2, 2, gamma=0.9, lam=0.0)
