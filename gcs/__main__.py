"""``python -m gcs``: the web ground station (viser) for the power-line inspection stack."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from gcs.app import GroundStation, Options
from missions.frames import DEFAULT_ORIGIN, GeodeticOrigin
from missions.signing import SigningState, load_key, state_path_for
from missions.wire.ports import MAX_INSTANCE, Ports
from missions.wire.urls import DEFAULT_BAUD, parse_url
from missions.world import WorldError, resolve_world


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m gcs",
        description="Web ground station: mission editing and upload, live 3D view, camera, "
                    "status and commands over MAVLink. Open the printed URL in a browser.",
        epilog="See docs/gcs.md for real vehicles, QGroundControl coexistence and ports.")
    parser.add_argument("--instance", type=int, default=0, metavar="N",
                        help="stack instance: every default port + 100*N (default 0)")
    parser.add_argument("--connect", default=None, metavar="URL",
                        help="vehicle link: udpin://HOST:PORT (default udpin://127.0.0.1:"
                             "14550+100N), udpout://, tcp://HOST:PORT, serial:///dev/X:BAUD")
    parser.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="serial baud rate")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address the web page listens on (default 127.0.0.1; anything "
                             "else exposes vehicle commands to that network)")
    parser.add_argument("--port", type=int, default=8080, help="web page port (default 8080)")
    parser.add_argument("--world", default=None, metavar="NAME|FILE",
                        help="world to draw (a bundled name such as scenario2, or a .toml)")
    parser.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                        help="WGS84 position of the scene origin (the world file's origin; "
                             f"default {DEFAULT_ORIGIN.lat_deg},{DEFAULT_ORIGIN.lon_deg},"
                             f"{DEFAULT_ORIGIN.alt_m}, the SITL's default --home)")
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument("--camera", choices=("annotated", "raw", "off"), default="annotated",
                        help="camera stream to show: the companion's annotated frames "
                             "(UDP 5601+100N, default), the SITL's raw frames (UDP "
                             "5600+100N, only when no companion reads them) or none")
    camera.add_argument("--camera-port", type=int, default=None, metavar="PORT",
                        help="listen for camera frames on this UDP port instead")
    parser.add_argument("--plan", type=Path, default=None, metavar="FILE",
                        help="mission file to open at start (.plan or .waypoints)")
    parser.add_argument("--scenario", default=None, metavar="NAME",
                        help="bundled scenario to open at start (scenario1, scenario2)")
    parser.add_argument("--upload", action="store_true",
                        help="upload that mission to the vehicle as soon as it is connected")
    parser.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing with the 32-byte key in FILE (raw or 64 hex "
                             "digits); unsigned input is ignored")
    parser.add_argument("--system-id", type=int, default=None, metavar="N",
                        help="the vehicle's MAVLink system id (MAV_SYS_ID / SYSID_THISMAV; "
                             "default: the first autopilot heard)")
    parser.add_argument("-v", "--verbose", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s gcs %(levelname)s: %(message)s")
    if not 0 <= args.instance <= MAX_INSTANCE:
        print(f"gcs: --instance {args.instance} outside 0..{MAX_INSTANCE}", file=sys.stderr)
        return 2
    if args.system_id is not None and not 1 <= args.system_id <= 255:
        print(f"gcs: --system-id {args.system_id} outside 1..255", file=sys.stderr)
        return 2
    ports = Ports.for_instance(args.instance)
    try:
        endpoint = parse_url(args.connect or f"udpin://127.0.0.1:{ports.gcs_remote}",
                             baud=args.baud)
        origin = GeodeticOrigin.parse(args.origin) if args.origin else DEFAULT_ORIGIN
        world = resolve_world(args.world) if args.world else None
        signing = SigningState(load_key(args.signing_key), state_path=state_path_for(
            args.signing_key, f"gcs{args.instance}")) if args.signing_key else None
    except (ValueError, WorldError) as exc:
        print(f"gcs: {exc}", file=sys.stderr)
        return 2
    plan = args.plan
    if args.scenario:
        from missions.scenarios import scenario_path
        try:
            plan = scenario_path(args.scenario)
        except KeyError as exc:
            print(f"gcs: {exc.args[0]}", file=sys.stderr)
            return 2
    if args.camera_port is not None:
        camera_port: int | None = args.camera_port
    else:
        camera_port = {"annotated": ports.annotated_camera, "raw": ports.camera,
                       "off": None}[args.camera]
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"gcs: WARNING: the page listens on {args.host}: anyone who can reach it "
              "can command the vehicle", file=sys.stderr, flush=True)
    gcs = GroundStation(Options(endpoint=endpoint, origin=origin, host=args.host,
                                port=args.port, world=world, camera_port=camera_port,
                                initial_plan=plan, upload_initial=args.upload,
                                signing=signing, system_id=args.system_id))
    gcs.start()
    print(f"gcs: open {gcs.url}  (vehicle link {endpoint.device}; camera "
          f"{gcs.camera.status})", flush=True)

    def stop(*_: object) -> None:
        gcs._stop.set()
    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    try:
        gcs.run()
    finally:
        gcs.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
