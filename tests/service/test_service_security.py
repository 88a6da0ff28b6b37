"""The service is safe by default: no unauthenticated listening beyond loopback, TLS and mutual TLS with
certificates made here (cryptography), undecodable requests are INVALID_ARGUMENT, replies are always finite, and
ModelInfo names models by name and checksum, never by path."""

from __future__ import annotations

import datetime
import ipaddress
import math
from pathlib import Path

import grpc
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from fake_models import BrightestGraspDetector, DarkBlobHoleDetector, make_frame
from google.protobuf.message import Message
from typer.testing import CliRunner

from graspfill.cli.main import app
from graspfill.errors import ServiceError
from graspfill.interfaces import HoleDetection, HoleEstimate, ImageGrasp, RGBDFrame
from graspfill.service import codec
from graspfill.service._generated import graspfill_pb2 as pb
from graspfill.service.client import Remote, ServiceClient
from graspfill.service.server import InferenceServer, is_loopback, server_tls


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _cert(
    subject: str, key: ec.EllipticCurvePrivateKey, issuer: tuple[x509.Certificate, ec.EllipticCurvePrivateKey] | None
) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    builder = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer[0].subject if issuer else name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(hours=1))
        .add_extension(x509.BasicConstraints(ca=issuer is None, path_length=None), critical=True)
    )
    if issuer is not None:
        sans = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
        builder = builder.add_extension(x509.SubjectAlternativeName(sans), critical=False)
    return builder.sign(issuer[1] if issuer else key, hashes.SHA256())


def _pki(folder: Path, ca_name: str = "graspfill test CA") -> dict[str, Path]:
    """A CA, a server certificate for localhost/127.0.0.1 and a client certificate, as PEM files."""
    folder.mkdir(parents=True, exist_ok=True)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _cert(ca_name, ca_key, None)
    files = {"ca": folder / "ca.pem"}
    files["ca"].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for role in ("server", "client"):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = _cert(f"graspfill {role}", key, (ca, ca_key))
        files[f"{role}_cert"] = folder / f"{role}.pem"
        files[f"{role}_key"] = folder / f"{role}.key"
        files[f"{role}_cert"].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        files[f"{role}_key"].write_bytes(_pem_key(key))
    return files


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return _pki(tmp_path_factory.mktemp("pki"))


def _valid_call(client: ServiceClient) -> None:
    assert client.health().status == "SERVING"
    assert len(client.detect_grasps(make_frame())) == 3


def test_no_token_beyond_loopback_refuses_to_start(tmp_path: Path, pki: dict[str, Path]) -> None:
    for host in ("0.0.0.0", "192.168.1.20", "::", "robot-cell.local"):
        assert not is_loopback(host)
        with pytest.raises(ServiceError, match="without authentication"):
            InferenceServer(BrightestGraspDetector(), host=host, port=0)
        tls_only = server_tls(pki["server_cert"], pki["server_key"])
        with pytest.raises(ServiceError, match="without authentication"):
            InferenceServer(BrightestGraspDetector(), host=host, port=0, tls=tls_only)
    for host in ("127.0.0.1", "localhost", "::1", "127.0.1.1"):
        assert is_loopback(host)
    # A token, or mutual TLS, is enough to listen elsewhere (checked without binding a public port here).
    InferenceServer.check_exposure("0.0.0.0", "token", None)
    InferenceServer.check_exposure("0.0.0.0", None, server_tls(pki["server_cert"], pki["server_key"], pki["ca"]))
    # The CLI refuses before loading any model.
    result = CliRunner().invoke(app, ["serve", "--host", "0.0.0.0", "--port", "0", "--grasp-model", str(tmp_path)])
    assert isinstance(result.exception, ServiceError) and "without authentication" in str(result.exception)


def test_tls_on_loopback(pki: dict[str, Path], tmp_path: Path, no_network: None) -> None:
    tls = server_tls(pki["server_cert"], pki["server_key"])
    with InferenceServer(BrightestGraspDetector(), port=0, tls=tls) as server:
        with Remote(server.address, tls_ca=pki["ca"]).client(timeout=5) as client:
            _valid_call(client)
        with ServiceClient(server.address, timeout=2) as plain, pytest.raises(ServiceError, match="unreachable"):
            plain.health()  # a plaintext client gets no answer from a TLS port
        other = _pki(tmp_path / "other", "another CA")
        wrong = Remote(server.address, tls_ca=other["ca"]).client(timeout=2)
        with wrong, pytest.raises(ServiceError, match="unreachable"):
            wrong.health()  # a server certificate from an unknown CA is not trusted


def test_mutual_tls_and_token_on_loopback(pki: dict[str, Path], tmp_path: Path, no_network: None) -> None:
    token_file = tmp_path / "token"
    token_file.write_text("cell-7-token\n")
    tls = server_tls(pki["server_cert"], pki["server_key"], pki["ca"])
    with InferenceServer(BrightestGraspDetector(), port=0, tls=tls, token="cell-7-token") as server:
        assert server.protection() == ["token required", "mutual TLS"]
        good = Remote(server.address, token_file, pki["ca"], pki["client_cert"], pki["client_key"])
        with good.client(timeout=5) as client:
            _valid_call(client)
        no_cert = Remote(server.address, token_file, pki["ca"]).client(timeout=2)
        with no_cert, pytest.raises(ServiceError):
            no_cert.health()  # no client certificate: the handshake fails
        wrong_token = tmp_path / "wrong"
        wrong_token.write_text("guess")
        bad = Remote(server.address, wrong_token, pki["ca"], pki["client_cert"], pki["client_key"])
        with bad.client(timeout=5) as client, pytest.raises(ServiceError, match="UNAUTHENTICATED"):
            client.health()
        with good.client(timeout=5) as client:
            _valid_call(client)  # still serving after the refusals


def test_tls_options_are_checked() -> None:
    with pytest.raises(ServiceError, match="go together"):
        server_tls(Path("cert.pem"), None)
    with pytest.raises(ServiceError, match="mutual TLS is TLS first"):
        server_tls(None, None, Path("ca.pem"))
    with pytest.raises(ServiceError, match="not found"):
        server_tls(Path("/nonexistent/cert.pem"), Path("/nonexistent/key.pem"))
    with pytest.raises(ServiceError, match="go together"):
        Remote("127.0.0.1:1", tls_cert=Path("c.pem"))


def test_undecodable_requests_are_invalid_argument(no_network: None) -> None:
    with InferenceServer(BrightestGraspDetector(), DarkBlobHoleDetector(), port=0) as server:
        with grpc.insecure_channel(server.address) as channel:
            for method in ("DetectGrasps", "DetectHoles", "Health"):
                raw = channel.unary_unary(f"/graspfill.v1.Inference/{method}")  # bytes in, bytes out
                for garbage in (b"\xff\xff\xff\xff", b"\x0a\xff\xff\xff\xff\xff\xff\xff\xff\xff\x01", b"\x80"):
                    with pytest.raises(grpc.RpcError) as info:
                        raw(garbage, timeout=5)
                    assert info.value.code() == grpc.StatusCode.INVALID_ARGUMENT, (method, garbage)
        with ServiceClient(server.address) as client:
            _valid_call(client)


class _Broken:
    """A model that has gone wrong: NaN and infinite numbers among good ones."""

    def detect_grasps(self, frame: RGBDFrame) -> list[ImageGrasp]:
        return [
            ImageGrasp(x=float("nan"), y=10.0, angle=0.0, width=8.0, quality=0.9),
            ImageGrasp(x=20.0, y=20.0, angle=0.0, width=float("inf"), quality=0.8),
            ImageGrasp(x=30.0, y=30.0, angle=0.0, width=8.0, quality=0.7),
        ]

    def detect_holes(self, frame: RGBDFrame) -> list[HoleDetection]:
        return [HoleDetection(box=(1.0, 2.0, float("inf"), 9.0), confidence=0.9), HoleDetection((30, 20, 38, 26), 0.8)]


def _nan_localizer(det: HoleDetection, frame: RGBDFrame) -> HoleEstimate:
    return HoleEstimate(point=[0.0, float("nan"), 0.3], axis=[0.0, 0.0, 1.0], detection=det, method="broken")


def _all_finite(message: Message) -> bool:
    for _field, value in message.ListFields():
        repeated = hasattr(value, "__len__") and not isinstance(value, str | bytes | Message)
        for v in value if repeated else [value]:
            if isinstance(v, float) and not math.isfinite(v):
                return False
            if isinstance(v, Message) and not _all_finite(v):
                return False
    return True


def test_a_reply_never_carries_a_non_finite_number(no_network: None) -> None:
    broken = _Broken()
    with InferenceServer(broken, broken, _nan_localizer, port=0) as server, ServiceClient(server.address) as client:
        frame = codec.frame_to_message(make_frame())
        grasps = client._call("DetectGrasps", frame)
        holes = client._call("DetectHoles", frame)
    assert _all_finite(grasps) and _all_finite(holes)
    assert [(g.x, g.has_position) for g in grasps.grasps] == [(30.0, True)]  # the good one, placed
    assert len(holes.holes) == 1 and not holes.holes[0].localized
    assert "not finite" in holes.holes[0].localization_error


def test_model_info_names_and_checksums_not_paths(tiny_model: Path) -> None:
    from graspfill.cli.service import _load_grasp_detector, _load_hole_detector

    models = Path(__file__).resolve().parents[2] / "models"
    _, grasp = _load_grasp_detector(tiny_model)
    _, holes = _load_hole_detector(models / "holes-yolov8n", 320, trust_pickled=False)
    for card, name in ((grasp, tiny_model.name), (holes, "holes-yolov8n")):
        assert card.name == name and len(card.details["sha256"]) == 64
        assert not any("/" in v for v in [card.name, *card.details.values()]), card
    assert holes.details["weights"] == "weights.safetensors"
    reply = pb.ModelInfoReply(models=[pb.ModelDescription(role=holes.role, name=holes.name, details=holes.details)])
    assert str(models) not in str(reply)


def test_the_controller_s_perception_reaches_a_tls_service_with_a_token(
    pki: dict[str, Path], tmp_path: Path, no_network: None
) -> None:
    """What `graspfill run --remote A --token-file F --tls-ca C` builds: the wiring's remote detectors."""
    from graspfill.wiring import perception

    token_file = tmp_path / "token"
    token_file.write_text("run-token")
    tls = server_tls(pki["server_cert"], pki["server_key"])
    with InferenceServer(BrightestGraspDetector(), DarkBlobHoleDetector(), port=0, tls=tls, token="run-token") as srv:
        senses = perception(remote=Remote(srv.address, token_file, pki["ca"]))
        try:
            assert len(senses.grasp_detector.detect_grasps(make_frame())) == 3
            assert len(senses.hole_detector.detect_holes(make_frame())) == 1
            assert senses.description["grasp"] == f"remote {srv.address}"
        finally:
            senses.close()
