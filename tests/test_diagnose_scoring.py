"""Which candidates diagnose names: effects indistinguishable from absent are not named, a
candidate passes on x_n or on the encoders (the scoring rules, on constructed results)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cabledamp.diagnosis import record

# records of the independent stand simulator (`stands.independent_stand`:
# hand-written right-hand side, scipy solve_ivp, other effect forms, excitations and noise);
# seed 100 and up were never used for calibration.  The full confusion runs are in
# benchmarks/bench_independent.py.


def _candidate(name: str, eff: dict[str, float], std: dict[str, float]):
    from cabledamp.derivation.effects import FIT
    from cabledamp.diagnosis.result import CandidateResult

    return CandidateResult(
        name=name,
        params={},
        effect_params=eff,
        std=std,
        gap=0.01,
        score=0.01,
        improvement=0.5,
        threshold=FIT[name].threshold,
        n_added=1,
        nominal_shift={},
    )


def test_effects_indistinguishable_from_absent_are_not_named() -> None:
    """Torques within two standard errors of zero, a delay or lag below one sample: absent,
    whatever the gap did; clearly non-zero parameters pass."""
    from cabledamp.diagnosis.absence import absent_reason, any_significant

    data = record.Data(
        t=np.arange(10) / 1000.0,
        fs=1000.0,
        u=np.zeros((10, 2)),
        d=np.zeros((10, 3)),
        y=np.zeros((10, 3)),
        raw={},
        train=np.ones(10, bool),
        test=np.ones(10, bool),
        blocks=[],
        pos0=np.zeros(3),
        vel0=np.zeros(3),
        excited=(True, False),
    )
    friction = _candidate(
        "coulomb_friction", {"tau_c1": 0.0, "tau_c2": 0.003}, {"tau_c1": 0.004, "tau_c2": 0.004}
    )
    assert "two standard errors" in absent_reason(friction, data)
    assert not friction.passes or absent_reason(friction, data)
    one_drive = _candidate(
        "coulomb_friction", {"tau_c1": 0.02, "tau_c2": 0.0}, {"tau_c1": 0.002, "tau_c2": 0.004}
    )
    assert any_significant(one_drive, data) == ""
    delay = _candidate("measurement_delay", {"tau_d": 0.6e-3}, {"tau_d": 1e-6})
    assert "one sample" in absent_reason(delay, data)
    lag = _candidate("actuator_lag", {"T_a1": 0.8e-3, "T_a2": 5e-3}, {"T_a1": 1e-5, "T_a2": 1e-5})
    assert "one sample" in absent_reason(lag, data)  # drive 2 is not excited
    mode = _candidate(
        "second_beam_mode",
        {"m_2": 0.01, "k_2": 1.0, "b_2": 0.0, "f_2": 60.0, "zeta_2": 0.02},
        {"m_2": float("nan")},
    )
    assert "two standard errors" in absent_reason(mode, data)


def test_a_candidate_passes_on_x_n_or_on_the_encoders() -> None:
    """The held-out test reads x_n and the drive encoders: an effect that leaves x_n's gap
    as it was but halves the encoders' passes; one that improves the encoders while x_n's gap
    grows does not; x_n's improvement alone passes as before."""
    from cabledamp.diagnosis.candidates import ENCODER_THRESHOLD, PENALTY, score_against

    current = dataclasses.replace(
        _candidate("second_beam_mode", {}, {}), gap=0.0200, encoder_gaps=(0.0100, 0.0120)
    )

    def scored(gap: float, enc: tuple[float, float]):
        c = dataclasses.replace(
            _candidate("second_beam_mode", {"m_2": 0.1}, {}),
            n_added=3,
            gap=gap,
            encoder_gaps=enc,
            encoder_threshold=ENCODER_THRESHOLD,
            score=gap * (1 + PENALTY * 3),
        )
        return score_against(c, current)

    halved = scored(0.0199, (0.0050, 0.0060))
    assert halved.encoder_improvement == pytest.approx(1 - 1.03 * 0.5)
    assert halved.passes and halved.passes_encoders and not halved.passes_x_n
    worse = scored(0.0205, (0.0050, 0.0060))
    assert not worse.passes
    same = scored(0.0199, (0.0099, 0.0119))
    assert same.encoder_improvement < ENCODER_THRESHOLD and not same.passes
    x_n = scored(0.0150, (0.0100, 0.0120))
    assert x_n.passes and x_n.passes_x_n and not x_n.passes_encoders
    assert not dataclasses.replace(x_n, status="absent").passes
