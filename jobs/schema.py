"""Names shared by everything that writes to or reads from the MLflow store.

The sweep writes runs with these names; table1, the report and nightly read them back.
Change a name here and both sides follow; change what a number *means* and bump
``qlambda.RESULTS_VERSION`` so old and new runs are never averaged together.
"""

from qlambda.learners import REGISTRY

DEFAULT_EXPERIMENT = "qlambda"
DEFAULT_STORE_DIR = "qlambda-runs"  # local default: <dir>/mlflow.db and <dir>/artifacts

# --- tags ---------------------------------------------------------------------------
TAG_ROLE = "qlambda.role"  # ROLE_SWEEP on parent runs, ROLE_POINT on child runs
ROLE_SWEEP = "sweep"
ROLE_POINT = "point"
TAG_RUN_KEY = "qlambda.run_key"  # stable hash of everything that determines a result
TAG_PRESET = "qlambda.preset"  # the experiment preset (table1, smoke, ...)
TAG_SWEEP_ID = "qlambda.sweep_id"  # hash of the resolved grid: same grid, same id
TAG_CODE_VERSION = "qlambda.code_version"  # package version + git commit
TAG_RESULTS_VERSION = "qlambda.results_version"  # qlambda.RESULTS_VERSION of the result
TAG_SYSTEM = "qlambda.system"  # "Q-learning", "Fast Q(0.95)", "PW Q(0.95)", ...
TAG_NIGHTLY = "qlambda.nightly"  # ISO date on the parent run of a nightly reproduction
TAG_CLAIMS = "qlambda.claims"  # parent: jobs.table1's verdicts, "5 PASS, 1 FAIL, 1 N/A"
TAG_GIT_COMMIT = "mlflow.source.git.commit"
TAG_PARENT = "mlflow.parentRunId"

# --- on the parent run, written by jobs.sweep ------------------------------------------
A_RUNS = "runs.json"  # artifact: every grid point (key, system, maze, seed) and the run holding it
P_RUNS = "runs"  # param: how many grid points the sweep has

# --- params of a child run ----------------------------------------------------------
POINT_PARAMS = (
    "algorithm", "lam", "beta", "gamma", "alpha0", "cutoff", "rescale_threshold", "trace",
    "trace_floor", "pw_rate",
    "maze_index", "maze_seed", "maze_size", "maze_blocked", "shortest_path",
    "steps", "seed", "monitor_every", "final_window",
)

# --- scalar metrics of a child run --------------------------------------------------
M_FINAL = "final_performance"
M_TOTAL = "total_performance"
M_CPU = "cpu_time_s"
M_UPDATES_PER_STEP = "updates_per_step"
M_GOALS = "goals"
M_OPTIMUM = "optimum_final"  # best possible final_performance on this maze (from shortest_path)
POINT_METRICS = (M_FINAL, M_TOTAL, M_CPU, M_UPDATES_PER_STEP, M_GOALS, M_OPTIMUM)

# --- curves of a child run, logged as step metrics (step = environment steps) ---------
C_REWARD = "curve/reward_per_block"  # reward collected in the block ending at `step`
C_CUMULATIVE = "curve/cumulative_reward"  # reward collected up to `step`
C_CPU = "curve/cpu_seconds"  # cumulative CPU seconds of the learning loop up to `step`
CURVES = (C_REWARD, C_CUMULATIVE, C_CPU)


def system_name(algorithm: str, lam: float) -> str:
    """The paper's name of a system: Q-learning, Fast Q(0.95), PW Q(0.95) (the learner
    registry's display names); an algorithm this code does not know keeps its own name."""
    entry = REGISTRY.get(algorithm)
    return entry.system(lam) if entry else algorithm
