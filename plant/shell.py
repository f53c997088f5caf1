"""Any ``plant.interface.Plant`` as the `plant` service on the bus.

Publishes SensorFrame every control tick and GroundTruth (evaluation only) on its own
key; applies JointTargets, Push and Reset; publishes FallEvent once per episode.

lockstep  after SensorFrame(k) the plant waits for JointTargets(k); if none arrives
          within ``RESEND_S`` (a service still starting), SensorFrame(k) is re-sent, and
          the other services replay their outputs of tick k.
realtime  a wall-clock timer steps every ``plant.dt`` with the latest targets; a tick
          without fresh targets is a deadline miss (the plant's idle targets if none yet).
"""

from __future__ import annotations

import logging

import numpy as np

from interfaces import JointTargets, Push, Reset, keys
from plant.interface import Plant
from services.runtime import RuntimeConfig, Service

log = logging.getLogger("biped.plant")
RESEND_S = 0.5  # s without JointTargets in lockstep before the SensorFrame is re-sent


def serve_plant(plant: Plant, config: RuntimeConfig) -> None:
    """Run ``plant`` as the robot's `plant` service until stopped (module docstring)."""
    svc = Service("plant", config=config)
    robot = svc.robot
    pub_sensors, pub_truth, pub_fall = (svc.publisher(k(robot)) for k in (keys.sensors, keys.truth, keys.fall))
    svc.on(keys.reset(robot), Reset, lambda m: plant.request_reset(m.seed))
    svc.on(keys.push(robot), Push, plant.request_push)
    frame = plant.sensor_frame()

    def publish_tick() -> None:
        nonlocal frame
        frame = plant.sensor_frame()
        pub_truth.put(plant.ground_truth())
        pub_sensors.put(frame)

    def step(targets: np.ndarray) -> None:
        event = plant.advance(targets)
        if event is not None:
            log.info("fall: %s (%s)", event.reason, event.detail)
            pub_fall.put(event)
        publish_tick()

    if config.timing == "lockstep":
        progress = {"tick": -1}

        def on_targets(tick: int, msgs: dict) -> None:
            if tick == plant.tick:
                step(np.asarray(msgs["targets"].positions))

        def resend_if_stalled() -> None:
            if progress["tick"] == plant.tick:
                pub_sensors.put(frame)
            progress["tick"] = plant.tick

        svc.on_tick({"targets": (keys.joint_targets(robot), JointTargets)}, on_targets, trigger="targets")
        svc.every(RESEND_S, resend_if_stalled)
    else:
        latest: dict[str, JointTargets] = {}
        svc.on(keys.joint_targets(robot), JointTargets, lambda m: latest.__setitem__("targets", m))

        def realtime_tick() -> None:
            msg = latest.get("targets")
            if msg is None or msg.tick != plant.tick:
                svc.deadline_misses += 1
            targets = np.asarray(msg.positions) if msg is not None else plant.idle_targets()
            step(targets)

        svc.every(plant.dt, realtime_tick)
    publish_tick()
    svc.run()
