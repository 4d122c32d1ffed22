"""MAVLink 2 message signing: keys, timestamps, and a parser that checks the HMAC first."""

import hashlib
import hmac

from protocol.mavlink import dialect

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01T00:00:00Z, the origin of signing timestamps."""
TIMESTAMP_UNITS_PER_S = 100_000
"""Signing timestamps count 10 us units."""


def key_from_hex(text: str) -> bytes:
    """Parse a 32-byte signing key given as 64 hex digits (as the CLI takes it)."""
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise ValueError("signing key must be hexadecimal digits") from None
    if len(key) != KEY_BYTES:
        raise ValueError(f"signing key must be {KEY_BYTES} bytes ({2 * KEY_BYTES} hex digits)")
    return key


def signing_timestamp(unix_time_s: float) -> int:
    """Signing timestamp for a Unix time: 10 us units since 2015-01-01 UTC."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def sign_outgoing(mav: dialect.MAVLink, key: bytes, link_id: int, unix_time_s: float) -> None:
    """Sign every frame mav packs from now on with key, as stream link_id."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(unix_time_s)


def keep_fresh(mav: dialect.MAVLink, unix_time_s: float) -> None:
    """Before packing: a signed stream's timestamp no older than wall time, so a peer that
    starts later accepts it (pymavlink only adds one per frame)."""
    if mav.signing.secret_key is not None:
        mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp(unix_time_s))


class Parser(dialect.MAVLink):
    """The dialect's parser, with the signature's HMAC checked before the replay state is touched.

    pymavlink 2.4.50 records a frame's timestamp for its (link id, system, component) stream
    before comparing the HMAC, so one forged frame with a far-future timestamp would make every
    genuine frame of that stream look replayed. After a rejected signature,
    ``signature_fault`` says why: "bad_signature" (HMAC mismatch) or "replayed" (timestamp not
    newer than the stream's last one, or a new stream more than a minute behind our clock).
    """

    signature_fault: str | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        """Verify a signed frame: HMAC first, then pymavlink's timestamp and replay rules."""
        key = self.signing.secret_key
        expected = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            self.signature_fault = "bad_signature"
            return False
        if not super().check_signature(msgbuf, srcSystem, srcComponent):
            self.signature_fault = "replayed"
            return False
        return True
