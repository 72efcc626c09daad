"""The segmenter's config of a Scenario (systems.segmenter_config.SegmenterConfig): the palette
of its bags' and objects' colors, the target's color, the camera's intrinsics and the largest
bag, on top of the scenario's `perception` field."""

import copy

import numpy as np

from pile_retrieval.models.meshes import read_mesh
from pile_retrieval.systems.color_matching import target_palette_index
from pile_retrieval.systems.segmenter_config import ColorSpec, SegmenterConfig


def colors_from_scenario(scenario) -> tuple:
    """(colors, target_color) for a Scenario: the palette of its bags' colors, one ColorSpec per
    distinct color named by the first bag (in scenario order) that has it (the target's color
    by the target's name), then one per household object (its spec's color, its model's
    largest extent). How many bags share a color is not part of it: a robot knows the colors
    a pile may hold, not how many of each it holds."""
    colors: list = []
    seen: set = set()
    target_rgb = (
        tuple(round(c, 6) for c in scenario.item_color(scenario.target))
        if scenario.target
        else None
    )
    items = [(b.name, b.color, 0.0) for b in scenario.bags]
    for o in scenario.objects:
        spec = scenario.object_spec(o.name)
        items.append((o.name, spec.color, object_extent(spec)))
    for name, color, extent in items:
        key = tuple(round(c, 6) for c in color)
        if key in seen:
            continue
        seen.add(key)
        colors.append(
            ColorSpec(
                name=scenario.target if key == target_rgb else name,
                rgb=list(color),
                object_extent=float(extent),
            )
        )
    return colors, (scenario.target if scenario.target else "")


def object_extent(spec) -> float:
    """Largest extent of a household object (models/household.ObjectSpec): the diagonal of
    its mesh's bounds, m."""
    V, _ = read_mesh(spec.mesh)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


def config_from_scenario(scenario, **overrides) -> SegmenterConfig:
    """The segmenter's config of a Scenario: its `perception` field, with the palette of the
    bags' colors (unless the scenario gives one), the target's color, the camera's
    intrinsics, and bag_max_size / bag_max_thickness raised, where a bag of the scenario is
    larger, to fit it (a region of a bag the pile may hold is not split as two bags);
    overrides (field=value) on top."""
    cfg = copy.deepcopy(scenario.perception)
    length, width, thickness = scenario.largest_bag()
    cfg.bag_max_size = [max(cfg.bag_max_size[0], length), max(cfg.bag_max_size[1], width)]
    if cfg.bag_max_thickness > 0:  # 0: the size test is off
        cfg.bag_max_thickness = max(cfg.bag_max_thickness, thickness)
    colors, target = colors_from_scenario(scenario)
    if not cfg.colors:
        cfg.colors, cfg.target_color = colors, target
    elif target:  # a palette given: the target's color is the entry the segmenter takes for it
        palette = [c.rgb for c in cfg.colors]
        cfg.target_color = cfg.colors[
            target_palette_index(palette, scenario.item_color(target))
        ].name
    cam = scenario.camera
    cfg.width, cfg.height, cfg.fov_y_deg = cam.width, cam.height, cam.fov_y_deg
    cfg.depth_range = list(cam.depth_range)
    for k, v in overrides.items():
        if not hasattr(cfg, k):
            raise ValueError(f"SegmenterConfig has no field '{k}'")
        setattr(cfg, k, v)
    return cfg
