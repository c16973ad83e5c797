"""MAVLink mission protocol (the _INT messages) with atomic upload, PX4 behaviour.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT(seq) ... -> MISSION_ACK. Items arrive
into a staging list; only a complete, valid upload replaces the stored plan, so an
error, a timeout or a cancelled transfer leaves the previous mission untouched.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT.
Legacy MISSION_REQUEST / MISSION_ITEM (float) are answered too, as PX4 does.

Protocol timeouts use the wall clock (``time.monotonic``), not simulated time: they are
about how fast the peer answers, which does not speed up with ``--speedup``.
The mission spec's values: 1.5 s for the first item, 0.25 s per item after that, five
retries of each request, then MAV_MISSION_OPERATION_CANCELLED.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from missions.mission import MissionError, MissionItem, WireItem
from missions.mission_io import validate_item
from missions.wire.items import item_int_message, item_message, wire_item

M = mavlink2
log = logging.getLogger("sitl.missions")
MAX_ITEMS = 500
FIRST_ITEM_TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5
_SUPPORTED_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                    M.MAV_MISSION_TYPE_RALLY)
_FIELD_RESULT = {
    "command": M.MAV_MISSION_UNSUPPORTED, "frame": M.MAV_MISSION_UNSUPPORTED_FRAME,
    "param1": M.MAV_MISSION_INVALID_PARAM1, "param2": M.MAV_MISSION_INVALID_PARAM2,
    "param3": M.MAV_MISSION_INVALID_PARAM3, "param4": M.MAV_MISSION_INVALID_PARAM4,
    "x": M.MAV_MISSION_INVALID_PARAM5_X, "y": M.MAV_MISSION_INVALID_PARAM6_Y,
    "z": M.MAV_MISSION_INVALID_PARAM7,
}

Reply = tuple[object, mavlink2.MAVLink_message]  # (link, message)


@dataclass
class _Upload:
    link: object
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[WireItem] = field(default_factory=list)
    last_request_s: float = 0.0
    retries: int = 0
    int_items: bool = True

    @property
    def next_seq(self) -> int:
        return len(self.items)


def item_from_message(msg: mavlink2.MAVLink_message) -> MissionItem:
    """The item in natural units, for validation.

    Legacy MISSION_ITEM carries latitude and longitude as floats, which can be NaN or
    infinite: they are checked as sent, not after the conversion to the wire's
    integers (which has no NaN).
    """
    if msg.get_type() == "MISSION_ITEM":
        return MissionItem(command=msg.command, frame=msg.frame, param1=msg.param1,
                           param2=msg.param2, param3=msg.param3, param4=msg.param4, x=msg.x,
                           y=msg.y, z=msg.z, autocontinue=bool(msg.autocontinue))
    return MissionItem.from_wire(wire_item(msg))


class MissionServer:
    """Mission storage per mission type and the transfer state machines."""

    def __init__(self, *, on_mission: Callable[[list[MissionItem]], None],
                 say: Callable[[str], None], system_id: int = 1,
                 check_item: Callable[[int, MissionItem], None] | None = None,
                 check_plan: Callable[[int, list[WireItem]], None] | None = None,
                 on_fence: Callable[[list[WireItem]], None] | None = None) -> None:
        """check_item(seq, item) and check_plan(mission_type, items) raise MissionError
        (with ``field``) for what the vehicle refuses beyond the item's own validity
        (the geofence, the ground, fixed altitude bounds); the upload is then cancelled
        with the matching MAV_MISSION_RESULT and the stored plan kept."""
        self.plans: dict[int, list[WireItem]] = {t: [] for t in _SUPPORTED_TYPES}
        self.on_mission = on_mission
        self.say = say
        self.system_id = system_id
        self.check_item = check_item
        self.check_plan = check_plan
        self.on_fence = on_fence
        self.refused = 0
        self._upload: _Upload | None = None

    # --- helpers ------------------------------------------------------------------

    @staticmethod
    def _ack(msg: mavlink2.MAVLink_message, result: int,
             mission_type: int) -> mavlink2.MAVLink_message:
        return M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                             result, mission_type)

    def _request(self, up: _Upload) -> Reply:
        up.last_request_s = time.monotonic()
        sysid, compid = up.partner
        if up.int_items:
            req = M.MAVLink_mission_request_int_message(sysid, compid, up.next_seq,
                                                        up.mission_type)
        else:
            req = M.MAVLink_mission_request_message(sysid, compid, up.next_seq, up.mission_type)
        return up.link, req

    def _cancel(self, reason: str, result: int) -> list[Reply]:
        up = self._upload
        self._upload = None
        self.say(f"Mission upload failed: {reason}"[:50])
        if up is None:
            return []
        sysid, compid = up.partner
        return [(up.link, M.MAVLink_mission_ack_message(sysid, compid, result, up.mission_type))]

    # --- message handling -----------------------------------------------------------

    def handle(self, msg: mavlink2.MAVLink_message, link: object) -> list[Reply]:
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", 0)
        if kind in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL") and \
                mission_type not in _SUPPORTED_TYPES:
            return [(link, self._ack(msg, M.MAV_MISSION_UNSUPPORTED, mission_type))]
        if kind == "MISSION_COUNT":
            return self._on_count(msg, link)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, link)
        if kind == "MISSION_REQUEST_LIST":
            plan = self.plans[mission_type]
            return [(link, M.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), len(plan), mission_type))]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(msg, link)
        if kind == "MISSION_CLEAR_ALL":
            if self._upload is not None:
                self._upload = None
            self.plans[mission_type] = []
            if mission_type == M.MAV_MISSION_TYPE_MISSION:
                self.on_mission([])
            elif mission_type == M.MAV_MISSION_TYPE_FENCE and self.on_fence is not None:
                self.on_fence([])
            return [(link, self._ack(msg, M.MAV_MISSION_ACCEPTED, mission_type))]
        if kind == "MISSION_ACK":
            return []  # end of a download; nothing to do
        return []

    def _on_count(self, msg: mavlink2.MAVLink_message, link: object) -> list[Reply]:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and self._upload.partner != partner:
            return [(link, self._ack(msg, M.MAV_MISSION_DENIED, msg.mission_type))]
        self._upload = None  # a new count from the same partner restarts its upload
        if msg.count > MAX_ITEMS:
            self.say(f"Mission rejected: {msg.count} items > {MAX_ITEMS}")
            return [(link, self._ack(msg, M.MAV_MISSION_NO_SPACE, msg.mission_type))]
        if msg.count == 0:
            self._store(msg.mission_type, [])
            return [(link, self._ack(msg, M.MAV_MISSION_ACCEPTED, msg.mission_type))]
        self._upload = _Upload(link, partner, msg.mission_type, msg.count)
        return [self._request(self._upload)]

    def _on_item(self, msg: mavlink2.MAVLink_message, link: object) -> list[Reply]:
        up = self._upload
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        if up is None or up.partner != partner:
            self.say("Mission item received without upload")
            return [(link, self._ack(msg, M.MAV_MISSION_DENIED, mission_type))]
        if msg.get_type() == "MISSION_ITEM":
            up.int_items = False  # the peer speaks legacy float items: request those
        if msg.seq == up.next_seq - 1:
            return []  # duplicate of the previous item (our request crossed it)
        if msg.seq != up.next_seq or mission_type != up.mission_type:
            return self._cancel(f"item {msg.seq}, expected {up.next_seq}",
                                M.MAV_MISSION_INVALID_SEQUENCE)
        wire = wire_item(msg)
        try:
            if up.mission_type == M.MAV_MISSION_TYPE_MISSION:
                item = item_from_message(msg)
                validate_item(msg.seq, item)
                if self.check_item is not None:
                    self.check_item(msg.seq, item)
            up.items.append(wire._replace(current=int(msg.seq == 0)))
            up.retries = 0
            if up.next_seq < up.count:
                return [self._request(up)]
            if self.check_plan is not None:
                self.check_plan(up.mission_type, up.items)
        except MissionError as exc:
            self.refused += 1
            log.warning("mission upload (type %d) from %d/%d refused: %s", up.mission_type,
                        *up.partner, exc)
            return self._cancel(str(exc), _FIELD_RESULT.get(exc.field or "", M.MAV_MISSION_ERROR))
        self._upload = None
        self._store(up.mission_type, up.items)
        return [(link, self._ack(msg, M.MAV_MISSION_ACCEPTED, up.mission_type))]

    def _store(self, mission_type: int, items: list[WireItem]) -> None:
        self.plans[mission_type] = list(items)
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            self.on_mission([MissionItem.from_wire(w) for w in items])
            self.say(f"Mission accepted: {len(items)} items")
        elif mission_type == M.MAV_MISSION_TYPE_FENCE and self.on_fence is not None:
            self.on_fence(list(items))

    def _on_request(self, msg: mavlink2.MAVLink_message, link: object) -> list[Reply]:
        mission_type = getattr(msg, "mission_type", 0)
        plan = self.plans.get(mission_type, [])
        if not 0 <= msg.seq < len(plan):
            return [(link, self._ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, mission_type))]
        w = plan[msg.seq]
        dst = (msg.get_srcSystem(), msg.get_srcComponent())
        build = item_int_message if msg.get_type() == "MISSION_REQUEST_INT" else item_message
        return [(link, build(w, *dst, mission_type=mission_type))]

    def poll_timeouts(self) -> list[Reply]:
        """Re-send a lost request, or give up after RETRIES (old mission kept)."""
        up = self._upload
        if up is None:
            return []
        timeout = FIRST_ITEM_TIMEOUT_S if up.next_seq == 0 else ITEM_TIMEOUT_S
        if time.monotonic() - up.last_request_s < timeout:
            return []
        if up.retries >= RETRIES:
            return self._cancel(f"timeout waiting for item {up.next_seq}",
                                M.MAV_MISSION_OPERATION_CANCELLED)
        up.retries += 1
        return [self._request(up)]
