"""Security that is tested: mutual TLS between two peers from certificates generated here, and a
Zenoh access-control config that keeps a denied publisher's reports out of the fusion.

Both run peer-to-peer (no router): the service's own session authenticates and filters. The
service's link loads the JSON5 files through ``zenoh.config_file``, as the daemon would.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from apf_companion.codec.reports import encode_report
from apf_companion.config import FeedsConfig, ZenohConfig
from apf_companion.fusion import Fusion
from apf_companion.geometry import Primitive
from apf_companion.links.zenoh import ZenohLink
from tests.certs import Authority, peer_config, tls_section
from tests.helpers import free_tcp_port

VID = "vehicle1"
TIMEOUT_S = 5.0
QUIET_S = 0.5  # how long a rejected peer keeps trying while we watch that nothing arrives
ALLOWED_ZID = "a1a1a1a1a1a1a1a1"
DENIED_ZID = "b2b2b2b2b2b2b2b2"


# --- the service side ------------------------------------------------------------------------


@dataclass
class Service:
    link: ZenohLink
    fusion: Fusion

    def pump(self) -> None:
        for r in self.link.drain().reports:
            self.fusion.ingest(
                r.source, r.payload, r.encoding, r.attachment, r.received_at, r.shared
            )

    def sources(self) -> set[str]:
        return set(self.fusion.snapshot(time.time()).sources)

    def wait_for_source(self, name: str) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while name not in self.sources():
            assert time.monotonic() < deadline, f"{name} never arrived"
            self.link.wakeup.wait(0.05)
            self.pump()


def start_service(tmp_path: Path, body: dict[str, Any], endpoint: str) -> Iterator[Service]:
    """The link with its session from a JSON5 file, as `zenoh.config_file` gives it."""
    path = tmp_path / "service.json5"
    path.write_text("// written by the test\n" + json.dumps(body, indent=2), encoding="utf-8")
    config = ZenohConfig(config_file=str(path), listen=(endpoint,))
    with ZenohLink(config, VID) as link:
        yield Service(link, Fusion(FeedsConfig(), 1.0))


def matched(pub: zenoh.Publisher) -> bool:
    status: Any = pub.matching_status
    return bool(getattr(status, "matching", status))


def publish_for(session: zenoh.Session, source: str, seconds: float) -> None:
    """Keep publishing a report of ``source`` for ``seconds`` (a persistent injector)."""
    pub = session.declare_publisher(f"apf/{VID}/obstacles/{source}")
    end = time.monotonic() + seconds
    point = Primitive("point", np.array([[7.0, 7.0, -1.0]]))
    while time.monotonic() < end:
        pub.put(encode_report([point], stamp=time.time(), ttl=5.0))
        time.sleep(0.02)


def publish_until_received(service: Service, session: zenoh.Session, source: str) -> None:
    pub = session.declare_publisher(f"apf/{VID}/obstacles/{source}")
    deadline = time.monotonic() + TIMEOUT_S
    while not matched(pub):
        assert time.monotonic() < deadline, f"{source}: no route to the service"
        time.sleep(0.005)
    point = Primitive("point", np.array([[1.0, 0.0, -1.0]]))
    pub.put(encode_report([point], stamp=time.time(), ttl=5.0))
    service.wait_for_source(source)


# --- mutual TLS ------------------------------------------------------------------------------


@pytest.fixture
def pki(tmp_path: Path) -> dict[str, Any]:
    ca = Authority(tmp_path, "apf test CA")
    rogue_ca = Authority(tmp_path, "rogue CA")
    return {
        "ca": ca.path,
        "service": ca.issue("vehicle1"),
        "lidar": ca.issue("lidar"),
        "camera": ca.issue("camera"),
        "rogue": rogue_ca.issue("rogue"),
    }


class TestMutualTls:
    @pytest.fixture
    def endpoint(self) -> str:
        return f"tls/127.0.0.1:{free_tcp_port()}"

    @pytest.fixture
    def service(self, tmp_path: Path, pki: dict[str, Any], endpoint: str) -> Iterator[Service]:
        body = {"transport": tls_section(pki["ca"], pki["service"])}
        yield from start_service(tmp_path, body, endpoint)

    def test_trusted_peer_obstacles_arrive(
        self, service: Service, pki: dict[str, Any], endpoint: str
    ) -> None:
        """A peer with a certificate from our CA connects and its obstacles reach the fusion."""
        conf = peer_config(endpoint, {"transport": tls_section(pki["ca"], pki["lidar"])})
        with zenoh.open(conf) as feed:
            publish_until_received(service, feed, "lidar")
            links = service.link.session.info.links()
            assert [link.auth_identifier for link in links] == ["lidar"]

    def test_rogue_certificate_cannot_inject(
        self, service: Service, pki: dict[str, Any], endpoint: str
    ) -> None:
        """A peer whose certificate comes from another CA is refused: no session, no obstacles,
        while a trusted peer's report sent afterwards does arrive."""
        rogue_conf = peer_config(endpoint, {"transport": tls_section(pki["ca"], pki["rogue"])})
        with zenoh.open(rogue_conf) as rogue:
            publish_for(rogue, "rogue", QUIET_S)
            assert rogue.info.peers_zid() == []
            trusted = peer_config(endpoint, {"transport": tls_section(pki["ca"], pki["lidar"])})
            with zenoh.open(trusted) as feed:
                publish_until_received(service, feed, "lidar")
            service.pump()
        assert service.sources() == {"lidar"}

    def test_peer_without_certificate_cannot_inject(
        self, service: Service, pki: dict[str, Any], endpoint: str
    ) -> None:
        """A TLS peer that trusts our CA but presents no certificate is refused (mTLS)."""
        conf = peer_config(endpoint, {"transport": tls_section(pki["ca"], None)})
        with zenoh.open(conf) as anonymous:
            publish_for(anonymous, "anonymous", QUIET_S)
            assert anonymous.info.peers_zid() == []
        service.pump()
        assert service.sources() == set()
        assert service.link.session.info.peers_zid() == []


# --- access control --------------------------------------------------------------------------


def acl_section(trusted: dict[str, Any]) -> dict[str, Any]:
    """Default deny; the trusted subject may publish obstacle reports and liveliness tokens to
    us; we may announce our subscriptions to anyone on loopback."""
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "feeds-publish-obstacles",
                "permission": "allow",
                "flows": ["ingress"],
                "messages": ["put", "liveliness_token"],
                "key_exprs": ["apf/*/obstacles/**", "apf/shared/obstacles/**"],
            },
            {
                "id": "announce-subscriptions",
                "permission": "allow",
                "flows": ["egress"],
                "messages": ["declare_subscriber", "declare_liveliness_subscriber"],
                "key_exprs": ["apf/**"],
            },
        ],
        "subjects": [{"id": "trusted-feeds", **trusted}, {"id": "loopback", "interfaces": ["lo"]}],
        "policies": [
            {"rules": ["feeds-publish-obstacles"], "subjects": ["trusted-feeds"]},
            {"rules": ["announce-subscriptions"], "subjects": ["loopback", "trusted-feeds"]},
        ],
    }


class TestAccessControl:
    def test_denied_publisher_never_reaches_fusion(self, tmp_path: Path) -> None:
        """ACL by Zenoh id: the denied peer's puts are dropped at our ingress although it sees
        our subscriber; the allowed peer's reports arrive."""
        endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        body = {"access_control": acl_section({"zids": [ALLOWED_ZID]})}
        for service in start_service(tmp_path, body, endpoint):
            denied_conf = peer_config(endpoint, {}, zid=DENIED_ZID)
            with zenoh.open(denied_conf) as denied:
                pub = denied.declare_publisher(f"apf/{VID}/obstacles/rogue")
                deadline = time.monotonic() + TIMEOUT_S
                while not matched(pub):
                    assert time.monotonic() < deadline, "the denied peer should see the route"
                    time.sleep(0.005)
                publish_for(denied, "rogue", QUIET_S)
                with zenoh.open(peer_config(endpoint, {}, zid=ALLOWED_ZID)) as allowed:
                    publish_until_received(service, allowed, "lidar")
            service.pump()
            assert service.sources() == {"lidar"}
            assert service.fusion.snapshot(time.time()).rejected_reports == 0

    def test_acl_by_certificate_common_name(self, tmp_path: Path, pki: dict[str, Any]) -> None:
        """ACL with mTLS by certificate common name: a valid certificate (CN camera) that the
        ACL does not trust cannot publish; the trusted CN lidar can."""
        endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
        body = {
            "transport": tls_section(pki["ca"], pki["service"]),
            "access_control": acl_section({"cert_common_names": ["lidar"]}),
        }
        for service in start_service(tmp_path, body, endpoint):
            cam_conf = peer_config(endpoint, {"transport": tls_section(pki["ca"], pki["camera"])})
            with zenoh.open(cam_conf) as cam:
                assert cam.info.peers_zid() != []  # authenticated: TLS lets it in
                publish_for(cam, "camera", QUIET_S)
                lidar_conf = peer_config(
                    endpoint, {"transport": tls_section(pki["ca"], pki["lidar"])}
                )
                with zenoh.open(lidar_conf) as lidar:
                    publish_until_received(service, lidar, "lidar")
            service.pump()
            assert service.sources() == {"lidar"}
