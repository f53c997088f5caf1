"""``Recorder``: bus messages in, a Rerun recording out (entity layout: orchestrator/recording/README.md).

Feed it every message of one robot, each type in (episode, tick) order as one publisher sends it, the types
in any order (``add``); it logs each on the ``tick`` (sequence) and ``time`` (s of plant time) timelines.
The robot's boxes are drawn once both the SensorFrame (measured joint angles) and the GroundTruth (trunk
pose) of a tick are in, however far one type trails the other; a tick whose partner can no longer come (the
other type has passed it, or more than ``PENDING_MAX`` wait) is dropped and counted (``unpaired``).
Thread-safe: Zenoh callbacks call it from several threads.
"""

from __future__ import annotations

import threading

import numpy as np
import rerun as rr

from interfaces import (FallEvent, FootstepPlan, GroundTruth, LearnedOffsets, PushApplied, SafetyEvent, SensorFrame,
                        StepEvent)
from interfaces.robot import CONTROL_DT
from model.kinematics import box_model
from orchestrator.recording import scene

#: link colours (RGB): trunk, left leg, right leg
TRUNK_RGB, LEFT_RGB, RIGHT_RGB = (125, 140, 165), (214, 96, 77), (67, 147, 195)
PUSH_RGB = (230, 40, 40)
PUSH_ARROW_M_PER_NS = 0.1  # drawn length of the push arrow per N s of impulse, m
PENDING_MAX = 6000  # SensorFrames or GroundTruths (60 s of ticks) kept waiting for their partner at most


def link_colours(links: tuple[str, ...]) -> np.ndarray:
    return np.array([LEFT_RGB if n.startswith("l_") else RIGHT_RGB if n.startswith("r_") else TRUNK_RGB for n in links],
                    dtype=np.uint8)


class Recorder:
    """Logs one robot's messages to ``stream`` (a rerun.RecordingStream with its sink set)."""

    def __init__(self, stream: rr.RecordingStream, info: dict | None = None) -> None:
        self.stream = stream
        self.model = box_model()
        self._colours = link_colours(self.model.links)
        self._lock = threading.Lock()
        self._joints: dict[tuple[int, int], list[float]] = {}  # (episode, tick) -> joint angles, waiting
        self._truth: dict[tuple[int, int], GroundTruth] = {}  # (episode, tick) -> ground truth, waiting
        self._sensors_through = self._truth_through = (-1, -1)  # the last (episode, tick) of each type
        self.unpaired = 0  # SensorFrames and GroundTruths dropped without their partner (no robot frame)
        self._last_truth: GroundTruth | None = None
        self._footprints: list[np.ndarray] = []  # sole outlines where a foot touched down this episode
        self._contacts = (True, True)
        self._episode: int | None = None
        self._push_ends: int | None = None
        self.ticks = 0  # robot frames drawn
        self._static(info or {})

    def _static(self, info: dict) -> None:
        s = self.stream
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        s.log("world/floor", rr.Boxes3D(centers=[[0.0, 0.0, -0.005]], half_sizes=[[3.0, 3.0, 0.005]],
                                        colors=[(200, 200, 200)], fill_mode="solid"), static=True)
        half = self.model.half_sizes
        s.log("world/robot", rr.Boxes3D(half_sizes=half, colors=self._colours, fill_mode="solid"), static=True)
        if info:
            text = "\n".join(f"- **{k}**: {v}" for k, v in info.items())
            s.log("info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    def _at(self, tick: int, t: float) -> None:
        self.stream.set_time("tick", sequence=tick)
        self.stream.set_time("time", duration=t)

    def add(self, msg) -> None:
        """Log one message (unknown types are ignored)."""
        with self._lock:
            handler = self._HANDLERS.get(type(msg))
            if handler is not None:
                handler(self, msg)

    # --- per message type -------------------------------------------------------------------------------------
    def _sensor(self, m: SensorFrame) -> None:
        self._new_episode(m.episode, m.tick)
        self._joints[m.episode, m.tick] = m.joint_pos
        self._sensors_through = (m.episode, m.tick)
        self._draw((m.episode, m.tick))

    def _ground_truth(self, g: GroundTruth) -> None:
        self._new_episode(g.episode, g.tick)
        self._truth[g.episode, g.tick] = g
        self._truth_through = (g.episode, g.tick)
        self._last_truth = g
        s = self.stream
        self._at(g.tick, g.t)
        s.log("world/com", rr.Points3D([g.com], colors=[(20, 20, 20)], radii=0.012))
        s.log("world/com_floor", rr.Points3D([[g.com[0], g.com[1], 0.002]], colors=[(20, 20, 20)], radii=0.008))
        s.log("world/capture_point", rr.Points3D([scene.capture_point(g)], colors=[(250, 160, 0)], radii=0.012))
        hull = scene.support_polygon(g)
        if len(hull):
            s.log("world/support_polygon", rr.LineStrips3D([hull], colors=[(40, 160, 60)], radii=0.003))
        else:
            s.log("world/support_polygon", rr.Clear(recursive=False))
        landed = [side for side, on, was in zip(("left", "right"), g.contacts, self._contacts) if on and not was]
        self._contacts = tuple(g.contacts)
        for side in landed:
            self._footprints.append(scene.sole_outline(side, *scene.foot_pose(g, side)))
        if landed:
            s.log("world/footsteps/actual", rr.LineStrips3D(self._footprints, colors=[(90, 90, 90)], radii=0.002))
        s.log("plots/trunk/pitch_deg", rr.Scalars(np.rad2deg(g.trunk_rpy[1])))
        s.log("plots/trunk/roll_deg", rr.Scalars(np.rad2deg(g.trunk_rpy[0])))
        if self._push_ends is not None and g.tick >= self._push_ends:
            s.log("world/push", rr.Clear(recursive=False))
            self._push_ends = None
        self._draw((g.episode, g.tick))

    def _draw(self, key: tuple[int, int]) -> None:
        """The robot's boxes at ``key`` (episode, tick) once both of its messages are in; then drop what lost its
        partner."""
        joints, g = self._joints.get(key), self._truth.get(key)
        if joints is not None and g is not None:
            del self._joints[key], self._truth[key]
            centres, quats = self.model.pose(g.trunk_pos, g.trunk_rpy, joints)
            self._at(g.tick, g.t)
            self.stream.log("world/robot", rr.Boxes3D.from_fields(centers=centres, quaternions=quats))
            self.ticks += 1
        self._drop_unpaired()

    def _drop_unpaired(self) -> None:
        """Each type arrives in (episode, tick) order, so a waiting message whose tick the other type has passed
        will never be paired; nor will the oldest beyond ``PENDING_MAX``. Both dicts are in arrival order."""
        for pending, other in ((self._joints, self._truth_through), (self._truth, self._sensors_through)):
            while pending and ((oldest := next(iter(pending))) < other or len(pending) > PENDING_MAX):
                del pending[oldest]
                self.unpaired += 1

    def _plan(self, p: FootstepPlan) -> None:
        g = self._last_truth
        if g is None or g.episode != self._episode:
            return
        swing, xy, yaw = scene.planned_landing(p, g)
        self._at(p.tick, p.t)
        self.stream.log("world/footsteps/planned", rr.LineStrips3D([scene.sole_outline(swing, xy, yaw, 0.003)],
                                                                   colors=[(120, 60, 200)], radii=0.003))
        self.stream.log("plots/timing/time_remaining_s", rr.Scalars(p.time_remaining))

    def _step(self, e: StepEvent) -> None:
        self._at(e.tick, e.t)
        ex, ey = scene.step_error(e)
        self.stream.log("plots/step_error/sagittal_cm", rr.Scalars(100.0 * ex))
        self.stream.log("plots/step_error/lateral_cm", rr.Scalars(100.0 * ey))
        self.stream.log("events", rr.TextLog(f"step {e.step_index} ended: {e.new_support} foot down",
                                             level=rr.TextLogLevel.DEBUG))

    def _offsets(self, o: LearnedOffsets) -> None:
        self._at(o.tick, o.t)
        self.stream.log("plots/learned/d_step_x_cm", rr.Scalars(100.0 * o.d_step[0]))
        self.stream.log("plots/learned/d_step_y_cm", rr.Scalars(100.0 * o.d_step[1]))
        self.stream.log("plots/learned/d_time_ms", rr.Scalars(1000.0 * o.d_time))

    def _push(self, a: PushApplied) -> None:
        g = self._last_truth
        self._at(a.tick, a.t)
        origin = np.asarray(g.trunk_pos) if g is not None else np.array([0.0, 0.0, 0.4])
        d = np.array([a.direction[0], a.direction[1], 0.0])
        length = PUSH_ARROW_M_PER_NS * a.impulse
        self.stream.log("world/push", rr.Arrows3D(origins=[origin - length * d], vectors=[length * d],
                                                  colors=[PUSH_RGB], radii=0.008, labels=[f"{a.impulse:.2f} N·s"]))
        self.stream.log("events", rr.TextLog(f"push {a.push_id}: {a.impulse:.2f} N·s along "
                                             f"({a.direction[0]:.2f}, {a.direction[1]:.2f}) for {a.duration} s",
                                             level=rr.TextLogLevel.INFO))
        self._push_ends = a.tick + max(1, int(round(a.duration / CONTROL_DT)))

    def _fall(self, f: FallEvent) -> None:
        self._at(f.tick, f.t)
        self.stream.log("events", rr.TextLog(f"fell ({f.reason}): {f.detail}", level=rr.TextLogLevel.WARN))

    def _safety(self, e: SafetyEvent) -> None:
        self._at(e.tick, e.t)
        self.stream.log("events", rr.TextLog(f"gateway: {e.kind} {e.detail}", level=rr.TextLogLevel.WARN))

    def _new_episode(self, episode: int, tick: int) -> None:
        if episode == self._episode:
            return
        if self._episode is not None:
            self.stream.set_time("tick", sequence=tick)
            for path in ("world/footsteps/actual", "world/footsteps/planned", "world/push"):
                self.stream.log(path, rr.Clear(recursive=False))
            self.stream.log("events", rr.TextLog(f"episode {episode} starts", level=rr.TextLogLevel.INFO))
        self._episode = episode
        self._footprints = []
        self._contacts = (True, True)  # a new episode starts standing: no touchdown yet
        self._push_ends = None

    _HANDLERS = {SensorFrame: _sensor, GroundTruth: _ground_truth, FootstepPlan: _plan, StepEvent: _step,
                 LearnedOffsets: _offsets, PushApplied: _push, FallEvent: _fall, SafetyEvent: _safety}
