"""MAVLink parameter protocol over the SITL's ParamStore (PX4 behaviour).

Integer parameters travel bytewise in the float field (PX4's encoding, announced by
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE). A rejected PARAM_SET (unknown name,
out of range, wrong type, breaking a relation with other parameters, or a parameter
that only changes while disarmed: ``sitl.params.Change``) changes nothing, is answered
by a STATUSTEXT with the reason and, for known names, by a PARAM_VALUE with the
unchanged value, which is how PX4 tells a sender that its value did not take. Every
refusal is counted (``refused``, by parameter) and logged.
"""

from __future__ import annotations

import logging
import math
import struct
from collections import Counter
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink2

from sitl.params import ParamStore, ParamType

M = mavlink2
log = logging.getLogger("sitl.params")
_TYPE = {ParamType.FLOAT: M.MAV_PARAM_TYPE_REAL32, ParamType.INT: M.MAV_PARAM_TYPE_INT32}


def encode_value(value: float, ptype: ParamType) -> float:
    if ptype is ParamType.INT:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire_value: float, wire_type: int, ptype: ParamType) -> float:
    """The value a PARAM_SET means, accepting bytewise ints (PX4) and cast ints (others)."""
    if ptype is ParamType.INT and wire_type in (M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32,
                                                M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16,
                                                M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8):
        return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return float(wire_value)


def _param_id(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


class ParamServer:
    def __init__(self, store: ParamStore, *, say: Callable[[str], None],
                 armed: Callable[[], bool] = lambda: False) -> None:
        self.store = store
        self.say = say
        self.armed = armed
        self.refused: Counter[str] = Counter()

    def value_message(self, index: int) -> mavlink2.MAVLink_message:
        spec, value = self.store.by_index(index)
        return M.MAVLink_param_value_message(
            spec.name.encode(), encode_value(value, spec.type), _TYPE[spec.type],
            len(self.store), index)

    def all_values(self) -> list[mavlink2.MAVLink_message]:
        return [self.value_message(i) for i in range(len(self.store))]

    def read(self, msg: mavlink2.MAVLink_param_request_read_message) -> list:
        """PARAM_REQUEST_READ by index (>= 0) or by name (index -1)."""
        if msg.param_index >= 0:
            if msg.param_index >= len(self.store):
                self.say(f"Param index {msg.param_index} out of range")
                return []
            return [self.value_message(msg.param_index)]
        name = _param_id(msg.param_id)
        try:
            return [self.value_message(self.store.index_of(name))]
        except KeyError:
            self.say(f"Unknown parameter {name}")
            return []

    def set(self, msg: mavlink2.MAVLink_param_set_message) -> list:
        """Apply a PARAM_SET; returns the PARAM_VALUE to broadcast (empty if unknown)."""
        name = _param_id(msg.param_id)
        try:
            index = self.store.index_of(name)
        except KeyError:
            self.say(f"Unknown parameter {name}")
            return []
        spec, old = self.store.by_index(index)
        value = decode_value(msg.param_value, msg.param_type, spec.type)
        try:
            if not math.isfinite(value):
                raise ValueError(f"{name}: value must be finite")
            refusal = spec.change_refusal(old, spec.check(value), armed=self.armed())
            if refusal is not None:
                raise ValueError(refusal)
            self.store.set(name, value)
        except ValueError as exc:
            self.refused[name] += 1
            log.warning("PARAM_SET %s = %r from %d/%d refused: %s", name, value,
                        msg.get_srcSystem(), msg.get_srcComponent(), exc)
            reason = str(exc) if name in str(exc) else f"{name}: {exc}"
            self.say(f"Param rejected: {reason}"[:50])  # the name first: it survives the cut
        return [self.value_message(index)]
