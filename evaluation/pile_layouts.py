"""Packed piles in the scenario schema (make_piles --layout): bags laid flush in rows, shingled
lines, jammed clusters and heaps pushed against a wall or into a corner, for sweeps over piles
in which bags touch.

Pile k of seed S draws from numpy default_rng([S, k]); "mixed" first draws which of the four
kinds it is. Per pile: the bag count and sizes as random piles draw them (evaluation/piles.py),
no rest bend (a bent bag spawns bent and would reach into a flush neighbour), the target any one
of the bags, the others' colors drawn from the palette, then the kind's spawn poses. Each bag is
laid against what lies there with a gap uniform in [0, LayoutSpec.touch_gap]: its box moves
along a direction until it comes that near the boxes laid before it (their separating-axis
overlap, diagrams/scenario_geometry.box_penetration, as the distance), the walls, or (moving
down) the table top. A bag that would lie with its centre outside the pile area is dropped onto
the pile instead. The simulator settles the pile as it does random piles.

  rows      bags side by side, long sides touching, in rows across the layout's y; two rows a
            layer, end to end; further rows dropped onto the layer below, half a bag aside;
  shingled  lines of the same kind, each bag but a line's first tilted about its length and
            laid over part of the bag before it, like roof tiles;
  packed    a jammed cluster: each bag slid along the table from a drawn direction towards the
            cluster's centre until it touches a bag laid before it;
  corner    a wall at a side or the far edge of the pile area, or two making a corner there
            (the scenario's `walls`), and each bag slid along the table into the wall or the
            corner until it touches a wall or a bag.

Frames: W is the world, origin at the iiwa base, x forward, z up, the table top is z = 0; the
layout frame L of rows and lines: origin at the layout's centre on the table, turned by its yaw.
"""

import math
from dataclasses import dataclass

import numpy as np

from pile_retrieval.diagrams import scenario_geometry as geom
from pile_retrieval.evaluation.piles import (
    TARGET_COLOR,
    PileSpec,
    bag_entry,
    clip_xy,
    draw_size,
)
from pile_retrieval.models.world import PILE_HALF_WIDTH, PILE_R, WALL_COLOR, in_pile_area
from pile_retrieval.systems import checks

PACKED_KINDS = ("rows", "shingled", "packed", "corner")
# The --layout values: random piles (evaluation/piles.py), each packed kind, or one drawn a pile.
LAYOUTS = ("random", *PACKED_KINDS, "mixed")
# The middle of the pile area's band (W, m).
MIDDLE = (0.5 * (PILE_R[0] + PILE_R[1]), 0.0)
# A moving box advances this far a step (m; less than any bag's or wall's thinnest side, so it
# cannot step through one), then the contact is found by this many bisections.
STEP = 0.01
BISECTIONS = 14
# Two boxes touch when they come this near (m, by the separating axes).
TOUCH = 1e-6
# A bag dropped onto the pile rests where it lands lowest of this many drawn points.
DROP_TRIES = 6


@dataclass
class LayoutSpec:
    # Gap between a bag and what it is laid against (bags, walls, the table), m: uniform in
    # [0, touch_gap] per bag.
    touch_gap: float = 0.002
    # Rows and shingled lines: the longest a row or line runs across the layout's y (m), drawn
    # per pile in this range.
    row_span: tuple = (0.30, 0.46)
    # Rows, lines and clusters: the layout's yaw, uniform in +- this (degrees), and its centre,
    # the pile area's middle +- this in x and y (m).
    layout_yaw_deg: float = 10.0
    layout_shift: float = 0.03
    # Shingled: a tile's tilt about its length, degrees, drawn per pile in this range; steeper
    # than asin(thickness / width) a tile reaches over a flat one before it.
    shingle_tilt_deg: tuple = (35.0, 50.0)
    # Packed and corner: a bag's yaw is the layout's, or 90 degrees more, +- this (degrees).
    yaw_jitter_deg: float = 10.0
    # Packed and corner: a bag starts this far (m) from where it is pushed to; corner bags start
    # up to corner_spread (m) aside of the push's line.
    slide_from: float = 0.7
    corner_spread: float = 0.2
    # Corner walls: thickness and height, m.
    wall_thickness: float = 0.02
    wall_height: float = 0.08
    # A bag dropped onto the pile lands near the laid bags' mean centre: a normal of this
    # spread (m) around it.
    drop_spread: float = 0.03


def check_layout_spec(cfg: LayoutSpec) -> None:
    """Raises ConfigError naming the first field a layout cannot use."""
    checks.in_range(cfg, "touch_gap", 0.0, geom.SPAWN_OVERLAP_TOLERANCE)
    checks.at_least(cfg, ["layout_yaw_deg", "layout_shift", "yaw_jitter_deg"], 0.0)
    checks.at_least(cfg, ["slide_from", "wall_thickness", "wall_height"], 0.0, strict=True)
    checks.at_least(cfg, ["corner_spread", "drop_spread"], 0.0)
    for name, low, high in (
        ("row_span", 0.0, 2.0),
        ("shingle_tilt_deg", 0.0, 80.0),
    ):
        lo, hi = getattr(cfg, name)
        ok = low < lo <= hi <= high if name == "row_span" else low <= lo <= hi <= high
        checks.require(ok, name, getattr(cfg, name), f"a range LO-HI within [{low}, {high}]")


class LaidBoxes:
    """The boxes laid so far (centres, R_WB, half sizes in W) a moving box must keep clear of:
    the first n_fixed the walls, then the bags."""

    def __init__(self, walls=()):
        self.c, self.R, self.h = [], [], []
        for w in walls:
            self.add(*_box(w["size"], w["xyz"], w["rpy_deg"]))
        self.n_fixed = len(self.c)

    def add(self, c, R, h) -> None:
        self.c.append(c)
        self.R.append(R)
        self.h.append(h)

    def overlap(self, c, R, h, table: bool = False) -> float:
        """The deepest overlap of the box (c, R, h) with a laid box, m (< 0: apart, as far as
        the separating axes tell), or, with table, into the table top."""
        deepest = -float(geom.lowest_z(c[None], R[None], h[None])[0]) if table else -math.inf
        if self.c:
            i, _, d = geom.box_penetration(
                np.array([c, *self.c]), np.array([R, *self.R]), np.array([h, *self.h])
            )
            deepest = max(deepest, float(d[i == 0].max()))
        return deepest


def advance(laid: LaidBoxes, box, direction, gap: float, reach: float, table=False) -> tuple:
    """(centre, hit): the box (c, R, h) moved from c along the unit `direction` until it touches
    a laid box (or, with table, the table top), then backed off by `gap`; at most `reach` (m;
    hit False there). (None, False) where it starts touching one already."""
    c, R, h = box
    d = np.asarray(direction, float)

    def touches(t: float) -> bool:
        return laid.overlap(c + t * d, R, h, table) > -TOUCH

    if touches(0.0):
        return None, False
    lo = 0.0
    while lo < reach:
        hi = min(lo + STEP, reach)
        if touches(hi):
            for _ in range(BISECTIONS):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if touches(mid) else (mid, hi)
            return c + max(lo - gap, 0.0) * d, True
        lo = hi
    return c + reach * d, False


def _box(size, xyz, rpy_deg) -> tuple:
    c, R, h = geom.box_frames([size], [xyz], [rpy_deg])
    return c[0], R[0], h[0]


def rest(laid: LaidBoxes, size, xy, rpy_deg, gap: float) -> tuple:
    """The box (c, R, h) of the bag (size, rpy_deg) let down over `xy` onto the laid boxes or
    the table top, `gap` above them."""
    top = max([c[2] + np.linalg.norm(h) for c, h in zip(laid.c, laid.h)], default=0.0)
    start = [xy[0], xy[1], top + max(size) + 0.01]
    c, R, h = _box(size, start, rpy_deg)
    centre, _ = advance(laid, (c, R, h), (0.0, 0.0, -1.0), gap, start[2] + 1.0, table=True)
    return centre, R, h


def drop(laid: LaidBoxes, size, xy, rpy_deg, gap: float) -> np.ndarray:
    """The centre of the bag let down over `xy` (rest); the box is added to `laid`."""
    box = rest(laid, size, xy, rpy_deg, gap)
    laid.add(*box)
    return box[0]


def _drop_on_pile(rng, cfg: LayoutSpec, laid: LaidBoxes, size, rpy_deg, gap) -> np.ndarray:
    """The bag let down where it rests lowest of DROP_TRIES points drawn around the laid bags'
    mean centre (their spread, at least drop_spread), pulled into the pile area; the box is
    added to `laid`."""
    bags = np.array([c[:2] for c in laid.c[laid.n_fixed :]]).reshape(-1, 2)
    mid = bags.mean(axis=0) if len(bags) else np.array(MIDDLE)
    spread = np.maximum(bags.std(axis=0) if len(bags) else 0.0, cfg.drop_spread)
    boxes = [
        rest(laid, size, clip_xy(*rng.normal(mid, spread)), rpy_deg, gap) for _ in range(DROP_TRIES)
    ]
    lowest = min(boxes, key=lambda box: box[0][2])
    laid.add(*lowest)
    return lowest[0]


def slide(rng, cfg: LayoutSpec, laid: LaidBoxes, size, start_xy, direction, yaw_deg) -> tuple:
    """(xyz, rpy_deg) of a bag slid along the table from start_xy in the unit xy `direction`
    until it touches a laid box (at most 1.1 slide_from); one that would not, or would lie
    outside the pile area, is dropped onto the pile. The box is added to `laid`."""
    gap = rng.uniform(0.0, cfg.touch_gap)
    rpy = (0.0, 0.0, yaw_deg)
    box = _box(size, (start_xy[0], start_xy[1], size[2] / 2 + gap), rpy)
    d = (direction[0], direction[1], 0.0)
    centre, hit = advance(laid, box, d, gap, 1.1 * cfg.slide_from)
    if centre is not None and (hit or len(laid.c) == laid.n_fixed) and in_pile_area(centre):
        laid.add(centre, box[1], box[2])
        return centre, rpy
    return _drop_on_pile(rng, cfg, laid, size, rpy, gap), rpy


def _jittered_yaw(rng, cfg: LayoutSpec, yaw0: float) -> float:
    """yaw0 or yaw0 + 90 degrees, +- yaw_jitter_deg."""
    return yaw0 + 90.0 * int(rng.integers(2)) + rng.uniform(-cfg.yaw_jitter_deg, cfg.yaw_jitter_deg)


def _layout_frame(rng, cfg: LayoutSpec) -> tuple:
    """(centre xy (2,), yaw in degrees) of a layout: the pile area's middle, shifted and turned
    by drawn amounts."""
    shift = rng.uniform(-cfg.layout_shift, cfg.layout_shift, size=2)
    return np.add(MIDDLE, shift), rng.uniform(-cfg.layout_yaw_deg, cfg.layout_yaw_deg)


def group_lines(widths, steps, span: float) -> list:
    """[[(bag, v), ...] per line]: bags in order along a line, each `steps[k]` (m) past the one
    before it (steps[0] unused), a new line where one would run longer than `span` (m) from its
    first bag's edge to its last's; v, each bag's centre along its line, centred on 0."""
    lines, line = [], []
    for k, w in enumerate(widths):
        v = line[-1][1] + steps[k] if line else 0.0
        if line and v + w / 2 - (line[0][1] - widths[line[0][0]] / 2) > span:
            lines.append(line)
            line, v = [], 0.0
        line.append((k, v))
    lines.append(line)
    out = []
    for line in lines:
        (a, va), (b, vb) = line[0], line[-1]
        mid = 0.5 * ((va - widths[a] / 2) + (vb + widths[b] / 2))
        out.append([(k, v - mid) for k, v in line])
    return out


def _lay_lines(rng, cfg: LayoutSpec, sizes, steps, place) -> list:
    """(xyz, rpy_deg) per bag of lines (group_lines) laid two a layer end to end along the
    layout's x, each bag laid by place(laid, k, xy, yaw, gap, layer, first) -> (xyz, rpy_deg)
    (first: the first bag of its line; yaw in degrees, the layout's); odd layers half a mean
    bag width aside."""
    centre, yaw = _layout_frame(rng, cfg)
    span = rng.uniform(*cfg.row_span)
    lines = group_lines([s[1] for s in sizes], steps, span)
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    brick = 0.5 * float(np.mean([z[1] for z in sizes]))
    laid, poses = LaidBoxes(), [None] * len(sizes)
    for m, line in enumerate(lines):
        layer, end = divmod(m, 2)
        pair = m + 1 < len(lines) or end == 1  # this layer holds two lines
        for k, v in line:
            gap = rng.uniform(0.0, cfg.touch_gap)
            u = (2 * end - 1) * (sizes[k][0] + gap) / 2 if pair else 0.0
            v += brick * (layer % 2)
            xy = centre + [c * u - s * v, s * u + c * v]
            poses[k] = place(laid, k, xy, yaw, gap, layer, k == line[0][0])
    return poses


def rows_layout(rng, cfg: LayoutSpec, sizes) -> tuple:
    """(poses, walls) of bags side by side in rows (module docstring)."""
    gaps = rng.uniform(0.0, cfg.touch_gap, size=len(sizes))
    widths = [s[1] for s in sizes]
    steps = [0.0] + [widths[k - 1] / 2 + gaps[k] + widths[k] / 2 for k in range(1, len(sizes))]

    def place(laid, k, xy, yaw, gap, layer, first):
        rpy = (0.0, 0.0, yaw)
        return drop(laid, sizes[k], xy, rpy, gap), rpy

    return _lay_lines(rng, cfg, sizes, steps, place), []


def lean(laid: LaidBoxes, size, xy, yaw_deg: float, tilt_deg: float, gap: float):
    """(xyz, rpy_deg) of a tile tilted about its length by tilt_deg (roll < 0: its -y edge
    raised), its lowest edge `gap` above the table, slid from a width past `xy` along its -y
    until it leans on a laid box, `gap` from it; None where it would not touch one, or would lie
    outside the pile area. The box is added to `laid`."""
    rpy = (-tilt_deg, 0.0, yaw_deg)
    c, R, h = _box(size, (xy[0], xy[1], 0.0), rpy)
    back = R[:, 1] * [1.0, 1.0, 0.0]
    back = back / np.linalg.norm(back)  # the tile's +y along the table
    c = c + size[1] * back + [0.0, 0.0, gap - geom.lowest_z(c[None], R[None], h[None])[0]]
    centre, hit = advance(laid, (c, R, h), -back, gap, 3 * size[1])
    if centre is None or not hit or not in_pile_area(centre):
        return None
    laid.add(centre, R, h)
    return centre, rpy


def shingled_layout(rng, cfg: LayoutSpec, sizes) -> tuple:
    """(poses, walls) of bags in shingled lines (module docstring): on the table, each tile but
    a line's first leans over the one before it (lean); a line's first, the tiles of the layers
    above and a tile that does not lean are dropped flat."""
    tilt = rng.uniform(*cfg.shingle_tilt_deg)
    sin = math.sin(math.radians(tilt))
    steps = [0.0] + [sizes[k - 1][2] / sin for k in range(1, len(sizes))]  # as they lean

    def place(laid, k, xy, yaw, gap, layer, first):
        leant = None if first or layer else lean(laid, sizes[k], xy, yaw, tilt, gap)
        if leant is not None:
            return leant
        rpy = (0.0, 0.0, yaw)
        return drop(laid, sizes[k], xy, rpy, gap), rpy

    return _lay_lines(rng, cfg, sizes, steps, place), []


def packed_layout(rng, cfg: LayoutSpec, sizes) -> tuple:
    """(poses, walls) of a jammed cluster (module docstring)."""
    centre, yaw0 = _layout_frame(rng, cfg)
    laid, poses = LaidBoxes(), []
    for size in sizes:
        a = rng.uniform(-math.pi, math.pi)
        d = np.array([-math.cos(a), -math.sin(a)])
        start = centre - cfg.slide_from * d
        poses.append(slide(rng, cfg, laid, size, start, d, _jittered_yaw(rng, cfg, yaw0)))
    return poses, []


def corner_walls(rng, cfg: LayoutSpec) -> tuple:
    """(walls, the point the heap is pushed to (2,), the push's unit direction (2,), the bags'
    yaw in degrees): a wall at a side of the pile area, at its far edge, or both (a corner)."""
    t, hgt = cfg.wall_thickness, cfg.wall_height
    side = float(rng.choice([-1.0, 1.0]))
    kind = int(rng.integers(3))  # 0 a side wall, 1 the far wall, 2 the corner of both
    far_x = PILE_R[1] + t / 2 + 0.001
    side_y = side * (PILE_HALF_WIDTH + t / 2 + 0.001)
    near_x = MIDDLE[0] - 0.2
    side_wall = {"size": [PILE_R[1] - near_x, t, hgt], "xyz": [0.5 * (near_x + PILE_R[1]), side_y]}
    far_wall = {"size": [t, 2 * PILE_HALF_WIDTH + 2 * t, hgt], "xyz": [far_x, 0.0]}
    walls, to, d, yaw = {
        0: ([side_wall], (MIDDLE[0], side_y), (0.0, side), 0.0),
        1: ([far_wall], (far_x, 0.0), (1.0, 0.0), 90.0),
        2: ([far_wall, side_wall], (far_x, side_y), (1.0, side), 0.0),
    }[kind]
    for w in walls:
        w["size"] = [round(v, 4) for v in w["size"]]
        w["xyz"] = [round(v, 4) for v in (*w["xyz"], hgt / 2)]
        w.update({"rpy_deg": [0.0, 0.0, 0.0], "color": list(WALL_COLOR)})
    return walls, np.array(to), np.array(d) / np.linalg.norm(d), yaw


def corner_layout(rng, cfg: LayoutSpec, sizes) -> tuple:
    """(poses, walls) of a heap pushed against a wall or into a corner (module docstring)."""
    walls, to, d, yaw0 = corner_walls(rng, cfg)
    laid = LaidBoxes(walls)
    across = np.array([-d[1], d[0]])
    poses = []
    for size in sizes:
        start = to - cfg.slide_from * d + rng.uniform(-1, 1) * cfg.corner_spread * across
        poses.append(slide(rng, cfg, laid, size, start, d, _jittered_yaw(rng, cfg, yaw0)))
    return poses, walls


LAYOUT_FUNCTIONS = {
    "rows": rows_layout,
    "shingled": shingled_layout,
    "packed": packed_layout,
    "corner": corner_layout,
}


def _names_and_colors(rng, spec: PileSpec, n: int, target: int) -> list:
    """[(name, color)] per bag: the target's TARGET_COLOR, the others' drawn from the palette
    with repeats and named <color>_<count>."""
    out, counts = [], {}
    for k in range(n):
        if k == target:
            out.append(TARGET_COLOR)
            continue
        name, color = spec.palette[int(rng.integers(len(spec.palette)))]
        counts[name] = counts.get(name, 0) + 1
        out.append((f"{name}_{counts[name]}", color))
    return out


def layout_pile(
    seed: int, index: int, spec: PileSpec = PileSpec(), layout="mixed", cfg=LayoutSpec()
) -> dict:
    """The raw scenario mapping of pile `index` of `seed` laid out as `layout` (a packed kind
    or "mixed"; see the module docstring), with "_about" (seed, index, bags, layout, kind, the
    target's place in the bags' order) as make_pile gives it."""
    if layout not in (*PACKED_KINDS, "mixed"):
        raise ValueError(f"layout {layout!r}; allowed: {', '.join((*PACKED_KINDS, 'mixed'))}")
    check_layout_spec(cfg)
    rng = np.random.default_rng([seed, index])
    kind = PACKED_KINDS[int(rng.integers(len(PACKED_KINDS)))] if layout == "mixed" else layout
    n = int(rng.integers(spec.bags[0], spec.bags[1] + 1))
    sizes = [draw_size(rng, spec) for _ in range(n)]
    target = int(rng.integers(n))
    named = _names_and_colors(rng, spec, n, target)
    poses, walls = LAYOUT_FUNCTIONS[kind](rng, cfg, sizes)
    bags = [
        bag_entry(spec, name, color, size, xyz, rpy, 0.0)
        for (name, color), size, (xyz, rpy) in zip(named, sizes, poses)
    ]
    raw = {
        "name": f"pile_{kind}_{seed}_{index:03d}",
        "bag_model": "lumped",
        "seed": int(index),
        "target": TARGET_COLOR[0],
        "bags": bags,
    }
    if walls:
        raw["walls"] = walls
    raw["_about"] = {
        "seed": seed,
        "index": index,
        "bags": n,
        "layout": layout,
        "kind": kind,
        "target_index": target,
    }
    return raw


def pile_file(seed: int, index: int, spec: PileSpec = PileSpec(), layout="random") -> tuple:
    """(raw scenario mapping with "_about", the file's first line) of pile `index` of `seed`:
    a random pile (evaluation/piles.make_pile) for layout "random", else layout_pile's."""
    from pile_retrieval.evaluation import piles

    if layout == "random":
        raw = piles.make_pile(seed, index, spec)
        about = raw["_about"]
        return raw, (
            f"# Random pile {index} of seed {seed} (scripts/make_piles.py): "
            f"{about['bags']} bags, cover level {about['cover_level']}\n"
        )
    raw = layout_pile(seed, index, spec, layout)
    about = raw["_about"]
    return raw, (
        f"# Packed pile {index} of seed {seed} (scripts/make_piles.py --layout {layout}): "
        f"{about['bags']} bags, {about['kind']}\n"
    )


def pile_text(raw: dict, header: str) -> str:
    """The YAML text of a pile file: its first line, then the raw mapping (without "_about")."""
    import yaml

    body = {k: v for k, v in raw.items() if k != "_about"}
    return header + yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=120)
