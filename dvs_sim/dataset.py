"""Reader of emulated data-set files (format in docs/dataset_format.md) and `open_data`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import h5py
import numpy as np

from dvs_sim.errors import DataError
from dvs_sim.events import EVENT_DTYPE
from dvs_sim.generate import CONTENT_HASH, FORMAT, FORMAT_VERSION, GeneratorConfig, unchecksummed_digest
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
        try:
            with h5:
                self._read_index(h5)
        except DataError:
            raise
        except (KeyError, ValueError, TypeError, OSError, RuntimeError, AttributeError) as exc:
            raise DataError(f"{self.path}: corrupt data set ({_first_line(exc)})") from None
        self.name = str(self.path)
        self._events: dict[str, np.ndarray] | None = None
        self._index = {s: np.flatnonzero(self._samples["split"] == i) for i, s in enumerate(SPLITS)}

    def _read_index(self, h5: h5py.File) -> None:
        """Attributes, observations and samples (small; events and RGB are read when asked for)."""
        if h5.attrs.get("format") != FORMAT:
            raise DataError(f"{self.path}: not a snn-deploy DVS data set (attribute format="
                            f"{h5.attrs.get('format')!r}, expected {FORMAT!r})")
        if int(h5.attrs.get("version", -1)) != FORMAT_VERSION:
            raise DataError(f"{self.path}: data set format version {h5.attrs.get('version')} "
                            f"is not supported (this reader reads version {FORMAT_VERSION})")
        missing = [name for name in REQUIRED if name not in h5]
        if missing:
            raise DataError(f"{self.path}: corrupt data set, missing {', '.join(missing)}")
        self._check_content(h5)
        self.config = GeneratorConfig.from_json(h5.attrs["generator"])
        self.weather_names = json.loads(h5.attrs["weathers"])
        self.height, self.width = int(h5.attrs["height"]), int(h5.attrs["width"])
        self._obs = {k: h5[f"observations/{k}"][()] for k in h5["observations"] if k != "rgb"}
        self._samples = {k: h5[f"samples/{k}"][()] for k in h5["samples"]}
        self._has_rgb = "observations/rgb" in h5
        # Read (so checksum-verified) though unused here: damage anywhere in the file is reported at once.
        for name in ("split", "weather", "change_time_us"):
            if f"segments/{name}" in h5:
                h5[f"segments/{name}"][()]
        self._check_values({k: h5[f"events/{k}"].shape for k in ("x", "y", "t", "p")},
                           h5["observations/rgb"].shape if self._has_rgb else None)

    def _check_values(self, event_shapes: dict[str, tuple], rgb_shape: tuple | None) -> None:
        """Shapes agree and every index points inside its array, so no read later goes out of range."""
        def bad(what: str) -> DataError:
            return DataError(f"{self.path}: corrupt data set ({what})")

        if not isinstance(self.weather_names, list) or not all(isinstance(w, str) for w in self.weather_names):
            raise bad("attribute weathers is not a list of names")
        if not (0 < self.height <= 1 << 16 and 0 < self.width <= 1 << 16):
            raise bad(f"sensor size {self.width}x{self.height} outside 1..65536")
        n_events = {shape for shape in event_shapes.values()}
        if len(n_events) != 1 or len(next(iter(n_events))) != 1:
            raise bad(f"events/x, y, t, p have shapes {sorted(n_events)}, expected one [E]")
        n_events = next(iter(n_events))[0]
        n_obs = len(self._obs["event_start"])
        expected = {"event_start": (n_obs,), "event_count": (n_obs,), "window": (n_obs, 2)}
        for name, shape in expected.items():
            if self._obs[name].shape != shape or self._obs[name].dtype.kind not in "iu":
                raise bad(f"observations/{name} is {self._obs[name].dtype} {list(self._obs[name].shape)}, "
                          f"expected integers {list(shape)}")
        window = self._obs["window"].astype(np.int64)
        if n_obs and np.any(window[:, 1] <= window[:, 0]):
            raise bad("observations/window holds windows that end before they start")
        start, count = self._obs["event_start"].astype(np.int64), self._obs["event_count"].astype(np.int64)
        if n_obs and (start.min() < 0 or count.min() < 0 or (start + count).max() > n_events):
            raise bad(f"observation event slices leave events/* [0, {n_events})")
        n = len(self._samples["label"])
        for name in ("obs_a", "obs_b", "label", "split", "weather"):
            column = self._samples[name]
            if column.shape != (n,) or column.dtype.kind not in "iu":
                raise bad(f"samples/{name} is {column.dtype} {list(column.shape)}, expected integers [{n}]")
        limits = {"obs_a": n_obs, "obs_b": n_obs, "label": 2, "split": len(SPLITS), "weather": len(self.weather_names)}
        for name, limit in limits.items():
            column = self._samples[name]
            if n and (column.min() < 0 or column.max() >= limit):
                raise bad(f"samples/{name} holds values outside [0, {limit})")
        if rgb_shape is not None and (len(rgb_shape) != 4 or rgb_shape[0] < n_obs
                                      or tuple(rgb_shape[1:]) != (self.height, self.width, 3)):
            raise bad(f"observations/rgb is {list(rgb_shape)}, expected [>= {n_obs}, {self.height}, {self.width}, 3]")

    def _check_content(self, h5: h5py.File) -> None:
        """What HDF5's checksums do not cover, against the digest the writer stored; older files get a note."""
        if CONTENT_HASH not in h5.attrs:
            print(f"note: {self.path} carries no checksums (written before they were added): damage inside "
                  f"it cannot be detected; generate it again to add them", file=sys.stderr)
            return
        stored = h5.attrs[CONTENT_HASH]
        stored = stored.decode("ascii", "replace") if isinstance(stored, bytes) else str(stored)
        if stored != unchecksummed_digest(h5):
            raise DataError(f"{self.path}: attributes or scene parameters differ from what was written "
                            f"(sha256 mismatch): damaged; generate it again")

    def _read(self, what: str, read):
        """read(h5) on a freshly opened file; HDF5's checksum and format errors become one DataError line."""
        try:
            with h5py.File(self.path, "r") as h5:
                return read(h5)
        except (OSError, KeyError, ValueError, TypeError) as exc:
            raise DataError(f"{self.path}: corrupt {what} ({_first_line(exc)})") from None

    def _split_index(self, split: str, modality: str = "dvs") -> np.ndarray:
        check_split(split)
        check_modality(modality)
        return self._index[split]

    def _event_columns(self) -> dict[str, np.ndarray]:
        if self._events is None:
            events = self._read("event arrays", lambda h5: {k: h5[f"events/{k}"][()] for k in ("x", "y", "t", "p")})
            kinds = {k: v.dtype.kind for k, v in events.items()}
            if any(kind not in "iu" for kind in kinds.values()):
                raise DataError(f"{self.path}: corrupt event arrays (types {kinds}, expected integers)")
            if len(events["x"]) and (events["x"].min() < 0 or events["x"].max() >= self.width
                                     or events["y"].min() < 0 or events["y"].max() >= self.height
                                     or not np.isin(events["p"], (-1, 1)).all()):
                raise DataError(f"{self.path}: corrupt event arrays (x, y outside the {self.width}x{self.height} "
                                f"sensor or p not +-1)")
            self._events = events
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
        return self._read("RGB frames", lambda h5: np.stack([h5["observations/rgb"][a], h5["observations/rgb"][b]]))

    def rgb_frames(self, split: str) -> np.ndarray:
        if not self._has_rgb:
            raise DataError(f"{self.path}: generated without RGB frames (store_rgb was off)")
        idx = self._split_index(split, "rgb")
        pairs = np.stack([self._samples["obs_a"][idx], self._samples["obs_b"][idx]], axis=1)
        wanted = np.unique(pairs)
        frames = self._read("RGB frames", lambda h5: h5["observations/rgb"][wanted]) if len(wanted) else np.zeros(
            (0, self.height, self.width, 3), np.uint8)
        lookup = np.searchsorted(wanted, pairs)
        return frames[lookup]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__


def open_data(spec: str | Path) -> TrafficLightData:
    """`"carla-seed"` opens the paper's CARLA frames; anything else is an emulated HDF5 file."""
    if str(spec) == CARLA_SEED_SPEC:
        from dvs_sim.carla_seed import CarlaSeedData

        return CarlaSeedData()
    return EmulatedData(spec)
