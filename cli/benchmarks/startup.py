"""How long `ontime serve` takes to come up on a large history: from the process's start to
the first answered GET /healthz and to the first `ready` of GET /readyz, on a copy of the
same database, for this checkout and for another (`--before`), started in turns.

This checkout's first start on a history written before the obstacle model was kept
migrates it and learns it once; the starts after it read what was learned. Each start of a
checkout before that learns the whole history again.

    python -m cli.benchmarks.startup --db fab.db --before ../ontime-main [--starts 2]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import stop_server

ROBOTS, DAYS = 10, 30.0  # the history `ontime bench --only startup` builds (about 1 min)
UP_WITHIN_S = 1800.0  # [s] a start on a month of history took 103-250 s before


def time_to_up(db: Path, tree: Path, poll_s: float = 0.05) -> dict[str, float]:
    """[s] from the start of `ontime serve --db db` of the checkout `tree` to its first
    answered /healthz and its first ready /readyz; then it is stopped (SIGTERM)."""
    from cli.benchmarks.service import SERVE, _free_port

    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    keep = ["--history-days", "45", "--history-full-hours", "12", "--history-detail-days", "45"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", *SERVE, "--port", str(port), "--db", str(db), "--no-dashboard",
         "--log-level", "warning", *keep],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
    )  # fmt: skip
    out: dict[str, float] = {}
    try:
        with httpx.Client(base_url=base, timeout=5) as http:
            while "ready_s" not in out:
                if proc.poll() is not None:
                    raise RuntimeError(f"ontime serve of {tree} exited during the benchmark")
                if time.perf_counter() - t0 > UP_WITHIN_S:
                    raise RuntimeError(f"ontime serve did not come up within {UP_WITHIN_S:g} s")
                try:
                    if "healthz_s" not in out and http.get("/healthz").status_code == 200:
                        out["healthz_s"] = round(time.perf_counter() - t0, 2)
                    if "healthz_s" in out and http.get("/readyz").status_code == 200:
                        out["ready_s"] = round(time.perf_counter() - t0, 2)
                except httpx.HTTPError:
                    pass
                time.sleep(poll_s)
    finally:
        stop_server(proc, 120.0)
    return out


def bench_startup(
    db: Path | None = None,
    before: Path | None = None,
    starts: int = 2,
    robots: int = ROBOTS,
    days: float = DAYS,
) -> dict[str, Any]:
    """Each checkout started `starts` times on its own copy of `db` (built when None:
    `robots` x `days`), the two in turns; this checkout alone when `before` is None."""
    here = Path(__file__).resolve().parents[2]
    trees = {"after": here} if before is None else {"before": before, "after": here}
    with tempfile.TemporaryDirectory(dir=None if db is None else db.parent) as tmp:
        if db is None:
            from cli.benchmarks.history_scale import build

            db = Path(tmp) / "fab.db"
            build(db, robots, days)
        copies = {}
        for name in trees:
            copies[name] = Path(tmp) / f"{name}.db"
            shutil.copyfile(db, copies[name])
        runs: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
        for _ in range(starts):
            for name, tree in trees.items():
                runs[name].append(time_to_up(copies[name], tree))
        with sqlite3.connect(copies["after"]) as conn:
            completed = conn.execute("SELECT COUNT(*) FROM missions WHERE status = 'completed'")
            stored = conn.execute("SELECT missions FROM model_state").fetchone()
            out = {
                "db_bytes": db.stat().st_size,
                "completed_missions": completed.fetchone()[0],
                "model_missions_stored": None if stored is None else stored[0],
                "starts": runs,
            }
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--db", type=Path, help="the history (copied for each checkout)")
    p.add_argument("--before", type=Path, help="the checkout to compare with")
    p.add_argument("--starts", type=int, default=2, help="starts of each checkout, in turns")
    args = p.parse_args()
    print(json.dumps(bench_startup(args.db, args.before, args.starts), indent=1))


if __name__ == "__main__":
    main()
