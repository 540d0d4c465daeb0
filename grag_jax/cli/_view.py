"""``grag-jax view``: results in a 3D viewer in the browser (viser), or as a Rerun recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._cache import add_compile_cache_option, apply_compile_cache


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "view",
        help="interactive 3D viewer of results in the browser (or a Rerun .rrd recording)",
        description=(
            "Serve an interactive 3D viewer of RESULT(s) on a local port and print its URL: the "
            "posed hand mesh, the object's Gaussian splats posed by the tracked pose and scale, "
            "the camera frustum with the input frame, the 21 joints, and the initialisation and "
            "ground truth as toggleable layers; a frame slider, playback at the sequence's fps, "
            "a view from the camera and per-frame numbers. Several RESULTs of one sequence are "
            "compared as layers. With --rrd, write the same layers as a Rerun recording and "
            "exit. Needs the viewer extra: pip install 'grag_jax[viewer]'."
        ),
    )
    parser.add_argument(
        "results", nargs="+", type=Path, metavar="RESULT", help="result folder(s) or result.npz"
    )
    parser.add_argument(
        "--seq",
        type=Path,
        default=None,
        help="the sequence folder (default: the one named in RESULT/result.json)",
    )
    parser.add_argument("--port", type=int, default=8080, help="HTTP port (default 8080)")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; 0.0.0.0 to share on the network)",
    )
    parser.add_argument(
        "--rrd", type=Path, default=None, help="write a Rerun recording here instead of serving"
    )
    parser.add_argument("--no-init", action="store_true", help="leave out the initialisation")
    parser.add_argument("--no-gt", action="store_true", help="leave out the ground truth")
    parser.add_argument(
        "--exit-after",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop serving after this many seconds (default: until Ctrl-C)",
    )
    add_compile_cache_option(parser)
    parser.set_defaults(func=run)


def _missing(module: str) -> str | None:
    import importlib.util

    if importlib.util.find_spec(module) is None:
        return (
            f"view: the Python package '{module}' is not installed; install the viewer extra: "
            "pip install 'grag_jax[viewer]'"
        )
    return None


def run(args: argparse.Namespace) -> int:
    import threading
    import time

    need = "rerun" if args.rrd is not None else "viser"
    problem = _missing(need)
    if problem:
        print(problem)
        return 1
    from ..viewer import (
        ViewerApp,
        ViewerInputError,
        add_metrics,
        load_scene,
        start_server,
        write_recording,
    )

    t0 = time.perf_counter()
    load = dict(with_init=not args.no_init, with_gt=not args.no_gt)
    if args.rrd is not None:
        apply_compile_cache(args)
        try:
            scene = load_scene(args.results, args.seq, **load)
        except ViewerInputError as err:
            print(f"view: {err}")
            return 1
        out = write_recording(scene, args.rrd)
        print(
            f"wrote {out} ({scene.num_frames} frames, layers: "
            f"{', '.join(la.name for la in scene.layers)}); open it with: rerun {out}"
        )
        return 0

    try:
        server = start_server(args.host, args.port)
    except OSError as err:
        print(f"view: cannot listen on {args.host}:{args.port} ({err})")
        return 1
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "") else args.host
    print(f"viewer: http://{shown}:{server.get_port()}  (Ctrl-C to stop)", flush=True)
    loading = server.gui.add_markdown("**loading the result…**")
    apply_compile_cache(args)
    try:
        # The ground-truth errors come a moment later, so the scene appears first.
        scene = load_scene(args.results, args.seq, with_metrics=False, **load)
    except ViewerInputError as err:
        server.stop()
        print(f"view: {err}")
        return 1
    app = ViewerApp(scene, server, loading=loading)
    print(
        f"ready in {time.perf_counter() - t0:.1f} s: {scene.num_frames} frames, layers: "
        f"{', '.join(la.name for la in scene.layers)}",
        flush=True,
    )

    def numbers() -> None:
        try:
            add_metrics(scene)
            if not app.closed:
                app.refresh_numbers()
        except Exception as err:  # the viewer stays useful without the error columns
            if not app.closed:
                print(f"view: per-frame errors unavailable ({err})")

    threading.Thread(target=numbers, daemon=True).start()
    try:
        if args.exit_after is not None:
            time.sleep(args.exit_after)
        else:
            while True:
                time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
    return 0
