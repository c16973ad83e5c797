"""``WireItem`` <-> mission item messages, and STATUSTEXT texts longer than one message.

MISSION_ITEM_INT carries x / y as 1e7-scaled integers for global frames and as
1e4-scaled metres for local ones; the legacy MISSION_ITEM carries floats, so its x / y
are scaled here (a non-finite legacy x / y becomes 0: only positionless items get that
far).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink2

from missions.mission import WireItem
from missions.wire.constants import STATUSTEXT_CHARS

M = mavlink2
# Frames whose x / y are degrees (MAV_FRAME_GLOBAL, _RELATIVE_ALT, _INT, _RELATIVE_ALT_INT);
# MISSION (2) and the local frames are 1e4-scaled metres (or nothing).
_DEGREE_FRAMES = (0, 3, 5, 6)


def _int_scale(frame: int) -> float:
    return 1e7 if frame in _DEGREE_FRAMES else 1e4


def wire_item(msg: mavlink2.MAVLink_message) -> WireItem:
    """WireItem from MISSION_ITEM_INT, or from legacy MISSION_ITEM (float x / y)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = _int_scale(msg.frame)
        x = round(x * scale) if math.isfinite(x) else 0
        y = round(y * scale) if math.isfinite(y) else 0
    return WireItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                    msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
                    getattr(msg, "mission_type", 0))


def item_int_message(w: WireItem, target_system: int, target_component: int, *,
                     mission_type: int | None = None) -> mavlink2.MAVLink_mission_item_int_message:
    """MISSION_ITEM_INT carrying ``w`` (its own mission type unless one is given)."""
    return M.MAVLink_mission_item_int_message(
        target_system, target_component, w.seq, w.frame, w.command, w.current,
        w.autocontinue, w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z,
        w.mission_type if mission_type is None else mission_type)


def item_message(w: WireItem, target_system: int, target_component: int, *,
                 mission_type: int | None = None) -> mavlink2.MAVLink_mission_item_message:
    """Legacy MISSION_ITEM (float x / y) carrying ``w``."""
    scale = _int_scale(w.frame)
    return M.MAVLink_mission_item_message(
        target_system, target_component, w.seq, w.frame, w.command, w.current,
        w.autocontinue, w.param1, w.param2, w.param3, w.param4, w.x / scale, w.y / scale,
        w.z, w.mission_type if mission_type is None else mission_type)


class TextIds:
    """The STATUSTEXT ids of one sender (1..65535, then 1 again)."""

    def __init__(self) -> None:
        self._last = 0

    def next(self) -> int:
        self._last = self._last % 65535 + 1
        return self._last


def statustext_messages(text: str, severity: int, *, ids: TextIds | None = None
                        ) -> list[mavlink2.MAVLink_statustext_message]:
    """STATUSTEXT for ``text``: one message when it fits in 50 bytes, else MAVLink 2
    chunks (one id from ``ids``, chunk_seq 0.., the last one shorter or padded); without
    ``ids`` a long text is cut to one message (not splitting a UTF-8 character)."""
    data = text.encode()
    if len(data) <= STATUSTEXT_CHARS or ids is None:
        cut = data[:STATUSTEXT_CHARS].decode("utf-8", errors="ignore").encode()
        return [M.MAVLink_statustext_message(severity, cut)]
    text_id = ids.next()
    return [M.MAVLink_statustext_message(severity, data[at:at + STATUSTEXT_CHARS], text_id,
                                         seq)
            for seq, at in enumerate(range(0, len(data), STATUSTEXT_CHARS))]
