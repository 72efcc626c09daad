"""The segmenter on a rendered shipped scene against the simulator's truth (evaluation.perception
renders, settles and reads the truth from truth/), and the evaluation's summary figures."""

from pathlib import Path

import numpy as np
import pytest

from pile_retrieval.diagrams.perception_config import segmenter_setup
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.evaluation import perception as ev
from pile_retrieval.truth import relations, scoring

SCENARIOS = Path(__file__).resolve().parents[2] / "models" / "scenarios"


@pytest.fixture(scope="module")
def four_square():
    """The shipped four_square pile (unperturbed) settled with the arm at home, one frame."""
    scenario = load_scenario(SCENARIOS / "four_square.yaml")
    return scenario, ev.render_frame(scenario)


def test_the_segmentation_of_a_rendered_pile_matches_the_truth(four_square):
    scenario, frame = four_square
    setup = segmenter_setup(scenario)
    cfg = setup.config
    s = ev.score(frame, scenario, cfg)
    assert s.mean_iou >= ev.MIN_MEAN_IOU
    assert s.over == 0 and s.under == 0
    assert s.target_visible_fraction >= ev.TARGET_VISIBLE and s.target_found
    # The on-top graph agrees with truth.relations.on_top on every pair the camera can judge,
    # and there are such pairs: the four bags around red lie on it, two of them on two others.
    assert len(s.true_on_top) >= 4
    assert set(s.predicted_on_top) == set(s.true_on_top) and (s.fp, s.fn) == (0, 0)
    # Scored again against truth with other overlap thresholds: truth's own gives the same.
    by_area = ev.on_top_by_min_area(frame, scenario, cfg)
    assert list(by_area) == [f"{x * 1e4:g}" for x in ev.MIN_AREAS]
    assert by_area[f"{relations.MIN_STACK_AREA * 1e4:g}"] == [s.tp, s.fp, s.fn]
    # The system in the diagram gave what segment_rgbd gives on the same images.
    direct = setup.segment(frame.color, frame.depth, frame.X_WC)
    np.testing.assert_array_equal(direct.region_image, frame.seg.region_image)
    assert direct.on_top == frame.seg.on_top and direct.target_index == frame.seg.target_index


def test_the_frame_truth_is_truth_of_the_simulator(four_square):
    """Bag states for every bag, the relation of truth.relations over the touching pairs, and
    silhouettes no smaller than what the camera sees of each bag."""
    scenario, frame = four_square
    assert sorted(frame.bags) == sorted(b.name for b in scenario.bags)
    pairs = scoring.touching_pairs(frame.masks)
    assert frame.true_on_top == relations.on_top(frame.bags, frame.contacts, pairs=pairs)
    assert ("orange", "red") in frame.true_on_top and ("green", "red") in frame.true_on_top
    for name, mask in frame.masks.items():
        assert 0 < mask.sum() <= frame.full_px[name] * 1.02


def test_the_frame_truth_is_drawn_from_the_true_camera_pose(four_square):
    """Under a calibration error of several centimetres the robot's camera pose moves, the
    rendered images and the truth drawn from them (silhouettes) do not."""
    import dataclasses

    from pile_retrieval.diagrams.sensor_model import CalibrationError

    scenario, frame = four_square
    camera = dataclasses.replace(
        scenario.camera, calibration_error=CalibrationError(xyz_std=0.05, rpy_std_deg=2.0)
    )
    off = ev.render_frame(dataclasses.replace(scenario, camera=camera))
    assert np.linalg.norm(off.X_WC[:3, 3] - frame.X_WC[:3, 3]) > 0.01
    np.testing.assert_array_equal(off.label, frame.label)
    assert off.full_px == frame.full_px


def _row(name, trial, iou, vis, found, tp, fp, fn, ms=100.0):
    return dict(
        name=name,
        trial=trial,
        mean_iou=iou,
        over=0,
        under=0,
        target_found=found,
        target_visible_fraction=vis,
        target_wrong=False,
        on_top_tp=tp,
        on_top_fp=fp,
        on_top_fn=fn,
        on_top_precision=tp / (tp + fp) if tp + fp else None,
        on_top_recall=tp / (tp + fn) if tp + fn else None,
        ms_per_frame=ms,
        cpu_ms_per_frame=ms + 5,
    )


def test_summary_figures_and_done_when(tmp_path):
    rows = [
        _row("a", 0, 0.98, 0.5, True, 3, 0, 0),
        _row("a", 1, 0.96, 0.1, False, 2, 1, 0),
        _row("b", 0, None, 0.0, False, 0, 0, 0, ms=320.0),
    ]
    s = ev.summary_of(rows)
    assert s["frames"] == 3 and s["mean_iou"] == pytest.approx(0.97)
    # Only the frame with the target >= 20% visible must find it.
    assert (s["frames_target_visible_20pct"], s["target_found_when_visible_20pct"]) == (1, 1)
    assert s["on_top_precision"] == pytest.approx(5 / 6) and s["on_top_recall"] == 1.0
    assert s["done_when"] == {
        "mean_iou>=0.90": True,
        "target_found_whenever_20pct_visible": True,
        "on_top_precision>=0.90": False,
        "on_top_recall>=0.90": True,
        "ms_per_frame<=300": False,
    }
    assert s["per_scenario"]["b"]["on_top_precision"] is None
    assert s["per_scenario"]["b"]["done_when"]["on_top_precision>=0.90"]  # nothing to judge
    text = ev.report(rows, s)
    assert "\nALL: frames 3, mean_iou 0.970" in text and "on_top_precision>=0.90 FAIL" in text
    # The pooled figures come with intervals over frames, and the errors are summed by cause.
    lo, hi = s["on_top_precision_ci"]
    assert lo <= 5 / 6 <= hi and s["on_top_recall_ci"] == (1.0, 1.0)
    assert "precision 0.833 [" in text
    assert s["per_scenario"]["b"]["on_top_precision_ci"] is None  # nothing to judge
    rows[1]["on_top_errors"] = {"false: footprints do not overlap": 1}
    assert ev.summarise(rows)["on_top_errors"] == {"false: footprints do not overlap": 1}
    # The figures against other overlap thresholds are summed over frames like the others.
    rows[0]["on_top_by_min_area"] = {"5": [3, 0, 0], "1": [3, 1, 0]}
    rows[1]["on_top_by_min_area"] = {"5": [2, 1, 0], "1": [2, 0, 2]}
    s = ev.summary_of(rows)
    assert s["on_top_by_min_area"] == {
        "5": {"precision": 5 / 6, "recall": 1.0},
        "1": {"precision": 5 / 6, "recall": 5 / 7},
    }
    text = ev.report(rows, s)
    assert "5: precision 0.833 recall 1.000; 1: precision 0.833 recall 0.714" in text
    # The banded figures (small true overlaps don't-care) beside the strict ones.
    assert s["on_top_band"]["precision"] is None  # rows without on_top_band: nothing to judge
    rows[0]["on_top_band"], rows[1]["on_top_band"] = [3, 0, 0], [2, 0, 1]
    s = ev.summary_of(rows)
    band = s["on_top_band"]
    assert (band["precision"], band["recall"]) == (1.0, pytest.approx(5 / 6))
    assert band["precision_ci"] == (1.0, 1.0) and band["recall_ci"][0] <= 5 / 6
    assert s["on_top_precision"] == pytest.approx(5 / 6)  # the strict figure is unchanged
    assert "don't-care: precision 1.000 [1.000, 1.000], recall 0.833 [" in ev.report(rows, s)
    ev.summary_plot(tmp_path / "summary.png", rows, s)
    assert (tmp_path / "summary.png").stat().st_size > 0
