"""The viewer's scene through viser's own API: every layer's nodes, the slider, the panel."""

from __future__ import annotations

import socket

import numpy as np
import pytest

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def app(small_result):
    from grag_jax.viewer import ViewerApp, load_scene, start_server

    seq, res = small_result
    scene = load_scene([res, res], seq)  # the same result twice: compared as two layers
    server = start_server("127.0.0.1", free_port())
    app = ViewerApp(scene, server)
    yield app
    app.close()


def test_every_layer_is_in_the_scene(app):
    names = [la.name for la in app.scene.layers]
    assert len(set(names)) == 4 and names[2:] == ["init", "ground truth"]
    from grag_jax.viewer import layer_key

    scene_api = app.server.scene
    for la in app.scene.layers:
        h = app.nodes[layer_key(la.name)]
        parts = ["group", "hand", "joints", "bones", "object"]
        parts.append("splats" if la.kind == "result" else "points")
        for part in parts:
            node = h[part]
            # The handle is live in viser's scene tree under its layer's group.
            assert scene_api._handle_from_node_name.get(node.name) is node, (la.name, part)
            assert node.name.startswith(h["group"].name)
        assert h["hand"].faces.shape == app.scene.hand_faces.shape
        assert h["group"].visible == (la.kind == "result")
    assert app.camera.image is not None and app.camera.image.shape[:2] == (96, 128)
    assert set(app.layer_toggles) == set(app.nodes)


def test_slider_moves_hand_object_and_numbers(app):
    la = app.scene.layers[0]
    h = app.nodes[next(iter(app.nodes))]
    app.slider.value = 0
    v0 = np.array(h["hand"].vertices)
    text0 = app.numbers.content
    image0 = np.array(app.camera.image)
    app.slider.value = 5
    assert app.frame == 5
    np.testing.assert_allclose(h["hand"].vertices, la.hand_vertices[5], atol=1e-6)
    assert np.abs(np.array(h["hand"].vertices) - v0).max() > 1e-3
    np.testing.assert_allclose(h["object"].position, la.object_t[5], atol=1e-6)
    np.testing.assert_allclose(np.array(h["joints"].points), la.joints[5], atol=1e-6)
    assert app.numbers.content != text0 and "frame 5 / 5" in app.numbers.content
    assert "CD_h" in app.numbers.content and "loss" in app.numbers.content
    assert np.abs(np.array(app.camera.image, float) - image0).max() > 0


def test_play_advances_frames_at_the_fps(app):
    import time

    seen = []
    app.slider.on_update(lambda _: seen.append(int(app.slider.value)))
    app.slider.value = 0
    seen.clear()
    app.fps.value = 20.0
    app.playing.value = True
    time.sleep(0.5)
    app.playing.value = False
    time.sleep(0.1)
    n = app.scene.num_frames
    # About 10 steps in 0.5 s at 20 fps, each one frame on, wrapping after the last frame.
    assert 3 <= len(seen) <= 15, seen
    assert all(b == (a + 1) % n for a, b in zip([0, *seen], seen, strict=False)), seen
    count = len(seen)
    time.sleep(0.2)
    assert len(seen) == count  # paused
    app.fps.value = float(app.scene.fps)


def test_toggles_hide_layers_and_parts(app):
    key = next(k for k, h in app.nodes.items() if "points" in h and "init" in k)
    app.layer_toggles[key].value = True
    assert app.nodes[key]["group"].visible
    app.part_toggles["hand"].value = False
    assert not any(h["hand"].visible for h in app.nodes.values())
    app.part_toggles["hand"].value = True
    app.layer_toggles[key].value = False
    assert not app.nodes[key]["group"].visible and not app.nodes[key]["points"].visible
    app.part_toggles["object"].value = False
    assert not any(h.get("splats", h.get("points")).visible for h in app.nodes.values())
    app.part_toggles["object"].value = True
    shown = [k for k, h in app.nodes.items() if h["hand"].visible]
    assert shown == [k for k, t in app.layer_toggles.items() if t.value] and len(shown) == 2


def test_view_command_serves_and_prints_url(small_result, capsys):
    from grag_jax.cli import main

    seq, res = small_result
    port = free_port()
    assert main(["view", str(res), "--port", str(port), "--exit-after", "0"]) == 0
    out = capsys.readouterr().out
    assert f"viewer: http://127.0.0.1:{port}" in out
    assert "ready in" in out and "layers: tracked, init, ground truth" in out
