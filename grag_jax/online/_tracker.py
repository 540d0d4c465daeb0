"""Online tracking: a sliding window of the last W frames, refined as each frame arrives.

Every :meth:`OnlineTracker.push` is one solve of the offline tracker's window problem, with
the same objective (`grag_jax.objective.stage3_objective`) and the same solver
(`grag_jax.tracker.solve_tasks`: AdamW in ``lax.scan``), only with a window that slides by
one frame and ``online.steps`` steps per frame instead of 100 per window:

- the window holds the newest frame and up to W - 1 older ones; before W frames have
  arrived, the window is padded with invalid frames (as the offline tracker pads the last
  window), so the stream compiles once, on its first frame;
- the newest frame starts from its upstream estimate corrected by the previous frame's
  correction (rotation left-multiplied, translations and articulation added: the offline
  sequential warm start); the older frames start from their current estimates, around which
  the rotation variables are deltas;
- once the window is full its oldest frame is frozen (zero gradient): it has had its W - 1
  refinements, stays as it is until it leaves with the next push, and anchors the smoothness
  term like the frame a sequential window shares with the previous one;
- the two scales are shared by the whole stream and clamped around the upstream ones.

Host preprocessing (image SoG, neighbour table, distance transforms, mask depth medians) is
per frame, so each frame is preprocessed once, when it arrives (:meth:`prepare`), and its
arrays are reused by the W pushes it takes part in; :meth:`run` prepares the next frame in a
background thread while the current one is solved.
"""

from __future__ import annotations

import collections
import dataclasses
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from ..config import GragConfig
from ..formats import GaussianCloud, HandObjectState, read_gaussian_ply
from ..geometry import so3_exp, so3_log
from ..hand import HandModel, hand_forward, load_hand_model
from ..objective import (
    WindowData,
    WindowVariables,
    object_pose,
    pointmap_median_depths,
    preprocess_window,
    signed_distance_transform,
)
from ..runtime import HeapTrimmer
from ..tracker import (
    ScaleBounds,
    WindowTask,
    consensus_frame,
    loss_weights,
    object_models,
    objective_config,
    quadtree_options,
    solve_tasks,
)
from ._frame import OBSERVATIONS, FrameError, OnlineFrame, complete_frame

__all__ = ["FrameResult", "OnlineTracker", "PreparedFrame"]

_PER_FRAME = ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl")
#: Observations whose absence together leaves a frame with no measurement at all.
_IMAGE_OBSERVATIONS = frozenset(OBSERVATIONS) - {"contact"}


@dataclasses.dataclass(frozen=True)
class PreparedFrame:
    """A frame after host preprocessing: its one-frame window data and upstream estimate."""

    index: int
    data: WindowData  # leading axis 1, device arrays
    upstream: dict[str, np.ndarray]
    missing: tuple[str, ...]
    prepare_s: float


@dataclasses.dataclass(frozen=True)
class FrameResult:
    """What one push returns: the newest frame's refined pose and the revised window.

    ``status`` is ``"ok"`` (every observation present), ``"partial"`` (``missing`` lists what
    was absent; those terms were off for this frame) or ``"predicted"`` (no observation: the
    pose is the warm start moved only by smoothness and contact). ``window`` holds the
    revised parameters of every frame in the window, oldest first, ``window_indices`` their
    frame indices (the last is this frame). ``latency_s`` is the frame's own processing
    time, its preprocessing plus its solve (the delay from arrival to result while the
    tracker keeps up with the stream); ``loss`` the objective of this push's window before
    its first and before its last step.
    """

    index: int
    status: str
    missing: tuple[str, ...]
    object_R: np.ndarray
    object_t: np.ndarray
    object_scale: float
    hand_pose: np.ndarray
    hand_global_orient: np.ndarray
    hand_transl: np.ndarray
    hand_scale: float
    joints3d: np.ndarray
    window_indices: np.ndarray
    window: dict[str, np.ndarray]
    loss: tuple[float, float]
    latency_s: float
    prepare_s: float
    solve_s: float

    def to_json(self) -> dict:
        """One JSON-ready record (the newest frame's pose and hand, status and timings)."""
        r = lambda a: np.round(np.asarray(a, np.float64), 7).tolist()
        return {
            "frame": self.index,
            "status": self.status,
            "missing": list(self.missing),
            "object_R": r(self.object_R),
            "object_t": r(self.object_t),
            "object_scale": float(self.object_scale),
            "hand_pose": r(self.hand_pose),
            "hand_global_orient": r(self.hand_global_orient),
            "hand_transl": r(self.hand_transl),
            "hand_scale": float(self.hand_scale),
            "joints3d": r(self.joints3d),
            "window": [int(i) for i in self.window_indices],
            "loss": [float(v) for v in self.loss],
            "latency_s": round(self.latency_s, 6),
            "prepare_s": round(self.prepare_s, 6),
            "solve_s": round(self.solve_s, 6),
        }


@dataclasses.dataclass
class _Slot:
    """One frame in the window: its data, upstream estimate and current estimate."""

    prepared: PreparedFrame
    estimate: dict[str, np.ndarray]


@eqx.filter_jit
def _read_out(y: WindowVariables, data: WindowData, hand, betas):
    """Absolute parameters and world joints of a solved window, in one compiled program.

    The conversion of `grag_jax.objective.window_parameters` (which returns host arrays and
    so cannot run under ``jit``), plus the posed hand's joints; the window's shape never
    changes, so this compiles once.
    """
    y = jax.tree.map(lambda a: a[0], y)
    data = jax.tree.map(lambda a: a[0], data)
    rot, trans, scale = object_pose(y, data.object_rotation_ref)
    orient = so3_log(so3_exp(y.hand_orient) @ so3_exp(data.hand_orient_ref))
    joints = hand_forward(hand, betas, y.hand_pose, orient, y.hand_translation, y.hand_scale)
    params = {
        "object_R": rot,
        "object_t": trans,
        "hand_pose": y.hand_pose,
        "hand_global_orient": orient,
        "hand_transl": y.hand_translation,
    }
    return params, joints.joints, jnp.stack([scale, y.hand_scale, y.depth_scale])


@eqx.filter_jit
def _assemble(frames: tuple[WindowData, ...], flags, estimate: dict, scales):
    """Initial variables and data of a window, with the solver's batch axis of one.

    One compiled program concatenates the frames' device-resident one-frame data (no host
    round trip of the distance transforms and neighbour tables) and sets the validity and
    frozen flags and the rotation references (the current estimates).
    """
    data = jax.tree.map(lambda *xs: jnp.concatenate(xs), *frames)
    data = eqx.tree_at(
        lambda d: (d.valid, d.frozen, d.object_rotation_ref, d.hand_orient_ref),
        data,
        (flags[0], flags[1], estimate["object_R"], estimate["hand_global_orient"]),
    )
    t = flags.shape[1]
    zeros = jnp.zeros((t, 3), scales.dtype)
    y0 = WindowVariables(
        object_rotation=zeros,
        object_translation=estimate["object_t"],
        object_scale=scales[0],
        hand_pose=estimate["hand_pose"],
        hand_orient=zeros,
        hand_translation=estimate["hand_transl"],
        hand_scale=scales[1],
        depth_scale=scales[2],
    )
    return jax.tree.map(lambda a: a[None], (y0, data))


def _status(missing: tuple[str, ...]) -> str:
    if not missing:
        return "ok"
    return "predicted" if _IMAGE_OBSERVATIONS <= set(missing) else "partial"


class OnlineTracker:
    """Stage 3 refinement of a live stream, one frame at a time, with bounded latency.

    ``object_asset`` is the object's Gaussian asset (a 3DGS PLY path or a
    `grag_jax.formats.GaussianCloud`); ``hand_model`` a `grag_jax.hand.HandModel` or a
    ``meta.json`` hand-model name ("procedural", a MANO .pkl, a glTF hand). The shared
    upstream quantities, the hand's shape ``hand_betas`` and the two scales, are given once;
    per-frame ones come with each :class:`OnlineFrame`. The window length is
    ``config.online.window`` and each push runs ``config.online.steps`` AdamW steps with the
    optimiser settings and loss weights of ``config``.
    """

    def __init__(
        self,
        config: GragConfig,
        object_asset: str | Path | GaussianCloud,
        hand_model: HandModel | str,
        *,
        hand_betas,
        object_scale: float,
        hand_scale: float,
        hand_side: str = "right",
        image_size: tuple[int, int] | None = None,
    ):
        if config.optimizer.solver != "adamw":
            raise ValueError(
                f"online tracking runs AdamW steps; optimizer.solver is {config.optimizer.solver!r}"
            )
        self.config = config
        self.window = int(config.online.window)
        cloud = (
            object_asset
            if isinstance(object_asset, GaussianCloud)
            else read_gaussian_ply(object_asset)
        )
        self.object_sog, self.object_shape = object_models(cloud, config)
        self.hand = (
            load_hand_model(hand_model, hand_side) if isinstance(hand_model, str) else hand_model
        )
        dtype = jnp.result_type(float)
        self._dtype = np.dtype(dtype)
        betas = np.asarray(hand_betas, np.float64)
        if betas.shape != (10,):
            raise ValueError(f"OnlineTracker: hand_betas must have shape (10,), got {betas.shape}")
        for name, value in (("object_scale", object_scale), ("hand_scale", hand_scale)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"OnlineTracker: {name} must be positive, got {value!r}")
        self.hand_betas = jnp.asarray(betas, dtype)
        self.object_scale = float(object_scale)
        self.hand_scale = float(hand_scale)
        # The depth map's scale starts metric and is carried from push to push, as the
        # sequential tracker carries it from window to window.
        self.depth_scale = 1.0
        self._initial_scales = (self.object_scale, self.hand_scale, self.depth_scale)
        self.bounds = ScaleBounds.around(
            jnp.asarray(object_scale, dtype), jnp.asarray(hand_scale, dtype), config.optimizer
        )
        # The window solver reads the step count from window.steps (a static number).
        self._solver_config = config.replace(**{"window.steps": config.online.steps})
        # A frame gets only its few pushes' steps: the object's rates are scaled.
        self._object_lr_factors = (config.online.object_lr_factor,) * 3
        self._weights = loss_weights(config)
        self._objective_config = objective_config(config)
        # The per-stream constants, with the batch axis of one task the solver expects.
        one = lambda a: jnp.asarray(a)[None]
        self._constants = jax.tree.map(
            one, (self.object_sog, self.object_shape, self.hand_betas, self.bounds)
        )
        self.image_size = None if image_size is None else (int(image_size[0]), int(image_size[1]))
        self._slots: collections.deque[_Slot] = collections.deque(maxlen=self.window)
        self._final: dict[int, dict[str, np.ndarray]] = {}
        self._histories: list[np.ndarray] = []
        self._starts: list[int] = []
        self._causal: dict[int, dict[str, np.ndarray]] = {}
        self.last_task: WindowTask | None = None
        """The (batched, one-task) solver input of the last push, for inspection and tests."""
        # The C heap's free pages go back to the system after the first solve (the
        # compiler's heap) and now and then during the stream, as in offline tracking.
        self._trim_heap = HeapTrimmer()

    def reset(self) -> None:
        """Forget every frame (a new stream with the same object, hand and settings)."""
        self._slots.clear()
        self._final.clear()
        self._histories.clear()
        self._starts.clear()
        self._causal.clear()
        self.object_scale, self.hand_scale, self.depth_scale = self._initial_scales
        self.last_task = None

    def warm_up(self) -> float:
        """Compile what a stream runs before its first frame arrives; returns the seconds.

        Pushes two observation-free frames (which compile the same programs as real ones:
        shapes, not values, decide) and forgets them. Needs the image size.
        """
        if self.image_size is None:
            raise ValueError("warm_up needs the image size: give OnlineTracker(image_size=...)")
        if self._slots or self._final:
            raise RuntimeError("warm_up is for a tracker that has seen no frame (see reset)")
        h, w = self.image_size
        camera = np.array([[w, 0.0, w / 2], [0.0, w, h / 2], [0.0, 0.0, 1.0]])
        ahead = np.array([0.0, 0.0, 1.0])
        t0 = time.perf_counter()
        for index in (0, 1):
            frame = OnlineFrame(
                index=index,
                K=camera,
                R_wc=np.eye(3),
                t_wc=np.zeros(3),
                object_R=np.eye(3),
                object_t=ahead,
                hand_pose=np.zeros(45),
                hand_global_orient=np.zeros(3),
                hand_transl=ahead,
            )
            # One solve of the first frame compiles what its repeats run.
            self._push(self.prepare(frame), first_frame_solves=1)
        self.state()
        self.reset()
        return time.perf_counter() - t0

    # -- preprocessing ----------------------------------------------------------------------
    def prepare(self, frame: OnlineFrame) -> PreparedFrame:
        """Host preprocessing of one frame; thread-safe (it reads only the configuration).

        Raises `FrameError` for an unusable frame. The first frame fixes the image size
        unless the tracker was given one.
        """
        t0 = time.perf_counter()
        if self.image_size is None:
            rgb = next(
                (a for a in (frame.rgb, frame.object_mask, frame.hand_mask) if a is not None), None
            )
            if rgb is None:
                raise ValueError(
                    f"frame {frame.index}: no image to take the stream's size from; "
                    "give OnlineTracker(image_size=(height, width))"
                )
            self.image_size = tuple(int(s) for s in np.asarray(rgb).shape[:2])
        h, w = self.image_size
        fields, missing = complete_frame(frame, h, w)
        upstream = fields.pop("upstream")
        obj_mask = fields["object_mask"]
        if "rgb" in missing and obj_mask.any():
            # No colours: the image SoG would compare against black. Build it from an empty
            # mask (no SoG term) and keep the mask for the silhouette and the depth median.
            fields = dict(fields, object_mask=np.zeros_like(obj_mask))
        data = preprocess_window(
            fields,
            upstream["object_R"][None],
            upstream["hand_global_orient"][None],
            max_image_gaussians=self.config.sog.max_image_gaussians,
            num_neighbours=self.config.sog.num_neighbours,
            neighbour_margin=self.config.sog.neighbour_margin,
            neighbour_cell=self.config.online.neighbour_cell,
            quadtree_kwargs=quadtree_options(self.config),
            colour_space=self.config.sog.colour_space,
            dtype=self._dtype,
        )
        if fields["object_mask"] is not obj_mask:
            median, ok = pointmap_median_depths(fields["depth"][0], obj_mask[0])
            pixels, medians, valid = (
                np.array(data.mask_pixels),
                np.array(data.depth_median),
                np.array(data.depth_valid),
            )
            pixels[0, 0], medians[0, 0], valid[0, 0] = obj_mask.sum(), median, ok
            data = eqx.tree_at(
                lambda d: (d.object_sdt, d.mask_pixels, d.depth_median, d.depth_valid),
                data,
                tuple(
                    jnp.asarray(a)
                    for a in (
                        signed_distance_transform(obj_mask[0])[None].astype(self._dtype),
                        pixels,
                        medians,
                        valid,
                    )
                ),
            )
        return PreparedFrame(
            index=int(frame.index),
            data=data,
            upstream=upstream,
            missing=missing,
            prepare_s=time.perf_counter() - t0,
        )

    # -- the window -------------------------------------------------------------------------
    def _warm_start(self, new: PreparedFrame) -> dict[str, np.ndarray]:
        """The new frame's start: its upstream estimate moved by the previous correction."""
        up = new.upstream
        if not self._slots:
            return {k: np.array(up[k]) for k in _PER_FRAME}
        prev = self._slots[-1]
        est, pup = prev.estimate, prev.prepared.upstream
        # The object's correction: of the latest frame that agrees with most of the window
        # (not of a frame whose flipped upstream pose the candidates replaced).
        ref = self._slots[
            consensus_frame(
                [s.estimate["object_R"] for s in self._slots],
                [s.prepared.upstream["object_R"] for s in self._slots],
                self.config.window.jump_threshold_deg,
            )
        ]
        ref_est, ref_up = ref.estimate, ref.prepared.upstream
        d_rot = ref_est["object_R"] @ ref_up["object_R"].T
        exp = lambda v: Rotation.from_rotvec(v).as_matrix()
        d_hand = exp(est["hand_global_orient"]) @ exp(pup["hand_global_orient"]).T
        return {
            "object_R": d_rot @ up["object_R"],
            "object_t": up["object_t"] + (ref_est["object_t"] - ref_up["object_t"]),
            "hand_pose": up["hand_pose"] + (est["hand_pose"] - pup["hand_pose"]),
            "hand_global_orient": Rotation.from_matrix(
                d_hand @ exp(up["hand_global_orient"])
            ).as_rotvec(),
            "hand_transl": up["hand_transl"] + (est["hand_transl"] - pup["hand_transl"]),
        }

    def _task(self) -> WindowTask:
        """The current window as a one-task batch of fixed shape (padded, oldest first)."""
        slots = list(self._slots)
        n, size = len(slots), self.window
        order = [*range(n), *([n - 1] * (size - n))]
        est = {k: np.stack([slots[i].estimate[k] for i in order]) for k in _PER_FRAME}
        # A full window's oldest frame is final: frozen, it anchors the smoothness term.
        flags = np.stack([np.arange(size) < n, (np.arange(size) == 0) & (n == size)])
        cast = lambda a: np.asarray(a, self._dtype)
        y0, data = _assemble(
            tuple(slots[i].prepared.data for i in order),
            flags,
            {k: cast(v) for k, v in est.items()},
            cast([self.object_scale, self.hand_scale, self.depth_scale]),
        )
        sog, shape, betas, bounds = self._constants
        return WindowTask(
            y0=y0,
            data=data,
            object_sog=sog,
            object_shape=shape,
            hand_betas=betas,
            bounds=bounds,
        )

    def push(self, frame: OnlineFrame | PreparedFrame) -> FrameResult:
        """Take in the next frame, refine the window, return the newest frame's result."""
        prepared = frame if isinstance(frame, PreparedFrame) else self.prepare(frame)
        return self._push(prepared, self.config.online.first_frame_solves)

    def _push(self, prepared: PreparedFrame, first_frame_solves: int) -> FrameResult:
        t1 = time.perf_counter()
        start = self._warm_start(prepared)
        if len(self._slots) == self.window:
            leaving = self._slots[0]
            self._final[leaving.prepared.index] = leaving.estimate
        self._slots.append(_Slot(prepared=prepared, estimate=start))
        # The stream's first frame carries the upstream's whole error (and the scales'),
        # which the later frames' warm starts inherit: it is solved several times.
        solves = first_frame_solves if not self._histories else 1
        params, joints, first, last, solve_s = self._solve(solves)
        n = len(self._slots)
        indices = np.asarray([s.prepared.index for s in self._slots])
        newest = self._slots[-1].estimate
        self._causal[prepared.index] = dict(newest)
        window = {k: np.asarray(params[k][:n], np.float64) for k in _PER_FRAME}
        window["joints3d"] = joints[:n]
        push_s = time.perf_counter() - t1
        return FrameResult(
            index=prepared.index,
            status=_status(prepared.missing),
            missing=prepared.missing,
            object_R=newest["object_R"],
            object_t=newest["object_t"],
            object_scale=self.object_scale,
            hand_pose=newest["hand_pose"],
            hand_global_orient=newest["hand_global_orient"],
            hand_transl=newest["hand_transl"],
            hand_scale=self.hand_scale,
            joints3d=joints[n - 1],
            window_indices=indices,
            window=window,
            loss=(first, last),
            latency_s=prepared.prepare_s + push_s,
            prepare_s=prepared.prepare_s,
            solve_s=solve_s,
        )

    def _solve(self, solves: int):
        """Solve the current window ``solves`` times in a row, each from the last one's
        estimates; returns the window's parameters and joints, the objective before the
        first and before the last step, and the seconds spent in the solver."""
        histories, solve_s = [], 0.0
        for _ in range(solves):
            task = self._task()
            self.last_task = task
            t_solve = time.perf_counter()
            y, history = solve_tasks(
                task,
                self.hand,
                self._weights,
                self._solver_config,
                self._objective_config,
                object_lr_factors=self._object_lr_factors,
            )
            solve_s += time.perf_counter() - t_solve
            params, joints, scales = jax.device_get(
                _read_out(y, task.data, self.hand, self.hand_betas)
            )
            self.object_scale, self.hand_scale, self.depth_scale = (float(v) for v in scales)
            for i, slot in enumerate(self._slots):
                slot.estimate = {k: np.array(params[k][i], np.float64) for k in _PER_FRAME}
            hist = np.asarray(history)[0]
            histories.append(hist)
            self._histories.append(hist)
            self._starts.append(int(self._slots[0].prepared.index))
        joints = np.asarray(joints, np.float64)
        self._trim_heap()
        return params, joints, float(histories[0][0]), float(histories[-1][-1]), solve_s

    def finish(self) -> None:
        """Refine the last window once the stream has ended (before :meth:`state`).

        A frame is refined by W - 1 pushes before it is frozen; the frames that arrive last
        have had fewer when the stream stops (the newest one). W - 2 more solves of the
        last window give them theirs. The causal estimates are not changed.
        """
        if self._slots and self.window > 2:
            self._solve(self.window - 2)

    def run(
        self,
        frames: Iterable[OnlineFrame],
        *,
        on_error: Callable[[int, Exception], None] | None = None,
    ) -> Iterator[FrameResult]:
        """Push every frame of ``frames`` in turn, preparing the next one in the background.

        Reading the next frame (which may wait for it to appear) and its host preprocessing
        run in a worker thread while the current frame is solved. A frame that cannot be
        used raises `FrameError`; with ``on_error(index_in_stream, error)`` it is reported
        and skipped instead, and the stream goes on.
        """
        source = iter(frames)
        done = object()

        def fetch():
            frame = next(source, done)
            if frame is done:
                return done
            try:
                return self.prepare(frame)
            except FrameError as err:
                return err

        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="grag-online") as pool:
            pending = pool.submit(fetch)
            count = 0
            while True:
                item = pending.result()
                if item is done:
                    return
                pending = pool.submit(fetch)
                if isinstance(item, Exception):
                    if on_error is None:
                        raise item
                    on_error(count, item)
                else:
                    yield self.push(item)
                count += 1

    # -- the whole stream -------------------------------------------------------------------
    def state(self, *, causal: bool = False) -> HandObjectState:
        """Every frame pushed so far: the latest revision of each (``causal``: the estimate
        each frame had when it was the newest, what a live consumer saw)."""
        if causal:
            per = self._causal
        else:
            per = dict(self._final)
            per.update({s.prepared.index: s.estimate for s in self._slots})
        if not per:
            raise ValueError("no frame has been pushed")
        order = sorted(per)
        stacked = {k: np.stack([per[i][k] for i in order]) for k in _PER_FRAME}
        joints = np.concatenate(
            [
                np.asarray(
                    hand_forward(
                        self.hand,
                        self.hand_betas,
                        stacked["hand_pose"][c : c + 256],
                        stacked["hand_global_orient"][c : c + 256],
                        stacked["hand_transl"][c : c + 256],
                        self.hand_scale,
                    ).joints,
                    np.float64,
                )
                for c in range(0, len(order), 256)
            ]
        )
        return HandObjectState(
            object_scale=self.object_scale,
            hand_betas=np.asarray(self.hand_betas, np.float64),
            hand_scale=self.hand_scale,
            joints3d=joints,
            **stacked,
        )

    @property
    def frame_indices(self) -> list[int]:
        """Indices of the frames pushed so far, in order."""
        return sorted(set(self._final) | {s.prepared.index for s in self._slots})

    @property
    def loss_history(self) -> np.ndarray:
        """(pushes, steps) objective before each step of each push."""
        return np.stack(self._histories) if self._histories else np.zeros((0, 0))

    @property
    def window_starts(self) -> np.ndarray:
        """Frame index of the oldest frame of each push's window."""
        return np.asarray(self._starts, np.int64)
