"""The gRPC inference server: any `GraspDetector` / `HoleDetector` behind the `graspfill.v1.Inference` service.

The paper runs the networks on a Jetson board and the controller on a PC; this is that link. Requests are decoded
and checked before they reach a model (bytes that are no message, shape, dtype, every number finite and in range)
and refused with INVALID_ARGUMENT; replies carry only finite numbers. A bearer token is checked on every call
(UNAUTHENTICATED), TLS or mutual TLS protects the channel, and the server refuses to listen beyond loopback with
neither a token nor mutual TLS. A failing request never takes the server down.
"""

from __future__ import annotations

import hmac
import logging
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent import futures
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import grpc
from google.protobuf.message import DecodeError

from graspfill import __version__
from graspfill.addresses import is_loopback
from graspfill.errors import GraspfillError, InputError, LocalizationError, ServiceError
from graspfill.interfaces import GraspDetector, HoleDetection, HoleDetector, HoleEstimate, RGBDFrame
from graspfill.service import codec
from graspfill.service._generated import graspfill_pb2 as pb
from graspfill.service._generated import graspfill_pb2_grpc as pb_grpc

log = logging.getLogger(__name__)

HoleLocalizer = Callable[[HoleDetection, RGBDFrame], HoleEstimate]
"""Places one detected hole in the camera frame (e.g. `graspfill.holes.localize.HoleLocalizer().localize`); raises
LocalizationError when the depth is not good enough."""

MAX_MESSAGE_BYTES = 64 * 1024 * 1024
"""gRPC message cap: a 1920x1200 frame is 16 MiB (RGB + float32 depth), so this leaves room and refuses junk."""


@dataclass(frozen=True)
class ServerTLS:
    """PEM bytes of the server's certificate chain and key, and of the CA that client certificates must chain to
    (None: any client may connect, TLS only)."""

    cert_chain: bytes
    private_key: bytes
    client_ca: bytes | None = None

    def credentials(self) -> grpc.ServerCredentials:
        return grpc.ssl_server_credentials(
            [(self.private_key, self.cert_chain)],
            root_certificates=self.client_ca,
            require_client_auth=self.client_ca is not None,
        )


def read_pem(path: str | Path, what: str) -> bytes:
    """A PEM file's bytes; a missing, empty or non-PEM file is a ServiceError naming it."""
    p = Path(path)
    if not p.is_file():
        raise ServiceError(f"{what} file {p} not found")
    data = p.read_bytes()
    if b"-----BEGIN " not in data:
        raise ServiceError(f"{what} file {p} is not PEM (no -----BEGIN line)")
    return data


def server_tls(cert: Path | None, key: Path | None, client_ca: Path | None = None) -> ServerTLS | None:
    """TLS settings from `--tls-cert/--tls-key/--tls-client-ca` (None without a certificate)."""
    if (cert is None) != (key is None):
        raise ServiceError("--tls-cert and --tls-key go together")
    if cert is None or key is None:
        if client_ca is not None:
            raise ServiceError("--tls-client-ca needs --tls-cert and --tls-key (mutual TLS is TLS first)")
        return None
    ca = read_pem(client_ca, "client CA") if client_ca is not None else None
    return ServerTLS(read_pem(cert, "TLS certificate"), read_pem(key, "TLS key"), ca)


@dataclass
class ModelCard:
    """What ModelInfo reports about one loaded model: a name and checksums, never a path on the server."""

    role: str
    name: str
    backend: str = "torch"
    details: dict[str, str] = field(default_factory=dict)


def read_token_file(path: str | Path) -> str:
    """The bearer token in a file (surrounding whitespace ignored); a missing or empty file is a ServiceError."""
    p = Path(path)
    if not p.is_file():
        raise ServiceError(f"token file {p} not found")
    token = p.read_text(encoding="utf-8").strip()
    if not token:
        raise ServiceError(f"token file {p} is empty")
    return token


class _TokenInterceptor(grpc.ServerInterceptor):
    """Refuses every call whose `authorization` metadata is not `Bearer <token>`."""

    def __init__(self, token: str) -> None:
        self._expected = f"Bearer {token}".encode()

        def deny(request: Any, context: grpc.ServicerContext) -> Any:
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing or wrong bearer token (metadata 'authorization')")

        self._deny = grpc.unary_unary_rpc_method_handler(deny)

    def intercept_service(self, continuation: Callable[..., Any], handler_call_details: Any) -> Any:
        given = dict(handler_call_details.invocation_metadata or ()).get("authorization", "")
        given_bytes = given.encode() if isinstance(given, str) else bytes(given)
        if hmac.compare_digest(given_bytes, self._expected):  # constant time: no timing oracle on the token
            return continuation(handler_call_details)
        return self._deny


class InferenceServicer(pb_grpc.InferenceServicer):
    """Runs the detectors on validated frames. Model calls are serialised by a lock: the networks already use every
    core, and torch modules are not guaranteed re-entrant."""

    def __init__(
        self,
        grasp_detector: GraspDetector | None = None,
        hole_detector: HoleDetector | None = None,
        hole_localizer: HoleLocalizer | None = None,
        models: list[ModelCard] | None = None,
        max_pixels: int = codec.DEFAULT_MAX_PIXELS,
    ) -> None:
        self.grasp_detector = grasp_detector
        self.hole_detector = hole_detector
        self.hole_localizer = hole_localizer
        self.models = models or []
        self.max_pixels = max_pixels
        self._model_lock = threading.Lock()
        self._count_lock = threading.Lock()
        self.requests_served = 0

    def _frame(self, request: pb.Frame, context: grpc.ServicerContext) -> RGBDFrame:
        try:
            return codec.message_to_frame(request, self.max_pixels)
        except InputError as exc:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, f"bad frame: {exc}")
            raise  # abort raises; this line only tells type checkers we never return

    def handler(self) -> grpc.GenericRpcHandler:
        """The service's methods, taking the request's raw bytes: grpc's own decoding would answer bytes that are
        no message with INTERNAL, and the client's mistake must read as INVALID_ARGUMENT."""
        methods = {
            "Health": (pb.HealthRequest, self.Health),
            "ModelInfo": (pb.ModelInfoRequest, self.ModelInfo),
            "DetectHoles": (pb.Frame, self.DetectHoles),
            "DetectGrasps": (pb.Frame, self.DetectGrasps),
        }

        def decoded(message: Any, method: Callable[[Any, grpc.ServicerContext], Any]) -> Callable[..., Any]:
            def call(raw: bytes, context: grpc.ServicerContext) -> Any:
                try:
                    request = message.FromString(raw)
                except (DecodeError, RuntimeWarning, ValueError) as exc:
                    context.abort(grpc.StatusCode.INVALID_ARGUMENT, f"request is not a {message.__name__}: {exc}")
                return method(request, context)

            return call

        return grpc.method_handlers_generic_handler(
            "graspfill.v1.Inference",
            {
                name: grpc.unary_unary_rpc_method_handler(
                    decoded(message, method), response_serializer=lambda reply: reply.SerializeToString()
                )
                for name, (message, method) in methods.items()
            },
        )

    def _served(self) -> None:
        with self._count_lock:
            self.requests_served += 1

    @contextmanager
    def _model_errors(self, context: grpc.ServicerContext, what: str) -> Iterator[None]:
        try:
            yield
        except InputError as exc:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, f"{what}: {exc}")
        except GraspfillError as exc:
            context.abort(grpc.StatusCode.FAILED_PRECONDITION, f"{what}: {type(exc).__name__}: {exc}")
        except Exception as exc:  # a model bug must not kill the server; the client gets the reason
            log.exception("%s failed", what)
            context.abort(grpc.StatusCode.INTERNAL, f"{what} failed: {type(exc).__name__}: {exc}")

    def Health(self, request: pb.HealthRequest, context: grpc.ServicerContext) -> pb.HealthReply:
        return pb.HealthReply(
            status="SERVING",
            version=__version__,
            grasps=self.grasp_detector is not None,
            holes=self.hole_detector is not None,
            hole_localization=self.hole_localizer is not None,
            requests_served=self.requests_served,
        )

    def ModelInfo(self, request: pb.ModelInfoRequest, context: grpc.ServicerContext) -> pb.ModelInfoReply:
        return pb.ModelInfoReply(
            models=[
                pb.ModelDescription(role=m.role, name=m.name, backend=m.backend, details=m.details) for m in self.models
            ]
        )

    def DetectGrasps(self, request: pb.Frame, context: grpc.ServicerContext) -> pb.DetectGraspsReply:
        if self.grasp_detector is None:
            context.abort(grpc.StatusCode.UNIMPLEMENTED, "this server has no grasp model (start it with --grasp-model)")
        frame = self._frame(request, context)
        reply = pb.DetectGraspsReply()
        with self._model_errors(context, "grasp detection"):
            with self._model_lock:  # compute_s counts the model only, not the wait for the lock
                start = time.perf_counter()
                grasps = self.grasp_detector.detect_grasps(frame)  # type: ignore[union-attr]
                reply.compute_s = time.perf_counter() - start
            # A grasp with a non-finite number is a model fault: never sent (a robot would be sent there).
            messages = [codec.grasp_to_message(g, frame) for g in grasps]
            reply.grasps.extend(m for m in messages if m is not None)
        self._served()
        return reply

    def DetectHoles(self, request: pb.Frame, context: grpc.ServicerContext) -> pb.DetectHolesReply:
        if self.hole_detector is None:
            context.abort(grpc.StatusCode.UNIMPLEMENTED, "this server has no hole model (start it with --hole-model)")
        frame = self._frame(request, context)
        reply = pb.DetectHolesReply()
        with self._model_errors(context, "hole detection"):
            with self._model_lock:
                start = time.perf_counter()
                detections = self.hole_detector.detect_holes(frame)  # type: ignore[union-attr]
                reply.compute_s = time.perf_counter() - start
            for det in detections:
                estimate, error = None, ""
                if self.hole_localizer is not None:
                    try:
                        estimate = self.hole_localizer(det, frame)
                    except LocalizationError as exc:  # one hole without depth must not drop the others
                        error = str(exc)
                message = codec.detection_to_message(det, estimate, error)
                if message is not None:
                    reply.holes.append(message)
        self._served()
        return reply


class InferenceServer:
    """A running gRPC server around an `InferenceServicer`.

    >>> server = InferenceServer(grasp_detector=my_detector, port=0)   # port 0: pick a free port
    >>> port = server.start()
    >>> server.stop()
    """

    def __init__(
        self,
        grasp_detector: GraspDetector | None = None,
        hole_detector: HoleDetector | None = None,
        hole_localizer: HoleLocalizer | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 50051,
        token: str | None = None,
        tls: ServerTLS | None = None,
        models: list[ModelCard] | None = None,
        max_workers: int = 8,
        max_pixels: int = codec.DEFAULT_MAX_PIXELS,
    ) -> None:
        if grasp_detector is None and hole_detector is None:
            raise ServiceError("the server needs at least one of a grasp detector and a hole detector")
        self.check_exposure(host, token, tls)
        self.host = host
        self.requested_port = port
        self.token = token
        self.tls = tls
        self.servicer = InferenceServicer(grasp_detector, hole_detector, hole_localizer, models, max_pixels)
        interceptors = [_TokenInterceptor(token)] if token else []
        self._server = grpc.server(
            futures.ThreadPoolExecutor(max_workers=max_workers, thread_name_prefix="graspfill-rpc"),
            interceptors=interceptors,
            options=[
                ("grpc.max_receive_message_length", MAX_MESSAGE_BYTES),
                ("grpc.max_send_message_length", MAX_MESSAGE_BYTES),
                ("grpc.so_reuseport", 0),  # a second server on the same port must fail, not share it
            ],
        )
        self._server.add_generic_rpc_handlers((self.servicer.handler(),))
        self.port = 0

    @staticmethod
    def check_exposure(host: str, token: str | None, tls: ServerTLS | None) -> None:
        """Refuse to listen beyond loopback with neither a token nor mutual TLS: anyone on the network could use
        the models and learn what runs. A token without TLS crosses the network in clear: warn."""
        if is_loopback(host):
            return
        if token is None and (tls is None or tls.client_ca is None):
            raise ServiceError(
                f"refusing to listen on {host}, beyond this machine, without authentication: give --token-file "
                "(with --tls-cert/--tls-key) or mutual TLS (--tls-client-ca), or listen on 127.0.0.1"
            )
        if tls is None:
            log.warning("listening on %s with a token but no TLS: the token crosses the network in clear", host)

    def protection(self) -> list[str]:
        """What guards the calls, in words: token, TLS, mutual TLS."""
        out = ["token required"] if self.token else []
        if self.tls is not None:
            out.append("mutual TLS" if self.tls.client_ca is not None else "TLS")
        return out

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def start(self) -> int:
        """Bind and start serving; returns the bound port (useful with port 0)."""
        address = f"{self.host}:{self.requested_port}"
        try:
            if self.tls is not None:
                self.port = self._server.add_secure_port(address, self.tls.credentials())
            else:
                self.port = self._server.add_insecure_port(address)
        except RuntimeError as exc:
            raise ServiceError(f"cannot listen on {self.host}:{self.requested_port}: {exc}") from None
        if self.port == 0:
            raise ServiceError(f"cannot listen on {self.host}:{self.requested_port} (address in use or not local)")
        self._server.start()
        log.info("graspfill inference service listening on %s", self.address)
        return self.port

    def stop(self, grace: float = 2.0) -> None:
        """Stop accepting calls, let running ones finish for up to `grace` seconds, then close."""
        self._server.stop(grace).wait()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the server stops; True if it stopped within `timeout`."""
        return self._server.wait_for_termination(timeout)

    def serve_until_signal(self, grace: float = 2.0) -> None:
        """Serve until SIGINT or SIGTERM, then shut down cleanly (running calls get `grace` seconds)."""
        stopping = threading.Event()

        def on_signal(signum: int, _frame: Any) -> None:
            stopping.set()

        previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            while not stopping.wait(0.2):
                pass
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self.stop(grace)

    def __enter__(self) -> InferenceServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop(0.5)
