"""Parser hygiene shared by the processes' MAVLink links."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2


def start_datagram(mav: mavlink2.MAVLink) -> None:
    """Forget any partial frame before parsing a new UDP datagram.

    A datagram carries whole frames (no MAVLink sender splits one across datagrams), so
    bytes left from an earlier datagram can only be a broken or hostile one: kept, they
    would swallow the start of the next peer's frame (one stray datagram ending in a
    magic byte cost the next real message).
    """
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
