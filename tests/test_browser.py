"""Meshcat pages in a real browser: Debian's chromium, headless, driven by Playwright.

A recorded episode and the live `tpgp inspect` page load without a JavaScript error, hold the
scene's objects, and show the workspace (the screenshot's workspace region is not blank); moving
the carton slider in the page changes the rollout drawn in the page, and its Execute button runs
and records the skill. In the `tpgp teach` page, sliders, buttons and keys teach a demonstration
that is saved. `.ci/run` installs chromium
when it is missing; `benchmarks/inspect_browser.py` times the same steps.
"""

import os
import time

import numpy as np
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


def _wait(ready, timeout: float, what: str):
    t0 = time.perf_counter()
    while not ready():
        if time.perf_counter() - t0 > timeout:
            raise TimeoutError(f"{what} did not happen within {timeout} s")
        time.sleep(0.05)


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
    from tpgp.reshelving.inspect import EXECUTE, SLIDERS, Inspector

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
        browser.click_button(page, EXECUTE)   # the skill runs in the scene the sliders set
        _wait(lambda: inspector.results, 300.0, "the execution")
        return paths, moved, list(errors)

    paths, moved, errors = browser.drive(inspector, session)
    assert errors == []
    # Execute ran the skill once, in the configuration the page's sliders set, and recorded it (the
    # fixture's skill is a small one: whether it succeeds is `tpgp reshelve`'s measure, not this page's)
    assert inspector.executions == 1 and len(inspector.results) == 1
    ran = inspector.results[0]
    assert ran.configuration["carton_xy"][0] == pytest.approx(0.60)
    assert ran.configuration["carton_yaw"] == pytest.approx(0.5236, abs=1e-3)
    assert ran.recording and os.path.isfile(ran.recording) and ran.recording.endswith("inspect_1.html")
    for path in (*SCENE_OBJECTS, "/inspect/frames/carton/label", "/inspect/rollout/tube", "/inspect/attractors",
                 "/inspect/demos/goal/0", "/inspect/gripper/close"):
        assert path in paths, path
    assert moved > 0
    # the page's sliders reached the inspector: the scene and its frames moved
    assert inspector.view.configuration.carton_xy[0] == pytest.approx(0.60)
    assert inspector.view.configuration.carton_yaw == pytest.approx(0.5236, abs=1e-3)
    assert browser.region_spread(shot) > 0.03


def test_a_demonstration_taught_in_the_page_is_saved(tmp_path):
    """The `tpgp teach` page: the sliders typed into, the buttons clicked and a key pressed in chromium."""
    from robot.scenario import load_scenario
    from robot.teleop import BUTTONS, Teacher
    from robot.visualization import start_meshcat
    from skills import load_demonstrations

    out = tmp_path / "demos.npz"
    lines = []
    teacher = Teacher(load_scenario(), start_meshcat(), out=str(out), realtime=0.0, log=lines.append)
    carton = teacher.station.X_WC().translation()
    goal = carton + [0.0, 0.0, 0.22]
    seen = {}   # what the page's thread may read: Meshcat and the station answer this thread only

    def tick():
        teacher.step()
        seen["tcp"], seen["attractor"] = teacher.station.tcp_pose()[0], teacher.attractor[0].copy()

    def session(page, errors):
        browser.click_button(page, BUTTONS["demonstration"][0])
        _wait(lambda: teacher.recording, 60.0, "the start of the demonstration")
        for name, value in zip("xyz", goal):
            browser.set_slider(page, name, value)
        _wait(lambda: "tcp" in seen and np.linalg.norm(seen["tcp"] - seen["attractor"]) < 0.01
              and np.linalg.norm(seen["attractor"] - goal) < 0.005, 120.0, "the hand's move over the carton")
        page.keyboard.press("Space")   # the gripper button's key
        _wait(lambda: teacher.gripper_command == 0.0, 30.0, "the gripper's close")
        browser.click_button(page, BUTTONS["demonstration"][0])
        _wait(lambda: not teacher.recording, 60.0, "the end of the demonstration")
        return list(errors)

    try:
        errors = browser.drive(teacher, session, tick=tick)
    finally:
        teacher.close()
    assert errors == []
    demos = load_demonstrations(str(out))
    assert len(demos) == 1
    command = demos[0].extras["gripper_command"][:, 0]
    assert command[0] > 0.0 and command[-1] == 0.0   # opened at the start, closed by the key
    assert np.linalg.norm(demos[0].positions[-1, :2] - carton[:2]) < 0.02
