"""Child processes for tests and benchmarks: free ports, environments, start and stop, a live ``uvicorn`` server."""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free when asked (nothing listens there once this returns)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_env(**settings) -> dict:
    """This process's environment without its ``ROADAHEAD_*`` variables, and ``settings`` by field name
    (``chunk_wait_s=120``) as ``ROADAHEAD_<NAME>``: a child configured only by what it is given."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")}
    env.update({f"ROADAHEAD_{k.upper()}": str(v) for k, v in settings.items()})
    return env


def service_env(**settings) -> dict:
    """:func:`child_env` for a service child (API or worker) of the tests: their batches' fixed dates allowed
    (``TEST_MAX_BATCH_AGE_DAYS`` unless given), output unbuffered so that its log is current."""
    from tests.factories.service import TEST_MAX_BATCH_AGE_DAYS

    settings.setdefault("max_batch_age_days", TEST_MAX_BATCH_AGE_DAYS)
    return dict(child_env(**settings), PYTHONUNBUFFERED="1")


def child_pids(pid: int) -> list[int]:
    """The process ids of ``pid``'s live children (``/proc``; Linux)."""
    out = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as fh:
                    if int(fh.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(name))
            except (OSError, IndexError, ValueError):
                pass
    return out


def stop_process(process: subprocess.Popen, timeout_s: float = 15.0) -> None:
    """SIGTERM (uvicorn shuts down and runs the lifespan's cleanup), then SIGKILL if it hangs ``timeout_s``."""
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(5)


def answers_200(url: str, timeout_s: float = 2.0) -> bool:
    """One ``GET url``: True if it answered 200 within ``timeout_s``, False on any other answer or none."""
    import httpx

    try:
        return httpx.get(url, timeout=timeout_s).status_code == 200
    except httpx.HTTPError:
        return False


def wait_until_answering(url: str, process: subprocess.Popen, timeout_s: float, *, poll_s: float = 0.1,
                         request_timeout_s: float = 2.0) -> bool:
    """Poll ``GET url`` until it answers 200 (True), or ``process`` exits or ``timeout_s`` pass (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        if answers_200(url, request_timeout_s):
            return True
        time.sleep(poll_s)
    return False


@dataclass
class LiveServer:
    url: str
    admin_token: str
    database_url: str
    log_path: Path
    process: subprocess.Popen = field(repr=False)

    def log_tail(self, n: int = 40) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def stop(self, timeout: float = 20.0) -> None:
        stop_process(self.process, timeout)


def start_live_server(directory: Path, *, admin_token: str | None = None, ready_timeout: float = 60.0,
                      **env_overrides) -> LiveServer:
    """A fresh migrated SQLite database and ``uvicorn app.main:create_app --factory`` serving it.

    ``env_overrides``: settings by field name (``chunk_wait_s=120``) set as
    ``ROADAHEAD_<NAME>`` in the child's environment.
    """
    from tests.factories.service import TEST_MAX_BATCH_AGE_DAYS, fresh_sqlite_url

    directory.mkdir(parents=True, exist_ok=True)
    admin_token = admin_token or secrets.token_hex(16)
    db_url = fresh_sqlite_url(directory)
    values = dict(database_url=db_url, admin_token=admin_token, chunk_wait_s=2.0, sweep_interval_s=0.5,
                  worker_threads=2, max_batch_age_days=TEST_MAX_BATCH_AGE_DAYS)
    values.update(env_overrides)
    env = child_env(**values)
    log_path = directory / "server.log"
    last_error = ""
    for _attempt in range(3):  # the port is free when picked; another process could take it first
        port = free_port()
        with open(log_path, "ab") as log:
            proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory", "--host", "127.0.0.1",
                 "--port", str(port), "--log-level", "warning", "--no-access-log"],
                cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        server = LiveServer(f"http://127.0.0.1:{port}", admin_token, db_url, log_path, proc)
        if wait_until_answering(server.url + "/readyz", proc, ready_timeout):
            return server
        last_error = server.log_tail()
        server.stop()
    raise RuntimeError(f"the live server did not become ready:\n{last_error}")


class Stack:
    """Subprocesses in their own process groups; all of them go in ``close()``."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: list[str], env: dict) -> subprocess.Popen:
        log = open(self.logdir / f"{name}.log", "wb")
        p = subprocess.Popen(argv, cwd=str(ROOT), env=env, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str, tail: int = 4000) -> str:
        try:
            return (self.logdir / f"{name}.log").read_text(errors="replace")[-tail:]
        except OSError:
            return ""

    def api(self, env: dict) -> str:
        port = free_port()
        self.start("api", [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory",
                           "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"], env)
        base = f"http://127.0.0.1:{port}"
        self._wait(lambda: answers_200(base + "/readyz"), "api", 40.0)
        return base

    def worker(self, name: str, env: dict, queue: str) -> subprocess.Popen:
        p = self.start(name, [sys.executable, "-m", "celery", "-A", "app.worker.celery_app:celery", "worker",
                              "--loglevel=info", "--concurrency=1", "-Q", queue, "-n", f"{name}@%h",
                              "--without-mingle", "--without-gossip", "--without-heartbeat"], env)
        return p

    def wait_worker_ready(self, name: str, timeout_s: float = 40.0) -> None:
        self._wait(lambda: " ready." in self.log(name, 100000), name, timeout_s)

    def _wait(self, cond, name: str, timeout_s: float) -> None:
        import pytest

        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.procs[name].poll() is not None:
                pytest.fail(f"{name} exited with {self.procs[name].returncode}:\n{self.log(name)}")
            if cond():
                return
            time.sleep(0.1)
        pytest.fail(f"{name} not ready within {timeout_s:g} s:\n{self.log(name)}")

    def kill(self, name: str) -> None:
        p = self.procs[name]
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait(10)

    def close(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        t_end = time.monotonic() + 15
        for p in self.procs.values():
            try:
                p.wait(max(0.1, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in self.procs.values():  # the process group too: no orphaned pool children
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            if p.poll() is None:
                p.wait(10)
