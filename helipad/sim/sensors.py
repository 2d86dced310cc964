"""Simulated sensors: sampled at their own rate, with bias and white noise.

``AltitudeSensor`` stands for the Bebop 2's ``AltitudeChanged`` (sonar/baro
fused, about 5 Hz, metres above take-off); ``SpeedSensor`` for its
``SpeedChanged`` (ground speed, about 5 Hz). Readings are produced only on
their sample instants (message time in ns); between them the consumer holds
the last one, as a subscriber would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class SensorParams:
    """Rate and error model of one sensor.

    Attributes
    ----------
    rate_hz : float
        Sample rate.
    noise_sigma : float
        Standard deviation of the white noise, in the reading's unit.
    bias : float
        Offset added to every reading (its start value when it drifts).
    bias_drift_sigma : float
        The bias drifts as a random walk: standard deviation of its change over one
        second, in the reading's unit (a baro's slow drift); 0, a constant bias.
    """

    rate_hz: float = 5.0
    noise_sigma: float = 0.0
    bias: float = 0.0
    bias_drift_sigma: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate_hz > 0 or self.noise_sigma < 0 or self.bias_drift_sigma < 0:
            raise ValueError("rate_hz must be positive, noise_sigma and bias_drift_sigma >= 0")

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)


class SampledSensor:
    """A sensor that reads ``truth + bias + noise`` once per period."""

    def __init__(self, params: SensorParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._next_ns: int | None = None
        self._bias = params.bias

    def sample(self, stamp_ns: int, truth: ArrayLike) -> NDArray[np.float64] | None:
        """The reading at ``stamp_ns`` if one is due, else ``None``."""
        if self._next_ns is not None and stamp_ns < self._next_ns:
            return None
        base_ns = stamp_ns if self._next_ns is None else self._next_ns
        self._next_ns = base_ns + self.params.period_ns
        t = np.asarray(truth, dtype=np.float64)
        noise = self._rng.normal(0.0, self.params.noise_sigma, size=t.shape)
        if self.params.bias_drift_sigma > 0:  # drawn only then: other streams stay as they were
            step = self.params.bias_drift_sigma * np.sqrt(self.params.period_ns * 1e-9)
            self._bias += float(self._rng.normal(0.0, step))
        return t + self._bias + noise


#: Bebop-like altitude: 5 Hz, 2 cm noise, no bias.
ALTITUDE_DEFAULT = SensorParams(rate_hz=5.0, noise_sigma=0.02, bias=0.0)
#: Bebop-like ground speed (optical flow, filtered on board): 5 Hz, 1.5 cm/s noise.
SPEED_DEFAULT = SensorParams(rate_hz=5.0, noise_sigma=0.015, bias=0.0)


class AltitudeSensor(SampledSensor):
    """Height above the take-off plane (the pad plane), metres, never negative."""

    def __init__(self, rng: np.random.Generator, params: SensorParams = ALTITUDE_DEFAULT) -> None:
        super().__init__(params, rng)

    def read(self, stamp_ns: int, z_m: float) -> float | None:
        value = self.sample(stamp_ns, [z_m])
        return None if value is None else max(float(value[0]), 0.0)


class SpeedSensor(SampledSensor):
    """Horizontal ground velocity in body axes ``(vx, vy)``, m/s."""

    def __init__(self, rng: np.random.Generator, params: SensorParams = SPEED_DEFAULT) -> None:
        super().__init__(params, rng)

    def read(self, stamp_ns: int, velocity_b: ArrayLike) -> NDArray[np.float64] | None:
        return self.sample(stamp_ns, velocity_b)
