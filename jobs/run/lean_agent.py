"""A lean head's dashboard agent: Ray's own (``ray/dashboard/agent.py --minimal``) without its
modules.

A raylet does not start without its dashboard agent, but a private local Ray without a
dashboard has no use for the agent's modules: they report the node's processes every few
seconds (psutil), look for the dashboard's address (and log an error each time: there is
none), serve job submission and logs to a dashboard. Ray imports and runs all of them even
in a ``--minimal`` agent when the dashboard's packages are installed. This script runs
agent.py as Python would (as ``__main__``, its folder first on ``sys.path``) with Ray told
what a minimal install tells it, and no modules to load. Measured here: the agent takes
0.5 CPU-s to start instead of 1.4-1.5, and 0.02-0.03 CPU-s per 30 s beside two busy actors
instead of 0.23-0.26.

The raylet runs it by path, ahead of agent.py's own arguments (jobs.run.local_ray):
``python -u lean_agent.py .../ray/dashboard/agent.py --node-id=...``. It imports nothing of
this package.
"""

import os
import runpy
import sys


def main(argv: list[str]) -> None:
    agent = argv[0]
    sys.path[0] = os.path.dirname(os.path.abspath(agent))  # agent.py's folder, as for Ray
    import ray._private.utils
    import ray.dashboard.utils

    ray._private.utils.get_dashboard_dependency_error = lambda: ImportError("a lean head")
    ray.dashboard.utils.get_all_modules = lambda module_type: []
    sys.argv = list(argv)
    runpy.run_path(agent, run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
