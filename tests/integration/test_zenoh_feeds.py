"""The Zenoh link and the fusion over real Zenoh sessions on 127.0.0.1 (explicit tcp endpoints,
free ports, multicast scouting off): a feed peer publishes, the service's link receives."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import zenoh

from apf_companion.codec.messages import GoalCommand, decode_goal, decode_state, encode_state
from apf_companion.codec.reports import encode_cloud, encode_report
from apf_companion.config import FeedsConfig, SourceConfig, ZenohConfig
from apf_companion.fusion import Fusion, Snapshot
from apf_companion.geometry import Primitive
from apf_companion.links.zenoh import ZenohLink
from tests.helpers import free_tcp_port, zenoh_config

VID = "vehicle1"
TIMEOUT_S = 5.0  # generous: a route on loopback takes milliseconds


def matched(pub: zenoh.Publisher) -> bool:
    """The publisher sees a subscriber (zenoh 1.x returns a MatchingStatus object)."""
    status: Any = pub.matching_status
    return bool(getattr(status, "matching", status))


def wait_route(pub: zenoh.Publisher) -> None:
    """Wait until the subscription has propagated, so the next put is not lost."""
    deadline = time.monotonic() + TIMEOUT_S
    while not matched(pub):
        assert time.monotonic() < deadline, f"no subscriber matched {pub.key_expr}"
        time.sleep(0.005)


@dataclass
class Service:
    """What the daemon does with the link: drain, decode, fuse (a minimal control loop)."""

    link: ZenohLink
    fusion: Fusion
    goals: list[GoalCommand] = field(default_factory=list)
    states: dict[str, Any] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)

    def pump(self) -> None:
        inbound = self.link.drain()
        for change in inbound.liveliness:
            name = f"shared/{change.source}" if change.shared else change.source
            self.fusion.source_alive(name, change.alive, change.at)
        for r in inbound.reports:
            self.fusion.ingest(
                r.source, r.payload, r.encoding, r.attachment, r.received_at, r.shared
            )
        self.goals.extend(decode_goal(g.payload) for g in inbound.goals)
        for s in inbound.states:
            self.states[s.vehicle_id] = decode_state(s.payload)
        for reason, n in inbound.dropped.items():
            self.dropped[reason] = self.dropped.get(reason, 0) + n

    def snapshot(self) -> Snapshot:
        return self.fusion.snapshot(time.time())

    def wait_for(self, predicate: Callable[[], bool], what: str) -> None:
        """Pump until ``predicate`` holds: woken by the link's event, never a bare sleep."""
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            self.pump()
            if predicate():
                return
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self.link.wakeup.wait(0.05)


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_tcp_port()}"


def make_service(endpoint: str, feeds: FeedsConfig) -> Iterator[Service]:
    with ZenohLink(ZenohConfig(listen=(endpoint,)), VID) as link:
        yield Service(link, Fusion(feeds, 1.0))


@pytest.fixture
def service(endpoint: str) -> Iterator[Service]:
    yield from make_service(endpoint, FeedsConfig())


@pytest.fixture
def feed(endpoint: str) -> Iterator[zenoh.Session]:
    with zenoh.open(zenoh_config(connect=[endpoint])) as session:
        yield session


def publisher(
    session: zenoh.Session, key: str, encoding: str = "application/json"
) -> zenoh.Publisher:
    pub = session.declare_publisher(key, encoding=zenoh.Encoding(encoding))
    wait_route(pub)
    return pub


def point(x: float, y: float, z: float = -2.0) -> Primitive:
    return Primitive("point", np.array([[x, y, z]]))


def centres(snap: Snapshot) -> list[list[float]]:
    return sorted(np.round(p.points[0], 6).tolist() for p in snap.obstacles.primitives)


def put_report(pub: zenoh.Publisher, *prims: Primitive, ttl: float = 5.0, **kw: Any) -> None:
    pub.put(encode_report(prims, stamp=time.time(), ttl=ttl, **kw))


class TestReports:
    def test_several_sources_fuse(self, service: Service, feed: zenoh.Session) -> None:
        """Reports from two sources and a shared map all end up in one snapshot."""
        put_report(publisher(feed, f"apf/{VID}/obstacles/lidar"), point(1, 0))
        put_report(publisher(feed, f"apf/{VID}/obstacles/camera"), point(2, 0))
        put_report(publisher(feed, "apf/shared/obstacles/map"), point(3, 0))
        service.wait_for(lambda: service.snapshot().obstacle_count == 3, "three sources")
        snap = service.snapshot()
        assert set(snap.sources) == {"lidar", "camera", "shared/map"}
        assert centres(snap) == [[1, 0, -2], [2, 0, -2], [3, 0, -2]]

    def test_other_vehicles_reports_are_not_ours(
        self, service: Service, feed: zenoh.Session
    ) -> None:
        """A report for another vehicle never reaches our fusion, although it is put once our
        own reports flow from the same session, and ours put after it arrives."""
        ours = publisher(feed, f"apf/{VID}/obstacles/lidar")
        theirs = feed.declare_publisher("apf/vehicle2/obstacles/radar")  # a name we lack
        put_report(ours, point(1, 0))
        service.wait_for(lambda: centres(service.snapshot()) == [[1, 0, -2]], "the route")
        # The session is connected and the link subscribed: what is not received now was not
        # subscribed to. The same session's next put, ours, comes after it on the same link.
        put_report(theirs, point(9, 9))
        put_report(ours, point(2, 0))
        service.wait_for(lambda: [2, 0, -2] in centres(service.snapshot()), "our next report")
        assert centres(service.snapshot()) == [[2, 0, -2]]
        assert set(service.snapshot().sources) == {"lidar"}

    def test_replacement_and_clearing(self, service: Service, feed: zenoh.Session) -> None:
        """A new report replaces the source's previous one; [] clears it."""
        pub = publisher(feed, f"apf/{VID}/obstacles/lidar")
        put_report(pub, point(1, 0), point(5, 5))
        service.wait_for(lambda: service.snapshot().obstacle_count == 2, "first report")
        put_report(pub, point(2, 0))
        service.wait_for(lambda: centres(service.snapshot()) == [[2, 0, -2]], "replacement")
        put_report(pub)
        service.wait_for(lambda: service.snapshot().obstacle_count == 0, "clearing")
        assert service.snapshot().sources["lidar"].count == 0

    def test_expiry(self, service: Service, feed: zenoh.Session) -> None:
        """A report stops acting at stamp + ttl."""
        stamp = time.time()
        publisher(feed, f"apf/{VID}/obstacles/lidar").put(
            encode_report([point(1, 0)], stamp=stamp, ttl=0.5)
        )
        service.wait_for(lambda: service.fusion.snapshot(stamp).obstacle_count == 1, "report")
        assert service.fusion.snapshot(stamp + 0.49).obstacle_count == 1
        assert service.fusion.snapshot(stamp + 0.5).obstacle_count == 0

    def test_binary_cloud_with_attachment(self, service: Service, feed: zenoh.Session) -> None:
        """A float32 cloud with its metadata in the attachment arrives whole."""
        pts = np.random.default_rng(3).uniform(-10, 10, size=(10_000, 3))
        payload, meta = encode_cloud(pts, stamp=time.time(), ttl=5.0)
        pub = publisher(feed, f"apf/{VID}/obstacles/lidar", "application/octet-stream")
        pub.put(payload, attachment=meta)
        service.wait_for(lambda: service.snapshot().obstacle_count == 10_000, "the cloud")
        (cloud,) = service.snapshot().obstacles.primitives
        np.testing.assert_array_equal(cloud.points, pts.astype(np.float32))

    def test_malformed_counted_last_good_stays(self, service: Service, feed: zenoh.Session) -> None:
        """A malformed report is counted with its error; the source's good report stays."""
        pub = publisher(feed, f"apf/{VID}/obstacles/lidar")
        put_report(pub, point(1, 0))
        service.wait_for(lambda: service.snapshot().obstacle_count == 1, "good report")
        pub.put(b'{"obstacles": [{"type": "sphere", "c": [0, 0], "r": -1}]}')
        service.wait_for(lambda: service.snapshot().rejected_reports == 1, "the rejection")
        snap = service.snapshot()
        assert centres(snap) == [[1, 0, -2]]
        assert snap.last_error is not None and "obstacles[0].r" in snap.last_error

    def test_body_frame_lands_where_vehicle_was(
        self, service: Service, feed: zenoh.Session
    ) -> None:
        """A body_frd report is placed with the pose at its stamp (heading east, 2 m ahead)."""
        stamp = time.time()
        service.fusion.record_pose(stamp - 1.0, np.array([0.0, 0.0, -5.0]), math.pi / 2)
        service.fusion.record_pose(stamp + 1.0, np.array([4.0, 0.0, -5.0]), math.pi / 2)
        publisher(feed, f"apf/{VID}/obstacles/camera").put(
            encode_report([point(2, 0, 0)], "body_frd", stamp, 5.0)
        )
        service.wait_for(lambda: service.snapshot().obstacle_count == 1, "body report")
        assert centres(service.snapshot()) == [[2, 2, -5]]

    def test_flood_does_not_block_other_keys(self, service: Service, feed: zenoh.Session) -> None:
        """Thousands of reports nobody drains are latest-wins: a goal behind them still arrives,
        and the superseded reports are counted."""
        # BLOCK on the feed side, so that the flood itself loses nothing before it reaches us
        pub = feed.declare_publisher(
            f"apf/{VID}/obstacles/lidar", congestion_control=zenoh.CongestionControl.BLOCK
        )
        wait_route(pub)
        goal_pub = publisher(feed, f"apf/{VID}/goal")
        for i in range(3000):
            put_report(pub, point(i, 0))
        goal_pub.put(b'{"position": [1, 2, -3]}')
        deadline = time.monotonic() + TIMEOUT_S
        while not service.goals:
            assert time.monotonic() < deadline, "goal stuck behind the flood"
            service.link.wakeup.wait(0.05)
            service.pump()
        assert service.dropped.get("reports_superseded", 0) > 0
        service.wait_for(lambda: centres(service.snapshot()) == [[2999, 0, -2]], "last report")


class TestPolicies:
    @pytest.fixture
    def service(self, endpoint: str) -> Iterator[Service]:
        feeds = FeedsConfig(sources={"lidar": SourceConfig(policy="required")})
        yield from make_service(endpoint, feeds)

    def test_required_silent_holds(self, service: Service, feed: zenoh.Session) -> None:
        """Held until the required source is heard, released, then held again once it expires."""
        assert service.snapshot().held
        stamp = time.time()
        publisher(feed, f"apf/{VID}/obstacles/lidar").put(
            encode_report([point(1, 0)], stamp=stamp, ttl=0.5)
        )
        service.wait_for(lambda: not service.fusion.snapshot(stamp).held, "release")
        later = service.fusion.snapshot(stamp + 0.6)
        assert later.held and "silent" in (later.hold_reason or "")

    def test_liveliness_token_dropped_is_dead(self, service: Service, feed: zenoh.Session) -> None:
        """The feed's token disappearing makes the required source dead at once (long ttl)."""
        token = feed.liveliness().declare_token(f"apf/{VID}/obstacles/lidar")
        put_report(publisher(feed, f"apf/{VID}/obstacles/lidar"), point(1, 0), ttl=60.0)
        service.wait_for(lambda: not service.snapshot().held, "the report")
        # The token's liveliness event travels apart from the report and may come after it.
        service.wait_for(lambda: service.snapshot().sources["lidar"].alive is True, "the token")
        token.undeclare()
        service.wait_for(lambda: service.snapshot().held, "death")
        snap = service.snapshot()
        assert "dead" in (snap.hold_reason or "") and snap.obstacle_count == 0


class TestGoalsAndState:
    def test_goals_in_order(self, service: Service, feed: zenoh.Session) -> None:
        """Position, replacing waypoints, then cancel arrive in order, decoded."""
        pub = publisher(feed, f"apf/{VID}/goal")
        pub.put(b'{"position": [1, 2, -3]}')
        pub.put(b'{"waypoints": [[0, 0, -3], [5, 0, -3]]}')
        pub.put(b'{"cancel": true}')
        service.wait_for(lambda: len(service.goals) == 3, "three goals")
        assert [g.kind for g in service.goals] == ["position", "waypoints", "cancel"]
        assert service.goals[1].waypoints == ((0, 0, -3), (5, 0, -3))

    def test_other_vehicle_state_received_own_ignored(
        self, service: Service, feed: zenoh.Session
    ) -> None:
        """Another vehicle's state arrives; our own published state is not fed back to us."""
        service.link.publish_state(encode_state([0, 0, -1], [0, 0, 0], None, time.time()))
        pub = publisher(feed, "apf/vehicle2/state")
        pub.put(encode_state([3.0, 4.0, -5.0], [1.0, 0, 0], (47.0, 8.0, 500.0), time.time()))
        service.wait_for(lambda: "vehicle2" in service.states, "vehicle2 state")
        assert set(service.states) == {"vehicle2"}
        assert service.states["vehicle2"].position == (3.0, 4.0, -5.0)

    def test_status_and_state_reach_subscribers(
        self, service: Service, feed: zenoh.Session
    ) -> None:
        """publish_status and publish_state reach a subscriber on the other peer."""
        got: dict[str, bytes] = {}
        sub_status = feed.declare_subscriber(
            f"apf/{VID}/status", lambda s: got.setdefault("status", s.payload.to_bytes())
        )
        sub_state = feed.declare_subscriber(
            f"apf/{VID}/state", lambda s: got.setdefault("state", s.payload.to_bytes())
        )
        deadline = time.monotonic() + TIMEOUT_S
        while len(got) < 2:
            # publish until heard: the subscriptions need a moment to propagate
            assert time.monotonic() < deadline, "status/state never arrived"
            service.link.publish_status(b'{"state": "idle"}')
            service.link.publish_state(encode_state([1, 2, 3], [0, 0, 0], None, 1.0))
            time.sleep(0.02)
        assert json.loads(got["status"]) == {"state": "idle"}
        assert decode_state(got["state"]).position == (1, 2, 3)
        sub_status.undeclare()
        sub_state.undeclare()

    def test_vehicle_token_visible(self, service: Service, feed: zenoh.Session) -> None:
        """The service's liveliness token on apf/<vid>/state can be queried by others."""
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            replies = list(feed.liveliness().get(f"apf/{VID}/state", timeout=1.0))
            keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
            if keys:
                break
            assert time.monotonic() < deadline, "no token"
        assert keys == [f"apf/{VID}/state"]


def test_close_closes_session(endpoint: str) -> None:
    """Leaving the context closes the session (so the interpreter can exit); close is idempotent."""
    with ZenohLink(ZenohConfig(listen=(endpoint,)), VID) as link:
        pass
    assert link.session.is_closed()
    link.close()
