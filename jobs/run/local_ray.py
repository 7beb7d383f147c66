"""A private local Ray, started lean: the default sweep's Ray, which only this sweep uses.

``ray.init(address="local")`` starts, besides Ray's core (GCS, raylet and its two agents),
three Python processes that a private, fixed-size Ray without a dashboard has no use for:
the autoscaler's monitor (nothing to scale), the dashboard's API server (with
``include_dashboard=False`` it serves Ray's usage statistics only, and ``ray.init`` waits
1.3 s for it to come up) and the log monitor (it copies the actors' output to the driver's
terminal; without it that output stays in the session's logs, ``worker-*.out``/``.err``,
which the sweep names when Ray fails). Measured here (2 cores): ``ray.init`` 1.5 s instead of
3.6 s, two actors ready 0.9 s later either way, and about 2 CPU-s less.

``ray.init`` has no options for these, so the head node is Ray's own ``Node`` with those
three starts left out, swapped in for the one call (Ray's private API: if it moved, the
plain start). ``cluster.dashboard=true`` keeps Ray's full start; a cluster is never touched.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import ray


def system_config(dashboard: bool) -> dict[str, Any]:
    """A private local Ray's _system_config: no task workers started ahead (the sweep's
    actors then start as processes of their own: ray.init 3.9-4.0 s instead of 4.5-4.6, the
    two actors ready 0.9 s after it instead of 0.3-0.5, about the same in all), and, without
    the dashboard to show them, no metrics collected. Measured here with two idle actors:
    0.86-1.02 CPU-s per 20 s in Ray's processes, against 1.0-1.2 with Ray's defaults."""
    config: dict[str, Any] = {"enable_worker_prestart": False,
                              "prestart_worker_first_driver": False}
    if not dashboard:
        config["enable_metrics_collection"] = False
    return config


def lean_node_class() -> type | None:
    """Ray's head ``Node`` without the autoscaler's monitor, the log monitor and the API
    server; None if Ray's private API is not what this was written against."""
    node_module = getattr(getattr(ray, "_private", None), "node", None)
    node = getattr(node_module, "Node", None)
    if not isinstance(node, type) or not callable(getattr(node, "start_api_server", None)):
        return None

    class LeanHead(node):
        def __init__(self, ray_params, *args, head: bool = False, **kwargs):
            if head and all(hasattr(ray_params, name)
                            for name in ("no_monitor", "include_log_monitor")):
                ray_params.no_monitor = True  # a fixed-size Ray: nothing to autoscale
                ray_params.include_log_monitor = False  # actors' output stays in the logs
            super().__init__(ray_params, *args, head=head, **kwargs)

        def start_api_server(self, **_: Any) -> None:
            """No dashboard: nothing to serve (Ray's usage statistics are not sent)."""

    LeanHead.__name__ = LeanHead.__qualname__ = "LeanHead"
    return LeanHead


@contextlib.contextmanager
def lean_head(dashboard: bool) -> Iterator[bool]:
    """While this lasts, ``ray.init(address="local")`` starts a lean head (see the module);
    yields whether it does (no: the dashboard is wanted, or Ray's private API moved)."""
    lean = None if dashboard else lean_node_class()
    if lean is None:
        yield False
        return
    node_module = ray._private.node
    plain = node_module.Node
    node_module.Node = lean
    try:
        yield True
    finally:
        node_module.Node = plain
