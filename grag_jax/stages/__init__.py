"""Stages 1-2 without the large models: keyframes, contact flags, flip fixing, temporal guidance.

* `select_keyframes` (Stage 1): saddle-balanced greedy selection on per-frame descriptors,
  with `color_histogram_descriptors` as a model-free descriptor.
* `contact_from_intervals` / `contact_from_masks`: the per-frame contact flag c_t from a VLM's
  time intervals (`parse_hand_contact_intervals`: one answer per hand), or the mask-proximity
  fallback; `filter_contact` removes single-frame
  flickers (a running median).
* `fix_orientation_flips` (Stage 2): the quaternion consistency check that undoes half-turn
  flips in a per-frame object trajectory.
* `temporal_guidance`, `sample_flow`, `sample_sequence` (Stage 2): the temporal spring on the
  velocity of a flow-matching sampler, for any velocity function.
"""

from ._contact import (
    ContactIntervals,
    ContactIntervalsError,
    binary_scores,
    contact_from_intervals,
    contact_from_masks,
    dilate_mask,
    filter_contact,
    load_contact_intervals,
    load_hand_contact_intervals,
    parse_contact_intervals,
    parse_hand_contact_intervals,
)
from ._flips import (
    FLIP_GROUP,
    align_quaternion_signs,
    fix_orientation_flips,
    fix_quaternion_flips,
)
from ._guidance import guided_velocity, sample_flow, sample_sequence, temporal_guidance
from ._keyframes import (
    KeyframeCosts,
    color_histogram_descriptors,
    keyframe_costs,
    select_keyframes,
)

__all__ = [
    "FLIP_GROUP",
    "ContactIntervals",
    "ContactIntervalsError",
    "KeyframeCosts",
    "align_quaternion_signs",
    "binary_scores",
    "color_histogram_descriptors",
    "contact_from_intervals",
    "contact_from_masks",
    "dilate_mask",
    "filter_contact",
    "fix_orientation_flips",
    "fix_quaternion_flips",
    "guided_velocity",
    "keyframe_costs",
    "load_contact_intervals",
    "load_hand_contact_intervals",
    "parse_contact_intervals",
    "parse_hand_contact_intervals",
    "sample_flow",
    "sample_sequence",
    "select_keyframes",
    "temporal_guidance",
]
