"""The step figure of a push decision and of a yielding grasp, on a synthetic overhead view: the
push's geometry against known values and the figures written with what they mark."""

import numpy as np
import pytest

from pile_retrieval.diagrams import step_figures as sf

# An overhead camera 1 m above (0.6, 0) looking down (+z_C = -z_W, +x_C = +x_W), 160 x 120.
X_WC = np.array([[1.0, 0, 0, 0.6], [0, -1.0, 0, 0.0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])
INTRINSICS = (200.0, 200.0, 80.0, 60.0)
PUSH = {
    "policy": "target_branch",
    "reason": "frees the target",
    "region": 0,
    "bag": "red",
    "start": [0.55, 0.0, 0.03],
    "direction": [1.0, 0.0],
    "distance": 0.03,
    "predicted_displacement": [0.025, 0.0],
    "shortened": True,
}


def _snapshot() -> sf.DecisionSnapshot:
    rgb = np.full((120, 160, 3), 90, np.uint8)
    regions = -np.ones((120, 160), np.int32)
    regions[50:70, 75:95] = 0  # the pushed bag, around (0.6, 0)
    regions[50:70, 100:115] = 1
    box = np.array(
        [[0.58, -0.02, 0.04], [0.62, -0.02, 0.04], [0.62, 0.02, 0.04], [0.58, 0.02, 0.04]]
    )
    return sf.DecisionSnapshot(
        t=2.0,
        rgb=rgb,
        X_WC=X_WC,
        intrinsics=INTRINSICS,
        region_image=regions,
        region_names=["0:red", "1:blue"],
        grasp_box_W=box,
        title="snapshot title",
    )


def _saved_axes(monkeypatch) -> list:
    """Every saved figure's axes: (title, edge colors of its patches, its texts)."""
    from matplotlib.figure import Figure

    saved, savefig = [], Figure.savefig

    def keep(fig, *args, **kwargs):
        saved.append(
            [
                (
                    a.get_title(),
                    [tuple(p.get_edgecolor()[:3]) for p in a.patches],
                    [t.get_text() for t in a.texts],
                    len(a.collections),
                )
                for a in fig.axes
            ]
        )
        return savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def test_the_push_geometry_known_values():
    arrow = sf.push_arrow_W(dict(PUSH, direction=[0.0, 2.0]))  # normalised
    assert arrow == pytest.approx(np.array([[0.55, 0.0, 0.03], [0.55, 0.03, 0.03]]))
    flat = sf.push_arrow_W(dict(PUSH, start=[0.55, 0.0]))  # a start in xy: on the table
    assert flat == pytest.approx(np.array([[0.55, 0.0, 0.0], [0.58, 0.0, 0.0]]))
    # 3 cm along +x_W at 0.97 m depth: 200 * 0.03 / 0.97 px right; along +y_W: up (-v).
    snap = _snapshot()
    assert sf.pixel_shift(snap, PUSH["start"], (0.03, 0)) == pytest.approx([6.186, 0], abs=1e-3)
    assert sf.pixel_shift(snap, PUSH["start"], (0, 0.03)) == pytest.approx([0, -6.186], abs=1e-3)
    assert sf.pushed_mask(snap, PUSH).sum() == 400
    assert sf.push_of({"kind": "push", "info": {"push": PUSH}}) is PUSH
    assert sf.push_of({"kind": "pick", "info": {"push": PUSH}}) is None
    assert sf.yielding_of({"info": {"grasp": {"yielding": 0.015}}}) == 0.015
    assert sf.yielding_of({"info": {"grasp": {}}}) == 0.0 and sf.yielding_of(None) == 0.0


def test_a_push_decision_figure_draws_the_push(tmp_path, monkeypatch):
    saved = _saved_axes(monkeypatch)
    snap = _snapshot()
    snap.grasp_box_W = None
    record = {"decision": 3, "t": 2.0, "kind": "push", "what": "red", "info": {"push": PUSH}}
    path = tmp_path / "decision_3.png"
    sf.draw_step(snap, path, record)
    assert path.stat().st_size > 0
    title, edges, texts, collections = saved[0][4]
    assert title == "push 3.0 cm (orange), predicted 2.5 cm (dashed)"
    assert collections == 2  # the footprint as it is and shifted (two contour sets)
    assert texts == [""]  # the arrow's annotation


def test_a_yielding_grasp_is_marked_and_an_ordinary_one_is_not(tmp_path, monkeypatch):
    saved = _saved_axes(monkeypatch)
    for k, yielding in enumerate((0.015, 0.0)):
        record = {
            "decision": k,
            "t": 2.0,
            "kind": "pick",
            "info": {"grasp": {"yielding": yielding}},
        }
        sf.draw_step(_snapshot(), tmp_path / f"d{k}.png", record)
    (title, edges, texts, _), (title0, edges0, texts0, _) = saved[0][4], saved[1][4]
    assert title == "selected region (blue), yielding 1.5 cm" and edges == [sf.ORANGE]
    assert "yielding grasp: 1.5 cm (orange box)" in texts
    assert title0 == "selected region (blue)" and edges0 == [(1.0, 1.0, 1.0)] and not texts0


def test_what_no_region_explains_is_drawn_on_the_segmentation(tmp_path, monkeypatch):
    saved = _saved_axes(monkeypatch)
    record = {"decision": 1, "t": 2.0, "kind": "pick", "info": {}}
    sf.draw_step(_snapshot(), tmp_path / "plain.png", record)
    snap = _snapshot()
    x, y = np.meshgrid(np.linspace(0.64, 0.66, 6), np.linspace(-0.05, 0.05, 20))
    snap.unexplained_W = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 0.08)])
    sf.draw_step(snap, tmp_path / "wall.png", record)
    plain, wall = saved[0][1], saved[1][1]
    assert plain[0] == "segmentation + T_e (yellow)"
    assert wall[0] == "segmentation + T_e (yellow), no region (red x)"
