"""The vehicle's recent poses (local NED position, ATTITUDE's yaw, roll and pitch, by unix time):
where a body-frame report, a ROS 2 sensor message or a proximity reading was taken, at its stamp.

Pure and bounded (POSE_HISTORY_LEN poses). Imports errors only: nothing of the fusion's reports,
the codecs or the links.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from apf_companion.errors import ReportError

POSE_HISTORY_LEN = 512  # poses kept (about 10 s at 50 Hz)
POSE_TOLERANCE_S = 0.5  # a stamp may lie this far outside the pose history, s

Pose = tuple[np.ndarray, float, float, float]  # position, yaw, roll, pitch


class PoseHistory:
    """A short, time-sorted history of poses; ``at`` interpolates between two of them."""

    def __init__(self) -> None:
        # (t, position, yaw, roll, pitch): ATTITUDE's angles, rad
        self._poses: deque[tuple[float, np.ndarray, float, float, float]] = deque(
            maxlen=POSE_HISTORY_LEN
        )

    def record(
        self,
        t: float,
        position: np.ndarray,
        yaw_rad: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> None:
        """The vehicle's local NED position and attitude (ATTITUDE's 3-2-1 Euler angles of body
        FRD about NED) at ``t`` (unix s), in time order."""
        pos = np.asarray(position, dtype=np.float64).reshape(-1)
        if pos.shape[0] == 2:
            pos = np.append(pos, 0.0)
        if self._poses and t < self._poses[-1][0]:
            return  # out of order: the history stays sorted
        if self._poses and t == self._poses[-1][0]:
            # the same vehicle sample seen again on the next tick: keep one entry per stamp,
            # so the bounded history covers time rather than repeats
            self._poses.pop()
        self._poses.append((t, pos[:3].copy(), float(yaw_rad), float(roll_rad), float(pitch_rad)))

    def at(self, stamp: float, what: str = "body_frd report") -> Pose:
        """Position, yaw, roll and pitch at ``stamp``, interpolated; the nearest end within
        POSE_TOLERANCE_S. ReportError (naming ``what``) when the history does not reach it."""
        if not self._poses:
            raise ReportError("frame", f"{what} but no vehicle pose is known yet")
        first_t, first_p, first_y, first_r, first_q = self._poses[0]
        last_t, last_p, last_y, last_r, last_q = self._poses[-1]
        if stamp <= first_t:
            if first_t - stamp > POSE_TOLERANCE_S:
                raise ReportError(
                    "stamp", f"{what} {first_t - stamp:.2f} s older than the pose history"
                )
            return first_p, first_y, first_r, first_q
        if stamp >= last_t:
            if stamp - last_t > POSE_TOLERANCE_S:
                raise ReportError(
                    "stamp", f"{what} {stamp - last_t:.2f} s newer than the last pose"
                )
            return last_p, last_y, last_r, last_q
        # sorted: the first pose after the stamp, by bisection on the deque itself (a list of
        # the times made for each look cost more than the rest of it)
        hi = bisect.bisect_right(self._poses, stamp, key=_time)
        t0, p0, y0, r0, q0 = self._poses[hi - 1]
        t1, p1, y1, r1, q1 = self._poses[hi]
        w = 0.0 if t1 == t0 else (stamp - t0) / (t1 - t0)
        # each angle along the shorter arc, so 179 deg -> -179 deg passes through 180, not 0
        return (
            p0 + w * (p1 - p0),
            y0 + w * _arc(y0, y1),
            r0 + w * _arc(r0, r1),
            q0 + w * _arc(q0, q1),
        )


def _time(pose: tuple[float, np.ndarray, float, float, float]) -> float:
    return pose[0]


def _arc(a: float, b: float) -> float:
    """b - a wrapped to (-pi, pi]: the shorter way round."""
    return math.atan2(math.sin(b - a), math.cos(b - a))
