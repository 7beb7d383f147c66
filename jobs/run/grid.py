"""From a composed config to the runs of a sweep: validation, RunSpecs, run keys, the plan.

Everything here is pure (no Ray, no MLflow, no files): a resolved config dict goes in,
a ``Sweep`` (validated options + the ordered, de-duplicated RunSpecs) comes out, and
``plan`` splits the specs into the runs to start and the runs to skip given the set of run
keys that already have a FINISHED run. Bad input raises ``UserError`` naming the key.

The run key is a hash of the RunSpec's canonical JSON and ``qlambda.RESULTS_VERSION`` --
deliberately not the git commit: a refactor that changes no result reuses every run, and a
change of meaning is a RESULTS_VERSION bump, which changes every key. The code version is
recorded on each run as a tag instead.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import qlambda
from jobs.errors import UserError
from jobs.schema import system_name
from qlambda import learners

KEY_LENGTH = 16  # hex digits of sha256: 64 bits, no collision in any sweep we will ever run
TRACES = learners.TRACES
PAIRINGS = ("zip", "product")
PW_RATES = learners.OPTIONS["pw_rate"].check.choices
TRACKING_SCHEMES = ("http", "https", "sqlite", "postgresql", "mysql", "mssql", "databricks")


# --- the run -------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one run's result; plain data, crosses the Ray boundary."""

    algorithm: str
    lam: float
    beta: float
    gamma: float
    alpha0: float
    trace: str
    cutoff: float
    rescale_threshold: float
    trace_floor: float | None  # None: the core's rule (rescale_threshold ** 2)
    pw_rate: str  # PW's learning rate: "current" (as printed) or "own" (each SAP's)
    maze_index: int
    maze_seed: int
    maze_size: int
    maze_blocked: float
    maze_start: tuple[int, int] | None
    maze_goal: tuple[int, int] | None
    steps: int
    seed: int
    monitor_every: int
    final_window: int
    goal_reward: float
    step_reward: float
    p_max_start: float
    p_max_end: float
    reset_at_goal: bool

    @property
    def system(self) -> str:
        return system_name(self.algorithm, self.lam)

    @functools.cached_property
    def key(self) -> str:  # hashed once: a run's key is asked for a dozen times
        return run_key(self)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["maze_start"] = list(self.maze_start) if self.maze_start else None
        d["maze_goal"] = list(self.maze_goal) if self.maze_goal else None
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        d = dict(d)
        for k in ("maze_start", "maze_goal"):
            d[k] = tuple(d[k]) if d.get(k) else None
        return cls(**d)

    def canonical_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def maze_kwargs(self) -> dict[str, Any]:
        """Arguments of qlambda.generate_maze."""
        return dict(index=self.maze_index, size=self.maze_size, blocked=self.maze_blocked,
                    seed=self.maze_seed, start=self.maze_start, goal=self.maze_goal)

    def run_kwargs(self) -> dict[str, Any]:
        """Arguments of qlambda.run_one besides the maze."""
        return dict(algorithm=self.algorithm, lam=self.lam, beta=self.beta, steps=self.steps,
                    seed=self.seed, gamma=self.gamma, alpha0=self.alpha0, trace=self.trace,
                    cutoff=self.cutoff, rescale_threshold=self.rescale_threshold,
                    trace_floor=self.trace_floor, pw_rate=self.pw_rate,
                    goal_reward=self.goal_reward,
                    step_reward=self.step_reward,
                    monitor_every=self.monitor_every, final_window=self.final_window,
                    p_max_start=self.p_max_start, p_max_end=self.p_max_end,
                    reset_at_goal=self.reset_at_goal)

    def label(self) -> str:
        return f"{self.system} maze {self.maze_index} seed {self.seed}"


def run_key(spec: RunSpec) -> str:
    payload = f'{{"results_version":{int(qlambda.RESULTS_VERSION)},"spec":{spec.canonical_json()}}}'
    return hashlib.sha256(payload.encode()).hexdigest()[:KEY_LENGTH]


def sweep_id(keys: Iterable[str]) -> str:
    """Same set of grid points, same id (order and duplicates do not matter)."""
    return hashlib.sha256(",".join(sorted(set(keys))).encode()).hexdigest()[:KEY_LENGTH]


# --- options besides the grid ----------------------------------------------------------
@dataclass(frozen=True)
class TrackingOptions:
    uri: str | None
    store_dir: str
    experiment: str
    curve_every: int | None
    timeout_s: float
    retry_timeout_s: float


@dataclass(frozen=True)
class ClusterOptions:
    address: str
    num_cpus: int | None
    num_workers: int | None
    inflight_per_worker: int
    connect_timeout_s: float
    start_timeout_s: float
    dashboard: bool
    ship_code: bool

    @property
    def is_local(self) -> bool:
        return self.address == "local"


@dataclass(frozen=True)
class Sweep:
    preset: str
    specs: tuple[RunSpec, ...]
    tracking: TrackingOptions
    cluster: ClusterOptions
    rerun: bool
    dry_run: bool
    max_retries: int
    max_runs: int
    confirm: bool
    report: bool
    debug: bool
    config: dict[str, Any]  # the resolved config, recorded on the parent run

    @property
    def keys(self) -> list[str]:
        return [s.key for s in self.specs]

    @functools.cached_property
    def sweep_id(self) -> str:
        return sweep_id(self.keys)


@dataclass(frozen=True)
class Plan:
    todo: tuple[RunSpec, ...]  # runs to start, in grid order
    skip: tuple[tuple[RunSpec, str], ...]  # (spec, id of its FINISHED run)


def plan(specs: Iterable[RunSpec], finished: Mapping[str, str], rerun: bool = False) -> Plan:
    """Split specs into runs to start and runs to skip; ``finished`` maps run key -> run id."""
    todo, skip = [], []
    for spec in specs:
        run_id = None if rerun else finished.get(spec.key)
        (todo.append(spec) if run_id is None else skip.append((spec, run_id)))
    return Plan(tuple(todo), tuple(skip))


# --- validation: a small typed reader that names the key in every message ---------------
_MISSING = object()


class _Section:
    def __init__(self, data: Any, path: str, allowed: Iterable[str]):
        if not isinstance(data, Mapping):
            raise UserError(f"{path or 'config'}: expected a mapping, got {_show(data)}")
        self.data, self.path = data, path
        unknown = sorted(set(map(str, data)) - set(allowed))
        if unknown:
            where = f" in {path}" if path else ""
            raise UserError(f"unknown config key{'s' if len(unknown) > 1 else ''}{where}: "
                            + ", ".join(_join(path, k) for k in unknown)
                            + f" (known: {', '.join(sorted(allowed))})")

    def name(self, key: str) -> str:
        return _join(self.path, key)

    def raw(self, key: str) -> Any:
        value = self.data.get(key, _MISSING)
        if value is _MISSING:
            raise UserError(f"missing config key {self.name(key)}")
        return value

    def int(self, key: str, lo: int | None = None, hi: int | None = None) -> int:
        return _int(self.raw(key), self.name(key), lo, hi)

    def float(self, key: str, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False) -> float:
        return _float(self.raw(key), self.name(key), lo, hi, lo_open)

    def bool(self, key: str) -> bool:
        value = self.raw(key)
        if not isinstance(value, bool):
            raise UserError(f"{self.name(key)}: expected true or false, got {_show(value)}")
        return value

    def str(self, key: str, choices: Iterable[str] | None = None) -> str:
        value = self.raw(key)
        if not isinstance(value, str) or not value.strip():
            raise UserError(f"{self.name(key)}: expected a non-empty string, got {_show(value)}")
        if choices is not None and value not in choices:
            raise UserError(f"{self.name(key)}: {value!r} is not one of {', '.join(choices)}")
        return value

    def list(self, key: str) -> list[Any]:
        value = self.raw(key)
        if isinstance(value, (list, tuple)):
            return list(value)
        if isinstance(value, (int, float, str)) and not isinstance(value, bool):
            return [value]  # seeds=3 means seeds=[3]
        raise UserError(f"{self.name(key)}: expected a list, got {_show(value)}")

    def optional(self, key: str) -> bool:
        return self.raw(key) is None


def _join(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _int(value: Any, name: str, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{name}: expected an integer, got {_show(value)}")
    if lo is not None and value < lo:
        raise UserError(f"{name}: must be >= {lo}, got {value}")
    if hi is not None and value > hi:
        raise UserError(f"{name}: must be <= {hi}, got {value}")
    return value


def _float(value: Any, name: str, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name}: expected a number, got {_show(value)}")
    value = float(value) + 0.0  # + 0.0 turns -0.0 into 0.0: one canonical zero for the key
    if not math.isfinite(value):
        raise UserError(f"{name}: must be finite, got {value}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise UserError(f"{name}: {value:g} is outside {'(' if lo_open else '['}{lo:g}, "
                        f"{'inf' if hi is None else f'{hi:g}'}]")
    if hi is not None and value > hi:
        raise UserError(f"{name}: {value:g} is outside {'(' if lo_open else '['}"
                        f"{'-inf' if lo is None else f'{lo:g}'}, {hi:g}]")
    return value


def _cell(value: Any, name: str, size: int) -> tuple[int, int] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise UserError(f"{name}: expected null or [row, col], got {_show(value)}")
    return (_int(value[0], f"{name}[0]", 1, size - 2), _int(value[1], f"{name}[1]", 1, size - 2))


def _core_default(option: str) -> Any:
    """A learner option's default in the registry, so `null` in the config records the real
    value."""
    return learners.OPTIONS[option].default


# --- the sections ------------------------------------------------------------------------
TOP_KEYS = ("maze", "systems", "run", "tracking", "cluster", "preset", "seeds", "rerun",
            "rerun_timings", "dry_run", "max_retries", "max_runs", "confirm", "report", "debug")
MAZE_KEYS = ("size", "blocked", "seed", "count", "start", "goal")
SYSTEM_KEYS = ("baseline", "algorithms", "lambdas", "betas", "pairing", "extra", "trace",
               "cutoff", "rescale_threshold", "trace_floor", "pw_rate", "alpha0")
RUN_KEYS = ("steps", "gamma", "monitor_every", "final_window", "goal_reward", "step_reward",
            "p_max_start", "p_max_end", "reset_at_goal")
TRACKING_KEYS = ("uri", "store_dir", "experiment", "curve_every", "timeout_s", "retry_timeout_s")
CLUSTER_KEYS = ("address", "num_cpus", "num_workers", "inflight_per_worker",
                "connect_timeout_s", "start_timeout_s", "dashboard", "ship_code")
MAX_STEPS = 10**10


def parse_sweep(config: Mapping[str, Any]) -> Sweep:
    """Validate a resolved config (plain dict) into a Sweep; UserError names the bad key."""
    top = _Section(config, "", TOP_KEYS)
    mazes = _mazes(_Section(top.raw("maze"), "maze", MAZE_KEYS))
    systems = _systems(_Section(top.raw("systems"), "systems", SYSTEM_KEYS))
    run = _run(_Section(top.raw("run"), "run", RUN_KEYS))
    seeds = [_int(s, f"seeds[{i}]", 0, 2**32 - 1) for i, s in enumerate(top.list("seeds"))]
    if not seeds:
        raise UserError("the grid is empty: seeds=[]")
    _core_accepts(systems, run, seeds[0])
    max_runs, confirm = top.int("max_runs", 1), top.bool("confirm")
    n_runs = len(mazes) * len(systems) * len(seeds)  # before expanding: a typo may mean 10^6
    if n_runs > max_runs and not confirm:
        raise UserError(f"the grid has {n_runs} runs, more than max_runs={max_runs}; "
                        "pass confirm=true to run it anyway")
    specs = _expand(mazes, systems, run, seeds)
    if "rerun_timings" in config:  # read by the report (jobs.table1) from the recorded config
        top.bool("rerun_timings")
    sweep = Sweep(
        preset=top.str("preset"), specs=specs,
        tracking=_tracking(_Section(top.raw("tracking"), "tracking", TRACKING_KEYS)),
        cluster=_cluster(_Section(top.raw("cluster"), "cluster", CLUSTER_KEYS)),
        rerun=top.bool("rerun"), dry_run=top.bool("dry_run"),
        max_retries=top.int("max_retries", 0, 100), max_runs=max_runs,
        confirm=confirm, report=top.bool("report"), debug=top.bool("debug"),
        config=dict(config),
    )
    return sweep


def _mazes(sec: _Section) -> list[dict[str, Any]]:
    size = sec.int("size", 4, 4096)
    blocked = sec.float("blocked", 0.0, 0.9)
    seed = sec.int("seed", 0, 2**32 - 1)
    count = sec.int("count", 0, 100_000)
    if count == 0:
        raise UserError("the grid is empty: maze.count=0")
    start = _cell(sec.raw("start"), "maze.start", size)
    goal = _cell(sec.raw("goal"), "maze.goal", size)
    if start is not None and start == goal:
        raise UserError(f"maze.start and maze.goal are the same cell {list(start)}")
    try:  # the core knows best what a valid maze is: ask it once, before anything starts
        qlambda.generate_maze(0, size=size, blocked=blocked, seed=seed, start=start, goal=goal)
    except ValueError as exc:
        raise UserError(f"maze: {exc}") from exc
    return [dict(maze_index=i, maze_seed=seed, maze_size=size, maze_blocked=blocked,
                 maze_start=start, maze_goal=goal) for i in range(count)]


def _system(algorithm: Any, lam: Any, beta: Any, name: str) -> tuple[str, float, float]:
    if algorithm not in qlambda.ALGORITHMS:
        raise UserError(f"{name}.algorithm: {algorithm!r} is not one of "
                        f"{', '.join(qlambda.ALGORITHMS)}")
    lam = _float(lam, f"{name}.lam", 0.0, 1.0)
    beta = _float(beta, f"{name}.beta", 0.0, 1.0)
    if algorithm == "q" and lam != 0.0:
        raise UserError(f"{name}: Q-learning has no lambda (lam must be 0, got {lam:g})")
    return algorithm, lam, beta


def _systems(sec: _Section) -> list[dict[str, Any]]:
    found: list[tuple[str, float, float]] = []
    if not sec.optional("baseline"):
        base = _Section(sec.raw("baseline"), "systems.baseline", ("algorithm", "lam", "beta"))
        found.append(_system(base.raw("algorithm"), base.data.get("lam", 0.0), base.raw("beta"),
                             "systems.baseline"))
    algorithms = sec.list("algorithms")
    for i, a in enumerate(algorithms):
        if a not in qlambda.ALGORITHMS or a == "q":
            raise UserError(f"systems.algorithms[{i}]: {a!r} is not a Q(lambda) algorithm "
                            f"({', '.join(x for x in qlambda.ALGORITHMS if x != 'q')}); "
                            "Q-learning is systems.baseline")
    lambdas = [_float(x, f"systems.lambdas[{i}]", 0.0, 1.0)
               for i, x in enumerate(sec.list("lambdas"))]
    betas = [_float(x, f"systems.betas[{i}]", 0.0, 1.0) for i, x in enumerate(sec.list("betas"))]
    pairing = sec.str("pairing", PAIRINGS)
    if pairing == "zip":
        if len(betas) == 1:
            betas = betas * len(lambdas)
        if len(betas) != len(lambdas):
            raise UserError(f"systems.betas has {len(betas)} values but systems.lambdas has "
                            f"{len(lambdas)} (pairing=zip pairs them; or use one beta, or "
                            "systems.pairing=product)")
        pairs = list(zip(lambdas, betas, strict=True))
    else:
        pairs = [(lam, beta) for lam in lambdas for beta in betas]
    found += [_system(a, lam, beta, "systems") for a in algorithms for lam, beta in pairs]
    for i, item in enumerate(sec.list("extra")):
        ex = _Section(item, f"systems.extra[{i}]", ("algorithm", "lam", "beta"))
        found.append(_system(ex.raw("algorithm"), ex.data.get("lam", 0.0), ex.raw("beta"),
                             f"systems.extra[{i}]"))
    if not found:
        raise UserError("the grid is empty: no systems (systems.baseline is null and "
                        "systems.algorithms, systems.lambdas or systems.betas is empty)")
    rescale = (_core_default("rescale_threshold") if sec.optional("rescale_threshold")
               else sec.float("rescale_threshold", 0.0, 1.0, lo_open=True))
    floor = (None if sec.optional("trace_floor")
             else sec.float("trace_floor", 0.0, 1.0))
    options = dict(trace=sec.str("trace", TRACES),
                   cutoff=sec.float("cutoff", 0.0, 1.0, lo_open=True),
                   rescale_threshold=float(rescale), trace_floor=floor,
                   pw_rate=sec.str("pw_rate", PW_RATES),
                   alpha0=sec.float("alpha0", 0.0, 1.0, lo_open=True))
    return [dict(algorithm=a, lam=lam, beta=beta, **options) for a, lam, beta in found]


def _run(sec: _Section) -> dict[str, Any]:
    steps = sec.int("steps", 1, MAX_STEPS)
    run = dict(steps=steps, gamma=sec.float("gamma", 0.0, 1.0),
               monitor_every=sec.int("monitor_every", 1, steps),
               final_window=sec.int("final_window", 1, steps),
               goal_reward=sec.float("goal_reward"), step_reward=sec.float("step_reward"),
               p_max_start=sec.float("p_max_start", 0.0, 1.0),
               p_max_end=sec.float("p_max_end", 0.0, 1.0), reset_at_goal=sec.bool("reset_at_goal"))
    return run


def _core_accepts(systems: list[dict], run: dict, seed: int) -> None:
    """Ask the core's own validators too, so nothing it would reject reaches a worker."""
    gamma = run["gamma"]
    for system in {tuple(sorted(s.items())) for s in systems}:
        opts = dict(system)
        name = opts.pop("algorithm")
        try:
            learners.options_of(name, gamma=gamma, **opts)
        except ValueError as exc:
            raise UserError(f"systems ({system_name(name, opts['lam'])}): {exc}") from exc
    try:
        qlambda.Schedule(run["steps"], seed, run["goal_reward"], run["step_reward"],
                         run["monitor_every"], run["final_window"], run["p_max_start"],
                         run["p_max_end"], run["reset_at_goal"])
    except ValueError as exc:
        raise UserError(f"run: {exc}") from exc


def _expand(mazes: list[dict], systems: list[dict], run: dict,
            seeds: list[int]) -> tuple[RunSpec, ...]:
    """maze-major order: an interrupted sweep leaves whole mazes done for every system."""
    specs: dict[str, RunSpec] = {}
    for maze in mazes:
        for seed in seeds:
            for system in systems:
                spec = RunSpec(**maze, **system, **run, seed=seed)
                specs.setdefault(spec.key, spec)  # the same point twice is one run
    return tuple(specs.values())


def _tracking(sec: _Section) -> TrackingOptions:
    uri = None if sec.optional("uri") else sec.str("uri")
    if uri is not None:
        scheme = uri.split(":", 1)[0].split("+", 1)[0].lower() if ":" in uri else ""
        if scheme not in TRACKING_SCHEMES:
            raise UserError(f"tracking.uri: {uri!r} is not a tracking URI "
                            f"(expected one of {', '.join(s + '://' for s in TRACKING_SCHEMES)}; "
                            "null for the local default)")
    return TrackingOptions(
        uri=uri, store_dir=sec.str("store_dir"), experiment=sec.str("experiment"),
        curve_every=None if sec.optional("curve_every") else sec.int("curve_every", 1),
        timeout_s=sec.float("timeout_s", 0.0, 3600.0, lo_open=True),
        retry_timeout_s=sec.float("retry_timeout_s", 0.0, 7 * 86400.0),
    )


def _cluster(sec: _Section) -> ClusterOptions:
    address = sec.str("address").strip()
    if address not in ("local", "auto") and not address.startswith("ray://"):
        host, _, port = address.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise UserError(f"cluster.address: {address!r} is not local, auto, ray://host:port "
                            "or host:port")
    if address != "local" and not sec.optional("num_cpus"):
        raise UserError(f"cluster.num_cpus applies only to cluster.address=local (a cluster "
                        f"has its own CPUs; got address {address!r}); use cluster.num_workers")
    return ClusterOptions(
        address=address,
        num_cpus=None if sec.optional("num_cpus") else sec.int("num_cpus", 1, 4096),
        num_workers=None if sec.optional("num_workers") else sec.int("num_workers", 1, 100_000),
        inflight_per_worker=sec.int("inflight_per_worker", 1, 64),
        connect_timeout_s=sec.float("connect_timeout_s", 0.0, 3600.0, lo_open=True),
        start_timeout_s=sec.float("start_timeout_s", 0.0, 86400.0, lo_open=True),
        dashboard=sec.bool("dashboard"), ship_code=sec.bool("ship_code"),
    )
