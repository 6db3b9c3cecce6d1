"""The forked synthesis child: bounded in time, dies with its parent, holds no inherited socket, one BLAS thread.

The child's work is replaced by a slow stand-in (it writes what it sees to a file and sleeps), so that
what is tested is the fork and its setup (``estimator.observer._child_setup``), not SB10AD's speed.
No durations are asserted: each wait polls for an outcome, with a generous bound so a failure ends.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from estimator import observer

ROOT = Path(__file__).resolve().parents[2]
#: Upper bound of every poll [s]; only reached when the behaviour is wrong (or the machine is stalled).
POLL_LIMIT_S = 60.0


def _slow_child(report: Path):
    """A stand-in for ``_hinfsyn_child``: reports its pid and BLAS thread counts, then sleeps."""
    def child(_p, _nmeas, _ncon):
        from threadpoolctl import threadpool_info

        threads = [lib["num_threads"] for lib in threadpool_info() if lib.get("internal_api") == "openblas"]
        tmp = report.with_suffix(".tmp")
        tmp.write_text(json.dumps({"pid": os.getpid(), "blas_threads": threads}))
        tmp.rename(report)
        time.sleep(120)
        return ("error", "stand-in")
    return child


def _wait_for(predicate, what: str):
    deadline = time.monotonic() + POLL_LIMIT_S
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting: {what}")
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (a dead orphan may wait for a reaper that never comes)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _kill(pid: int) -> None:
    try:
        os.kill(pid, 9)
    except ProcessLookupError:
        pass


@pytest.fixture
def slow_synthesis(tmp_path, monkeypatch):
    """Run ``_hinfsyn_bounded`` in a thread with the stand-in child; yields the child's report once it is up."""
    report = tmp_path / "child.json"
    monkeypatch.setattr(observer, "_hinfsyn_child", _slow_child(report))
    outcome = {}

    def run():
        try:
            observer._hinfsyn_bounded(None, 3, 4, timeout_s=POLL_LIMIT_S * 2)
        except observer.SynthesisError as exc:
            outcome["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    started = {}

    def start():
        thread.start()
        _wait_for(report.exists, "the synthesis child to start")
        started.update(json.loads(report.read_text()))
        return started

    yield start
    if started:
        _kill(started["pid"])
    thread.join(POLL_LIMIT_S)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")
def test_child_dies_with_its_killed_parent(tmp_path):
    report = tmp_path / "child.json"
    helper = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(ROOT)!r})
        from pathlib import Path
        from estimator import observer
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_synthesis_child import _slow_child
        observer._hinfsyn_child = _slow_child(Path({str(report)!r}))
        observer._hinfsyn_bounded(None, 3, 4, timeout_s=600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", helper])
    child_pid = None
    try:
        _wait_for(lambda: report.exists() or parent.poll() is not None, "the helper's synthesis child")
        assert parent.poll() is None, "the helper ended before its child started"
        child_pid = json.loads(report.read_text())["pid"]
        assert _alive(child_pid)
        parent.kill()  # SIGKILL: the parent's finally (which kills the child) never runs
        parent.wait()
        _wait_for(lambda: not _alive(child_pid), "the orphaned child to die")
    finally:
        parent.kill()
        parent.wait()
        if child_pid is not None:
            _kill(child_pid)


def test_child_does_not_hold_the_parents_listening_socket(slow_synthesis):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    port = listener.getsockname()[1]
    child = slow_synthesis()  # forked while the socket listens
    listener.close()
    assert _alive(child["pid"])
    again = socket.socket()
    try:
        again.bind(("127.0.0.1", port))  # EADDRINUSE if the child still held the listening socket
        again.listen()
    finally:
        again.close()


def test_child_runs_one_blas_thread_per_library(slow_synthesis):
    child = slow_synthesis()
    assert child["blas_threads"] and set(child["blas_threads"]) == {1}


def test_timeout_is_a_synthesis_timeout(tmp_path, monkeypatch):
    """Past its bound the synthesis raises SynthesisTimeout, a SynthesisError a caller may retry."""
    monkeypatch.setattr(observer, "_hinfsyn_child", _slow_child(tmp_path / "child.json"))
    with pytest.raises(observer.SynthesisTimeout, match="did not finish within 0 s"):
        observer._hinfsyn_bounded(None, 3, 4, timeout_s=0.0)
    assert issubclass(observer.SynthesisTimeout, observer.SynthesisError)
