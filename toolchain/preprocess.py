"""From a data source to network input: crop, downsample, encode (numpy only, no torch).

Training, evaluation and the hardware `simulate` command all call `prepare_dvs`, so a chip
simulation sees exactly the tensor the network was trained on. Every choice is recorded in
a `data_config` dict that travels inside the checkpoint:

    {"source": "carla-seed" | path, "crop": "right-half" | "none", "downsample": k,
     "bins_per_observation": b, "timesteps": 2 * b, "encoding": "counts" | "binary" | "rgb",
     "modality": "dvs" | "rgb", "height": h, "width": w}

Layouts: DVS input float32 [N, T, 2, h, w] (channel 0 ON, 1 OFF; the first observation's bins
first); RGB input float32 [N, 2, 3, h, w] in [0, 1]. The traffic lights of right-hand traffic
sit in the right half of the image (the paper's crop).
"""

from __future__ import annotations

import numpy as np

from toolchain.errors import ToolchainError

CROPS: tuple[str, ...] = ("right-half", "none")
DVS_ENCODINGS: tuple[str, ...] = ("counts", "binary")


def make_data_config(source: str, sensor_height: int, sensor_width: int, modality: str = "dvs",
                     crop: str = "right-half", downsample: int = 2, bins_per_observation: int = 1,
                     encoding: str = "counts") -> dict:
    """A validated data_config; the input size follows from the sensor size, crop and downsample."""
    if modality not in ("dvs", "rgb"):
        raise ToolchainError(f"unknown modality {modality!r}; choose dvs or rgb")
    if crop not in CROPS:
        raise ToolchainError(f"unknown crop {crop!r}; choose one of {', '.join(CROPS)}")
    if int(downsample) < 1:
        raise ToolchainError(f"downsample must be >= 1, got {downsample}")
    if int(bins_per_observation) < 1:
        raise ToolchainError(f"bins per observation must be >= 1, got {bins_per_observation}")
    if modality == "rgb":
        encoding, bins_per_observation = "rgb", 1
    elif encoding not in DVS_ENCODINGS:
        raise ToolchainError(f"unknown DVS encoding {encoding!r}; choose one of {', '.join(DVS_ENCODINGS)}")
    cropped_width = sensor_width // 2 if crop == "right-half" else sensor_width
    height, width = sensor_height // int(downsample), cropped_width // int(downsample)
    if height < 1 or width < 1:
        raise ToolchainError(f"downsample {downsample} leaves no pixels of a {sensor_height}x{cropped_width} image")
    return {"source": str(source), "modality": modality, "crop": crop, "downsample": int(downsample),
            "bins_per_observation": int(bins_per_observation),
            "timesteps": 2 * int(bins_per_observation), "encoding": encoding,
            "sensor_height": int(sensor_height), "sensor_width": int(sensor_width),
            "height": int(height), "width": int(width)}


def crop_and_pool(images: np.ndarray, crop: str, factor: int) -> np.ndarray:
    """Crop the width axis and average-pool the last two axes [..., H, W] by `factor`.

    Rows/columns that do not fill a whole pooling block are dropped (at the bottom/right).
    """
    if crop == "right-half":
        images = images[..., images.shape[-1] // 2:]
    h, w = images.shape[-2] // factor, images.shape[-1] // factor
    images = images[..., :h * factor, :w * factor]
    if factor == 1:
        return np.ascontiguousarray(images, dtype=np.float32)
    blocks = images.reshape(*images.shape[:-2], h, factor, w, factor)
    return blocks.mean(axis=(-3, -1), dtype=np.float32)


def encode_dvs(pooled: np.ndarray, encoding: str) -> np.ndarray:
    """"counts": pooled event counts per pixel; "binary": 1 where any event fell in the block
    (spikes a chip can take as input)."""
    if encoding == "binary":
        return (pooled > 0).astype(np.float32)
    return pooled.astype(np.float32, copy=False)


def _check_sensor(data, data_config: dict) -> None:
    expected = (data_config["sensor_height"], data_config["sensor_width"])
    if (data.height, data.width) != expected:
        raise ToolchainError(
            f"data {data.name!r} is {data.height}x{data.width} but the model was set up for "
            f"{expected[0]}x{expected[1]} sensor frames ({data_config['source']})")


def prepare_dvs(data, split: str, data_config: dict) -> np.ndarray:
    """Event frames of a split as network input: float32 [N, T, 2, h, w]."""
    _check_sensor(data, data_config)
    frames = data.event_frames(split, data_config["bins_per_observation"])   # [N, T, 2, H, W]
    pooled = crop_and_pool(frames, data_config["crop"], data_config["downsample"])
    return encode_dvs(pooled, data_config["encoding"])


def prepare_rgb(data, split: str, data_config: dict) -> np.ndarray:
    """RGB frames of a split as network input: float32 [N, 2, 3, h, w] in [0, 1]."""
    _check_sensor(data, data_config)
    frames = data.rgb_frames(split)                                            # uint8 [N, 2, H, W, 3]
    channels_first = np.moveaxis(frames, -1, 2).astype(np.float32) / 255.0    # [N, 2, 3, H, W]
    return crop_and_pool(channels_first, data_config["crop"], data_config["downsample"])


def prepare_split(data, split: str, data_config: dict) -> tuple[np.ndarray, np.ndarray]:
    """(inputs, labels int64 [N]) of one split for the modality the config names."""
    if data_config["modality"] == "rgb":
        return prepare_rgb(data, split, data_config), np.asarray(data.labels(split, "rgb"), np.int64)
    return prepare_dvs(data, split, data_config), np.asarray(data.labels(split, "dvs"), np.int64)


def open_data(spec: str):
    """The data source a spec names ("carla-seed" or an emulated HDF5 path), via dvs_sim.open_data."""
    import dvs_sim
    return dvs_sim.open_data(spec)


def data_config_for(data, source: str, model_name: str, downsample: int = 2, timesteps: int = 2,
                    encoding: str | None = None, crop: str = "right-half") -> dict:
    """The data_config a model trains on: RGB for cnn-rgb, DVS otherwise.

    timesteps T = 2 * bins per observation (so it must be even); encoding defaults to "binary"
    for the deployable spiking models (a chip takes spikes) and "counts" for the others.
    """
    if timesteps < 2 or timesteps % 2:
        raise ToolchainError(f"timesteps must be an even number >= 2 (two observations, T/2 bins each), got {timesteps}")
    modality = "rgb" if model_name == "cnn-rgb" else "dvs"
    if encoding is None:
        encoding = "binary" if model_name.startswith("snn-") else "counts"
    if modality == "rgb" and timesteps != 2:
        raise ToolchainError(f"cnn-rgb takes the two RGB frames only; timesteps must be 2, got {timesteps}")
    return make_data_config(source, data.height, data.width, modality=modality, crop=crop,
                            downsample=downsample, bins_per_observation=timesteps // 2, encoding=encoding)
