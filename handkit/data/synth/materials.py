"""Randomised skin material and lighting for the mesh renderer (:mod:`handkit.render_mesh`).

Colours are linear RGB (sRGB 0..1 values raised to 2.2), radiance linear; the frame composition
turns the result back to sRGB after exposure.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from handkit.hand.mesh import REGION_FOREARM, REGION_NAIL, HandTemplate

GAMMA = 2.2


def to_linear(srgb: np.ndarray) -> np.ndarray:
    return np.power(np.clip(srgb, 0.0, 1.0), GAMMA)


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def skin_albedo(
    rng: np.random.Generator, template: HandTemplate, skin_srgb: np.ndarray, sleeve_srgb: np.ndarray | None
) -> np.ndarray:
    """(V, 3) linear albedo of the template's vertices for one hand.

    skin_srgb (3,) the base tone; the palm is lighter and pinker, the back a little darker, joint
    creases darker and redder, low-frequency mottling varies the tone by a few percent, nails are
    paler and pinker (or painted, 1 in 10; or like the skin, 1 in 5); sleeve_srgb (3,) colours the
    forearm from a random cut below the wrist (None: bare forearm).
    """
    v = template.vertices
    back = to_linear(skin_srgb) * rng.uniform(0.86, 0.98)
    palm_tone = to_linear(np.clip(skin_srgb * [1.04, 0.97, 0.96] + rng.uniform(0.03, 0.09), 0, 1))
    palm = _smoothstep(template.palmar, -0.1, 0.6)
    freq = rng.normal(0.0, 1.0 / rng.uniform(12.0, 35.0), (3, 3))
    mottle = np.sin(v @ freq.T + rng.uniform(0, 2 * np.pi, 3)).sum(1) * (rng.uniform(0.02, 0.08) / 3.0)
    shade = (1.0 + mottle)[:, None] * (1.0 - template.crease[:, None] * rng.uniform(0.15, 0.35) * [0.6, 1.0, 1.0])
    albedo = (back + palm[:, None] * (palm_tone - back)) * shade
    nail_kind = rng.random()
    if nail_kind < 0.8:
        nail = to_linear(np.clip(skin_srgb * [1.0, 0.86, 0.86] + rng.uniform(0.08, 0.2), 0, 1))
    elif nail_kind < 0.9:
        nail = to_linear(rng.uniform(0.05, 0.9, 3))
    else:
        nail = None
    if nail is not None:
        albedo = np.where((template.region == REGION_NAIL)[:, None], nail, albedo)
    if sleeve_srgb is not None:
        cut = rng.uniform(-95.0, -25.0)
        sleeve = (template.region == REGION_FOREARM) & (v[:, 1] < cut)
        fabric = to_linear(sleeve_srgb) * (1 + 0.08 * np.sin(v[:, 0] * rng.uniform(0.5, 2.0)))[:, None]
        albedo = np.where(sleeve[:, None], fabric, albedo)
    return np.clip(albedo, 0.0, 1.0)


def cloth_color(rng: np.random.Generator) -> np.ndarray:
    """(3,) sRGB 0..1 of a sleeve: mostly muted fabric tones (greys, navy, khaki, black), some vivid."""
    if rng.random() < 0.25:
        return rng.uniform(0.05, 0.95, 3)
    grey = rng.uniform(0.05, 0.85)
    return np.clip(grey + rng.normal(0.0, 0.07, 3), 0.02, 0.98)


@dataclasses.dataclass(frozen=True)
class Lighting:
    """directions (L, 3) unit, towards each light (camera frame); colors (L, 3) radiance; ambient
    (sky (3,), ground (3,)); the skin's specular strength and shininess; wrap (subsurface leak)."""

    directions: np.ndarray
    colors: np.ndarray
    ambient: tuple[np.ndarray, np.ndarray]
    specular: float
    shininess: float
    wrap: float


def _tint(rng: np.random.Generator, spread: float) -> np.ndarray:
    """(3,) a colour temperature tint around white: warm (t > 0) to cool (t < 0)."""
    t = rng.uniform(-spread, spread)
    return np.array([1.0 + 0.25 * t, 1.0, 1.0 - 0.3 * t])


def random_lighting(rng: np.random.Generator) -> Lighting:
    """One to three directional lights: a key light from the camera's half-space, then dimmer fill
    or rim lights from anywhere; a sky / ground ambient; skin specular settings."""
    n = int(rng.integers(1, 4))
    dirs, cols = [], []
    for k in range(n):
        if k == 0:
            d = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 0.8), -1.0])
            power = rng.uniform(0.9, 1.6)
        else:
            d = rng.normal(size=3)
            power = rng.uniform(0.15, 0.6)
        dirs.append(d / np.linalg.norm(d))
        cols.append(power * _tint(rng, 1.0))
    sky = rng.uniform(0.12, 0.45) * _tint(rng, 1.0)
    ground = sky * rng.uniform(0.3, 0.9)
    return Lighting(
        directions=np.array(dirs),
        colors=np.array(cols),
        ambient=(sky, ground),
        specular=float(rng.uniform(0.02, 0.12)),
        shininess=float(rng.uniform(6.0, 40.0)),
        wrap=float(rng.uniform(0.15, 0.5)),
    )
