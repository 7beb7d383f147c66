"""A local journal of results not yet recorded in MLflow.

The driver appends each result here the moment it arrives, before logging it, and appends a
"logged" line once MLflow has it. If the driver dies in between, or the tracking store stays
unreachable, the next sweep against the same store replays what is pending instead of
recomputing it; a spool whose results are all logged is deleted. One JSON object per line;
a torn last line (the driver killed mid-write) is ignored.
"""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SUFFIX = ".jsonl"
# Where the driver of a "host:pid" tag stands, seen from this process (driver_state)
ELSEWHERE, ALIVE, GONE = "elsewhere", "alive", "gone"


@dataclass
class Pending:
    """One spool file's results that were never marked logged."""

    path: Path
    header: dict[str, Any]
    entries: list[dict[str, Any]] = field(default_factory=list)


class Spool:
    def __init__(self, directory: Path, name: str, header: dict[str, Any]):
        directory.mkdir(parents=True, exist_ok=True)
        self.path = directory / f"{name}{SUFFIX}"
        self._file = self.path.open("a", encoding="utf-8")
        self._pending: set[str] = set()
        self._write({"type": "header", **header})

    def _write(self, record: dict[str, Any]) -> None:
        # flush (not fsync): the line survives the driver's death, which is what matters here
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()

    def add(self, key: str, run_id: str | None, spec: dict[str, Any], payload: dict[str, Any],
            attempts: int) -> None:
        self._pending.add(key)
        self._write({"type": "result", "key": key, "run_id": run_id, "spec": spec,
                     "payload": payload, "attempts": attempts})

    def logged(self, key: str) -> None:
        self._pending.discard(key)
        self._write({"type": "logged", "key": key})

    def close(self) -> Path | None:
        """Delete the spool if everything in it was logged; else keep it and return its path."""
        self._file.close()
        if self._pending:
            return self.path
        self.path.unlink(missing_ok=True)
        try:
            self.path.parent.rmdir()  # only if empty
        except OSError:
            pass
        return None


def read(path: Path) -> Pending:
    header: dict[str, Any] = {}
    results: dict[str, dict[str, Any]] = {}
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn line: the driver died while writing it
            kind = record.get("type")
            if kind == "header":
                header = header or record
            elif kind == "result":
                results[record["key"]] = record
            elif kind == "logged":
                results.pop(record.get("key"), None)
    return Pending(path, header, list(results.values()))


def pending(directory: Path, tracking_uri: str, experiment: str) -> Iterator[Pending]:
    """Spools in ``directory`` written for this store and experiment, with unlogged results."""
    if not directory.is_dir():
        return
    for path in sorted(directory.glob(f"*{SUFFIX}")):
        taker = path.name[:-len(SUFFIX)].partition(".")[2]
        if taker.isdigit() and int(taker) != os.getpid() and pid_alive(int(taker)):
            continue  # another sweep on this host is replaying it right now
        try:
            spool = read(path)
        except FileNotFoundError:
            continue  # taken by another sweep meanwhile
        header = spool.header
        if (header.get("tracking_uri"), header.get("experiment")) != (tracking_uri, experiment):
            continue
        yield spool


def driver_alive(header: dict[str, Any]) -> bool:
    """Is the driver that wrote this spool still running (on this host)? Then hands off.
    Another host's spool was copied here on purpose: replay it."""
    return driver_state(header.get("driver", "")) == ALIVE


def driver_id() -> str:
    """This process as the driver of a sweep: "host:pid"."""
    return f"{socket.gethostname()}:{os.getpid()}"


def driver_state(driver: str) -> str:
    """ELSEWHERE: another host's driver (or no "host:pid" at all), not ours to judge;
    ALIVE: another process of this host that still exists; GONE: one that has exited, or
    this very process, whose earlier sweeps are over."""
    host, _, pid = str(driver).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return ELSEWHERE
    return ALIVE if int(pid) != os.getpid() and pid_alive(int(pid)) else GONE


def pid_alive(pid: int) -> bool:
    """Whether a process of this host with this PID exists (signal 0 probes, sends nothing)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def take(spool: Pending) -> Pending | None:
    """Claim a spool for replay by renaming it (atomic): None if another sweep took it.
    The taken file keeps the suffix, so a replay that dies half-way is replayed again."""
    taken = spool.path.with_name(f"{spool.path.name.split('.')[0]}.{os.getpid()}{SUFFIX}")
    try:
        os.rename(spool.path, taken)
    except FileNotFoundError:
        return None
    return Pending(taken, spool.header, spool.entries)


def discard(spool: Pending) -> None:
    spool.path.unlink(missing_ok=True)
    try:
        os.rmdir(spool.path.parent)
    except OSError:
        pass
