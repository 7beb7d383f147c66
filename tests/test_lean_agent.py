"""The lean head's agent stand-ins (jobs/run/lean_agent.py) without Ray: the ports they
write, the runtime env stand-in's answer, and their exit with their parent."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

from jobs.run import lean_agent

NODE_ID = "cd" * 28


def _command(kind: str, ports: str, tmp_path: Path) -> list[str]:
    return [sys.executable, "-u", lean_agent.__file__, kind, ports, "/ray/agent.py",
            f"--node-id={NODE_ID}", f"--session-dir={tmp_path}", f"--log-dir={tmp_path}",
            "--node-ip-address=127.0.0.1", "--runtime-env-agent-port=0", "--gcs-address=x:1"]


def _await(path: Path, timeout_s: float = 20.0) -> str:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert time.monotonic() < deadline, f"{path.name} was never written"
        time.sleep(0.02)
    return path.read_text()


def test_the_dashboard_stand_in_writes_minus_one_for_each_port_and_waits(tmp_path):
    agent = subprocess.Popen(_command("dashboard", "metrics_agent_port,listen_port", tmp_path))
    try:
        assert _await(tmp_path / f"metrics_agent_port_{NODE_ID}") == "-1"
        assert _await(tmp_path / f"listen_port_{NODE_ID}") == "-1"
        time.sleep(lean_agent.PARENT_POLL_S * 2)
        assert agent.poll() is None, "the stand-in must stay up while its raylet lives"
    finally:
        agent.terminate()
    assert agent.wait(10) == -15, "SIGTERM must end the stand-in, as it ends Ray's agents"


def test_the_runtime_env_stand_in_refuses_a_request_with_501_and_logs_it(tmp_path):
    agent = subprocess.Popen(_command("runtime_env", "runtime_env_agent_port", tmp_path))
    try:
        port = int(_await(tmp_path / f"runtime_env_agent_port_{NODE_ID}"))
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.sendall(b"POST /get_or_create_runtime_env HTTP/1.1\r\nHost: x\r\n"
                               b"Content-Length: 0\r\n\r\n")
            reply = connection.recv(4096)
        assert reply.startswith(b"HTTP/1.1 501 "), f"the stand-in answered {reply!r}"
        log = (tmp_path / "runtime_env_agent.log").read_text()
        assert "POST /get_or_create_runtime_env" in log and "no runtime environments" in log, log
    finally:
        agent.terminate()
        agent.wait(10)


def test_a_stand_in_exits_with_its_parent(tmp_path):
    """The raylet is each agent's parent; when it dies, the agent must not linger. The
    parent here waits until the stand-in is up (its port written), checks it is alive, then
    exits."""
    port_file = tmp_path / f"p_{NODE_ID}"
    script = ("import os, subprocess, sys, time; "
              f"child = subprocess.Popen({_command('dashboard', 'p', tmp_path)!r}, "
              "env={**os.environ, 'RAY_RAYLET_PID': str(os.getpid())}); "
              f"deadline = time.monotonic() + 20\n"
              f"while not os.path.exists({str(port_file)!r}) and time.monotonic() < deadline: "
              "time.sleep(0.02)\n"
              "time.sleep(0.5)\n"
              "print(child.pid, child.poll() is None)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, timeout=60)
    pid, alive = done.stdout.split()
    assert alive == "True", "the stand-in must be up while its parent lives"
    deadline = time.monotonic() + 10
    while Path(f"/proc/{pid}").exists() and _state(int(pid)) != "Z":
        assert time.monotonic() < deadline, "the stand-in outlived its parent by 10 s"
        time.sleep(0.05)


def test_a_client_that_resets_or_sends_garbage_does_not_end_the_runtime_env_stand_in(tmp_path):
    """The raylet shuts down when an agent exits: nothing a client does may end it."""
    agent = subprocess.Popen(_command("runtime_env", "runtime_env_agent_port", tmp_path))
    try:
        port = int(_await(tmp_path / f"runtime_env_agent_port_{NODE_ID}"))
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.sendall(b"POST / HTTP/1.1\r\nContent-Length: nonsense\r\n\r\n")
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\0\0\0\0\0\0\0")
        time.sleep(lean_agent.PARENT_POLL_S * 2)
        assert agent.poll() is None, "a client's reset or garbage ended the stand-in"
        with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
            connection.sendall(b"POST /x HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc")
            assert connection.recv(4096).startswith(b"HTTP/1.1 501 "), \
                "the stand-in must still answer after a bad client"
    finally:
        agent.terminate()
        agent.wait(10)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return "Z"
