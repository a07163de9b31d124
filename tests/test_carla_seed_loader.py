"""The loader of the paper's CARLA frames (the carla-seed data source)."""

import numpy as np
import pytest

from dvs_sim import open_data
from dvs_sim.carla_seed import CarlaSeedData, decode_dvs_frame, default_root
from dvs_sim.errors import DataError

pytestmark = pytest.mark.skipif(not default_root().is_dir(), reason="shared/carla_seed not present")


@pytest.fixture(scope="module")
def seed():
    return open_data("carla-seed")


def test_split_sizes_are_the_papers(seed):
    assert [seed.num_samples(s) for s in ("train", "test_in", "test_out")] == [60, 12, 18]
    assert [seed.num_samples(s, "rgb") for s in ("train", "test_in", "test_out")] == [60, 12, 18]


def test_label_balance_is_one_third_drive(seed):
    for split in ("train", "test_in", "test_out"):
        for modality in ("dvs", "rgb"):
            y = seed.labels(split, modality)
            assert y.sum() * 3 == len(y)


def test_rgb_out_of_domain_split_comes_from_the_sunset_folder(seed):
    assert set(seed.weathers("test_out", "rgb")) == {"Sunset_HardRain"}
    assert "Sunset_HardRain" not in seed.weathers("test_in", "rgb")
    assert set(seed.weathers("test_out")) == {"Sunset_HardRain"}


def test_polarity_values_are_minus_one_zero_plus_one(seed):
    signed = seed.dvs_polarity_images("test_in")
    assert set(np.unique(signed)) == {-1, 0, 1}
    ev_a, _ = seed.events("test_in", 0)
    assert set(np.unique(ev_a["p"])) == {-1, 1}


def test_decode_reads_red_as_off_and_blue_as_on():
    frame = np.zeros((2, 3, 3), np.uint8)
    frame[0, 1] = (0, 0, 255)
    frame[1, 2] = (255, 0, 0)
    events = decode_dvs_frame(frame, 7)
    assert sorted(zip(events["x"].tolist(), events["y"].tolist(), events["p"].tolist())) == [(1, 0, 1), (2, 1, -1)]
    assert set(events["t"]) == {7}


def test_event_frames_layout_and_no_time_bins(seed):
    frames = seed.event_frames("test_in")
    assert frames.shape == (12, 2, 2, 288, 512) and frames.max() == 1
    with pytest.raises(DataError, match="time bins"):
        seed.event_frames("test_in", 2)
    rgb = seed.rgb_frames("test_in")
    assert rgb.shape == (12, 2, 288, 512, 3) and rgb.dtype == np.uint8


def test_missing_root_is_a_clear_error(tmp_path):
    with pytest.raises(DataError, match="not found"):
        CarlaSeedData(tmp_path / "nowhere")
