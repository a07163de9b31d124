"""Loader for the paper's own CARLA frames (carla-seed: $SNN_DEPLOY_SHARED/carla_seed, MIT licence).

DVS frames are 512x288 RGB PNGs from CARLA's DVS camera: blue (0,0,255) is an ON event, red
(255,0,0) an OFF event, black none. Polarity is decoded from the red and blue channels directly:
the paper's loader negated uint8 values, which wrapped OFF events to +1/255.

Each observation is one accumulated frame, so its events carry the frame's timestamp (from the
file name, HH_MM_SS_micro) and cannot be split into finer time bins.

The RGB lists `rgb_test_in.txt` and `rgb_test_out.txt` are byte-identical copies of `rgb_test.txt`
in the original release, so the RGB in/out split is derived from the folders instead:
N_* (noon weathers) in-domain, S_HR (sunset hard rain) out-of-domain.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image

from dvs_sim.errors import DataError
from dvs_sim.events import make_events
from dvs_sim.source import TrafficLightData, check_modality, check_split

DVS_LISTS = {"train": "train.txt", "test_in": "test_in.txt", "test_out": "test_out.txt"}
RGB_LISTS = {"train": "rgb_train.txt", "test": "rgb_test.txt"}
RGB_FOLDER_WEATHER = {"N_C": "Noon_Clear", "N_Cl": "Noon_Cloudy", "N_SR": "Noon_SoftRain",
                      "N_HR": "Noon_HardRain", "S_HR": "Sunset_HardRain"}
RGB_OUT_OF_DOMAIN_FOLDERS = {"S_HR"}
HEIGHT, WIDTH = 288, 512


def default_root() -> Path:
    """The shared/carla_seed folder: $SNN_DEPLOY_SHARED/carla_seed, else ../shared beside the project."""
    env = os.environ.get("SNN_DEPLOY_SHARED")
    shared = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared"
    return shared / "carla_seed"


def _timestamp_us(path: Path) -> int:
    """'13_34_15_362535.png' -> microseconds since midnight."""
    try:
        hours, minutes, seconds, micros = (int(part) for part in path.stem.split("_"))
    except ValueError as exc:
        raise DataError(f"{path}: file name is not HH_MM_SS_micro.png") from exc
    return ((hours * 60 + minutes) * 60 + seconds) * 1_000_000 + micros


def _read_list(root: Path, name: str) -> list[tuple[Path, Path, int]]:
    path = root / name
    if not path.is_file():
        raise DataError(f"CARLA seed list missing: {path}")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 3 or parts[2] not in ("0", "1"):
            raise DataError(f"{path}:{lineno}: expected 'path1 path2 label(0|1)', got {line!r}")
        rows.append((root / parts[0], root / parts[1], int(parts[2])))
    return rows


@lru_cache(maxsize=512)
def _read_png(path: Path, mode: str) -> np.ndarray:
    if not path.is_file():
        raise DataError(f"CARLA seed frame missing: {path}")
    try:
        with Image.open(path) as image:
            array = np.asarray(image.convert(mode))
    except OSError as exc:
        raise DataError(f"{path}: not a readable PNG ({exc})") from exc
    if array.shape[:2] != (HEIGHT, WIDTH):
        raise DataError(f"{path}: expected {WIDTH}x{HEIGHT} pixels, got {array.shape[1]}x{array.shape[0]}")
    return array


def decode_dvs_frame(rgb: np.ndarray, t_us: int = 0) -> np.ndarray:
    """Events of one CARLA DVS frame: blue pixels ON (+1), red pixels OFF (-1), all at t_us."""
    on = (rgb[..., 2] > 127) & (rgb[..., 0] <= 127)
    off = (rgb[..., 0] > 127) & (rgb[..., 2] <= 127)
    y_on, x_on = np.nonzero(on)
    y_off, x_off = np.nonzero(off)
    x = np.concatenate([x_on, x_off])
    y = np.concatenate([y_on, y_off])
    p = np.concatenate([np.ones(len(x_on), np.int8), -np.ones(len(x_off), np.int8)])
    return make_events(x, y, np.full(len(x), t_us, np.int64), p)


class CarlaSeedData(TrafficLightData):
    """The paper's 60 / 12 / 18 double-frame samples (DVS) and 60 / 30 RGB samples split by folder."""

    name = "carla-seed"
    height = HEIGHT
    width = WIDTH
    has_timestamps = False

    def __init__(self, root: str | Path | None = None) -> None:
        self.root = Path(root) if root is not None else default_root()
        if not self.root.is_dir():
            raise DataError(f"CARLA seed data not found at {self.root} (set SNN_DEPLOY_SHARED to the shared/ folder)")
        self._dvs = {split: _read_list(self.root, name) for split, name in DVS_LISTS.items()}
        rgb_test = _read_list(self.root, RGB_LISTS["test"])
        self._rgb = {
            "train": _read_list(self.root, RGB_LISTS["train"]),
            "test_in": [row for row in rgb_test if row[0].parent.name not in RGB_OUT_OF_DOMAIN_FOLDERS],
            "test_out": [row for row in rgb_test if row[0].parent.name in RGB_OUT_OF_DOMAIN_FOLDERS],
        }

    def _rows(self, split: str, modality: str) -> list[tuple[Path, Path, int]]:
        check_split(split)
        check_modality(modality)
        return (self._dvs if modality == "dvs" else self._rgb)[split]

    def num_samples(self, split: str, modality: str = "dvs") -> int:
        return len(self._rows(split, modality))

    def labels(self, split: str, modality: str = "dvs") -> np.ndarray:
        return np.array([row[2] for row in self._rows(split, modality)], dtype=np.int64)

    def weathers(self, split: str, modality: str = "dvs") -> list[str]:
        if modality == "dvs":
            return [row[0].parent.name.removesuffix("_images") for row in self._rows(split, modality)]
        return [RGB_FOLDER_WEATHER.get(row[0].parent.name, row[0].parent.name) for row in self._rows(split, modality)]

    def events(self, split: str, index: int) -> tuple[np.ndarray, np.ndarray]:
        first, second, _ = self._rows(split, "dvs")[index]
        return (decode_dvs_frame(_read_png(first, "RGB"), _timestamp_us(first)),
                decode_dvs_frame(_read_png(second, "RGB"), _timestamp_us(second)))

    def observation_windows(self, split: str, index: int) -> np.ndarray:
        # One accumulated frame per observation: a 1 us window at the frame's time holds all its events.
        first, second, _ = self._rows(split, "dvs")[index]
        t = np.array([_timestamp_us(first), _timestamp_us(second)], np.int64)
        return np.stack([t, t + 1], axis=1)

    def event_frames(self, split: str, bins_per_observation: int = 1) -> np.ndarray:
        if bins_per_observation != 1:
            return super().event_frames(split, bins_per_observation)  # raises the no-timestamps error
        rows = self._rows(split, "dvs")
        out = np.zeros((len(rows), 2, 2, HEIGHT, WIDTH), np.float32)
        for i, (first, second, _) in enumerate(rows):
            for k, path in enumerate((first, second)):
                rgb = _read_png(path, "RGB")
                out[i, k, 0] = (rgb[..., 2] > 127) & (rgb[..., 0] <= 127)
                out[i, k, 1] = (rgb[..., 0] > 127) & (rgb[..., 2] <= 127)
        return out

    def rgb_frames(self, split: str) -> np.ndarray:
        rows = self._rows(split, "rgb")
        return np.stack([np.stack([_read_png(a, "RGB"), _read_png(b, "RGB")]) for a, b, _ in rows])

    def dvs_polarity_images(self, split: str) -> np.ndarray:
        """int8 [N, 2, H, W] in {-1, 0, +1}: the signed polarity of each observation's frame."""
        frames = self.event_frames(split, 1)
        return (frames[:, :, 0] - frames[:, :, 1]).astype(np.int8)
