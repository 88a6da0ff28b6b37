"""Speed profiles for a real arm: conservative unless asked otherwise.

A scenario's limits are what the simulated cell runs at (0.8 m/s, 3.5 m/s^2 in the shipped ones). On a real
cell the first runs go slowly: `commissioning` scales every speed and acceleration to 10 % of the scenario's and
is the default; `scenario` runs at the scenario's own limits and has to be asked for by name.
"""

from __future__ import annotations

import enum

from graspfill.config import MotionLimits


class SpeedProfile(enum.StrEnum):
    COMMISSIONING = "commissioning"
    SCENARIO = "scenario"


PROFILE_FRACTION = {SpeedProfile.COMMISSIONING: 0.10, SpeedProfile.SCENARIO: 1.0}


def profile_limits(scenario: MotionLimits, profile: SpeedProfile | str = SpeedProfile.COMMISSIONING) -> MotionLimits:
    """The limits a real arm runs at under `profile`: every speed and acceleration of `scenario` scaled."""
    k = PROFILE_FRACTION[SpeedProfile(profile)]
    return MotionLimits(
        max_tcp_speed=scenario.max_tcp_speed * k,
        max_tcp_acceleration=scenario.max_tcp_acceleration * k,
        max_joint_speed=scenario.max_joint_speed * k,
        max_joint_acceleration=scenario.max_joint_acceleration * k,
        approach_speed=scenario.approach_speed * k,
    )
