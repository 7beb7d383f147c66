"""The paper's maze experiment (Sect. 4): max-random action selection with P_max rising
linearly over the run, -1 per step, a goal reward and a reset to the start at the goal,
reward monitored every 10,000 steps.

Each learner's compiled loop (qlambda/loop.py) runs the blocks.
The run is cut into blocks at every monitoring point (and at the start of the final window),
so the CPU time of each block is measured around a compiled call: JIT time is never in it.
"""

import time

import numpy as np

from . import loop, rng
from .jit import compiling
from .learners.learner import Learner, make_learner
from .maze import Maze
from .results import RESULTS_VERSION, RunResult, Schedule  # noqa: F401 - re-exported


def run_one(maze: Maze, algorithm: str, lam: float = 0.0, beta: float = 0.0,
            steps: int = 5_000_000, seed: int = 0, *, gamma: float = 0.99,
            goal_reward: float = 1000.0, step_reward: float = -1.0,
            monitor_every: int = 10_000, final_window: int = 10_000,
            p_max_start: float = 0.5, p_max_end: float = 1.0, reset_at_goal: bool = True,
            **options) -> RunResult:
    """Run the paper's experiment with one learner on one maze; same inputs, same bits.

    ``options`` are the learner's (make_learner: alpha0, trace, and each learner's own, such
    as cutoff or rescale_threshold). reset_at_goal=True (the default) ends a trial at G: the
    goal transition does not bootstrap and all traces are reset. False makes the run one
    endless trial: the move into G is an ordinary transition to S, bootstrapping from V(S),
    traces kept.
    """
    if not isinstance(maze, Maze):
        raise ValueError(f"maze must be a qlambda Maze, got {type(maze).__name__}")
    learner = make_learner(algorithm, maze.n_states, maze.n_actions, gamma=gamma,
                                    lam=lam, beta=beta, **options)
    schedule = Schedule(steps, seed, goal_reward, step_reward, monitor_every, final_window,
                        p_max_start, p_max_end, bool(reset_at_goal))
    return run_learner(learner, maze, schedule)


def run_learner(learner: Learner, maze: Maze, schedule: Schedule) -> RunResult:
    """The whole-run loop: compiled blocks, timed one by one with the thread's CPU clock
    (a Ray actor's other threads must not count). A first call of no steps compiles the
    kernel (or loads it from the disk cache) before any block is timed."""
    run_block = learner.kernels.run_block
    state_rng = rng.make_rng(schedule.seed)
    n_blocks = -(-schedule.steps // schedule.monitor_every)
    curve = np.zeros(n_blocks)
    cpu_curve = np.zeros(n_blocks)
    final = total = 0.0
    goals = 0
    s = maze.start_state
    args = (maze.next_state, maze.start_state, maze.goal_state, state_rng)
    loop_settings = (schedule.steps, schedule.p_max_start, schedule.p_max_end,
                     schedule.step_reward, schedule.goal_reward, schedule.episodic)
    with compiling(learner.kernel):
        run_block(learner.state, *args, 0, 0, *loop_settings, s)
    for begin, length in schedule.chunks():
        cpu0 = time.thread_time()
        reward, reached, s = run_block(learner.state, *args, begin, length, *loop_settings, s)
        block = begin // schedule.monitor_every
        cpu_curve[block] += time.thread_time() - cpu0
        curve[block] += reward
        total += reward
        goals += reached
        if begin >= schedule.steps - schedule.final_window:
            final += reward
    block_ends = np.minimum(np.arange(1, n_blocks + 1) * schedule.monitor_every, schedule.steps)
    return RunResult(curve, cpu_curve, block_ends.astype(np.int64), final, total,
                     float(cpu_curve.sum()), learner.updates, goals, schedule.steps)


def random_walk(maze: Maze, steps: int, seed: int, goal_reward: float = 1000.0) -> tuple:
    """Uniformly random actions through ``maze`` as the experience arrays ``loop.replay``
    takes (states, actions, rewards, next states, terminals): -1 a step, the goal gives
    ``goal_reward``, ends the trial and restarts at the start."""
    actions = np.random.default_rng(seed).integers(maze.n_actions, size=steps)
    return loop.walk(maze.next_state, maze.start_state, maze.goal_state, actions, -1.0,
                     float(goal_reward))
