"""The paper's mission and its four scenarios (section 5)."""

from __future__ import annotations

import itertools
import math

from sim.types import Disturbance, MissionSpec, Pose, Waypoint

ROUTE = ((0.0, 0.0), (50.0, 50.0), (90.0, 0.0), (150.0, 1.0))
"""P_i -> P_1 -> P_2 -> P_t [m]."""
LEG_DURATION_S = 60.0
PAPER_T_MIN_S = (58.2, 53.0, 49.8)
"""The paper's t_min column; reproduced with v_rec = 1.30 m/s (see `paper_t_min_limits`)."""
PAPER_FINAL_DELAY_S = {1: 0.0, 2: 0.0, 3: 7.8, 4: 19.8}
PAPER_WAIT_S = {2: 10.0, 3: 25.0, 4: 50.0}
"""How long the robot waits for the second obstacle in each scenario."""

# Where the obstacles step in: ahead of the robot's front, on its path [m].
AHEAD_M = 3.0
OBSTACLE_SIZE_M = 0.8  # width and depth: a person with a cart
# The second obstacle stays this much longer than the robot waits (the paper's 10, 25 and
# 50 s): the 3.75 s the robot needs to stop in front of it after it appears, less the
# 0.5 s the lasers must see the way clear before it goes on (`NavParams.clear_s`).
STOP_ALLOWANCE_S = 3.25
BYPASSED_LIFETIME_S = 60.0  # the first and third obstacles leave after a minute
# Each obstacle steps in at its time or, if the robot is late, once it has come this far onto
# the leg where the paper has it, whichever is later. On its own the robot is well past that
# point at each obstacle's time (at 30, 85 and 140 s: 35.4, 97.1 and 137.0 m along the route
# in scenario 3, the latest): the paper's results are unchanged. In a shared world a robot
# held up by others meets each obstacle on its leg, not (say) the last leg's obstacle, meant
# to be bypassed, in the narrow aisle of the second, where it can only be waited for.
ONTO_LEG_M = 0.5


def leg_start_m(leg: int) -> float:
    """[m] how far along the paper route its leg `leg` (0 to 2) starts."""
    return sum((math.dist(a, b) for a, b in itertools.pairwise(ROUTE[: leg + 1])), 0.0)


def paper_mission(scenario: int, policy: str = "asap") -> MissionSpec:
    """The global mission of the paper with the obstacles of `scenario` (1 to 4)."""
    if scenario not in (1, 2, 3, 4):
        raise ValueError(f"the paper has scenarios 1 to 4, not {scenario!r}")
    waypoints = tuple(Waypoint(x, y, 0.0, LEG_DURATION_S) for x, y in ROUTE[1:])

    def obstacle(at_s: float, lifetime_s: float, leg: int) -> Disturbance:
        return Disturbance(
            at_s=at_s,
            width_m=OBSTACLE_SIZE_M,
            depth_m=OBSTACLE_SIZE_M,
            lifetime_s=lifetime_s,
            ahead_m=AHEAD_M,
            at_m=round(leg_start_m(leg) + ONTO_LEG_M, 3),
        )

    disturbances: tuple[Disturbance, ...] = ()
    if scenario >= 2:
        wait = PAPER_WAIT_S[scenario]
        disturbances = (
            obstacle(30.0, BYPASSED_LIFETIME_S, leg=0),
            obstacle(85.0, wait + STOP_ALLOWANCE_S, leg=1),
        )
        if scenario in (2, 3):
            disturbances += (obstacle(140.0, BYPASSED_LIFETIME_S, leg=2),)
    return MissionSpec(
        start=Pose(*ROUTE[0], 0.0),
        waypoints=waypoints,
        policy="deadline" if policy == "deadline" else "asap",
        disturbances=disturbances,
    )
