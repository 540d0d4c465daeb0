"""The viewer in a real browser: headless Chromium loads the page and draws hand and object.

Chromium is driven through its DevTools protocol: the test waits for the page to connect and
the scene to settle, takes a screenshot, then hides the hand (and then the object) from the
server and checks that the pixels that change are many and of the right colours (the canvas
shows the layers, not a blank page), and that "view from the camera" moves the browser's view.
Skips when Chromium or viser is missing, except in CI (``CI`` set), where a missing browser is
a failure.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")

from grag_jax.viewer import HeadlessChromium, changed_pixels, chromium_path  # noqa: E402

if chromium_path() is None:
    if os.environ.get("CI"):
        pytest.fail("chromium is not installed (.ci/run installs it with apt)", pytrace=False)
    pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_viewer_draws_hand_and_object_in_chromium(small_result):
    from grag_jax.viewer import ViewerApp, load_scene, start_server

    seq, res = small_result
    server = start_server("127.0.0.1", free_port())
    app = ViewerApp(load_scene([res], seq), server)
    try:
        with HeadlessChromium(f"http://127.0.0.1:{server.get_port()}") as browser:
            deadline = time.monotonic() + 30
            while not server.get_clients():
                assert time.monotonic() < deadline, "the page never connected to the viewer"
                time.sleep(0.2)
            # The reference picture is taken after a hide/show cycle of the hand, so that it
            # is the whole scene even when the first picture caught the scene still loading.
            first = browser.settle()
            app.part_toggles["hand"].value = False
            no_hand = browser.settle(unlike=first)
            app.part_toggles["hand"].value = True
            full = browser.settle(unlike=no_hand)
            app.part_toggles["object"].value = False
            no_object = browser.settle(unlike=full)
            app.part_toggles["object"].value = True
            # "View from the camera": the browser's view jumps to the sequence camera.
            client = next(iter(server.get_clients().values()))
            app.look_from_camera(client)
            _, centre = app.camera_pose(app.frame)
            np.testing.assert_allclose(client.camera.position, centre, atol=1e-6)
            from_camera = browser.settle(unlike=full)
    finally:
        app.close()
    hand = changed_pixels(full, no_hand)
    obj = changed_pixels(full, no_object)
    assert hand.sum() > 400, f"only {hand.sum()} hand pixels"
    assert obj.sum() > 400, f"only {obj.sum()} object pixels"
    # The hand is drawn in the result's orange: red well above blue where it was.
    r, g, b = full[hand].astype(int).mean(axis=0)
    assert r > b + 40, (r, g, b)
    # The object's splats carry the asset's own colours, not one flat colour.
    assert full[obj].std(axis=0).mean() > 20
    # From the camera the view is another one: much of the canvas changes.
    assert changed_pixels(from_camera, full).mean() > 0.1


_VIDEO_STATE = (
    "(() => { const v = document.querySelector('video');"
    " return v ? [v.readyState, v.videoWidth, v.videoHeight, v.duration, v.error ? 1 : 0] : null;"
    " })()"
)


def test_overlay_video_plays_in_chromium(small_result, tmp_path):
    pytest.importorskip("av", reason="the viewer extra (PyAV) is not installed")
    from grag_jax.viewer import load_scene, write_overlay_video

    seq, res = small_result
    scene = load_scene([res], seq, with_gt=False, with_metrics=False)
    video = write_overlay_video(scene, tmp_path / "overlay.mp4", progress=False)
    meta = scene.sequence.meta
    with HeadlessChromium(video.resolve().as_uri()) as browser:
        deadline = time.monotonic() + 30
        state = None
        while time.monotonic() < deadline:
            out = browser.call("Runtime.evaluate", expression=_VIDEO_STATE, returnByValue=True)
            state = out["result"].get("value")
            if state and (state[0] >= 2 or state[4]):
                break
            time.sleep(0.25)
    assert state is not None, "chromium showed no video element"
    ready, width, height, duration, error = state
    assert not error and ready >= 2, state  # decoded frames are available
    assert (width, height) == (2 * meta.width, meta.height)
    assert duration == pytest.approx(meta.num_frames / meta.fps, abs=0.11)


def test_closing_removes_the_profile_after_the_helpers_exit():
    """Chromium's helper processes outlive its main process for a moment and keep writing to
    the profile; closing ends the whole process group first, so the removal never races them
    (it did: "Directory not empty" under load)."""
    for _ in range(3):
        with HeadlessChromium("about:blank") as browser:
            profile = Path(browser._profile.name)
            assert profile.is_dir()
            browser.call("Runtime.evaluate", expression="1 + 1")
        assert not profile.exists()
        assert browser.proc.poll() is not None
