"""The warm-ups compile every kernel a flight calls: the companion's vision, the SITL's.

numba compiles a kernel on its first call with a new signature, a stall of seconds in
flight (with a fresh cache the object scan once compiled mid-inspection: the line was
lost, and once LLVM crashed in the companion; the SITL's conductor drawing compiled when
a wire first came into view, 7.5 s without physics or MAVLink). ``PerceptionPipeline.
warm_up`` and ``sitl.render.Renderer.warm_up`` (with ``sitl.vehicle.warm_up``) run every
path before their process reports ready; this holds them to that: in a fresh process,
each warmed up as ``companion.app`` and ``sitl.__main__`` do, then lockstep camera
flights over worlds that take every branch (acquisition, tracking, the object scan on
the line, a ground border under a conductor that changes polarity along it). No compiled
kernel may gain a signature after the warm-ups.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from companion.perception import PerceptionConfig, PerceptionPipeline
from missions.camera import CameraModel

_REPO = Path(__file__).resolve().parents[1]

_PROBE = r"""
import importlib, json, sys
from numba.core.dispatcher import Dispatcher
from lockstep.camera_perception import camera_perception, perception_config
from lockstep.campaign import RunSpec, build_world, fly_spec
from companion.perception import PerceptionPipeline
from missions.numba_cache import COMPILED_MODULES
from sitl.render import Renderer
from sitl.vehicle import warm_up as warm_up_vehicle

def signatures():
    out = {}
    for name in COMPILED_MODULES:
        if not name.startswith(("companion.vision.", "sitl.")):
            continue
        mod = importlib.import_module(name)
        for attr, obj in vars(mod).items():
            if isinstance(obj, Dispatcher):
                out[f"{name}.{attr}"] = sorted(str(s) for s in obj.signatures)
    return out

specs = [RunSpec(**s) for s in json.loads(sys.argv[1])]
took_every_path = PerceptionPipeline(perception_config(build_world(specs[0]))).warm_up()
warm_up_vehicle()  # and the SITL's, as sitl/__main__ does before it says it is up
Renderer(build_world(specs[0])).warm_up()  # (as its FrameStreamer does)
before = signatures()
flights = []
for spec in specs:
    result, world = fly_spec(spec, camera_perception)
    flights.append({"landed": result.landed,
                    "approached": any(t.endswith(": APPROACH") for _, t in result.events)})
after = signatures()
grown = {k: sorted(set(v) - set(before.get(k, []))) for k, v in after.items()
         if set(v) - set(before.get(k, []))}
print(json.dumps({"took_every_path": took_every_path, "grown": grown,
                  "warmed": sum(map(bool, before.values())), "flights": flights}))
"""


@pytest.mark.integration
def test_no_kernel_compiles_after_the_warm_up() -> None:
    # An object on the line over the crossing world (a path under the conductor: its
    # ridge changes polarity along it), and a clean run over the street's kerbs.
    specs = [{"seed": 2026001, "object_kind": "plastic_bag", "object_y_m": 0.8,
              "world": "scenario2_crossing"},
             {"seed": 2026002, "object_kind": None, "world": "scenario2_urban"}]
    env = {**os.environ, "PYTHONPATH": str(_REPO)}
    run = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(specs)], cwd=_REPO,
                         env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    # The flights did what the test needs: the object was approached, both landed.
    assert report["flights"] == [{"landed": True, "approached": True},
                                 {"landed": True, "approached": False}]
    assert report["took_every_path"]
    assert report["warmed"] >= 5  # the probe saw the kernels (not an empty module list)
    assert report["grown"] == {}, f"compiled in flight: {report['grown']}"


@pytest.mark.parametrize(("width_px", "height_px"), [(320, 240), (1280, 720), (1920, 1080)])
def test_the_warm_up_frame_takes_every_path_at_any_camera_size(width_px: int,
                                                               height_px: int) -> None:
    # (A wire and a blob drawn at QVGA sizes vanish in a 1080p frame's work image.)
    camera = CameraModel(width_px=width_px, height_px=height_px)
    assert PerceptionPipeline(PerceptionConfig(camera=camera)).warm_up()
