"""Emulated DVS traffic-light data: scene renderer, event-camera model, data sets, CARLA seed loader."""

from __future__ import annotations

__all__ = ["open_data"]


def __getattr__(name: str):
    # h5py is imported with the data set module only when data is opened: every snn-deploy command
    # imports dvs_sim (its errors), and h5py alone took a quarter of a second of `simulate --input`'s start
    if name == "open_data":
        from dvs_sim.dataset import open_data

        return open_data
    raise AttributeError(f"module 'dvs_sim' has no attribute {name!r}")
