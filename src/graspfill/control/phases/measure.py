"""Measuring the cartridge in the hand with the wrist camera, and when a reading is trusted."""

from __future__ import annotations

from typing import Any

from graspfill.control.inhand import InHandMeasurement, measure_in_hand
from graspfill.control.poses import front_side
from graspfill.control.rig import Rig
from graspfill.control.types import InHand
from graspfill.errors import InputError, LocalizationError


def measure(rig: Rig, nominal: InHand) -> tuple[InHand, dict[str, Any]]:
    """The cartridge's pose in the hand from the wrist camera, or the nominal one if it cannot be seen."""
    width, length = nominal.diameter, nominal.front_length + nominal.rear_length
    if not rig.config.measure_in_hand:
        return nominal, {"measured": False}
    try:
        frame = rig.camera.capture()
    except InputError as exc:  # e.g. a frame with no valid depth at all: the camera is blinded
        return nominal, {"measured": False, "note": f"no usable wrist frame: {exc}"}
    try:
        m: InHandMeasurement = rig.timed(
            lambda: measure_in_hand(
                frame,
                rig.T_tool_camera,
                rig.geometry,
                width,
                expected_length=length,
                expected_front=nominal.front_length,
                front_sign=front_side(nominal, rig.geometry),
                pitch=nominal.pitch,
            )
        )
    except LocalizationError as exc:
        return nominal, {"measured": False, "note": str(exc)}
    return m.in_hand, {"measured": True, **m.to_dict()}


def trusted_measure(rig: Rig, belief: InHand) -> tuple[InHand, dict[str, Any]]:
    """A reading in the hand, used only if trusted (`distrust`): else the belief stands."""
    measured, info = measure(rig, belief)
    why = distrust(rig, info)
    if why:
        return belief, {**info, "measured": False, "note": f"reading not trusted: {why}"}
    return measured, info


def distrust(rig: Rig, info: dict[str, Any]) -> str | None:
    """Why an in-hand reading should not be used (None: use it)."""
    cfg = rig.config
    if not info.get("measured"):
        return None
    if info["n_points"] < cfg.trusted_in_hand_min_points or info["rms_mm"] > cfg.trusted_in_hand_max_rms_mm:
        return f"{info['n_points']} points at {info['rms_mm']:.2f} mm RMS"
    if info["tilt_deg"] > cfg.trusted_in_hand_tilt_deg and info["n_points"] < cfg.sure_in_hand_points:
        return f"tilt {info['tilt_deg']:.1f} deg from {info['n_points']} points"
    return None


def too_far_off(rig: Rig, info: dict[str, Any]) -> str | None:
    """Why a trusted reading says the cartridge sits too far off in the hand to be inserted (None: it does not)."""
    cfg = rig.config
    if info.get("measured") and (
        info["tilt_deg"] > cfg.max_in_hand_tilt_deg or info["offset_mm"] > cfg.max_in_hand_offset * 1000
    ):
        return f"cartridge held {info['tilt_deg']:.1f} deg / {info['offset_mm']:.1f} mm off in the hand"
    return None
