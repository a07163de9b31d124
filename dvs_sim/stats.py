"""Statistics of a data source: sizes, event counts, polarity balance, events on the light."""

from __future__ import annotations

import numpy as np

from dvs_sim.source import SPLITS, TrafficLightData


def dataset_statistics(data: TrafficLightData) -> dict:
    """Per split: samples per label, events per sample and per pixel per observation, ON share,
    and (where the source knows where the light is) the share of events inside the light's box
    on observations at which it changed."""
    out: dict = {"source": data.name, "width": data.width, "height": data.height, "splits": {}}
    pixels = data.width * data.height
    boxes = getattr(data, "light_boxes", None)
    for split in SPLITS:
        labels = data.labels(split)
        n = len(labels)
        counts = np.zeros((n, 2), np.int64)
        on = np.zeros(n, np.int64)
        in_box = []
        for i in range(n):
            ev = data.events(split, i)
            counts[i] = [len(ev[0]), len(ev[1])]
            on[i] = int((ev[0]["p"] > 0).sum() + (ev[1]["p"] > 0).sum())
            if boxes is not None and labels[i] == 1:
                x0, y0, x1, y1 = boxes(split, i)[1]
                e = ev[1]
                inside = (e["x"] >= x0) & (e["x"] < x1) & (e["y"] >= y0) & (e["y"] < y1)
                in_box.append(float(inside.mean()) if len(e) else 0.0)
        total = counts.sum(axis=1)
        stats = {
            "samples": int(n), "drive": int(labels.sum()), "stop": int(n - labels.sum()),
            "dvs_rgb_samples": int(data.num_samples(split, "rgb")),
            "events_per_sample_mean": float(total.mean()) if n else 0.0,
            "events_per_sample_median": float(np.median(total)) if n else 0.0,
            "events_per_pixel_per_observation": float(counts.mean() / pixels) if n else 0.0,
            "on_fraction": float(on.sum() / max(total.sum(), 1)),
            "on_off_ratio": float(on.sum() / max(total.sum() - on.sum(), 1)),
        }
        if boxes is not None:
            stats["light_box_event_share_on_change"] = float(np.mean(in_box)) if in_box else None
        out["splits"][split] = stats
    return out
