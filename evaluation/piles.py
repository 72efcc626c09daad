"""Random piles in the scenario schema, for sweeps over many cases (scripts/make_piles.py).

Pile k of seed S is drawn from its own generator (numpy default_rng([S, k])), so the same seed
gives the same files and pile k does not depend on how many are made. Per pile:

  - a bag count uniform in the asked range; sizes, masses and rest bends (bend_deg, so that the
    target's shape estimate has in-plane bending to recover) uniform in PileSpec's ranges, every
    bag no wider than the configured gripper can take;
  - the target in the middle of the pile area, first, on the table; its color its own, the
    others' drawn from a palette with repeats, so same-colored bags lie side by side and on one
    another;
  - a cover level c uniform in [0, 1]: floor(c * (max_over + 1)) of the other bags, drawn at
    random, are dropped over the target (their centres near its centre), the rest over a
    cluster around the pile area's middle but clear of the target's footprint (they may still
    slide onto it as the heap settles), so that piles range from a free target to a fully
    hidden one;
  - each bag spawned above every bag already under its footprint (no two spawn inside each
    other), with a random yaw; the simulator lets them fall and settle into a heap.

How much of the target each pile hides is measured after settling, from the camera's label
image (the target's visible pixels over its silhouette alone), and reported as a distribution.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from pile_retrieval.models.world import PILE_R, PILE_X, PILE_Y, in_pile_area
from pile_retrieval.systems import checks
from pile_retrieval.systems.geometry2d import convex_polygons_overlap, rectangle_corners

# Names and colors of the palette; the target is red, which no other bag is.
TARGET_COLOR = ("red", [0.80, 0.10, 0.10])
PALETTE = [
    ("orange", [0.95, 0.50, 0.05]),
    ("yellow", [0.90, 0.80, 0.10]),
    ("green", [0.10, 0.65, 0.20]),
    ("blue", [0.10, 0.25, 0.80]),
    ("purple", [0.55, 0.20, 0.70]),
]


@dataclass
class PileSpec:
    # Bag counts per pile, inclusive.
    bags: tuple = (6, 12)
    # Ranges of a bag's length, width and thickness (m); widths are also capped by the gripper.
    length: tuple = (0.11, 0.17)
    width: tuple = (0.065, 0.09)
    thickness: tuple = (0.03, 0.045)
    # Mass per litre of bag (kg / 1e-3 m^3): bean bags are about half as dense as water.
    density: float = 0.45
    # Largest in-plane rest bend per hinge, degrees (the sign is drawn).
    bend_deg: float = 20.0
    # Where the target's centre is drawn: the middle of the pile area, +- these (m).
    target_spread: tuple = (0.08, 0.10)
    # A bag dropped over the target lands within this of its centre (m); the others are drawn
    # from a normal of this spread (m) around the pile area's middle, clipped to the area.
    over_target: float = 0.045
    cluster_std: float = 0.08
    # Most bags dropped over the target (at cover level 1).
    max_over: int = 5
    # Gap between a spawned bag and the highest bag under it (m).
    spawn_gap: float = 0.005
    # Widest graspable bag (m): the gripper's opening less the grasp clearance on both sides.
    max_width: float = 0.09
    palette: list = field(default_factory=lambda: list(PALETTE))


def check_spec(spec: PileSpec, camera) -> None:
    """Raises systems.checks.ConfigError naming the PileSpec field ("bags", "length", "width",
    "thickness", "bend_deg"; "sizes" for the three sides together) whose range would draw piles
    a scenario file may not hold: a bend past a hinge's travel, sides and mass outside the
    scenario loader's limits (diagrams/scenario_checks), or more bags than fit, laid flat side
    by side at their smallest, in the pile area up to the height the camera (looking down) still
    sees."""
    from pile_retrieval.diagrams.scenario_checks import (
        MAX_BAG_MASS,
        MAX_BAG_SIZE,
        MAX_BEND_DEG,
        MIN_BAG_SIZE,
    )
    from pile_retrieval.diagrams.scenario_geometry import PILE_GRID_STEP, pile_grid
    from pile_retrieval.models.world import MAX_BAGS

    for dim in ("length", "width", "thickness"):
        lo, hi = getattr(spec, dim)
        checks.require(
            all(math.isfinite(v) for v in (lo, hi)) and MIN_BAG_SIZE <= lo <= hi <= MAX_BAG_SIZE,
            dim,
            f"{lo}-{hi}",
            f"a range LO-HI within {MIN_BAG_SIZE} .. {MAX_BAG_SIZE} m (a scenario's bag sides)",
        )
    L, W, T = spec.length[1], min(spec.width[1], spec.max_width, spec.length[1]), spec.thickness[1]
    heaviest = spec.density * L * W * T * 1e3
    checks.require(
        heaviest <= MAX_BAG_MASS,
        "sizes",
        f"{L} x {W} x {T} m, the largest bag, of {heaviest:.3g} kg",
        f"sizes whose largest bag weighs at most {MAX_BAG_MASS:g} kg (a scenario's bag mass) at "
        f"{spec.density} kg per litre",
    )
    checks.require(
        math.isfinite(spec.bend_deg) and 0.0 <= spec.bend_deg <= MAX_BEND_DEG,
        "bend_deg",
        f"{spec.bend_deg}",
        f"0 .. {MAX_BEND_DEG:g} degrees (a scenario bag's bend_deg)",
    )
    most = min(MAX_BAGS, max_bags(spec, camera))
    checks.require(
        spec.bags[1] <= most,
        "bags",
        f"{spec.bags[0]}-{spec.bags[1]}",
        f"at most {most} bags: as many as fit flat at their smallest, side by side in the pile "
        f"area ({len(pile_grid()) * PILE_GRID_STEP**2:.3f} m^2) and stacked up to "
        f"{camera_ceiling(camera):.2f} m, the nearest the camera sees",
    )


def camera_ceiling(camera) -> float:
    """The highest z (m) a camera looking down (scenario.CameraConfig) sees: its height less the
    near end of its depth range."""
    return float(camera.position[2] - camera.depth_range[0])


def max_bags(spec: PileSpec, camera) -> int:
    """How many bags of spec's smallest size fit flat, side by side, in the pile area, in layers
    up to camera_ceiling."""
    from pile_retrieval.diagrams.scenario_geometry import PILE_GRID_STEP, pile_grid

    L, W, T = spec.length[0], min(spec.width[0], spec.max_width, spec.length[0]), spec.thickness[0]
    per_layer = math.floor(len(pile_grid()) * PILE_GRID_STEP**2 / (L * W))
    return per_layer * math.floor(camera_ceiling(camera) / T)


def check_drawn(raw: dict, camera, index: int = 0) -> None:
    """Raises ConfigError ("bags") if drawn pile `index` (make_pile's mapping) spawns a bag
    reaching above camera_ceiling."""
    from pile_retrieval.diagrams import scenario_geometry as geom

    bags = raw["bags"]
    c, R, h = geom.box_frames(
        [b["size"] for b in bags], [b["xyz"] for b in bags], [b["rpy_deg"] for b in bags]
    )
    top = c[:, 2] + np.einsum("nj,nj->n", np.abs(R[:, 2, :]), h)
    ceiling = camera_ceiling(camera)
    checks.require(
        float(top.max()) <= ceiling,
        "bags",
        f"{len(bags)} in pile {index}, stacked to z = {top.max():.2f} m",
        f"piles no higher than {ceiling:.2f} m, the nearest the camera sees: fewer bags",
    )


def _spawn_z(placed: list, quad: np.ndarray, thickness: float, gap: float) -> float:
    """Centre height of a bag spawned over `quad`: above the top of every placed bag under it."""
    floor = 0.0
    for other_quad, top in placed:
        if convex_polygons_overlap(quad, other_quad):
            floor = max(floor, top)
    return floor + gap + thickness / 2


def draw_size(rng, spec: PileSpec) -> tuple:
    """(length, width, thickness) of a bag, m, uniform in spec's ranges; the width at most the
    widest graspable bag and the length."""
    L = rng.uniform(*spec.length)
    W = min(rng.uniform(*spec.width), spec.max_width, L)
    T = rng.uniform(*spec.thickness)
    return L, W, T


def bag_entry(spec: PileSpec, name: str, color, size, xyz, rpy_deg, bend: float) -> dict:
    """The scenario mapping of one bag: size, mass (spec.density), spawn pose and rest bend,
    rounded as the pile files hold them."""
    L, W, T = size
    return {
        "name": name,
        "color": list(color),
        "size": [round(L, 4), round(W, 4), round(T, 4)],
        "mass": round(spec.density * L * W * T * 1e3, 4),
        "xyz": [round(float(v), 4) for v in xyz],
        "rpy_deg": [round(float(a), 2) for a in rpy_deg],
        "bend_deg": round(bend, 2),
    }


def _bag(rng, spec: PileSpec, name: str, color, where, placed: list) -> dict:
    """A bag of random size, yaw and bend whose centre where(quad_of) draws."""
    L, W, T = draw_size(rng, spec)
    yaw = rng.uniform(-math.pi, math.pi)
    x, y = where(lambda x_, y_: rectangle_corners(x_, y_, L, W, yaw))
    quad = rectangle_corners(x, y, L, W, yaw)
    z = _spawn_z(placed, quad, T, spec.spawn_gap)
    placed.append((quad, z + T / 2))
    bend = float(rng.uniform(-spec.bend_deg, spec.bend_deg))
    rpy = (0.0, 0.0, math.degrees(yaw))
    return bag_entry(spec, name, color, (L, W, T), (x, y, z), rpy, bend)


def clip_xy(x, y):
    """(x, y) pulled into the pile area: clipped to its bounding box, then moved towards the
    middle of its band until inside."""
    x, y = float(np.clip(x, PILE_X[0], PILE_X[1])), float(np.clip(y, PILE_Y[0], PILE_Y[1]))
    mx, my = 0.5 * (PILE_R[0] + PILE_R[1]), 0.0
    for _ in range(20):
        if in_pile_area((x, y)):
            break
        x, y = mx + 0.9 * (x - mx), my + 0.9 * (y - my)
    return x, y


def make_pile(seed: int, index: int, spec: PileSpec = PileSpec()) -> dict:
    """The raw scenario mapping of pile `index` of `seed` (see the module docstring)."""
    rng = np.random.default_rng([seed, index])
    n = int(rng.integers(spec.bags[0], spec.bags[1] + 1))
    cover = float(rng.uniform(0.0, 1.0))
    cx, cy = 0.5 * (PILE_R[0] + PILE_R[1]), 0.0  # the middle of the pile area's band
    tx = cx + rng.uniform(-spec.target_spread[0], spec.target_spread[0])
    ty = cy + rng.uniform(-spec.target_spread[1], spec.target_spread[1])
    placed = []
    bags = [_bag(rng, spec, TARGET_COLOR[0], TARGET_COLOR[1], lambda quad_of: (tx, ty), placed)]
    target_quad = placed[0][0]

    def over_target(quad_of):
        r, a = spec.over_target * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
        return clip_xy(tx + r * math.cos(a), ty + r * math.sin(a))

    def beside_target(quad_of):
        for _ in range(50):  # clear of the target if it can be; else the last draw
            x, y = clip_xy(*rng.normal([cx, cy], spec.cluster_std))
            if not convex_polygons_overlap(quad_of(x, y), target_quad):
                break
        return x, y

    n_over = min(n - 1, int(cover * (spec.max_over + 1)))
    over = set(rng.choice(n - 1, size=n_over, replace=False).tolist())
    counts = {}
    for k in range(n - 1):
        name, color = spec.palette[int(rng.integers(len(spec.palette)))]
        counts[name] = counts.get(name, 0) + 1
        where = over_target if k in over else beside_target
        bags.append(_bag(rng, spec, f"{name}_{counts[name]}", color, where, placed))
    return {
        "name": f"pile_{seed}_{index:03d}",
        "bag_model": "lumped",
        "seed": int(index),
        "target": TARGET_COLOR[0],
        "bags": bags,
        "_about": {
            "seed": seed,
            "index": index,
            "bags": n,
            "cover_level": round(cover, 3),
            "bags_over_target": n_over,
        },
    }


def hidden_fraction(scenario, settle_time=None) -> float:
    """The fraction of the target the camera does not see once the pile has settled: 1 - its
    visible pixels over the pixels of its silhouette alone."""
    from pile_retrieval.evaluation.perception import render_frame

    frame = render_frame(scenario, settle_time)
    full = frame.full_px.get(scenario.target, 0)
    visible = int(frame.masks[scenario.target].sum())
    return 1.0 - min(visible / full, 1.0) if full else 1.0


def histogram(values, edges=(0.0, 0.2, 0.4, 0.6, 0.8, 0.95, 1.0001)) -> list:
    """[(lo, hi, count)] of values in the bins [lo, hi)."""
    v = np.asarray(values, float)
    return [(lo, hi, int(((v >= lo) & (v < hi)).sum())) for lo, hi in zip(edges[:-1], edges[1:])]
