"""Random and adversarial requests for the inference service and poses for the safety checks: a request is a
valid frame or an InputError (INVALID_ARGUMENT over a real socket, never INTERNAL), a motion passes or is a
SafetyViolation, and nothing moves."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import grpc
import numpy as np
import pytest
from fuzzing import ADVERSARIAL_FLOATS, FUZZ, tried
from google.protobuf.message import DecodeError
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from graspfill.config import CellSpec
from graspfill.control.routing import route
from graspfill.control.safety import FacePlane, check_steps
from graspfill.control.types import GripperGeometry, Step
from graspfill.errors import InputError, SafetyViolation
from graspfill.frames import make_transform
from graspfill.interfaces import ImageGrasp, RGBDFrame
from graspfill.service import codec
from graspfill.service._generated import graspfill_pb2 as pb
from graspfill.service.server import InferenceServer

floats = st.one_of(st.sampled_from(ADVERSARIAL_FLOATS), st.floats(), st.floats(-1e4, 1e4))


@st.composite
def frames(draw: st.DrawFn) -> pb.Frame:
    """Frames whose byte counts usually fit their size, with adversarial numbers everywhere else."""
    h, w = draw(st.integers(-2, 12)), draw(st.integers(-2, 12))
    n = max(h, 0) * max(w, 0)
    depth = (
        draw(arrays(np.float32, n, elements=st.floats(width=32) | st.sampled_from([0.0, 0.25, 2.0**100]))) if n else b""
    )
    rgb_len = draw(st.sampled_from([n * 3, n * 3, max(n * 3 - 1, 0), n * 4]))
    k = pb.Intrinsics(
        fx=draw(floats), fy=draw(floats), cx=draw(floats), cy=draw(floats), width=draw(st.integers(-1, 13)),
        height=draw(st.integers(-1, 13)),
    )  # fmt: skip
    pose = draw(
        st.sampled_from([[], None]) | st.lists(floats, min_size=16, max_size=16) | st.lists(floats, max_size=17)
    )
    msg = pb.Frame(height=h, width=w, rgb=bytes(rgb_len), timestamp=draw(floats))
    msg.depth = depth.astype("<f4").tobytes() if n else b""
    if draw(st.booleans()):
        msg.intrinsics.CopyFrom(k)
    if pose is None:
        pose = np.eye(4).reshape(-1).tolist()
    msg.T_base_tool.extend(pose)
    return msg


def _all_finite(frame: RGBDFrame) -> bool:
    k = frame.intrinsics
    return bool(
        np.isfinite(frame.depth).all()
        and np.isfinite(frame.T_base_tool).all()
        and all(math.isfinite(v) for v in (k.fx, k.fy, k.cx, k.cy, frame.timestamp))
    )


@FUZZ
@given(msg=frames())
def test_frame_decoding_accepts_or_refuses_with_input_error(msg: pb.Frame) -> None:
    tried("service frames")
    try:
        frame = codec.message_to_frame(msg)
    except InputError:
        return
    assert _all_finite(frame) and frame.depth.min() >= 0 and frame.depth.max() <= codec.MAX_DEPTH_M


@FUZZ
@given(raw=st.binary(max_size=200))
def test_request_bytes_decode_or_are_refused(raw: bytes) -> None:
    tried("service bytes")
    try:
        msg = pb.Frame.FromString(raw)
    except DecodeError:
        return  # the servicer answers INVALID_ARGUMENT
    with contextlib.suppress(InputError):
        codec.message_to_frame(msg)


@FUZZ
@given(x=floats, y=floats, angle=floats, width=floats, quality=floats, depth=floats)
def test_a_grasp_reply_is_finite_or_left_out(
    x: float, y: float, angle: float, width: float, quality: float, depth: float
) -> None:
    tried("service replies")
    from graspfill.frames import Intrinsics

    d = np.full((8, 8), depth if 1e-3 < depth < 20 else 0.3, np.float32)
    frame = RGBDFrame(np.zeros((8, 8, 3), np.uint8), d, Intrinsics(5.0, 5.0, 3.5, 3.5, 8, 8), np.eye(4))
    msg = codec.grasp_to_message(ImageGrasp(x=x, y=y, angle=angle, width=width, quality=quality), frame)
    if msg is not None:
        numbers = [msg.x, msg.y, msg.angle, msg.width, msg.quality, msg.length, msg.width_m]
        numbers += [msg.position.x, msg.position.y, msg.position.z]
        assert all(math.isfinite(v) for v in numbers)


class _Echo:
    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return [ImageGrasp(x=1.0, y=1.0, angle=0.0, width=2.0, quality=0.5)]


@pytest.fixture(scope="module")
def channel() -> Iterator[grpc.Channel]:
    with InferenceServer(_Echo(), port=0) as server, grpc.insecure_channel(server.address) as ch:
        yield ch


@FUZZ
@given(raw=st.binary(max_size=120) | frames().map(lambda m: m.SerializeToString()))
def test_the_real_server_answers_ok_or_invalid_argument(channel: grpc.Channel, raw: bytes) -> None:
    tried("service socket")
    call = channel.unary_unary("/graspfill.v1.Inference/DetectGrasps")
    try:
        call(raw, timeout=10)
    except grpc.RpcError as exc:
        assert exc.code() == grpc.StatusCode.INVALID_ARGUMENT, exc.details()


DOWN = np.diag([1.0, -1.0, -1.0])


@st.composite
def poses(draw: st.DrawFn) -> np.ndarray:
    """A rigid pose in the cell, one with a poisoned entry, or one with a bent rotation."""
    T = make_transform(DOWN, (draw(st.floats(-0.4, 0.4)), draw(st.floats(-0.4, 0.4)), draw(st.floats(0.1, 0.6))))
    kind = draw(st.sampled_from(["rigid", "poisoned", "bent"]))
    if kind == "poisoned":
        T[draw(st.integers(0, 3)), draw(st.integers(0, 3))] = draw(floats)
    elif kind == "bent":
        T[:3, :3] = T[:3, :3] + draw(arrays(np.float64, (3, 3), elements=st.floats(-0.2, 0.2)))
    return T


class _Robot:
    """Reach queries only; any motion command would be counted."""

    moves = 0

    def is_reachable(self, T: Any) -> bool:
        return bool(np.linalg.norm(np.asarray(T)[:3, 3]) < 0.6)

    def move_linear(self, *args: Any) -> None:
        _Robot.moves += 1


@FUZZ
@given(
    start=poses(),
    targets=st.lists(poses(), min_size=1, max_size=3),
    face=st.none() | st.tuples(st.lists(floats, min_size=3, max_size=3), st.lists(floats, min_size=3, max_size=3)),
    use_route=st.booleans(),
)
def test_safety_checks_pass_or_raise_safety_violation(start: Any, targets: list, face: Any, use_route: bool) -> None:
    tried("safety checks")
    steps = [
        Step(name=f"s{i}", action="move", T_base_tool=T, speed=0.1, acceleration=1.0) for i, T in enumerate(targets)
    ]
    plane = None if face is None else FacePlane(np.array(face[0]), np.array(face[1]))
    geometry = GripperGeometry(T_tool_tcp=make_transform(translation=(0.0, 0.0, 0.15)))
    check = route if use_route else check_steps
    with contextlib.suppress(SafetyViolation):
        check(steps, start, CellSpec(), geometry, _Robot(), face=plane)
    assert _Robot.moves == 0
