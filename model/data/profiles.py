"""The named shift profiles (:class:`ShiftProfile`, :data:`PROFILES`): the ranges :mod:`model.data.augment` draws
the camera-to-orthophoto shift from, and ``model.data.timegap`` the map-to-flight time gap.

Plain data, no NumPy or OpenCV, so that a CLI can offer the profile names (``navsvc dataset ul14 --profile``)
without importing the image code; :mod:`model.data.augment` re-exports every name.
"""

from __future__ import annotations

from dataclasses import dataclass

from model.errors import DataError


@dataclass(frozen=True)
class ShiftProfile:
    """Ranges of the UAV-view shift. Geometric: yaw error (deg), scale error (fraction), tilt (deg, keystone).
    Photometric: exposure gain, per-channel white-balance gain, gamma, saturation factor, haze (max fraction of
    a grey veil), blur sigma (px at 96 px), noise sigma (grey levels), JPEG quality range.
    Time gap (satellite window only, see ``model.data.timegap``): probability and maximum strength in [0, 1] of
    the colour transfer to another map's statistics, of the season change of vegetation and of the sun change
    (old shadows lifted, relief and cast shadows of another azimuth); the maximum number of changed patches
    (drawn from 0 to it); the maximum fraction of an uneven haze veil."""

    yaw_deg: float
    scale_frac: float
    tilt_deg: float
    exposure: tuple[float, float]
    white_balance: float
    gamma: tuple[float, float]
    saturation: tuple[float, float]
    haze: float
    blur_sigma: tuple[float, float]
    noise_sigma: tuple[float, float]
    jpeg_quality: tuple[int, int]
    domain_colour: float = 0.0  # probability that a pair is moved, both views alike, into another colour space
    time_colour: float = 0.0
    time_colour_strength: float = 0.0
    time_season: float = 0.0
    time_season_strength: float = 0.0
    time_sun: float = 0.0
    time_sun_strength: float = 0.0
    time_patches: int = 0
    time_haze: float = 0.0

    @property
    def has_time_gap(self) -> bool:
        """Whether any time-gap change is on (else the satellite window is left as rendered)."""
        return max(self.time_colour, self.time_season, self.time_sun, self.time_patches, self.time_haze) > 0


PROFILES: dict[str, ShiftProfile] = {
    "none": ShiftProfile(0.0, 0.0, 0.0, (1.0, 1.0), 0.0, (1.0, 1.0), (1.0, 1.0), 0.0, (0.0, 0.0), (0.0, 0.0),
                         (100, 100)),
    "mild": ShiftProfile(3.0, 0.03, 2.0, (0.85, 1.15), 0.05, (0.9, 1.1), (0.85, 1.15), 0.1, (0.0, 0.6),
                         (0.0, 3.0), (75, 95)),
    "hard": ShiftProfile(10.0, 0.10, 5.0, (0.6, 1.5), 0.15, (0.7, 1.4), (0.5, 1.5), 0.35, (0.0, 1.5),
                         (0.0, 8.0), (40, 90)),
    "hard_domain": ShiftProfile(10.0, 0.10, 5.0, (0.6, 1.5), 0.15, (0.7, 1.4), (0.5, 1.5), 0.35, (0.0, 1.5),
                                (0.0, 8.0), (40, 90), domain_colour=0.6),
    "hard_time": ShiftProfile(10.0, 0.10, 5.0, (0.6, 1.5), 0.15, (0.7, 1.4), (0.5, 1.5), 0.35, (0.0, 1.5),
                              (0.0, 8.0), (40, 90), domain_colour=0.3, time_colour=0.6, time_colour_strength=0.9,
                              time_season=0.7, time_season_strength=0.9, time_sun=0.6, time_sun_strength=0.8,
                              time_patches=4, time_haze=0.25),
}


def get_profile(name: str) -> ShiftProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise DataError(f"unknown shift profile {name!r}; known: {', '.join(PROFILES)}") from None
