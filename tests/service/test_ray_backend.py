"""The Ray backend (`--workers-on ray`): its options checked, and `ontime serve` on a 2-node
local Ray cluster against the process pool with the same two robots, one node removed
while its robot runs.

Ray binds the machine's interface address unless confined: every run that starts Ray here
runs inside a new network namespace that has loopback alone (`unshare -rn`), so none of
its traffic can leave this machine.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from service.settings import SettingsError, build_settings
from tests.service.raycluster import OTHER_ROBOT, SCENARIO_ROBOT, SPEED, add_robots, drive
from tests.service.test_e2e import ServeProcess

ROOT = Path(__file__).resolve().parents[2]
HAS_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(
    not HAS_RAY, reason="ray is not installed (pip install 'ontime[ray]')"
)


def loopback_only() -> list[str]:
    """The command prefix that runs a command in a new network namespace with loopback up
    and nothing else, or a skip where the machine cannot make one."""
    unshare, ip = shutil.which("unshare"), shutil.which("ip") or "/usr/sbin/ip"
    probe = [unshare or "unshare", "-rn", "sh", "-c", f"{ip} link set lo up"]
    if unshare is None or subprocess.run(probe, capture_output=True).returncode != 0:
        pytest.skip("cannot make a network namespace (unshare -rn): Ray must not run unconfined")
    return [unshare, "-rn", "sh", "-c", f'{ip} link set lo up && exec "$0" "$@"']


def test_the_ray_options_are_checked() -> None:
    with pytest.raises(SettingsError, match="add --workers-on ray"):
        build_settings(ray_address="127.0.0.1:6379", environ={})
    with pytest.raises(SettingsError, match="processes or ray"):
        build_settings(workers_on="dask", environ={})
    if not HAS_RAY:
        with pytest.raises(SettingsError, match=r"pip install 'ontime\[ray\]'"):
            build_settings(workers_on="ray", environ={})
        return
    for bad in ("ray://10.0.0.1:10001", "10.0.0.1", "10.0.0.1:port", ":6379", "h:70000"):
        with pytest.raises(SettingsError, match="--ray-address"):
            build_settings(workers_on="ray", ray_address=bad, environ={})
    ok = build_settings(workers_on="ray", ray_address=" 127.0.0.1:6379 ", environ={})
    assert (ok.workers_on, ok.ray_address) == ("ray", "127.0.0.1:6379")
    with pytest.raises(SettingsError, match="add --workers-on ray"):
        build_settings(ray_node_ip="10.0.0.5", environ={})
    with pytest.raises(SettingsError, match="must be an IP address"):
        build_settings(workers_on="ray", ray_address="h:1", ray_node_ip="nope", environ={})
    with pytest.raises(SettingsError, match="give its --ray-address too"):
        build_settings(workers_on="ray", ray_node_ip="10.0.0.5", environ={})
    at = build_settings(workers_on="ray", ray_address="h:1", ray_node_ip="10.0.0.5", environ={})
    assert at.ray_node_ip == "10.0.0.5"
    assert build_settings(environ={}).workers_on == "processes"


@needs_ray
def test_serve_refuses_a_ray_address_where_no_cluster_answers(tmp_path: Path) -> None:
    from tests.service.conftest import free_port

    port = free_port()  # free: nothing listens there (and Ray's client is confined too)
    done = subprocess.run(
        [*loopback_only(), sys.executable, "-m", "cli.main", "serve",
         "--db", str(tmp_path / "o.db"), "--no-dashboard",
         "--workers-on", "ray", "--ray-address", f"127.0.0.1:{port}"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 2
    assert f"--ray-address 127.0.0.1:{port}: no Ray cluster answers there" in done.stderr
    assert "ray start --head" in done.stderr


def lateness(report: dict[str, Any], robot: str) -> float:
    value = report["missions"][robot]["lateness_s"]
    assert value is not None, report["missions"][robot]
    return float(value)


@pytest.mark.alone
@needs_ray
@pytest.mark.e2e
def test_two_nodes_match_the_pool_and_a_lost_node_costs_its_robot_a_restore(
    tmp_path: Path,
) -> None:
    # the process pool, the same two robots, no fault
    pool = ServeProcess(tmp_path / "pool.db", speed=SPEED)
    try:
        add_robots(pool, other_first=False)
        on_pool = drive(pool)
    finally:
        pool.stop()

    done = subprocess.run(
        [*loopback_only(), sys.executable, "-m", "tests.service.raycluster"],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-4000:]
    on_ray = json.loads(done.stdout)

    # one shard on each node, and the two robots on different shards
    raylets = on_ray["placement"]["raylets"]
    placed = {w["index"]: w["raylet"] for w in on_ray["placement"]["workers"]}
    assert sorted(placed.values()) == sorted(raylets.values())
    shard_of = {
        rid: next(w["index"] for w in on_ray["health_after"]["workers"] if rid in w["robots"])
        for rid in (SCENARIO_ROBOT, OTHER_ROBOT)
    }
    assert placed[shard_of[SCENARIO_ROBOT]] == raylets["head"]
    assert placed[shard_of[OTHER_ROBOT]] == raylets["second"]

    # the second node's shard came back on the head, once, and only it
    after = {w["index"]: w for w in on_ray["health_after"]["workers"]}
    assert after[shard_of[OTHER_ROBOT]]["restarts"] == 1
    assert after[shard_of[SCENARIO_ROBOT]]["restarts"] == 0
    assert on_ray["restarted_raylet"][shard_of[OTHER_ROBOT]] == raylets["head"]
    (fault,) = on_ray["faults"]
    assert fault["robot_id"] == OTHER_ROBOT and "from its checkpoint" in fault["message"]
    old_pid = on_ray["placement"]["workers"][shard_of[OTHER_ROBOT]]["pid"]
    events = on_ray["missions"][OTHER_ROBOT]["events"]
    (failed,) = [e for e in events if e["kind"] == "worker_failed"]
    assert failed["data"]["pid"] == old_pid and failed["data"]["restored_from_t_s"] > 30
    assert [e["kind"] for e in events].count("mission_completed") == 1
    assert not [
        e for e in on_ray["missions"][SCENARIO_ROBOT]["events"] if e["kind"] == "worker_failed"
    ]
    assert on_ray["serve_exit"] == 0

    # the same lateness as on the pool: scenario 4's and the restored robot's
    for rid in (SCENARIO_ROBOT, OTHER_ROBOT):
        assert on_ray["missions"][rid]["status"] == "completed"
        assert lateness(on_ray, rid) == pytest.approx(lateness(on_pool, rid), abs=0.5), rid
    assert lateness(on_pool, SCENARIO_ROBOT) > 10 and lateness(on_pool, OTHER_ROBOT) > 5
