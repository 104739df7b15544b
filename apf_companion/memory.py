"""Memory for narrow sensors: returns kept in the world frame after they leave the view. Pure.

A depth camera sees 60-90 degrees; a source replaced whole by each message forgets an obstacle
the moment the vehicle turns away from it. `SensorMemory` keeps every return (local NED) for
``memory_s`` after it was last seen, and clears a remembered return where the sensor now sees
free space through it: inside the view of the latest message (a scan's beams, a depth image's
pixels), nearer than what that ray saw. A remembered return the sensor cannot see now (outside
its view, or behind a nearer return) stays until its time is up.
"""

from __future__ import annotations

import math

import numpy as np

from apf_companion.codec.ros2 import DepthView, ScanView

# A remembered return is seen through when the ray saw free space this far beyond it, m: the
# sensors' noise and the voxel the returns are thinned to, so a return re-seen in place stays.
CLEAR_MARGIN_M = 0.15
# A 2-D scan sees its own plane only: a return this far out of the plane (plus 2 % of its
# distance, a vehicle's tilt between messages) is outside the view, m.
SCAN_PLANE_M = 0.1


class SensorMemory:
    """The remembered returns of one sensor source, in local NED, with when each was seen."""

    def __init__(self, memory_s: float, max_points: int) -> None:
        self.memory_s = memory_s
        self.max_points = max_points
        self._points = np.empty((0, 3))
        self._seen = np.empty((0,))

    def update(
        self,
        current: np.ndarray,
        stamp: float,
        view: ScanView | DepthView | None,
        rotation: np.ndarray,
        origin: np.ndarray,
    ) -> np.ndarray:
        """Remember ``current`` (local NED returns of a message at ``stamp``, its sensor frame
        mapped to local NED by p -> rotation p + origin) and return it with what is still
        remembered: not older than memory_s, not seen through by this message's view."""
        fresh = stamp - self._seen <= self.memory_s
        old, seen = self._points[fresh], self._seen[fresh]
        if old.shape[0] and view is not None:
            in_sensor = (old - origin) @ rotation  # rotation^T (p - origin), row by row
            cleared = _seen_through(in_sensor, view)
            old, seen = old[~cleared], seen[~cleared]
        points = np.vstack((current, old))
        times = np.concatenate((np.full(current.shape[0], stamp), seen))
        if points.shape[0] > self.max_points:  # the newest first
            points, times = points[: self.max_points], times[: self.max_points]
        self._points, self._seen = points, times
        return points


def _seen_through(points: np.ndarray, view: ScanView | DepthView) -> np.ndarray:
    """Which of ``points`` (the sensor's frame) lie in the view, nearer than its free space."""
    if isinstance(view, ScanView):
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        distance = np.hypot(x, y)
        n = view.free.shape[0]
        inc = view.angle_increment if view.angle_increment != 0.0 else math.inf
        beam = np.rint((np.arctan2(y, x) - view.angle_min) / inc)
        # a full circle's beams wrap: an angle just below angle_min is the last beam's
        if abs(inc * n) >= 2.0 * math.pi - abs(inc):
            beam = np.mod(beam, n)
        inside = (beam >= 0) & (beam < n) & (np.abs(z) <= SCAN_PLANE_M + 0.02 * distance)
        free = np.zeros_like(distance)
        free[inside] = view.free[beam[inside].astype(np.int64)]
        return inside & (distance + CLEAR_MARGIN_M < free)
    camera = view.camera
    x, y, depth = points[:, 0], points[:, 1], points[:, 2]
    ahead = depth > 0.0
    safe = np.where(ahead, depth, 1.0)
    u = np.rint((camera.fx * x / safe + camera.cx) / view.stride)
    v = np.rint((camera.fy * y / safe + camera.cy) / view.stride)
    rows, cols = view.free.shape
    inside = ahead & (u >= 0) & (u < cols) & (v >= 0) & (v < rows)
    free = np.zeros_like(depth)
    free[inside] = view.free[v[inside].astype(np.int64), u[inside].astype(np.int64)]
    return inside & (depth + CLEAR_MARGIN_M < free)
