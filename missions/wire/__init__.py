"""The MAVLink vocabulary of the project, written once, used by sitl, companion and gcs.

- ``urls``: connection URLs (MAVSDK's spelling and pymavlink's) -> ``Endpoint``.
- ``ports``: the port layout of one ``--instance`` (PX4's SITL layout + 100 per instance).
- ``constants``: component ids, MAV_LANDED_STATE / MAV_RESULT / MAV_SEVERITY, the
  force-arm magic number.
- ``modes``: PX4's and ArduPilot Copter's custom modes: names, encoding, mode commands.
- ``items``: ``WireItem`` <-> MISSION_ITEM(_INT), STATUSTEXT chunking.
- ``ardupilot_mission``: ArduPilot's mission rules (home at seq 0, frames on download).
- ``mission_client``: the client side of the mission protocol (upload, download, clear)
  with retries, for the GCS and the companion alike.
- ``companion_gcs``: every message the companion sends for the GCS, typed, with one
  encoder and one decoder each.
"""
