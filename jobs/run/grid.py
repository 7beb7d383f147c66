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
from jobs import vocab
from jobs.errors import UserError
from jobs.vocab import system_name
from qlambda import learners

KEY_LENGTH = 16  # hex digits of sha256: 64 bits, no collision in any sweep we will ever run
PAIRINGS = ("zip", "product")
TRACKING_SCHEMES = ("http", "https", "sqlite", "postgresql", "mysql", "mssql", "databricks")


# --- the run -------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """Everything that determines one run's result; plain data, crosses the Ray boundary.

    The learner's options are the registry's (qlambda/learners/registry.py): the common ones
    are fields (lam, beta, gamma, alpha0, trace), the learner's own are ``options``, (name,
    value) pairs sorted by name, every one of them, defaults filled in."""

    algorithm: str
    lam: float
    beta: float
    gamma: float
    alpha0: float
    trace: str
    options: tuple[tuple[str, Any], ...]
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

    def option(self, name: str) -> Any:
        """The value of the learner's own option ``name`` (KeyError: it has none)."""
        return dict(self.options)[name]

    def learner_options(self) -> dict[str, Any]:
        """What make_learner takes besides the maze: the common options and its own."""
        return dict(lam=self.lam, beta=self.beta, gamma=self.gamma, alpha0=self.alpha0,
                    trace=self.trace, **dict(self.options))

    def to_dict(self) -> dict[str, Any]:
        """The run's record: its run key hashes it, its child run's params are it. Flat:
        the fields and the learner's options (jobs.vocab.RECORDED_OPTIONS says which)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
             if f.name != "options"}
        entry = learners.REGISTRY.get(self.algorithm)  # None: a learner of another version
        defaults = entry.defaults() if entry else {}
        d |= vocab.RECORDED_OPTIONS
        d |= {name: value for name, value in self.options
              if name in vocab.RECORDED_OPTIONS or value != defaults.get(name)}
        d["maze_start"] = list(self.maze_start) if self.maze_start else None
        d["maze_goal"] = list(self.maze_goal) if self.maze_goal else None
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        d = dict(d)
        for k in ("maze_start", "maze_goal"):
            d[k] = tuple(d[k]) if d.get(k) else None
        entry = learners.REGISTRY.get(d["algorithm"])
        own = entry.options if entry else ()
        d["options"] = tuple(sorted((o.name, d.get(o.name, o.default)) for o in own))
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in fields})

    def canonical_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    def maze_kwargs(self) -> dict[str, Any]:
        """Arguments of qlambda.generate_maze."""
        return dict(index=self.maze_index, size=self.maze_size, blocked=self.maze_blocked,
                    seed=self.maze_seed, start=self.maze_start, goal=self.maze_goal)

    def run_kwargs(self) -> dict[str, Any]:
        """Arguments of qlambda.run_one besides the maze."""
        return dict(algorithm=self.algorithm, steps=self.steps, seed=self.seed,
                    **self.learner_options(), goal_reward=self.goal_reward,
                    step_reward=self.step_reward, monitor_every=self.monitor_every,
                    final_window=self.final_window, p_max_start=self.p_max_start,
                    p_max_end=self.p_max_end, reset_at_goal=self.reset_at_goal)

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
    report: bool | str  # false: none; true: table1; or the name of a report in REPORTS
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


# --- the sections ------------------------------------------------------------------------
TOP_KEYS = ("maze", "systems", "run", "tracking", "cluster", "preset", "seeds", "rerun",
            "rerun_timings", "dry_run", "max_retries", "max_runs", "confirm", "report", "debug")
MAZE_KEYS = ("size", "blocked", "seed", "count", "start", "goal")
# every learner option of the registry but those the grid sets (lam, beta) or run.gamma
LEARNER_OPTIONS = tuple(name for name in learners.OPTIONS if name not in ("gamma", "lam", "beta"))
SYSTEM_KEYS = ("baseline", "algorithms", "lambdas", "betas", "pairing", "extra", *LEARNER_OPTIONS)
RUN_KEYS = ("steps", "gamma", "monitor_every", "final_window", "goal_reward", "step_reward",
            "p_max_start", "p_max_end", "reset_at_goal", "steps_by_learner")
REPORTS = ("table1", "beyond", "scale")  # the reports a sweep may end with (report: true: table1)
TRACKING_KEYS = ("uri", "store_dir", "experiment", "curve_every", "timeout_s", "retry_timeout_s")
CLUSTER_KEYS = ("address", "num_cpus", "num_workers", "inflight_per_worker",
                "connect_timeout_s", "start_timeout_s", "dashboard", "ship_code")
MAX_STEPS = 10**10


def parse_sweep(config: Mapping[str, Any]) -> Sweep:
    """Validate a resolved config (plain dict) into a Sweep; UserError names the bad key."""
    top = _Section(config, "", TOP_KEYS)
    mazes = _mazes(_Section(top.raw("maze"), "maze", MAZE_KEYS))
    run = _run(_Section(top.raw("run"), "run", RUN_KEYS))
    systems = _systems(_Section(top.raw("systems"), "systems", SYSTEM_KEYS), run["gamma"])
    seeds = [_int(s, f"seeds[{i}]", 0, 2**32 - 1) for i, s in enumerate(top.list("seeds"))]
    if not seeds:
        raise UserError("the grid is empty: seeds=[]")
    _core_accepts(run, seeds[0])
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
        confirm=confirm, report=_report(top), debug=top.bool("debug"),
        config=dict(config),
    )
    return sweep


def _mazes(sec: _Section) -> list[dict[str, Any]]:
    """maze.count mazes of each maze.size (one size, or a list of sizes: experiment=scale)."""
    raw = sec.raw("size")
    sizes = ([_int(x, f"maze.size[{i}]", 4, 4096) for i, x in enumerate(raw)]
             if isinstance(raw, (list, tuple)) else [sec.int("size", 4, 4096)])
    if not sizes:
        raise UserError("the grid is empty: maze.size=[]")
    blocked = sec.float("blocked", 0.0, 0.9)
    seed = sec.int("seed", 0, 2**32 - 1)
    count = sec.int("count", 0, 100_000)
    if count == 0:
        raise UserError("the grid is empty: maze.count=0")
    mazes = []
    for size in dict.fromkeys(sizes):
        start = _cell(sec.raw("start"), "maze.start", size)
        goal = _cell(sec.raw("goal"), "maze.goal", size)
        if start is not None and start == goal:
            raise UserError(f"maze.start and maze.goal are the same cell {list(start)}")
        try:  # the core knows best what a valid maze is: ask it once a size, before anything
            # starts (10 s at 1000 x 1000, the core's generator is Python)
            qlambda.generate_maze(0, size=size, blocked=blocked, seed=seed, start=start,
                                  goal=goal)
        except ValueError as exc:
            raise UserError(f"maze: {exc}" + (f" (size {size})" if len(sizes) > 1 else "")) \
                from exc
        mazes += [dict(maze_index=i, maze_seed=seed, maze_size=size, maze_blocked=blocked,
                       maze_start=start, maze_goal=goal) for i in range(count)]
    return mazes


SYSTEM_FIELDS = ("algorithm", "lam", "beta")  # a system of systems.baseline, systems.extra


def _system(sec: _Section, name: str, lam_default: Any = _MISSING) -> dict[str, Any]:
    """One explicit system (systems.baseline, systems.extra[i]): its algorithm, lam, beta and
    any option of its own learner."""
    algorithm = sec.raw("algorithm")
    lam = sec.raw("lam") if lam_default is _MISSING or "lam" in sec.data else lam_default
    algorithm, lam, beta = _grid_point(algorithm, lam, sec.raw("beta"), name)
    takes = [k for k in LEARNER_OPTIONS if k in learners.entry(algorithm).defaults()]
    for key in sorted(set(map(str, sec.data)) - set(SYSTEM_FIELDS) - set(takes)):
        owners = [e.name for e in learners.REGISTRY.values() if key in {o.name for o in e.options}]
        raise UserError(f"{name}.{key}: an option of {' and '.join(owners)}, not of "
                        f"{algorithm} ({algorithm} takes: {', '.join(takes)})")
    given = {k: sec.data[k] for k in sec.data if k not in SYSTEM_FIELDS}
    return dict(algorithm=algorithm, lam=lam, beta=beta, given=given, where=name)


def _grid_point(algorithm: Any, lam: Any, beta: Any, name: str) -> tuple[str, float, float]:
    if algorithm not in qlambda.ALGORITHMS:
        raise UserError(f"{name}.algorithm: {algorithm!r} is not one of "
                        f"{', '.join(qlambda.ALGORITHMS)}")
    lam = _float(lam, f"{name}.lam", 0.0, 1.0)
    beta = _float(beta, f"{name}.beta", 0.0, 1.0)
    if algorithm == "q" and lam != 0.0:
        raise UserError(f"{name}: Q-learning has no lambda (lam must be 0, got {lam:g})")
    return algorithm, lam, beta


def _systems(sec: _Section, gamma: float) -> list[dict[str, Any]]:
    """The grid's systems, each with its learner's options validated by the registry: a
    systems-level option (systems.cutoff, ...) goes to every system whose learner takes it
    (null: the learner's default); a system of systems.extra may set its own learner's."""
    found: list[dict[str, Any]] = []
    if not sec.optional("baseline"):
        base = _Section(sec.raw("baseline"), "systems.baseline", SYSTEM_FIELDS + LEARNER_OPTIONS)
        found.append(_system(base, "systems.baseline", lam_default=0.0))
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
    for a in algorithms:
        for lam, beta in pairs:
            algorithm, lam, beta = _grid_point(a, lam, beta, "systems")
            found.append(dict(algorithm=algorithm, lam=lam, beta=beta, given={},
                              where="systems"))
    for i, item in enumerate(sec.list("extra")):
        ex = _Section(item, f"systems.extra[{i}]", SYSTEM_FIELDS + LEARNER_OPTIONS)
        found.append(_system(ex, f"systems.extra[{i}]", lam_default=0.0))
    if not found:
        raise UserError("the grid is empty: no systems (systems.baseline is null and "
                        "systems.algorithms, systems.lambdas or systems.betas is empty)")
    shared = {}
    for key in LEARNER_OPTIONS:  # checked here, by the registry's rule, naming the key
        value = sec.data.get(key)
        if value is not None:
            shared[key] = _option(key, value, f"systems.{key}")
    return [_learner(system, shared, gamma) for system in found]


def _option(key: str, value: Any, name: str) -> Any:
    if isinstance(value, float) or (isinstance(value, int) and not isinstance(value, bool)):
        value = _float(value, name)  # one canonical number for the key (1 and 1.0, -0.0)
    try:
        return learners.OPTIONS[key].check(name, value)
    except ValueError as exc:
        raise UserError(str(exc)) from exc


def _learner(system: dict[str, Any], shared: Mapping[str, Any], gamma: float) -> dict[str, Any]:
    """A system's RunSpec fields: its common options and its own, validated by the registry."""
    algorithm, where = system["algorithm"], system["where"]
    entry = learners.entry(algorithm)
    takes = {o.name for o in (*learners.COMMON, *entry.options)}
    given = {k: v for k, v in shared.items() if k in takes}
    given |= {k: _option(k, v, f"{where}.{k}") for k, v in system["given"].items()
              if v is not None}
    try:
        params = learners.options_of(algorithm, gamma=gamma, lam=system["lam"],
                                     beta=system["beta"], **given)
    except ValueError as exc:
        raise UserError(f"{where} ({system_name(algorithm, system['lam'])}): {exc}") from exc
    own = tuple(sorted((o.name, params[o.name]) for o in entry.options))
    return dict(algorithm=algorithm, lam=system["lam"], beta=system["beta"],
                alpha0=float(params["alpha0"]), trace=params["trace"], options=own)


def _run(sec: _Section) -> dict[str, Any]:
    steps = sec.int("steps", 1, MAX_STEPS)
    run = dict(steps=steps, gamma=sec.float("gamma", 0.0, 1.0),
               monitor_every=sec.int("monitor_every", 1, steps),
               final_window=sec.int("final_window", 1, steps),
               goal_reward=sec.float("goal_reward"), step_reward=sec.float("step_reward"),
               p_max_start=sec.float("p_max_start", 0.0, 1.0),
               p_max_end=sec.float("p_max_end", 0.0, 1.0), reset_at_goal=sec.bool("reset_at_goal"))
    own = sec.data.get("steps_by_learner") or {}  # a learner's own run length (optional key)
    if not isinstance(own, Mapping):
        raise UserError(f"run.steps_by_learner: expected a mapping {{learner: steps}}, got "
                        f"{_show(own)}")
    for name in own:
        if name not in qlambda.ALGORITHMS:
            raise UserError(f"run.steps_by_learner.{name}: not a learner (one of "
                            f"{', '.join(qlambda.ALGORITHMS)})")
    run["steps_by_learner"] = {str(name): _int(n, f"run.steps_by_learner.{name}", 1, MAX_STEPS)
                               for name, n in own.items()}
    return run


def _run_of(run: Mapping[str, Any], algorithm: str) -> dict[str, Any]:
    """The run of a learner: run.steps_by_learner's steps for it, if any, with monitor_every
    and final_window clipped to them (a dense learner runs fewer steps: experiment=scale)."""
    out = {k: v for k, v in run.items() if k != "steps_by_learner"}
    steps = run.get("steps_by_learner", {}).get(algorithm)
    if steps is not None:
        out |= dict(steps=steps, monitor_every=min(out["monitor_every"], steps),
                    final_window=min(out["final_window"], steps))
    return out


def _report(top: _Section) -> bool | str:
    value = top.raw("report")
    if isinstance(value, bool):
        return value
    if value not in REPORTS:
        raise UserError(f"report: expected true, false or one of {', '.join(REPORTS)}, got "
                        f"{_show(value)}")
    return value


def _core_accepts(run: dict, seed: int) -> None:
    """Ask the core's own validator of the schedule too, so nothing it would reject reaches a
    worker (the learners' options were validated by the registry in _systems)."""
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
                spec = RunSpec(**maze, **system, **_run_of(run, system["algorithm"]), seed=seed)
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
