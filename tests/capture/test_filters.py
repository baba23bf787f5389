"""The One Euro filter: the paper's algorithm element by element, lag against the first-order closed form,
speed adaptation, smoothing, non-uniform time, NaN samples; HandFilter per side."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handkit.capture.filters import HandFilter, OneEuroFilter, step_response_lag_s

TAU_1HZ = 1.0 / (2.0 * math.pi)


def reference_one_euro(xs, ts, min_cutoff, beta, d_cutoff):
    """Casiez et al. 2012, Algorithm 1, for one scalar, written out independently."""

    def alpha(dt, cutoff):
        return 1.0 / (1.0 + 1.0 / (2.0 * math.pi * cutoff) / dt)

    out, x_hat, dx_hat, t_prev = [], None, 0.0, None
    for x, t in zip(xs, ts):
        if x_hat is None:
            x_hat = x
        else:
            dt = t - t_prev
            dx_hat = dx_hat + alpha(dt, d_cutoff) * ((x - x_hat) / dt - dx_hat)
            x_hat = x_hat + alpha(dt, min_cutoff + beta * abs(dx_hat)) * (x - x_hat)
        t_prev = t
        out.append(x_hat)
    return np.array(out)


def test_matches_the_scalar_algorithm_element_by_element():
    rng = np.random.default_rng(0)
    ts = np.cumsum(rng.uniform(0.01, 0.08, 60))  # non-uniform sampling
    xs = np.cumsum(rng.normal(0.0, 5.0, (60, 21, 3)), axis=0)
    f = OneEuroFilter(1.5, 0.02, 2.0)
    out = np.stack([f(x, t) for x, t in zip(xs, ts)])
    for j, c in ((0, 0), (8, 2), (20, 1)):
        np.testing.assert_allclose(out[:, j, c], reference_one_euro(xs[:, j, c], ts, 1.5, 0.02, 2.0), rtol=1e-12)
    # A 0-d sample works too.
    g = OneEuroFilter(1.5, 0.02, 2.0)
    np.testing.assert_allclose([g(x, t) for x, t in zip(xs[:, 8, 2], ts)], out[:, 8, 2], rtol=1e-12)


def test_first_sample_and_actual_dt():
    for dt in (0.1, 0.03):
        f = OneEuroFilter(1.0, 0.0)
        np.testing.assert_array_equal(f(np.array([3.0, -2.0]), 10.0), [3.0, -2.0])  # passed unchanged
        # beta = 0: a plain low-pass with a = 1 / (1 + tau / dt) from the actual interval.
        a = 1.0 / (1.0 + TAU_1HZ / dt)
        np.testing.assert_allclose(f(np.array([4.0, -2.0]), 10.0 + dt), [3.0 + a, -2.0])


def test_step_lag_matches_first_order_closed_form():
    """beta = 0: f_c = min_cutoff, a first-order low-pass, whose 90 % rise time is -ln(0.1) tau.

    Measured: 0.3706 s at 30 fps (closed form 0.3665 s; the discrete filter adds ~0.15 frame),
    0.3688 s at 60 fps, 0.3666 s at 1000 fps.
    """
    closed = -math.log(0.1) * TAU_1HZ
    lag30 = step_response_lag_s(lambda: OneEuroFilter(1.0, 0.0), 30.0)
    assert lag30 == pytest.approx(closed, rel=0.02)
    assert abs(lag30 - closed) < 0.2 / 30.0
    assert step_response_lag_s(lambda: OneEuroFilter(1.0, 0.0), 1000.0) == pytest.approx(closed, rel=1e-3)
    # At min_cutoff 2 Hz the lag halves.
    assert step_response_lag_s(lambda: OneEuroFilter(2.0, 0.0), 1000.0) == pytest.approx(closed / 2, rel=1e-3)


def ramp_lag_s(beta: float, fps: float = 30.0, speed: float = 100.0) -> float:
    """Steady-state lag s behind a ramp of ``speed`` units/s: (x - x̂) / speed after 10 s."""
    f = OneEuroFilter(1.0, beta)
    t = np.arange(int(10 * fps)) / fps
    y = [f(np.array([speed * ti]), ti)[0] for ti in t]
    return (speed * t[-1] - y[-1]) / speed


def test_beta_reduces_lag_on_a_moving_signal():
    """Measured at 30 fps, 100 units/s: 0.159 s (beta 0, = tau exactly), 0.047 s (0.01), 0.011 s (0.1);
    unit-step lag 0.371 / 0.338 / 0.201 s."""
    lags = [ramp_lag_s(beta) for beta in (0.0, 0.01, 0.1)]
    assert lags[0] == pytest.approx(TAU_1HZ, rel=1e-3)  # a discrete first-order low-pass lags a ramp by tau
    assert lags[0] > 3 * lags[1] and lags[1] > 3 * lags[2]
    steps = [step_response_lag_s(lambda b=beta: OneEuroFilter(1.0, b), 30.0) for beta in (0.0, 0.01, 0.1)]
    assert steps[0] > steps[1] > steps[2]


def test_constant_noisy_signal_is_smoothed():
    """White noise (std 2 mm) around a constant at 30 fps: std x 0.31 at beta 0 (the first-order value
    sqrt(a / (2 - a)) = 0.308), x 0.35 at beta 0.01; asserted: reduced at least 2.5-fold."""
    fps, n = 30.0, 900
    rng = np.random.default_rng(1)
    noise = 50.0 + rng.normal(0.0, 2.0, (n, 21, 3))
    a = 1.0 / (1.0 + TAU_1HZ * fps)
    for beta in (0.0, 0.01):
        f = OneEuroFilter(1.0, beta)
        out = np.stack([f(x, i / fps) for i, x in enumerate(noise)])[int(fps):]
        ratio = out.std() / noise[int(fps):].std()
        assert ratio < 1 / 2.5
        if beta == 0.0:
            assert ratio == pytest.approx(math.sqrt(a / (2 - a)), rel=0.1)


def test_nan_samples_leave_the_state_alone():
    rng = np.random.default_rng(2)
    ts = np.cumsum(rng.uniform(0.02, 0.05, 40))
    xs = np.cumsum(rng.normal(0.0, 3.0, (40, 3)), axis=0)
    gappy = xs.copy()
    gappy[10:14, 1] = np.nan  # element 1 missing for 4 samples
    gappy[:5, 2] = np.nan  # element 2 missing from the start
    f = OneEuroFilter(1.0, 0.05)
    out = np.stack([f(x, t) for x, t in zip(gappy, ts)])
    assert np.isnan(out[10:14, 1]).all() and np.isnan(out[:5, 2]).all()
    # Element 0 never notices; element 1 continues as if the NaN samples had never been given
    # (dt from its last finite sample); element 2 starts at its first finite sample.
    np.testing.assert_allclose(out[:, 0], reference_one_euro(xs[:, 0], ts, 1.0, 0.05, 1.0), rtol=1e-12)
    keep = np.r_[0:10, 14:40]
    np.testing.assert_allclose(out[keep, 1], reference_one_euro(xs[keep, 1], ts[keep], 1.0, 0.05, 1.0), rtol=1e-12)
    np.testing.assert_allclose(out[5:, 2], reference_one_euro(xs[5:, 2], ts[5:], 1.0, 0.05, 1.0), rtol=1e-12)
    # An all-NaN sample is harmless.
    assert np.isnan(f(np.full(3, np.nan), ts[-1] + 1.0)).all()
    assert np.isfinite(f(xs[-1], ts[-1] + 1.1)).all()


def test_reset_and_bounds():
    f = OneEuroFilter(1.0, 0.0)
    f(np.zeros(3), 0.0)
    assert f(np.ones(3), 0.1)[0] < 1.0
    f.reset()
    np.testing.assert_array_equal(f(np.ones(2), 0.0), [1.0, 1.0])  # new shape and time accepted after reset
    with pytest.raises(ValueError, match="does not increase"):
        f(np.ones(2), 0.0)
    with pytest.raises(ValueError, match="shape"):
        f(np.ones(3), 1.0)
    with pytest.raises(ValueError, match="finite"):
        f(np.ones(2), float("nan"))
    for kwargs, name in (({"min_cutoff_hz": 0.0, "beta": 0.0}, "min_cutoff_hz"),
                         ({"min_cutoff_hz": 1.0, "beta": -1.0}, "beta"),
                         ({"min_cutoff_hz": 1.0, "beta": 0.0, "d_cutoff_hz": float("nan")}, "d_cutoff_hz")):
        with pytest.raises(ValueError, match=name):
            OneEuroFilter(**kwargs)
    with pytest.raises(ValueError, match="fps"):
        step_response_lag_s(lambda: OneEuroFilter(1.0, 0.0), 0.0)


def test_hand_filter_per_side_and_reset():
    hf = HandFilter(1.0, 0.0)
    rel0, rel1 = np.zeros((21, 3)), np.ones((21, 3))
    hf("left", 0.0, rel0, np.array([0.0, 0.0, 500.0]))
    hf("right", 0.0, rel1, np.array([100.0, 0.0, 500.0]))
    rel, wrist = hf("left", 0.1, rel1, np.array([50.0, 0.0, 500.0]))
    assert 0 < rel[5, 0] < 1 and 0 < wrist[0] < 50  # smoothed against the left hand's own past
    rel, wrist = hf("right", 0.1, rel1, np.array([100.0, 0.0, 500.0]))
    np.testing.assert_allclose(wrist, [100.0, 0.0, 500.0])  # the right hand did not move
    # A lost and re-acquired left hand starts where it is now, not sliding in from where it was.
    hf.reset("left")
    rel, wrist = hf("left", 0.2, rel0, np.array([400.0, 0.0, 500.0]))
    np.testing.assert_array_equal(wrist, [400.0, 0.0, 500.0])
    np.testing.assert_array_equal(rel, rel0)
    with pytest.raises(ValueError, match="side"):
        hf("unknown", 0.3, rel0, np.zeros(3))
    with pytest.raises(ValueError, match="side"):
        hf.reset("both")
