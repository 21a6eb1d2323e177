"""A real two-node Ray cluster on 127.0.0.1 for the tests (``ray start --head`` and a
second ``ray start --address``, each in a session of its own so that a test can kill it)."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from helpers.stations import free_port

RAY = Path(sys.executable).parent / "ray"
NODE_ENV = {
    # Ray starts workers at nice 15: beside the other xdist worker's training the trials
    # would get almost no CPU (hrcd's own local Ray starts them at 0)
    "RAY_worker_niceness": "0",
    # a dead node is noticed in about 2 s, not 30
    "RAY_health_check_initial_delay_ms": "0",
    "RAY_health_check_period_ms": "500",
    "RAY_health_check_timeout_ms": "500",
    "RAY_health_check_failure_threshold": "3",
}


@dataclass
class Cluster:
    address: str
    head: subprocess.Popen[bytes]
    worker: subprocess.Popen[bytes]
    logs: Path


def start_node(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``ray start ... --block`` in a session of its own (the node's processes with it)."""
    proc = subprocess.Popen(
        [
            str(RAY),
            "start",
            "--block",
            "--node-ip-address=127.0.0.1",
            "--disable-usage-stats",
            *args,
        ],
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
        env={**os.environ, **NODE_ENV},
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while b"Ray runtime started" not in log.read_bytes():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.2)
    return proc


def kill(proc: subprocess.Popen[bytes], sig: int = signal.SIGKILL) -> None:
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@contextmanager
def two_node_cluster(logs: Path) -> Iterator[Cluster]:
    """A head node and a worker node, one CPU each, killed on the way out."""
    # Ray ≥ 2.52 starts a node only with a token (its default is token authentication): the
    # cluster's own, in a file every node and every driver started here reads
    token = logs / "auth_token"
    token.write_text(secrets.token_hex(32))
    with pytest.MonkeyPatch.context() as env:
        env.setenv("RAY_AUTH_TOKEN_PATH", str(token))
        port = free_port()
        head = start_node(
            [
                "--head",
                f"--port={port}",
                f"--ray-client-server-port={free_port()}",
                "--num-cpus=1",
                "--include-dashboard=false",
            ],
            logs / "head.log",
        )
        address = f"127.0.0.1:{port}"
        try:
            worker = start_node([f"--address={address}", "--num-cpus=1"], logs / "worker.log")
        except BaseException:
            kill(head)
            raise
        try:
            yield Cluster(address, head, worker, logs)
        finally:
            kill(worker)
            kill(head)
