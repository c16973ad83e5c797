"""``python -m companion``: fly the mission on the autopilot with the paper's finite-time law."""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

from companion.app import Companion, Options
from companion.camera_source import parse_camera
from companion.clearance import (
    CLEARANCE_COVERAGE_RANGE,
    DEFAULT_CLEARANCE_COVERAGE,
    DEFAULT_MIN_CLEARANCE_M,
    MIN_CLEARANCE_RANGE_M,
    ClearanceRule,
    KnownLine,
)
from companion.connection import configure_signing, parse_url
from companion.control_law import FiniteTimeGains
from companion.estimates import (
    DEFAULT_ESTIMATE,
    ESTIMATE_POSITION_ERROR_STD_M,
    ESTIMATE_VELOCITY_ERROR_STD_M_S,
)
from companion.mission_flight import FlightEnvelope
from missions.route import DEFAULT_TAKEOFF_ALT_M, TAKEOFF_ALT_RANGE_M, check_takeoff_alt
from missions.signing import SigningState, load_key, state_path_for


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m companion",
        description="Offboard companion: downloads the mission from a PX4 or ArduPilot "
                    "autopilot and flies it with the finite-time position law, streaming "
                    "attitude + thrust setpoints over MAVLink.",
        epilog="Safety on a real vehicle: props off for the first run, a geofence, a kill "
               "switch, and the RC in hand to take over (any mode change stops the "
               "companion). See docs/real-autopilot.md.")
    parser.add_argument("--connect", default="udpin://127.0.0.1:14540", metavar="URL",
                        help="udpin://HOST:PORT (default udpin://127.0.0.1:14540), "
                             "udp://, udpout://, tcp://HOST:PORT or a serial device")
    parser.add_argument("--baud", type=int, default=921600, help="serial baud rate")
    parser.add_argument("--start", action="store_true",
                        help="start at once instead of waiting for MAV_CMD_MISSION_START "
                             "to component 191")
    parser.add_argument("--arm", action="store_true",
                        help="arm the vehicle (otherwise wait for the operator to arm)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                        help="setpoint rate (default 50 Hz), also the position telemetry "
                             "rate asked of the autopilot")
    parser.add_argument("--gamma2", choices=("formula", "printed"), default="formula",
                        help="gamma2 = 2 gamma1/(gamma1+1) = 0.876 (default, what the "
                             "finite-time proof needs) or the paper's printed 0.86")
    parser.add_argument("--max-tilt", type=float, default=30.0, metavar="DEG")
    parser.add_argument(
        "--estimate", choices=tuple(ESTIMATE_VELOCITY_ERROR_STD_M_S), default=DEFAULT_ESTIMATE,
        help="the autopilot's state estimate: gps (default; GPS-grade EKF, as PX4 SIH), rtk "
             "or mocap (motion capture or vision through EKF2_EV_*). The speed governor "
             "holds each axis below the 0.5 m/s limit less 3 x that estimate's velocity "
             "error (1 sigma, x/y/z m/s: " + "; ".join(
                 f"{k} {'/'.join(f'{v:g}' for v in std)}"
                 for k, std in ESTIMATE_VELOCITY_ERROR_STD_M_S.items()) +
             "), and refuses a mission whose legs are faster; with --world the clearance "
             "rule keeps --clearance-coverage x its position error (1 sigma, largest axis: "
             + "; ".join(f"{k} {max(std):g} m" for k, std in ESTIMATE_POSITION_ERROR_STD_M.items())
             + ") beyond --min-clearance; rtk needs the autopilot's GPS_RAW_INT to say RTK "
             "fixed (gps: a 3D fix) before arming and in flight")
    parser.add_argument("--max-altitude", type=float, default=30.0, metavar="M",
                        help="refuse a mission that climbs higher above home (default 30)")
    parser.add_argument("--max-distance", type=float, default=100.0, metavar="M",
                        help="refuse a mission that goes farther from home horizontally "
                             "(default 100)")
    lo, hi = TAKEOFF_ALT_RANGE_M
    parser.add_argument("--takeoff-alt", type=float, default=DEFAULT_TAKEOFF_ALT_M,
                        metavar="M",
                        help="a mission from the ground whose first item is not a "
                             "NAV_TAKEOFF climbs straight up from the pad to this height "
                             f"above it ({lo:g}..{hi:g} m, default "
                             f"{DEFAULT_TAKEOFF_ALT_M:g}, as PX4's MIS_TAKEOFF_ALT has "
                             "AUTO.MISSION do; the first item's altitude if higher) before "
                             "it flies to the item, on PX4 and ArduPilot alike")
    parser.add_argument("--world", default=None, metavar="FILE|NAME",
                        help="the known line: a world file or a bundled world's name "
                             "(scenario1, ...), whose conductors the minimum clearance is "
                             "kept from (checked on the planned path before arming and on "
                             "the estimate in flight) and whose line the vision prefers "
                             "when it first looks for one; without it no clearance is "
                             "checked")
    parser.add_argument("--min-clearance", type=float, default=DEFAULT_MIN_CLEARANCE_M,
                        metavar="M",
                        help="minimum distance from the vehicle's centre of mass to a "
                             f"conductor's axis, {MIN_CLEARANCE_RANGE_M[0]:g}.."
                             f"{MIN_CLEARANCE_RANGE_M[1]:g} m (default "
                             f"{DEFAULT_MIN_CLEARANCE_M:g}: 0.2 m to the rotor tips, 0.01 m "
                             "of conductor, 0.09 m to spare), the declared estimate's "
                             "position error kept beyond it (--clearance-coverage)")
    lo, hi = CLEARANCE_COVERAGE_RANGE
    parser.add_argument("--clearance-coverage", type=float,
                        default=DEFAULT_CLEARANCE_COVERAGE, metavar="K",
                        help="how many sigmas of the --estimate's position error the "
                             f"clearance rule keeps beyond --min-clearance ({lo:g}..{hi:g}, "
                             f"default {DEFAULT_CLEARANCE_COVERAGE:g}: 0.78 m in all on gps, "
                             "0.36 m on rtk); 0 keeps the bare minimum, for an estimate "
                             "known to be better than its kind")
    parser.add_argument("--camera", default=None, metavar="SOURCE",
                        help="enables vision and the interruption protocol: a UDP port of "
                             "the camera stream (python -m sitl sends to 5600+100N, "
                             "python -m sitl.autopilot_camera to 5600), a device "
                             "(/dev/video0), an RTSP/HTTP URL, a GStreamer pipeline or a "
                             "video file (any cv2.VideoCapture source)")
    parser.add_argument("--camera-info", type=Path, default=None, metavar="FILE",
                        help="the camera's calibration (OpenCV or ROS camera_info YAML): "
                             "frames are undistorted and its intrinsics used")
    parser.add_argument("--annotated", type=int, default=None, metavar="PORT",
                        help="send annotated frames to this UDP port (the GCS: 5601+100N)")
    parser.add_argument("--line-height", type=float, default=0.6, metavar="M",
                        help="height of the conductor above the ground (default 0.6 m, the "
                             "bundled worlds)")
    parser.add_argument("--line-datum", choices=("local", "home"), default="local",
                        help="what --line-height is measured from: the local frame's z = 0 "
                             "(default; our SITL, motion capture) or home, where the vehicle "
                             "took off (a GPS/baro estimate, whose z = 0 is decimetres off "
                             "the ground: real PX4 and ArduPilot)")
    parser.add_argument("--runs", type=Path, default=Path("runs"),
                        help="folder for the run evidence (default ./runs)")
    parser.add_argument("--run-id", default=None, help="name of this run's folder")
    parser.add_argument("--timeout", type=float, default=60.0, metavar="S",
                        help="wall seconds each waiting step may take (default 60)")
    parser.add_argument("--service", action="store_true",
                        help="fly mission after mission from this one start: after each "
                             "landing wait for the next MISSION_START (each flight in its "
                             "own run folder, <run-id>-2, -3 ...); survives the autopilot "
                             "rebooting and the link dropping. --start counts for the first "
                             "mission only")
    parser.add_argument("--missions", type=int, default=None, metavar="N",
                        help="with --service: exit after N flights (default: never)")
    parser.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                        help="MAVLink 2 signing with the 32-byte key in FILE (raw or 64 hex "
                             "digits); unsigned input is ignored")
    parser.add_argument("-v", "--verbose", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s companion %(levelname)s: %(message)s")
    try:
        parse_url(args.connect)
        camera = parse_camera(args.camera) if args.camera is not None else None
        if args.camera_info is not None and camera is None:
            raise ValueError("--camera-info needs --camera")
        if not math.isfinite(args.line_height):
            raise ValueError("--line-height must be a finite number")
        try:
            check_takeoff_alt(args.takeoff_alt)
        except ValueError as exc:
            raise ValueError(f"--takeoff-alt: {exc}") from None
        if args.signing_key is not None:
            configure_signing(SigningState(load_key(args.signing_key), state_path=(
                state_path_for(args.signing_key, "companion"))))
    except ValueError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    if args.missions is not None and args.missions < 1:
        print("companion: --missions must be at least 1", file=sys.stderr)
        return 2
    clearance = None
    try:
        if args.world is not None:
            clearance = ClearanceRule.for_estimate(
                KnownLine.load(args.world), args.estimate, min_clearance_m=args.min_clearance,
                coverage=args.clearance_coverage)
        elif args.min_clearance != DEFAULT_MIN_CLEARANCE_M:
            raise ValueError("--min-clearance needs --world (the known line)")
        elif args.clearance_coverage != DEFAULT_CLEARANCE_COVERAGE:
            raise ValueError("--clearance-coverage needs --world (the known line)")
    except (ValueError, OSError) as exc:  # WorldError is a ValueError
        print(f"companion: {exc}", file=sys.stderr)
        return 2
    gains = FiniteTimeGains.paper_formula() if args.gamma2 == "formula" \
        else FiniteTimeGains.paper_printed()
    options = Options(url=args.connect, baud=args.baud, start=args.start, arm=args.arm,
                      rate_hz=args.rate, runs_dir=args.runs, run_id=args.run_id, gains=gains,
                      max_tilt_deg=args.max_tilt, estimate=args.estimate,
                      timeout_s=args.timeout,
                      envelope=FlightEnvelope(max_altitude_m=args.max_altitude,
                                              max_distance_m=args.max_distance),
                      clearance=clearance, takeoff_alt_m=args.takeoff_alt,
                      camera=camera, camera_info=args.camera_info,
                      annotated_port=args.annotated, line_height_m=args.line_height,
                      line_datum=args.line_datum,
                      service=args.service or args.missions is not None,
                      missions=args.missions)
    companion = Companion(options)
    print(f"companion: run folder {companion.run.directory}", flush=True)
    return companion.execute()


if __name__ == "__main__":
    sys.exit(main())
