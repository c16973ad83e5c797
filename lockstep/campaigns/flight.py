"""One campaign flight from its seed: build the world and parameters, fly, measure one row.

``fly_seed(campaign, seed)`` is what every engine runs (a top-level function of plain
picklable arguments, so a process pool and a Dask worker run it alike). The row holds
no wall-clock value except ``duration_s`` (see ``comparable``), so the same seed gives
the same row whichever engine, process or machine flew it.
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from companion.clearance import DEFAULT_CLEARANCE_COVERAGE
from companion.control_law import DEFAULT_GAINS
from companion.controller import ControllerConfig
from companion.estimates import ESTIMATE_VELOCITY_ERROR_STD_M_S
from companion.inspection import InspectionConfig
from companion.metrics import back_on_track_s
from companion.trajectory import waypoints_from_mission
from lockstep.campaigns.spec import LINK_QUANTITIES, Campaign
from lockstep.runner import RunResult, Scene, fly_auto_mission, fly_finite_time
from lockstep.scenes import scene_from_world
from missions.collision import distance_to_conductors_m
from missions.mission import Mission
from missions.plan_file import parse_plan
from missions.world import World, conductor_point_at, parse_world
from sitl.params import ParamStore

COLOURS = {"vegetation": (52, 96, 38), "debris": (96, 84, 70), "plastic_bag": (228, 228, 236),
           "kite": (210, 40, 40), "bird_nest": (120, 92, 60)}
WALL_CLOCK_COLUMNS = ("duration_s",)  # the only columns allowed to differ between reruns
STATUSES = ("completed", "incomplete", "crashed", "error")
AXES = "xyz"
SPEED_LIMIT_M_S = tuple(DEFAULT_GAINS.speed_limit_m_s)  # the paper's M per axis
# Corner settling: the estimate's distance to the planned straight segment after a corner
# must stay within a band: 2 cm (the paper's Table 2 RMSE is 8-15 mm, its max 18-32 mm)
# and 10 cm (what a GPS-grade estimate's own wander allows outdoors) ...
SETTLE_BANDS_M = {"2cm": 0.02, "10cm": 0.10}
# ... judged up to this far short of the segment's end (where the next turn begins), and
# over at most this long after the corner (Scenario 2's object is beyond it).
SETTLE_END_M = 0.15
SETTLE_WINDOW_S = 5.0


def comparable(row: dict[str, Any]) -> dict[str, Any]:
    """The row without its wall-clock columns: what must be equal for the same seed."""
    return {k: v for k, v in row.items() if k not in WALL_CLOCK_COLUMNS}


def build_world(campaign: Campaign, seed: int, inputs: dict[str, Any]) -> World:
    """The campaign's world with this flight's object and image conditions."""
    world = parse_world(campaign.world_text, source=f"{campaign.name} world")
    world = dataclasses.replace(world, seed=seed)
    object_keys = {"object_kind", "object_size_m", "object_along_m"}
    if object_keys & set(inputs):
        kind = inputs.get("object_kind")
        if kind == "none":
            world = dataclasses.replace(world, objects=())
        else:
            on_line = [o for o in world.objects if o.on_line]
            if not on_line:
                raise ValueError("object quantities need a world with an object on a conductor "
                                 "(the template)")
            template = on_line[0]
            conductor = world.conductors[template.conductor or 0]
            along = float(inputs.get("object_along_m", template.distance_m))
            if not 0.0 <= along <= conductor.horizontal_length_m:
                raise ValueError(f"object_along_m {along:g} outside the conductor "
                                 f"[0, {conductor.horizontal_length_m:g}] m")
            # Keep the template's height above its conductor point at the new distance.
            rise = template.position_m[2] - conductor_point_at(conductor,
                                                               template.distance_m)[2]
            point = conductor_point_at(conductor, along)
            kind = kind or template.kind
            obj = dataclasses.replace(
                template, kind=kind, colour_rgb=COLOURS.get(kind, template.colour_rgb),
                size_m=float(inputs.get("object_size_m", template.size_m)),
                position_m=(float(point[0]), float(point[1]), float(point[2] + rise)),
                distance_m=along)
            world = dataclasses.replace(world, objects=(obj,))
    light = {k: float(inputs[q]) for q, k in (("brightness", "brightness"),
                                               ("noise_std", "noise_std"),
                                               ("blur_px", "motion_blur_px")) if q in inputs}
    if light:
        world = dataclasses.replace(world, lighting=dataclasses.replace(world.lighting, **light))
    return world


def flight_params(campaign: Campaign, seed: int, inputs: dict[str, Any]) -> dict[str, float]:
    params: dict[str, float] = {"SIM_SEED": seed % (2**31 - 1), **campaign.params}
    params.update({k: v for k, v in inputs.items() if k.isupper()})  # parameters by name
    if "wind_speed_m_s" in inputs:
        speed = float(inputs["wind_speed_m_s"])
        direction = float(inputs.get("wind_dir_rad", 0.0))
        params["SIM_WIND_E"] = speed * math.cos(direction)
        params["SIM_WIND_N"] = speed * math.sin(direction)
    return params


def fly_seed(campaign: Campaign, seed: int, *, replay_dir: Path | None = None,
             frames: int = 0) -> dict[str, Any]:
    """``frames`` (with ``replay_dir``): save every ``frames``-th camera frame (0: none)."""
    # Fly one flight and return its row; an exception becomes a row with status 'error'.
    started = time.perf_counter()
    inputs = campaign.inputs(seed)
    row: dict[str, Any] = {"seed": seed, "status": "error", **inputs}
    try:
        row.update(_fly(campaign, seed, inputs, replay_dir, frames))
    except Exception as e:  # a flight that cannot be flown is recorded, never hidden
        row["status"] = "error"
        row["error"] = f"{type(e).__name__}: {e}"
        if replay_dir is not None:
            replay_dir.mkdir(parents=True, exist_ok=True)
            (replay_dir / "error.txt").write_text(traceback.format_exc())
    row["duration_s"] = round(time.perf_counter() - started, 3)
    return row


def error_row(campaign: Campaign, seed: int, message: str) -> dict[str, Any]:
    """The row of a flight whose worker failed (died, lost): flown again by a rerun."""
    return {"seed": seed, "status": "error", **campaign.inputs(seed), "error": message,
            "duration_s": 0.0}


def _fly(campaign: Campaign, seed: int, inputs: dict[str, Any], replay_dir: Path | None,
         frames: int) -> dict[str, Any]:
    world = build_world(campaign, seed, inputs)
    params = flight_params(campaign, seed, inputs)
    mission = parse_plan(campaign.plan_text, source=f"{campaign.name} plan")
    scene = scene_from_world(world)
    protocol = InspectionConfig()
    if campaign.controller == "cascade":
        result = fly_auto_mission(mission, scene, params=params, max_time_s=campaign.max_time_s)
    else:
        store = ParamStore(params)
        estimate = declared_estimate(store)
        perception = _perception(campaign.perception, world, estimate)
        if frames and replay_dir is not None:
            perception = _saving_frames(perception, world, replay_dir / "frames", frames)
        extra: dict[str, Any] = {}
        if any(q in inputs for q in LINK_QUANTITIES):
            from lockstep.runner import Link  # checked when the campaign file was read
            extra["link"] = Link.symmetric(float(inputs.get("link_delay_s", 0.0)),
                                           jitter_s=float(inputs.get("link_jitter_s", 0.0)),
                                           loss=float(inputs.get("link_loss", 0.0)),
                                           seed=seed)
        gains = dataclasses.replace(DEFAULT_GAINS, gamma2=float(inputs["gamma2"])) \
            if "gamma2" in inputs else DEFAULT_GAINS
        extra["config"] = ControllerConfig(  # the hover thrust the runner's default reads
            gains=gains, hover_thrust=store["MPC_THR_HOVER"],
            velocity_error_std_m_s=ESTIMATE_VELOCITY_ERROR_STD_M_S[estimate])
        result = fly_finite_time(
            mission, scene, params=params, perception=perception,
            protocol=protocol if perception else None, max_time_s=campaign.max_time_s,
            clearance_estimate=estimate, clearance_coverage=float(
                inputs.get("clearance_coverage", DEFAULT_CLEARANCE_COVERAGE)), **extra)
    if replay_dir is not None:
        write_telemetry(result, replay_dir / "telemetry")
    out = measure(result, world, protocol)
    if campaign.controller == "cascade" and out["status"] == "completed":
        # The cascade's runner calls a flight landed when it is on the ground and disarmed,
        # also when it never took off (COM_DISARM_PRFLT) or was disarmed short of the end:
        # completed only when AUTO.MISSION reached the mission's last item.
        last = f"item{len(mission.items) - 1}"
        if not any(r.get("phase") == last for r in result.rows):
            out["status"] = "incomplete"
            out["outcome"] = ("disarmed on the ground before the mission's last item "
                              f"(reached {result.rows[-1]['phase'] if result.rows else '-'})")
    return {**out, **corner_settling(result.rows, mission, scene)}


def declared_estimate(params: ParamStore) -> str:
    """The kind of estimate a flight's companion is told it flies on (``--estimate``), from
    the SITL's estimator errors: what the operator of such a set-up knows of it (GNSS,
    RTK or motion capture). gps from 5 cm of smooth error (the gps profile: 0.16 m) or
    8 mm of white noise (0.03 m/s of velocity error once differentiated, beyond rtk's
    0.012); rtk from 5 mm smooth (its profile: 0.02 m) or 1 mm white (5 mm: 0.015 m/s);
    mocap below (a perfect estimate too)."""
    smooth_m = max(params["SIM_EKF_POS_STD"], params["SIM_GPS_DRIFT"])
    white_m = params["SIM_GPS_NOISE"]
    if smooth_m >= 0.05 or white_m >= 0.008:
        return "gps"
    if smooth_m >= 0.005 or white_m >= 0.001:
        return "rtk"
    return "mocap"


def write_telemetry(result: RunResult, folder: Path) -> None:
    """Every row the runner recorded (all its columns, e.g. the truth beside the estimate),
    its events and metrics: telemetry.csv, events.jsonl, summary.json."""
    import csv
    import json

    folder.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(k for r in result.rows for k in r))  # in order of appearance
    with open(folder / "telemetry.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=names, restval="")
        writer.writeheader()
        writer.writerows(result.rows)
    events = getattr(result, "pilot_events", None)
    with open(folder / "events.jsonl", "w") as f:
        if events:
            for e in events:
                f.write(json.dumps({"time_s": e.time_s, "event": e.kind.value, "text": e.text,
                                    **e.data}, default=str) + "\n")
        else:
            for time_s, text in result.events:
                f.write(json.dumps({"time_s": time_s, "text": text}) + "\n")
    (folder / "summary.json").write_text(json.dumps(
        {"metrics": result.metrics, "landed": result.landed, "disarmed": result.disarmed},
        indent=1, default=_plain) + "\n")


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _perception(kind: str, world: World, estimate: str) -> Any:
    if kind == "oracle":
        from lockstep.oracle import oracle_perception
        return oracle_perception(world)
    if kind == "vision":
        from lockstep.camera_perception import camera_perception
        return camera_perception(world, estimate=estimate)
    return None


def _saving_frames(perception: Any, world: World, folder: Path, every: int) -> Any:
    """The same perception, every ``every``-th frame also rendered (again) and saved as PNG.

    The renderer is deterministic for a world and pose: the saved frame is the one the
    perception saw, and the flight is unchanged."""
    import cv2

    from sitl.render import Renderer

    if perception is None:
        raise ValueError("camera frames need perception 'oracle' or 'vision' (the camera "
                         "is not in the loop otherwise)")
    folder.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(world)
    frame_id = 0

    def perceive(ap: Any) -> Any:
        nonlocal frame_id
        if frame_id % every == 0:
            truth = ap.vehicle.truth()
            image = renderer.render(truth.pos_enu_m, truth.q_wxyz, frame_id=frame_id,
                                    time_s=ap.time_s, with_truth=False).image
            cv2.imwrite(str(folder / f"{frame_id:06d}.png"), image)
        frame_id += 1
        return perception(ap)

    return perceive


def measure(result: RunResult, world: World, protocol: InspectionConfig) -> dict[str, Any]:
    """The row's metrics from a flown result, against the world's truth."""
    m = result.metrics
    rows = result.rows
    # The runner's own verdict where it gives one (landed and disarmed under the
    # companion's control), else landed and disarmed.
    completed = bool(getattr(result, "completed", result.landed and result.disarmed))
    crash = getattr(result, "crash", None)
    out: dict[str, Any] = {
        "status": "crashed" if crash is not None else "completed" if completed
        else "incomplete",
        "landed": bool(result.landed), "disarmed": bool(result.disarmed),
        "flight_time_s": float(rows[-1]["time_s"]) if rows else 0.0,
        "inspect_samples": int(m.get("samples", 0)),
    }
    for axis in AXES:
        a = m.get(axis, {})
        out[f"rmse_{axis}_m"] = _num(a.get("rmse_m"))
        out[f"max_abs_err_{axis}_m"] = _num(a.get("max_abs_m"))
        out[f"max_abs_v_{axis}_m_s"] = _num(a.get("max_abs_speed_m_s"))
    out["speed_limit_respected"] = bool(m.get("speed_limit_respected", False))
    thrust = [r["thrust"] for r in rows if "thrust" in r]
    out["mean_thrust"] = _num(float(np.mean(thrust)) if thrust else None)
    # Effort over the inspection leg, the same for both pilots: the commanded collective
    # thrust's spread (0..1 of full thrust) and the true tilt's RMS (what holds x, y).
    leg = [r for r in rows if r.get("phase") == "inspect"]
    leg_thrust = [r["thrust"] for r in leg if "thrust" in r]
    out["thrust_std_inspect"] = _num(float(np.std(leg_thrust)) if leg_thrust else None)
    tilt = [r["true_tilt_deg"] for r in leg if "true_tilt_deg" in r]
    out["tilt_rms_inspect_deg"] = _num(float(np.sqrt(np.mean(np.square(tilt))))
                                       if tilt else None)
    out["min_clearance_est_m"] = _num(min_clearance_m(rows, world))
    if rows and "true_x" in rows[-1]:  # the runner records the truth: what a wire meets
        out["min_clearance_true_m"] = _num(min_clearance_m(rows, world, prefix="true_"))
        # the speed limit is about the true speed; the estimate's is off by its error
        for axis in AXES:
            speeds = [abs(r[f"true_v{axis}"]) for r in rows
                      if r.get("armed") and f"true_v{axis}" in r]
            out[f"max_true_v_{axis}_m_s"] = _num(max(speeds) if speeds else None)
    # How far below the limit M the fastest axis stayed (negative: the limit broken).
    fastest = [(out.get(f"max_true_v_{a}_m_s", out[f"max_abs_v_{a}_m_s"]), m)
               for a, m in zip(AXES, SPEED_LIMIT_M_S, strict=True)]
    margins = [m - v for v, m in fastest if v is not None]
    out["v_margin_m_s"] = _num(min(margins) if margins else None)
    if crash is not None:  # what was hit, where the vehicle's centre was, when
        out["crash"] = crash.contact.describe()
        out["crash_kind"] = crash.contact.kind
        out.update({f"crash_{a}_m": float(v) for a, v in zip(AXES, crash.contact.position_enu_m,
                                                            strict=True)})
        out["crash_time_s"] = float(crash.time_s)
    outcome = getattr(result, "outcome", None)
    if outcome is not None:
        out["outcome"] = str(outcome.reason)
    inspection = result.inspection
    if inspection is not None:
        approached = [text for _, text in result.events if text.endswith(": APPROACH")]
        out["triggered"] = bool(approached)
        out["captures"] = len(inspection.captures)
        out["objects"] = len(world.objects)
        if world.objects and inspection.hover_log:
            target = np.array(world.objects[0].position_m) + np.array(protocol.hover_offset_m)
            hover = np.mean([p for _, p in inspection.hover_log], axis=0)
            out.update({f"hover_{a}_m": float(hover[i]) for i, a in enumerate(AXES)})
            out["hover_error_m"] = float(np.linalg.norm(hover - target))
        back = back_on_track_s(result.events)
        after = [r for r in rows if back is not None and r["time_s"] >= back and
                 r["phase"] == "inspect"]
        for axis in AXES:
            err = np.array([r[f"err_{axis}"] for r in after])
            out[f"rmse_after_object_{axis}_m"] = _num(float(np.sqrt(np.mean(err**2)))
                                                      if err.size else None)
    return out


def corner_settling(rows: list[dict[str, Any]], mission: Mission, scene: Scene
                    ) -> dict[str, Any]:
    """Settling after each corner of the planned path, the same yardstick for both pilots.

    The corners are the interior points of the mission's straight legs
    (``companion.trajectory.waypoints_from_mission`` from the scene's pad), not a pilot's
    own reference: the cascade's early waypoint acceptance cuts a corner, and that is part
    of what is measured. Corner k is passed at the estimate's closest approach to it (after
    corner k-1's); for each band B of SETTLE_BANDS_M, ``settle_c{k}_{B}_s`` is then the
    time until the estimate's distance to the next segment stays within B, judged until
    the estimate is SETTLE_END_M from the segment's end or SETTLE_WINDOW_S have passed: 0
    if it never left the band, None if it was still outside at the end.
    ``settle_max_{B}_s`` is the largest over the corners that settled,
    ``corners_unsettled_{B}`` how many did not."""
    start = np.asarray(scene.spawn_enu_m, dtype=float)
    legs = waypoints_from_mission(mission, scene.origin, scene.origin.alt_m + float(start[2]),
                                  start, ground_z_m=float(start[2]))
    points = [start] + [np.asarray(leg.target_m, dtype=float) for leg in legs]
    flown = [r for r in rows if r.get("armed")]
    if len(points) < 3 or not flown:
        return {}
    t = np.array([r["time_s"] for r in flown])
    pos = np.array([(r["pos_x"], r["pos_y"], r["pos_z"]) for r in flown])
    out: dict[str, Any] = {}
    settled: dict[str, list[float]] = {b: [] for b in SETTLE_BANDS_M}
    unsettled = dict.fromkeys(SETTLE_BANDS_M, 0)
    i0 = 0
    for k in range(1, len(points) - 1):
        corner, end = points[k], points[k + 1]
        if i0 >= len(t):
            for b in SETTLE_BANDS_M:
                out[f"settle_c{k}_{b}_s"] = None
                unsettled[b] += 1
            continue
        i_c = i0 + int(np.argmin(np.linalg.norm(pos[i0:] - corner, axis=1)))
        seg = end - corner
        length = float(np.linalg.norm(seg))
        u = seg / length if length > 0 else seg
        rel = pos[i_c:] - corner
        along = rel @ u
        cross = np.linalg.norm(rel - np.outer(along, u), axis=1)
        window = (t[i_c:] - t[i_c] <= SETTLE_WINDOW_S) & (along <= length - SETTLE_END_M)
        n = max(int(np.argmin(window)) if not window.all() else len(window), 1)
        for b, band_m in SETTLE_BANDS_M.items():
            outside = np.flatnonzero(cross[:n] > band_m)
            if outside.size == 0:
                value: float | None = 0.0
            elif outside[-1] == n - 1:  # still outside the band when judging ended
                value = None
            else:
                value = float(t[i_c + outside[-1] + 1] - t[i_c])
            out[f"settle_c{k}_{b}_s"] = value
            if value is None:
                unsettled[b] += 1
            else:
                settled[b].append(value)
        i0 = i_c + 1
    for b in SETTLE_BANDS_M:
        out[f"settle_max_{b}_s"] = max(settled[b]) if settled[b] else None
        out[f"corners_unsettled_{b}"] = unsettled[b]
    return out


def min_clearance_m(rows: list[dict[str, Any]], world: World, *,
                    prefix: str = "pos_") -> float | None:
    """Smallest distance of the position (armed rows) to any conductor's axis
    (``missions.collision``): the estimate's (``pos_``) or the truth's (``true_``)."""
    x, y, z = (f"{prefix}{a}" for a in AXES)
    pos = np.array([(r[x], r[y], r[z]) for r in rows if r.get("armed") and x in r],
                   dtype=float).reshape(-1, 3)
    if not world.conductors or not pos.size:
        return None
    return float(distance_to_conductors_m(pos, world).min())


def _num(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
