"""What a run is given and what it gives back: the Schedule of the paper's loop, the
RunResult, and RESULTS_VERSION, the meaning of a result. Plain Python and numpy: a sweep's
driver builds and checks runs with them without importing numba."""

from dataclasses import dataclass, fields

import numpy as np

from . import validate

RESULTS_VERSION = 3  # bump when a result's meaning changes: the table refuses to mix versions
# (2: Fast Q(lambda)'s lazy rescale, its own rule for dropping traces and its update count;
# 3: PW's pw_rate="own" is Fast Q(lambda)'s rule, alpha_{k-1} on the revisited SAP's share of
# e_t, so every PW run with beta > 0 of the Table 1 preset changed)


@dataclass(frozen=True, eq=False)
class RunResult:
    curve: np.ndarray  # reward collected in each monitoring block
    cpu_curve: np.ndarray  # CPU seconds of each block
    block_ends: np.ndarray  # environment step at the end of each block
    final_performance: float  # reward in the final window
    total_performance: float  # reward over the whole run
    cpu_time_s: float  # CPU seconds of the learning loop (compilation excluded)
    updates: int  # Q-value updates performed
    goals: int  # goals reached
    steps: int

    @property
    def updates_per_step(self) -> float:
        return self.updates / self.steps

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("curve", "cpu_curve", "block_ends"):
            d[key] = d[key].tolist()
        d["updates_per_step"] = self.updates_per_step
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RunResult":
        return cls(
            curve=np.asarray(d["curve"], dtype=np.float64),
            cpu_curve=np.asarray(d["cpu_curve"], dtype=np.float64),
            block_ends=np.asarray(d["block_ends"], dtype=np.int64),
            **{k: d[k] for k in ("final_performance", "total_performance", "cpu_time_s",
                                 "updates", "goals", "steps")},
        )


@dataclass(frozen=True)
class Schedule:
    """What run_one needs besides the learner: the paper's loop settings, validated."""

    steps: int
    seed: int
    goal_reward: float = 1000.0
    step_reward: float = -1.0
    monitor_every: int = 10_000
    final_window: int = 10_000
    p_max_start: float = 0.5
    p_max_end: float = 1.0
    episodic: bool = True

    def __post_init__(self):
        validate.integer("steps", self.steps, minimum=1)
        validate.integer("seed", self.seed, minimum=0)
        validate.real("goal_reward", self.goal_reward)
        validate.real("step_reward", self.step_reward)
        validate.integer("monitor_every", self.monitor_every, minimum=1)
        validate.integer("final_window", self.final_window, minimum=1)
        if self.final_window > self.steps:
            raise ValueError(f"final_window ({self.final_window}) exceeds steps ({self.steps})")
        validate.unit_interval("p_max_start", self.p_max_start)
        validate.unit_interval("p_max_end", self.p_max_end)

    def chunks(self):
        """(begin, length) pieces: cut at every monitoring point and where the final window
        starts, so each piece lies in one monitoring block and on one side of the window."""
        cuts = set(range(self.monitor_every, self.steps, self.monitor_every))
        cuts |= {self.steps - self.final_window, self.steps}
        cuts.discard(0)
        begin = 0
        for end in sorted(cuts):
            yield begin, end - begin
            begin = end
