"""The event array layout shared by the camera model, data sets and loaders.

Events are a structured numpy array with fields x, y, t, p, the layout tonic uses:
x, y pixel column and row (uint16), t timestamp in microseconds (int64), p polarity
(int8: +1 ON, -1 OFF). Arrays are sorted by t (stable, ties keep pixel order).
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
