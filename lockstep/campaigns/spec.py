"""Campaign files: what to fly, with which controller, and every randomised quantity.

A campaign file is TOML (read with the standard library's ``tomllib``)::

    name = "scenario1-outdoor"      # optional; default: the file's stem
    scenario = "scenario1"          # a bundled scenario (its .plan and its world), or:
    # plan = "my.plan"              #   a QGC plan and a world file, relative to this file
    # world = "my_world.toml"
    controller = "finite-time"      # "finite-time" (the companion's law, OFFBOARD)
                                    # or "cascade" (the SITL's PX4-style AUTO.MISSION)
    perception = "none"             # "none", "oracle" (ground truth) or "vision"
                                    # (camera + the companion's vision); finite-time only
    flights = 100                   # seeds first_seed .. first_seed + flights - 1
    first_seed = 1
    max_time_s = 120.0              # simulated time limit of one flight
    group_by = ["SIM_GUST_STD"]     # optional: summary tables per value of these quantities

    [params]                        # fixed autopilot / SITL parameters (sitl.params)
    SIM_GUST_L = 5.0

    [random]                        # one distribution per randomised quantity
    wind_speed_m_s = { uniform = [0.0, 8.0] }
    wind_dir_rad = { uniform = [0.0, 6.283185307179586] }
    SIM_GPS_NOISE = { normal = [0.0, 0.002], clip = [0.0, 0.01] }
    SIM_MOT_FAIL = { choice = [0, 2], weights = [3, 1] }
    SIM_GUST_STD = { cycle = [0.0, 0.5, 1.0] }         # a sweep: seed by seed

Distributions: ``uniform = [lo, hi]``, ``normal = [mean, std]`` (with ``clip = [lo, hi]``,
required for a parameter so that every draw is inside the parameter's range),
``choice = [...]`` (optional ``weights``), ``value = x`` (a constant, recorded like the
others), ``cycle = [...]`` (a sweep: value ``(seed // every) % len`` of the list, optional
``every = k``, default 1; two cycles of lengths n and m with every = 1 and every = n
cover their n x m grid in n x m consecutive seeds). A randomised quantity is either a
parameter of ``sitl.params`` (SIM_*, MPC_*, ...) or one of QUANTITIES below.

Every draw depends on the flight's seed and the quantity's name only (one generator
per quantity, seeded with both), so a flight is reproduced from its seed alone, and
adding a quantity to a file leaves the other quantities' draws unchanged. SIM_SEED is
the flight's seed unless the file sets it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from missions.scenarios import scenario_path
from missions.world import world_path
from sitl.params import SPECS, ParamType

CONTROLLERS = ("finite-time", "cascade")
PERCEPTIONS = ("none", "oracle", "vision")
OBJECT_KINDS = ("vegetation", "debris", "plastic_bag", "kite", "bird_nest", "none")

# Quantities that are not parameters: name -> (kind, allowed range or values, meaning).
QUANTITIES: dict[str, tuple[str, Any, str]] = {
    "wind_speed_m_s": ("float", (0.0, 30.0), "constant horizontal wind speed"),
    "wind_dir_rad": ("float", (-1e3, 1e3), "direction the wind blows towards, ENU, from East"),
    "object_kind": ("choice", OBJECT_KINDS, "foreign object on the conductor ('none': clean)"),
    "object_size_m": ("float", (0.02, 1.0), "characteristic size of the object"),
    "object_along_m": ("float", (0.0, 1e3), "object's distance along its conductor"),
    "brightness": ("float", (0.05, 3.0), "image brightness factor"),
    "noise_std": ("float", (0.0, 50.0), "image noise std, grey levels"),
    "blur_px": ("float", (0.0, 10.0), "motion blur, pixels"),
    # The companion link, each way (lockstep.runner.Link.symmetric): finite-time only.
    "link_delay_s": ("float", (0.0, 2.0), "companion link delay, each way"),
    "link_jitter_s": ("float", (0.0, 1.0), "companion link jitter (uniform extra delay)"),
    "link_loss": ("float", (0.0, 0.9), "companion link loss fraction, each way"),
    # The finite-time law's damping exponent (companion.control_law.FiniteTimeGains):
    # the paper's printed 0.86 against its condition 2 gamma1/(gamma1 + 1) = 0.8764.
    "gamma2": ("float", (0.5, 1.0), "finite-time law's exponent gamma2"),
    # The companion's clearance rule (companion.clearance, --clearance-coverage): sigmas of
    # the declared estimate's position error kept beyond the 0.3 m minimum (default 3).
    "clearance_coverage": ("float", (0.0, 6.0), "clearance rule's sigmas of position error"),
}
LINK_QUANTITIES = ("link_delay_s", "link_jitter_s", "link_loss")
COMPANION_QUANTITIES = (*LINK_QUANTITIES, "gamma2", "clearance_coverage")  # finite-time
_TOP_KEYS = {"name", "scenario", "plan", "world", "controller", "perception", "flights",
             "first_seed", "max_time_s", "params", "random", "group_by", "base"}
MAX_FLIGHTS = 10_000_000


class CampaignError(ValueError):
    """A campaign file that cannot be flown, with the reason."""


@dataclass(frozen=True)
class Distribution:
    name: str
    kind: str  # uniform, normal, choice, value, cycle
    args: tuple[Any, ...]
    clip: tuple[float, float] | None = None
    weights: tuple[float, ...] | None = None
    every: int = 1  # cycle: seeds per value

    def draw(self, seed: int) -> Any:
        # One generator per (seed, quantity): independent of the other quantities.
        rng = np.random.default_rng([seed, zlib.crc32(self.name.encode())])
        if self.kind == "value":
            return self.args[0]
        if self.kind == "cycle":
            return self.args[(seed // self.every) % len(self.args)]
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "normal":
            x = float(rng.normal(self.args[0], self.args[1]))
            return float(np.clip(x, *self.clip)) if self.clip else x
        p = None
        if self.weights:
            w = np.asarray(self.weights, dtype=float)
            p = w / w.sum()
        value = self.args[int(rng.choice(len(self.args), p=p))]
        return value

    def identity(self) -> dict[str, Any]:
        """The distribution as the file gave it (defaults left out, so that a new option
        with a default does not make existing results folders look different)."""
        out: dict[str, Any] = {"name": self.name, "kind": self.kind, "args": list(self.args)}
        if self.clip is not None:
            out["clip"] = list(self.clip)
        if self.weights is not None:
            out["weights"] = list(self.weights)
        if self.every != 1:
            out["every"] = self.every
        return out

    def support(self) -> tuple[float, float] | None:
        """The smallest interval holding every numeric draw (None for strings)."""
        values = [a for a in self.args if not isinstance(a, str)]
        if len(values) != len(self.args):
            return None
        if self.kind == "uniform":
            return (min(values), max(values))
        if self.kind == "normal":
            return self.clip or (-math.inf, math.inf)
        return (min(values), max(values))


@dataclass(frozen=True)
class Campaign:
    """A parsed, validated campaign; plan and world carried as text (workers need no files)."""

    name: str
    controller: str
    perception: str
    flights: int
    first_seed: int
    max_time_s: float
    plan_text: str
    world_text: str
    params: dict[str, float] = field(default_factory=dict)
    random: tuple[Distribution, ...] = ()
    group_by: tuple[str, ...] = ()  # summary tables per value of these (not in identity)
    source: str = ""  # the file's text, kept in the results folder

    @property
    def seeds(self) -> range:
        return range(self.first_seed, self.first_seed + self.flights)

    def with_flights(self, flights: int) -> Campaign:
        return dataclasses.replace(self, flights=_count(flights, "flights"))

    def inputs(self, seed: int) -> dict[str, Any]:
        """This flight's randomised quantities, in the file's order."""
        return {d.name: d.draw(seed) for d in self.random}

    def identity(self) -> dict[str, Any]:
        """What must not change between a campaign's runs for its rows to stay comparable."""
        return {"controller": self.controller, "perception": self.perception,
                "max_time_s": self.max_time_s, "plan": self.plan_text, "world": self.world_text,
                "params": self.params, "random": [d.identity() for d in self.random]}


def load_campaign(path: str | Path) -> Campaign:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise CampaignError(f"{path}: cannot read: {e.strerror}") from e
    return parse_campaign(text, base_dir=path.parent, default_name=path.stem, source=str(path))


def parse_campaign(text: str, *, base_dir: Path = Path("."), default_name: str = "campaign",
                   source: str = "<string>") -> Campaign:
    data, text = _with_base(text, base_dir, source)
    name = _str(data.get("name", default_name), "name")
    if not name or any(c in name for c in "/\\\0") or name.startswith("."):
        raise CampaignError(f"{source}: name {name!r} cannot be a folder name")
    controller = _one_of(data.get("controller", "finite-time"), CONTROLLERS, "controller")
    perception = _one_of(data.get("perception", "none"), PERCEPTIONS, "perception")
    if controller == "cascade" and perception != "none":
        raise CampaignError(f"{source}: the cascade flies AUTO.MISSION without the companion: "
                            "perception must be 'none'")
    plan_text, world_text = _mission_files(data, base_dir, source)
    max_time_s = data.get("max_time_s", 120.0)
    if not isinstance(max_time_s, int | float) or isinstance(max_time_s, bool) or \
            not 0.0 < max_time_s <= 36_000.0:
        raise CampaignError(f"{source}: max_time_s must be in (0, 36000] s, got {max_time_s!r}")
    params_in = data.get("params", {})
    if not isinstance(params_in, dict):
        raise CampaignError(f"{source}: [params] must be a table")
    params = {k: _param_value(k, v, source) for k, v in params_in.items()}
    random_in = data.get("random", {})
    if not isinstance(random_in, dict):
        raise CampaignError(f"{source}: [random] must be a table")
    random = tuple(_distribution(k, v, source) for k, v in random_in.items())
    clash = sorted(set(params) & set(random_in))
    if clash:
        raise CampaignError(f"{source}: {clash} both fixed in [params] and in [random]")
    if perception == "none" and any(d.name in _IMAGE_QUANTITIES for d in random):
        raise CampaignError(f"{source}: image quantities need perception 'oracle' or 'vision'")
    law_only = sorted({d.name for d in random} & {"gamma2", "clearance_coverage"})
    if law_only and controller != "finite-time":
        raise CampaignError(f"{source}: {', '.join(law_only)}: the finite-time law's "
                            "companion's: controller must be finite-time")
    if any(d.name in LINK_QUANTITIES for d in random):
        if controller != "finite-time":
            raise CampaignError(f"{source}: link quantities are the companion's link: "
                                "controller must be finite-time")
        import lockstep.runner
        if not hasattr(lockstep.runner, "Link"):
            raise CampaignError(f"{source}: this lockstep.runner has no companion-link "
                                "model (Link)")
    group_by = data.get("group_by", [])
    discrete = {d.name for d in random if d.kind in ("choice", "cycle", "value")}
    if not isinstance(group_by, list) or not all(g in discrete for g in group_by) or \
            len(set(group_by)) != len(group_by):
        raise CampaignError(f"{source}: group_by: a list of distinct [random] quantities "
                            f"drawn by choice, cycle or value (have {sorted(discrete)})")
    return Campaign(name=name, controller=controller, perception=perception,
                    flights=_count(data.get("flights", 10), "flights"),
                    first_seed=_seed(data.get("first_seed", 1)), max_time_s=float(max_time_s),
                    plan_text=plan_text, world_text=world_text, params=params, random=random,
                    group_by=tuple(group_by), source=text)


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{source}: not TOML: {e}") from e
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise CampaignError(f"{source}: unknown keys {unknown} (known: {sorted(_TOP_KEYS)})")
    return data


def _with_base(text: str, base_dir: Path, source: str) -> tuple[dict[str, Any], str]:
    """The file's table over its ``base`` file's (one level): a variant of a campaign (the
    other controller, a sweep of one quantity) says only what differs, and the profile it
    shares lives in one file. [params] and [random] merge key by key, this file's on top;
    ``name`` is never inherited. Returns the merged table and the text kept as the
    campaign's source (this file, then the base file as comments)."""
    data = _read_toml(text, source)
    if "base" not in data:
        return data, text
    path = base_dir / _str(data.pop("base"), "base")
    try:
        base_text = path.read_text()
    except OSError as e:
        raise CampaignError(f"{source}: base: cannot read {path}: {e.strerror}") from e
    base = _read_toml(base_text, str(path))
    if "base" in base:
        raise CampaignError(f"{source}: base {path.name} has a base itself (one level only)")
    base.pop("name", None)
    if "scenario" in data or "plan" in data:  # the mission is this file's, whole
        for key in ("scenario", "plan", "world"):
            base.pop(key, None)
    merged = {**base, **data}
    for table in ("params", "random"):
        if isinstance(base.get(table), dict) and isinstance(data.get(table), dict):
            merged[table] = {**base[table], **data[table]}
    kept = text.rstrip() + f"\n\n# ---- base: {path.name} (merged under the above) ----\n" + \
        "".join(f"# {line}\n" for line in base_text.splitlines())
    return merged, kept


_IMAGE_QUANTITIES = {"object_kind", "object_size_m", "object_along_m", "brightness",
                     "noise_std", "blur_px"}


def _mission_files(data: dict[str, Any], base_dir: Path, source: str) -> tuple[str, str]:
    if "scenario" in data:
        if "plan" in data or "world" in data:
            raise CampaignError(f"{source}: give either scenario or plan + world")
        name = _str(data["scenario"], "scenario")
        try:
            plan, world = scenario_path(name), world_path(name)
        except (KeyError, ValueError, FileNotFoundError) as e:
            raise CampaignError(f"{source}: unknown scenario {name!r}: {e}") from e
    elif "plan" in data and "world" in data:
        plan = base_dir / _str(data["plan"], "plan")
        world = base_dir / _str(data["world"], "world")
    else:
        raise CampaignError(f"{source}: needs scenario, or plan and world")
    try:
        return plan.read_text(), world.read_text()
    except OSError as e:
        raise CampaignError(f"{source}: cannot read {e.filename}: {e.strerror}") from e


def _distribution(name: str, spec: Any, source: str) -> Distribution:
    where = f"{source}: random.{name}"
    if name not in SPECS and name not in QUANTITIES:
        raise CampaignError(f"{where}: neither a parameter of sitl.params nor one of "
                            f"{sorted(QUANTITIES)}")
    if not isinstance(spec, dict):
        raise CampaignError(f"{where}: must be a table such as {{ uniform = [0, 1] }}")
    kinds = [k for k in ("uniform", "normal", "choice", "value", "cycle") if k in spec]
    extra = sorted(set(spec) - {"uniform", "normal", "choice", "value", "cycle", "clip",
                                "weights", "every"})
    if len(kinds) != 1 or extra:
        raise CampaignError(f"{where}: exactly one of uniform, normal, choice, value, cycle "
                            f"(with clip for normal, weights for choice, every for cycle); "
                            f"got {sorted(spec)}")
    kind = kinds[0]
    raw = spec[kind]
    if kind in ("uniform", "normal", "choice", "cycle") and not isinstance(raw, list):
        raise CampaignError(f"{where}: {kind} takes a list, got {raw!r}")
    args = tuple(raw) if kind in ("uniform", "normal", "choice", "cycle") else (raw,)
    if kind in ("uniform", "normal"):
        if len(args) != 2 or not all(_is_number(a) for a in args):
            raise CampaignError(f"{where}: {kind} takes two numbers, got {raw!r}")
        args = (float(args[0]), float(args[1]))
        if kind == "uniform" and not args[0] <= args[1]:
            raise CampaignError(f"{where}: uniform needs lo <= hi, got {raw!r}")
        if kind == "normal" and not args[1] >= 0.0:
            raise CampaignError(f"{where}: normal needs std >= 0, got {raw!r}")
    if kind in ("choice", "cycle") and (not args or not all(isinstance(a, str) or _is_number(a)
                                                            for a in args)):
        raise CampaignError(f"{where}: {kind} takes a non-empty list of numbers or strings")
    every = spec.get("every", 1)
    if "every" in spec and (kind != "cycle" or not isinstance(every, int) or
                            isinstance(every, bool) or not 1 <= every <= MAX_FLIGHTS):
        raise CampaignError(f"{where}: every = k (an integer >= 1), for cycle only")
    if kind == "value" and not (isinstance(raw, str) or _is_number(raw)):
        raise CampaignError(f"{where}: value must be a number or a string")
    clip = None
    if "clip" in spec:
        c = spec["clip"]
        if kind != "normal" or not isinstance(c, list) or len(c) != 2 or \
                not all(_is_number(x) for x in c) or not c[0] <= c[1]:
            raise CampaignError(f"{where}: clip = [lo, hi] (lo <= hi), for normal only")
        clip = (float(c[0]), float(c[1]))
    weights = None
    if "weights" in spec:
        w = spec["weights"]
        if kind != "choice" or not isinstance(w, list) or len(w) != len(args) or \
                not all(_is_number(x) and x >= 0 for x in w) or not sum(w) > 0:
            raise CampaignError(f"{where}: weights: one non-negative number per choice, "
                                "not all zero")
        weights = tuple(float(x) for x in w)
    d = Distribution(name, kind, args, clip, weights, every)
    _check_support(d, where)
    return d


def _check_support(d: Distribution, where: str) -> None:
    """Refuse a distribution that can draw a value the flight would refuse."""
    if d.name in SPECS:
        p = SPECS[d.name]
        support = d.support()
        if support is None:
            raise CampaignError(f"{where}: a parameter takes numbers")
        if not (p.min <= support[0] and support[1] <= p.max):
            hint = " (give normal a clip)" if d.kind == "normal" and d.clip is None else ""
            raise CampaignError(f"{where}: can draw outside the parameter's range "
                                f"[{p.min:g}, {p.max:g}] {p.unit}{hint}".rstrip())
        if p.type is ParamType.INT and d.kind in ("uniform", "normal"):
            raise CampaignError(f"{where}: integer parameter: use choice, cycle or value")
        if p.type is ParamType.INT and any(a != int(a) for a in d.args):
            raise CampaignError(f"{where}: integer parameter, got {list(d.args)}")
        return
    kind, allowed, _ = QUANTITIES[d.name]
    if kind == "choice":
        bad = [a for a in d.args if a not in allowed]
        if bad or d.kind in ("uniform", "normal"):
            raise CampaignError(f"{where}: one of {list(allowed)} (choice, cycle or value)")
        return
    support = d.support()
    if support is None or not (allowed[0] <= support[0] and support[1] <= allowed[1]):
        hint = " (give normal a clip)" if d.kind == "normal" and d.clip is None else ""
        raise CampaignError(f"{where}: numbers in [{allowed[0]:g}, {allowed[1]:g}]{hint}")


def _param_value(name: str, value: Any, source: str) -> float:
    p = SPECS.get(name)
    if p is None:
        raise CampaignError(f"{source}: params.{name}: unknown parameter")
    if not _is_number(value):
        raise CampaignError(f"{source}: params.{name}: must be a number")
    try:
        return p.check(float(value))
    except ValueError as e:
        raise CampaignError(f"{source}: params.{e}") from e


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _str(x: Any, key: str) -> str:
    if not isinstance(x, str):
        raise CampaignError(f"{key} must be a string, got {x!r}")
    return x


def _one_of(x: Any, allowed: tuple[str, ...], key: str) -> str:
    if x not in allowed:
        raise CampaignError(f"{key} must be one of {list(allowed)}, got {x!r}")
    return x


def _count(x: Any, key: str) -> int:
    if not isinstance(x, int) or isinstance(x, bool) or not 0 < x <= MAX_FLIGHTS:
        raise CampaignError(f"{key} must be an integer in [1, {MAX_FLIGHTS}], got {x!r}")
    return x


def _seed(x: Any) -> int:
    if not isinstance(x, int) or isinstance(x, bool) or not 0 <= x < 2**31 - 1 - MAX_FLIGHTS:
        raise CampaignError(f"first_seed must be an integer in [0, {2**31 - 1 - MAX_FLIGHTS})")
    return x
