"""The station over HTTPS: a certificate made on first start (or given), robot-sim pinning
it, plain HTTP refused off loopback unless asked for."""

from __future__ import annotations

import signal
import ssl
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from helpers.command import hrcd
from helpers.stations import free_port

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def _serve(tmp: Path, *extra: str) -> tuple[subprocess.Popen[str], int]:
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hrcd",
            "station",
            str(PAPER),
            "--db",
            str(tmp / "s.db"),
            "--port",
            str(port),
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, port


def _up(proc: subprocess.Popen[str], url: str, verify: object) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            if httpx.get(url + "/docs", timeout=1, verify=verify).status_code == 200:  # type: ignore[arg-type]
                return
        except (httpx.HTTPError, OSError, ssl.SSLError):
            time.sleep(0.2)
    raise AssertionError("the station did not come up")


@pytest.mark.slow
def test_https_with_the_station_s_own_certificate(tmp_path: Path) -> None:
    proc, port = _serve(tmp_path, "--tls")
    url = f"https://127.0.0.1:{port}"
    cert, key = tmp_path / "s.db.https.pem", tmp_path / "s.db.https.key"
    try:
        deadline = time.monotonic() + 60
        while not cert.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        _up(proc, url, ssl.create_default_context(cafile=str(cert)))
        assert key.stat().st_mode & 0o077 == 0  # the key is the owner's only
        with pytest.raises(httpx.HTTPError):  # plain HTTP gets nothing from the TLS port
            httpx.get(f"http://127.0.0.1:{port}/docs", timeout=5)
        token = ["--token-file", str(tmp_path / "s.db.token")]
        r = hrcd("robot-sim", url, *token, "--human-sim")  # the system's CAs: refused
        assert r.returncode == 2 and "--cafile" in r.stderr and r.stderr.count("\n") == 1
        r = hrcd("robot-sim", url, *token, "--human-sim", "--cafile", str(cert))
        assert r.returncode == 0 and "finished at step" in r.stdout, r.stderr
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    # a restart serves the same certificate
    before = cert.read_bytes()
    proc, port = _serve(tmp_path, "--tls")
    try:
        _up(proc, f"https://127.0.0.1:{port}", ssl.create_default_context(cafile=str(cert)))
        assert cert.read_bytes() == before
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)


def test_plain_http_off_loopback_is_refused_unless_asked_for(tmp_path: Path) -> None:
    r = hrcd("station", str(PAPER), "--db", str(tmp_path / "s.db"), "--host", "0.0.0.0")
    assert r.returncode == 2 and "--insecure-http" in r.stderr and r.stderr.count("\n") == 1
    r = hrcd("station", str(PAPER), "--db", str(tmp_path / "s.db"), "--tls-cert", "x.pem")
    assert r.returncode == 2 and "go together" in r.stderr
    r = hrcd("station", str(PAPER), "--db", str(tmp_path / "s.db"), "--tls", "--insecure-http")
    assert r.returncode == 2
    assert list(tmp_path.iterdir()) == []  # nothing written
