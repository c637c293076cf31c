"""N robots stepped together: their continuous part (measurement, estimate, reference,
control, plant) as array kernels, two calls per period, each robot's navigator on its own.

`RobotSim` stays the scalar reference: a `BatchedRobots` holds `RobotSim`s, steps their
continuous state in arrays (`sim.batch_kernels`, or compiled: `sim.batch_numba`) and
drives each one's disturbances, lasers and navigator between the two kernel calls with
the estimate of the period, exactly where `RobotSim.step` runs them. Each robot's pose
noise comes from its own generator in the order `RobotSim` draws it, so a batch
reproduces the robots' scalar runs (to the bit with the compiled kernels).

The kernels: numba's when it is importable, numpy's otherwise; `ONTIME_BATCH_BACKEND`
(`numpy` or `numba`) or the `backend` argument chooses.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim import batch_kernels
from sim.batch_kernels import COV_ROWS, LINE_ROWS, PLANT_ROWS, REF_ROWS, KernelParams
from sim.control import Line, Reference
from sim.events import NavEvent
from sim.profiles import Profile
from sim.robot import RobotSim, StepOutput
from sim.sensors import NOISE_BLOCK
from sim.types import Obstacle

BACKENDS = ("numpy", "numba")
BACKEND_ENV = "ONTIME_BATCH_BACKEND"
"""Environment variable naming the kernels to use (one of `BACKENDS`)."""
PHASES = 8
"""Columns of profile phases the arrays hold at first (widened for a longer profile)."""


@dataclass(frozen=True, slots=True)
class Kernels:
    """The two calls of a period (`sim.batch_kernels.sense` and `act`'s signatures)."""

    name: str  # one of BACKENDS
    sense: Callable[..., None]
    act: Callable[..., None]


def numba_available() -> bool:
    """Whether numba can be imported here (installed, and fit for this numpy)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def kernels(backend: str | None = None, environ: Mapping[str, str] | None = None) -> Kernels:
    """The kernels named by `backend`, else by `ONTIME_BATCH_BACKEND` in `environ`
    (`os.environ` by default), else numba's if it is importable, else numpy's."""
    env = os.environ if environ is None else environ
    name = backend or env.get(BACKEND_ENV) or ("numba" if numba_available() else "numpy")
    if name not in BACKENDS:
        raise ValueError(f"the batch backend must be one of {', '.join(BACKENDS)}, not {name!r}")
    if name == "numba":
        if not numba_available():
            raise ValueError("the numba batch backend needs numba: pip install numba")
        from sim import batch_numba

        return Kernels("numba", batch_numba.sense, batch_numba.act)
    return Kernels("numpy", batch_kernels.sense, batch_kernels.act)


def warm(backend: str | None = None) -> str:
    """Compile (or load from numba's cache) the kernels `kernels(backend)` names, before a
    control loop needs them; the name of the backend."""
    k = kernels(backend)
    if k.name == "numba":
        from sim import batch_numba

        batch_numba.warm()
    return k.name


def pack_line(
    line: Line, width: int
) -> tuple[tuple[float, ...], list[float], list[float], list[float], list[float]]:
    """`line` as the kernels read it: its `LINE_ROWS` values, and its profile's phases
    (start time [s], position [m], speed [m/s], acceleration [m/s²]) padded to `width`:
    the phase after the last one at zero acceleration (the profile holds its final
    speed), every unused one starting at +inf. Raises ValueError when `width` is too
    small (the profile has `width` phases or more)."""
    prof = line.profile
    tb, sb, vb = prof.boundaries
    n = len(prof.accels)
    if n + 1 > width:
        raise ValueError(f"a profile of {n} phases needs {n + 1} columns, not {width}")
    pad = width - n - 1
    k = line.dtheta / line.length if line.length > 0 else 0.0
    return (
        (line.ox, line.oy, line.ux, line.uy, line.theta0, k),
        [*tb, *([np.inf] * pad)],
        [*sb, *([0.0] * pad)],
        [*vb, *([0.0] * pad)],
        [*prof.accels, 0.0, *([0.0] * pad)],
    )


class BatchedRobots:
    """`RobotSim`s stepped together (`step`), their continuous state in arrays.

    While they are in the batch, each robot's true state, estimate, reference, command
    and clock are written back into it after every period, so that its queries (`pose`,
    `true_state`, `telemetry`, `tracking_error`...) and its navigator see what
    `RobotSim.step` would have left; its filters' covariances and its pose noise block
    are the batch's, written back by `release` (before a checkpoint, or before the robot
    steps on its own again). A robot must not be stepped on its own while the batch
    steps it.
    """

    def __init__(self, robots: Sequence[RobotSim], backend: str | None = None) -> None:
        if not robots:
            raise ValueError("a batch needs at least one robot")
        config = robots[0].config
        for i, r in enumerate(robots):
            if r.config != config:
                raise ValueError(
                    f"robot {i} has another SimConfig than robot 0: a batch shares one"
                )
        self.robots = list(robots)
        self.kernels = kernels(backend)
        self._kp = KernelParams.of(config)
        self._dt = config.dt_s
        n = len(robots)
        self._x_true = np.empty((PLANT_ROWS, n))
        self._x_est = np.empty((PLANT_ROWS, n))
        self._cov = np.empty((COV_ROWS, n))
        self._acc = np.empty((3, n))
        self._u = np.empty((4, n))
        self._y = np.empty((3, n))
        self._ref = np.empty((REF_ROWS, n))
        self._track_err = np.empty(n)
        self._tau = np.empty(n)
        self._noise = np.zeros((n, NOISE_BLOCK, 3))
        self._noise_i = np.full(n, NOISE_BLOCK, dtype=np.int64)
        self._drawn = [False] * n  # whether the robot's noise block is the batch's
        self._estimating = np.array([r._k > 0 for r in robots], dtype=np.bool_)
        self._line = np.empty((LINE_ROWS, n))
        self._tb = np.full((n, PHASES), np.inf)
        self._sb = np.zeros((n, PHASES))
        self._vb = np.zeros((n, PHASES))
        self._ab = np.zeros((n, PHASES))
        self._packed: list[tuple[Line | None, Profile | None]] = [(None, None)] * n
        for i, r in enumerate(robots):
            self._load(i, r)

    def _load(self, i: int, r: RobotSim) -> None:
        self._x_true[:, i] = r._plant.state
        est = r._est
        self._x_est[:, i] = est.x
        self._cov[:, i] = (est.xy.p00, est.xy.p01, est.xy.p11, est.th.p00, est.th.p01, est.th.p11)
        self._acc[:, i] = r._acc_cmd
        block, index = r._sensors.noise_block()
        if block:
            self._noise[i] = block
            self._noise_i[i] = index
            self._drawn[i] = True

    def step(
        self,
        obstacles: Sequence[Sequence[Obstacle]] | None = None,
        world_t_s: float | Sequence[float] = 0.0,
    ) -> list[StepOutput]:
        """One control period of every robot; `obstacles[i]`: the shared world's dynamic
        obstacles robot i sees (none when not given); `world_t_s` [s]: the world time at
        the end of the period, one for all or one per robot (robots whose clocks began at
        different periods). What each robot's period produced, in the order of `robots`."""
        robots = self.robots
        n = len(robots)
        wt = [float(world_t_s)] * n if isinstance(world_t_s, int | float) else list(world_t_s)
        if len(wt) != n:
            raise ValueError(f"{len(wt)} world times for {n} robots")
        taus = [0.0] * n
        spawned: list[list[Obstacle]] = [[] for _ in range(n)]
        runs = [r._nav.run for r in robots]
        for i, (r, run) in enumerate(zip(robots, runs, strict=True)):
            taus[i] = r._t - run.t0 if run else r._t
            if run is not None and run.running and run.pending:
                spawned[i] = r._spawn_due(run, taus[i], wt[i])

        self.sense()

        # the lasers and the navigators, on this period's estimates
        outs: list[StepOutput] = []
        est_cols = self._x_est.T.tolist()  # lists: the estimator's own type
        for i, (r, run) in enumerate(zip(robots, runs, strict=True)):
            r._est.x = est_cols[i]
            events: list[NavEvent] = []
            if run is not None and run.running:
                seen = obstacles[i] if obstacles is not None else ()
                events = r._navigate(run, taus[i], seen, spawned[i], wt[i])
            outs.append(StepOutput(events, spawned[i]))
            line = r._nav.line
            packed_line, packed_prof = self._packed[i]
            if line is not packed_line or line.profile is not packed_prof:
                self._pack(i, line)

        self.act(taus)
        self._write_back(taus)
        return outs

    def sense(self) -> None:
        """The first kernel call of a period: measure every robot (its noise from its own
        generator, a new block drawn where one is used up) and step the estimates. `step`
        runs it; called on its own it changes the arrays only, not the robots (a
        benchmark's use)."""
        robots = self.robots
        index = self._noise_i
        for i in np.flatnonzero(index >= NOISE_BLOCK).tolist():
            self._noise[i] = robots[i]._sensors.draw_noise_block()
            index[i] = 0
            self._drawn[i] = True
        self.kernels.sense(
            self._x_true, self._x_est, self._cov, self._acc, self._noise, index, self._estimating,
            self._y, self._kp,
        )  # fmt: skip

    def act(self, taus: Sequence[float]) -> None:
        """The second kernel call of a period: each robot's reference at its mission time
        `taus[i]` [s] on the line packed at the last `step`, its command, its plant over
        the period. `step` runs it; called on its own it changes the arrays only."""
        self._tau[:] = taus
        self.kernels.act(
            self._tau, self._line, self._tb, self._sb, self._vb, self._ab, self._x_est,
            self._x_true, self._ref, self._acc, self._u, self._track_err, self._kp,
        )  # fmt: skip

    def _pack(self, i: int, line: Line) -> None:
        width = self._tb.shape[1]
        need = len(line.profile.accels) + 1
        if need > width:
            grow = need - width
            self._tb = np.pad(self._tb, ((0, 0), (0, grow)), constant_values=np.inf)
            self._sb = np.pad(self._sb, ((0, 0), (0, grow)))
            self._vb = np.pad(self._vb, ((0, 0), (0, grow)))
            self._ab = np.pad(self._ab, ((0, 0), (0, grow)))
            width = need
        cols, tb, sb, vb, ab = pack_line(line, width)
        self._line[:, i] = cols
        self._tb[i], self._sb[i], self._vb[i], self._ab[i] = tb, sb, vb, ab
        self._packed[i] = (line, line.profile)

    def _write_back(self, taus: list[float]) -> None:
        """What `RobotSim.step` leaves in a robot after its period, from the arrays."""
        dt = self._dt
        rows = zip(
            self.robots,
            taus,
            zip(*self._x_true.tolist(), strict=True),
            zip(*self._acc.tolist(), strict=True),
            zip(*self._ref.tolist(), strict=True),
            self._track_err.tolist(),
            strict=True,
        )
        for r, tau, x, acc, ref, err in rows:
            r._plant.state = x
            r._acc_cmd = acc
            r._ref = Reference(tau, *ref)
            r._track_err = err
            r._t += dt
            r._k += 1
        self._estimating[:] = True

    def release(self) -> list[RobotSim]:
        """The robots, with everything the batch held written back into them (filters'
        covariances, noise block): each can be checkpointed, or stepped on its own from
        now on (or the batch goes on stepping them all, and releases them again later)."""
        for i, r in enumerate(self.robots):
            self._settle_filters(i)
            if self._drawn[i]:
                r._sensors.set_noise_block(self._noise[i].tolist(), int(self._noise_i[i]))
        return self.robots

    def settle(self, i: int) -> RobotSim:
        """Robot i as its checkpoint must see it, the batch going on stepping it: its
        filters' covariances and the index into its noise block written back. The block
        itself is not: a checkpoint keeps the generator's state from before the block was
        drawn (`draw_noise_block`) and draws it again on restore, and a tenth of a
        millisecond a checkpoint is saved. Only `release` makes a robot fit to step on
        its own."""
        r = self.robots[i]
        self._settle_filters(i)
        if self._drawn[i]:
            block, _ = r._sensors.noise_block()
            r._sensors.set_noise_block(block, int(self._noise_i[i]))
        return r

    def _settle_filters(self, i: int) -> None:
        est = self.robots[i]._est
        c = self._cov[:, i].tolist()
        est.xy.p00, est.xy.p01, est.xy.p11 = c[0], c[1], c[2]
        est.th.p00, est.th.p01, est.th.p11 = c[3], c[4], c[5]

    def arrays(self) -> dict[str, Any]:
        """The arrays of the continuous state, by name (read them, do not write them):
        `x_true` and `x_est` (6, N), `ref` (`REF_ROWS`, N), `track_err_m` (N,)."""
        return {
            "x_true": self._x_true,
            "x_est": self._x_est,
            "ref": self._ref,
            "track_err_m": self._track_err,
        }
