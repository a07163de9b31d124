"""The event array layout shared by the camera model, data sets and loaders.

Events are a structured numpy array with fields x, y, t, p: x, y pixel column and row (uint16),
t timestamp in microseconds (int64), p polarity (int8: +1 ON, -1 OFF). Arrays are sorted by t
(stable, ties keep pixel order). Frames are float32 [2, H, W] counts with ON in channel 0.

tonic (the event-data library) names the same fields but takes p in {0, 1} with ON = 1, and its
ToFrame puts polarity p in channel p (ON last). `to_tonic` converts events; with
`tonic.transforms.ToFrame(sensor_size=(W, H, 2), time_window=(t_end - t_start) / bins,
start_time=t_start, end_time=t_end + 1, include_incomplete=True)` tonic bins an observation's
window into bins + 1 frames, the last holding the events at exactly t_end, which our last bin
includes; `from_tonic_frames` folds that frame in and puts ON first, giving exactly
`binned_event_frames` (tests/test_events_tonic.py checks it with tonic itself).
"""

from __future__ import annotations

import numpy as np

EVENT_DTYPE = np.dtype([("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.int8)])


def empty_events() -> np.ndarray:
    return np.zeros(0, dtype=EVENT_DTYPE)


def make_events(x: np.ndarray, y: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Pack field arrays into a time-sorted event array."""
    events = np.empty(len(x), dtype=EVENT_DTYPE)
    events["x"], events["y"], events["t"], events["p"] = x, y, t, p
    order = np.argsort(events["t"], kind="stable")
    return events[order]


def event_frame(events: np.ndarray, height: int, width: int,
                t_start: int | None = None, t_end: int | None = None) -> np.ndarray:
    """Count events per pixel in [t_start, t_end): float32 [2, H, W], channel 0 ON, 1 OFF."""
    if t_start is not None or t_end is not None:
        lo = -np.inf if t_start is None else t_start
        hi = np.inf if t_end is None else t_end
        events = events[(events["t"] >= lo) & (events["t"] < hi)]
    channel = (events["p"] < 0).astype(np.intp)
    flat = channel * (height * width) + events["y"].astype(np.intp) * width + events["x"].astype(np.intp)
    counts = np.bincount(flat, minlength=2 * height * width)
    return counts.reshape(2, height, width).astype(np.float32)


def binned_event_frames(events: np.ndarray, height: int, width: int,
                        t_start: int, t_end: int, bins: int) -> np.ndarray:
    """Split [t_start, t_end) into `bins` equal windows: float32 [bins, 2, H, W] counts.

    Events on the last edge belong to the last bin, so no event inside the window is lost.
    """
    if bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    span = max(int(t_end) - int(t_start), 1)
    inside = events[(events["t"] >= t_start) & (events["t"] <= t_end)]
    b = np.minimum(((inside["t"] - t_start) * bins) // span, bins - 1).astype(np.intp)
    channel = (inside["p"] < 0).astype(np.intp)
    flat = ((b * 2 + channel) * height + inside["y"].astype(np.intp)) * width + inside["x"].astype(np.intp)
    counts = np.bincount(flat, minlength=bins * 2 * height * width)
    return counts.reshape(bins, 2, height, width).astype(np.float32)


def to_tonic(events: np.ndarray) -> np.ndarray:
    """The events in tonic's layout: the same fields, p in {0, 1} with ON = 1."""
    out = np.empty(len(events), dtype=[("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8)])
    out["x"], out["y"], out["t"] = events["x"], events["y"], events["t"]
    out["p"] = events["p"] > 0
    return out


def from_tonic_frames(frames: np.ndarray, bins: int) -> np.ndarray:
    """tonic ToFrame output [bins + 1, 2, H, W] (settings in the module docstring) as our frames
    float32 [bins, 2, H, W]: the end-edge frame added to the last bin, ON moved to channel 0."""
    frames = np.asarray(frames, np.float32)
    if frames.shape[0] != bins + 1:
        raise ValueError(f"expected {bins + 1} tonic frames (include_incomplete=True, end_time=t_end + 1), "
                         f"got {frames.shape[0]}")
    ours = frames[:bins].copy()
    ours[-1] += frames[bins]
    return ours[:, ::-1].copy()
