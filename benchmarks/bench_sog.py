"""Sum-of-Gaussians timings: image SoG per 640x480 frame, object SoG from real assets, kNN.

Prints one JSON object (times in milliseconds, minimum and median over repeats; JAX compile
time reported separately from steady state). Real-asset entries are skipped, with a reason,
when ``../shared/assets`` is absent.

    python benchmarks/bench_sog.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from grag_jax.formats import read_gaussian_ply
from grag_jax.sog import (
    build_image_sog,
    gaussian_cloud_from_mesh,
    knn_image_gaussians,
    object_sog_from_gaussians,
    render_object_sog,
)

ASSETS = Path(__file__).resolve().parents[1] / ".." / "shared" / "assets"
H, W = 480, 640


def _times(fn, repeats):
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - t0))
    return {"min_ms": round(min(out), 3), "median_ms": round(float(np.median(out)), 3)}


def _textured_ellipse(seed=0):
    """A 640x480 frame: an ellipse covering ~17% of the image, with a colour gradient, blocky
    texture and sensor-like noise (a natural-image stand-in with a controlled mask)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:H, :W]
    mask = ((xx - 320) / 170.0) ** 2 + ((yy - 240) / 130.0) ** 2 < 1.0
    blocks = rng.uniform(0, 80, (H // 24 + 1, W // 24 + 1, 3))
    texture = np.kron(blocks, np.ones((24, 24, 1)))[:H, :W]
    base = np.stack([xx / W * 170, yy / H * 150, np.full_like(xx, 90.0)], -1)
    rgb = np.clip(base + texture + rng.normal(0, 5, (H, W, 3)), 0, 255).astype(np.uint8)
    return rgb, mask


def _rendered_asset(path: Path):
    """A 640x480 frame of the real donut splat: its object SoG projected at 0.5 m."""
    sog = object_sog_from_gaussians(read_gaussian_ply(path))
    K = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
    c = 0.5 * (np.asarray(sog.means).min(0) + np.asarray(sog.means).max(0))
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # tilt so the ring is seen obliquely
    rgb, alpha = render_object_sog(
        sog, K, np.eye(3), np.zeros(3), R, np.array([0, 0, 0.45]) - R @ c, height=H, width=W
    )
    frame = np.clip(np.rint(255 * (rgb * alpha[..., None] + 0.1 * (1 - alpha[..., None]))), 0,
                    255).astype(np.uint8)  # fmt: skip
    return frame, alpha > 0.5


def bench_image_sog(repeats):
    out = {}
    frames = {"textured_ellipse_640x480": _textured_ellipse()}
    donut = ASSETS / "splats" / "donut_3dgs.ply"
    if donut.is_file():
        frames["rendered_donut_640x480"] = _rendered_asset(donut)
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    frames["worst_case_full_frame_noise_640x480"] = (noise, np.ones((H, W), bool))
    for name, (rgb, mask) in frames.items():
        _, n = build_image_sog(rgb, mask, max_gaussians=8192)
        t = _times(lambda rgb=rgb, mask=mask: build_image_sog(rgb, mask, max_gaussians=8192),
                   repeats)  # fmt: skip
        out[name] = {**t, "leaves": int(n), "mask_pixels": int(mask.sum()),
                     "target_ms": 20.0, "meets_target": t["median_ms"] < 20.0}  # fmt: skip
    return out


def bench_object_sog(repeats):
    out = {}
    donut = ASSETS / "splats" / "donut_3dgs.ply"
    if not donut.is_file():
        return {"skipped": f"real assets not found at {ASSETS}"}
    read = _times(lambda: read_gaussian_ply(donut), max(repeats // 4, 3))
    cloud = read_gaussian_ply(donut)
    fps = _times(lambda: object_sog_from_gaussians(cloud, num_gaussians=2000),
                 max(repeats // 4, 3))  # fmt: skip
    out["donut_read_ply"] = {**read, "gaussians": cloud.num_gaussians}
    out["donut_object_sog_fps_2000"] = {**fps, "gaussians_in": cloud.num_gaussians}
    mug = ASSETS / "ycb" / "025_mug" / "textured.obj"
    if mug.is_file():
        import trimesh

        mesh = trimesh.load(mug, force="mesh")
        t = _times(lambda: gaussian_cloud_from_mesh(mesh, num_gaussians=2000), 3)
        out["ycb_mug_gaussian_cloud_from_mesh_2000"] = {**t, "oversample": 8}
    return out


def bench_knn(repeats):
    out = {}
    rng = np.random.default_rng(2)
    n, k = 2000, 64
    q = jnp.asarray(rng.uniform(0, W, (n, 2)), jnp.float32)
    for m in (256, 512, 1024):
        mu = jnp.asarray(rng.uniform(0, W, (m, 2)), jnp.float32)
        valid = jnp.asarray(np.arange(m) < int(0.7 * m))
        f = jax.jit(lambda q, mu, v: knn_image_gaussians(q, mu, v, k=k))
        t0 = time.perf_counter()
        jax.block_until_ready(f(q, mu, valid))
        compile_ms = 1e3 * (time.perf_counter() - t0)
        t = _times(lambda f=f, mu=mu, valid=valid: jax.block_until_ready(f(q, mu, valid)),
                   repeats)  # fmt: skip
        out[f"N{n}_M{m}_k{k}"] = {**t, "compile_ms": round(compile_ms, 1)}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    result = {
        "benchmark": "sog",
        "units": "milliseconds",
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "jax_backend": jax.default_backend(),
        },  # fmt: skip
        "image_sog": bench_image_sog(args.repeats),
        "object_sog": bench_object_sog(args.repeats),
        "knn": bench_knn(args.repeats),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
