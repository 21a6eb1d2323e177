"""A station for tests and the fuzz harness: ``hrcd station`` started for real on
127.0.0.1 in its own process, with an httpx client that holds its token (and, with
``opcua=True``, its OPC UA server beside the HTTP one and a client of it)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "examples" / "ms372p5s_module.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Station:
    def __init__(
        self, tmp: Path, product: Path = PAPER, opcua: bool = False, extra: Sequence[str] = ()
    ) -> None:
        self.tmp, self.product, self.extra = tmp, product, tuple(extra)
        self.trust = "first-use"  # the tests' clients make a certificate per connection
        self.db, self.token_file = tmp / "s.db", tmp / "token"
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.opcua_url = f"opc.tcp://127.0.0.1:{free_port()}" if opcua else None
        self.proc: subprocess.Popen[str] | None = None
        self._ua: Any = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hrcd",
                "station",
                str(self.product),
                "--db",
                str(self.db),
                "--port",
                str(self.port),
                "--token-file",
                str(self.token_file),
                *(
                    ["--opcua", self.opcua_url, "--opcua-trust", self.trust]
                    if self.opcua_url
                    else []
                ),
                *self.extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.url + "/docs", timeout=1).status_code == 200:
                    self.token = self.token_file.read_text().strip()
                    self.http = httpx.Client(
                        base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}
                    )
                    return
            except httpx.HTTPError:
                pass
            assert self.proc.poll() is None, self.proc.communicate()
            time.sleep(0.2)
        raise AssertionError("the station did not come up")

    def ua(self) -> Any:
        """A connected OPC UA client of the station (``hrcd.station.opcua_client``), kept."""
        from hrcd.station.opcua_client import open_client

        assert self.opcua_url is not None, "a station started without --opcua"
        if self._ua is None:
            self._ua = open_client(self.opcua_url, self.token)
        return self._ua

    def kill(self, sig: int = signal.SIGKILL) -> None:
        assert self.proc is not None
        self.http.close()
        if self._ua is not None:
            try:
                self._ua.disconnect()
            except Exception:  # the server may be gone first: the client's loop still stops
                self._ua.tloop.stop()
            self._ua = None
        os.kill(self.proc.pid, sig)
        self.proc.wait(timeout=30)

    def post(self, **body: Any) -> httpx.Response:
        return self.http.post("/api/events", json=body)

    def state(self) -> dict[str, Any]:
        r = self.http.get("/api/state")
        assert r.status_code == 200, r.text
        return dict(r.json())


def served(tmp: Path, product: Path = PAPER, opcua: bool = False) -> Iterator[Station]:
    """A fixture's body: a station of ``product`` started in ``tmp``, stopped after."""
    st = Station(tmp, product, opcua)
    st.start()
    yield st
    if st.proc is not None and st.proc.poll() is None:
        st.kill(signal.SIGTERM)


def robot_sim(st: Station, *args: str, url: str | None = None) -> subprocess.Popen[str]:
    """``hrcd robot-sim`` against ``st`` (its HTTP API, or ``url``) in its own process
    (output captured)."""
    command = [sys.executable, "-m", "hrcd", "robot-sim", url or st.url, "--token-file"]
    return subprocess.Popen(
        [*command, str(st.token_file), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONFAULTHANDLER": "1"},  # a hung one's stacks on SIGABRT
    )


def chrome(profile: Path, size: str = "1280,800") -> Any:
    """A headless Chromium under Selenium and chromedriver (Debian's packages)."""
    import shutil

    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service as DriverService

    driver_path = shutil.which("chromedriver")
    assert driver_path is not None, "the station test needs chromium-driver (apt install)"
    options = Options()
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        f"--window-size={size}",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    return webdriver.Chrome(options=options, service=DriverService(driver_path))
