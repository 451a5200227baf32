"""Write the picture of docs/viewer.md: the viewer in headless Chromium (Playwright).

    python tools/viewer_screenshot.py docs/img/viewer.png
    python tools/viewer_screenshot.py docs/img/viewer_instrument.png --focus instrument
    python tools/viewer_screenshot.py docs/img/viewer_psm_capsules.png dvrk_psm_classic
    python tools/viewer_screenshot.py docs/img/viewer_scene.png --scene examples/two_arms_scene.toml

Needs Debian's chromium (/usr/bin/chromium) and the test extra (playwright). Not a check: the
browser test in tests/viz/test_viewer.py checks what the page shows.
"""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path

import rcmarm
from rcmarm.viz.viewer import Viewer

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(out: Path, model: str | None = None, focus: str = "arm") -> None:
    """The viewer after a target move, the camera on the whole arm or on the instrument."""
    from playwright.sync_api import sync_playwright

    robot = rcmarm.load_robot(model)
    with Viewer(robot, port=_free_port()) as v, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=20_000)
            # the "software WebGL" notice of a GPU-less browser is not part of the viewer
            page.add_style_tag(content=".mantine-Notification-root{display:none!important}")
            q = robot.home.copy()
            a = robot.arm
            if a is not None:  # turn the RCM arm a little, then move the target
                q[[a.roll, a.pitch]] = 0.35, 0.25
                v.set_q(q)
                X = robot.pose(v.q, v.driven_frame)
                X[:3, 3] += [0.03, 0.02, 0.02] if model is None else [0.01, 0.01, 0.0]
                v.set_target(X)
                v.wait_idle(8.0)
            v.focus(focus)
            time.sleep(3.0)
            page.screenshot(path=str(out))
        finally:
            browser.close()


def main_scene(out: Path, scene_file: str, t: float = 0.6) -> None:
    """The scene viewer with the scene simulated for 1.5 s, shown at time ``t`` [s], the
    capsules drawn."""
    from playwright.sync_api import sync_playwright

    from rcmarm.scene import load_scene, simulate_scene
    from rcmarm.viz.scene_viewer import SceneViewer

    scene = load_scene(scene_file)
    result = simulate_scene(scene, max_time=1.5)
    with SceneViewer(scene, port=_free_port(), result=result, capsules=True) as v, \
            sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(v.url)
            page.wait_for_selector("canvas", timeout=20_000)
            page.add_style_tag(content=".mantine-Notification-root{display:none!important}")
            v.set_time(t)
            time.sleep(3.0)
            page.screenshot(path=str(out))
        finally:
            browser.close()


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[2] == "--scene":
        main_scene(Path(sys.argv[1]), sys.argv[3])
    elif len(sys.argv) == 4 and sys.argv[2] == "--focus":
        main(Path(sys.argv[1]), None, sys.argv[3])
    elif len(sys.argv) in (2, 3):
        main(Path(sys.argv[1]), sys.argv[2] if len(sys.argv) == 3 else None)
    else:
        sys.exit("usage: python tools/viewer_screenshot.py OUT.png "
                 "[MODEL | --scene FILE | --focus WHAT]")
