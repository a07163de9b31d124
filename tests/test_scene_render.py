"""Rendering: determinism, the light's change in its box, rain, stillness, darkness, smoothness."""

from dataclasses import replace

import numpy as np
import pytest

from dvs_sim import scene, scene_static
from dvs_sim.scene import light_state, render_frame, render_frames, sample_scene
from dvs_sim.weather import WEATHERS

SMALL = dict(width=256, height=144)
RAINY = [n for n in WEATHERS if "Rain" in n]


def _luma(img: np.ndarray) -> np.ndarray:
    f = img.astype(np.float64)
    return 0.2989 * f[..., 0] + 0.587 * f[..., 1] + 0.114 * f[..., 2]


def _red_minus_green(img: np.ndarray, box) -> float:
    """Mean R - G over the box (the box is the housing when the camera stands still)."""
    x0, y0, x1, y1 = box
    patch = img[y0:y1, x0:x1].astype(np.float64)
    return float((patch[..., 0] - patch[..., 1]).mean())


def _lamp_pixels(img: np.ndarray, box) -> tuple[int, int]:
    """(strongly red, strongly green) pixel counts in the box: the lit lamp and its halo.

    A box that follows a creeping, shaking camera also holds sky, leaves and grass, whose
    colours differ by far less than a lit lamp's.
    """
    x0, y0, x1, y1 = box
    patch = img[y0:y1, x0:x1].astype(np.int32)
    diff = patch[..., 0] - patch[..., 1]
    return int((diff > 90).sum()), int((diff < -90).sum())


@pytest.mark.parametrize("weather", list(WEATHERS))
def test_every_weather_renders_uint8_rgb_of_the_requested_size(weather):
    p = sample_scene(np.random.default_rng(0), weather, **SMALL)
    img = render_frame(p, 0.2)
    assert img.shape == (144, 256, 3) and img.dtype == np.uint8
    assert 5 < img.mean() < 250


def test_default_size_is_the_papers():
    p = sample_scene(np.random.default_rng(0), "Noon_Clear")
    assert render_frame(p, 0.0).shape == (288, 512, 3)


def test_same_params_and_time_give_identical_bytes():
    p = sample_scene(np.random.default_rng(5), "Noon_HardRain", change_time_s=0.3, **SMALL)
    a = render_frames(p, np.array([0.0, 0.31, 0.77]))
    scene._renderer.cache_clear()
    scene_static.static_layer.cache_clear()
    q = sample_scene(np.random.default_rng(5), "Noon_HardRain", change_time_s=0.3, **SMALL)
    b = render_frames(q, np.array([0.0, 0.31, 0.77]))
    assert a.tobytes() == b.tobytes()
    assert render_frame(p, 0.31).tobytes() == a[1].tobytes()


def test_light_state_switches_at_change_time():
    p = sample_scene(np.random.default_rng(2), "Noon_Clear", change_time_s=0.4)
    assert light_state(p, 0.0) == "red" and light_state(p, 0.3999) == "red"
    assert light_state(p, 0.4) == "green" and light_state(p, 5.0) == "green"
    q = sample_scene(np.random.default_rng(2), "Noon_Clear", change_time_s=None)
    assert {light_state(q, t) for t in np.linspace(0, 10, 11)} == {"red"}


@pytest.mark.parametrize("weather", list(WEATHERS))
def test_housing_turns_from_red_to_green_dominant_at_the_change(weather):
    for seed in range(3):
        p = sample_scene(np.random.default_rng(seed), weather, change_time_s=0.5,
                         shake=False, ego_motion=False)
        before, after = render_frames(p, np.array([0.45, 0.55]))
        assert _red_minus_green(before, p.light_box) > 5
        assert _red_minus_green(after, p.light_box) < -5


@pytest.mark.parametrize("weather", list(WEATHERS))
def test_lit_lamp_in_the_light_box_changes_colour_with_shake_and_creep(weather):
    for seed in range(4):
        p = sample_scene(np.random.default_rng(100 + seed), weather, change_time_s=0.5,
                         duration_s=1.0, ego_motion=seed % 2 == 0)
        before = render_frames(p, np.array([0.0, 0.49]))
        after = render_frames(p, np.array([0.51, 1.0]))
        for img in before:
            red, green = _lamp_pixels(img, p.light_box)
            assert red >= 3 and green == 0, (red, green)
        for img in after:
            red, green = _lamp_pixels(img, p.light_box)
            assert green >= 3 and red == 0, (red, green)


def test_a_light_that_stays_red_stays_red_dominant():
    for weather in ("Noon_Clear", "Sunset_HardRain", "Night"):
        p = sample_scene(np.random.default_rng(11), weather, change_time_s=None)
        for img in render_frames(p, np.linspace(0, 1, 4)):
            red, green = _lamp_pixels(img, p.light_box)
            assert red >= 3 and green == 0
        q = sample_scene(np.random.default_rng(11), weather, change_time_s=None, shake=False, ego_motion=False)
        for img in render_frames(q, np.linspace(0, 1, 3)):
            assert _red_minus_green(img, q.light_box) > 5


@pytest.mark.parametrize("weather", RAINY)
def test_rain_makes_consecutive_frames_differ(weather):
    p = sample_scene(np.random.default_rng(4), weather, agents=False, shake=False, ego_motion=False, **SMALL)
    a, b = render_frames(p, np.array([0.200, 0.205]))
    changed = np.any(a != b, axis=-1).mean()
    assert changed > 0.01


@pytest.mark.parametrize("weather", ["Noon_Clear", "Noon_Cloudy", "Night"])
def test_still_dry_empty_scene_is_static(weather):
    p = sample_scene(np.random.default_rng(4), weather, agents=False, shake=False, ego_motion=False, **SMALL)
    frames = render_frames(p, np.array([0.0, 0.013, 0.5, 0.99]))
    assert all(f.tobytes() == frames[0].tobytes() for f in frames[1:])


def test_agents_shake_and_creep_move_the_image_smoothly():
    p = sample_scene(np.random.default_rng(9), "Noon_Clear", ego_motion=True, **SMALL)
    f = render_frames(p, np.array([0.3, 0.305, 0.4])).astype(np.float64)
    near, far = np.abs(f[1] - f[0]).mean(), np.abs(f[2] - f[0]).mean()
    assert 0 < near < far


def test_night_is_darker_than_noon():
    for seed in range(3):
        noon = render_frame(sample_scene(np.random.default_rng(seed), "Noon_Clear", **SMALL), 0.1)
        night = render_frame(sample_scene(np.random.default_rng(seed), "Night", **SMALL), 0.1)
        assert _luma(night).mean() < 0.4 * _luma(noon).mean()


def test_rendering_handles_other_resolutions():
    p = sample_scene(np.random.default_rng(0), "Noon_SoftRain", width=320, height=180, change_time_s=0.1)
    img = render_frame(p, 0.5)
    assert img.shape == (180, 320, 3)
    assert p.light_box[0] >= 160
    red, green = _lamp_pixels(img, p.light_box)
    assert green >= 3 and red == 0


def test_frames_do_not_depend_on_render_order():
    p = sample_scene(np.random.default_rng(6), "Noon_SoftRain", change_time_s=0.5, **SMALL)
    times = np.array([0.0, 0.42, 0.77])
    forward = render_frames(p, times)
    backward = render_frames(p, times[::-1])[::-1]
    assert forward.tobytes() == backward.tobytes()


def test_swaying_trees_move_without_any_other_agent():
    for seed in range(20):
        p = sample_scene(np.random.default_rng(seed), "Noon_Clear", shake=False, ego_motion=False, **SMALL)
        if any(t[5] > 0 for t in p.trees):
            break
    else:
        pytest.fail("no sampled scene has a swaying tree")
    still_agents = replace(p, cars=(), oncoming=(), pedestrians=())
    a, b = render_frames(still_agents, np.array([0.0, 0.4]))
    assert np.any(a != b)
    no_sway = replace(still_agents, trees=tuple(t[:5] + (0.0,) + t[6:] for t in p.trees))
    a, b = render_frames(no_sway, np.array([0.0, 0.4]))
    assert a.tobytes() == b.tobytes()
