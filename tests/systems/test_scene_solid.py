"""Scene.make_solid: a rigid object whose posed model is known does not give way to the fingers
of another region's grasp, even where the camera did not see it.

The layout: a bag (9 x 14 cm, 4 cm high) beside a mug standing at (0.6, 0); the mug's rim (a
ring of radius 4.1 cm, 11 cm high) reaches to within 1.3 cm of the bag's near edge. The camera
saw only the mug's far half (the near half of its rim was lost at the depth edge), so the
region's points leave room for a finger where the model's rim stands."""

import numpy as np
import pytest
from helpers import region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
BAG, MUG = 0, 1
MUG_XY, RADIUS, HEIGHT = (0.6, 0.0), 0.041, 0.11


@pytest.fixture(scope="module")
def bank():
    return GraspFilterBank(GRID, GraspConfig(), GRIPPER)


def rim(n: int = 400) -> np.ndarray:
    """The model's rim wall: a ring of points from the table to the mug's height."""
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(0.0, HEIGHT, 12)
    A, Z = np.meshgrid(a, z)
    return np.column_stack(
        [MUG_XY[0] + RADIUS * np.cos(A).ravel(), MUG_XY[1] + RADIUS * np.sin(A).ravel(), Z.ravel()]
    )


def scene(bank, solid: bool) -> Scene:
    bag = rectangle_points(0.6, 0.0955, 0.14, 0.085, 0.0, 0.04)
    model = rim()
    seen = model[model[:, 1] < -0.01]  # the far half only
    regs = [region(BAG, bag, "blue"), region(MUG, seen, "mug")]
    s = Scene.from_segmentation(
        Segmentation(regions=regs, target_index=MUG, on_top={BAG: [], MUG: []}), bank
    )
    if solid:
        s.make_solid(MUG, model)
    return s


def model_under_fingers(bank, g) -> float:
    """The highest point of the model's rim under the fingers of grasp g (0: none)."""
    h = GRID.height(rim(2000))
    p = bank.pose_index(g.theta, g.object_width)
    gi, gj = GRID.to_pixel(np.array([[g.x, g.y, 0.0]]))
    return float(bank.max_at(h, bank.finger_masks, np.array([p]), gi, gj)[0])


def test_the_unseen_rim_lies_under_a_finger_of_the_seen_scene_grasp(bank):
    g = scene(bank, solid=False).graspable(BAG)
    assert g is not None
    assert model_under_fingers(bank, g) > 0.05  # the finger would come down on the rim


def test_with_the_posed_model_the_fingers_keep_off_the_rim(bank):
    g = scene(bank, solid=True).graspable(BAG)
    assert g is not None  # the bag is still grasped, farther along
    assert model_under_fingers(bank, g) == 0.0


def test_the_solid_object_stops_the_fingers_even_where_bags_give_way(bank):
    s = scene(bank, solid=True)
    near = np.zeros(GRID.shape, bool)
    i, j = GRID.to_pixel(np.array([[MUG_XY[0], MUG_XY[1] + RADIUS, 0.0]]))
    near[i, j] = True
    assert s.support_height(BAG, give_way=True)[near].max() >= HEIGHT - 0.005
    assert scene(bank, solid=False).support_height(BAG, give_way=True)[near].max() == 0.0


def test_the_solid_objects_own_grasps_see_it_as_before(bank):
    a, b = scene(bank, solid=False), scene(bank, solid=True)
    np.testing.assert_array_equal(a.support_height(MUG), b.support_height(MUG))
    np.testing.assert_array_equal(a.occ[MUG], b.occ[MUG])
