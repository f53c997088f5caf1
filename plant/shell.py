"""Any ``plant.interface.Plant`` as the `plant` service on the bus.

Publishes SensorFrame every control tick and GroundTruth (evaluation only) on its own
key; applies JointTargets, Push and Reset; publishes FallEvent once per episode and a
PushApplied for every push it applied. JointTargets outside the URDF limits are rejected
(``joint_limit``, see ``targets_problem``); a Push the plant refuses is rejected with the
plant's reason (``Plant.request_push``).

lockstep  after SensorFrame(k) the plant waits for JointTargets(k); if none arrives
          within ``RESEND_S`` (a service still starting), SensorFrame(k) is re-sent, and
          the other services replay their outputs of tick k.
realtime  a wall-clock timer steps every ``plant.dt`` with the latest targets; a tick
          without fresh targets is a deadline miss: the plant plays the latest targets'
          preview for it (``targets_at``; counted in ``info["previewed_ticks"]``), or holds
          them if they have none (the plant's idle targets if none yet).
"""

from __future__ import annotations

import logging

import numpy as np

from interfaces import PreviewedTargets, Push, Reset, keys
from model.robot import joint_limits
from plant.interface import Plant
from services.runtime import RuntimeConfig, Service

log = logging.getLogger("biped.plant")
RESEND_S = 0.5  # s without JointTargets in lockstep before the SensorFrame is re-sent
LIMIT_TOLERANCE = 1e-6  # rad beyond a URDF limit still accepted (float rounding of a clipped target)


def targets_problem(msg: PreviewedTargets) -> str | None:
    """``joint_limit`` if a target (or a preview's) lies outside its joint's URDF range, else None."""
    lim = joint_limits()
    q = np.asarray([msg.positions, *msg.preview])
    if np.any(q < lim["lower"] - LIMIT_TOLERANCE) or np.any(q > lim["upper"] + LIMIT_TOLERANCE):
        return "joint_limit"
    return None


def targets_at(msg: PreviewedTargets, tick: int) -> np.ndarray:
    """The joint targets (rad) ``msg`` gives for ``tick`` >= ``msg.tick``: its positions at its own tick, then
    its preview, linearly interpolated between the rows (``preview_every`` ticks apart), and its last row
    after the preview ends."""
    rows = np.asarray([msg.positions, *msg.preview])
    ahead = (tick - msg.tick) / msg.preview_every
    i = min(int(ahead), len(rows) - 1)
    if i == len(rows) - 1:
        return rows[i]
    u = ahead - i
    return (1.0 - u) * rows[i] + u * rows[i + 1]


def serve_plant(plant: Plant, config: RuntimeConfig, kind: str, params: str | None = None) -> None:
    """Run ``plant`` as the robot's `plant` service until stopped (module docstring); ``kind`` names it in
    health (``info["plant"]``), ``params`` is the digest of its parameters (``info["params"]``)."""
    svc = Service("plant", config=config)
    robot = svc.robot
    pub_sensors, pub_truth, pub_fall, pub_applied = (svc.publisher(k(robot)) for k in (
        keys.sensors, keys.truth, keys.fall, keys.push_applied))
    def on_reset(reset: Reset) -> None:
        log.info("reset requested (seed %d): episode %d ends", reset.seed, plant.episode)
        plant.request_reset(reset.seed)

    svc.on(keys.reset(robot), Reset, on_reset)

    def on_push(push: Push) -> None:
        reason = plant.request_push(push)
        if reason is not None:
            svc.reject(keys.push(robot), reason, f"push {push.push_id} ({push.impulse} N s at tick {push.tick})")

    svc.on(keys.push(robot), Push, on_push)
    svc.info.update(plant=kind, state="upright", episode=str(plant.episode), timing=config.timing)
    if params is not None:
        svc.info["params"] = params
    frame = plant.sensor_frame()

    def publish_tick() -> None:
        nonlocal frame
        frame = plant.sensor_frame()
        pub_truth.put(plant.ground_truth())
        pub_sensors.put(frame)

    def step(targets: np.ndarray) -> None:
        episode = plant.episode
        event = plant.advance(targets)
        svc.mark_tick(plant.tick, plant.t)
        if plant.episode != episode:
            svc.info.update(state="upright", episode=str(plant.episode))
            log.info("episode %d starts at tick %d", plant.episode, plant.tick)
        for applied in plant.take_applied():
            log.info("push %d applied at tick %d: %.2f N s along (%.2f, %.2f) for %.2f s", applied.push_id,
                     applied.tick, applied.impulse, *applied.direction, applied.duration)
            pub_applied.put(applied)
        if event is not None:
            log.info("fall at tick %d: %s (%s)", event.tick, event.reason, event.detail)
            svc.info["state"] = "fallen"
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

        svc.on_tick({"targets": (keys.joint_targets(robot), PreviewedTargets)}, on_targets, trigger="targets",
                    checks={"targets": targets_problem})
        svc.every(RESEND_S, resend_if_stalled)
    else:
        latest: dict[str, PreviewedTargets] = {}
        def realtime_problem(msg: PreviewedTargets) -> str | None:
            return "tick_ahead" if msg.tick > plant.tick else targets_problem(msg)

        svc.on(keys.joint_targets(robot), PreviewedTargets, lambda m: latest.__setitem__("targets", m),
               check=realtime_problem)

        previewed = {"ticks": 0}

        def realtime_tick() -> None:
            msg = latest.get("targets")
            if msg is None or msg.tick != plant.tick:
                svc.deadline_misses += 1
                if msg is not None and msg.preview:
                    previewed["ticks"] += 1
                    svc.info["previewed_ticks"] = str(previewed["ticks"])
            step(targets_at(msg, plant.tick) if msg is not None else plant.idle_targets())

        svc.every(plant.dt, realtime_tick)
    publish_tick()
    svc.run()
