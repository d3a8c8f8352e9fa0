"""The evidence a diagnosis carries beside its models: where the residual is, the record's
noise floor, the unexplained rest, terms found beyond the list and effects withdrawn.

Each is a frozen dataclass whose field names are the keys of the JSON output
(`cabledamp.diagnosis.result.Diagnosis.as_json`, converted with `dataclasses.asdict`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from cabledamp.diagnosis import refit

NAN = float("nan")


@dataclass(frozen=True)
class TimeClues:
    """Where in time the x_n residual concentrates (1 s windows)."""

    worst_window_s: float
    worst_window_ratio: float
    median_window_ratio: float
    sweep_frequency_there_hz: float


@dataclass(frozen=True)
class SpectralPeak:
    """The residual spectrum's peak above the excited band and its prominence over the
    median there."""

    f_hz: float = NAN
    prominence: float = NAN


@dataclass(frozen=True)
class FrequencyClues:
    """Where in frequency the x_n residual lives, and the phase slope of measured over
    simulated x_n (a constant slope is a delay)."""

    residual_power_in_band: float
    max_coherence_in_band: float
    peak_above_band: SpectralPeak
    phase_slope_delay_s: float
    phase_slope_r2: float


@dataclass(frozen=True)
class Location:
    """Numbers that localize the paper model's residual: per equation, in time, in
    frequency, by operating condition."""

    excited_band_hz: tuple[float, float]
    equation_residual_rms: dict[str, float]
    equation_residual_scale: dict[str, float]
    time: TimeClues
    frequency: FrequencyClues
    conditions: dict[str, float]


@dataclass(frozen=True)
class NoiseFloor:
    """The held-out gap the record's measurement noise alone would leave, and the limit
    above which the final model's gap is unexplained."""

    tracker_noise_rms_m: float
    current_noise_rms_a: tuple[float, float]
    response_to_current_noise_rms_m: float
    gap_floor: float
    ratio_limit: float
    unexplained_above: float
    final_gap_over_floor: float


@dataclass(frozen=True)
class MeasurementFit:
    """Gain and quadratic term of the simulated x_n fitted to the output residual."""

    gain: float
    quadratic: float


@dataclass(frozen=True)
class UnexplainedRest:
    """Where the final model's rest lives: equation, frequencies, operating conditions."""

    equation: str
    equation_coherent_residual_over_scale: dict[str, float]
    measurement_gain_offset_quadratic_explains: float
    measurement_fit: MeasurementFit
    frequency_bands_hz: tuple[tuple[float, float], ...]
    peak_frequency_hz: float
    conditions: dict[str, float]
    gap_over_floor: float


@dataclass(frozen=True)
class DiscoveredTerm:
    """A term beyond the named effects, confirmed (or not) on held-out data; ``failed``
    says why the search itself failed ("" when it ran)."""

    equation: str
    expression: str
    coefficients: dict[str, float] = field(default_factory=dict)
    std_errors: dict[str, float] = field(default_factory=dict)
    gap_after: float = NAN
    improvement: float = NAN
    passes: bool = False
    in_parameter_file: bool = False
    fit: refit.Fit | None = field(default=None, repr=False, compare=False)
    failed: str = ""

    def to_json(self) -> dict[str, object]:
        """The JSON form: without the refit; a failed search as its reason only."""
        if self.failed:
            return {"equation": self.equation, "expression": self.expression, "failed": self.failed}
        return {
            "equation": self.equation,
            "expression": self.expression,
            "coefficients": self.coefficients,
            "std_errors": self.std_errors,
            "gap_after": self.gap_after,
            "improvement": self.improvement,
            "passes": self.passes,
            "in_parameter_file": self.in_parameter_file,
        }


@dataclass(frozen=True)
class Withdrawal:
    """A named effect withdrawn once the discovered terms were in the model: its test
    against the model with the terms and without it."""

    effect: str
    improvement: float
    threshold: float
    encoder_improvement: float
    gap_with: float
    gap_without: float
