"""Builders the tests of several rooms share (tests/conftest.py puts this folder on sys.path):
perceived regions from points alone, a synthetic RGB-D frame of a camera looking straight
down with the segmenter config that reads it, and a quiet episode run."""

import math

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo

from pile_retrieval.systems.camera import CameraModel
from pile_retrieval.systems.perception import segment_rgbd
from pile_retrieval.systems.segmentation_types import Region
from pile_retrieval.systems.segmenter_config import ColorSpec, SegmenterConfig

# The synthetic frame: image size (px), colours (RGB 0-255), camera height over the table (m).
H, W = 480, 640
RED = (204, 25, 25)
GRAY = (120, 120, 120)
CAM_Z = 1.0


def planner_decision(system, seg, te=None, exclusions=None):
    """A planner system's "decision" for a Segmentation (and optionally a TargetEstimate and
    Exclusions) fixed on its inputs."""
    ctx = system.CreateDefaultContext()
    system.GetInputPort("segmentation").FixValue(ctx, seg)
    if te is not None:
        system.GetInputPort("target_estimate").FixValue(ctx, te)
    if exclusions is not None:
        system.GetInputPort("exclusions").FixValue(ctx, exclusions)
    return system.GetOutputPort("decision").Eval(ctx)


def region(i: int, pts: np.ndarray, name: str | None = None, boundary=None) -> Region:
    """Region i made of the points pts (N, 3) in W, with no image mask, colour or pixels;
    boundary (M, 3) in W, none if not given."""
    return Region(
        id=i,
        mask=np.zeros((1, 1), bool),
        points=pts,
        boundary=np.zeros((0, 3)) if boundary is None else boundary,
        mean_rgb=np.zeros(3),
        color_name=name,
    )


def X_WC_down(cam_z=CAM_Z) -> RigidTransform:
    """Camera at (0.6, 0, cam_z) looking straight down: C's x = W's x, C's y = -W's y,
    C's z = -W's z."""
    return RigidTransform(RotationMatrix(np.diag([1.0, -1.0, -1.0])), [0.6, 0.0, cam_z])


# The camera of the synthetic frames: 640 x 480, 45 degrees vertical field of view.
CAMERA = CameraModel(CameraInfo(W, H, math.radians(45.0)), (0.10, 3.0))


def segmenter_config(**kw) -> SegmenterConfig:
    """SegmenterConfig of the synthetic frame (a red and a blue palette entry), fields from kw."""
    cfg = SegmenterConfig(
        colors=[ColorSpec("red", [0.8, 0.1, 0.1]), ColorSpec("blue", [0.1, 0.1, 0.8])],
    )
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


def segment(rgb, depth, cfg=None, target="red"):
    """segment_rgbd of a synthetic frame seen by the camera looking down (X_WC_down, CAMERA)."""
    return segment_rgbd(rgb, depth, X_WC_down(), cfg or segmenter_config(), CAMERA, target)


def two_rectangles(step=True):
    """Gray table at depth 1 m (z = 0); red rectangle A (z = 0.04) and, touching and overlapping it,
    a second red rectangle B, 4 cm higher when `step` (z = 0.08), level with A otherwise."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:] = GRAY
    depth = np.full((H, W), CAM_Z, np.float32)
    rgb[100:300, 100:300] = RED
    depth[100:300, 100:300] = CAM_Z - 0.04
    rgb[150:250, 280:450] = RED
    depth[150:250, 280:450] = CAM_Z - (0.08 if step else 0.04)
    return rgb, depth


def quiet_episode(scenario, out_dir) -> dict:
    """run_episode's result for scenario into out_dir, with no recording, figures or output."""
    from pile_retrieval.diagrams.episode_run import run_episode

    return run_episode(
        scenario, out_dir=out_dir, record=False, figures=False, progress=False, verbose=False
    )


def fuzz_strategies(words: list, keys: list) -> tuple:
    """Hypothesis strategies of a loader fuzzer: (scalars, garbage). scalars: None, booleans,
    integers (some huge), floats (NaN and infinities too), short text and the given words;
    garbage: scalars nested in lists and in mappings keyed by the given keys."""
    from hypothesis import strategies as st

    scalars = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(),
        st.integers(min_value=-(10**30), max_value=10**30),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=8),
        st.sampled_from(words),
    )
    garbage = st.recursive(
        scalars,
        lambda inner: st.one_of(
            st.lists(inner, max_size=4),
            st.dictionaries(st.sampled_from(keys), inner, max_size=3),
        ),
        max_leaves=8,
    )
    return scalars, garbage


def grasp_over(x: float):
    """A top-down Grasp at (x, 0) closing along W's x on an object 8.5 cm wide: full edge and
    obstacle responses, the opening 10 cm, G 5 cm above the table."""
    from pydrake.math import RigidTransform

    from pile_retrieval.systems.grasping import Grasp

    return Grasp(
        X_WG=RigidTransform([x, 0.0, 0.05]),
        width=0.1,
        x=x,
        y=0.0,
        theta=0.0,
        object_width=0.085,
        response=1.0,
        obstacle_response=1.0,
    )


def X_WG_along(approach, closing, p) -> np.ndarray:
    """4x4 gripper pose at p approaching along `approach` (z_G, normalised) and closing along
    `closing` (y_G, at right angles to it), x_G = y_G x z_G."""
    a = np.asarray(approach, float) / np.linalg.norm(approach)
    X = np.eye(4)
    X[:3, :3] = np.column_stack([np.cross(closing, a), closing, a])
    X[:3, 3] = p
    return X
