"""The stub's simulated range sensor: the world's obstacles within range, published on Zenoh.

`sense` (pure) turns the world, the vehicle truth and a noise generator into what a sensor would
report, as primitives or as a cloud of points sampled on the surfaces facing the vehicle, in
``local_ned`` or ``body_frd`` (docs/interfaces.md). `ZenohSensor` owns the Zenoh session, the
publisher (congestion control DROP: a late scan is worth nothing) and the liveliness token on the
report key (DESIGN.md: its disappearance is the feed's death).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from apf_companion.codec.reports import encode_cloud, encode_report
from apf_companion.geometry import Primitive
from sitl.kinematics import VehicleState
from sitl.world import World

SensorFrame = Literal["local_ned", "body_frd"]
SensorFormat = Literal["primitives", "cloud-json", "cloud-binary"]
SENSOR_FRAMES: tuple[SensorFrame, ...] = ("local_ned", "body_frd")
SENSOR_FORMATS: tuple[SensorFormat, ...] = ("primitives", "cloud-json", "cloud-binary")
MAX_CLOUD_POINTS = 20000  # a scan larger than this is thinned evenly (receivers cap points too)


@dataclass(frozen=True)
class SensorParams:
    """Range (m), output frame and format, noise (m, 1 sigma), cloud sample spacing (m)."""

    range_m: float
    frame: SensorFrame = "local_ned"
    format: SensorFormat = "primitives"
    noise_m: float = 0.0
    cloud_spacing_m: float = 0.2


def _skeleton_samples(prim: Primitive, spacing_m: float) -> np.ndarray:
    """Points every ``spacing_m`` along the primitive's vertices and edges (K, dim)."""
    pts = prim.points
    if prim.kind in ("point", "sphere", "cloud") or pts.shape[0] == 1:
        return pts
    edges = pts
    if prim.kind == "polygon":
        edges = np.vstack([pts, pts[:1]])
    out = [edges[:1]]
    for a, b in itertools.pairwise(edges):
        n = max(math.ceil(float(np.linalg.norm(b - a)) / spacing_m), 1)
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.vstack(out)


def _ball_samples(prim: Primitive, position: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points ``spacing_m`` apart on a sphere's skin (a disc's rim at the vehicle's altitude in
    2-D), the half facing the vehicle."""
    centre, r = prim.points[0], prim.radius
    if prim.dim == 2:
        n = max(math.ceil(2.0 * math.pi * r / spacing_m), 8)
        angle = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        normals = np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=1)
        centre = np.array([centre[0], centre[1], position[2]])
    else:
        # A Fibonacci lattice: near-uniform points on the sphere.
        n = max(math.ceil(4.0 * math.pi * r * r / (spacing_m * spacing_m)), 16)
        k = np.arange(n) + 0.5
        polar = np.arccos(1.0 - 2.0 * k / n)
        azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
        normals = np.stack(
            [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)],
            axis=1,
        )
    facing = normals @ (position - centre) > 0.0
    return centre + r * normals[facing]


def surface_cloud(
    primitives: tuple[Primitive, ...], position: np.ndarray, range_m: float, spacing_m: float
) -> np.ndarray:
    """(N, 3) points on the obstacle surfaces facing ``position`` and within ``range_m`` of it.

    A 2-D primitive spans every altitude: its samples are taken at the vehicle's altitude. An
    inflated primitive (radius > 0) is sampled on its skin, on the side facing the vehicle.
    """
    clouds = []
    for prim in primitives:
        if prim.kind in ("sphere", "point") and prim.radius > 0:
            clouds.append(_ball_samples(prim, position, spacing_m))
            continue
        skel = _skeleton_samples(prim, spacing_m)
        if prim.dim == 2:
            skel = np.hstack([skel, np.full((skel.shape[0], 1), position[2])])
        if prim.radius > 0:
            toward = position - skel
            if prim.dim == 2:
                toward[:, 2] = 0.0
            norm = np.linalg.norm(toward, axis=1, keepdims=True)
            skel = skel + np.where(norm > 1e-9, toward / np.maximum(norm, 1e-9), 0.0) * prim.radius
        clouds.append(skel)
    if not clouds:
        return np.zeros((0, 3))
    cloud = np.vstack(clouds)
    cloud = cloud[np.linalg.norm(cloud - position, axis=1) <= range_m]
    if cloud.shape[0] > MAX_CLOUD_POINTS:
        cloud = cloud[np.linspace(0, cloud.shape[0] - 1, MAX_CLOUD_POINTS).astype(np.intp)]
    return cloud


def to_body_frd(points: np.ndarray, state: VehicleState) -> np.ndarray:
    """Local NED points (K, 2 or 3) as seen from the vehicle: x forward, y right, z down."""
    rel = points - np.asarray(state.position[: points.shape[1]])
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    out = rel.copy()
    out[:, 0] = c * rel[:, 0] + s * rel[:, 1]
    out[:, 1] = -s * rel[:, 0] + c * rel[:, 1]
    return out


@dataclass(frozen=True)
class Scan:
    """One sensor output: primitives, or a cloud (N, 3), in ``frame``."""

    frame: SensorFrame
    primitives: tuple[Primitive, ...]
    cloud: np.ndarray | None


def sense(
    world: World, state: VehicleState, params: SensorParams, rng: np.random.Generator
) -> Scan:
    """What the sensor sees from ``state`` (pure but for drawing noise from ``rng``)."""
    position = np.asarray(state.position, dtype=np.float64)
    seen = world.within(state.position, params.range_m)

    def finish(points: np.ndarray) -> np.ndarray:
        if params.noise_m > 0:
            points = points + rng.normal(0.0, params.noise_m, points.shape)
        return to_body_frd(points, state) if params.frame == "body_frd" else points

    if params.format == "primitives":
        prims = tuple(Primitive(p.kind, finish(p.points), p.radius) for p in seen)
        return Scan(params.frame, prims, None)
    cloud = surface_cloud(seen, position, params.range_m, params.cloud_spacing_m)
    return Scan(params.frame, (), finish(cloud) if cloud.shape[0] else cloud)


def encode_scan(
    scan: Scan, fmt: SensorFormat, stamp: float, ttl: float
) -> tuple[bytes, bytes | None]:
    """(payload, attachment) of a scan in the chosen wire format (docs/interfaces.md)."""
    if fmt == "primitives":
        return encode_report(scan.primitives, scan.frame, stamp, ttl), None
    cloud = scan.cloud if scan.cloud is not None else np.zeros((0, 3))
    if fmt == "cloud-binary":
        return encode_cloud(cloud, scan.frame, stamp, ttl)
    # An empty scan is a report with no obstacles: it clears what the sensor saw before.
    prims = (Primitive("cloud", cloud, 0.0),) if cloud.shape[0] else ()
    return encode_report(prims, scan.frame, stamp, ttl), None


def sensor_key(prefix: str, vehicle_id: str) -> str:
    return f"{prefix}/{vehicle_id}/obstacles/sitl"


def zenoh_config(listen: tuple[str, ...], connect: tuple[str, ...]) -> Any:
    """A zenoh.Config for a peer on explicit endpoints, multicast scouting off."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


class SensorError(ValueError):
    """The sensor's Zenoh session cannot be opened (bad endpoint, port in use...)."""


class ZenohSensor:
    """The sensor's Zenoh session, publisher and liveliness token. `close` releases them all."""

    def __init__(
        self,
        key: str,
        fmt: SensorFormat,
        listen: tuple[str, ...],
        connect: tuple[str, ...],
    ) -> None:
        import zenoh

        self.key = key
        self.format = fmt
        self.published = 0
        self._encoding = (
            zenoh.Encoding.APPLICATION_OCTET_STREAM
            if fmt == "cloud-binary"
            else zenoh.Encoding.APPLICATION_JSON
        )
        try:
            self._session = zenoh.open(zenoh_config(listen, connect))
        except zenoh.ZError as exc:
            raise SensorError(
                f"--zenoh-listen {list(listen)} / --zenoh-connect {list(connect)}: {exc}"
            ) from None
        try:
            self._publisher = self._session.declare_publisher(
                key, encoding=self._encoding, congestion_control=zenoh.CongestionControl.DROP
            )
            self._token = self._session.liveliness().declare_token(key)
        except Exception:
            self._session.close()
            raise

    def publish(self, scan: Scan, stamp: float, ttl: float) -> None:
        payload, attachment = encode_scan(scan, self.format, stamp, ttl)
        if attachment is None:
            self._publisher.put(payload)
        else:
            self._publisher.put(payload, attachment=attachment)
        self.published += 1

    def close(self) -> None:
        try:
            self._token.undeclare()
            self._publisher.undeclare()
        finally:
            self._session.close()
