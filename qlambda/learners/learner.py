"""Learner, make_learner: one step-by-step API over the same compiled functions the whole-run
kernels use."""

import numpy as np

from .. import loop, validate
from .common import C_UPDATES
from .registry import entry, options_of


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
        self.needs_next_action = loop.needs_next_action(self.kernel)
        self.state = self.kernel.new_state(self.n_states, self.n_actions,
                                           replacing=self.params["trace"] == "replacing",
                                           **self.params)

    def values(self, s: int) -> np.ndarray:
        s = self._state_index("s", s)
        self.kernels.prepare(self.state, s)
        return self.state[0][s * self.n_actions:(s + 1) * self.n_actions].copy()

    def update(self, s: int, a: int, r: float, s_next: int, terminal: bool = False,
               a_next: int | None = None) -> None:
        """Learn from one experience. a_next is the action that will be taken in s_next:
        required by a learner that needs it (Sarsa, Watkins: ``needs_next_action``) unless
        the step is terminal (a trial end has no next action; a given one is still checked);
        ignored by the others. Bad input raises ValueError naming it, with nothing updated."""
        s, s_next = self._state_index("s", s), self._state_index("s_next", s_next)
        a = self._action("a", a)
        r = validate.real("r", r)
        terminal = bool(terminal)
        if not self.needs_next_action:
            self.kernels.step(self.state, s, a, r, s_next, terminal)
            return
        if a_next is None:
            if not terminal:
                raise ValueError(f"a_next is required by {self.name!r} (the action that will "
                                 f"be taken in s_next), got None")
            a_next = 0  # not read at a trial end
        a_next = self._action("a_next", a_next)
        self.kernels.step(self.state, s, a, r, s_next, terminal, a_next)

    def replay(self, states, actions, rewards, next_states, terminals,
               next_actions=None) -> None:
        """Learn from a recorded experience sequence, as update() would one at a time
        (next_actions: the a_next column, required by a learner that needs it)."""
        if not self.needs_next_action:
            self.kernels.replay(self.state, states, actions, rewards, next_states, terminals)
            return
        if next_actions is None:
            raise ValueError(f"next_actions (the a_next column) is required by {self.name!r}")
        next_actions = np.asarray(next_actions, dtype=np.int64)
        if next_actions.shape != np.shape(states):
            raise ValueError(f"next_actions has shape {next_actions.shape}, states "
                             f"{np.shape(states)}")
        live = ~np.asarray(terminals, dtype=bool)
        if live.any() and not ((next_actions[live] >= 0)
                               & (next_actions[live] < self.n_actions)).all():
            raise ValueError(f"next_actions (a_next) must be in [0, {self.n_actions}) where "
                             "a step is not terminal")
        self.kernels.replay(self.state, states, actions, rewards, next_states, terminals,
                            np.where(live, next_actions, 0))

    def q_table(self) -> np.ndarray:
        self.kernel.settle(*self.state)
        return self.state[0].reshape(self.n_states, self.n_actions).copy()

    @property
    def updates(self) -> int:
        """Q-value updates performed so far (the paper's Figure 2 count)."""
        return int(self.state[-1][C_UPDATES])

    def _action(self, name, a) -> int:
        if not 0 <= int(a) < self.n_actions:
            raise ValueError(f"{name} must be an action in [0, {self.n_actions}), got {a!r}")
        return int(a)

    def _state_index(self, name, s) -> int:
        if not 0 <= int(s) < self.n_states:
            raise ValueError(f"{name} must be in [0, {self.n_states}), got {s!r}")
        return int(s)


def make_learner(name: str, n_states: int, n_actions: int, **options) -> Learner:
    """A learner by name ("q", "fast", "pw", "naive", and beyond the paper "watkins",
    "sarsa", "true_online_sarsa": learners/registry.py), with its options: gamma (required),
    lam, beta, alpha0 and trace for every learner, and each learner's own (Fast Q(lambda):
    rescale_threshold, trace_floor, rescale; PW: cutoff, pw_rate; the three lazy learners
    beyond the paper: rescale_threshold, trace_floor). Sarsa and Watkins need a_next in
    update() (Learner.needs_next_action). Bad options raise ValueError naming the option,
    before anything is allocated.
    """
    return Learner(name, n_states, n_actions, **options)
