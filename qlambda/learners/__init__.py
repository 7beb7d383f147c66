"""make_learner: one step-by-step API over the same compiled functions the whole-run kernels use."""

import numpy as np

from .. import loop, validate
from .common import C_UPDATES
from .registry import COMMON, OPTIONS, REGISTRY, TRACES, entry, options_of

NAMES = tuple(REGISTRY)


class Learner:
    """A learner driven step by step from Python.

    values(s) is the exact current Q(s, .) (pending updates applied), update() learns from
    one experience, q_table() is the exact table. The arrays are those the compiled kernels
    mutate, and every method runs the learner's compiled kernels (qlambda.loop), so a
    learner stepped here and one run by the whole-run kernel give the same bits.
    """

    def __init__(self, name: str, n_states: int, n_actions: int, **options):
        self.entry = entry(name)
        self.name = name
        self.n_states = validate.integer("n_states", n_states, minimum=1)
        self.n_actions = validate.integer("n_actions", n_actions, minimum=1)
        self.params = options_of(name, **options)
        self.kernel = self.entry.kernel_module(self.params)
        self.kernels = loop.kernels(self.kernel)
        self.state = self.kernel.new_state(self.n_states, self.n_actions,
                                           replacing=self.params["trace"] == "replacing",
                                           **self.params)

    def values(self, s: int) -> np.ndarray:
        s = self._state_index("s", s)
        self.kernels.prepare(self.state, s)
        return self.state[0][s * self.n_actions:(s + 1) * self.n_actions].copy()

    def update(self, s: int, a: int, r: float, s_next: int, terminal: bool = False) -> None:
        s, s_next = self._state_index("s", s), self._state_index("s_next", s_next)
        if not 0 <= int(a) < self.n_actions:
            raise ValueError(f"a must be in [0, {self.n_actions}), got {a!r}")
        r = validate.real("r", r)
        self.kernels.step(self.state, s, int(a), r, s_next, bool(terminal))

    def replay(self, states, actions, rewards, next_states, terminals) -> None:
        """Learn from a recorded experience sequence, as update() would one at a time."""
        self.kernels.replay(self.state, states, actions, rewards, next_states, terminals)

    def q_table(self) -> np.ndarray:
        self.kernel.settle(*self.state)
        return self.state[0].reshape(self.n_states, self.n_actions).copy()

    @property
    def updates(self) -> int:
        """Q-value updates performed so far (the paper's Figure 2 count)."""
        return int(self.state[-1][C_UPDATES])

    def _state_index(self, name, s) -> int:
        if not 0 <= int(s) < self.n_states:
            raise ValueError(f"{name} must be in [0, {self.n_states}), got {s!r}")
        return int(s)


def make_learner(name: str, n_states: int, n_actions: int, **options) -> Learner:
    """A learner by name ("q", "fast", "pw", "naive": learners/registry.py), with its
    options: gamma (required), lam, beta, alpha0 and trace for every learner, and each
    learner's own (Fast Q(lambda): rescale_threshold, trace_floor, rescale; PW: cutoff,
    pw_rate). Bad options raise ValueError naming the option, before anything is allocated.
    """
    return Learner(name, n_states, n_actions, **options)


__all__ = ["COMMON", "Learner", "NAMES", "OPTIONS", "REGISTRY", "TRACES", "entry",
           "make_learner", "options_of"]
