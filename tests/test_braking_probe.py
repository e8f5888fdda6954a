"""The braking probe's analysis (benchmarks/braking_probe.py, used by bench_braking.py): on
motions the envelope model itself flies, it reads the onset and the stopping distance, and
its fit holds them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


def synthetic_run(speed: float, delay: float, deceleration: float, jerk: float) -> list:
    """The braking model's own motion, north at `speed`, sampled at 50 Hz from 1 s before the
    cut (t = 10 s) to 8 s after, as the probe's truth samples."""
    import numpy as np
    from braking_probe import TruthSample, model_along

    t = np.arange(9.0, 18.0, 0.02)
    along = np.where(t < 10.0, speed * (t - 10.0), model_along(np.maximum(t - 10.0, 0.0),
                                                               speed, delay, deceleration, jerk))
    v = np.gradient(along, t)
    return [TruthSample(float(tk), np.array([a, 0.0, 0.0]), np.array([vk, 0.0, 0.0]))
            for tk, a, vk in zip(t, along, v)]


def test_the_braking_probe_measures_and_fits_a_known_braking() -> None:
    """On motions the envelope model itself flies (delay 0.6 s, 2 m/s^2, jerk 4), `analyse`
    reads the onset and the stopping distance, and `fit_envelope` finds a model that holds
    them within its spread."""
    from braking_probe import analyse, envelope_error, fit_envelope, model_stop_distance

    runs = [analyse(synthetic_run(v, 0.6, 2.0, 4.0), 10.0, "model", None) for v in (0.5, 1, 2)]
    for run, v in zip(runs, (0.5, 1, 2)):
        assert run.speed == pytest.approx(v, abs=0.02) and run.lateral < 1e-9
        assert run.delay == pytest.approx(0.6 + 0.3 / 4.0 * 2, abs=0.12)  # onset at 0.3 m/s^2
        assert run.stop_distance == pytest.approx(model_stop_distance(v, 0.6, 2.0, 4.0), abs=0.02)
    fitted = fit_envelope(runs, jerk=4.0, tolerance=0.03)["horizontal"]
    assert fitted["along_error"] <= 0.03 and fitted["spread"] <= 0.03
    assert envelope_error(runs, fitted["delay"], fitted["horizontal"], 4.0) <= 0.03
    # a model that stops sooner than the motion does leaves it
    assert envelope_error(runs, 0.3, 6.0, 4.0) > 0.3
