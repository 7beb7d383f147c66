"""A lean head's agents: stand-ins for the raylet's two Python agents that import nothing of
Ray.

A raylet starts two agents and registers with the GCS once both have written their ports
into the session's folder: the dashboard agent (metrics, the dashboard's node modules, job
submission) and the runtime env agent (it builds the runtime environments that workers ask
for). A private local Ray without a dashboard, whose actors ask for no runtime environment,
uses neither, and Ray's own agents cost what importing Ray costs: 0.5-0.7 and 1.0 CPU-s, at
the start of a sweep, when both cores are busy, and before the raylet registers.

- ``dashboard``: writes -1 for its ports, as Ray's ``--minimal`` agent does (no metrics agent,
  no metrics export, no HTTP server), and waits. Ray's minimal agent also wrote its address
  into the GCS for a dashboard to find; there is no dashboard.
- ``runtime_env``: listens on its port and writes it; a request (none comes for an empty
  runtime environment) is answered 501 and logged in the session's runtime_env_agent.log.

Each exits with its raylet (it polls its parent) or on SIGTERM, as Ray's agents do.

The raylet runs it ahead of Ray's own agent script (jobs.run.local_ray), with the kind and
the names of the ports Ray reads: ``python -u lean_agent.py dashboard metrics_agent_port,...
.../ray/dashboard/agent.py --node-id=... --session-dir=...``. Ray's script is not run.
"""

import os
import select
import socket
import sys
import time

PARENT_POLL_S = 0.5  # how soon a stand-in notices that its raylet is gone


def options(argv: list[str]) -> dict[str, str]:
    """Ray's ``--name=value`` arguments of the agent's command."""
    return dict(a[2:].split("=", 1) for a in argv if a.startswith("--") and "=" in a)


def persist_port(opts: dict[str, str], name: str, port: int) -> None:
    """What ``ray._raylet.persist_port`` writes: the port, in the session's folder, in a file
    named after the port and the node (written whole, then renamed: the raylet polls it)."""
    path = os.path.join(opts["session-dir"], f"{name}_{opts['node-id']}")
    with open(f"{path}.lean", "w") as out:
        out.write(str(port))
    os.replace(f"{path}.lean", path)


def wait_for_raylet(parent: int, listener: socket.socket | None = None, answer=None) -> None:
    """Until the raylet (the parent) is gone; a connection on ``listener`` is ``answer``ed."""
    while os.getppid() == parent:
        ready = select.select([listener] if listener else [], [], [], PARENT_POLL_S)[0]
        if ready:
            connection, _ = listener.accept()
            with connection:
                answer(connection)


def raylet_pid() -> int:
    """The raylet's pid, as Ray gives it to its agents (their parent, which started them)."""
    return int(os.environ.get("RAY_RAYLET_PID") or os.getppid())


def dashboard(opts: dict[str, str], port_names: list[str]) -> None:
    parent = raylet_pid()
    for name in port_names:
        persist_port(opts, name, -1)
    wait_for_raylet(parent)


def runtime_env(opts: dict[str, str], port_names: list[str]) -> None:
    parent = raylet_pid()
    listener = socket.create_server((opts["node-ip-address"],
                                     int(opts.get("runtime-env-agent-port") or 0)))
    for name in port_names:
        persist_port(opts, name, listener.getsockname()[1])
    log = os.path.join(opts["log-dir"], "runtime_env_agent.log")

    def answer(connection: socket.socket) -> None:
        connection.settimeout(2.0)
        try:
            request = connection.recv(4096).split(b"\r\n", 1)[0].decode(errors="replace")
        except OSError:
            return
        with open(log, "a") as out:
            out.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} a lean head's runtime env agent "
                      f"builds no runtime environments; refused: {request}\n")
        body = b"a lean head builds no runtime environments (jobs.run.local_ray)"
        connection.sendall(b"HTTP/1.1 501 Not Implemented\r\nContent-Type: text/plain\r\n"
                           b"Content-Length: %d\r\nConnection: close\r\n\r\n%s" % (len(body), body))

    wait_for_raylet(parent, listener, answer)


STAND_INS = {"dashboard": dashboard, "runtime_env": runtime_env}


def main(argv: list[str]) -> None:
    kind, port_names, *ray_command = argv
    STAND_INS[kind](options(ray_command), port_names.split(","))


if __name__ == "__main__":
    main(sys.argv[1:])
