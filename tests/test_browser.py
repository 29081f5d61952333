"""Meshcat pages in a real browser: Debian's chromium, headless, driven by Playwright.

A recorded episode and the live `tpgp inspect` page load without a JavaScript error, hold the
scene's objects, and show the workspace (the screenshot's workspace region is not blank); moving
the carton slider in the page changes the rollout drawn in the page. `.ci/run` installs chromium
when it is missing; `benchmarks/inspect_browser.py` times the same steps.
"""

import os

import pytest

from tests.conftest import load_benchmark
from tests.test_inspect import demos, scenario, skill  # noqa: F401 - the fixtures

browser = load_benchmark("inspect_browser")

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not browser.chromium_available(),
                       reason=f"no chromium at {browser.CHROMIUM}: `apt-get install chromium` (.ci/run does)"),
]

SCENE_OBJECTS = ("/drake/scene/milk_carton", "/drake/scene/panda", "/drake/scene/table", "/drake/scene/shelf",
                 "/drake/scene/carton_tags", "/drake/scene/goal")


def _shots(tmp_path):
    return os.environ.get("TPGP_SCREENSHOTS") or str(tmp_path)


def test_a_recording_opens_without_errors_and_shows_the_workspace(tmp_path):
    html = browser.record_short_episode(tmp_path / "episode.html")
    seen = browser.look_at(html.resolve().as_uri(), os.path.join(_shots(tmp_path), "recording.png"))
    assert seen["js_errors"] == []
    for path in SCENE_OBJECTS:
        assert path in seen["paths"], path
    assert seen["grid_visible"] is False  # framed on the workspace, no grid
    assert seen["workspace_spread"] > 0.03  # a blank (or all-background) region has a spread of ~0


def test_the_live_inspector_follows_a_slider_moved_in_the_page(skill, scenario, demos, tmp_path):  # noqa: F811
    from robot.visualization import start_meshcat
    from tpgp.reshelving.inspect import SLIDERS, Inspector

    inspector = Inspector(skill, scenario, demos[:4], meshcat=start_meshcat(), out=str(tmp_path))
    shot = os.path.join(_shots(tmp_path), "inspect.png")

    def session(page, errors):
        paths = browser.scene_paths(page)
        before = browser.signature(page, "/inspect/rollout/path")
        browser.set_slider(page, SLIDERS[0], 0.60)
        moved = browser.wait_changed(page, "/inspect/rollout/path", before, timeout=60.0)
        after_x = browser.signature(page, "/inspect/rollout/tube")
        browser.set_slider(page, SLIDERS[2], 30.0)
        browser.wait_changed(page, "/inspect/rollout/tube", after_x, timeout=60.0)
        browser.screenshot(page, shot)
        return paths, moved, list(errors)

    paths, moved, errors = browser.drive(inspector, session)
    assert errors == []
    for path in (*SCENE_OBJECTS, "/inspect/frames/carton/label", "/inspect/rollout/tube", "/inspect/attractors",
                 "/inspect/demos/goal/0", "/inspect/gripper/close"):
        assert path in paths, path
    assert moved > 0
    # the page's sliders reached the inspector: the scene and its frames moved
    assert inspector.view.configuration.carton_xy[0] == pytest.approx(0.60)
    assert inspector.view.configuration.carton_yaw == pytest.approx(0.5236, abs=1e-3)
    assert browser.region_spread(shot) > 0.03
