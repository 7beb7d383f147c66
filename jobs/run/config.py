"""From the command line's overrides to a validated Sweep: Hydra's compose API over conf/,
every Hydra, OmegaConf and YAML error turned into one UserError line (we parse the command
line ourselves, so Hydra never changes directory or writes an output dir)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import MissingConfigException, OverrideParseException
from omegaconf import OmegaConf, open_dict

from jobs.errors import UserError, one_line
from jobs.run.grid import Sweep, parse_sweep

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
CONFIG_NAME = "sweep"
HYDRA_VERSION_BASE = "1.3"


def compose_config(overrides: list[str], config_dir: str | None = None,
                   with_hydra: bool = False):
    """Hydra's compose over conf/ (+ config_dir); every Hydra/YAML error becomes a UserError."""
    overrides = list(overrides)
    if config_dir is not None:
        path = Path(config_dir).expanduser().resolve()
        if not path.is_dir():
            raise UserError(f"--config-dir {config_dir}: not a directory")
        overrides.append(f"hydra.searchpath=[file://{path}]")
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=HYDRA_VERSION_BASE,
                                   job_name="sweep"):
            return compose(CONFIG_NAME, overrides=overrides, return_hydra_config=with_hydra)
    except Exception as exc:  # noqa: BLE001 - Hydra, OmegaConf and YAML raise many types
        raise UserError(_composition_message(exc, overrides)) from exc


def _composition_message(exc: BaseException, overrides: list[str]) -> str:
    text = str(exc)
    if isinstance(exc, MissingConfigException):
        head = text.splitlines()[0]
        listed = text.split("Available options", 1)[-1] if "Available options" in text else ""
        options = [ln.strip() for ln in listed.splitlines()[1:]
                   if ln.startswith("\t") and "provider=" not in ln]
        missing = head.split("Could not find", 1)[-1].strip(" '")
        group, _, name = missing.rpartition("/")
        if group and options:
            return f"{group}={name}: no such {group} config (available: {', '.join(options)})"
        return one_line(head)
    cause = exc.__cause__
    if cause is not None and "not in struct" in str(cause):
        key = getattr(cause, "full_key", None) or text.split("'")[1]
        return f"unknown config key {key!r}" + _known_siblings(str(key))
    if isinstance(exc, OverrideParseException):
        bad = _unparsable(overrides)
        if bad is not None:
            return f"cannot parse override {bad!r}: {text.splitlines()[0]}"
    if type(exc).__module__.startswith("yaml"):
        return f"malformed YAML in a config file: {one_line(text)}"
    return one_line(text if cause is None else f"{text} ({cause})")


def _unparsable(overrides: list[str]) -> str | None:
    """The first override Hydra's grammar rejects (its message does not say which)."""
    parser = OverridesParser.create()
    for override in overrides:
        try:
            parser.parse_override(override)
        except Exception:  # noqa: BLE001 - any parse error marks the culprit
            return override
    return None


def _known_siblings(key: str) -> str:
    """' (maze has: blocked, count, ...)': the keys the user probably meant."""
    try:
        cfg = compose_config([])
        parent = key.rpartition(".")[0]
        node = OmegaConf.select(cfg, parent) if parent else cfg
        return f" ({parent or 'the config'} has: {', '.join(sorted(node.keys()))})"
    except Exception:  # noqa: BLE001 - a hint, never a second error
        return ""


def resolve(cfg) -> dict[str, Any]:
    try:
        return OmegaConf.to_container(cfg, resolve=True)
    except Exception as exc:  # noqa: BLE001 - interpolation errors of many kinds
        raise UserError(f"cannot resolve the config: {one_line(exc)}") from exc


def load_sweep(overrides: list[str], config_dir: str | None = None) -> Sweep:
    """Compose + validate: the Sweep for these overrides (what tests and notebooks call)."""
    return parse_sweep(resolve(compose_config(overrides, config_dir)))


def config_yaml(config: dict[str, Any]) -> str:
    return OmegaConf.to_yaml(OmegaConf.create(config))


def print_cfg(cfg, which: str) -> int:
    """--cfg job|hydra|all: the resolved config (and Hydra's), and the grid's size."""
    # Hydra's own node holds runtime-only values (???): shown as written, like Hydra does
    hydra_yaml = OmegaConf.to_yaml(OmegaConf.create({"hydra": cfg.hydra})) if "hydra" in cfg else ""
    if which == "hydra":
        print(hydra_yaml, end="")
        return 0
    job = OmegaConf.create(cfg)
    with open_dict(job):
        job.pop("hydra", None)
    config = resolve(job)
    print(OmegaConf.to_yaml(OmegaConf.create(config)), end="")
    if which == "all":
        print(hydra_yaml, end="")
    sweep = parse_sweep(config)
    print(f"# {len(sweep.specs)} runs: {grid_shape(sweep)}; sweep id {sweep.sweep_id}")
    return 0


def grid_shape(sweep: Sweep) -> str:
    specs = sweep.specs
    mazes = len({(s.maze_seed, s.maze_index) for s in specs})
    systems = {(s.algorithm, s.lam, s.beta) for s in specs}
    names = sorted({s.system for s in specs}, key=lambda n: (n != "Q-learning", n))
    seeds = len({s.seed for s in specs})
    listed = f" ({', '.join(names)})" if len(names) == len(systems) else ""
    return f"{mazes} maze(s) x {len(systems)} system(s){listed} x {seeds} seed(s)"
