"""Messages of the estimation service: the robot's state from its own sensors only.

"Support frame": origin at the support foot's sole centre on the floor, x along
the foot's heading, y left, z up. Angles follow interfaces.robot (pitch + = lean
forward, roll + = lean left).
"""

from __future__ import annotations

from typing import Literal

from interfaces.base import Angle, Count, Duration, Message, Rate, bounded, vector

Relative3 = vector(3, -10.0, 10.0, "m, in the support frame")
Velocity3 = vector(3, -50.0, 50.0, "m/s")

Side = Literal["left", "right"]


class StateEstimate(Message, kw_only=True):
    """Estimation -> analytic, learning. Published every tick.

    pitch, roll            trunk attitude, rad
    pitch_rate, roll_rate  trunk angular rates, rad/s
    support                current support foot
    com                    CoM position in the support frame, m
    com_vel                CoM velocity in the support frame, m/s
    swing_foot             swing foot sole centre in the support frame, m
    time_in_step           time since the last support exchange, s
    step_index             number of support exchanges in this episode
    episode                the SensorFrame episode this estimate belongs to
    """

    pitch: Angle
    roll: Angle
    pitch_rate: Rate
    roll_rate: Rate
    support: Side
    com: Relative3
    com_vel: Velocity3
    swing_foot: Relative3
    time_in_step: Duration
    step_index: Count
    episode: Count = 0


class StepEvent(Message, kw_only=True):
    """Estimation -> learning, orchestrator. Published once at each support exchange (step end).

    step_index          index of the step that just ended (0 = first step of the episode)
    new_support         the foot that became the support foot
    theta_pitch_e       trunk pitch at step end theta_E, rad
    theta_roll_e        trunk roll at step end, rad
    theta_rate_pitch_e  trunk pitch rate at step end, rad/s
    theta_rate_roll_e   trunk roll rate at step end, rad/s
    step_size           measured S_E: new support foot relative to the old one (x, y m; yaw rad),
                        in the old support frame
    duration            duration of the step that ended, s
    commanded           commanded step size S~ during that step (x, y m; yaw rad)
    com                 CoM relative to the new support foot at the exchange, m
    com_vel             CoM velocity at the exchange, m/s
    episode             SensorFrame episode
    """

    step_index: Count
    new_support: Side
    theta_pitch_e: Angle
    theta_roll_e: Angle
    theta_rate_pitch_e: Rate
    theta_rate_roll_e: Rate
    step_size: vector(3, -2.0, 2.0, "m, m, rad")
    duration: bounded(0.0, 60.0, "s")
    commanded: vector(3, -1.0, 1.0, "m, m, rad")
    com: Relative3
    com_vel: Velocity3
    episode: Count = 0
