"""Which line did the vision track? A campaign's flights again, each frame checked.

Flies seeds of a campaign with camera perception (lockstep, as ``python -m
lockstep.campaign`` flies them: the same world, parameters and link) and checks every
processed frame's tracked line against the conductor: the image line back-projected
from the TRUE pose onto the conductor's plane, its horizontal offset from the conductor
(the world's first one, taken as straight: + to its right, east for Scenario 2's).
Prints per seed the protocol's events ("off the line", approaches, inspections, objects
lost, given up) and the frames tracking something else (how far, coasting or measured,
of which polarity), then the totals. Written for issue 15 (the conductor's shadow taking the track):

    .venv/bin/python tools/line_track_audit.py \
        lockstep/campaigns/examples/scenario2-outdoor.toml --seeds 1-20
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from companion.inspection import InspectionConfig  # noqa: E402
from companion.perception import PerceptionPipeline  # noqa: E402
from companion.vision import line_geometry  # noqa: E402
from lockstep.camera_perception import perception_config  # noqa: E402
from lockstep.campaigns import flight as campaign_flight  # noqa: E402
from lockstep.campaigns.spec import load_campaign  # noqa: E402
from lockstep.runner import Link, fly_finite_time  # noqa: E402
from lockstep.scenes import scene_from_world  # noqa: E402
from missions.plan_file import parse_plan  # noqa: E402
from missions.world import conductor_points_enu  # noqa: E402
from sitl.params import ParamStore  # noqa: E402
from sitl.render import Renderer  # noqa: E402

EVENTS = {"off": "off the line", "approach": "on the line: APPROACH",
          "inspect": "State: INSPECT", "lost": "lost during approach",
          "given_up": "not inspected", "search": "Line lost"}


def audit(campaign_path: Path, seed: int, *, tolerance_m: float) -> tuple[Counter, Counter]:
    """(event counts, off-conductor frames by (distance 0.1 m, polarity or 'coast'))."""
    campaign = load_campaign(campaign_path)
    inputs = campaign.inputs(seed)
    world = campaign_flight.build_world(campaign, seed, inputs)
    params = campaign_flight.flight_params(campaign, seed, inputs)
    pipeline = PerceptionPipeline(perception_config(
        world, campaign_flight.declared_estimate(ParamStore(params))))
    renderer = Renderer(world, pipeline.config.camera)
    frames: Counter = Counter()
    # The conductor's horizontal axis (straight: its end points); + is to its right
    # looking from its start (east for Scenario 2's, along +y).
    ends = conductor_points_enu(world.conductors[0], 2)[:, :2]
    along = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
    right = np.array([along[1], -along[0]])

    def perceive(ap):
        truth = ap.vehicle.truth()
        image = renderer.render(truth.pos_enu_m, truth.q_wxyz, frame_id=frames["processed"],
                                time_s=ap.time_s, with_truth=False).image
        result = pipeline.process(image, ap.time_s, ap.est.pos_enu_m, ap.est.q_wxyz)
        frames["processed"] += 1
        track = result.track
        if track.valid and track.line is not None:
            g = line_geometry(track.line, pipeline.config.camera, truth.pos_enu_m,
                              truth.q_wxyz, line_height_m=pipeline.config.line_height_m)
            offset_m = float((np.array(g.closest_point_enu[:2]) - ends[0]) @ right) \
                if g is not None else 0.0
            if abs(offset_m) > tolerance_m:
                kind = "coast" if track.measurement is None else \
                    f"polarity {track.measurement.polarity:+d}"
                frames[(round(offset_m, 1), kind)] += 1
        return result.perception

    link = Link.symmetric(float(inputs.get("link_delay_s", 0.0)),
                          jitter_s=float(inputs.get("link_jitter_s", 0.0)),
                          loss=float(inputs.get("link_loss", 0.0)), seed=seed)
    result = fly_finite_time(parse_plan(campaign.plan_text, source=str(campaign_path)),
                             scene_from_world(world),
                             params=params,
                             perception=perceive, protocol=InspectionConfig(),
                             max_time_s=campaign.max_time_s, link=link)
    texts = [e.text for e in result.pilot_events if e.kind.value == "protocol"]
    events = Counter({k: sum(s in t for t in texts) for k, s in EVENTS.items()})
    events["completed"] = int(bool(result.completed))
    return events, frames


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("campaign", type=Path)
    parser.add_argument("--seeds", default="1-20", help="e.g. 1-20 or 3,5,9")
    parser.add_argument("--tolerance-m", type=float, default=0.05,
                        help="a tracked line farther than this from the conductor counts")
    args = parser.parse_args(argv)
    total_events: Counter = Counter()
    off_frames = flights_off = 0
    for seed in _seeds(args.seeds):
        events, frames = audit(args.campaign, seed, tolerance_m=args.tolerance_m)
        off = {k: v for k, v in frames.items() if k != "processed"}
        print(f"seed {seed}: {dict(events)}; {frames['processed']} frames, "
              f"{sum(off.values())} off the conductor {off or ''}", flush=True)
        total_events += events
        off_frames += sum(off.values())
        flights_off += bool(off)
    print(f"total: {dict(total_events)}; frames off the conductor {off_frames} "
          f"in {flights_off} flights")
    return 0


if __name__ == "__main__":
    sys.exit(main())
