"""``grag-jax sog-preview``: pictures of an image SoG and of an object SoG under a pose."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sog-preview",
        help="write PNGs of an image SoG (quadtree, rasterised) and a projected object SoG",
        description=(
            "Object SoG: load a 3DGS PLY (or a mesh, e.g. a YCB textured.obj), farthest-point "
            "sample it and render it projected under a pose (object_sog.png). Image SoG: "
            "build the quadtree SoG of --image inside --mask, or of that rendering when no "
            "image is given, and write frame | quadtree leaves | rasterised SoG (image_sog.png). "
            "With --sequence: the frame's image SoG, and the sequence's object SoG projected "
            "under its initial (or ground-truth) pose over the frame."
        ),
    )
    p.add_argument("--asset", type=Path, help="3DGS .ply, or a mesh file trimesh can load")
    p.add_argument("--image", type=Path, help="RGB frame (PNG/JPEG)")
    p.add_argument("--mask", type=Path, help="object mask image, nonzero = object")
    p.add_argument("--sequence", type=Path, help="sequence folder (docs/FORMAT.md)")
    p.add_argument("--frame", type=int, default=0, help="frame index with --sequence")
    p.add_argument(
        "--ground-truth",
        action="store_true",
        help="with --sequence, project under the ground-truth pose instead of the initial one",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--width", type=int, default=640, help="picture width in pixels for --asset (default 640)"
    )
    p.add_argument(
        "--height", type=int, default=480, help="picture height in pixels for --asset (default 480)"
    )
    p.add_argument("--num-gaussians", type=int, default=2000, help="object SoG size")
    p.add_argument("--gamma", type=float, default=1.75, help="object SoG radius factor")
    p.add_argument("--max-gaussians", type=int, default=1024, help="image SoG capacity")
    p.add_argument(
        "--rotation",
        type=float,
        nargs=3,
        default=(-110.0, 0.0, 20.0),
        metavar=("RX", "RY", "RZ"),
        help="object rotation as an axis-angle vector in degrees (camera frame)",
    )
    p.add_argument(
        "--fill", type=float, default=0.35, help="object radius as a fraction of the image size"
    )
    p.set_defaults(func=run)


def _load_object_sog(path: Path, num_gaussians: int, gamma: float):
    from ..formats import read_gaussian_ply
    from ..sog import object_sog_from_gaussians, object_sog_from_mesh

    if path.suffix.lower() == ".ply":
        with open(path, "rb") as fh:
            head = fh.read(4096)
        if b"f_dc_0" in head:
            return object_sog_from_gaussians(
                read_gaussian_ply(path), num_gaussians=num_gaussians, gamma=gamma
            )
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    return object_sog_from_mesh(mesh, num_gaussians=num_gaussians, gamma=gamma)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from ..geometry import make_intrinsics, so3_exp
    from ..sog import build_image_sog, image_sog_panel, quadtree_leaves, render_object_sog

    if args.sequence is not None:
        return _run_sequence(args)
    if args.asset is None and (args.image is None or args.mask is None):
        print("sog-preview: give --sequence, --asset, or both --image and --mask")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    summary: dict = {}
    frame = mask = None
    if args.asset is not None:
        sog = _load_object_sog(args.asset, args.num_gaussians, args.gamma)
        means = np.asarray(sog.means, np.float64)
        centre = 0.5 * (means.min(0) + means.max(0))
        radius = float(np.linalg.norm(means - centre, axis=1).max())
        f = 1.2 * max(args.width, args.height)
        K = make_intrinsics(f, f, (args.width - 1) / 2, (args.height - 1) / 2)
        distance = f * radius / (args.fill * min(args.width, args.height))
        R = np.asarray(so3_exp(np.deg2rad(np.asarray(args.rotation, np.float64))))
        t = np.array([0.0, 0.0, distance]) - R @ centre
        rgb, alpha = render_object_sog(
            sog, K, np.eye(3), np.zeros(3), R, t, 1.0, height=args.height, width=args.width
        )
        bg = 0.12
        composite = rgb * alpha[..., None] + bg * (1 - alpha[..., None])
        frame = np.clip(np.rint(composite * 255), 0, 255).astype(np.uint8)
        mask = alpha > 0.5
        path = args.out / "object_sog.png"
        cv2.imwrite(str(path), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        summary.update(
            object_sog=str(path),
            object_gaussians=sog.num_gaussians,
            median_radius_m=float(np.median(np.asarray(sog.radii))),
            camera_distance_m=distance,
        )
    if args.image is not None and args.mask is not None:
        bgr = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
        m = cv2.imread(str(args.mask), cv2.IMREAD_GRAYSCALE)
        if bgr is None or m is None:
            bad = args.image if bgr is None else args.mask
            print(f"sog-preview: cannot read image {bad}")
            return 2
        frame = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        mask = m > 0
    leaves = quadtree_leaves(frame, mask)
    image_sog, n = build_image_sog(frame, mask, max_gaussians=max(args.max_gaussians, len(leaves)))
    panel = image_sog_panel(frame, leaves, image_sog)
    path = args.out / "image_sog.png"
    cv2.imwrite(str(path), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
    summary.update(
        image_sog=str(path),
        image_gaussians=n,
        image_capacity=args.max_gaussians,
        overflow=n > args.max_gaussians,
        mask_pixels=int(mask.sum()),
    )
    print(json.dumps(summary, indent=2))
    return 0


def _run_sequence(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from ..formats import open_sequence
    from ..sog import build_image_sog, image_sog_panel, quadtree_leaves, render_object_sog

    reader = open_sequence(args.sequence)
    if not 0 <= args.frame < reader.num_frames:
        print(f"sog-preview: --frame {args.frame} outside 0..{reader.num_frames - 1}")
        return 2
    batch = reader.frames(args.frame, 1)
    frame, mask = batch.rgb[0], batch.object_mask[0]
    state = reader.ground_truth() if args.ground_truth else reader.init()
    if state is None:
        print(f"sog-preview: {args.sequence} has no ground truth")
        return 2
    sog = _load_object_sog(reader.gaussians_path, args.num_gaussians, args.gamma)
    args.out.mkdir(parents=True, exist_ok=True)
    h, w = frame.shape[:2]
    rgb, alpha = render_object_sog(
        sog,
        batch.K[0],
        batch.R_wc[0],
        batch.t_wc[0],
        state.object_R[args.frame],
        state.object_t[args.frame],
        state.object_scale,
        height=h,
        width=w,
    )
    over = frame / 255.0 * (1 - 0.7 * alpha[..., None]) + 0.7 * alpha[..., None] * rgb
    alone = rgb * alpha[..., None] + 0.12 * (1 - alpha[..., None])
    picture = np.clip(np.rint(np.concatenate([over, alone], axis=1) * 255), 0, 255)
    obj_path = args.out / "object_sog.png"
    cv2.imwrite(str(obj_path), cv2.cvtColor(picture.astype(np.uint8), cv2.COLOR_RGB2BGR))
    leaves = quadtree_leaves(frame, mask)
    image_sog, n = build_image_sog(frame, mask, max_gaussians=max(args.max_gaussians, len(leaves)))
    img_path = args.out / "image_sog.png"
    panel = image_sog_panel(frame, leaves, image_sog)
    cv2.imwrite(str(img_path), cv2.cvtColor(panel, cv2.COLOR_RGB2BGR))
    summary = {
        "sequence": str(args.sequence),
        "frame": args.frame,
        "pose": "ground_truth" if args.ground_truth else "init",
        "object_sog": str(obj_path),
        "object_gaussians": sog.num_gaussians,
        "image_sog": str(img_path),
        "image_gaussians": n,
        "image_capacity": args.max_gaussians,
        "overflow": n > args.max_gaussians,
        "mask_pixels": int(mask.sum()),
    }
    print(json.dumps(summary, indent=2))
    return 0
