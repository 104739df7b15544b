"""The Zenoh edge of the service: one session, the feeds in, status and state out (CONTRACT 3, 4).

`ZenohLink` owns the session and everything declared on it. It decodes nothing: subscriber
callbacks keep each sample in bounded buffers and set `wakeup`; the control loop calls `drain()`
and hands the raw reports to `codec.reports` and `fusion` on its own thread. An obstacle report
wakes the loop only when the owner's `urgent` hook (if set) says it must be seen at once; the
others wait in the buffers for the loop's next `drain()`, so a flood of reports that change
nothing urgent costs no thread switch per report.

ROS 2 topics (``ros2.topics``) are read as rmw_zenoh puts them on Zenoh: the data key
``<domain_id>/<topic without its leading slash>/<DDS type>/<type hash>`` (rmw_zenoh's
docs/design.md, "Topic and Service name mapping to Zenoh key expressions"), subscribed with the
hash as a wildcard so that every distro's hash of the type matches; the CDR payload goes to the
fusion as it came, latest-wins per topic like any report. The attachment (sequence number,
source timestamp, gid) is not needed to read a sample and is not copied.

The traps of zenoh-python 1.x, and how this module keeps out of each:

- *A slow callback, or a channel nobody drains, stalls every other subscription of the session*:
  callbacks run on Zenoh's own threads and a FIFO channel that fills blocks them. Here every
  callback is O(1) (one dict store of the sample under a lock, set an event; the bytes are copied
  in `drain()`, only for the samples that are still the latest), except the `urgent` hook on a
  small report (at most URGENT_MAX_BYTES, copied at once and looked at without the lock), and
  every buffer is
  latest-wins or a bounded deque that drops its oldest entry, so nothing ever waits on the
  control loop. Drops are counted and returned by `drain()`.
- *A session that is never closed keeps the interpreter from exiting* (its threads hold the
  runtime): `ZenohLink` is a context manager and `close()` undeclares everything and closes the
  session in ``finally`` blocks, idempotently; the daemon closes it on every exit path.
- *``put`` drops under congestion by default*: for status and state that is right (both are
  periodic and the next sample supersedes the last; blocking would stall the control loop on a
  slow network), so both publishers declare ``CongestionControl.DROP`` explicitly. Feeds that
  must not lose a clearing ``[]`` report may publish with BLOCK on their side; we only read.
- *A peer that closes its session while its link to us is backed up can deliver one sample
  whose payload runs on into the next batch* (zenoh 1.x cuts the closing link's write in
  progress and then writes the rest of its queue on the same stream; the sample is so on
  arrival, in the callback: experiments/zenoh_payload_check.py). Nothing here can tell it from a
  payload sent so: the decoder judges it like any report (a JSON one so spliced holds the
  batch's binary header, so it is rejected whole as not UTF-8 or not JSON, named and counted).
- *Samples sent before a subscription has propagated are lost*: nothing here relies on the first
  sample (feeds repeat at their rate and a required source holds the vehicle until heard), and
  tests wait for the route with the publisher's ``matching_status`` before they publish.
  Liveliness is subscribed with ``history=True`` so tokens declared before us are seen.
"""

from __future__ import annotations

import contextlib
import json
import logging
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import Any

import zenoh

from apf_companion.config import Ros2Config, ZenohConfig
from apf_companion.errors import ConfigError, LinkUnavailableError

_DEFAULT = ZenohConfig()
log = logging.getLogger("apf_companion.zenoh")
_PUT = zenoh.SampleKind.PUT
MAX_GOALS = 16  # pending goal commands kept, oldest dropped first
MAX_LIVELINESS = 256  # pending liveliness changes kept, oldest dropped first
# Reports up to this size are shown to the `urgent` hook on arrival; a larger one always wakes
# the loop (judging it on Zenoh's thread would hold up every other subscription).
URGENT_MAX_BYTES = 4096


@dataclass(frozen=True)
class RawReport:
    """An obstacle report as received: source name, shared (``apf/shared/...``) or ours, Zenoh
    encoding string, payload and attachment bytes, receipt time (unix s)."""

    source: str
    shared: bool
    encoding: str
    payload: bytes
    attachment: bytes | None
    received_at: float


@dataclass(frozen=True)
class RawRos2:
    """A ROS 2 sample as received: the index of its entry in ``ros2.topics``, its CDR payload,
    receipt time (unix s)."""

    index: int
    payload: bytes
    received_at: float
    camera_info: bool = False  # the entry's CameraInfo topic, not its data


@dataclass(frozen=True)
class RawGoal:
    payload: bytes
    received_at: float


@dataclass(frozen=True)
class RawState:
    vehicle_id: str
    payload: bytes
    received_at: float


@dataclass(frozen=True)
class LivelinessChange:
    """A feed's liveliness token appeared (alive) or disappeared, at ``at`` (unix s)."""

    source: str
    shared: bool
    alive: bool
    at: float


@dataclass(frozen=True)
class Inbound:
    """Everything pending since the last `ZenohLink.drain`, in arrival order where it matters."""

    reports: tuple[RawReport, ...]  # the latest per source
    goals: tuple[RawGoal, ...]  # in order
    states: tuple[RawState, ...]  # the latest per other vehicle
    liveliness: tuple[LivelinessChange, ...]  # in order
    dropped: MappingProxyType[str, int]  # overwritten or refused by the buffers since last drain
    ros2: tuple[RawRos2, ...] = ()  # the latest per ROS 2 topic


_NOTHING = Inbound((), (), (), (), MappingProxyType({}))
CAMERA_INFO_DDS = "sensor_msgs::msg::dds_::CameraInfo_"


def ros2_key(domain_id: int, topic: str, dds_type: str, type_hash: str = "*") -> str:
    """rmw_zenoh's data key of a topic: ``<domain>/<topic without leading slash>/<type>/<hash>``."""
    return f"{domain_id}/{topic.lstrip('/')}/{dds_type}/{type_hash}"


def session_config(config: ZenohConfig) -> zenoh.Config:
    """The zenoh.Config for ``config``: the JSON5 file first (if any), then ``mode``, ``listen``
    and ``connect``; with a file, only the values that differ from our defaults override it.
    Multicast scouting and shared memory are off unless the file mentions them (zenoh's shared
    memory creates, opens and unlinks ``/dev/shm/*.zenoh`` files; without it the daemon writes no
    file at all). A missing or invalid file raises `ConfigError` at ``zenoh.config_file``."""
    if config.config_file is not None:
        path = Path(config.config_file)
        try:
            text = path.read_text(encoding="utf-8")
            conf = zenoh.Config.from_file(str(path))
        except (OSError, UnicodeDecodeError, zenoh.ZError) as exc:
            # zenoh's message names the unknown key and its line; keep it, drop the Rust location
            reason = str(exc).split(" at /", 1)[0]
            raise ConfigError("zenoh.config_file", f"{path}: {reason}") from None
        mentions_multicast = "multicast" in text
        mentions_shm = "shared_memory" in text
        override_mode = config.mode != _DEFAULT.mode
        override_listen = config.listen != _DEFAULT.listen
        override_connect = config.connect != _DEFAULT.connect
    else:
        conf = zenoh.Config()
        mentions_multicast = mentions_shm = False
        override_mode = override_listen = override_connect = True
    if override_mode:
        conf.insert_json5("mode", json.dumps(config.mode))
    if override_listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(config.listen)))
    if override_connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(config.connect)))
    if not mentions_multicast:
        conf.insert_json5("scouting/multicast/enabled", "false")
    if not mentions_shm:
        conf.insert_json5("transport/shared_memory/enabled", "false")
    return conf


def _endpoint_aliases(endpoint: str) -> frozenset[str]:
    """The link destinations a connect endpoint may show as: itself without its metadata and
    config (``?...``, ``#...``), and with its host resolved (``localhost`` links show
    ``127.0.0.1``)."""
    bare = endpoint.split("#", 1)[0].split("?", 1)[0]
    aliases = {endpoint, bare}
    protocol, slash, address = bare.partition("/")
    host, colon, port = address.rpartition(":")
    if slash and colon and port.isdigit():
        with contextlib.suppress(OSError, UnicodeError):
            for *_, sockaddr in socket.getaddrinfo(host.strip("[]"), int(port)):
                ip = str(sockaddr[0])
                aliases.add(
                    f"{protocol}/{ip}:{port}" if ":" not in ip else f"{protocol}/[{ip}]:{port}"
                )
    return frozenset(aliases)


class ZenohLink:
    """The session and its subscribers, publishers and liveliness token, for one vehicle."""

    def __init__(
        self,
        config: ZenohConfig,
        vehicle_id: str,
        *,
        max_sources: int = 64,
        clock: Callable[[], float] = time.time,
        ros2: Ros2Config | None = None,
    ) -> None:
        self.prefix = config.prefix
        self.vehicle_id = vehicle_id
        self.wakeup = threading.Event()  # set by the callbacks: the control loop may replan now
        # (encoding, payload) of a small obstacle report -> whether it must wake the control loop
        # (it may bring an obstacle closer); called on Zenoh's threads. None: every report wakes.
        self.urgent: Callable[[str, bytes], bool] | None = None
        self._clock = clock
        self._max_sources = max_sources
        self._lock = threading.Lock()
        # (shared, source) -> the latest sample, its receipt time and its bytes if already copied
        self._reports: dict[tuple[bool, str], tuple[zenoh.Sample, float, bytes | None]] = {}
        self._ros2_config = ros2 or Ros2Config()
        self._ros2: dict[tuple[int, bool], tuple[zenoh.Sample, float]] = {}
        self._goals: deque[RawGoal] = deque()
        self._states: dict[str, RawState] = {}
        self._liveliness: deque[LivelinessChange] = deque()
        self._dropped: dict[str, int] = {}
        self._declared: list[Any] = []
        self._closed = False
        self._own_state_key = f"{self.prefix}/{vehicle_id}/state"
        self._own_obstacles = f"{self.prefix}/{vehicle_id}/obstacles/"
        self._shared_obstacles = f"{self.prefix}/shared/obstacles/"
        try:
            self.session = zenoh.open(session_config(config))
        except zenoh.ZError as error:
            # A client (or a config file's exit_on_failure) with nobody at its endpoints: said
            # with the endpoints and the key, not as a traceback.
            raise LinkUnavailableError(
                f"zenoh: cannot open the session (zenoh.mode {config.mode}, zenoh.connect "
                f"{list(config.connect)}): {str(error).split('  at ', 1)[0]}"
            ) from error
        # connect endpoint -> the link destinations it may show as (its host resolved), and
        # whether a link to it is up: watched so that an unreachable one is said, with its name
        self._endpoints = {endpoint: _endpoint_aliases(endpoint) for endpoint in config.connect}
        self._endpoint_up = dict.fromkeys(config.connect, False)
        self._said_down: set[str] = set()  # endpoints the log last said were down
        try:
            self._declare()
            self._watch_endpoints()
        except BaseException:
            self.close()
            raise

    def _watch_endpoints(self) -> None:
        """A ``zenoh.connect`` endpoint nobody answers on logs nothing in Zenoh (it retries in
        silence, and "my feed never arrives" has no clue): say it at WARNING with the endpoint,
        and again when a link to it comes up or goes. Zenoh's link events (``session.info``,
        zenoh-python 1.10) carry each link's destination; the links up at once are read too,
        since the listener's history may miss one still being set up."""
        if not self._endpoints:
            return
        info = self.session.info
        self._declared.append(info.declare_link_events_listener(self._on_link_event, history=True))
        for link in info.links():
            self._link_changed(str(link.dst), up=True, quiet=True)
        with self._lock:
            down = [endpoint for endpoint, up in self._endpoint_up.items() if not up]
        with self._lock:
            self._said_down.update(down)
        for endpoint in down:
            log.warning(
                "zenoh: cannot reach zenoh.connect endpoint %s (nothing answers there yet): "
                "no feed or router through it until it comes up; Zenoh keeps trying",
                endpoint,
            )

    def _on_link_event(self, event: Any) -> None:
        self._link_changed(str(event.link.dst), up=event.kind == zenoh.SampleKind.PUT)

    def _link_changed(self, destination: str, up: bool, quiet: bool = False) -> None:
        for endpoint, aliases in self._endpoints.items():
            if destination not in aliases:
                continue
            # "up" is said only after "cannot reach" or "lost" was (the links of the start,
            # whichever way they are reported first, are not news)
            with self._lock:
                changed = self._endpoint_up[endpoint] != up
                self._endpoint_up[endpoint] = up
                news = changed and not quiet and (not up or endpoint in self._said_down)
                if news and up:
                    self._said_down.discard(endpoint)
                elif news:
                    self._said_down.add(endpoint)
            if news and up:
                log.warning("zenoh: zenoh.connect endpoint %s is up", endpoint)
            elif news:
                log.warning(
                    "zenoh: lost the link to zenoh.connect endpoint %s; Zenoh keeps trying",
                    endpoint,
                )

    def endpoints_up(self) -> dict[str, bool]:
        """Each ``zenoh.connect`` endpoint and whether a link to it is up now."""
        with self._lock:
            return dict(self._endpoint_up)

    def _declare(self) -> None:
        s = self.session
        p, vid = self.prefix, self.vehicle_id
        self._declared.append(s.declare_subscriber(f"{p}/{vid}/obstacles/*", self._on_report))
        self._declared.append(s.declare_subscriber(f"{p}/shared/obstacles/*", self._on_report))
        self._declared.append(s.declare_subscriber(f"{p}/{vid}/goal", self._on_goal))
        # Our own state is published at the control rate: never deliver it back to us.
        self._declared.append(
            s.declare_subscriber(
                f"{p}/*/state", self._on_state, allowed_origin=zenoh.Locality.REMOTE
            )
        )
        r2 = self._ros2_config
        for index, entry in enumerate(r2.topics):
            key = ros2_key(r2.domain_id, entry.topic, entry.dds_type)
            self._declared.append(s.declare_subscriber(key, self._ros2_callback(index, False)))
            if entry.camera_info is not None:
                info = ros2_key(r2.domain_id, entry.camera_info, CAMERA_INFO_DDS)
                self._declared.append(s.declare_subscriber(info, self._ros2_callback(index, True)))
        live = s.liveliness()
        for key in (f"{p}/{vid}/obstacles/*", f"{p}/shared/obstacles/*"):
            self._declared.append(live.declare_subscriber(key, self._on_liveliness, history=True))
        drop = zenoh.CongestionControl.DROP
        self._status_pub = s.declare_publisher(
            f"{p}/{vid}/status", encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=drop
        )
        self._declared.append(self._status_pub)
        self._state_pub = s.declare_publisher(
            self._own_state_key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=drop
        )
        self._declared.append(self._state_pub)
        self._declared.append(live.declare_token(self._own_state_key))

    # --- callbacks: Zenoh threads; O(1), never block -------------------------------------------

    def _wake(self) -> None:
        # Event.set takes a condition lock and notifies: skip it while the event is still set
        if not self.wakeup.is_set():
            self.wakeup.set()

    def _count(self, reason: str) -> None:
        self._dropped[reason] = self._dropped.get(reason, 0) + 1

    def _source_of(self, key: str) -> tuple[bool, str] | None:
        if key.startswith(self._own_obstacles):
            return False, key[len(self._own_obstacles) :]
        if key.startswith(self._shared_obstacles):
            return True, key[len(self._shared_obstacles) :]
        return None

    def _on_report(self, sample: zenoh.Sample) -> None:
        where = self._source_of(str(sample.key_expr))
        if where is None or sample.kind != _PUT:
            return
        # keep the sample itself: its bytes are copied in drain(), only for the latest per
        # source, so a flood costs a dict store per sample and not a payload copy
        received_at = self._clock()
        payload: bytes | None = None
        wake = True
        urgent = self.urgent
        if urgent is not None and len(sample.payload) <= URGENT_MAX_BYTES:
            payload = sample.payload.to_bytes()
            try:
                wake = urgent(str(sample.encoding), payload)
            except Exception:  # a hook that cannot tell must not lose the report: wake
                log.exception("urgent hook failed on a report of %s", where[1])
        with self._lock:
            if where in self._reports:
                self._count("reports_superseded")
            elif len(self._reports) >= self._max_sources:
                self._count("reports_sources")
                return
            self._reports[where] = (sample, received_at, payload)
        if wake:
            self._wake()

    def _ros2_callback(self, index: int, camera_info: bool) -> Callable[[zenoh.Sample], None]:
        where = (index, camera_info)

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != _PUT:
                return
            received_at = self._clock()
            with self._lock:
                if where in self._ros2:
                    self._count("ros2_superseded")
                self._ros2[where] = (sample, received_at)
            self._wake()

        return on_sample

    def _on_goal(self, sample: zenoh.Sample) -> None:
        if sample.kind != _PUT:
            return
        goal = RawGoal(sample.payload.to_bytes(), self._clock())
        with self._lock:
            if len(self._goals) >= MAX_GOALS:
                self._goals.popleft()
                self._count("goals")
            self._goals.append(goal)
        self._wake()

    def _on_state(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if key == self._own_state_key or sample.kind != _PUT:
            return
        vid = key[len(self.prefix) + 1 : -len("/state")]
        if vid == "shared":
            return
        state = RawState(vid, sample.payload.to_bytes(), self._clock())
        with self._lock:
            if vid in self._states:
                self._count("states_superseded")
            elif len(self._states) >= self._max_sources:
                self._count("states_vehicles")
                return
            self._states[vid] = state
        # no wake: the next tick takes the newest state of every vehicle (the fleet term
        # extrapolates it by its age), so N vehicles at the control rate cost no extra loop

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        where = self._source_of(str(sample.key_expr))
        if where is None:
            return
        change = LivelinessChange(where[1], where[0], sample.kind == _PUT, self._clock())
        with self._lock:
            if len(self._liveliness) >= MAX_LIVELINESS:
                self._liveliness.popleft()
                self._count("liveliness")
            self._liveliness.append(change)
        self._wake()

    # --- the control loop's side --------------------------------------------------------------

    def drain(self) -> Inbound:
        """Everything pending, without blocking; clears the buffers and `wakeup`."""
        with self._lock:
            self.wakeup.clear()
            if not (
                self._reports
                or self._ros2
                or self._goals
                or self._states
                or self._liveliness
                or self._dropped
            ):
                return _NOTHING  # most ticks: nothing arrived
            pending = self._reports
            self._reports = {}
            pending_ros2 = self._ros2
            self._ros2 = {}
            goals = tuple(self._goals)
            states = tuple(self._states.values())
            liveliness = tuple(self._liveliness)
            dropped = MappingProxyType(dict(self._dropped))
            self._goals.clear()
            self._states.clear()
            self._liveliness.clear()
            self._dropped.clear()
        reports = []
        for (shared, source), (sample, received_at, payload) in pending.items():
            attachment = sample.attachment
            reports.append(
                RawReport(
                    source,
                    shared,
                    str(sample.encoding),
                    sample.payload.to_bytes() if payload is None else payload,
                    attachment.to_bytes() if attachment is not None else None,
                    received_at,
                )
            )
        # a topic's CameraInfo before its images (True sorts after False: reversed)
        ros2 = tuple(
            RawRos2(index, sample.payload.to_bytes(), received_at, info)
            for (index, info), (sample, received_at) in sorted(
                pending_ros2.items(), key=lambda item: (item[0][0], not item[0][1])
            )
        )
        return Inbound(tuple(reports), goals, states, liveliness, dropped, ros2)

    def publish_status(self, payload: bytes) -> None:
        """Put ``payload`` (status JSON) on ``<prefix>/<vid>/status``; dropped if congested."""
        self._status_pub.put(payload)

    def publish_state(self, payload: bytes) -> None:
        """Put ``payload`` (state JSON) on ``<prefix>/<vid>/state``; dropped if congested."""
        self._state_pub.put(payload)

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent), so the process can exit."""
        if self._closed:
            return
        self._closed = True
        try:
            for entity in reversed(self._declared):
                # already gone with a failing session: closing below must still run
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()
            self._declared.clear()
        finally:
            self.session.close()

    def __enter__(self) -> ZenohLink:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
