"""Parameters of the simulated plant (``SimConfig``): physics, servo model, sensor noise, fall detection."""

from __future__ import annotations

import math
from typing import Annotated

import msgspec

from interfaces.params import Fraction, NonNegative, Params, Positive
from interfaces.robot import CONTROL_DT


class SimConfig(Params):
    """Simulation parameters (SI units); see plant/sim/biped_sim.py's docstring."""

    physics_dt: Positive = 0.001
    control_dt: Positive = CONTROL_DT
    friction: NonNegative = 1.0
    kp: Positive = 80.0
    kd: NonNegative = 1.5
    torque_limit: Positive = 8.4
    joint_damping: NonNegative = 0.5
    latency_ticks: Annotated[int, msgspec.Meta(ge=0, le=50)] = 1
    backlash: NonNegative = 0.0
    torque_noise: NonNegative = 0.05
    joint_pos_noise: NonNegative = 0.001
    joint_vel_noise: NonNegative = 0.02
    gyro_noise: NonNegative = 0.01
    acc_noise: NonNegative = 0.05
    orientation_noise: NonNegative = 0.005
    fall_tilt: Positive = math.radians(45.0)
    fall_height_fraction: Fraction = 0.6
    max_speed: Positive = 100.0
    #: a plant unlike the model the controllers were tuned on: mass added to the trunk (kg; a payload, a battery)
    #: and its centre of mass moved forward (m, trunk frame x), both applied at construction
    trunk_mass_offset: Annotated[float, msgspec.Meta(ge=-2.0, le=5.0)] = 0.0
    trunk_com_offset: Annotated[float, msgspec.Meta(ge=-0.1, le=0.1)] = 0.0
    #: the largest push the plant applies, N s (a larger one is refused: ``push_limit``)
    max_push_impulse: Annotated[float, msgspec.Meta(gt=0.0, le=100.0)] = 20.0
