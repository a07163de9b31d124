"""Emulated DVS traffic-light data: scene renderer, event-camera model, data sets, CARLA seed loader."""

from dvs_sim.dataset import open_data

__all__ = ["open_data"]
