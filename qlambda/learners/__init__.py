"""make_learner: one step-by-step API over the same compiled functions the whole-run kernels use."""

from types import ModuleType

import numpy as np

from .. import validate
from . import fast, fast_sweep, naive, pw, q
from .common import C_UPDATES

KINDS: dict[str, ModuleType] = {"q": q, "pw": pw, "fast": fast, "naive": naive}
TRACES = ("accumulating", "replacing")
RESCALES = {"lazy": fast, "sweep": fast_sweep}  # Fast Q(lambda)'s rescale: each state's when
# it is next updated (the default), or the paper's sweep over H at once (its Figure 2)
DEFAULT_CUTOFF = 0.01  # PW's epsilon (the paper's value is illegible; 0.01 is ours, NOTES.md)


def learner_options(name, *, gamma, lam=0.0, beta=0.0, alpha0=1.0, trace="accumulating",
                    cutoff=DEFAULT_CUTOFF, rescale_threshold=fast.DEFAULT_RESCALE_THRESHOLD,
                    trace_floor=None, pw_rate="current", rescale="lazy") -> dict:
    """Validate a learner's parameters into the keyword arguments of its new_state."""
    validate.choice("name", name, tuple(KINDS))
    gamma = validate.unit_interval("gamma", gamma)
    lam = validate.unit_interval("lam", lam)
    beta = validate.non_negative("beta", beta)
    alpha0 = validate.positive("alpha0", alpha0)
    validate.choice("trace", trace, TRACES)
    cutoff = validate.unit_interval("cutoff", cutoff)
    rescale_threshold = validate.unit_interval("rescale_threshold", rescale_threshold)
    if not 0.0 < rescale_threshold < 1.0:
        raise ValueError(f"rescale_threshold must be in (0, 1), got {rescale_threshold!r}")
    validate.choice("pw_rate", pw_rate, pw.RATES)
    validate.choice("rescale", rescale, tuple(RESCALES))
    if trace_floor is None:
        trace_floor = rescale_threshold**2
    trace_floor = validate.unit_interval("trace_floor", trace_floor)
    return dict(gamma=gamma, lam=lam, beta=beta, alpha0=alpha0, replacing=trace == "replacing",
                cutoff=cutoff, rescale_threshold=rescale_threshold, trace_floor=trace_floor,
                pw_rate=pw_rate, rescale=rescale)


NEGLIGIBLE_GAMMA_LAMBDA = 1e-150  # below it traces vanish next to any double (and 1/phi overflows)


def kernel_module(name: str, gamma: float, lam: float, rescale: str = "lazy") -> ModuleType:
    """The module that does the work: Fast Q(lambda) with gamma lambda = 0 is Q-learning (the
    paper's rule), and so is a gamma lambda too small for phi's reciprocal to exist; else
    Fast Q(lambda) is the module of its rescale."""
    if name == "fast" and gamma * lam < NEGLIGIBLE_GAMMA_LAMBDA:
        return q
    if name == "fast":
        return RESCALES[rescale]
    return KINDS[name]


class Learner:
    """A learner driven step by step from Python.

    values(s) is the exact current Q(s, .) (pending updates applied), update() learns from
    one experience, q_table() is the exact table. The arrays are those the compiled kernels
    mutate, so a learner can also be handed to a whole-run kernel.
    """

    def __init__(self, name: str, n_states: int, n_actions: int, **params):
        self.name = name
        self.n_states = validate.integer("n_states", n_states, minimum=1)
        self.n_actions = validate.integer("n_actions", n_actions, minimum=1)
        self.params = learner_options(name, **params)
        self.kernel = kernel_module(name, self.params["gamma"], self.params["lam"],
                                    self.params["rescale"])
        self.state = self.kernel.new_state(self.n_states, self.n_actions, **self.params)

    def values(self, s: int) -> np.ndarray:
        s = self._state_index("s", s)
        self.kernel.prepare(*self.state, s)
        return self.state[0][s * self.n_actions:(s + 1) * self.n_actions].copy()

    def update(self, s: int, a: int, r: float, s_next: int, terminal: bool = False) -> None:
        s, s_next = self._state_index("s", s), self._state_index("s_next", s_next)
        if not 0 <= int(a) < self.n_actions:
            raise ValueError(f"a must be in [0, {self.n_actions}), got {a!r}")
        r = validate.real("r", r)
        self.kernel.prepare(*self.state, s)
        self.kernel.update(*self.state, s, int(a), r, s_next, bool(terminal))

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


def make_learner(name: str, n_states: int, n_actions: int, *, gamma: float, lam: float = 0.0,
                 beta: float = 0.0, alpha0: float = 1.0, trace: str = "accumulating",
                 cutoff: float = DEFAULT_CUTOFF,
                 rescale_threshold: float = fast.DEFAULT_RESCALE_THRESHOLD,
                 trace_floor: float | None = None, pw_rate: str = "current",
                 rescale: str = "lazy") -> Learner:
    """A learner by name: "q", "pw", "fast" or "naive" (see the modules of the same names).

    cutoff and pw_rate ("current" as printed, or "own") belong to PW; rescale_threshold,
    trace_floor and rescale ("lazy", or "sweep": the paper's sweep over H, learners/fast_sweep)
    to Fast Q(lambda).
    Bad parameters raise ValueError naming the parameter, before anything is allocated.
    """
    return Learner(name, n_states, n_actions, gamma=gamma, lam=lam, beta=beta, alpha0=alpha0,
                   trace=trace, cutoff=cutoff, rescale_threshold=rescale_threshold,
                   trace_floor=trace_floor, pw_rate=pw_rate, rescale=rescale)
