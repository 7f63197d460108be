"""Temporal smoothing of one track's heading, and a measurement of what it costs in lag.

The default is an alpha-beta filter (the steady-state Kalman filter of a constant-rate heading): it follows a
steadily turning target without a standing lag, where an exponential average always trails a ramp by
(1 - a) / a frames. `measure_lag` drives a filter with a ramp, a step and noise at the service's frame rate,
so the figures the service reports are measured on the filter it runs, not derived from a formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class HeadingFilter:
    kind: str = "alpha_beta"  # "alpha_beta", "ema" or "none"
    alpha: float = 0.5
    beta: float = 0.1
    value: float | None = None
    rate: float = 0.0  # deg/s
    last_t: float | None = None

    def update(self, measured: float, t: float) -> float:
        if self.value is None or self.last_t is None or self.kind == "none":
            self.value, self.rate, self.last_t = measured, 0.0, t
            return measured
        dt = max(t - self.last_t, 1e-6)
        self.last_t = t
        if self.kind == "ema":
            self.value += self.alpha * (measured - self.value)
            return self.value
        predicted = self.value + self.rate * dt
        residual = measured - predicted
        self.value = predicted + self.alpha * residual
        self.rate += self.beta * residual / dt
        return self.value


@dataclass(frozen=True)
class LagReport:
    ramp_lag_ms: float  # steady-state delay behind a constant-rate turn (10 °/s)
    step_90_ms: float  # time to cover 90% of a step
    overshoot_pct: float  # beyond the step
    noise_ratio: float  # output noise std over input noise std (white input noise)


def measure_lag(kind: str, alpha: float, beta: float, rate_hz: float = 30.0) -> LagReport:
    dt = 1.0 / rate_hz
    n = int(6 * rate_hz)
    t = np.arange(n) * dt

    def run(signal: np.ndarray) -> np.ndarray:
        f = HeadingFilter(kind, alpha, beta)
        return np.array([f.update(float(v), float(tt)) for v, tt in zip(signal, t, strict=True)])

    ramp = 10.0 * t
    out = run(ramp)
    tail = slice(n // 2, None)
    ramp_lag = float(np.mean(ramp[tail] - out[tail]) / 10.0)
    step = np.where(t >= 1.0, 1.0, 0.0)
    out = run(step)
    after = np.flatnonzero((t >= 1.0) & (out >= 0.9))
    step_90 = float(t[after[0]] - 1.0) if after.size else math.inf
    overshoot = float(max(out.max() - 1.0, 0.0) * 100)
    noise = np.random.default_rng(0).normal(0.0, 1.0, n)
    out = run(noise)
    ratio = float(np.std(out[n // 4 :]) / np.std(noise[n // 4 :]))
    return LagReport(ramp_lag * 1000, step_90 * 1000, overshoot, ratio)
