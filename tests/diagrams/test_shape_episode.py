"""Mugs the palette cannot pick out (near-white, table-grey, black) in mug_pour's pile: found
by their shape and retrieved, in simulation."""

import pytest
from helpers import quiet_episode

from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.diagrams.scenario_loader import load_scenario


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, noise",
    [
        pytest.param(
            "mug_white_pour",
            "d435",
            marks=pytest.mark.xfail(
                strict=True,
                reason="found by color+shape at every decision, but with the segmenter's "
                "depth-hole filling no grasp of the mug is valid, even alone on the table; "
                "with all of it off (depth_fill_px=0, depth_median_px=0, hole_by_color=false, "
                "table_fit_min_offset=1) the mug is retrieved in 4 actions, with any one of "
                "them off it is not",
            ),
        ),
        ("mug_white_pour", "ideal"),
        ("mug_grey_pour", "ideal"),
        ("mug_black_pour", "ideal"),
    ],
)
def test_a_mug_of_no_telling_color_is_found_by_its_shape_and_retrieved(tmp_path, name, noise):
    s = load_scenario(SCENARIO_DIR / f"{name}.yaml", [f"camera.noise={noise}"])  # as shipped
    r = quiet_episode(s, tmp_path)
    assert r["success"], r["reason"]
    last = r["decisions"][-1]
    assert last["is_target"]
    assert "shape" in last["info"]["target_evidence"]["found_by"], last["info"]["target_evidence"]
