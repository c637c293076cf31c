"""`ontime serve` as a process: a bad --db, stop signals, and no worker outliving the server."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.conftest import free_port

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[2]
# [s] the bound on a worker outliving its API process (2 s), plus slack for a
# loaded machine: the workers exit within milliseconds, the reaper may take a moment
WORKER_EXIT_BOUND_S = 2.0 + 3.0
START_BOUND_S = 60.0  # [s] only stops a broken test from hanging

# Linux capabilities: without these two, root is bound by permission bits like anyone.
PR_CAPBSET_DROP = 24
CAP_DAC_OVERRIDE = 1
CAP_DAC_READ_SEARCH = 2


def serve_command(port: int, db: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "cli.main",
        "serve",
        "--port",
        str(port),
        "--db",
        str(db),
        "--no-dashboard",
        "--workers",
        "2",
        "--log-level",
        "warning",
    ]


HAVE_PROC = Path("/proc/self/stat").exists()


def _stat(pid: int | str) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name: state, ppid, pgrp, session..."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def running(pid: int) -> bool:
    """Whether `pid` is a live process (a zombie waiting for its reaper is not)."""
    if HAVE_PROC:
        fields = _stat(pid)
        return fields is not None and fields[0] != "Z"
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def in_session(sid: int) -> list[int]:
    """The live processes of session `sid` (where /proc tells): the server's workers, and
    any helper process it started (a restarted worker, multiprocessing's fork server)."""
    if not HAVE_PROC:
        return []
    found = []
    for entry in Path("/proc").iterdir():
        fields = _stat(entry.name) if entry.name.isdigit() else None
        if fields is not None and fields[0] != "Z" and int(fields[3]) == sid:
            found.append(int(entry.name))
    return found


def left_running(pids: list[int], sid: int, bound_s: float) -> list[int]:
    """The processes among `pids` and in session `sid` still running after `bound_s` (or
    none, as soon as all are gone)."""
    deadline = time.monotonic() + bound_s
    while True:
        alive = sorted({p for p in pids if running(p)} | set(in_session(sid)))
        if not alive or time.monotonic() >= deadline:
            return alive
        time.sleep(0.05)  # polling other processes' exit: there is no clock to drive


def kill_quietly(pids: list[int]) -> None:
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


class Served:
    """`ontime serve` in its own session (its process group is its own to signal)."""

    def __init__(self, db: Path) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc = subprocess.Popen(
            serve_command(self.port, db),
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        deadline = time.monotonic() + START_BOUND_S
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"ontime serve exited: {self.output()}")
            try:
                health = httpx.get(self.base + "/healthz", timeout=1)
                if health.status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("ontime serve did not come up")
            time.sleep(0.05)  # waiting for a process to bind: there is no clock to drive
        self.worker_pids: list[int] = [w["pid"] for w in health.json()["workers"]]

    def session(self) -> list[int]:
        return in_session(self.proc.pid)

    def left_running(self) -> list[int]:
        return left_running(self.worker_pids, self.proc.pid, WORKER_EXIT_BOUND_S)

    def wait(self) -> int:
        return self.proc.wait(60)

    def output(self) -> str:
        assert self.proc.stdout is not None
        return self.proc.stdout.read()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        kill_quietly(sorted({p for p in self.worker_pids if running(p)} | set(self.session())))
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    srv = Served(tmp_path / "ontime.db")
    yield srv
    srv.close()


# --- a bad --db -------------------------------------------------------------------------


def bound_by_permissions() -> None:
    """As root, a read-only file is still writable: drop the capabilities that override
    permission bits, so that the server meets the file as any other user would."""
    if os.geteuid() != 0:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")


def garbage_file(tmp_path: Path) -> Path:
    db = tmp_path / "notes.db"
    db.write_text("not a database, and it must stay as it is\n" * 10)
    return db


def missing_directory(tmp_path: Path) -> Path:
    return tmp_path / "no" / "such" / "dir" / "ontime.db"


def read_only_file(tmp_path: Path) -> Path:
    db = tmp_path / "ontime.db"
    with contextlib.closing(sqlite3.connect(db)) as conn:
        conn.execute("CREATE TABLE kept (x)")
        conn.commit()
    db.chmod(0o444)
    return db


def read_only_directory(tmp_path: Path) -> Path:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    return folder / "ontime.db"


@pytest.mark.parametrize(
    ("make_db", "says"),
    [
        (garbage_file, "is not an SQLite database"),
        (missing_directory, "does not exist"),
        (read_only_file, "is read-only"),
        (read_only_directory, "is read-only"),
    ],
    ids=["garbage-file", "missing-directory", "read-only-file", "read-only-directory"],
)
def test_a_bad_db_is_refused_in_one_sentence(
    tmp_path: Path, make_db: Callable[[Path], Path], says: str
) -> None:
    if os.geteuid() == 0 and not sys.platform.startswith("linux"):
        pytest.skip("permission bits cannot be made to bind root here")
    db = make_db(tmp_path)
    before = db.read_bytes() if db.exists() else None
    done = subprocess.run(
        serve_command(free_port(), db),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=bound_by_permissions,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr  # one sentence, no traceback
    (line,) = lines
    assert line.startswith(f"ontime serve: --db {db}") and says in line
    assert line.endswith("or choose another --db."), line  # and what to do
    assert (db.read_bytes() if db.exists() else None) == before  # nothing was touched


# --- stopping -------------------------------------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_signal_exits_0_and_leaves_no_worker(served: Served, sig: signal.Signals) -> None:
    served.proc.send_signal(sig)
    status = served.wait()
    output = served.output()
    assert status == 0, output
    assert "Traceback" not in output
    assert served.left_running() == []


def test_a_sigterm_to_the_whole_process_group_restarts_no_worker(served: Served) -> None:
    # systemd (KillMode=control-group) and `kill -- -PGID` signal every process at once:
    # the workers die of the signal before the API stops them, and that is no crash
    os.killpg(served.proc.pid, signal.SIGTERM)
    status = served.wait()
    output = served.output()
    assert status == 0, output
    assert "restarted" not in output and "died" not in output, output
    assert served.left_running() == []


def test_kill_9_of_the_api_process_leaves_no_worker(served: Served) -> None:
    http = httpx.Client(base_url=served.base, timeout=30)
    with http:
        assert http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": -8}}).status_code == 201
        body = {"robot_id": "r1", "waypoints": [{"x": 10, "y": -8, "theta": 0, "duration_s": 60}]}
        assert http.post("/missions", json=body).status_code == 201
    served.proc.kill()
    served.wait()
    assert served.left_running() == []


HOST = """
import asyncio, sys
from service.clock import WorldClock
from service.workers.pool import WorkerPool
from service.workers.process import WorkerConfig
from tests.service.fakesim import stuck_sim

def make_config(index):
    return WorkerConfig(index=index, map_name=sys.argv[1], clock=WorldClock.start(1.0),
                        telemetry_hz=10.0, history_hz=2.0, checkpoint_s=1.0,
                        margin_thresholds=(0.0,))

class Sink:
    def on_records(self, worker, records): pass
    def on_worker_restarted(self, restart): pass

pool = WorkerPool(1, make_config, asyncio.new_event_loop(), stuck_sim)
pool.start(Sink())
sys.stdin.read()  # until killed
"""


def test_a_busy_worker_exits_when_its_api_process_is_killed(tmp_path: Path) -> None:
    # A worker in the middle of a long turn reads none of its pipes; it must still notice
    # at once that the process it works for is gone.
    marker = tmp_path / "stuck.pid"
    host = subprocess.Popen(
        [sys.executable, "-c", HOST, str(marker)],
        cwd=REPO,
        stdin=subprocess.PIPE,
        start_new_session=True,
    )
    worker_pid: int | None = None
    try:
        deadline = time.monotonic() + START_BOUND_S
        while not (marker.exists() and marker.read_text()):
            assert host.poll() is None and time.monotonic() < deadline, "no worker got stuck"
            time.sleep(0.05)  # waiting for another process: there is no clock to drive
        worker_pid = int(marker.read_text())
        assert running(worker_pid)
        host.kill()
        host.wait(10)
        assert left_running([worker_pid], host.pid, WORKER_EXIT_BOUND_S) == []
    finally:
        if host.poll() is None:
            host.kill()
            host.wait(10)
        if host.stdin is not None:
            host.stdin.close()
        kill_quietly(([worker_pid] if worker_pid is not None else []) + in_session(host.pid))
