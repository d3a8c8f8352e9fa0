"""When a refit effect is indistinguishable from "absent": its parameters within two standard
errors of zero, a delay or lag below one sample, a cable that never slackens in the fitted
model.  Each effect's record names its test (`cabledamp.derivation.effects.FitSpec.absent`)."""

from __future__ import annotations

import numpy as np

from cabledamp.core.params import PARAMETER_NAMES
from cabledamp.derivation.effects import FIT
from cabledamp.diagnosis import record
from cabledamp.diagnosis.result import CandidateResult

MIN_SLACK_SAMPLES = 5  # a cable slackens when its computed tension is negative this often
# dry friction is confirmed on a drive when the equation error sees this fraction of the
# torque the output-error refit gives it
FRICTION_CONFIRMED = 1.0 / 3.0


def _significant(c: CandidateResult, key: str) -> bool:
    e = c.std.get(key, np.nan)
    return bool(np.isfinite(e) and c.effect_params[key] > 2.0 * e)


def any_significant(c: CandidateResult, data: record.Data) -> str:
    """At least one fitted parameter more than two standard errors from zero."""
    if not any(_significant(c, k) for k in FIT[c.name].fitted):
        return f"{FIT[c.name].quantity} within two standard errors of zero"
    return ""


def dry_friction(c: CandidateResult, data: record.Data) -> str:
    """A significant friction torque on a drive that the drive's equation error confirms
    (`cabledamp.diagnosis.equation_error.dry_friction_estimate`: at least `FRICTION_CONFIRMED`
    of it and more than two of its own standard errors, with a current sensor's offset drift
    fitted beside it)."""
    from cabledamp.diagnosis.equation_error import dry_friction_estimate

    reason = any_significant(c, data)
    if reason:
        return reason
    se: dict[str, float] = {}
    seen = dry_friction_estimate(data, c.params, c.effects, se)
    keys = [k for k in FIT[c.name].fitted if _significant(c, k)]
    if not any(
        seen[k] >= FRICTION_CONFIRMED * c.effect_params[k] and seen[k] > 2.0 * se[k] for k in keys
    ):
        fitted = ", ".join(f"{k} {c.effect_params[k]:.2g}" for k in keys)
        found = ", ".join(f"{k} {seen[k]:.2g} ± {se[k]:.1g}" for k in keys)
        return f"friction not confirmed by the drive equations ({fitted} N m fitted, {found} seen)"
    return ""


def time_constant(c: CandidateResult, data: record.Data) -> str:
    """A time constant of an excited drive of one sample or more, and significant."""
    keys = [k for k, on in zip(FIT[c.name].fitted, data.excited, strict=True) if on]
    keys = keys or list(FIT[c.name].fitted)
    if all(c.effect_params[k] < 1.0 / data.fs for k in keys):
        return f"{FIT[c.name].quantity} below one sample"
    if not any(_significant(c, k) for k in keys):
        return f"{FIT[c.name].quantity} within two standard errors of zero"
    return ""


def delay(c: CandidateResult, data: record.Data) -> str:
    """A delay of one sample or more, and significant."""
    (key,) = FIT[c.name].fitted
    if c.effect_params[key] < 1.0 / data.fs:
        return f"{FIT[c.name].quantity} below one sample"
    if not _significant(c, key):
        return f"{FIT[c.name].quantity} within two standard errors of zero"
    return ""


def significant_mass(c: CandidateResult, data: record.Data) -> str:
    """An added modal mass (the first fitted key) more than two standard errors from zero."""
    if not _significant(c, FIT[c.name].fitted[0]):
        return f"{FIT[c.name].quantity} within two standard errors of zero"
    return ""


def slackens(c: CandidateResult, data: record.Data) -> str:
    """A cable whose computed tension (Eq. (2)) is negative in the fitted model."""
    from cabledamp.numerics.simulate import Trajectory, cable_forces

    assert c.fit is not None
    sim = c.fit.sim
    traj = Trajectory(data.t, sim.states[:, :6], sim.names[:6])
    forces = cable_forces({k: c.params[k] for k in PARAMETER_NAMES}, traj)
    if int(np.sum(np.any(forces < 0.0, axis=1))) < MIN_SLACK_SAMPLES:
        return "no cable slackens in the fitted model"
    return ""


TESTS = {
    "any_significant": any_significant,
    "dry_friction": dry_friction,
    "time_constant": time_constant,
    "delay": delay,
    "significant_mass": significant_mass,
    "slackens": slackens,
}


def absent_reason(c: CandidateResult, data: record.Data) -> str:
    """Why a refit effect is indistinguishable from absent ("" when it is not), by the test
    its record names."""
    return TESTS[FIT[c.name].absent](c, data)
