"""Weather presets of the procedural scene, named as the CARLA seed data's folders, plus Night.

A `Weather` holds everything that changes with the weather: the light (sky colours, ambient and
sun levels, sun angles), clouds, rain streaks and splashes, how wet the road is, haze, and the
sensor noise rates the event-camera model adds. Colours are display RGB in [0, 1].

The values are modelling choices tuned by eye against the CARLA seed data's RGB frames, not
measurements. Rain streak counts and opacities were set so
that rain alone makes about as many active DVS pixels per frame as the seed data's hard-rain
event frames (about 0.6 % of pixels in 50 ms).

The noise rates follow v2e's conventions: shot noise and leak events, each a Poisson rate per
pixel in Hz (v2e's own defaults and examples use leak rates of 0.01-0.1 Hz and shot-noise rates
of 0-5 Hz, shot noise given for the darkest parts of the scene). Shot noise here rises with rain
(less light reaches the sensor) and darkness. The rates are kept low because CARLA's DVS camera,
which made the seed data, adds no sensor noise at all; higher rates would swamp the scene's own
events (0.01-0.015 events per pixel per 100 ms observation in the seed data).

Distractors and glare. A real junction shows more than our own signal: the cross street's or a
turn lane's signal head and the pedestrian signal change state on their own schedule, and the car
waiting ahead flashes its turn indicator (about 1.5 Hz) and lifts off or presses its brake. All of
them make ON/OFF events at small lamp-like blobs in the right half of the image that have nothing
to do with the label. A low sun near the line of sight veils the scene: light scattered in the
lens and on the windscreen adds a luminance that falls off as about 1 / theta^2 with the angle
theta from the sun (the Stiles-Holladay disability-glare law), so our lamp's log-intensity step
shrinks and it fires fewer events; rain on the lamp's lens and on the windscreen also dims it.
`distractor_share`, `indicator_share`, `glare` and `lamp_gain` set these per weather.

The held-out weather is made harder on purpose. The four train weathers carry these effects at a
modest level, so that a model can learn to ignore distractors and cope with some glare; the
held-out Sunset_HardRain has them much stronger (a distractor signal in nearly every segment,
often two, most lead cars signalling, a low sun 4 degrees right of straight ahead veiling the
light, dimmer lamps), a real distribution shift rather than the same task under new colours.
"""

from __future__ import annotations

from dataclasses import dataclass

from dvs_sim.errors import DataError

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Weather:
    """One weather preset. Angles in degrees; pixel quantities are for a 512 x 288 image."""

    name: str
    # light
    sky_top: RGB                  # sky colour at the top of the image
    sky_horizon: RGB              # sky colour at the horizon
    ambient: float                # diffuse sky light on every surface (1 = bright overcast day)
    sun_intensity: float          # direct sun light added on sunlit surfaces
    sun_colour: RGB
    sun_elevation_deg: float      # above the horizon
    sun_azimuth_deg: float        # 0 = straight ahead along the road, positive to the right
    sun_disk: float               # visibility of the sun disk when it is in view (0 = hidden)
    shadow_strength: float        # how dark cast shadows are (0 = none, 1 = black)
    # clouds and haze
    cloudiness: float             # share of the sky covered, 0..1
    cloud_colour: RGB
    fog_density_per_m: float      # haze extinction; blend weight = 1 - exp(-density * depth)
    fog_colour: RGB
    # rain (streaks move every frame and so make events, as real rain does)
    rain_streaks: int             # streaks visible at once
    rain_speed_px_s: float        # fall speed of the nearest streaks
    rain_length_px: float         # motion-blur length of the nearest streaks
    rain_alpha: float             # opacity of the nearest streaks
    rain_angle_deg: float         # wind slant, positive leans to the right
    splashes: int                 # splashes on the road visible at once
    # road
    wetness: float                # 0 dry .. 1 soaked: darker asphalt, mirror reflections
    puddles: float                # share of the road covered by standing water
    # night lighting
    street_lights: float          # street-lamp strength (0 = off)
    lit_windows: float            # share of windows lit from inside
    lamp_glow: float              # halo gain of the lit traffic-light lamp
    # sensor noise used by the camera model (Poisson rates per pixel, Hz)
    shot_noise_rate_hz: float
    leak_rate_hz: float
    headlights: float = 0.0       # the ego car's own low beams on the road ahead (night)
    # distractors and glare (see the module docstring); defaults = none of them
    distractor_share: float = 0.0  # chance that a segment shows a distractor signal head
    second_distractor: float = 0.0  # chance of a second one, given a first
    indicator_share: float = 0.0   # chance of a car waiting ahead that signals (indicator, brake lights)
    glare: float = 0.0            # veiling luminance (display units) 10 degrees from the sun
    lamp_gain: float = 1.0        # lamp output reaching the camera (rain film on lens and windscreen)


WEATHERS: dict[str, Weather] = {
    "Noon_Clear": Weather(
        name="Noon_Clear",
        sky_top=(0.30, 0.50, 0.82), sky_horizon=(0.72, 0.82, 0.92),
        ambient=0.58, sun_intensity=0.55, sun_colour=(1.0, 0.97, 0.90),
        sun_elevation_deg=62.0, sun_azimuth_deg=35.0, sun_disk=0.0, shadow_strength=0.55,
        cloudiness=0.15, cloud_colour=(0.97, 0.97, 0.98),
        fog_density_per_m=0.002, fog_colour=(0.78, 0.84, 0.92),
        rain_streaks=0, rain_speed_px_s=0.0, rain_length_px=0.0, rain_alpha=0.0,
        rain_angle_deg=0.0, splashes=0,
        wetness=0.0, puddles=0.0,
        street_lights=0.0, lit_windows=0.0, lamp_glow=0.35,
        shot_noise_rate_hz=0.01, leak_rate_hz=0.02,
        distractor_share=0.3, second_distractor=0.1, indicator_share=0.3, glare=0.05, lamp_gain=1.0,
    ),
    "Noon_Cloudy": Weather(
        name="Noon_Cloudy",
        sky_top=(0.34, 0.38, 0.46), sky_horizon=(0.62, 0.65, 0.70),
        ambient=0.72, sun_intensity=0.18, sun_colour=(1.0, 0.98, 0.95),
        sun_elevation_deg=60.0, sun_azimuth_deg=-30.0, sun_disk=0.0, shadow_strength=0.3,
        cloudiness=0.75, cloud_colour=(0.72, 0.74, 0.78),
        fog_density_per_m=0.004, fog_colour=(0.66, 0.68, 0.72),
        rain_streaks=0, rain_speed_px_s=0.0, rain_length_px=0.0, rain_alpha=0.0,
        rain_angle_deg=0.0, splashes=0,
        wetness=0.0, puddles=0.0,
        street_lights=0.0, lit_windows=0.0, lamp_glow=0.45,
        shot_noise_rate_hz=0.02, leak_rate_hz=0.02,
        distractor_share=0.3, second_distractor=0.1, indicator_share=0.3, glare=0.03, lamp_gain=1.0,
    ),
    "Noon_SoftRain": Weather(
        name="Noon_SoftRain",
        sky_top=(0.30, 0.33, 0.40), sky_horizon=(0.58, 0.60, 0.64),
        ambient=0.64, sun_intensity=0.08, sun_colour=(1.0, 0.98, 0.95),
        sun_elevation_deg=60.0, sun_azimuth_deg=20.0, sun_disk=0.0, shadow_strength=0.15,
        cloudiness=0.85, cloud_colour=(0.58, 0.60, 0.64),
        fog_density_per_m=0.008, fog_colour=(0.60, 0.62, 0.66),
        rain_streaks=300, rain_speed_px_s=1500.0, rain_length_px=10.0, rain_alpha=0.2,
        rain_angle_deg=6.0, splashes=60,
        wetness=0.45, puddles=0.12,
        street_lights=0.0, lit_windows=0.05, lamp_glow=0.55,
        shot_noise_rate_hz=0.05, leak_rate_hz=0.02,
        distractor_share=0.3, second_distractor=0.1, indicator_share=0.3, glare=0.06, lamp_gain=0.92,
    ),
    "Noon_HardRain": Weather(
        name="Noon_HardRain",
        sky_top=(0.24, 0.26, 0.31), sky_horizon=(0.50, 0.52, 0.56),
        ambient=0.55, sun_intensity=0.03, sun_colour=(1.0, 0.98, 0.95),
        sun_elevation_deg=60.0, sun_azimuth_deg=-10.0, sun_disk=0.0, shadow_strength=0.05,
        cloudiness=1.0, cloud_colour=(0.45, 0.47, 0.51),
        fog_density_per_m=0.016, fog_colour=(0.52, 0.54, 0.58),
        rain_streaks=700, rain_speed_px_s=2200.0, rain_length_px=18.0, rain_alpha=0.16,
        rain_angle_deg=10.0, splashes=200,
        wetness=0.9, puddles=0.3,
        street_lights=0.0, lit_windows=0.1, lamp_glow=0.7,
        shot_noise_rate_hz=0.1, leak_rate_hz=0.02,
        distractor_share=0.3, second_distractor=0.1, indicator_share=0.3, glare=0.08, lamp_gain=0.85,
    ),
    "Sunset_HardRain": Weather(
        name="Sunset_HardRain",
        sky_top=(0.40, 0.38, 0.42), sky_horizon=(0.88, 0.72, 0.55),
        ambient=0.42, sun_intensity=0.45, sun_colour=(1.0, 0.62, 0.32),
        sun_elevation_deg=11.0, sun_azimuth_deg=4.0, sun_disk=0.9, shadow_strength=0.35,
        cloudiness=0.7, cloud_colour=(0.62, 0.52, 0.48),
        fog_density_per_m=0.014, fog_colour=(0.80, 0.66, 0.52),
        rain_streaks=700, rain_speed_px_s=2200.0, rain_length_px=18.0, rain_alpha=0.11,
        rain_angle_deg=-8.0, splashes=200,
        wetness=0.95, puddles=0.35,
        street_lights=0.3, lit_windows=0.25, lamp_glow=0.8,
        shot_noise_rate_hz=0.2, leak_rate_hz=0.03,
        distractor_share=0.95, second_distractor=0.6, indicator_share=0.8, glare=0.25, lamp_gain=0.6,
    ),
    "Night": Weather(
        name="Night",
        sky_top=(0.01, 0.015, 0.04), sky_horizon=(0.06, 0.07, 0.11),
        ambient=0.07, sun_intensity=0.0, sun_colour=(0.7, 0.75, 1.0),
        sun_elevation_deg=40.0, sun_azimuth_deg=0.0, sun_disk=0.0, shadow_strength=0.0,
        cloudiness=0.3, cloud_colour=(0.07, 0.07, 0.10),
        fog_density_per_m=0.004, fog_colour=(0.05, 0.05, 0.07),
        rain_streaks=0, rain_speed_px_s=0.0, rain_length_px=0.0, rain_alpha=0.0,
        rain_angle_deg=0.0, splashes=0,
        wetness=0.15, puddles=0.0,
        street_lights=1.0, lit_windows=0.4, lamp_glow=1.0,
        shot_noise_rate_hz=1.0, leak_rate_hz=0.05, headlights=0.9,
        distractor_share=0.3, second_distractor=0.1, indicator_share=0.3, glare=0.0, lamp_gain=1.0,
    ),
}

# The paper trains on four noon weathers and tests out of domain on sunset hard rain.
TRAIN_WEATHERS: tuple[str, ...] = ("Noon_Clear", "Noon_Cloudy", "Noon_SoftRain", "Noon_HardRain")
OUT_OF_DOMAIN_WEATHER = "Sunset_HardRain"


def get_weather(name: str) -> Weather:
    """The preset called `name`; an unknown name raises DataError listing the valid ones."""
    try:
        return WEATHERS[name]
    except (KeyError, TypeError):
        raise DataError(f"unknown weather {name!r}; valid weathers: {', '.join(WEATHERS)}") from None
