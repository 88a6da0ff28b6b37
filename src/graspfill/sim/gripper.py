"""`SimGripper`: the simulated 2F-85 behind the `Gripper` protocol, on the robot's stepper and clock."""

from __future__ import annotations

import numpy as np

from graspfill.errors import InputError
from graspfill.interfaces import GripperState
from graspfill.sim.arm import GRIPPER_FORCE_RANGE, GRIPPER_SPEED_RANGE, GRIPPER_STROKE
from graspfill.sim.stepper import SimStepper
from graspfill.sim.trajectory import CONTROL_DT


class SimGripper:
    """The simulated 2F-85 (the `Gripper` protocol), sharing the robot's stepper and clock."""

    def __init__(self, stepper: SimStepper) -> None:
        self.stepper = stepper
        self.max_width: float = stepper.arm.max_width
        self.default_force = 100.0
        self.default_speed = GRIPPER_SPEED_RANGE[1]
        self._object_detected = False

    def width(self) -> float:
        """Opening between the pads, metres, measured from the finger joints."""
        return GRIPPER_STROKE - self.stepper.closing()

    def state(self) -> GripperState:
        moving = abs(self.stepper.closing_speed()) > 1e-3
        return GripperState(width=self.width(), object_detected=self._object_detected, moving=moving)

    def _speed(self, speed: float | None) -> float:
        v = self.default_speed if speed is None else float(speed)
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"gripper speed must be positive m/s, got {speed}")
        return float(np.clip(v, *GRIPPER_SPEED_RANGE))

    def _set_force(self, force: float | None) -> None:
        f = self.default_force if force is None else float(force)
        if not np.isfinite(f) or f <= 0:
            raise InputError(f"gripper force must be positive newtons, got {force}")
        f = float(np.clip(f, *GRIPPER_FORCE_RANGE))
        self.stepper.model.actuator_forcerange[self.stepper.act_grip] = [-f, f]

    def _run(self, target_closing: float, timeout: float = 2.0) -> None:
        st = self.stepper
        st.grip_target = target_closing
        still = 0
        for _ in range(int(timeout / CONTROL_DT)):
            st.tick()
            reached_cmd = abs(st.grip_ctrl - st.grip_target) < 1e-9
            if reached_cmd and abs(st.closing_speed()) < 2e-3:
                still += 1
                if still >= 3:
                    return
            else:
                still = 0

    def open(self, width: float | None = None, speed: float | None = None) -> float:
        self.start_open(width, speed)
        return self.wait()

    def start_open(self, width: float | None = None, speed: float | None = None) -> None:
        """Command the opening and return at once: the fingers move while the arm does (each control tick steps
        both); `wait` then finishes it."""
        w = self.max_width if width is None else float(width)
        if not np.isfinite(w) or w < 0 or w > self.max_width + 1e-9:
            raise InputError(f"gripper width must be in [0, {self.max_width}] m, got {width}")
        self.stepper.grip_speed = self._speed(speed)
        self.stepper.model.actuator_forcerange[self.stepper.act_grip] = [-GRIPPER_FORCE_RANGE[1],
                                                                          GRIPPER_FORCE_RANGE[1]]  # fmt: skip
        # Open from where the fingers are, as a Robotiq does: after a close on a cartridge the command sits at
        # "fully closed", and ramping back from there would hold the squeeze for most of the opening time.
        self.stepper.grip_ctrl = min(self.stepper.grip_ctrl, self.stepper.closing())
        self.stepper.grip_target = GRIPPER_STROKE - w
        self._object_detected = False

    def wait(self) -> float:
        """Until the fingers stop at the last command; returns the width reached."""
        self._run(self.stepper.grip_target)
        return self.width()

    def close(self, force: float | None = None, speed: float | None = None) -> float:
        self.stepper.grip_speed = self._speed(speed)
        self._set_force(force)
        self._run(GRIPPER_STROKE)
        w = self.width()
        self._object_detected = w > 0.001  # stopped before the pads met: something is between them
        return w
