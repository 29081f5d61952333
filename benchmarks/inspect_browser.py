"""Meshcat pages in a real browser: a recorded episode and the live `tpgp inspect`, in Debian's chromium.

    python -m benchmarks.inspect_browser [--skill out/reshelve/skill.pt] [--shots DIR] [--moves 10]

Opens the recording of a short scripted episode and the live inspector in headless chromium
(1280x800) through Playwright, fails on a JavaScript error, checks the scene tree, moves the
carton slider in the page and waits until the rollout drawn in the page changes. Prints JSON:
the inspector's redraw time after a slider move with no browser open (`redraw_ms_no_browser`,
median and max over `--moves` moves, with its parts), the slider-to-redraw latency seen in the
browser (`inspect.latency_ms`; headless chromium renders WebGL on the CPU here, beside the
inspector) and where the screenshots are. `tests/test_browser.py` uses the
same functions.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import statistics
import sys
import tempfile
import threading
import time

CHROMIUM = os.environ.get("TPGP_CHROMIUM", "/usr/bin/chromium")
# headless, no GPU (SwiftShader WebGL), no connections of chromium's own: the machine has no network
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1280, "height": 800}
# the part of the picture the workspace camera puts the table, carton and shelf in (x0, y0, x1, y1)
WORKSPACE_BOX = (300, 150, 980, 700)

_SCENE_PATHS = """() => {
  const out = [];
  const walk = (node, prefix) => {
    for (const [name, child] of Object.entries(node.children || {})) {
      const path = prefix + "/" + name;
      out.push(path);
      walk(child, path);
    }
  };
  walk(window.viewer.scene_tree, "");
  return out;
}"""

# `(path) => body`, where body sees `node`: the scene-tree node at the "/"-separated path (null: none)
def _at_path(body: str) -> str:
    return ("""(path) => { let node = window.viewer.scene_tree;
  for (const part of path.split("/").filter(Boolean)) node = node && node.children ? node.children[part] : undefined;
  if (!node) return null;
""" + body + "}")


_SIGNATURE = _at_path("""  let sig = null;
  node.object.traverse(o => { if (sig === null && o.geometry && o.geometry.attributes.position) {
    const a = o.geometry.attributes.position.array; let s = 0;
    for (let i = 0; i < a.length; i++) s += a[i] * ((i % 7) + 1);
    sig = [a.length, s]; } });
  return sig;""")
_VISIBLE = _at_path("  return node.object.visible;")


def chromium_available() -> bool:
    return os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)


def open_page(playwright, url: str, settle: float = 3.0):
    """(browser, page, errors) with ``url`` loaded; ``errors`` collects JavaScript errors as they come."""
    browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    page = browser.new_page(viewport=VIEWPORT)
    errors = []
    page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    page.on("console", lambda m: errors.append(f"console error: {m.text}") if m.type == "error" else None)
    page.goto(url)
    page.wait_for_function("() => window.viewer && window.viewer.scene_tree", timeout=30_000)
    time.sleep(settle)
    return browser, page, errors


def scene_paths(page) -> list[str]:
    """Every path of the Meshcat scene tree in the page ("/drake/scene/milk_carton", ...)."""
    return page.evaluate(_SCENE_PATHS)


def visible(page, path: str):
    """Whether the object at ``path`` in the page's scene tree is shown (None: no such path)."""
    return page.evaluate(_VISIBLE, path)


def signature(page, path: str):
    """A cheap fingerprint [count, weighted sum] of the vertex positions under ``path`` in the page, or None."""
    return page.evaluate(_SIGNATURE, path)


def _open_controls(page) -> None:
    if page.locator("div.close-button", has_text="Open Controls").count():
        page.locator("div.close-button", has_text="Open Controls").first.click()


def set_slider(page, name: str, value: float) -> None:
    """Type ``value`` into the Meshcat slider labelled ``name`` (opens the controls first)."""
    _open_controls(page)
    label = page.locator("span.property-name", has_text=re.compile(f"^{re.escape(name)}$"))
    box = page.locator("li.cr.number", has=label).locator("input")
    box.fill(f"{value:.4f}")
    box.press("Enter")


def screenshot(page, path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(path))
    return path


def region_spread(png, box=WORKSPACE_BOX) -> float:
    """The standard deviation of the pixel values (0-1) in ``box`` of a PNG: ~0 where it is blank."""
    import matplotlib.image

    img = matplotlib.image.imread(str(png))[..., :3]
    x0, y0, x1, y1 = box
    return float(img[y0:y1, x0:x1].std())


def record_short_episode(path, seconds: float = 0.6) -> pathlib.Path:
    """A Meshcat recording of the station at rest for ``seconds`` (the scene as every recording shows it)."""
    from robot.scenario import load_scenario, sample_configuration
    from robot.station import build_station
    from robot.visualization import EpisodeRecording, draw_goal, start_meshcat

    scenario = load_scenario()
    meshcat = start_meshcat()
    station = build_station(scenario, sample_configuration(0, scenario), meshcat=meshcat)
    draw_goal(meshcat, station)
    with EpisodeRecording(station) as rec:
        station.simulator.AdvanceTo(seconds)
    return rec.save(path)


def look_at(url: str, shot) -> dict:
    """Open ``url``: its JavaScript errors, scene paths, a screenshot and that picture's workspace spread."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser, page, errors = open_page(p, url)
        try:
            paths = scene_paths(page)
            grid = visible(page, "/Grid")
            png = screenshot(page, shot)
        finally:
            browser.close()
    return {"js_errors": list(errors), "paths": paths, "objects": len(paths), "grid_visible": grid, "screenshot": str(png),
            "workspace_spread": region_spread(png)}


def click_button(page, label: str) -> None:
    """Click the Meshcat button labelled ``label`` in the page (opens the controls first)."""
    _open_controls(page)
    name = page.locator("span.property-name", has_text=re.compile(f"^{re.escape(label)}$"))
    page.locator("li.cr.function", has=name).click()


def drive(inspector, fn, period: float = 0.005, tick=None):
    """Run ``fn(page, errors)`` on a browser thread with the page of ``inspector.meshcat`` open, while
    this thread calls ``tick()`` (default ``inspector.poll``; Meshcat answers only the thread that
    made it) every ``period`` s; returns fn's result."""
    from playwright.sync_api import sync_playwright

    box, url = {}, inspector.meshcat.web_url()
    tick = inspector.poll if tick is None else tick

    def browse():
        try:
            with sync_playwright() as p:
                browser, page, errors = open_page(p, url)
                try:
                    box["result"] = fn(page, errors)
                finally:
                    browser.close()
        except BaseException as e:  # noqa: BLE001 - handed to the caller below
            box["error"] = e

    thread = threading.Thread(target=browse, daemon=True)
    thread.start()
    while thread.is_alive():
        tick()
        time.sleep(period)
    if "error" in box:
        raise box["error"]
    return box["result"]


def wait_changed(page, path: str, before, timeout: float = 10.0) -> float:
    """Seconds until the geometry at ``path`` in the page differs from ``before``."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        now = signature(page, path)
        if now is not None and now != before:
            return time.perf_counter() - t0
        time.sleep(0.002)
    raise TimeoutError(f"{path} did not change in the page within {timeout} s of the slider move")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skill", default="out/reshelve/skill.pt")
    parser.add_argument("--shots", default="out/screenshots", help="where the screenshots go (the README's: "
                                                                   "docs/images)")
    parser.add_argument("--moves", type=int, default=10, help="slider moves timed")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if not chromium_available():
        print(f"no chromium at {CHROMIUM}: apt-get install chromium (or set TPGP_CHROMIUM)", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from robot.scenario import load_scenario
    from robot.visualization import start_meshcat
    from skills import load_demonstrations
    from tpgp.reshelving.inspect import SLIDERS, Inspector
    from tpgp.reshelving.skill import ReshelvingSkill

    shots = pathlib.Path(args.shots)
    report = {"chromium": CHROMIUM}
    work = pathlib.Path(tempfile.mkdtemp(prefix="tpgp-browser-"))
    html = record_short_episode(work / "recording.html")
    report["recording"] = look_at(html.resolve().as_uri(), shots / "recording.png")
    skill = ReshelvingSkill.load(args.skill)
    demos_file = skill.info.get("demos_file")
    demos = load_demonstrations(demos_file) if demos_file and os.path.isfile(demos_file) else []
    inspector = Inspector(skill, load_scenario(), demos, meshcat=start_meshcat(), out=str(work / "inspect"))

    # the inspector alone (no browser open): slider set, polled, redrawn
    alone = []
    x0 = inspector.view.configuration.carton_xy[0]
    for k in range(args.moves):
        inspector.set_sliders(carton_xy=(x0 + (0.04 if k % 2 == 0 else 0.0), inspector.view.configuration.carton_xy[1]))
        t0 = time.perf_counter()
        inspector.poll()
        alone.append(1e3 * (time.perf_counter() - t0))
    report["redraw_ms_no_browser"] = {"median": statistics.median(alone), "max": max(alone),
                                      "parts_ms": {k: 1e3 * v for k, v in inspector.view.timings.items()}}

    def moves(page, errors):
        latencies, redraws = [], []
        x0 = inspector.view.configuration.carton_xy[0]
        for k in range(args.moves):
            before = signature(page, "/inspect/rollout/path")
            set_slider(page, SLIDERS[0], x0 + (0.04 if k % 2 == 0 else 0.0))
            latencies.append(1e3 * wait_changed(page, "/inspect/rollout/path", before))
            redraws.append(1e3 * inspector.view.timings["total"])
            time.sleep(0.2)
        return {"js_errors": list(errors), "objects": len(scene_paths(page)),
                "latency_ms": {"median": statistics.median(latencies), "max": max(latencies)},
                "redraw_ms": {"median": statistics.median(redraws), "max": max(redraws)}, "moves": args.moves,
                "screenshot": str(screenshot(page, shots / "inspect.png"))}

    report["inspect"] = drive(inspector, moves)
    report["inspect"]["workspace_spread"] = region_spread(shots / "inspect.png")
    report["recording"].pop("paths")
    text = json.dumps(report, indent=2)
    print(text)
    if args.json:
        pathlib.Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
