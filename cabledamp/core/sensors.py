"""The stand's sensors as the parameter file describes them (Sec. 4's measurement chain).

The drive angles come from the drives' own feedback (resolver-class encoders of
``enc_counts_1``, ``enc_counts_2`` counts a revolution, each with white noise ``sigma_phi``
besides its quantization), the tip position from a laser tracker (white noise ``sigma_xn``,
readings in steps of ``xn_resolution``).  `Sensors` turns these keys into what the design and
the simulations need: the quantization steps, the variance a reading's error has (quantization
as a uniform error of its step, q^2 / 12) and readings of a true signal as the stand gives them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cabledamp.core.params import Params, controller_setting


def quantize(signal: np.ndarray, step: float) -> np.ndarray:
    """Round to a multiple of ``step`` (no rounding for ``step = 0``)."""
    return signal if step <= 0.0 else np.round(signal / step) * step


@dataclass(frozen=True)
class Sensors:
    """Resolution and noise of the tracker and the two encoders (zero: continuous, noise-free)."""

    enc_counts: tuple[float, float]  # counts a revolution of drive 1, drive 2 (0: continuous)
    sigma_phi: float  # rad, encoder noise besides its quantization, 1 sigma
    sigma_xn: float  # m, tracker noise, 1 sigma
    xn_resolution: float  # m, tracker reading step (0: continuous)

    @classmethod
    def of(cls, params: Params) -> Sensors:
        """The sensors a parameter set describes (their documented defaults when absent)."""
        return cls(
            enc_counts=(
                controller_setting(params, "enc_counts_1"),
                controller_setting(params, "enc_counts_2"),
            ),
            sigma_phi=controller_setting(params, "sigma_phi"),
            sigma_xn=controller_setting(params, "sigma_xn"),
            xn_resolution=controller_setting(params, "xn_resolution"),
        )

    @property
    def phi_steps(self) -> tuple[float, float]:
        """Encoder quantization steps [rad] (0: continuous)."""
        c1, c2 = self.enc_counts
        return (2.0 * math.pi / c1 if c1 > 0 else 0.0, 2.0 * math.pi / c2 if c2 > 0 else 0.0)

    @property
    def steps(self) -> tuple[float, float, float]:
        """Quantization steps of [x_n, phi1, phi2] (0: continuous)."""
        return (self.xn_resolution, *self.phi_steps)

    @property
    def noise(self) -> tuple[float, float, float]:
        """White noise of [x_n, phi1, phi2] besides the quantization, 1 sigma."""
        return (self.sigma_xn, self.sigma_phi, self.sigma_phi)

    @property
    def error_sigma(self) -> tuple[float, float, float]:
        """1-sigma error of a reading of [x_n, phi1, phi2]: noise and quantization (q^2/12)."""
        e = [math.sqrt(s * s + q * q / 12.0) for s, q in zip(self.noise, self.steps, strict=True)]
        return (e[0], e[1], e[2])

    def noise_samples(self, n: int, seed: int = 0) -> np.ndarray:
        """White noise of [x_n, phi1, phi2] for n samples (n x 3), quantization not included."""
        return np.random.default_rng(seed).standard_normal((n, 3)) * np.array(self.noise)

    def read(self, true: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Readings of true [x_n, phi1, phi2] (n x 3): the noise added, then quantized."""
        y = np.asarray(true, float) + (0.0 if noise is None else noise)
        return np.column_stack([quantize(y[:, j], q) for j, q in enumerate(self.steps)])

    def describe(self) -> str:
        """One line for reports."""
        enc = ", ".join(f"2^{math.log2(c):.4g}" if c > 0 else "continuous" for c in self.enc_counts)
        res = f"{self.xn_resolution * 1e6:g} um steps" if self.xn_resolution > 0 else "continuous"
        return (
            f"encoders {enc} counts a revolution (+{self.sigma_phi:.3g} rad noise), tracker "
            f"{self.sigma_xn * 1e6:g} um noise, {res}"
        )
