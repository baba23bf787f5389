"""The renderer's compiled capsule z-buffer equals a vectorised numpy evaluation of the same
depth formula, bit for bit, on the capsules of real synthetic frames."""

from __future__ import annotations

import numpy as np
import pytest

from handkit import render
from handkit.data.synth import render_sample


def numpy_zbuffer(keep, lo, hi, params, sphere, zbuf, prim) -> None:
    """Reference: each capsule's near-surface depth over its whole box with numpy
    (:func:`handkit.render._axis_offsets`), then a strict z-test in list order."""
    for i in keep:
        (x0, y0), (x1, y1) = lo[i], hi[i]
        p = params[:, i, None, None]
        xs = np.arange(x0, x1).astype(np.float32)[None, :] - p[0]
        ys = np.arange(y0, y1).astype(np.float32)[:, None] - p[1]
        t, _, _, _, q, hz = render._axis_offsets(xs, ys, p, np.bool_(sphere[i]))
        z = t * p[9]
        z += p[8]
        t *= p[11]
        t += p[10]
        t *= hz
        z -= t
        z[q <= 0] = np.inf
        sub = zbuf[y0:y1, x0:x1]
        nearer = z < sub
        sub[nearer] = z[nearer]
        prim[y0:y1, x0:x1][nearer] = i


@pytest.mark.parametrize("kind, size", [("crops", 64), ("scenes", 128), ("scenes", 256)])
def test_compiled_zbuffer_matches_numpy_bit_for_bit(monkeypatch, kind, size):
    compiled = render._compiled_capsule_zbuffer()
    calls = []

    def both(keep, lo, hi, params, sphere, zbuf, prim):
        ref_z, ref_p = zbuf.copy(), prim.copy()
        numpy_zbuffer(keep, lo, hi, params, sphere, ref_z, ref_p)
        compiled(keep, lo, hi, params, sphere, zbuf, prim)
        calls.append((len(keep), np.array_equal(zbuf, ref_z), np.array_equal(prim, ref_p), (prim >= 0).sum()))

    monkeypatch.setattr(render, "_compiled_capsule_zbuffer", lambda: both)
    for index in range(6):
        render_sample(5, index, kind, size)
    assert len(calls) == 6
    assert all(n > 0 and covered > 0 for n, _, _, covered in calls), calls
    assert all(z_same and p_same for _, z_same, p_same, _ in calls), calls
