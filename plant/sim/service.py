"""The `plant` service for simulation: BipedSim as a ``plant.interface.Plant`` on the bus.

``SimPlant`` turns BipedSim into messages (no I/O of its own); ``plant.shell.serve_plant``
does the bus and the timing (lockstep or real time).

Parameters (environment): BIPED_SEED (seed of episode 0, default 0),
the ``sim`` section of BIPED_PARAMS (SimConfig, e.g. '{"sim": {"latency_ticks": 2}}';
services/runtime/params.py).
"""

from __future__ import annotations

import logging
import os

import numpy as np

from interfaces import FallEvent, GroundTruth, Push, PushApplied, SensorFrame
from plant.sim.biped_sim import BipedSim, standing_pose
from plant.sim.config import SimConfig
from plant.shell import serve_plant
from services.runtime import RuntimeConfig
from services.runtime.params import digest, section_from_env

log = logging.getLogger("biped.plant")
PUSH_HORIZON = 6000  # ticks (60 s): a push scheduled further ahead is refused (``tick_ahead``)
MAX_QUEUED_PUSHES = 16  # pushes waiting for their tick; one more is refused (``push_queue_full``)

class SimPlant:
    """BipedSim as a Plant (plant/interface.py): the bus messages of the simulation, no I/O of its own."""

    def __init__(self, config: SimConfig, seed: int) -> None:
        self.config = config
        self.sim = self._fresh_sim(seed)
        self.dt = config.control_dt
        self.episode = 0
        self.tick = 0
        self.fell = False
        self._pending_reset: int | None = None
        self._pending_pushes: list[Push] = []
        self._applied: list[PushApplied] = []
        self.late_pushes = 0  # pushes that arrived after their tick (they start at once)

    def _fresh_sim(self, seed: int) -> BipedSim:
        """A new DART world per episode (~10 ms): the simplest guarantee that nothing of the previous
        episode (collision-detector caches, constraint state) survives, so every episode is
        bit-identical for its seed whatever ran before (tests/test_stack_integration.py)."""
        sim = BipedSim(self.config)
        sim.reset(seed)
        return sim

    @property
    def t(self) -> float:
        return self.tick * self.dt

    def request_reset(self, seed: int) -> None:
        self._pending_reset = seed

    def request_push(self, push: Push) -> str | None:
        """Queue a push; it starts on the first step at or after ``push.tick`` (a late one at once, logged).
        Refused (the reason returned): above ``max_push_impulse``, more than PUSH_HORIZON ticks ahead, or
        MAX_QUEUED_PUSHES already waiting."""
        if push.impulse > self.config.max_push_impulse:
            return "push_limit"
        if push.tick > self.tick + PUSH_HORIZON:
            return "tick_ahead"
        if len(self._pending_pushes) >= MAX_QUEUED_PUSHES:
            return "push_queue_full"
        if push.tick < self.tick:
            self.late_pushes += 1
            log.warning("push %d for tick %d arrived at tick %d: applied late (%d so far)", push.push_id, push.tick,
                        self.tick, self.late_pushes)
        self._pending_pushes.append(push)
        return None

    def take_applied(self) -> list[PushApplied]:
        applied, self._applied = self._applied, []
        return applied

    def advance(self, targets: np.ndarray) -> FallEvent | None:
        """Step one control tick with ``targets``; apply a queued push/reset; return a new fall."""
        due = [p for p in self._pending_pushes if p.tick <= self.tick]
        for p in due:
            self._pending_pushes.remove(p)
            d = np.array([p.direction[0], p.direction[1], 0.0])
            d /= np.linalg.norm(d)  # not zero: the Push message forbids it
            self.sim.push(d * (p.impulse / p.duration), p.duration)
            self._applied.append(PushApplied(tick=self.tick, t=self.t, push_id=p.push_id, impulse=p.impulse,
                                             direction=d[:2].tolist(), duration=p.duration, episode=self.episode))
        self.sim.step(targets)
        self.tick += 1
        event = None
        if not self.fell:
            fall = self.sim.fall()
            if fall is not None:
                self.fell = True
                self.sim.lie_still()
                tilt = float(np.hypot(*self.sim.ground_truth().trunk_rpy[:2]))
                event = FallEvent(tick=self.tick, t=self.t, reason=fall.reason, detail=fall.detail,
                                  tilt=tilt, episode=self.episode)
        if self._pending_reset is not None:
            self.sim = self._fresh_sim(self._pending_reset)
            self._pending_reset = None
            self.episode += 1
            self.fell = False
            self._pending_pushes.clear()
        return event

    def idle_targets(self) -> np.ndarray:
        return standing_pose()

    def sensor_frame(self) -> SensorFrame:
        r = self.sim.sense()
        return SensorFrame(tick=self.tick, t=self.t, episode=self.episode, joint_pos=r.joint_pos.tolist(),
                           joint_vel=r.joint_vel.tolist(), imu_quat=r.imu_quat.tolist(),
                           imu_gyro=r.imu_gyro.tolist(), imu_acc=r.imu_acc.tolist())

    def ground_truth(self) -> GroundTruth:
        g = self.sim.ground_truth()
        return GroundTruth(tick=self.tick, t=self.t, com=g.com.tolist(), com_vel=g.com_vel.tolist(),
                           trunk_pos=g.trunk_pos.tolist(), trunk_rpy=g.trunk_rpy.tolist(),
                           left_foot=g.left_foot[:3].tolist(), right_foot=g.right_foot[:3].tolist(),
                           left_yaw=float(g.left_foot[3]), right_yaw=float(g.right_foot[3]),
                           sole_heights=g.sole_height.tolist(),
                           contacts=[g.left_contact, g.right_contact], episode=self.episode)


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("sim", SimConfig)
    serve_plant(SimPlant(params, int(os.environ.get("BIPED_SEED", "0"))), config, kind="sim", params=digest(params))
