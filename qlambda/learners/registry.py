"""The learner registry: one entry per learner, the one home of everything about it.

An entry holds the learner's name and display name, its kernel module's name (``new_state``,
``prepare``, ``update``, ``settle``; imported when first used, so that the registry reads
without numba: a sweep's driver and the report need only this), its options with their
defaults and checks, and its place and colour in tables and figures. ``make_learner``, the
compiled loops (qlambda/loop.py), the sweep's grid validation, the tracked run's params and
the report all read it, so adding a learner is its module, its entry below and its tests. A
learner's options are declared here once: the sweep's config keys (systems.<option>), the
RunSpec's options and its run key, the tracked run's params all derive from these
declarations (jobs.run.grid).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from .. import validate
from .rules import DEFAULT_CUTOFF, DEFAULT_RESCALE_THRESHOLD, PW_RATES, check_true_online

REQUIRED = object()  # an option without a default


@dataclass(frozen=True)
class Option:
    """One parameter of a learner: its default and the check that a value must pass
    (``check(name, value)`` returns the value, or raises ValueError naming ``name``)."""

    name: str
    default: Any
    check: Callable[[str, Any], Any]
    help: str


def one_of(*choices: str) -> Callable[[str, Any], str]:
    def check(name: str, value: Any) -> str:
        return validate.choice(name, value, choices)
    check.choices = choices
    return check


def optional(check: Callable[[str, Any], Any]) -> Callable[[str, Any], Any]:
    def check_or_none(name: str, value: Any) -> Any:
        return None if value is None else check(name, value)
    return check_or_none


TRACES = ("accumulating", "replacing")

# Every learner takes these (Q-learning ignores lam and trace).
COMMON = (
    Option("gamma", REQUIRED, validate.unit_interval, "discount γ"),
    Option("lam", 0.0, validate.unit_interval, "trace decay λ"),
    Option("beta", 0.0, validate.non_negative, "learning rate α_k = alpha0 / k^β"),
    Option("alpha0", 1.0, validate.positive, "learning rate α_k = alpha0 / k^β"),
    Option("trace", "accumulating", one_of(*TRACES), "eligibility traces"),
)


def kernel(module_name: str) -> ModuleType:
    """A kernel module of qlambda.learners by its short name ("fast"), imported when first
    asked for: the registry itself imports none, so reading it does not import numba."""
    return importlib.import_module(f"{__package__}.{module_name}")


@dataclass(frozen=True)
class Entry:
    name: str  # in configs, run keys and make_learner: "fast"
    display: str  # a system's name: display.format(lam=...) gives "Fast Q(0.95)"
    module_name: str  # its kernel module in qlambda.learners (kernel functions: new_state,
    # prepare, update, settle)
    options: tuple[Option, ...]  # its own, beyond COMMON
    order: int  # its rows' place in tables (Q-learning first)
    color: str  # its line in figures
    colormap: str  # its shades, one a λ, in figures with one line a system
    marker: str
    legend: str  # its name in a legend: "Fast Q(λ)"
    select: Callable[[Mapping[str, Any]], str] | None = None  # the name of the module that
    # does the work for validated options, where it is not always `module_name`
    variants: tuple[Mapping[str, Any], ...] = ({},)  # options giving each of its kernel modules
    check: Callable[[Mapping[str, Any]], None] | None = None  # refuses validated options the
    # learner cannot take together (ValueError naming the option)

    def system(self, lam: float) -> str:
        """The paper's name of this learner's system at λ = lam."""
        if self.name == "fast" and lam == 0:  # the paper: Fast Q(0) is Q-learning
            return REGISTRY["q"].system(0.0)
        return self.display.format(lam=f"{lam:g}")

    @property
    def module(self) -> ModuleType:
        return kernel(self.module_name)

    def kernel_module_name(self, params: Mapping[str, Any]) -> str:
        """The short name of the kernel module that runs validated `params`."""
        return self.select(params) if self.select else self.module_name

    def kernel_module(self, params: Mapping[str, Any]) -> ModuleType:
        return kernel(self.kernel_module_name(params))

    def defaults(self) -> dict[str, Any]:
        return {o.name: o.default for o in (*COMMON, *self.options) if o.default is not REQUIRED}


NEGLIGIBLE_GAMMA_LAMBDA = 1e-150  # below it traces vanish next to any double (and 1/phi overflows)
RESCALES = ("lazy", "sweep")


def fast_kernel(params: Mapping[str, Any]) -> str:
    """Fast Q(lambda) with gamma lambda = 0 is Q-learning (the paper's rule), and so is a
    gamma lambda too small for phi's reciprocal to exist; else the module of its rescale:
    each state's when it is next updated (fast, the default), or the paper's sweep over H at
    once (fast_sweep, for its Figure 2)."""
    if params["gamma"] * params["lam"] < NEGLIGIBLE_GAMMA_LAMBDA:
        return "q"
    return "fast_sweep" if params["rescale"] == "sweep" else "fast"


def lazy_kernel(module: str, one_step: str) -> Callable[[Mapping[str, Any]], str]:
    """As fast_kernel, for a lazy learner whose gamma lambda = 0 form is `one_step`."""
    def select(params: Mapping[str, Any]) -> str:
        if params["gamma"] * params["lam"] < NEGLIGIBLE_GAMMA_LAMBDA:
            return one_step
        return module
    return select


def rescale_threshold(name: str, value: Any) -> float:
    value = validate.real(name, value)
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} must be in (0, 1), got {value!r}")
    return value


RESCALE_THRESHOLD = Option("rescale_threshold", DEFAULT_RESCALE_THRESHOLD, rescale_threshold,
                           "rescale when φ falls below it (trap 1: not the printed 1e-16)")
TRACE_FLOOR = Option("trace_floor", None, optional(validate.unit_interval),
                     "traces at most this are dropped; None: rescale_threshold ** 2")

ENTRIES = (
    Entry("q", "Q-learning", "q", (), order=0, color="black", colormap="Greys", marker="x",
          legend="Q-learning"),
    Entry("fast", "Fast Q({lam})", "fast", (
        RESCALE_THRESHOLD,
        TRACE_FLOOR,
        Option("rescale", "lazy", one_of(*RESCALES),
               "lazy: each state when next updated; sweep: the paper's sweep over H"),
    ), order=1, color="tab:blue", colormap="Blues", marker="o", legend="Fast Q(λ)",
        select=fast_kernel, variants=({"rescale": "lazy"}, {"rescale": "sweep"})),
    Entry("pw", "PW Q({lam})", "pw", (
        Option("cutoff", DEFAULT_CUTOFF, validate.unit_interval,
               "trace cutoff ε (the paper's value is illegible; 0.01 is ours)"),
        # Two defaults, on purpose: the core's (here) is the paper as printed; the sweep's
        # (conf/systems/table1.yaml: pw_rate: own) is the rule the paper's figures match.
        Option("pw_rate", "current", one_of(*PW_RATES),
               "current: α_k(s_t, a_t) for every traced SAP, as printed (the core's default); "
               "own: each SAP's, Fast Q(λ)'s rule (the sweep's default)"),
    ), order=2, color="tab:orange", colormap="Oranges", marker="s", legend="PW Q(λ)"),
    Entry("naive", "Naive Q({lam})", "naive", (), order=3, color="tab:green",
          colormap="Greens", marker="^", legend="naive Q(λ)"),
    # beyond the paper (issue 19): the lazy machinery for the other trace methods
    Entry("watkins", "Fast Watkins Q({lam})", "watkins", (RESCALE_THRESHOLD, TRACE_FLOOR),
          order=4, color="tab:red", colormap="Reds", marker="D", legend="Fast Watkins Q(λ)",
          select=lazy_kernel("watkins", "q")),
    Entry("sarsa", "Fast Sarsa({lam})", "sarsa", (RESCALE_THRESHOLD, TRACE_FLOOR),
          order=5, color="tab:purple", colormap="Purples", marker="v",
          legend="Fast Sarsa(λ)", select=lazy_kernel("sarsa", "sarsa0"),
          variants=({}, {"lam": 0.0})),
    Entry("true_online_sarsa", "True online Sarsa({lam})", "true_online_sarsa",
          (RESCALE_THRESHOLD, TRACE_FLOOR), order=6, color="tab:brown", colormap="YlOrBr",
          marker="P", legend="true online Sarsa(λ)",
          select=lazy_kernel("true_online_sarsa", "sarsa0"), check=check_true_online),
)
REGISTRY: dict[str, Entry] = {entry.name: entry for entry in ENTRIES}
OPTIONS: dict[str, Option] = {o.name: o for e in ENTRIES for o in (*COMMON, *e.options)}


def entry(name: str) -> Entry:
    validate.choice("name", name, tuple(REGISTRY))
    return REGISTRY[name]


def options_of(name: str, **given: Any) -> dict[str, Any]:
    """Validate a learner's options: its own and the common ones, defaults filled in.

    An option of another learner is accepted and checked by its owner's rule but not passed
    on (run_one hands every option to every learner); an unknown one raises ValueError."""
    learner = entry(name)
    unknown = sorted(set(given) - set(OPTIONS))
    if unknown:
        raise ValueError(f"unknown learner option {unknown[0]!r} (options: "
                         f"{', '.join(OPTIONS)})")
    params = {}
    for option in (*COMMON, *learner.options):
        value = given.get(option.name, option.default)
        if value is REQUIRED:
            raise ValueError(f"{option.name} is required")
        params[option.name] = option.check(option.name, value)
    for other in set(given) - set(params):
        OPTIONS[other].check(other, given[other])
    if learner.check:
        learner.check(params)
    return params
