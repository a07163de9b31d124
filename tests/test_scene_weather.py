"""Weather presets: the paper's five plus Night, their lookup, and noise that rises with them."""

import pytest

from dvs_sim.errors import DataError
from dvs_sim.weather import OUT_OF_DOMAIN_WEATHER, TRAIN_WEATHERS, WEATHERS, Weather, get_weather


def test_preset_names_are_the_carla_folders_plus_night():
    assert list(WEATHERS) == ["Noon_Clear", "Noon_Cloudy", "Noon_SoftRain", "Noon_HardRain",
                              "Sunset_HardRain", "Night"]
    assert TRAIN_WEATHERS == ("Noon_Clear", "Noon_Cloudy", "Noon_SoftRain", "Noon_HardRain")
    assert OUT_OF_DOMAIN_WEATHER == "Sunset_HardRain"
    assert OUT_OF_DOMAIN_WEATHER not in TRAIN_WEATHERS
    for name, w in WEATHERS.items():
        assert isinstance(w, Weather) and w.name == name


def test_get_weather_returns_the_preset():
    assert get_weather("Noon_Cloudy") is WEATHERS["Noon_Cloudy"]


@pytest.mark.parametrize("bad", ["Noon_Sunny", "", "noon_clear", None])
def test_unknown_weather_is_a_data_error_listing_valid_names(bad):
    with pytest.raises(DataError) as err:
        get_weather(bad)
    message = str(err.value)
    assert "unknown weather" in message and "Noon_Clear" in message and "Night" in message
    assert "\n" not in message


def test_shot_noise_rises_with_bad_weather_and_darkness():
    order = ["Noon_Clear", "Noon_Cloudy", "Noon_SoftRain", "Noon_HardRain", "Sunset_HardRain", "Night"]
    shot = [WEATHERS[n].shot_noise_rate_hz for n in order]
    assert shot == sorted(shot) and shot[0] < shot[-1]
    for w in WEATHERS.values():
        assert w.shot_noise_rate_hz > 0 and w.leak_rate_hz > 0


def test_rain_and_wetness_only_in_rainy_presets():
    for name, w in WEATHERS.items():
        rainy = "Rain" in name
        assert (w.rain_streaks > 0) == rainy
        assert (w.wetness >= 0.4) == rainy
    assert WEATHERS["Noon_HardRain"].rain_streaks > WEATHERS["Noon_SoftRain"].rain_streaks
