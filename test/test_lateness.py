"""The sliding-window lateness percentiles against numpy's nearest-rank percentiles of the same ticks."""

import numpy as np
import pytest

from snake_sim.engine.lateness import CEILING, RESOLUTION, LatenessWindow


def nearest_rank(values, qs):
    return np.percentile(values, qs, method="inverted_cdf")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_percentiles_match_nearest_rank_to_the_resolution_over_a_sliding_window(seed):
    rng = np.random.default_rng(seed)
    # Mostly on time (0.1 ms), some late ticks, a few stalls, some exact zeros: what a real-time run gives.
    xs = np.concatenate([rng.exponential(1e-4, 9000), rng.uniform(1e-3, 5e-3, 400), rng.uniform(0.02, 0.3, 20),
                         np.zeros(600)])
    rng.shuffle(xs)
    w = LatenessWindow(4000)
    for x in xs:
        w.add(float(x))
    qs = (1, 50, 90, 99, 99.9, 100)
    expected = nearest_rank(xs[-4000:], qs)
    got = w.percentiles(qs)
    assert len(w) == 4000 and w.count == len(xs)
    for g, e in zip(got, expected, strict=True):
        if e == 0:
            assert g == 0
        else:
            assert g == pytest.approx(e, rel=RESOLUTION / 2 + 1e-12)


def test_window_forgets_the_ticks_that_left_it():
    w = LatenessWindow(100)
    for _ in range(100):
        w.add(0.05)
    assert w.percentiles((50,))[0] == pytest.approx(0.05, rel=RESOLUTION)
    for _ in range(100):
        w.add(1e-4)
    assert w.percentiles((50, 100)) == pytest.approx((1e-4, 1e-4), rel=RESOLUTION)


def test_empty_tiny_huge_and_bad_values():
    w = LatenessWindow(10)
    assert w.percentiles((50, 99)) == (0.0, 0.0)
    w.add(1e-9)  # below the first bin: on time
    w.add(float("nan"))  # never from the session, but no garbage bin either
    assert w.percentiles((100,)) == (0.0,)
    w.add(1e9)
    assert w.percentiles((100,)) == (CEILING,)
    with pytest.raises(ValueError, match="window size"):
        LatenessWindow(0)
