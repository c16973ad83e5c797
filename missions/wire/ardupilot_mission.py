"""ArduPilot's mission rules on the wire, in one place (the GCS and the companion use them).

- ArduPilot keeps home at seq 0: an upload sends a home item first (the planned home,
  else zeros, which ArduPilot overwrites with its own home), a download drops it and
  the mission starts at seq 1.
- A download returns frame 6 (GLOBAL_RELATIVE_ALT_INT) items as frame 3
  (GLOBAL_RELATIVE_ALT: in MISSION_ITEM_INT the coordinates are still 1e7-scaled
  integers), and DO_* items (any command without a position) with frame 0, since
  ArduPilot does not store their frame: those are read as frame 2 (MISSION), which is
  what they mean.
"""

from __future__ import annotations

from missions.mission import NAV_COMMANDS, Command, Frame, Mission, MissionItem, WireItem


def items_to_upload(mission: Mission, wire: list[WireItem]) -> list[WireItem]:
    """The items to send for ``mission`` (whose own items are ``wire``): home first."""
    mission_type = wire[0].mission_type if wire else 0
    lat, lon, alt = mission.planned_home or (0.0, 0.0, 0.0)
    home = MissionItem(command=Command.NAV_WAYPOINT, frame=Frame.GLOBAL, x=lat, y=lon, z=alt,
                       param4=0.0).to_wire(0, mission_type=mission_type)
    shifted = [w._replace(seq=w.seq + 1, current=0) for w in wire]
    return [home._replace(current=1), *shifted]


def items_flown(downloaded: list[WireItem]) -> list[WireItem]:
    """The mission as flown from the items ArduPilot returns: home dropped, seq from 0,
    frames as uploaded."""
    flown = downloaded[1:] if downloaded and downloaded[0].seq == 0 else downloaded
    out = []
    for seq, w in enumerate(flown):
        frame = w.frame
        if w.frame == Frame.GLOBAL_RELATIVE_ALT:
            frame = Frame.GLOBAL_RELATIVE_ALT_INT
        elif w.command not in NAV_COMMANDS and w.frame == Frame.GLOBAL:
            frame = Frame.MISSION  # a DO_* item: ArduPilot keeps no frame for it
        out.append(w._replace(seq=seq, frame=int(frame)))
    return out
