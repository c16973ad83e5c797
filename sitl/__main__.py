"""``python -m sitl``: the simulated quadrotor as a PX4-like MAVLink autopilot."""

from __future__ import annotations

import argparse
import logging
import math
import os
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from missions.camera_commands import NADIR_PITCH_DEG
from missions.collision import Obstacles
from missions.frames import DEFAULT_ORIGIN, GeodeticOrigin
from missions.signing import (
    SigningError,
    SigningState,
    key_from_passphrase,
    load_key,
    state_path_for,
)
from missions.wire.ports import Ports
from missions.world import World, WorldError, load_world, world_path
from sitl.autopilot import Autopilot
from sitl.frame_streamer import FrameStreamer
from sitl.mission_camera import take_pending
from sitl.params import SPECS, ParamStore, load_param_file
from sitl.render import Renderer
from sitl.sensors import ESTIMATOR_PROFILES
from sitl.server import SitlServer
from sitl.vehicle import warm_up


def _param_assignment(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    if name not in SPECS:
        raise argparse.ArgumentTypeError(f"unknown parameter {name!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: not a number: {value!r}") from None


def _origin(text: str) -> GeodeticOrigin:
    try:
        return GeodeticOrigin.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _spawn(text: str) -> tuple[float, float, float, float]:
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z[,yaw_deg], got {text!r}") from None
    if len(values) not in (3, 4) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected x,y,z[,yaw_deg], got {text!r}")
    return (*values[:3], values[3] if len(values) == 4 else 0.0)


def _load_world(text: str) -> World:
    """A world file, or a bundled world by name."""
    path = Path(text)
    return load_world(path if path.suffix or path.exists() else world_path(text))


def _camera_tick(streamer: FrameStreamer, captures: Path) -> Callable[[Autopilot], None]:
    """The camera sees the true pose (the estimate is what telemetry reports); the
    mission's captures are rendered and saved in ``captures``."""
    def tick(ap: Autopilot) -> None:
        truth = ap.vehicle.truth()
        if ap.camera.pending:
            take_pending(ap.camera, streamer.renderer, captures, pos_enu_m=truth.pos_enu_m,
                         q_wxyz=truth.q_wxyz)
        elif ap.camera.pitch_deg != NADIR_PITCH_DEG or streamer.renderer.tilt_rad:
            streamer.renderer.point_camera(math.radians(ap.camera.pitch_deg - NADIR_PITCH_DEG))
        streamer.maybe_send(ap.time_s, truth.pos_enu_m, truth.q_wxyz)
    return tick


def _signing(args: argparse.Namespace) -> SigningState | None:
    if args.signing_key is not None and args.signing_passphrase is not None:
        raise SigningError("--signing-key and --signing-passphrase are exclusive")
    if args.signing_key is not None:
        return SigningState(load_key(args.signing_key), state_path=state_path_for(
            args.signing_key, f"sitl{args.instance}"))
    if args.signing_passphrase is not None:
        return SigningState(key_from_passphrase(args.signing_passphrase))
    return None


def build_parser() -> argparse.ArgumentParser:
    ports = Ports()
    parser = argparse.ArgumentParser(
        prog="python -m sitl",
        description="Simulated quadrotor (the paper's 1.5 kg '+' quad) behaving like a PX4 "
                    "autopilot over MAVLink 2. Connect QGroundControl or MAVProxy to the "
                    "TCP port, MAVSDK or the companion to the offboard UDP port.",
        epilog="Every port gets +100 per --instance, so several vehicles run side by side. "
               "All timestamps on the wire are simulated time.")
    parser.add_argument("--instance", type=int, default=0,
                        help="instance number N: every port + 100*N (default 0)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind and send to (default 127.0.0.1; anything else "
                             "exposes the vehicle to the network)")
    parser.add_argument("--home", type=_origin, default=DEFAULT_ORIGIN, metavar="LAT,LON,ALT",
                        help="WGS84 position of the world origin (deg, deg, m AMSL); default "
                             f"{DEFAULT_ORIGIN.lat_deg},{DEFAULT_ORIGIN.lon_deg},"
                             f"{DEFAULT_ORIGIN.alt_m}")
    parser.add_argument("--spawn", type=_spawn, default=None, metavar="X,Y,Z[,YAW]",
                        help="start position in the world frame (ENU m) and yaw (deg, ENU); "
                             "default: the world's spawn point, else the origin")
    parser.add_argument("--speedup", type=float, default=1.0,
                        help="run K times faster than wall-clock time (default 1)")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                        help="physics and attitude-loop rate (default 1000 Hz)")
    parser.add_argument("--world", default=None, metavar="FILE|NAME",
                        help="world file (pylons, conductors, objects, pads, camera "
                             "conditions) or the name of a bundled one (scenario1, "
                             "scenario2, ...); enables the camera stream. Its conductors, "
                             "pylons and objects are solid: touching one (SIM_COL_RADIUS "
                             "around the centre of mass) is a crash")
    parser.add_argument("--no-camera", action="store_true",
                        help="do not render or stream camera frames")
    parser.add_argument("--captures", type=Path, default=None, metavar="DIR",
                        help="folder for the images the mission's camera commands take "
                             "(default: sitl-captures-<pid> in the temporary "
                             "directory, made at the first capture); each is announced "
                             "with CAMERA_IMAGE_CAPTURED")
    parser.add_argument("--estimator", choices=sorted(ESTIMATOR_PROFILES), default=None,
                        help="estimator error profile (SIM_EKF_* set; gps = what PX4's EKF2 "
                             "shows on a GPS vehicle); --params / --param override it")
    parser.add_argument("--params", type=Path, default=None,
                        help="parameter file ('NAME VALUE' lines or QGC's .params format)")
    parser.add_argument("--param", type=_param_assignment, action="append", default=[],
                        metavar="NAME=VALUE", help="set one parameter (repeatable; after "
                                                  "--params)")
    parser.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing on every link with the 32-byte key in FILE "
                             "(raw or 64 hex digits); unsigned input is ignored; timestamps "
                             "kept in FILE.sitl<N>.timestamps.json across restarts")
    parser.add_argument("--signing-passphrase", default=None, metavar="TEXT",
                        help="the same with key = SHA-256 of TEXT (MAVProxy's 'signing "
                             "setup TEXT'); timestamps are not kept across restarts")
    parser.add_argument("--list-params", action="store_true",
                        help="print every parameter with unit, range and meaning, then exit")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.set_defaults(ports=ports)
    return parser


def _list_params() -> None:
    for _, spec, value in ParamStore():
        unit = f" [{spec.unit}]" if spec.unit else ""
        print(f"{spec.name:<16} {value:<10g} {spec.min:g}..{spec.max:g}{unit}  "
              f"{spec.description}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    if args.list_params:
        _list_params()
        return 0
    try:
        overrides = dict(ESTIMATOR_PROFILES[args.estimator]) if args.estimator else {}
        overrides.update(load_param_file(args.params) if args.params else {})
        overrides.update(dict(args.param))
        params = ParamStore(overrides)
        ports = Ports.for_instance(args.instance)
    except (OSError, ValueError, KeyError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    warm_up()
    try:
        world = _load_world(args.world) if args.world else None
    except WorldError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    if args.spawn:
        spawn, yaw = args.spawn[:3], math.radians(args.spawn[3])
    elif world:
        spawn, yaw = world.spawn.position_m, world.spawn.yaw_rad
    else:
        spawn, yaw = (0.0, 0.0, 0.0), 0.0
    autopilot = Autopilot(params, origin=args.home, spawn_enu_m=spawn, spawn_yaw_rad=yaw,
                          physics_rate_hz=args.rate,
                          ground_height_m=world.ground_height_m if world else None,
                          obstacles=Obstacles(world) if world else None)
    streamer = None
    captures = args.captures
    if world and not args.no_camera:
        streamer = FrameStreamer(Renderer(world), host=args.host, port=ports.camera)
        if captures is None:  # made at the first capture: most runs take none
            captures = Path(tempfile.gettempdir()) / f"sitl-captures-{os.getpid()}"
        autopilot.camera.available = True
    try:
        signing = _signing(args)
    except SigningError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    try:
        server = SitlServer(autopilot, host=args.host, ports=ports, speedup=args.speedup,
                            system_id=int(params["MAV_SYS_ID"]),
                            on_tick=_camera_tick(streamer, captures) if streamer else None,
                            signing=signing)
    except OSError as exc:
        print(f"sitl: cannot open ports for instance {args.instance}: {exc}", file=sys.stderr)
        return 2
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"sitl: WARNING: listening on {args.host}, reachable from the network",
              file=sys.stderr)
    print(f"sitl: instance {args.instance}, speedup {args.speedup:g}, physics {args.rate:g} Hz"
          + (", MAVLink signing on" if signing else ""))
    if world:
        print(f"sitl: world {world.name!r}, spawn {tuple(round(v, 3) for v in spawn)}")
    if streamer:
        print(f"sitl: camera  UDP  -> {args.host}:{ports.camera} "
              f"({streamer.renderer.camera.width_px}x{streamer.renderer.camera.height_px} "
              f"JPEG at {streamer.fps:g} fps simulated); mission captures in {captures}")
    for line in server.describe():
        print(f"sitl: {line}")
    sys.stdout.flush()
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    signal.signal(signal.SIGINT, lambda *_: server.stop())
    try:
        server.run()
    finally:
        server.close()
    print("sitl: stopped")
    return 0


if __name__ == "__main__":
    sys.exit(main())
