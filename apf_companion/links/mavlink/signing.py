"""MAVLink 2 message signing: the key file, the signing timestamp, and our acceptance test for
signed frames (https://mavlink.io/en/guide/message_signing.html).

Owns the key from the moment it is read and the count of refused unsigned frames. Imports only
errors of ours: nothing of the package (not the link, the state or the commands).
"""

from __future__ import annotations

import hashlib
import hmac
import stat
import time
from pathlib import Path
from typing import Any

from apf_companion.errors import ConfigError

_SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z: the signing timestamp's zero
_NEW_STREAM_WINDOW = 6_000_000  # a new signed stream may lag ours by one minute (10 us units)


class SigningKeyError(ConfigError):
    """A signing key file that cannot be used: missing, malformed, or open to other users."""


def load_signing_key(path: str | Path, where: str = "vehicle.signing.key_file") -> bytes:
    """The 32-byte key from a file of 64 hex digits (surrounding whitespace allowed). Refused if
    it is not a regular file, or if group or others may read or write it (chmod 600)."""
    file = Path(path)
    try:
        info = file.stat()
    except OSError as error:
        raise SigningKeyError(where, f"cannot read {file}: {error.strerror}") from error
    if not stat.S_ISREG(info.st_mode):
        raise SigningKeyError(where, f"{file} is not a regular file")
    if info.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        mode = stat.S_IMODE(info.st_mode)
        raise SigningKeyError(
            where, f"{file} is open to group or others (mode {mode:04o}); chmod 600 {file}"
        )
    try:
        text = file.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError) as error:
        raise SigningKeyError(where, f"cannot read {file} as 64 hex digits") from error
    if len(text) != 64 or any(c not in "0123456789abcdefABCDEF" for c in text):
        raise SigningKeyError(where, f"{file} must hold exactly 64 hex digits (a 32-byte key)")
    return bytes.fromhex(text)


def signing_now() -> int:
    """The signing timestamp of this instant: 10 us units since 2015-01-01 (never negative)."""
    return max(0, int((time.time() - _SIGNING_EPOCH_UNIX_S) * 100_000))


class Signer:
    """One key on one pymavlink connection: set up with :meth:`attach`, then pymavlink calls
    :meth:`allow_unsigned` and :meth:`check_signature` from its parser (under the link's I/O
    lock), and :meth:`stamp` is called before every send."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        self.unsigned_seen = 0  # frames without a valid signature (badly signed ones included)
        self._mav: Any = None

    def attach(self, conn: Any, link_id: int) -> None:
        """Sign everything ``conn`` sends and accept only frames that pass our check."""
        conn.setup_signing(
            self.key,
            sign_outgoing=True,
            allow_unsigned_callback=self.allow_unsigned,
            initial_timestamp=signing_now(),
            link_id=link_id,
        )
        self._mav = conn.mav
        # pymavlink's own check records a packet's timestamp before it verifies the
        # signature, so one forged packet with a far-future timestamp would make every
        # genuine packet after it look like a replay: verify first, then move the window.
        conn.mav.check_signature = self.check_signature

    def counts(self) -> dict[str, int]:
        """unsigned_dropped and bad_signature so far. pymavlink asks the unsigned callback about
        badly signed frames too: each refused frame is counted once, under its reason."""
        bad = int(self._mav.signing.badsig_count) if self._mav is not None else 0
        return {"unsigned_dropped": self.unsigned_seen - bad, "bad_signature": bad}

    def stamp(self, mav: Any) -> None:
        """The signing spec wants the timestamp to follow real time (10 us units since
        2015-01-01), not only count packets: a vehicle that restarts accepts a new stream only
        if its timestamp is no more than a minute behind its own."""
        mav.signing.timestamp = max(mav.signing.timestamp, signing_now())

    def allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        # Called by pymavlink for every packet without a valid signature while signing is on;
        # badly signed ones are also counted in signing.badsig_count, unsigned ones only here.
        del mav, msg_id
        self.unsigned_seen += 1
        return False

    def check_signature(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        """The signing spec's acceptance test for one signed frame (called by pymavlink's
        parser, under the link's I/O lock): a valid signature, then a timestamp newer than the
        last one of its (link id, system, component) stream, or for a new stream at most a
        minute behind ours."""
        signing = self._mav.signing
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (link_id, src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            return False  # a replay, or out of order
        if last is None and timestamp + _NEW_STREAM_WINDOW < signing.timestamp:
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True
