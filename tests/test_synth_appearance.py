"""Synthetic-frame appearance: determinism, shapes, family variety, camera pipeline geometry and tone."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handkit.data.synth import appearance

SIZES = [(32, 32), (128, 128), (256, 256), (48, 80), (90, 40)]


def _frame(seed: int, h: int = 96, w: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """(background + distractors, camera_effects of it) from one seed."""
    rng = np.random.default_rng(seed)
    img = appearance.background_texture(rng, h, w)
    appearance.add_distractors(rng, img)
    return img, appearance.camera_effects(rng, img)


def _edge_density(img: np.ndarray) -> float:
    """Fraction of pixels whose grey level differs from a neighbour by more than 12."""
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.int16)
    gx, gy = np.abs(np.diff(g, axis=1))[:-1], np.abs(np.diff(g, axis=0))[:, :-1]
    return float(((gx > 12) | (gy > 12)).mean())


def test_same_seed_gives_identical_bytes_and_other_seeds_differ():
    for seed in range(8):
        a, b = _frame(seed), _frame(seed)
        assert a[0].tobytes() == b[0].tobytes() and a[1].tobytes() == b[1].tobytes()
    assert _frame(0)[1].tobytes() != _frame(1)[1].tobytes()


@pytest.mark.parametrize("h,w", SIZES)
def test_dtype_and_shape_for_several_sizes(h, w):
    for seed in range(6):
        img, out = _frame(seed, h, w)
        assert img.dtype == np.uint8 and img.shape == (h, w, 3)
        assert out.dtype == np.uint8 and out.shape == (h, w, 3)
    for family in appearance._FAMILIES.values():
        img = family(np.random.default_rng(0), h, w)
        assert img.dtype == np.uint8 and img.shape == (h, w, 3)


def test_camera_effects_returns_a_new_image_and_leaves_its_input():
    img, _ = _frame(3)
    before = img.copy()
    out = appearance.camera_effects(np.random.default_rng(3), img)
    assert np.array_equal(img, before) and out is not img


def test_every_family_is_drawn(monkeypatch):
    calls = dict.fromkeys(appearance.FAMILIES, 0)

    def counting(name, fn):
        def wrapped(rng, h, w):
            calls[name] += 1
            return fn(rng, h, w)

        return wrapped

    patched = {name: counting(name, fn) for name, fn in appearance._FAMILIES.items()}
    monkeypatch.setattr(appearance, "_FAMILIES", patched)
    rng = np.random.default_rng(0)
    for _ in range(60):
        appearance.background_texture(rng, 32, 32)
    assert set(calls) == set(appearance.FAMILIES)
    assert min(calls.values()) >= 5, calls
    assert sum(calls.values()) > 60  # some draws blend two families


def test_families_differ_in_structure():
    edges = {}
    for name, family in appearance._FAMILIES.items():
        rng = np.random.default_rng(1)
        edges[name] = np.mean([_edge_density(family(rng, 96, 96)) for _ in range(12)])
    assert edges["fractal"] < 0.02  # smooth noise: hardly any step edges
    assert edges["dead_leaves"] > 0.06 and edges["pattern"] > 0.06  # occlusion boundaries, stripes, tiles
    assert edges["shapes"] > edges["fractal"]


def test_backgrounds_vary_in_colour_brightness_and_texture():
    rng = np.random.default_rng(2)
    imgs = [appearance.background_texture(rng, 64, 64) for _ in range(50)]
    means = np.array([im.reshape(-1, 3).mean(0) for im in imgs])
    assert (means.std(0) > 25).all()  # colour and brightness spread over draws
    edges = [_edge_density(im) for im in imgs]
    assert min(edges) < 0.02 and max(edges) > 0.2  # smooth walls and busy textures
    sat = [cv2.cvtColor(im, cv2.COLOR_RGB2HSV)[..., 1].mean() / 255 for im in imgs]
    assert np.median(sat) < 0.4 and max(sat) > 0.45  # mostly natural tones, some vivid


def test_distractors_paint_part_of_the_image():
    changed = []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        img = appearance.background_texture(rng, 96, 96)
        before = img.copy()
        appearance.add_distractors(rng, img)
        changed.append((img != before).any(2).mean())
    changed = np.array(changed)
    assert (changed > 0.01).mean() > 0.6  # most frames get clutter (0 objects one time in seven)
    assert changed.max() < 0.9  # clutter, not a new background


def test_skin_like_distractor_colours_are_skin_tones():
    rng = np.random.default_rng(0)
    cols = np.array([appearance._skin_like(rng) for _ in range(200)])
    assert ((cols[:, 0] >= cols[:, 1]) & (cols[:, 1] >= cols[:, 2])).all()  # R >= G >= B
    assert cols[:, 0].min() > 60 and (cols[:, 0] - cols[:, 2]).min() > 10


def test_motion_kernel_is_centred_and_symmetric():
    for length, angle in [(1.0, 0.0), (3.3, 0.7), (5.0, 2.0), (10.0, 1.2)]:
        k = appearance._motion_kernel(length, angle)
        assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
        assert np.isclose(k.sum(), 1.0)
        assert np.allclose(k, k[::-1, ::-1], atol=1e-6)


def test_camera_effects_keep_geometry():
    yy, xx = np.mgrid[:96, :128]
    for seed in range(40):
        img = np.full((96, 128, 3), 60, np.uint8)
        img[30:55, 70:101] = 200  # centre (85, 42) px, off the image centre
        g = cv2.cvtColor(appearance.camera_effects(np.random.default_rng(seed), img), cv2.COLOR_RGB2GRAY)
        g = g.astype(np.float64)
        weight = np.clip(g - (np.median(g) + g.max()) / 2, 0, None)
        cx, cy = (weight * xx).sum() / weight.sum(), (weight * yy).sum() / weight.sum()
        assert abs(cx - 85.0) < 0.5 and abs(cy - 42.0) < 0.5, (seed, cx, cy)


def test_camera_effects_keep_tone_and_structure():
    ratios, corrs = [], []
    for seed in range(50):
        img, out = _frame(seed)
        ratios.append(out.mean() / img.mean())
        a = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).ravel().astype(np.float64)
        b = cv2.cvtColor(out, cv2.COLOR_RGB2GRAY).ravel().astype(np.float64)
        if a.std() > 8:
            corrs.append(np.corrcoef(a, b)[0, 1])
    assert 0.5 < min(ratios) and max(ratios) < 1.6  # exposure / gamma within a camera's range
    assert max(abs(r - 1) for r in ratios) > 0.1  # but they do change the exposure
    assert min(corrs) > 0.8  # the content stays recognisable
    assert np.mean(corrs) < 0.999  # and is changed (noise, blur, JPEG)
