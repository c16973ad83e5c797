"""Every message the companion sends for the ground station: typed, one encoder, one decoder.

The companion builds these dataclasses and puts ``encode()`` on the wire; the GCS gives
every message it receives to a ``Decoder`` and gets them back. Neither side writes a
message name, a text prefix or a field scale of its own, so a rename on one side is a
rename on both (``tests/test_wire.py`` round-trips each one;
``tests/test_scenario2_e2e.py`` decodes what a real companion process sent).

All of them are standard common-dialect messages, so that any autopilot routes them
(the companion reaches the GCS through the vehicle) and QGroundControl and MAVProxy show
them unmodified:

=====================  ========================================  ============================
message                on the wire (from component 191)          what the GCS does with it
=====================  ========================================  ============================
``CompanionPhase``     STATUSTEXT ``"Phase: <phase>"`` (INFO),   the companion's phase until
                       once per change, for people (QGC,         the next ``PhaseState``
                       MAVProxy)
``PhaseState``         NAMED_VALUE_INT ``phase`` = the phase's   the companion's phase
                       index in ``PHASES``; at once on each
                       change and every ``STATE_PERIOD_S``
``ProtocolState``      NAMED_VALUE_INT ``protocol`` = the        the interruption protocol's
                       state's index in ``PROTOCOL_STATES``; at  state
                       once on each change and every
                       ``STATE_PERIOD_S``
``TrackingError``      three NAMED_VALUE_FLOAT ``err_x``,        the error plot and the
                       ``err_y``, ``err_z`` (m, reference minus  reference trail (position +
                       position, world ENU) with one             error)
                       time_boot_ms
``Detection``          DEBUG_VECT ``obj<N>``: x, y, z the        a detection marker
                       object's position in the autopilot's
                       local NED frame (m), time_usec vehicle
                       time
``DetectionLabel``     STATUSTEXT ``"Detected obj<N>: <label>"`` the marker's label
``Capture``            CAMERA_IMAGE_CAPTURED                     a capture marker and
                                                                 thumbnail
=====================  ========================================  ============================

Times are the vehicle's (time_boot_ms of the autopilot, simulated time in the SITL).
Decoders refuse (return nothing for) a message whose fields are out of range or not
finite: a malformed message never becomes a marker (``Decoder.refused`` counts the
refused states).

The phase and the protocol's state are states, not events: a link drops messages (UDP,
an autopilot routing them), and a change sent once and lost would leave the GCS showing
the old one for the rest of the flight. So both are re-sent every ``STATE_PERIOD_S``
(wall-clock, with the companion's heartbeat) from the first change of a flight on; the
phase's STATUSTEXT stays, once per change, for people reading the log.
"""

from __future__ import annotations

import logging
import math
import re
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from missions.wire.constants import COMPANION_COMPONENT_ID, Severity

M = mavlink2
log = logging.getLogger(__name__)

#: The interruption protocol's states, in the order of their NAMED_VALUE_INT values
#: (``companion.inspection.State``; a test holds the two equal).
PROTOCOL_STATES = ("TRACK", "APPROACH", "INSPECT", "RESUME", "SEARCH", "LAND", "LANDED")
PROTOCOL_NAME = "protocol"
#: The companion's flight phases, in the order of their NAMED_VALUE_INT values
#: (``companion.mission_flight.FlightPhase``; a test holds the two equal). New phases go at
#: the end: a GCS older than the companion then refuses them instead of misnaming them.
PHASES = ("idle", "takeoff", "inspect", "descend", "hold", "touchdown", "landed")
PHASE_NAME = "phase"
#: Wall seconds between two sendings of an unchanged state (the phase, the protocol's):
#: the most a lost change is shown late, at 2 messages a second each.
STATE_PERIOD_S = 0.5
ERROR_NAMES = ("err_x", "err_y", "err_z")
MAX_OBJECT_ID = 999_999
_PHASE = re.compile(r"^\s*phase\s*:\s*(.+?)\s*$", re.IGNORECASE)
_LABEL = re.compile(r"detected\s+obj(\d{1,6})\s*:\s*(.+?)\s*$", re.IGNORECASE)
_OBJECT = re.compile(r"^obj(\d{1,6})$")


def text_of(raw: str | bytes) -> str:
    """A MAVLink char[] field as text (NUL-terminated, possibly not UTF-8)."""
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    return raw.split("\x00", 1)[0]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


@dataclass(frozen=True)
class CompanionPhase:
    """The companion's flight phase ("takeoff", "inspect", "approach", "landed", ...)."""

    phase: str

    @property
    def text(self) -> str:
        return f"Phase: {self.phase}"

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_statustext_message(Severity.INFO, self.text.encode()[:50])]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> CompanionPhase | None:
        """From a STATUSTEXT of the companion (component 191) only."""
        if msg.get_type() != "STATUSTEXT" or msg.get_srcComponent() != COMPANION_COMPONENT_ID:
            return None
        match = _PHASE.match(text_of(msg.text))
        return cls(match.group(1)) if match else None


def _state_value(table: tuple[str, ...], name: str) -> int:
    # A name the table lacks goes out as -1, which decoders refuse (and count): never an
    # exception in the flight loop (a test holds each table to the companion's).
    return table.index(name) if name in table else -1


def _state_of(msg: mavlink2.MAVLink_message, name: str, table: tuple[str, ...]) -> str | None:
    """The table's entry a NAMED_VALUE_INT ``name`` of the companion (component 191)
    carries; None for another message or sender, or an index outside the table."""
    if msg.get_type() != "NAMED_VALUE_INT" or text_of(msg.name) != name or \
            msg.get_srcComponent() != COMPANION_COMPONENT_ID:
        return None
    return table[msg.value] if 0 <= msg.value < len(table) else None


@dataclass(frozen=True)
class PhaseState:
    """The companion's phase (one of ``PHASES``) at a vehicle time, re-sent while it
    lasts: what the GCS shows."""

    time_boot_ms: int
    phase: str

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_named_value_int_message(self.time_boot_ms, PHASE_NAME.encode(),
                                                  _state_value(PHASES, self.phase))]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> PhaseState | None:
        """From a NAMED_VALUE_INT of the companion (component 191) only."""
        phase = _state_of(msg, PHASE_NAME, PHASES)
        return None if phase is None else cls(msg.time_boot_ms, phase)


@dataclass(frozen=True)
class ProtocolState:
    """The interruption protocol's state (one of ``PROTOCOL_STATES``) from a time on."""

    time_boot_ms: int
    state: str

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_named_value_int_message(
            self.time_boot_ms, PROTOCOL_NAME.encode(), _state_value(PROTOCOL_STATES,
                                                                    self.state))]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> ProtocolState | None:
        """From a NAMED_VALUE_INT of the companion (component 191) only."""
        state = _state_of(msg, PROTOCOL_NAME, PROTOCOL_STATES)
        return None if state is None else cls(msg.time_boot_ms, state)


@dataclass(frozen=True)
class TrackingError:
    """Reference minus position (m, world ENU) at a vehicle time; an axis the decoder
    never received is NaN."""

    time_boot_ms: int
    error_enu_m: tuple[float, float, float]

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_named_value_float_message(self.time_boot_ms, name.encode(),
                                                    float(value))
                for name, value in zip(ERROR_NAMES, self.error_enu_m, strict=True)]

    @property
    def complete(self) -> bool:
        return _finite(*self.error_enu_m)


@dataclass(frozen=True)
class Detection:
    """A foreign object's estimated position (m, the autopilot's local NED frame, the
    frame of LOCAL_POSITION_NED); re-sending an id moves that detection."""

    object_id: int
    position_ned_m: tuple[float, float, float]
    time_usec: int

    @property
    def ident(self) -> str:
        return f"obj{self.object_id}"

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_debug_vect_message(self.ident.encode(), self.time_usec,
                                             *(float(v) for v in self.position_ned_m))]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> Detection | None:
        if msg.get_type() != "DEBUG_VECT":
            return None
        match = _OBJECT.match(text_of(msg.name))
        if not match or not _finite(msg.x, msg.y, msg.z):
            return None
        return cls(int(match.group(1)), (float(msg.x), float(msg.y), float(msg.z)),
                   msg.time_usec)


@dataclass(frozen=True)
class DetectionLabel:
    """What a detection is ("on line", "off line", a class name), before or after it."""

    object_id: int
    label: str

    @property
    def ident(self) -> str:
        return f"obj{self.object_id}"

    def encode(self) -> list[mavlink2.MAVLink_message]:
        text = f"Detected {self.ident}: {self.label}"
        return [M.MAVLink_statustext_message(Severity.INFO, text.encode()[:50])]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> DetectionLabel | None:
        if msg.get_type() != "STATUSTEXT":
            return None
        match = _LABEL.search(text_of(msg.text))
        return cls(int(match.group(1)), match.group(2)) if match else None


@dataclass(frozen=True)
class Capture:
    """An inspection image taken: where (WGS84, AMSL), how the camera looked (quaternion
    NED/FRD, w x y z), its index and file (relative to the run folder)."""

    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    relative_alt_m: float
    q_ned_wxyz: tuple[float, float, float, float]
    image_index: int
    success: bool
    file_url: str

    def encode(self) -> list[mavlink2.MAVLink_message]:
        return [M.MAVLink_camera_image_captured_message(
            self.time_boot_ms, 0, 1, round(self.lat_deg * 1e7), round(self.lon_deg * 1e7),
            round(self.alt_amsl_m * 1e3), round(self.relative_alt_m * 1e3),
            [float(v) for v in self.q_ned_wxyz], self.image_index, 1 if self.success else 0,
            self.file_url.encode()[:205])]

    @classmethod
    def decode(cls, msg: mavlink2.MAVLink_message) -> Capture | None:
        if msg.get_type() != "CAMERA_IMAGE_CAPTURED" or (msg.lat == 0 and msg.lon == 0):
            return None  # no position: nothing to draw
        return cls(msg.time_boot_ms, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                   msg.relative_alt * 1e-3, tuple(float(v) for v in msg.q), msg.image_index,
                   msg.capture_result == 1, text_of(msg.file_url))


CompanionMessage = (CompanionPhase | PhaseState | ProtocolState | TrackingError | Detection |
                    DetectionLabel | Capture)
_SINGLE = (CompanionPhase, PhaseState, ProtocolState, Detection, DetectionLabel, Capture)
#: The NAMED_VALUE_INT states, by name: their tables.
_STATES = {PHASE_NAME: PHASES, PROTOCOL_NAME: PROTOCOL_STATES}


class Decoder:
    """The GCS's side: ``feed`` each received message, get the companion messages it
    completes. TrackingError's three axes are joined by time_boot_ms; an error whose
    next time arrives before all its axes did comes out with NaN for the missing ones."""

    def __init__(self) -> None:
        self._pending: tuple[int, list[float]] | None = None
        #: Refused states ("phase 9", "protocol -1": a value its table lacks), counted;
        #: the first of each is logged.
        self.refused: Counter[str] = Counter()

    def feed(self, msg: mavlink2.MAVLink_message) -> Iterator[CompanionMessage]:
        kind = msg.get_type()
        if kind == "NAMED_VALUE_FLOAT":
            yield from self._error_axis(msg)
            return
        if kind == "NAMED_VALUE_INT":
            self._check_state(msg)
        for single in _SINGLE:
            decoded = single.decode(msg)
            if decoded is not None:
                yield decoded

    def _check_state(self, msg: mavlink2.MAVLink_named_value_int_message) -> None:
        name = text_of(msg.name)
        table = _STATES.get(name)
        if table is None or msg.get_srcComponent() != COMPANION_COMPONENT_ID or \
                0 <= msg.value < len(table):
            return
        what = f"{name} {msg.value}"
        self.refused[what] += 1
        if self.refused[what] == 1:
            log.warning("refused NAMED_VALUE_INT %s (component %d): not in %s", what,
                        msg.get_srcComponent(), table)

    def _error_axis(self, msg: mavlink2.MAVLink_named_value_float_message
                    ) -> Iterator[TrackingError]:
        name = text_of(msg.name)
        if name not in ERROR_NAMES or not math.isfinite(msg.value):
            return
        pending = self._pending
        if pending is not None and pending[0] != msg.time_boot_ms:
            yield from self.flush()
            pending = None
        if pending is None:
            pending = (msg.time_boot_ms, [math.nan, math.nan, math.nan])
            self._pending = pending
        pending[1][ERROR_NAMES.index(name)] = float(msg.value)
        if _finite(*pending[1]):
            yield from self.flush()

    def flush(self) -> Iterator[TrackingError]:
        """The error being joined, as it is (a vehicle restart ends it)."""
        if self._pending is not None:
            boot_ms, (ex, ey, ez) = self._pending
            self._pending = None
            yield TrackingError(boot_ms, (ex, ey, ez))

    def reset(self) -> None:
        self._pending = None
