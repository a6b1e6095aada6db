"""The ``disturbances`` section of a problem file (eq. 17, Fig. 4): the road, a payload put
down, a moving payload, and their checks against the robot.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..robot import check_platform, with_payload
from ..schema import (
    ABSENT,
    EMPTY,
    Build,
    Choice,
    Ctx,
    Custom,
    Number,
    Numbers,
    Pair,
    Record,
    Variant,
    expected,
)
from ..specs import (
    ISO8608_GD0,
    BumpsSpec,
    Disturbances,
    Iso8608Spec,
    MovingPayloadSpec,
    PayloadSpec,
    RoadSpec,
    TableSpec,
)

ROAD_MIN_STEP = 1e-4
"""The finest table spacing of a generated road [m] (a bump's width / 10, an ISO 8608 road's
step): the simulator's road windows then cover at least 2.5 cm around the robot in a step."""
ROAD_MAX_BUMPS = 1e7
"""Most bumps over a bumps road's length (drawn as the robot reaches them, 16 bytes each)."""
ROAD_MAX_HARMONICS = 1e6
"""Most harmonics of an ISO 8608 road, (1/wavelength.min - 1/wavelength.max) x length: its
spectrum and the transform that samples it hold a few times as many complex numbers."""


SUSPENSION = Record({
    "stiffness": Number("positive", "c of eq. 17 [N/m]", doc="vertical stiffness under the body (not the motor constant)"),
    "damping": Number("nonnegative", "alpha of eq. 17 [N s/m]", doc="vertical damping"),
}, doc="the body's suspension on the road (eq. 17)")
_LENGTH = Number("positive", "[m]", 100.0, doc="length of road generated; flat beyond it")


def _road(profile: Callable[[dict[str, Any], Ctx], Any]) -> Build:
    def build(v: dict[str, Any], ctx: Ctx) -> RoadSpec:
        susp = v["suspension"]
        return RoadSpec(susp["stiffness"], susp["damping"], profile(v, ctx))
    return build


def _bumps(v: dict[str, Any], ctx: Ctx) -> BumpsSpec:
    amp, spc, width, length = v["amplitude"], v["spacing"], v["width"], v["length"]
    if width / 10.0 < ROAD_MIN_STEP:
        raise ctx.expected("width", f"a bump width of at least {10 * ROAD_MIN_STEP:g} m (the road is sampled at width / 10)")
    if abs(amp["mean"]) + 3 * amp["std"] > 1.0:
        raise ctx.expected("amplitude", "bump heights below 1 m")
    if length / max(spc["mean"], width) > ROAD_MAX_BUMPS:
        raise ctx.expected("spacing", f"at most {ROAD_MAX_BUMPS:g} bumps over the length "
                           f"(length / spacing.mean = {length / max(spc['mean'], width):.3g})")
    return BumpsSpec(amp["mean"], amp["std"], spc["mean"], spc["std"], width, length, v["start"])


def _table(v: dict[str, Any], ctx: Ctx) -> TableSpec:
    ss, hh = v["s"], v["h"]
    if len(ss) != len(hh):
        raise ctx.expected("h", f"as many heights as distances ({len(ss)})", len(hh))
    for k in range(1, len(ss)):
        if not ss[k] > ss[k - 1]:
            raise expected(ctx.src, f"{ctx.at('s')}[{k}]", f"a distance greater than {ss[k - 1]:g}", ss[k])
    return TableSpec(ss, hh)


def _iso8608(v: dict[str, Any], ctx: Ctx) -> Iso8608Spec:
    wl, step, length = v["wavelength"], v["step"], v["length"]
    if not wl["min"] < wl["max"]:
        raise expected(ctx.src, ctx.at("wavelength.max"), f"a wavelength above min = {wl['min']:g}", wl["max"])
    if step > wl["min"] / 2:
        raise ctx.expected("step", f"a step at most half the shortest wavelength ({wl['min'] / 2:g} m)", step)
    if step < ROAD_MIN_STEP:
        raise ctx.expected("step", f"a step of at least {ROAD_MIN_STEP:g} m", step)
    harmonics = (1.0 / wl["min"] - 1.0 / wl["max"]) * length
    if harmonics > ROAD_MAX_HARMONICS:
        raise ctx.expected("length", f"at most {ROAD_MAX_HARMONICS:g} harmonics, (1/wavelength.min - "
                           f"1/wavelength.max) x length (here {harmonics:.3g})", length)
    return Iso8608Spec(v["class"], wl["min"], wl["max"], length, step)


def _road_class(value: Any, src: str, path: str) -> str:
    if not isinstance(value, str) or value.upper() not in ISO8608_GD0:
        raise expected(src, path, "an ISO 8608 road class A ... H", value)
    return value.upper()


_MEAN_STD = {"std": Number("nonnegative", "[m]", 0.0, doc="standard deviation")}

ROAD = Variant("kind", {
    "bumps": Record({
        "kind": Choice(("bumps",)),
        "suspension": SUSPENSION,
        "length": _LENGTH,
        "amplitude": Record({"mean": Number("any", "[m]", doc="mean height"), **_MEAN_STD},
                            doc="height of each bump [m], normal distribution"),
        "spacing": Record({"mean": Number("positive", "[m]", doc="mean distance"), **_MEAN_STD},
                          doc="distance from one bump's start to the next [m] (at least one width)"),
        "width": Number("positive", "[m]", doc="length of one raised-cosine bump"),
        "start": Number("nonnegative", "[m]", ABSENT, doc="start of the first bump (default: one mean spacing)"),
    }, build=_road(_bumps), doc="raised-cosine bumps of random height and spacing"),
    "table": Record({
        "kind": Choice(("table",)),
        "suspension": SUSPENSION,
        "s": Numbers("distance travelled [m]", doc="distance travelled [m], increasing"),
        "h": Numbers("road height [m]", doc="road height [m] at each s, linear in between"),
    }, build=_road(_table), doc="a road given as a table"),
    "iso8608": Record({
        "kind": Choice(("iso8608",)),
        "suspension": SUSPENSION,
        "length": _LENGTH,
        "class": Custom(parse_fn=_road_class, schema={"type": "string", "pattern": "^[A-Ha-h]$"},
                        doc="ISO 8608 road class A ... H: displacement PSD Gd(n0) = 16e-6 m^3 (A) ... 262144e-6 m^3 (H)"),
        "wavelength": Record({"min": Number("positive", "[m]", 0.35), "max": Number("positive", "[m]", 90.0)},
                             default=EMPTY, doc="the band of the profile [m]"),
        "step": Number("positive", "[m]", 0.05, doc="spacing of the profile's samples"),
    }, build=_road(_iso8608), doc="a random profile of an ISO 8608 road class"),
}, what="one of bumps, table, iso8608", missing_note=" (bumps, table or iso8608)", default=ABSENT,
   doc="a rough road under the body (eq. 17)")

PAYLOAD = Record({
    "mass": Number("positive", "payload mass [kg]"),
    "time": Number("nonnegative", "landing time [s]"),
    "position": Pair(doc="where it lands, [x1, y1] in the platform frame from A [m]"),
    "mode": Choice(("continuous", "drop"), default="continuous", what="continuous or drop",
                   doc="continuous: velocities continuous (Fig. 4b); drop: a plastic impact"),
    "yaw_inertia": Number("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}, build=lambda v, ctx: PayloadSpec(v["mass"], v["time"], v["position"], v["mode"], v["yaw_inertia"]),
   default=ABSENT, doc="a payload that lands on the platform at a given time (Fig. 4b)")

MOVING_PAYLOAD = Record({
    "mass": Number("positive", "moving payload mass [kg]"),
    "from": Pair(doc="r0: one end of its path, platform frame from A [m]"),
    "to": Pair(doc="r1: the other end [m]"),
    "period": Number("positive", "period of the path [s]"),
    "yaw_inertia": Number("nonnegative", "payload yaw inertia [kg m^2]", default=0.0),
}, build=lambda v, ctx: MovingPayloadSpec(v["mass"], v["from"], v["to"], v["period"], v["yaw_inertia"]),
   default=ABSENT, doc="a payload moving on the platform along r(t) = r0 + (r1 - r0)(1 - cos(2 pi t / T))/2")

DISTURBANCES = Record({
    "road": ROAD,
    "payload": PAYLOAD,
    "moving_payload": MOVING_PAYLOAD,
}, build=lambda v, ctx: Disturbances(road=v["road"], payload=v["payload"], moving_payload=v["moving_payload"]),
   default=ABSENT, doc="random and abrupt disturbing forces")


def check_disturbances(parsed: dict[str, Any], src: str) -> None:
    dist = parsed.get("disturbances")
    if dist is None:
        return
    mp = dist.moving_payload
    if mp is not None:
        plat, l = parsed["robot"].platform, parsed["robot"].wheels.half_track
        for key, (px, py) in (("from", mp.start_at), ("to", mp.end_at)):
            if not (0.0 <= px < plat.wheelbase and abs(py) < l):
                raise expected(src, f"disturbances.moving_payload.{key}",
                               "a point over the platform, 0 <= x1 < wheelbase and |y1| < half_track", [px, py])
    if dist.payload is None:
        return
    loaded = with_payload(parsed["robot"], dist.payload)
    why = check_platform(loaded.platform, loaded.wheels.half_track)
    if why:
        raise expected(src, "disturbances.payload.position", f"a position where the robot stands ({why})",
                       list(dist.payload.position))
