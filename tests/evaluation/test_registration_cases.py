"""evaluation/registration.py: the synthetic and simulator cases of the registration
evaluation, and the paired statistics and checks of its report."""

import numpy as np
import pytest

from pile_retrieval.evaluation import registration as er
from pile_retrieval.systems.registration_config import RegistrationConfig
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.templates import template_from_size


@pytest.mark.parametrize("occlusion", [0.0, 0.4, 0.7])
def test_synthetic_case_hides_the_asked_fraction(occlusion):
    """The occluders are placed until the hidden fraction of the target's observed points is
    the one asked for; the target region is what stays visible, the occluders lie on it."""
    seg, true_pts, true_outline, real = er.synthetic_case(occlusion, 7, er.scoring_template())
    assert abs(real - occlusion) < 0.02, real
    assert seg.target_index == 0 and seg.on_top[0] == list(range(1, len(seg.regions)))
    assert (len(seg.regions) == 1) == (occlusion == 0.0)
    assert len(true_pts) == er.TRUTH_SAMPLES and true_outline.shape[1] == 2
    target = seg.regions[0]
    assert len(target.boundary) > 20 and target.boundary.shape[1] == 3
    for occ in seg.regions[1:]:
        assert occ.points[:, 2].min() > true_pts[:, 2].max()


def test_paired_difference_and_bins():
    rows = []
    for t, (a, b) in enumerate([(1.0, 2.0), (1.5, 2.0), (3.0, 2.5), (1.0, np.nan)]):
        for m, v in (("modified_tps_rpm", a), ("icp", b)):
            rows.append(dict(trial=t, occlusion=0.4, real_occlusion=0.41, method=m, chamfer_mm=v))
    mu, se, wins, n = er.paired(rows, "modified_tps_rpm", "icp", "chamfer_mm")
    assert n == 3 and wins == 2  # the case without an estimate is left out
    assert mu == pytest.approx(-1.0 / 3.0) and se > 0
    assert er.sim_bin(0.02) == 0.0 and er.sim_bin(0.66) == 0.7 and er.sim_bin(0.95) == 0.9


def test_checks_pass_when_the_modified_method_is_lowest():
    rows = []
    for t in range(3):
        for occ, vals in ((0.0, (1.0, 1.0, 1.0)), (0.4, (2.0, 3.0, 1.5))):
            for m, v in zip(er.METHODS, vals):
                rows.append(
                    dict(
                        source="synthetic",
                        config="default",
                        trial=t,
                        occlusion=occ,
                        real_occlusion=occ,
                        method=m,
                        chamfer_mm=v + 0.01 * t,
                        outline_chamfer_mm=2 * v,
                    )
                )
    lines = er.criteria_lines(rows, ["default"])
    assert lines[1] == "done-when checks (mean Chamfer, mm)"
    assert "40-70%: icp 2.010, tps_rpm 3.010, modified_tps_rpm 1.510 -> PASS" in lines[2]
    assert "0%: icp 1.010" in lines[2] and lines[2].count("PASS") == 2
    assert ">70%" not in lines[2]
    assert "surface mod-icp -0.500 +- 0.000 (3/3 lower" in lines[3]


@pytest.mark.parametrize("n_over, seed", [(0, 0), (1, 5)])
def test_simulated_bent_target_is_fitted_closer_by_tps_rpm_than_by_icp(n_over, seed):
    """The evaluation's simulator case: a lumped target bent in the table plane, rendered and
    segmented (alone, and about half under one bag). The modified TPS-RPM's outline lies
    closer to the rendered truth's outline than ICP's (at least 1 mm closer) and its
    footprint overlaps more."""
    seg, true_pts, occluded = er.simulator_case(n_over, seed)
    assert seg is not None
    assert (occluded < 0.05) if n_over == 0 else (0.3 < occluded < 0.7), occluded
    template = template_from_size(er.BAG, 0.005, surface_spacing=er.SURFACE_SPACING)
    grid = TableGrid()
    true_fp = grid.occupancy(true_pts, dilate_px=1)
    rows = {
        r["method"]: r
        for r in er.evaluate_case(seg, true_pts, true_fp, template, RegistrationConfig(), grid)
    }
    assert rows["modified_tps_rpm"]["ran"] == "modified_tps_rpm"
    mod, icp = rows["modified_tps_rpm"], rows["icp"]
    assert mod["outline_chamfer_mm"] < icp["outline_chamfer_mm"] - 1.0, rows
    assert mod["footprint_iou"] > icp["footprint_iou"], rows
