"""recording.html in a real browser: a short episode (single_visible, the NBO planner, one
action) is recorded, opened in headless Chromium (software WebGL) and photographed near the
start of its animation, while its decision's overlays are shown, and near the end. The
animation plays from load; Chromium's virtual time (--virtual-time-budget) picks the moment.

Needs Debian's chromium (`make install` / .ci/run install it); skipped without one."""

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from pile_retrieval.diagrams import replay
from pile_retrieval.diagrams.episode_run import run_episode
from pile_retrieval.diagrams.scenario import SCENARIO_DIR
from pile_retrieval.diagrams.scenario_loader import load_scenario
from pile_retrieval.models.world import PILE_X, PILE_Y

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        CHROMIUM is None,
        reason="no chromium binary on PATH: the replay's browser test needs "
        "Debian's chromium (apt-get install chromium; make install does it)",
    ),
]
W, H = 640, 480
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--mute-audio",
    f"--window-size={W},{H}",
]


def _run_once(cmd: list, timeout: float) -> str:
    """Runs chromium in a session of its own; on timeout ends that session (chromium and the
    helper processes it started). Returns its stderr."""
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        return proc.communicate(timeout=timeout)[1]
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return f"timed out after {timeout:.0f} s"


def screenshot(html: Path, at_s: float, png: Path, attempts: int = 3) -> np.ndarray:
    """(H, W, 3) uint8 screenshot of `html` after `at_s` seconds of (virtual) time. Headless
    Chromium now and then never ends a virtual time budget (a known, intermittent hang): such a
    run is ended and tried again."""
    from PIL import Image

    errors = []
    for _ in range(attempts):
        png.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory(prefix="chromium_") as profile:
            cmd = [
                CHROMIUM,
                *FLAGS,
                f"--user-data-dir={profile}",
                f"--virtual-time-budget={round(1000 * at_s)}",
                f"--screenshot={png}",
                html.resolve().as_uri(),
            ]
            errors.append(_run_once(cmd, timeout=30.0))
        if png.exists() and png.stat().st_size > 0:
            return np.array(Image.open(png).convert("RGB"))
    raise AssertionError(
        f"chromium wrote no screenshot in {attempts} runs: {[e[-300:] for e in errors]}"
    )


def _box(points_W) -> tuple:
    """(c0, c1, r0, r1): the pixels bounding where points_W appear in the replay's view."""
    uv = replay.view_pixel(points_W, W, H)
    c0, r0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [W, H])
    c1, r1 = np.clip(np.ceil(uv.max(axis=0)).astype(int), 0, [W, H])
    return c0, c1, r0, r1


def _crop(img, box):
    c0, c1, r0, r1 = box
    return img[r0:r1, c0:c1].astype(int)


def _red(img) -> int:
    """Pixels of the red target (lit: dark to bright red)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 110) & (g < 70) & (b < 70) & (r > 2 * g)).sum())


def _near(img, colors, tol=40) -> int:
    """Pixels within `tol` (every channel) of any of `colors`."""
    d = np.abs(img[..., None, :] - np.asarray(colors, int)[None, None]).max(axis=-1)
    return int((d < tol).any(axis=-1).sum())


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay")
    s = load_scenario(
        SCENARIO_DIR / "single_visible.yaml", ["planner.name=nbo", "supervisor.max_actions=1"]
    )
    r = run_episode(s, out_dir=out, record=True, figures=False, progress=False, verbose=False)
    assert r["success"], r["reason"]
    return out, r


def test_the_replay_shows_the_episode_and_what_its_decision_saw(episode):
    out, r = episode
    html = out / "recording.html"
    assert r["replay_bytes"] == html.stat().st_size
    t_decision = r["decisions"][0]["t"]
    start = screenshot(html, 0.3, out / "start.png")
    # Shortly after the decision (the animation runs a few tenths of a second ahead of the
    # virtual time, from its load), before the arm reaches down to the pile.
    seen = screenshot(html, t_decision + 0.6, out / "decision_1.png")
    end = screenshot(html, r["sim_time_s"] + 0.5, out / "end.png")
    for img in (start, seen, end):  # not blank: a rendered scene, not the background alone
        colors, counts = np.unique(img.reshape(-1, 3), axis=0, return_counts=True)
        assert len(colors) > 500 and counts.max() < 0.6 * img.shape[0] * img.shape[1]
    pile = _box([[x, y, z] for x in PILE_X for y in PILE_Y for z in (0.0, 0.06)])
    place = _box(
        [
            [r["config"]["place"][0] + dx, r["config"]["place"][1] + dy, 0.0]
            for dx in (-0.1, 0.1)
            for dy in (-0.1, 0.1)
        ]
    )
    # The target left the pile for its place, and the pile region changed.
    assert _red(_crop(start, pile)) > 300 and _red(_crop(end, pile)) < _red(_crop(start, pile)) / 4
    assert _red(_crop(end, place)) > 150 > _red(_crop(start, place))
    assert np.abs(_crop(end, pile) - _crop(start, pile)).mean() > 3
    # The decision's region-colored cloud is drawn while it is shown, not before: the
    # saturated colors of tab20 (its even entries; the light ones are close to the table's
    # and the yellow bag's shades).
    palette = replay.region_colors(r["decisions"][0]["info"]["n_regions"])[::2]
    assert _near(_crop(seen, pile), palette) > _near(_crop(start, pile), palette) + 500
