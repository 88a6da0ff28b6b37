"""The simulated 2F-85's fingers as the URCap socket shows them: the registers `UrcapServer` serves, driven by
the MuJoCo gripper of the cell (`SimArmController`'s physics), so `RobotiqGripper` runs against real fingers
that stop on a real cartridge.

Register semantics follow `robotiq_model` (the 2F-85 manual): POS between the finger stops that activation
finds (`open_stop`, `closed_stop`), SPE and FOR mapped onto 20-150 mm/s and 20-235 N, a request shows in PRE
and OBJ one gripper cycle (`latency_s`) after it is sent, OBJ 0 while moving, 3 at the requested position,
2 stopped by an object while closing (1 while opening). A rising edge of ACT activates (STA 1 for
`activation_s` while the fingers open, then STA 3); a GTO before activation is fault 7. A move ends as the
simulated gripper's own does: the command has ramped to its target and the fingers have stood still for three
control ticks. Times are world time (the physics clock).
"""

from __future__ import annotations

from graspfill.hardware.robotiq import FORCE_RANGE, SPEED_RANGE, STA_ACTIVATING, STA_ACTIVE, STA_RESET
from graspfill.hardware.urcap import REGISTER_MAX
from graspfill.hil.robotiq_model import OBJ_AT_POSITION, OBJ_CONTACT_CLOSING, OBJ_MOVING
from graspfill.hil.sim_rtde import SimArmController
from graspfill.sim.arm import GRIPPER_FORCE_RANGE, GRIPPER_STROKE

OBJ_CONTACT_OPENING = 1
AT_POSITION_TOLERANCE = 0.0015
"""m of finger closing: a move that stopped this close to its target reached it (no object in between)."""


def _from_register(value: int, lo: float, hi: float) -> float:
    return lo + (hi - lo) * min(max(value, 0), 255) / 255


class SimFingers:
    """The registers of the cell's gripper; `get` and `set` are what the URCap server calls (thread-safe: they
    take the arm controller's lock, and let the world catch up first)."""

    def __init__(
        self,
        arm: SimArmController,
        *,
        open_stop: int = 3,
        closed_stop: int = 228,
        activation_s: float = 1.5,
        latency_s: float = 0.01,
    ) -> None:
        self.arm, self.stepper = arm, arm.stepper
        self.open_stop, self.closed_stop = open_stop, closed_stop
        self.activation_s, self.latency_s = activation_s, latency_s
        self.regs = {name: 0 for name in REGISTER_MAX}
        self.regs["OBJ"] = OBJ_AT_POSITION
        self.sets: list[dict[str, int]] = []
        """Every SET that reached the fingers, in order."""
        self._activated_at: float | None = None
        self._request: tuple[float, int] | None = None  # (world time it takes effect, target register)
        self._moving = False
        self._closing = True
        self._still = 0
        arm.on_tick.append(self._after_tick)

    # ----- registers <-> fingers -----
    def _closing_for(self, register: int) -> float:
        span = self.closed_stop - self.open_stop
        frac = (min(max(register, self.open_stop), self.closed_stop) - self.open_stop) / span
        return frac * GRIPPER_STROKE

    def position(self) -> int:
        frac = min(max(self.stepper.closing() / GRIPPER_STROKE, 0.0), 1.0)
        return round(self.open_stop + frac * (self.closed_stop - self.open_stop))

    # ----- what the socket sees -----
    def get(self, name: str) -> int:
        self.arm.advance()
        with self.arm.lock:
            return self.position() if name == "POS" else self.regs[name]

    def set(self, values: dict[str, int]) -> None:
        self.arm.advance()
        with self.arm.lock:
            self.sets.append(dict(values))
            now = self.stepper.time
            if "ACT" in values:
                if values["ACT"] == 1 and self.regs["ACT"] == 0:  # rising edge: activate (the fingers open)
                    self.regs["STA"], self.regs["FLT"], self._activated_at = STA_ACTIVATING, 0, now
                    self._request = None
                    self._command(0, self.regs["SPE"], FORCE_RANGE[1])
                elif values["ACT"] == 0:
                    self.regs["STA"], self.regs["FLT"], self._activated_at = STA_RESET, 0, None
            for name, value in values.items():
                if name != "POS":  # the request shows in PRE once the gripper takes it
                    self.regs[name] = value
            if values.get("GTO") == 1 and "POS" in values:
                if self.regs["STA"] != STA_ACTIVE:
                    self.regs["FLT"] = 5 if self.regs["STA"] == STA_ACTIVATING else 7
                elif self.regs["FLT"] == 0:
                    self._request = (now + self.latency_s, values["POS"])

    # ----- time -----
    def _command(self, register: int, spe: int, force: float) -> None:
        st = self.stepper
        target = self._closing_for(register)
        self._closing = target > st.closing()
        st.grip_speed = _from_register(spe, *SPEED_RANGE)
        # Opening runs at full force, as the simulated gripper's own opening does; closing at the FOR request.
        f = float(min(max(force, GRIPPER_FORCE_RANGE[0]), GRIPPER_FORCE_RANGE[1])) if self._closing else 235.0
        st.model.actuator_forcerange[st.act_grip] = [-f, f]
        if not self._closing:  # open from where the fingers are (see SimGripper.start_open)
            st.grip_ctrl = min(st.grip_ctrl, st.closing())
        st.grip_target = target
        self._moving, self._still = True, 0

    def _after_tick(self) -> None:
        st = self.stepper
        now = st.time
        if self._activated_at is not None and now - self._activated_at >= self.activation_s:
            self.regs["STA"], self._activated_at = STA_ACTIVE, None
        if self._request is not None and now >= self._request[0]:
            _, target = self._request
            self._request = None
            self.regs["PRE"], self.regs["OBJ"] = target, OBJ_MOVING
            self._command(target, self.regs["SPE"], _from_register(self.regs["FOR"], *FORCE_RANGE))
        if not self._moving:
            return
        reached_cmd = abs(st.grip_ctrl - st.grip_target) < 1e-9
        self._still = self._still + 1 if reached_cmd and abs(st.closing_speed()) < 2e-3 else 0
        if self._still >= 3:
            self._moving = False
            if self._activated_at is not None:
                return  # activation's own opening: OBJ keeps what it was
            if abs(st.closing() - st.grip_target) < AT_POSITION_TOLERANCE:
                self.regs["OBJ"] = OBJ_AT_POSITION
            else:
                self.regs["OBJ"] = OBJ_CONTACT_CLOSING if self._closing else OBJ_CONTACT_OPENING
