"""The inference service over real gRPC sockets on loopback: health, round trips, bad frames, tokens, a server in
another process stopped with SIGINT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import grpc
import numpy as np
import pytest
from fake_models import BrightestGraspDetector, DarkBlobHoleDetector, centre_depth_localizer, make_frame

from graspfill.errors import ServiceError
from graspfill.service import codec
from graspfill.service._generated import graspfill_pb2 as pb
from graspfill.service._generated import graspfill_pb2_grpc as pb_grpc
from graspfill.service.client import RemoteGraspDetector, RemoteHoleDetector, ServiceClient
from graspfill.service.server import InferenceServer, ModelCard

TOKEN = "s3cret-token"


@pytest.fixture(scope="module")
def server() -> Iterator[InferenceServer]:
    srv = InferenceServer(
        BrightestGraspDetector(),
        DarkBlobHoleDetector(),
        centre_depth_localizer,
        port=0,
        models=[ModelCard("grasps", "brightest", "numpy", {"test": "yes"})],
        max_pixels=200 * 200,
    )
    srv.start()
    yield srv
    srv.stop(0.2)


@pytest.fixture(scope="module")
def token_server() -> Iterator[InferenceServer]:
    srv = InferenceServer(BrightestGraspDetector(), port=0, token=TOKEN)
    srv.start()
    yield srv
    srv.stop(0.2)


def test_health_and_model_info(server: InferenceServer, no_network: None) -> None:
    with ServiceClient(server.address) as client:
        health = client.health()
        assert health.status == "SERVING"
        assert health.grasps and health.holes and health.hole_localization
        info = client.model_info()
        assert [(m.role, m.name, m.backend, dict(m.details)) for m in info.models] == [
            ("grasps", "brightest", "numpy", {"test": "yes"})
        ]


def test_round_trip_equals_calling_the_detectors_directly(server: InferenceServer) -> None:
    frame = make_frame(seed=3)
    remote_grasps = RemoteGraspDetector(server.address).detect_grasps(frame)
    assert remote_grasps == BrightestGraspDetector().detect_grasps(frame)
    assert len(remote_grasps) == 3

    remote_holes = RemoteHoleDetector(server.address)
    assert remote_holes.detect_holes(frame) == DarkBlobHoleDetector().detect_holes(frame)
    (estimate,) = remote_holes.localize_holes(frame)
    expected = centre_depth_localizer(DarkBlobHoleDetector().detect_holes(frame)[0], frame)
    np.testing.assert_allclose(estimate.point, expected.point, rtol=0, atol=1e-12)
    assert estimate.method == "centre" and estimate.diameter == pytest.approx(0.04)


def test_grasps_come_back_placed_in_the_camera_frame(server: InferenceServer) -> None:
    frame = make_frame(seed=5)
    with ServiceClient(server.address) as client:
        grasps = client.detect_grasps(frame)
    for g in grasps:
        z = codec.depth_at(frame.depth, g.grasp.x, g.grasp.y)
        assert g.position is not None
        np.testing.assert_allclose(g.position, frame.intrinsics.deproject([g.grasp.x, g.grasp.y], z), atol=1e-12)
        # a horizontal grasp of w pixels at depth z is w * z / fx metres wide
        assert g.width_m == pytest.approx(
            g.grasp.width
            * z
            * np.hypot(np.cos(g.grasp.angle) / frame.intrinsics.fx, np.sin(g.grasp.angle) / frame.intrinsics.fy)
        )


def _bad_frames() -> dict[str, tuple[pb.Frame, str]]:
    good = codec.frame_to_message(make_frame())
    h, w = good.height, good.width

    def variant(**changes: object) -> pb.Frame:
        msg = pb.Frame()
        msg.CopyFrom(good)
        for key, value in changes.items():
            if key == "T_base_tool":
                del msg.T_base_tool[:]
                msg.T_base_tool.extend(value)  # type: ignore[arg-type]
            elif key == "intrinsics":
                msg.intrinsics.CopyFrom(value)  # type: ignore[arg-type]
            else:
                setattr(msg, key, value)
        return msg

    nan_depth = np.full((h, w), 0.3, np.float32)
    nan_depth[3, 3] = np.nan
    k = good.intrinsics

    def intrinsics(**changes: float) -> pb.Frame:
        fields = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height, **changes}
        return variant(intrinsics=pb.Intrinsics(**fields))  # type: ignore[arg-type]

    far = np.full((h, w), 0.3, np.float32)
    far[5, 5] = 3e38
    far_pose = [1.0, 0, 0, 1e6, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    return {
        "fx inf": (intrinsics(fx=float("inf")), "fx"),
        "fx negative": (intrinsics(fx=-500.0), "fx"),
        "fy NaN": (intrinsics(fy=float("nan")), "fy"),
        "cx NaN": (intrinsics(cx=float("nan")), "cx"),
        "cy inf": (intrinsics(cy=float("inf")), "cy"),
        "cx outside the image": (intrinsics(cx=w + 10.0), "inside"),
        "depth 3e38": (variant(depth=far.tobytes()), "depth must lie in"),
        "depth inf": (variant(depth=np.full((h, w), np.inf, np.float32).tobytes()), "infinite"),
        "negative depth": (variant(depth=np.full((h, w), -0.3, np.float32).tobytes()), "depth must lie in"),
        "NaN timestamp": (variant(timestamp=float("nan")), "timestamp"),
        "pose 1000 km away": (variant(T_base_tool=far_pose), "translation"),
        "wrong shape": (variant(height=h + 1), "bytes"),
        "float64 depth": (variant(depth=np.full((h, w), 0.3, np.float64).tobytes()), "float32"),
        "rgb as float32": (variant(rgb=np.zeros((h, w, 3), np.float32).tobytes()), "uint8"),
        "NaN depth": (variant(depth=nan_depth.tobytes()), "NaN"),
        "all-zero depth": (variant(depth=np.zeros((h, w), np.float32).tobytes()), "no valid pixel"),
        "too large": (variant(height=400, width=400, rgb=b"", depth=b""), "too large"),
        "no intrinsics": (pb.Frame(height=h, width=w, rgb=good.rgb, depth=good.depth), "intrinsics"),
        "bad pose": (variant(T_base_tool=[1.0] * 16), "T_base_tool"),
    }


@pytest.mark.parametrize("case", list(_bad_frames()))
def test_bad_frames_are_invalid_argument_and_the_server_keeps_serving(server: InferenceServer, case: str) -> None:
    msg, words = _bad_frames()[case]
    with grpc.insecure_channel(server.address) as channel:
        stub = pb_grpc.InferenceStub(channel)
        for call in (stub.DetectGrasps, stub.DetectHoles):
            with pytest.raises(grpc.RpcError) as info:
                call(msg, timeout=5)
            assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT
            assert words in info.value.details()
        assert stub.Health(pb.HealthRequest(), timeout=5).status == "SERVING"
        assert len(stub.DetectGrasps(codec.frame_to_message(make_frame()), timeout=5).grasps) == 3


def test_client_turns_a_refusal_into_service_error(server: InferenceServer) -> None:
    client = ServiceClient(server.address)
    client._stub = pb_grpc.InferenceStub(client._channel)
    frame = make_frame()
    msg = codec.frame_to_message(frame)
    msg.height += 1
    with pytest.raises(ServiceError, match="INVALID_ARGUMENT: bad frame"):
        client._call("DetectGrasps", msg)


@pytest.mark.parametrize("token", [None, "wrong", f"{TOKEN}x"])
def test_missing_or_wrong_token_is_unauthenticated(token_server: InferenceServer, token: str | None) -> None:
    client = ServiceClient(token_server.address, token=token)
    with pytest.raises(ServiceError, match="UNAUTHENTICATED"):
        client.health()
    with pytest.raises(ServiceError, match="UNAUTHENTICATED"):
        client.detect_grasps(make_frame())
    assert len(RemoteGraspDetector(token_server.address, token=TOKEN).detect_grasps(make_frame())) == 3


def test_missing_model_is_unimplemented(token_server: InferenceServer) -> None:
    with pytest.raises(ServiceError, match=r"UNIMPLEMENTED.*hole model"):
        RemoteHoleDetector(token_server.address, token=TOKEN).detect_holes(make_frame())


def test_unreachable_server_is_a_clear_service_error() -> None:
    srv = InferenceServer(BrightestGraspDetector(), port=0)
    port = srv.start()
    detector = RemoteGraspDetector(f"127.0.0.1:{port}", timeout=2.0)
    assert detector.detect_grasps(make_frame())
    srv.stop(0)  # the connection drops under the client
    with pytest.raises(ServiceError, match=f"127.0.0.1:{port} is unreachable"):
        detector.detect_grasps(make_frame())
    with pytest.raises(ServiceError, match="HOST:PORT"):
        ServiceClient("localhost")


SERVER_SCRIPT = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {here!r})
    from fake_models import BrightestGraspDetector
    from graspfill.service.server import InferenceServer
    server = InferenceServer(BrightestGraspDetector(), port=0, token={token!r})
    print("PORT", server.start(), flush=True)
    server.serve_until_signal(grace=1.0)
    print("STOPPED", flush=True)
    """
)


def test_server_in_another_process_answers_and_stops_cleanly_on_sigint() -> None:
    code = SERVER_SCRIPT.format(here=str(Path(__file__).parent), token=TOKEN)
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        assert line.startswith("PORT "), proc.stderr.read()  # type: ignore[union-attr]
        address = f"127.0.0.1:{int(line.split()[1])}"
        frame = make_frame(seed=9)
        assert RemoteGraspDetector(address, token=TOKEN).detect_grasps(frame) == (
            BrightestGraspDetector().detect_grasps(frame)
        )
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "STOPPED" in out
    assert "Traceback" not in err


def test_the_project_hole_localiser_plugs_into_the_server() -> None:
    from graspfill.holes.localize import HoleLocalizer

    localizer = HoleLocalizer()
    frame = make_frame(seed=4, width=96, height=72)
    detections = DarkBlobHoleDetector().detect_holes(frame)
    expected = localizer.localize_all(detections, frame)
    with InferenceServer(hole_detector=DarkBlobHoleDetector(), hole_localizer=localizer.localize, port=0) as srv:
        client = ServiceClient(srv.address)
        pairs = client.detect_holes(frame)
    assert [det for det, _ in pairs] == detections
    placed = [est for _, est in pairs if est is not None]
    assert len(placed) == len(expected) == 1
    for got, want in zip(placed, expected, strict=True):
        np.testing.assert_allclose(got.point, want.point, atol=1e-12)
        np.testing.assert_allclose(got.axis, want.axis, atol=1e-12)
