"""Clients of the inference service: `RemoteGraspDetector` and `RemoteHoleDetector` implement the same protocols as
the in-process networks, so the controller does not know whether a model runs here or on a Jetson board."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc

from graspfill.errors import ServiceError
from graspfill.interfaces import HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame
from graspfill.service import codec
from graspfill.service._generated import graspfill_pb2 as pb
from graspfill.service._generated import graspfill_pb2_grpc as pb_grpc
from graspfill.service.server import MAX_MESSAGE_BYTES, read_pem, read_token_file

DEFAULT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class RemoteGrasp:
    """One grasp as the service returns it: the image grasp and, where depth was valid, its camera-frame centre."""

    grasp: ImageGrasp
    position: tuple[float, float, float] | None
    width_m: float | None


def parse_address(address: str) -> str:
    """Check a `HOST:PORT` address; a bad one is a ServiceError naming it."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ServiceError(f"service address must be HOST:PORT, got {address!r}")
    return address


@dataclass(frozen=True)
class Remote:
    """How to reach one inference service: `HOST:PORT`, a token file, and for TLS the CA that signed the server's
    certificate (and, for mutual TLS, this client's certificate and key). Paths, not secrets: it is safe to record
    and to pass to worker processes; `fingerprint()` names the service without the token."""

    address: str
    token_file: Path | None = None
    tls_ca: Path | None = None
    tls_cert: Path | None = None
    tls_key: Path | None = None

    def __post_init__(self) -> None:
        parse_address(self.address)
        if (self.tls_cert is None) != (self.tls_key is None):
            raise ServiceError("--tls-cert and --tls-key go together")
        if self.tls_cert is not None and self.tls_ca is None:
            raise ServiceError("a client certificate (--tls-cert) needs --tls-ca: mutual TLS is TLS first")

    def token(self) -> str | None:
        return read_token_file(self.token_file) if self.token_file is not None else None

    def credentials(self) -> grpc.ChannelCredentials | None:
        if self.tls_ca is None:
            return None
        key = read_pem(self.tls_key, "TLS key") if self.tls_key is not None else None
        cert = read_pem(self.tls_cert, "TLS certificate") if self.tls_cert is not None else None
        return grpc.ssl_channel_credentials(read_pem(self.tls_ca, "TLS CA"), key, cert)

    def fingerprint(self) -> dict[str, str | None]:
        """The address and the SHA-256 of the CA and client certificate (what decides which service answers)."""

        def digest(path: Path | None) -> str | None:
            return hashlib.sha256(path.read_bytes()).hexdigest() if path is not None and path.is_file() else None

        return {"address": self.address, "tls_ca": digest(self.tls_ca), "tls_cert": digest(self.tls_cert)}

    def model_checksums(self) -> list[dict[str, str]]:
        """Role, name, backend and weights SHA-256 of each model the service reports (ModelInfo)."""
        with self.client() as client:
            models = client.model_info().models
        return [
            {"role": m.role, "name": m.name, "backend": m.backend, "sha256": m.details.get("sha256", "")}
            for m in models
        ]

    def client(self, timeout: float = DEFAULT_TIMEOUT_S) -> ServiceClient:
        return ServiceClient(self.address, self.token(), timeout, credentials=self.credentials())


class ServiceClient:
    """A connection to one inference server. Every call has a deadline and raises ServiceError on failure. With
    `credentials` (grpc.ssl_channel_credentials) the channel is TLS."""

    def __init__(
        self,
        address: str,
        token: str | None = None,
        timeout: float = DEFAULT_TIMEOUT_S,
        *,
        credentials: grpc.ChannelCredentials | None = None,
    ) -> None:
        self.address = parse_address(address)
        self.timeout = timeout
        self._metadata = (("authorization", f"Bearer {token}"),) if token else ()
        options = [
            ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
            ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
        ]
        if credentials is not None:
            self._channel = grpc.secure_channel(self.address, credentials, options=options)
        else:
            self._channel = grpc.insecure_channel(self.address, options=options)
        self._stub = pb_grpc.InferenceStub(self._channel)

    def _call(self, name: str, request: Any) -> Any:
        try:
            return getattr(self._stub, name)(request, timeout=self.timeout, metadata=self._metadata)
        except grpc.RpcError as exc:
            code = exc.code() if hasattr(exc, "code") else None
            detail = exc.details() if hasattr(exc, "details") else str(exc)
            if code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED):
                raise ServiceError(
                    f"inference service at {self.address} is unreachable ({code.name}): {detail}; "
                    "is `graspfill serve` running there?"
                ) from None
            name_ = code.name if code is not None else "ERROR"
            raise ServiceError(f"inference service at {self.address} refused {name}: {name_}: {detail}") from None

    def health(self) -> pb.HealthReply:
        return self._call("Health", pb.HealthRequest())

    def model_info(self) -> pb.ModelInfoReply:
        return self._call("ModelInfo", pb.ModelInfoRequest())

    def wait_ready(self, timeout: float = 10.0) -> None:
        """Block until the channel connects (the server may still be loading its models)."""
        try:
            grpc.channel_ready_future(self._channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            raise ServiceError(f"inference service at {self.address} did not come up within {timeout:g} s") from None

    def detect_grasps(self, frame: RGBDFrame) -> list[RemoteGrasp]:
        reply = self._call("DetectGrasps", codec.frame_to_message(frame))
        return [
            RemoteGrasp(
                grasp=codec.message_to_grasp(g),
                position=(g.position.x, g.position.y, g.position.z) if g.has_position else None,
                width_m=g.width_m if g.has_position else None,
            )
            for g in reply.grasps
        ]

    def detect_holes(self, frame: RGBDFrame) -> list[tuple[HoleDetection, HoleEstimate | None]]:
        reply = self._call("DetectHoles", codec.frame_to_message(frame))
        return [(codec.message_to_detection(h), codec.message_to_estimate(h)) for h in reply.holes]

    def close(self) -> None:
        self._channel.close()

    def __enter__(self) -> ServiceClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _client(address: str | Remote | ServiceClient, token: str | None, timeout: float) -> ServiceClient:
    if isinstance(address, ServiceClient):
        return address
    if isinstance(address, Remote):
        return address.client(timeout)
    return ServiceClient(address, token, timeout)


class RemoteGraspDetector:
    """`GraspDetector` over the service: image grasps, best first."""

    def __init__(
        self, address: str | Remote | ServiceClient, token: str | None = None, timeout: float = DEFAULT_TIMEOUT_S
    ) -> None:
        self.client = _client(address, token, timeout)

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return [g.grasp for g in self.client.detect_grasps(frame)]


class RemoteHoleDetector:
    """`HoleDetector` over the service: hole boxes, most confident first. `localize_holes` also returns the
    server's camera-frame placement when it has a localiser."""

    def __init__(
        self, address: str | Remote | ServiceClient, token: str | None = None, timeout: float = DEFAULT_TIMEOUT_S
    ) -> None:
        self.client = _client(address, token, timeout)

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]:
        return [det for det, _ in self.client.detect_holes(frame)]

    def localize_holes(self, frame: RGBDFrame) -> list[HoleEstimate]:
        """Holes the server could place in the camera frame (those it could not are left out)."""
        return [est for _, est in self.client.detect_holes(frame) if est is not None]
