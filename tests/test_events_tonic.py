"""Our events in tonic's layout: tonic's own ToFrame bins them exactly as our renderer does."""

import numpy as np
import pytest

from dvs_sim.events import binned_event_frames, from_tonic_frames, make_events, to_tonic

tonic = pytest.importorskip("tonic")

HEIGHT, WIDTH = 6, 9


def _events(rng, t_start: int, t_end: int, n: int = 400) -> np.ndarray:
    """Random events inside [t_start, t_end], with some on both edges of the window."""
    t = np.concatenate([rng.integers(t_start, t_end + 1, n), [t_start] * 5, [t_end] * 5])
    return make_events(rng.integers(0, WIDTH, t.size), rng.integers(0, HEIGHT, t.size), t,
                       rng.choice(np.array([-1, 1], np.int8), t.size))


def test_to_tonic_polarity_is_zero_one_with_on_as_one():
    events = make_events(np.array([1, 2]), np.array([0, 3]), np.array([5, 6]), np.array([1, -1], np.int8))
    converted = to_tonic(events)
    assert converted.dtype.names == ("x", "y", "t", "p")
    assert converted["p"].tolist() == [1, 0] and converted["t"].tolist() == [5, 6]


@pytest.mark.parametrize("bins, t_start, t_end", [(1, 0, 100_000), (2, 1_000, 101_000), (3, 7, 100_007),
                                                  (4, 0, 99_999)])
def test_tonic_to_frame_bins_our_events_exactly_as_we_do(bins, t_start, t_end):
    rng = np.random.default_rng(bins)
    events = _events(rng, t_start, t_end)
    to_frame = tonic.transforms.ToFrame(sensor_size=(WIDTH, HEIGHT, 2), time_window=(t_end - t_start) / bins,
                                        start_time=t_start, end_time=t_end + 1, include_incomplete=True)
    theirs = from_tonic_frames(to_frame(to_tonic(events)), bins)
    ours = binned_event_frames(events, HEIGHT, WIDTH, t_start, t_end, bins)
    assert ours.sum() == len(events)
    np.testing.assert_array_equal(theirs, ours)


def test_tonic_bins_an_emulated_data_set_as_its_event_frames(tmp_path):
    from dvs_sim import open_data
    from dvs_sim.generate import GeneratorConfig, generate_dataset

    path = tmp_path / "d.h5"
    generate_dataset(path, GeneratorConfig(samples=6, seed=2, width=64, height=32, subframes=3), progress=False)
    data = open_data(str(path))
    bins = 2
    ours = data.event_frames("train", bins)
    for i in range(ours.shape[0]):
        windows = data.observation_windows("train", i)
        for k, events in enumerate(data.events("train", i)):
            t_start, t_end = (int(v) for v in windows[k])
            to_frame = tonic.transforms.ToFrame(sensor_size=(data.width, data.height, 2), start_time=t_start,
                                                time_window=(t_end - t_start) / bins, end_time=t_end + 1,
                                                include_incomplete=True)
            theirs = from_tonic_frames(to_frame(to_tonic(events)), bins)
            np.testing.assert_array_equal(theirs, ours[i, k * bins:(k + 1) * bins])
    assert ours.sum() > 0
