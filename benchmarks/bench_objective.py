"""Benchmark: value and gradient of the full Stage 3 objective for one window (CPU, float32).

The window has the paper's sizes: 8 frames, 2000 object Gaussians, 64 neighbours, 1024 valid
image Gaussians per frame, the full hand model, 480 x 640 images. The data is synthetic (an
ellipsoidal object in front of a fixed camera, a hand beside it) and built directly at full
size rather than through the quadtree, so every frame has exactly 1024 image Gaussians.
Prints one JSON object: compile time and the minimum / median steady-state time per
value-and-gradient evaluation (seconds and milliseconds), for the default isotropic
objective and, for comparison, the anisotropic variant.

With ``--frame-devices N`` the CPU is split into N host devices and the window's frames are
spread over them (``terms.frame_devices``; the inputs are placed on every device first, as
the tracker does), to compare against the same command without it.

    python benchmarks/bench_objective.py [--repeats 30] [--frames 8] [--terms]
        [--frame-devices N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def build_window(frames=8, num_object=2000, num_image=1024, k=64, height=480, width=640, seed=0):
    from grag_jax.geometry import so3_exp
    from grag_jax.hand import default_hand, hand_forward
    from grag_jax.objective import (
        LossWeights,
        ObjectiveArgs,
        ObjectiveConfig,
        WindowData,
        WindowVariables,
        build_neighbour_table,
        build_object_shape,
        signed_distance_transform,
    )
    from grag_jax.sog import ImageSoG, ObjectSoG

    rng = np.random.default_rng(seed)
    p = rng.normal(size=(num_object, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    means = p * np.array([0.06, 0.04, 0.03])
    sog = ObjectSoG(
        means=jnp.asarray(means, jnp.float32),
        radii=jnp.full(num_object, 0.004, jnp.float32),
        colors=jnp.asarray(rng.uniform(size=(num_object, 3)), jnp.float32),
    )
    shape = build_object_shape(means, grid_size=40)
    hand = default_hand("right")
    betas = jnp.zeros(10, jnp.float32)
    f = 600.0
    kmat = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    obj_t = np.stack([[0.002 * i, 0.0, 0.45] for i in range(frames)])
    obj_r = np.asarray(so3_exp(jnp.asarray(rng.normal(size=(frames, 3)) * 0.3)))
    hand_orient = np.tile([0.0, 0.0, np.pi / 2], (frames, 1))
    rest = hand_forward(hand, betas, jnp.zeros(45), jnp.asarray(hand_orient[0]), jnp.zeros(3))
    hand_t = obj_t + np.array([0.09, 0.0, 0.02]) - np.asarray(rest.joints[0])
    vv, uu = np.mgrid[0:height, 0:width]
    img_means, img_sig, tables, osdt, hsdt = [], [], [], [], []
    for i in range(frames):
        cam = means @ obj_r[i].T + obj_t[i]
        uv = cam[:, :2] / cam[:, 2:3] * f + kmat[:2, 2]
        lo, hi = uv.min(0), uv.max(0)
        mu = rng.uniform(lo, hi, size=(num_image, 2))
        img_means.append(mu)
        img_sig.append(rng.uniform(2.0, 8.0, num_image))
        tables.append(build_neighbour_table(mu, np.ones(num_image, bool), height, width, k=k))
        centre = 0.5 * (lo + hi)
        rad = 0.5 * (hi - lo)
        osdt.append(
            signed_distance_transform(
                ((uu - centre[0]) / rad[0]) ** 2 + ((vv - centre[1]) / rad[1]) ** 2 <= 1
            )
        )
        hsdt.append(
            signed_distance_transform(
                (np.abs(uu - centre[0] - 90) < 40) & (np.abs(vv - centre[1]) < 80)
            )
        )
    f32 = lambda a: jnp.asarray(np.asarray(a), jnp.float32)
    data = WindowData(
        intrinsics=f32(np.tile(kmat, (frames, 1, 1))),
        rotation_wc=f32(np.tile(np.eye(3), (frames, 1, 1))),
        translation_wc=f32(np.zeros((frames, 3))),
        image_sog=ImageSoG(
            means=f32(img_means),
            sigmas=f32(img_sig),
            colors=f32(rng.uniform(size=(frames, num_image, 3))),
            counts=f32(np.ones((frames, num_image))),
            valid=jnp.ones((frames, num_image), bool),
        ),
        neighbour_table=jnp.asarray(np.stack(tables)),
        object_sdt=f32(osdt),
        hand_sdt=f32(hsdt),
        occluder_mask=jnp.asarray(np.stack(hsdt) < 0),
        mask_pixels=f32(np.full((frames, 2), 1000.0)),
        depth_median=f32(np.tile([0.45, 0.47], (frames, 1))),
        depth_valid=jnp.ones((frames, 2), bool),
        # The object's depth inside its ellipse, the hand's nearer, the background behind.
        depth_map=f32(np.where(np.stack(osdt) < 0, 0.45, np.where(np.stack(hsdt) < 0, 0.42, 0.9))),
        joints2d=f32(rng.uniform(200, 400, size=(frames, 21, 2))),
        joints2d_conf=f32(np.ones((frames, 21))),
        contact=f32(np.ones(frames)),
        valid=jnp.ones(frames, bool),
        frozen=jnp.zeros(frames, bool).at[0].set(True),
        object_rotation_ref=f32(obj_r),
        hand_orient_ref=f32(hand_orient),
    )
    y = WindowVariables.initial(obj_t, 1.0, np.zeros((frames, 45)), hand_t, 1.0, dtype=jnp.float32)
    args = ObjectiveArgs(
        data=data,
        object_sog=sog,
        object_shape=shape,
        hand=hand,
        hand_betas=betas,
        weights=LossWeights(),
        config=ObjectiveConfig(),
    )
    return y, args


def time_value_and_grad(y, args, repeats):
    from grag_jax.objective import stage3_objective

    fn = eqx.filter_jit(eqx.filter_value_and_grad(stage3_objective))
    t0 = time.perf_counter()
    out = fn(y, args)
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(y, args))
        times.append(time.perf_counter() - t0)
    value, grads = out
    finite = bool(np.isfinite(float(value))) and all(
        bool(jnp.all(jnp.isfinite(g))) for g in jax.tree.leaves(grads)
    )
    return {
        "compile_s": round(compile_s, 3),
        "step_min_ms": round(1e3 * min(times), 3),
        "step_median_ms": round(1e3 * float(np.median(times)), 3),
        "finite": finite,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--no-anisotropic", action="store_true")
    parser.add_argument(
        "--terms", action="store_true", help="also time each data term alone (others off)"
    )
    parser.add_argument(
        "--frame-devices", type=int, default=1, help="spread the frames over N host devices"
    )
    ns = parser.parse_args(argv)
    if ns.frame_devices > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        from grag_jax.runtime import use_cpu_devices

        use_cpu_devices(ns.frame_devices)  # before build_window's first computation
    y, args = build_window(frames=ns.frames)
    if ns.frame_devices > 1:
        mesh = Mesh(np.asarray(jax.devices()[: ns.frame_devices]), ("frames",))
        on_all = NamedSharding(mesh, PartitionSpec())
        place = lambda a: jax.device_put(a, on_all) if eqx.is_array(a) else a
        y, args = jax.tree.map(place, (y, args))
        args = args.replace(config=args.config.replace(frame_devices=ns.frame_devices))
    result = {
        "benchmark": "stage3_objective value_and_grad, one window",
        "units": {"compile_s": "s", "step_min_ms": "ms", "step_median_ms": "ms"},
        "frames": ns.frames,
        "object_gaussians": int(args.object_sog.means.shape[0]),
        "image_gaussians_per_frame": int(args.data.image_sog.valid.shape[-1]),
        "neighbours": int(args.data.neighbour_table.shape[-1]),
        "hand_vertices": int(args.hand.v_template.shape[0]),
        "image_size": list(args.data.image_size),
        "dtype": "float32",
        "backend": jax.default_backend(),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "repeats": ns.repeats,
        "frame_devices": ns.frame_devices,
        "isotropic": time_value_and_grad(y, args, ns.repeats),
    }
    if ns.terms:
        switches = ("use_sog", "use_silhouette", "use_depth", "use_joints2d", "use_contact")
        result["term_alone_step_min_ms"] = {}
        for name in switches:
            only = args.config.replace(**{s: s == name for s in switches}, use_smoothness=False)
            timing = time_value_and_grad(y, args.replace(config=only), ns.repeats)
            result["term_alone_step_min_ms"][name[4:]] = timing["step_min_ms"]
    if not ns.no_anisotropic:
        aniso = args.replace(config=args.config.replace(anisotropic=True))
        result["anisotropic"] = time_value_and_grad(y, aniso, ns.repeats)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
