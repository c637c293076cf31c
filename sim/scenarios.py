"""The paper's mission and its four scenarios (section 5)."""

from __future__ import annotations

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
# Each obstacle steps in at its time or, if the robot is late, once it has come to the place
# where the paper's robot meets it, whichever is later: a robot held up by others (in a
# shared world) meets each obstacle where the paper has it, not (say) the last leg's
# obstacle, meant to be bypassed, in the narrow aisle, nor the second leg's at the aisle's
# mouth, where the robot waiting for it would close the crossing there. The places: where
# the robot is on its own at each obstacle's time (a solo `simulate` of the scenario with
# the obstacles timed only: 35.37 m at 30 s and 97.10 m at 85 s in every scenario, 154.23 m
# at 140 s in scenario 2 and 137.03 m in scenario 3), less `PLACE_MARGIN_M`, so that on its
# own the robot still meets each at its time and the paper's results are unchanged.
PLACE_MARGIN_M = 0.3
PAPER_PLACE_M = {2: (35.37, 97.10, 154.23), 3: (35.37, 97.10, 137.03), 4: (35.37, 97.10)}
"""[m] along the route: where the robot of each scenario is at each obstacle's time."""


def paper_mission(scenario: int, policy: str = "asap") -> MissionSpec:
    """The global mission of the paper with the obstacles of `scenario` (1 to 4)."""
    if scenario not in (1, 2, 3, 4):
        raise ValueError(f"the paper has scenarios 1 to 4, not {scenario!r}")
    waypoints = tuple(Waypoint(x, y, 0.0, LEG_DURATION_S) for x, y in ROUTE[1:])

    def obstacle(at_s: float, lifetime_s: float, k: int) -> Disturbance:
        return Disturbance(
            at_s=at_s,
            width_m=OBSTACLE_SIZE_M,
            depth_m=OBSTACLE_SIZE_M,
            lifetime_s=lifetime_s,
            ahead_m=AHEAD_M,
            at_m=round(PAPER_PLACE_M[scenario][k] - PLACE_MARGIN_M, 3),
        )

    disturbances: tuple[Disturbance, ...] = ()
    if scenario >= 2:
        wait = PAPER_WAIT_S[scenario]
        disturbances = (
            obstacle(30.0, BYPASSED_LIFETIME_S, 0),
            obstacle(85.0, wait + STOP_ALLOWANCE_S, 1),
        )
        if scenario in (2, 3):
            disturbances += (obstacle(140.0, BYPASSED_LIFETIME_S, 2),)
    return MissionSpec(
        start=Pose(*ROUTE[0], 0.0),
        waypoints=waypoints,
        policy="deadline" if policy == "deadline" else "asap",
        disturbances=disturbances,
    )
