"""The sequence driver: sliding windows over whole videos, sequential or parallel, batched.

Windows of ``window.size`` frames start every ``window.stride`` frames (8 and 7: one frame
overlaps). Every window has the same static shape (a short last window is padded with
invalid frames), so a whole sequence, and a whole batch of sequences, compiles once.

*Sequential* (the paper's): window k starts from window k-1's result. The shared frame keeps
the previous window's values (it is frozen: zero gradient) and anchors the smoothness term;
the new frames start from the Stage 1–2 initialisation corrected by the offset that window
k-1 found at the shared frame (rotation left-multiplied, translations added), and the shared
scales are carried over. *Parallel*: every window starts from the initialisation at once
(vmapped in chunks), and the results are reconciled: the shared scales become the median of
the windows' scales, and each overlapping frame the average of its two estimates
(quaternion average for rotations), unless they disagree on the object's rotation by more
than ``window.jump_threshold_deg``: then the frame takes the object pose of the estimate its
neighbours agree with (a flip one window undid and the other kept).

Finished windows are checkpointed (see `CheckpointStore`); an interrupted run resumes and
produces the same result as an uninterrupted one. A tracker with an output folder holds that
folder's lock (`OutputLock`) until `SequenceTracker.release`, refuses a window whose result is
not finite (`WindowDivergedError`) before it is checkpointed, and removes outputs published
by an earlier run with other inputs or settings before it starts (so they are never mixed).

The host-side preprocessing of a window (reading its frames, image SoGs, neighbour tables,
signed distance transforms) depends on the frames only, so it runs ahead in a background
thread while the device solves the current windows (`SequenceTracker.prefetch`); only the
rotation references, which follow the sequential warm start, are filled in when a window's
turn comes.
"""

from __future__ import annotations

import dataclasses
import time
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..config import GragConfig, to_toml
from ..formats import (
    HandObjectState,
    SequenceReader,
    open_sequence,
    published_fingerprint,
    require_valid,
    window_starts,
)
from ..geometry import matrix_to_quat, quat_to_matrix, so3_exp, so3_log
from ..objective import HandVariables, WindowVariables, preprocess_window, window_parameters
from ..runtime import HeapTrimmer
from ..stages import filter_contact
from ._candidates import agreeing_estimate, consensus_frame
from ._checkpoint import (
    CheckpointError,
    CheckpointMismatchError,
    CheckpointStore,
    digests_key,
    input_digests,
)
from ._lock import OutputLock
from ._models import (
    SequenceModels,
    load_sequence_models,
    loss_weights,
    objective_config,
    other_hand_side,
    quadtree_options,
    world_hand,
)
from ._optimise import (
    WINDOW_STATUSES,
    parallel_hand_factors,
    parallel_object_factors,
    sequential_object_factors,
    window_status,
)
from ._output import remove_outputs, remove_temporaries
from ._solve import WindowTask, frame_split, scale_bounds, solve_tasks, stack_tasks, take_rows

__all__ = [
    "MODES",
    "SequenceTracker",
    "SequenceResult",
    "WindowDivergedError",
    "track_sequence",
    "track_sequences",
]

#: Window orders: one after another (the paper's) or all at once (docs/OBJECTIVE.md).
MODES = ("sequential", "parallel")
_PER_FRAME_KEYS = ("object_R", "object_t", "hand_pose", "hand_global_orient", "hand_transl")
#: A hand's per-frame keys; a two-hand window's second hand stores them with ``_OTHER``
#: before them in its checkpoint (``other_hand_pose``...), and its scale as ``other_hand_scale``.
_HAND_KEYS = ("hand_pose", "hand_global_orient", "hand_transl")
_OTHER = "other_"


@dataclasses.dataclass
class SequenceResult:
    """Tracked parameters of a whole sequence (host arrays), in the sequence conventions."""

    state: HandObjectState
    loss_history: np.ndarray
    """(windows, S): per window, the objective before each AdamW step (S = window.steps), or
    before and after an optimistix solve (S = 2); docs/OUTPUT.md."""
    window_starts: np.ndarray
    timings: dict
    window_status: list[str] | None = None
    """What each window's solve did (``WINDOW_STATUSES``): improved, kept its initialisation,
    or diverged and kept its best finite iterate."""
    depth_scale: float = 1.0
    """The factor the depth map was read with (the tracked depths over the map's; 1: taken as
    metric). Sequential mode: the last window's; parallel mode: the median over windows."""
    hand_results: dict[str, HandObjectState] | None = None
    """A two-hand run (``window.hands = "all"`` on a two-hand folder): one state per side,
    each the shared object and that hand (``state`` is the ``hand_side`` one); None when one
    hand was tracked."""


class WindowDivergedError(RuntimeError):
    """A window's optimised values are not finite; the message names the window and loss."""


# Host-side rotation bookkeeping, each one compiled program: dispatched op by op, these
# compiled a few dozen tiny programs per run (seconds on two cores).
@jax.jit
def _carry_orientation(anchor_estimate, anchor_init, new_init):
    """New frames' hand orientations moved by the anchor frame's correction (axis-angle)."""
    correction = so3_exp(anchor_estimate) @ so3_exp(anchor_init).T
    return so3_log(correction @ so3_exp(new_init))


@jax.jit
def _absolute_orientation(delta, orient_ref):
    """Axis-angle orientations ``log(exp(delta) exp(ref))`` of a hand's tangent deltas."""
    return so3_log(so3_exp(delta) @ so3_exp(orient_ref))


@jax.jit
def _quaternions(object_rotation, hand_orientation):
    """Quaternions of object rotation matrices and of hand axis-angle orientations."""
    return matrix_to_quat(object_rotation), matrix_to_quat(so3_exp(hand_orientation))


@jax.jit
def _from_quaternions(object_quat, hand_quat):
    """The inverse of `_quaternions`: rotation matrices and axis-angle orientations."""
    return quat_to_matrix(object_quat), so3_log(quat_to_matrix(hand_quat))


class SequenceTracker:
    """Tracking state of one sequence: current estimates, checkpoints and window inputs."""

    def __init__(
        self,
        sequence: str | Path,
        out: str | Path | None,
        config: GragConfig,
        *,
        mode: str = "sequential",
        restart: bool = False,
        models: SequenceModels | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        require_valid(sequence)
        self.reader: SequenceReader = open_sequence(sequence)
        self.config = config
        self.mode = mode
        self.out = None if out is None else Path(out)
        self.lock: OutputLock | None = None
        self._unlock = None
        if self.out is not None:
            # First, before any work: a second run on this OUT is refused at once.
            self.lock = OutputLock.acquire(self.out)
            # Runs once: on `release` or when the tracker is garbage, whichever comes first.
            self._unlock = weakref.finalize(self, self.lock.release)
        try:
            self._setup(config, mode, restart, models)
        except BaseException:
            self.release()
            raise

    def _setup(self, config, mode, restart, models) -> None:
        self.models = models or load_sequence_models(self.reader, config)
        self.init = self.reader.init()
        self.contact = filter_contact(self.reader.contact, config.terms.contact_filter)
        n = self.reader.num_frames
        self.starts = window_starts(n, config.window.size, config.window.stride)
        self.estimate = {k: np.array(getattr(self.init, k), np.float64) for k in _PER_FRAME_KEYS}
        self.object_scale = float(self.init.object_scale)
        self.hand_scale = float(self.init.hand_scale)
        # The depth map's scale (WindowVariables.depth_scale): metric until a window says.
        self.depth_scale = 1.0
        # A two-hand folder with window.hands = "all": the other hand's view, initialisation,
        # contact flags (filtered like the tracked hand's), estimates and scale.
        self.other_side = other_hand_side(self.reader, config)
        self.other_reader = self.other_init = self.other_contact = self.other_estimate = None
        other_scale = None
        if self.other_side is not None:
            if self.models.other_hand is None:
                raise ValueError(
                    f'{self.reader.root}: window.hands = "all" on a two-hand folder needs the '
                    "models of both hands (load_sequence_models with this config)"
                )
            self.other_reader = self.reader.hand_view(self.other_side)
            self.other_init = self.other_reader.init()
            self.other_contact = filter_contact(
                self.other_reader.contact, config.terms.contact_filter
            )
            self.other_estimate = {
                k: np.array(getattr(self.other_init, k), np.float64) for k in _HAND_KEYS
            }
            other_scale = float(self.other_init.hand_scale)
        self.other_hand_scale = other_scale
        self.bounds = scale_bounds(
            config, self.init.object_scale, self.init.hand_scale, other_scale
        )
        self.histories: dict[int, np.ndarray] = {}
        self.statuses: dict[int, str] = {}
        self._parallel_results: dict[int, dict[str, np.ndarray]] = {}
        self._resumed: list[int] | None = None
        self._prepared: dict[int, Future] = {}
        self._pool: ThreadPoolExecutor | None = None
        self.store = None
        self.run_key: str | None = None
        #: Things the run did on its own that a user should hear of (printed by the CLI).
        self.notes: list[str] = []
        if self.out is not None:
            if self.lock.stale_holder:
                pid = self.lock.stale_holder.get("pid", "?")
                self.notes.append(
                    f"{self.out}: the previous run (pid {pid}) ended without releasing its "
                    "lock (killed?); taken over"
                )
            digests = input_digests(self.reader, to_toml(config), mode)
            self.run_key = digests_key(digests)
            self.store = CheckpointStore(
                self.out / "checkpoints", self.run_key, restart=restart, inputs=digests
            )
            if restart or published_fingerprint(self.out) not in (None, self.run_key):
                remove_outputs(self.out)  # an earlier run's results: never beside this run's
            else:
                remove_temporaries(self.out)

    def release(self) -> None:
        """Release the output folder's lock (also done when the tracker is garbage)."""
        if self._unlock is not None:
            self._unlock()

    @property
    def num_windows(self) -> int:
        return len(self.starts)

    def window_slice(self, k: int) -> slice:
        start = self.starts[k]
        return slice(start, min(start + self.config.window.size, self.reader.num_frames))

    # -- inputs -----------------------------------------------------------------------------
    def _warm_start(self, k: int) -> None:
        """Sequential mode: move the new frames of window k by window k-1's correction.

        The hand's translation and orientation corrections are the shared frame's; its
        articulation starts from the initialisation. The object's is that of the latest frame
        of window k-1 whose correction agrees with most of that window's: a shared frame whose
        initial pose was a flip or a jump (which the pose candidates replaced) has a
        correction of up to 180 degrees that says nothing about the frames after it, and
        carrying it over would turn every later frame of the sequence.
        """
        sl = self.window_slice(k)
        anchor = sl.start
        new = np.arange(anchor + 1, sl.stop)
        if new.size == 0:
            return
        est, init = self.estimate, self.init
        ref = self._object_reference(k)
        d_rot = est["object_R"][ref] @ init.object_R[ref].T
        est["object_R"][new] = d_rot @ init.object_R[new]
        est["object_t"][new] = init.object_t[new] + (est["object_t"][ref] - init.object_t[ref])
        _warm_start_hand(est, init, anchor, new)
        if self.other_side is not None:
            _warm_start_hand(self.other_estimate, self.other_init, anchor, new)

    def _object_reference(self, k: int) -> int:
        """The frame of window k-1 whose object correction window k's new frames take."""
        prev = self.window_slice(k - 1)
        return prev.start + consensus_frame(
            self.estimate["object_R"][prev],
            self.init.object_R[prev],
            self.config.window.jump_threshold_deg,
        )

    def _preprocess(self, k: int, from_init: bool):
        """Window k's preprocessed data with the initialisation's rotation references."""
        sl = self.window_slice(k)
        t = sl.stop - sl.start
        frozen = None if from_init or k == 0 else np.arange(t) == 0
        frames = dataclasses.replace(self.reader.frames(sl.start, t), contact=self.contact[sl])
        other_ref = None
        if self.other_side is not None:
            # The other hand's mask is the frames' other_hand_mask; its joints and contact are
            # its view's (the tracked hand's images are not read twice).
            view = self.other_reader
            conf = view.joints2d_conf[sl]
            frames = {
                **{f.name: getattr(frames, f.name) for f in dataclasses.fields(frames)},
                "other_joints2d": view.joints2d[sl],
                "other_joints2d_conf": conf,
                "other_contact": self.other_contact[sl],
                # A frame with neither a pixel nor a detected joint of the other hand (it left
                # the view, or Stage 1 lost it) is masked out of that hand's terms.
                "other_hand_present": frames.other_hand_mask.any(axis=(1, 2))
                | (conf > 0).any(axis=1),
            }
            other_ref = np.asarray(self.other_init.hand_global_orient, np.float64)[sl]
        return preprocess_window(
            frames,
            np.asarray(self.init.object_R, np.float64)[sl],
            np.asarray(self.init.hand_global_orient, np.float64)[sl],
            window_length=self.config.window.size,
            frozen=frozen,
            max_image_gaussians=self.config.sog.max_image_gaussians,
            num_neighbours=self.config.sog.num_neighbours,
            neighbour_margin=self.config.sog.neighbour_margin,
            quadtree_kwargs=quadtree_options(self.config),
            colour_space=self.config.sog.colour_space,
            other_hand_orient_ref=other_ref,
            dtype=np.dtype(jnp.result_type(float)),
        )

    def prefetch(self, k: int, *, from_init: bool = False) -> None:
        """Start preprocessing window k in the background (no-op if done or out of range)."""
        if not 0 <= k < self.num_windows or k in self._prepared or k in self.histories:
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="grag-prefetch")
        self._prepared[k] = self._pool.submit(self._preprocess, k, from_init)

    def close(self) -> None:
        """Drop pending background preprocessing (finished results are discarded)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._prepared.clear()

    def task(self, k: int, *, from_init: bool = False) -> WindowTask:
        """Window k's inputs. ``from_init``: start from the initialisation (parallel mode)."""
        size = self.config.window.size
        sl = self.window_slice(k)
        t = sl.stop - sl.start
        pending = self._prepared.pop(k, None)
        data = pending.result() if pending is not None else self._preprocess(k, from_init)
        other_src = other_scale = None
        if from_init:
            src = {key: np.asarray(getattr(self.init, key), np.float64) for key in _PER_FRAME_KEYS}
            object_scale, hand_scale = float(self.init.object_scale), float(self.init.hand_scale)
            depth_scale = 1.0
            if self.other_side is not None:
                init = self.other_init
                other_src = {key: np.asarray(getattr(init, key), np.float64) for key in _HAND_KEYS}
                other_scale = float(init.hand_scale)
        else:
            if k > 0:
                self._warm_start(k)
            src = self.estimate
            object_scale, hand_scale = self.object_scale, self.hand_scale
            depth_scale = self.depth_scale
            other_src, other_scale = self.other_estimate, self.other_hand_scale
        pad = lambda a: np.concatenate([a, np.repeat(a[-1:], size - t, axis=0)]) if t < size else a
        if not from_init:
            # The rotation variables are deltas around the warm-started estimate.
            dtype = data.object_rotation_ref.dtype
            data = eqx.tree_at(
                lambda d: (d.object_rotation_ref, d.hand_orient_ref),
                data,
                (
                    jnp.asarray(pad(src["object_R"][sl]), dtype),
                    jnp.asarray(pad(src["hand_global_orient"][sl]), dtype),
                ),
            )
            if other_src is not None:
                data = eqx.tree_at(
                    lambda d: d.other_hand.orient_ref,
                    data,
                    jnp.asarray(pad(other_src["hand_global_orient"][sl]), dtype),
                )
        y0 = WindowVariables.initial(
            pad(src["object_t"][sl]),
            object_scale,
            pad(src["hand_pose"][sl]),
            pad(src["hand_transl"][sl]),
            hand_scale,
            depth_scale=depth_scale,
        )
        if other_src is not None:
            other = HandVariables.initial(
                pad(other_src["hand_pose"][sl]), pad(other_src["hand_transl"][sl]), other_scale
            )
            y0 = dataclasses.replace(y0, other_hand=other)
        return WindowTask(
            y0=y0,
            data=data,
            object_sog=self.models.object_sog,
            object_shape=self.models.object_shape,
            hand_betas=self.models.hand_betas,
            bounds=self.bounds,
            other_hand_betas=self.models.other_hand_betas,
        )

    # -- results ----------------------------------------------------------------------------
    def window_arrays(self, k: int, y: WindowVariables, data, history) -> dict[str, np.ndarray]:
        """Window k's result for its real frames, as stored in its checkpoint."""
        sl = self.window_slice(k)
        t = sl.stop - sl.start
        params = window_parameters(y, data.object_rotation_ref, data.hand_orient_ref)
        out = {key: np.asarray(params[key])[:t] for key in _PER_FRAME_KEYS}
        out["object_scale"] = np.asarray(params["object_scale"])
        out["hand_scale"] = np.asarray(params["hand_scale"])
        out["depth_scale"] = np.asarray(params["depth_scale"])
        if y.other_hand is not None:
            other = y.other_hand
            orient = _absolute_orientation(other.orient, data.other_hand.orient_ref)
            out[_OTHER + "hand_pose"] = np.asarray(other.pose)[:t]
            out[_OTHER + "hand_global_orient"] = np.asarray(orient)[:t]
            out[_OTHER + "hand_transl"] = np.asarray(other.translation)[:t]
            out[_OTHER + "hand_scale"] = np.asarray(other.scale)
        history = np.asarray(history, np.float64)
        status = window_status(history)
        out["status"] = np.asarray(WINDOW_STATUSES.index(status), np.int64)
        # A diverged window keeps its best finite iterate (optimise_window); the steps after
        # the divergence record that iterate's loss, so the history stays finite and the
        # status says what happened.
        if status == "diverged":
            finite = np.isfinite(history)
            best = np.minimum.accumulate(np.where(finite, history, np.inf))
            history = np.where(finite, history, best) if finite.any() else np.zeros_like(history)
        out["loss_history"] = history
        out["start"] = np.asarray(sl.start)
        return out

    def status_of(self, k: int) -> str:
        """What window k's solve did (``WINDOW_STATUSES``)."""
        return self.statuses.get(k) or window_status(self.histories[k])

    def accept(self, k: int, arrays: dict[str, np.ndarray], *, save: bool = True) -> None:
        """Take window k's result into the estimates (and checkpoint it)."""
        sl = self.window_slice(k)
        if int(arrays["start"]) != sl.start:
            raise CheckpointError(
                f"checkpoint of window {k} starts at {int(arrays['start'])}, expected "
                f"{sl.start}; rerun with --restart to discard the checkpoints"
            )
        self._check_finite(k, arrays)
        if self.other_side is not None and _OTHER + "hand_scale" not in arrays:
            raise CheckpointError(
                f"checkpoint of window {k} holds one hand, this run tracks two; rerun with "
                "--restart to discard the checkpoints"
            )
        if self.mode == "sequential":
            for key in _PER_FRAME_KEYS:
                self.estimate[key][sl] = arrays[key]
            self.object_scale = float(arrays["object_scale"])
            self.hand_scale = float(arrays["hand_scale"])
            self.depth_scale = float(arrays["depth_scale"])
            if self.other_side is not None:
                for key in _HAND_KEYS:
                    self.other_estimate[key][sl] = arrays[_OTHER + key]
                self.other_hand_scale = float(arrays[_OTHER + "hand_scale"])
        self.histories[k] = arrays["loss_history"]
        if "status" in arrays:
            self.statuses[k] = WINDOW_STATUSES[int(arrays["status"])]
        if self.mode == "parallel":
            self._parallel_results[k] = arrays
        if save and self.store is not None:
            self.store.save(k, arrays)

    def _check_finite(self, k: int, arrays: dict[str, np.ndarray]) -> None:
        """Refuse window k's result if any value is NaN or infinite (it diverged)."""
        bad = [
            key
            for key, v in arrays.items()
            if np.asarray(v).dtype.kind == "f" and not np.all(np.isfinite(v))
        ]
        if not bad:
            return
        sl = self.window_slice(k)
        history = np.asarray(arrays.get("loss_history", []), np.float64).reshape(-1)
        finite = np.flatnonzero(np.isfinite(history))
        last = (
            f"last finite loss {history[finite[-1]]:.6g} at step {int(finite[-1])}"
            if finite.size
            else "no finite loss"
        )
        raise WindowDivergedError(
            f"{self.reader.root}: window {k} (frames {sl.start}-{sl.stop - 1}) diverged: "
            f"non-finite {', '.join(bad)} ({last}); nothing of it was saved. Lower the "
            "learning rates (--set optimizer.lr_...=...) or check the inputs of those frames; "
            "earlier windows are checkpointed and the same command resumes after them"
        )

    def resume(self) -> list[int]:
        """Load finished windows from checkpoints (sequential: only a leading run of them).

        Reads the checkpoints once; later calls return the same list.
        """
        if self._resumed is not None:
            return self._resumed
        if self.store is None:
            self._resumed = []
            return self._resumed
        done = []
        for k in range(self.num_windows):
            if not self.store.has(k):
                if self.mode == "sequential":
                    break
                continue
            try:
                arrays = self.store.load(k)
                self.accept(k, arrays, save=False)
            except CheckpointMismatchError:
                raise
            except (CheckpointError, WindowDivergedError) as err:
                # A damaged checkpoint is this tracker's own file: redo that window.
                self.store.discard(k)
                self.histories.pop(k, None)
                self._parallel_results.pop(k, None)
                self.notes.append(f"{err}; recomputing window {k}")
                if self.mode == "sequential":
                    break
                continue
            done.append(k)
        self._resumed = done
        return done

    def reconcile(self) -> None:
        """Parallel mode: median scales, overlapping frames averaged between windows."""
        results = self._parallel_results
        # Windows whose solve did not improve (kept their initialisation, or diverged and kept
        # their best finite iterate) take no part where an improved window has a say.
        ok = {k: self.status_of(k) == "improved" for k in results}
        voters = [k for k in results if ok[k]] or list(results)
        self.object_scale = float(np.median([results[k]["object_scale"] for k in voters]))
        self.hand_scale = float(np.median([results[k]["hand_scale"] for k in voters]))
        self.depth_scale = float(np.median([results[k]["depth_scale"] for k in voters]))
        two = self.other_side is not None
        if two:
            scales = [results[k][_OTHER + "hand_scale"] for k in voters]
            self.other_hand_scale = float(np.median(scales))
        covered = np.zeros(self.reader.num_frames, bool)
        for k in results:
            if ok[k]:
                covered[self.window_slice(k)] = True
        n = self.reader.num_frames
        sums = {key: np.zeros_like(self.estimate[key]) for key in _PER_FRAME_KEYS}
        quats = np.zeros((n, 4))
        hand_quats = np.zeros((n, 4))
        # The second hand's sums (its orientation as quaternions).
        widths = {"hand_pose": 45, "hand_global_orient": 4, "hand_transl": 3}
        other_sums = {key: np.zeros((n, widths[key])) for key in _HAND_KEYS}
        counts = np.zeros(n)
        for k in sorted(results):
            sl = self.window_slice(k)
            arr = results[k]
            # A frame an improved window covers is averaged over the improved windows only.
            w = np.where(covered[sl] & (not ok[k]), 0.0, 1.0)[:, None]
            for key in ("object_t", "hand_pose", "hand_transl"):
                sums[key][sl] += w * arr[key]
            q, qh = map(np.asarray, _quaternions(arr["object_R"], arr["hand_global_orient"]))
            pairs = [(quats, q), (hand_quats, qh)]
            if two:
                # The second hand is averaged as the tracked one (its orientation in
                # other_sums["hand_global_orient"], as quaternions).
                for key in ("hand_pose", "hand_transl"):
                    other_sums[key][sl] += w * arr[_OTHER + key]
                orient = arr[_OTHER + "hand_global_orient"]
                qo = np.asarray(_quaternions(arr["object_R"], orient)[1])
                pairs.append((other_sums["hand_global_orient"], qo))
            # Align signs with what is accumulated so far (q and -q are one rotation).
            for acc, qq in pairs:
                sign = np.where(np.sum(acc[sl] * qq, axis=1, keepdims=True) < 0, -1.0, 1.0)
                acc[sl] += w * sign * qq
            counts[sl] += w[:, 0]
        c = counts[:, None]
        for key in ("object_t", "hand_pose", "hand_transl"):
            self.estimate[key] = sums[key] / c
        rot, orient = _from_quaternions(
            quats / np.linalg.norm(quats, axis=1, keepdims=True),
            hand_quats / np.linalg.norm(hand_quats, axis=1, keepdims=True),
        )
        self.estimate["object_R"] = np.asarray(rot)
        self.estimate["hand_global_orient"] = np.asarray(orient)
        if two:
            for key in ("hand_pose", "hand_transl"):
                self.other_estimate[key] = other_sums[key] / c
            qo = other_sums["hand_global_orient"]
            _, other_orient = _from_quaternions(
                quats / np.linalg.norm(quats, axis=1, keepdims=True),
                qo / np.linalg.norm(qo, axis=1, keepdims=True),
            )
            self.other_estimate["hand_global_orient"] = np.asarray(other_orient)
        self._settle_disputed_overlaps(results, ok, covered)

    def _settle_disputed_overlaps(self, results, ok, covered) -> None:
        """A shared frame whose windows disagree on the object's rotation by more than
        ``window.jump_threshold_deg`` (a flip one window undid and the other kept: measured
        on mustard's frame 112, 10 -> 76 cm² averaged) takes the pose of the window whose
        estimate agrees with most of its reconciled neighbours, two on each side
        (`agreeing_estimate`), instead of the average of the two."""
        threshold = self.config.window.jump_threshold_deg
        n = self.reader.num_frames
        members: list[list[tuple[int, int]]] = [[] for _ in range(n)]
        for k in sorted(results):
            sl = self.window_slice(k)
            for i, f in enumerate(range(sl.start, sl.stop)):
                if ok[k] or not covered[f]:  # the frames the averages above used
                    members[f].append((k, i))
        reconciled = self.estimate["object_R"]
        settled = reconciled.copy()
        for f, sources in enumerate(members):
            if len(sources) < 2:
                continue
            rotations = np.stack([results[k]["object_R"][i] for k, i in sources])
            relative = rotations[:, None] @ np.swapaxes(rotations[None], -1, -2)
            cos = (np.trace(relative, axis1=-2, axis2=-1) - 1.0) / 2.0
            if np.min(cos) >= np.cos(np.radians(threshold)):
                continue
            around = [g for g in range(f - 2, f + 3) if g != f and 0 <= g < n]
            k, i = sources[agreeing_estimate(rotations, reconciled[around], threshold)]
            settled[f] = results[k]["object_R"][i]
            self.estimate["object_t"][f] = results[k]["object_t"][i]
        self.estimate["object_R"] = settled

    def _hand_state(self, est, hand, betas, hand_scale) -> HandObjectState:
        """The object's estimate and one hand's (``est``: its per-frame arrays), with the
        hand's 3D joints from ``hand`` (its model) and ``betas``."""
        joints = np.concatenate(
            [
                np.asarray(
                    world_hand(
                        hand,
                        betas,
                        est["hand_pose"][i : i + 256],
                        est["hand_global_orient"][i : i + 256],
                        est["hand_transl"][i : i + 256],
                        hand_scale,
                    ).joints
                )
                for i in range(0, self.reader.num_frames, 256)
            ]
        )
        return HandObjectState(
            object_R=self.estimate["object_R"],
            object_t=self.estimate["object_t"],
            object_scale=self.object_scale,
            hand_pose=est["hand_pose"],
            hand_global_orient=est["hand_global_orient"],
            hand_transl=est["hand_transl"],
            hand_betas=np.asarray(betas, np.float64),
            hand_scale=hand_scale,
            joints3d=joints,
        )

    def result(self, timings: dict) -> SequenceResult:
        """The whole sequence's result, with 3D joints from the hand models (both hands'
        states in ``hand_results`` when the windows modelled two)."""
        m = self.models
        state = self._hand_state(self.estimate, m.hand, m.hand_betas, self.hand_scale)
        hand_results = None
        if self.other_side is not None:
            other = self._hand_state(
                self.other_estimate, m.other_hand, m.other_hand_betas, self.other_hand_scale
            )
            hand_results = {self.reader.meta.hand_side: state, self.other_side: other}
        history = np.stack([self.histories[k] for k in range(self.num_windows)])
        return SequenceResult(
            state=state,
            loss_history=history,
            window_starts=np.asarray(self.starts),
            timings=timings,
            window_status=[self.status_of(k) for k in range(self.num_windows)],
            depth_scale=self.depth_scale,
            hand_results=hand_results,
        )


def _warm_start_hand(est: dict, init: HandObjectState, anchor: int, new: np.ndarray) -> None:
    """A hand's new frames moved by its correction at the shared frame ``anchor`` (see
    `SequenceTracker._warm_start`): translation and orientation carried, articulation from
    the initialisation. ``est``: the hand's per-frame estimates, updated in place."""
    est["hand_transl"][new] = init.hand_transl[new] + (
        est["hand_transl"][anchor] - init.hand_transl[anchor]
    )
    # The articulation is not carried: a finger's correction in one frame says little
    # about the frames after it, and carried over every window's small pull at the
    # truth added up (exact inputs: the articulation drifted 0.03 rad per window).
    est["hand_pose"][new] = init.hand_pose[new]
    est["hand_global_orient"][new] = np.asarray(
        _carry_orientation(
            est["hand_global_orient"][anchor],
            init.hand_global_orient[anchor],
            init.hand_global_orient[new],
        )
    )


def track_sequences(
    trackers: Sequence[SequenceTracker],
    *,
    parallel_chunk: int = 8,
    progress: Callable[[int, int, float], None] | None = None,
    stop_after: int | None = None,
) -> list[SequenceResult] | None:
    """Track several sequences together (one compiled program for all their windows).

    Sequential mode advances all sequences window by window in lockstep (vmapped over the
    sequences); parallel mode solves ``parallel_chunk`` windows (of any sequences) per call.
    ``progress(done, total, loss)`` is called after each solve. ``stop_after`` ends the run
    after that many solves (returns None), which is how tests interrupt a run.
    """
    if not trackers:
        return []
    config = trackers[0].config
    modes = {t.mode for t in trackers}
    if len(modes) != 1:
        raise ValueError("all sequences of a batch must use the same mode")
    mode = modes.pop()
    others = {t.other_side for t in trackers}
    if len(others) != 1:
        raise ValueError(
            "all sequences of a batch must model the same hands (two-hand folders with "
            'window.hands = "all" apart from single-hand ones); track them in separate runs'
        )
    hand = trackers[0].models.hand
    other_hand = trackers[0].models.other_hand
    weights = loss_weights(config)
    ocfg = objective_config(config)
    if ocfg.frame_devices > 1:
        frame_split(ocfg, config.window.size, 1)  # an impossible count: one line, before work
    for t in trackers:
        t.resume()
    total = sum(t.num_windows for t in trackers)
    done = sum(len(t.histories) for t in trackers)
    timings = {"solve_seconds": [], "prepare_seconds": 0.0}
    solves = 0
    t_start = time.perf_counter()

    def run(batch_tasks: list[WindowTask], size: int):
        t0 = time.perf_counter()
        stacked = stack_tasks(batch_tasks, size)
        y, hist = solve_tasks(
            stacked,
            hand,
            weights,
            config,
            ocfg,
            count=len(batch_tasks),
            object_lr_factors=factors,
            hand_lr_factors=hand_factors,
            other_hand=other_hand,
        )
        timings["solve_seconds"].append(time.perf_counter() - t0)
        return stacked, y, hist

    def batches():
        """(windows, batch size) per solve; lazy, so sequential windows see earlier results."""
        if mode == "sequential":
            for k in range(max(t.num_windows for t in trackers)):
                active = [(t, k) for t in trackers if k < t.num_windows and k not in t.histories]
                if active:
                    yield active, len(trackers)
        else:
            pending = [
                (t, k) for t in trackers for k in range(t.num_windows) if k not in t.histories
            ]
            chunk = max(1, parallel_chunk)
            for c in range(0, len(pending), chunk):
                yield pending[c : c + chunk], chunk

    from_init = mode == "parallel"
    # A parallel window makes the whole correction from the initialisation in its own steps;
    # a sequential one continues its predecessor's.
    if from_init:
        factors = parallel_object_factors(config.optimizer)
        hand_factors = parallel_hand_factors(config.optimizer)
    else:
        factors = sequential_object_factors(config.optimizer)
        hand_factors = (1.0, 1.0)
    schedule = batches()
    part_size = next(schedule, None)
    # After the first solve the compiler's heap goes back to the system (about 1 GiB that
    # the allocator would otherwise hold for the whole run), and every half minute what
    # the windows since have freed (benchmarks/bench_memory.py).
    trim_heap = HeapTrimmer()
    try:
        while part_size is not None:
            part, size = part_size
            t0 = time.perf_counter()
            tasks = [t.task(k, from_init=from_init) for t, k in part]
            # Preprocess the windows that follow while this batch is solved. In sequential
            # mode that is window k + 1 of each sequence (its frames do not depend on this
            # solve); in parallel mode the next chunk.
            for t, k in _following(trackers, part, mode, parallel_chunk):
                t.prefetch(k, from_init=from_init)
            timings["prepare_seconds"] += time.perf_counter() - t0
            stacked, y, hist = run(tasks, size)
            for i, (t, k) in enumerate(part):
                yi, di = take_rows((y, stacked.data), np.asarray(i))
                t.accept(k, t.window_arrays(k, yi, di, hist[i]))
            done += len(part)
            solves += 1
            trim_heap()
            if progress is not None:
                progress(done, total, float(np.mean(np.asarray(hist)[: len(part), -1])))
            if stop_after is not None and solves >= stop_after:
                return None
            part_size = next(schedule, None)
    finally:
        for t in trackers:
            t.close()
    if from_init:
        for t in trackers:
            t.reconcile()
    solve = timings["solve_seconds"]
    summary = {
        "total_seconds": time.perf_counter() - t_start,
        "prepare_seconds": timings["prepare_seconds"],
        "first_solve_seconds": solve[0] if solve else 0.0,
        "steady_solve_seconds": float(np.median(solve[1:])) if len(solve) > 1 else None,
        "solves": len(solve),
        "windows": total,
    }
    return [t.result(summary) for t in trackers]


def _following(trackers, part, mode: str, parallel_chunk: int):
    """The (tracker, window) pairs to preprocess while ``part`` is being solved."""
    if mode == "sequential":
        return [(t, k + 1) for t, k in part]
    pending = [(t, k) for t in trackers for k in range(t.num_windows) if k not in t.histories]
    in_part = set((id(t), k) for t, k in part)
    rest = [(t, k) for t, k in pending if (id(t), k) not in in_part]
    return rest[: max(1, parallel_chunk)]


def track_sequence(
    sequence: str | Path,
    out: str | Path | None = None,
    config: GragConfig | None = None,
    *,
    mode: str = "sequential",
    **kwargs,
) -> SequenceResult | None:
    """Track one sequence; see `track_sequences`. Writes nothing when ``out`` is None."""
    config = config or GragConfig()
    tracker = SequenceTracker(
        sequence, out, config, mode=mode, restart=kwargs.pop("restart", False)
    )
    try:
        results = track_sequences([tracker], **kwargs)
    finally:
        tracker.release()
    return None if results is None else results[0]
