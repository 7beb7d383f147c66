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

Each exits with its raylet (it polls its parent), and ends on SIGTERM, as Ray's agents do;
nothing a client does ends it (the raylet shuts down when an agent exits). Its output goes
where Ray's agent's would (``--stdout-filepath``, ``--stderr-filepath``).

The raylet runs it ahead of Ray's own agent script (jobs.run.local_ray), with the kind and
the names of the ports Ray reads: ``python -u lean_agent.py dashboard metrics_agent_port,...
.../ray/dashboard/agent.py --node-id=... --session-dir=...``. Ray's script is not run.
"""

import contextlib
import os
import select
import socket
import sys
import time

PARENT_POLL_S = 0.5  # how soon a stand-in notices that its raylet is gone
ANSWER_TIMEOUT_S = 2.0  # a client that sends nothing for this long is dropped
MAX_REQUEST = 1 << 20  # bytes of a request read before it is answered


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
    """Until the raylet (the parent) is gone; a connection on ``listener`` is ``answer``ed.
    Nothing a client does ends the stand-in: the raylet shuts down when an agent exits."""
    while os.getppid() == parent:
        ready = select.select([listener] if listener else [], [], [], PARENT_POLL_S)[0]
        if not ready:
            continue
        try:
            connection, _ = listener.accept()
            with connection:
                connection.settimeout(ANSWER_TIMEOUT_S)
                answer(connection)
        except Exception:  # noqa: BLE001 - a client that reset, stalled or sent garbage
            continue


def raylet_pid() -> int:
    """The raylet's pid, as Ray gives it to its agents (their parent, which started them)."""
    return int(os.environ.get("RAY_RAYLET_PID") or os.getppid())


def redirect_output(opts: dict[str, str]) -> None:
    """Where Ray's agent would write its stdout and stderr (a traceback, if it crashes)."""
    for fd, name in ((1, "stdout-filepath"), (2, "stderr-filepath")):
        if opts.get(name):
            with contextlib.suppress(OSError):
                target = os.open(opts[name], os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
                os.dup2(target, fd)
                os.close(target)


def dashboard(opts: dict[str, str], port_names: list[str]) -> None:
    parent = raylet_pid()
    for name in port_names:
        persist_port(opts, name, -1)
    wait_for_raylet(parent)


def read_request(connection: socket.socket) -> bytes:
    """An HTTP request's head, and its body as far as Content-Length says (at most
    MAX_REQUEST bytes): read whole, so that closing sends no reset before the answer."""
    data = b""
    while b"\r\n\r\n" not in data and len(data) < MAX_REQUEST:
        chunk = connection.recv(4096)
        if not chunk:
            return data
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    length = next((int(line.split(b":", 1)[1].strip() or 0) for line in head.split(b"\r\n")
                   if line.lower().startswith(b"content-length:")), 0)
    while len(body) < min(length, MAX_REQUEST):
        chunk = connection.recv(4096)
        if not chunk:
            break
        body += chunk
    return head


def runtime_env(opts: dict[str, str], port_names: list[str]) -> None:
    parent = raylet_pid()
    host, port = opts["node-ip-address"], int(opts.get("runtime-env-agent-port") or 0)
    family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]  # IPv4 or IPv6
    listener = socket.create_server((host, port), family=family)
    for name in port_names:
        persist_port(opts, name, listener.getsockname()[1])
    log = os.path.join(opts["log-dir"], "runtime_env_agent.log")

    def answer(connection: socket.socket) -> None:
        request = read_request(connection).split(b"\r\n", 1)[0].decode(errors="replace")
        with open(log, "a") as out:
            out.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} a lean head's runtime env agent "
                      f"builds no runtime environments; refused: {request}\n")
        body = b"a lean head builds no runtime environments (jobs.run.local_ray)"
        connection.sendall(b"HTTP/1.1 501 Not Implemented\r\nContent-Type: text/plain\r\n"
                           b"Content-Length: %d\r\nConnection: close\r\n\r\n%s" % (len(body), body))
        connection.shutdown(socket.SHUT_WR)

    wait_for_raylet(parent, listener, answer)


STAND_INS = {"dashboard": dashboard, "runtime_env": runtime_env}


def main(argv: list[str]) -> None:
    kind, port_names, *ray_command = argv
    opts = options(ray_command)
    redirect_output(opts)
    STAND_INS[kind](opts, port_names.split(","))


if __name__ == "__main__":
    main(sys.argv[1:])
