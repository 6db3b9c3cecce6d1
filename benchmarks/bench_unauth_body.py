#!/usr/bin/env python
"""Unauthenticated large bodies against a live server: time to the refusal, server memory, /healthz latency.

Issue 9 (8): a 60 MiB body without a token was read and parsed whole before its 401 (7.3 s); two at
once froze ``/healthz`` for 5 s and took the server from 381 to 929 MiB. Run from a checkout's root::

    .venv/bin/python benchmarks/bench_unauth_body.py                   # two 60 MiB posts at once
    .venv/bin/python benchmarks/bench_unauth_body.py --mib 60 --clients 2 --path /v1/vehicle-models

The server is ``uvicorn app.main:create_app --factory`` in a child process (fresh migrated SQLite in
a temporary directory, the embedded worker). Each client is a raw socket that sends the headers
(``Content-Length`` declared, no ``Authorization``) and then the body in 1 MiB pieces, and stops
sending as soon as the answer's status line arrives: the time to refusal is from the first byte sent
to that line, with the bytes it had sent by then. Memory: the server's VmRSS before, and its VmHWM
(peak resident set, ``/proc/<pid>/status``) after. Meanwhile one more client polls ``/healthz``
every 50 ms; its slowest answer is reported. Timings depend on the machine's load: say so with them.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import select
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

PIECE_BYTES = 1024 * 1024


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def proc_status_kib(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def body_of(n_bytes: int) -> bytes:
    """A JSON document of about ``n_bytes``: a vehicle model whose damper grid is one huge array."""
    head, tail = b'{"name": "big", "axles": {"front": {"damper": {"velocity_mps": [', b"0.1]}}}}"
    n = max(0, (n_bytes - len(head) - len(tail)) // 4)
    return head + b"0.1," * n + tail


def post_unauthenticated(port: int, path: str, body: bytes, out: dict) -> None:
    sock = socket.create_connection(("127.0.0.1", port))
    sock.sendall(f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 f"Content-Length: {len(body)}\r\n\r\n".encode())
    t0, sent, answer = time.perf_counter(), 0, b""
    try:
        while b"\r\n" not in answer:
            readable, writable, _ = select.select([sock], [sock] if sent < len(body) else [], [], 120)
            if readable:
                chunk = sock.recv(65536)
                if not chunk:
                    break
                answer += chunk
            elif writable:
                sent += sock.send(body[sent:sent + PIECE_BYTES])
            elif not readable:
                break
    except (BrokenPipeError, ConnectionResetError):
        pass
    out.update(seconds=time.perf_counter() - t0, sent_bytes=sent, status_line=answer.split(b"\r\n")[0].decode())
    sock.close()


def poll_health(url: str, stop: threading.Event, out: dict) -> None:
    worst = 0.0
    with httpx.Client(timeout=60) as http:
        while not stop.is_set():
            t0 = time.perf_counter()
            http.get(url + "/healthz")
            worst = max(worst, time.perf_counter() - t0)
            stop.wait(0.05)
    out["healthz_worst_s"] = worst


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mib", type=float, default=60.0, help="body size [MiB]")
    ap.add_argument("--clients", type=int, default=2, help="bodies posted at once")
    ap.add_argument("--path", default="/v1/vehicle-models")
    ap.add_argument("--json", help="write the figures here too")
    args = ap.parse_args()
    root = Path.cwd()
    sys.path.insert(0, str(root))
    from app import migrate

    with tempfile.TemporaryDirectory() as tmp:
        db_url = f"sqlite:///{tmp}/roadahead.db"
        migrate.upgrade(db_url)
        port = free_port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")}
        env.update(ROADAHEAD_DATABASE_URL=db_url, ROADAHEAD_ADMIN_TOKEN=secrets.token_hex(16), PYTHONPATH=str(root))
        server = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory", "--host",
                                   "127.0.0.1", "--port", str(port), "--log-level", "warning", "--no-access-log"],
                                  cwd=root, env=env)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                        break
                except httpx.TransportError:
                    time.sleep(0.2)
            body = body_of(int(args.mib * 1024 * 1024))
            rss_before_kib = proc_status_kib(server.pid, "VmRSS")
            results = [{} for _ in range(args.clients)]
            health: dict = {}
            stop = threading.Event()
            poller = threading.Thread(target=poll_health, args=(url, stop, health))
            poller.start()
            clients = [threading.Thread(target=post_unauthenticated, args=(port, args.path, body, r))
                       for r in results]
            for c in clients:
                c.start()
            for c in clients:
                c.join()
            time.sleep(0.5)  # the slowest /healthz poll after the posts
            stop.set()
            poller.join()
            peak_kib = proc_status_kib(server.pid, "VmHWM")
        finally:
            server.terminate()
            server.wait(30)
    figures = {"body_mib": args.mib, "clients": args.clients, "path": args.path,
               "rss_before_mib": round(rss_before_kib / 1024, 1), "rss_peak_mib": round(peak_kib / 1024, 1),
               "rss_increase_mib": round((peak_kib - rss_before_kib) / 1024, 1),
               "refusals": [{"status": r.get("status_line"), "seconds": round(r.get("seconds", float("nan")), 3),
                             "sent_mib": round(r.get("sent_bytes", 0) / 2**20, 1)} for r in results],
               "healthz_worst_s": round(health.get("healthz_worst_s", float("nan")), 3)}
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
