"""Reader of emulated data-set files (format in docs/dataset_format.md) and `open_data`."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from dvs_sim.errors import DataError
from dvs_sim.events import EVENT_DTYPE
from dvs_sim.generate import FORMAT, FORMAT_VERSION, GeneratorConfig
from dvs_sim.source import SPLITS, TrafficLightData, check_modality, check_split

CARLA_SEED_SPEC = "carla-seed"
REQUIRED = ("events/x", "events/y", "events/t", "events/p", "observations/event_start",
            "observations/event_count", "observations/window", "samples/obs_a", "samples/obs_b",
            "samples/label", "samples/split", "samples/weather")


class EmulatedData(TrafficLightData):
    """An HDF5 file written by `snn-deploy data generate`; DVS and RGB samples are the same samples."""

    has_timestamps = True

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"data file not found: {self.path}")
        try:
            h5 = h5py.File(self.path, "r")
        except OSError as exc:
            raise DataError(f"{self.path}: not a readable HDF5 file ({exc.__class__.__name__})") from exc
        with h5:
            if h5.attrs.get("format") != FORMAT:
                raise DataError(f"{self.path}: not a snn-deploy DVS data set (attribute format="
                                f"{h5.attrs.get('format')!r}, expected {FORMAT!r})")
            if int(h5.attrs.get("version", -1)) != FORMAT_VERSION:
                raise DataError(f"{self.path}: data set format version {h5.attrs.get('version')} "
                                f"is not supported (this reader reads version {FORMAT_VERSION})")
            missing = [name for name in REQUIRED if name not in h5]
            if missing:
                raise DataError(f"{self.path}: corrupt data set, missing {', '.join(missing)}")
            try:
                self.config = GeneratorConfig.from_json(h5.attrs["generator"])
                self.weather_names = json.loads(h5.attrs["weathers"])
                self.height, self.width = int(h5.attrs["height"]), int(h5.attrs["width"])
                self._obs = {k: h5[f"observations/{k}"][()] for k in h5["observations"] if k != "rgb"}
                self._samples = {k: h5[f"samples/{k}"][()] for k in h5["samples"]}
                self._has_rgb = "observations/rgb" in h5
            except (KeyError, ValueError, TypeError, OSError) as exc:
                raise DataError(f"{self.path}: corrupt data set ({exc})") from exc
        self.name = str(self.path)
        self._events: dict[str, np.ndarray] | None = None
        self._index = {s: np.flatnonzero(self._samples["split"] == i) for i, s in enumerate(SPLITS)}

    def _split_index(self, split: str, modality: str = "dvs") -> np.ndarray:
        check_split(split)
        check_modality(modality)
        return self._index[split]

    def _event_columns(self) -> dict[str, np.ndarray]:
        if self._events is None:
            try:
                with h5py.File(self.path, "r") as h5:
                    self._events = {k: h5[f"events/{k}"][()] for k in ("x", "y", "t", "p")}
            except OSError as exc:
                raise DataError(f"{self.path}: corrupt event arrays ({exc})") from exc
        return self._events

    def num_samples(self, split: str, modality: str = "dvs") -> int:
        return int(len(self._split_index(split, modality)))

    def labels(self, split: str, modality: str = "dvs") -> np.ndarray:
        return self._samples["label"][self._split_index(split, modality)].astype(np.int64)

    def weathers(self, split: str, modality: str = "dvs") -> list[str]:
        return [self.weather_names[w] for w in self._samples["weather"][self._split_index(split, modality)]]

    def _observation_events(self, obs: int) -> np.ndarray:
        columns = self._event_columns()
        start = int(self._obs["event_start"][obs])
        stop = start + int(self._obs["event_count"][obs])
        events = np.empty(stop - start, EVENT_DTYPE)
        for name in ("x", "y", "t", "p"):
            events[name] = columns[name][start:stop]
        return events

    def _pair(self, split: str, index: int) -> tuple[int, int]:
        sample = self._split_index(split)[index]
        return int(self._samples["obs_a"][sample]), int(self._samples["obs_b"][sample])

    def events(self, split: str, index: int) -> tuple[np.ndarray, np.ndarray]:
        a, b = self._pair(split, index)
        return self._observation_events(a), self._observation_events(b)

    def observation_windows(self, split: str, index: int) -> np.ndarray:
        a, b = self._pair(split, index)
        return self._obs["window"][[a, b]].astype(np.int64)

    def light_boxes(self, split: str, index: int) -> np.ndarray:
        """int32 [2, 4] (x0, y0, x1, y1) of the traffic light in each observation."""
        a, b = self._pair(split, index)
        return self._obs["light_box"][[a, b]]

    def rgb_pair(self, split: str, index: int) -> np.ndarray | None:
        if not self._has_rgb:
            return None
        a, b = self._pair(split, index)
        with h5py.File(self.path, "r") as h5:
            return np.stack([h5["observations/rgb"][a], h5["observations/rgb"][b]])

    def rgb_frames(self, split: str) -> np.ndarray:
        if not self._has_rgb:
            raise DataError(f"{self.path}: generated without RGB frames (store_rgb was off)")
        idx = self._split_index(split, "rgb")
        pairs = np.stack([self._samples["obs_a"][idx], self._samples["obs_b"][idx]], axis=1)
        wanted = np.unique(pairs)
        with h5py.File(self.path, "r") as h5:
            frames = h5["observations/rgb"][wanted] if len(wanted) else np.zeros(
                (0, self.height, self.width, 3), np.uint8)
        lookup = np.searchsorted(wanted, pairs)
        return frames[lookup]


def open_data(spec: str | Path) -> TrafficLightData:
    """`"carla-seed"` opens the paper's CARLA frames; anything else is an emulated HDF5 file."""
    if str(spec) == CARLA_SEED_SPEC:
        from dvs_sim.carla_seed import CarlaSeedData

        return CarlaSeedData()
    return EmulatedData(spec)
