"""Online tracking: refine each frame as it arrives, on the Stage 3 objective, one compile.

`OnlineTracker.push(frame)` slides a window of the last ``online.window`` frames by one,
warm-starts the new frame, runs ``online.steps`` AdamW steps of the offline tracker's window
solver and returns the newest frame's pose with the revised older ones. See docs/ONLINE.md.
"""

from ._frame import OBSERVATIONS, FrameError, OnlineFrame, complete_frame
from ._run import ONLINE_FILE, track_online
from ._sources import (
    STREAM_FORMAT,
    StreamInfo,
    StreamWriter,
    follow_stream,
    read_stream_info,
    sequence_frames,
    sequence_info,
)
from ._tracker import FrameResult, OnlineTracker, PreparedFrame

__all__ = [
    "OBSERVATIONS",
    "ONLINE_FILE",
    "STREAM_FORMAT",
    "FrameError",
    "FrameResult",
    "OnlineFrame",
    "OnlineTracker",
    "PreparedFrame",
    "StreamInfo",
    "StreamWriter",
    "complete_frame",
    "follow_stream",
    "read_stream_info",
    "sequence_frames",
    "sequence_info",
    "track_online",
]
