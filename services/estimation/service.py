"""The `estimation` service: SensorFrame -> StateEstimate every tick, StepEvent at each exchange.

Uses only SensorFrame (never GroundTruth). Latched: WalkCommand (its step size
is the commanded S~ reported in StepEvent). A new SensorFrame episode, or ticks
starting again (a restarted plant), resets the estimator. See README.md for keys and parameters.
"""

from __future__ import annotations

import numpy as np

from interfaces import SensorFrame, StateEstimate, StepEvent, WalkCommand, keys
from services.estimation.estimator import Estimator, EstimatorParams
from interfaces.robot import CONTROL_DT
from services.runtime import RuntimeConfig, Service
from services.runtime.command import startup_command
from services.runtime.params import digest, section_from_env



class EstimationNode:
    """Messages in, messages out around the Estimator core (no I/O)."""

    def __init__(self, params: EstimatorParams = EstimatorParams()) -> None:
        self.est = Estimator(params)
        self.episode = -1
        self.last_tick = -1
        self.step_command = [0.0, 0.0, 0.0]  # S~ valid during the current step

    def tick(self, f: SensorFrame, command: WalkCommand) -> tuple[StateEstimate, StepEvent | None]:
        if f.episode != self.episode or f.tick < self.last_tick:  # a Reset, or a restarted plant (ticks from 0)
            self.episode = f.episode
            self.est.reset()
        self.last_tick = f.tick
        e = self.est.update(np.asarray(f.joint_pos), np.asarray(f.imu_quat), np.asarray(f.imu_gyro),
                            np.asarray(f.imu_acc), CONTROL_DT, self.step_command)
        state = StateEstimate(
            tick=f.tick, t=f.t, pitch=e.pitch, roll=e.roll, pitch_rate=e.pitch_rate, roll_rate=e.roll_rate,
            support=e.support, com=e.com.tolist(), com_vel=e.com_vel.tolist(), swing_foot=e.swing_foot.tolist(),
            time_in_step=e.time_in_step, step_index=e.step_index, episode=f.episode)
        s, step = e.step, None
        if s is not None:
            step = StepEvent(
                tick=f.tick, t=f.t, step_index=s.step_index, new_support=s.new_support, theta_pitch_e=s.theta_pitch_e,
                theta_roll_e=s.theta_roll_e, theta_rate_pitch_e=s.theta_rate_pitch_e,
                theta_rate_roll_e=s.theta_rate_roll_e, step_size=s.step_size.tolist(), duration=s.duration,
                commanded=np.asarray(s.commanded, dtype=float).tolist(), com=s.com.tolist(), com_vel=s.com_vel.tolist(), episode=f.episode)
        if s is not None or e.step_index == 0:
            self.step_command = list(command.step_size)  # latched for the step that starts now
        return state, step


def serve(config: RuntimeConfig) -> None:
    params = section_from_env("estimator", EstimatorParams)
    node = EstimationNode(params)
    svc = Service("estimation", config=config)
    svc.info["params"] = digest(params)
    robot = svc.robot
    pub_state, pub_step = svc.publisher(keys.state(robot)), svc.publisher(keys.step(robot))
    latched = {"command": startup_command()}
    svc.on_command(lambda m: latched.__setitem__("command", m))

    def handle(tick: int, msgs: dict) -> None:
        state, step = node.tick(msgs["sensors"], latched["command"])
        pub_state.put(state)
        if step is not None:
            pub_step.put(step)

    svc.on_tick({"sensors": (keys.sensors(robot), SensorFrame)}, handle, trigger="sensors")
    svc.run()
