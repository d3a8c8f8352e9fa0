"""What the discrepancy workflows find: the statuses, the result both workflows return
(`DiagnosisResult`, its JSON form), and the open-loop workflow's models and rounds."""

from __future__ import annotations

import dataclasses
import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

from cabledamp.core.fileio import to_plain
from cabledamp.core.params import Params
from cabledamp.derivation.effects import FIT
from cabledamp.diagnosis import record, refit
from cabledamp.diagnosis.evidence import (
    DiscoveredTerm,
    Location,
    NoiseFloor,
    UnexplainedRest,
    Withdrawal,
)


class Status(enum.StrEnum):
    """A candidate after its refit."""

    OK = "ok"  # fitted, its parameters distinguishable from absent
    ABSENT = "absent"  # fitted, its parameters indistinguishable from absent
    FAILED = "failed"  # the refit failed numerically
    NOT_TRIED = "not_tried"  # the record cannot show it (cables a controller keeps taut)


class Workflow(enum.StrEnum):
    """Which workflow made a diagnosis."""

    OPEN_LOOP = "open_loop"
    CLOSED_LOOP = "closed_loop"


class Missing(enum.StrEnum):
    """The words of ``missing_effect`` besides the named effects."""

    NONE = "none"  # nothing is missing
    UNEXPLAINED = "unexplained"  # a rest none of the named effects explains


@dataclass(frozen=True)
class CandidateSummary:
    """One candidate of one round, as either workflow judged it: its status, the verdict,
    its held-out x_n gap, the round's score (open loop: the penalized gap; closed loop: the
    held-out score in noise units) and its relative improvement on the current model's."""

    name: str
    status: Status
    passes: bool
    verdict: str
    gap: float
    score: float
    improvement: float


@dataclass(frozen=True)
class RoundSummary:
    """One round of the forward selection, in either workflow: the model the candidates
    extend (its effects, held-out gap and score), the candidates, which one was added."""

    model_effects: tuple[str, ...]
    model_gap: float
    model_score: float
    added: str | None
    candidates: tuple[CandidateSummary, ...]


class DiagnosisResult(ABC):
    """What a discrepancy workflow returns, open loop (`Diagnosis`) or closed loop
    (`cabledamp.diagnosis.loop_workflow.LoopDiagnosis`): the missing effects, the held-out
    gap before and after, the extended parameter set, the rounds; and one JSON form, the
    shared keys first, then the workflow's own evidence (non-finite numbers as null)."""

    workflow: ClassVar[Workflow]
    missing_effects: list[str]
    parameters: Params
    source: str
    gap_before: float  # held-out x_n gap of the paper model
    gap_after: float  # held-out x_n gap of the final model

    @abstractmethod
    def rounds_summary(self) -> list[RoundSummary]:
        """The rounds of the forward selection, in the shared form."""

    @abstractmethod
    def evidence(self) -> dict[str, Any]:
        """The workflow's own keys of the JSON form."""

    @property
    def missing_effect(self) -> str:
        """The first missing effect, or "none"."""
        return self.missing_effects[0] if self.missing_effects else Missing.NONE.value

    @property
    def named(self) -> list[str]:
        """The named effects added to the model (without "unexplained")."""
        return [e for e in self.missing_effects if e != Missing.UNEXPLAINED]

    def as_json(self) -> dict[str, Any]:
        """The JSON form: the shared keys, then the workflow's evidence."""
        out: dict[str, Any] = {
            "workflow": self.workflow.value,
            "missing_effect": self.missing_effect,
            "missing_effects": list(self.missing_effects),
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "parameters": dict(self.parameters),
            "rounds": self.rounds_summary(),
        }
        out.update(self.evidence())
        plain = to_plain(out)
        assert isinstance(plain, dict)
        return plain


@dataclass(frozen=True)
class CandidateResult:
    """One model's refit and score: the baseline, a candidate, or a model of the selection.

    Built by keyword; a changed copy is made with `dataclasses.replace`."""

    name: str
    params: Params
    effect_params: dict[str, float]
    std: dict[str, float]
    gap: float
    score: float
    improvement: float
    threshold: float
    n_added: int
    nominal_shift: dict[str, float]
    fit: refit.Fit | None = None
    effects: tuple[str, ...] = ()
    status: Status = Status.OK
    note: str = ""
    own: tuple[str, ...] = ()  # the candidate's own effect keys (its ranking line)
    # the held-out gaps of the drive encoders phi1, phi2 and their penalized improvement
    # against the current model's (1 - mean of the two ratios times the penalty factor)
    encoder_gaps: tuple[float, float] = (float("nan"), float("nan"))
    encoder_improvement: float = float("nan")
    encoder_threshold: float = float("inf")

    def own_params(self) -> tuple[dict[str, float], dict[str, float]]:
        """The candidate's own effect parameters and their standard errors."""
        keys = self.own or tuple(self.effect_params)
        vals = {k: v for k, v in self.effect_params.items() if k in keys}
        return vals, {k: v for k, v in self.std.items() if k in vals}

    @property
    def passes_x_n(self) -> bool:
        """The recorded x_n's held-out gap beats the family's threshold."""
        return bool(self.improvement > self.threshold)

    @property
    def x_n_not_worse(self) -> bool:
        """The raw x_n held-out gap is not above the current model's."""
        # 1 - improvement = score / reference gap
        return bool((1.0 - self.improvement) * self.gap <= self.score)

    @property
    def passes_encoders(self) -> bool:
        """The drive encoders' held-out gaps beat the encoder threshold while x_n's gap is
        not worse (an effect seen mostly in the drives, e.g. a mode coupled by the cables)."""
        return bool(self.encoder_improvement > self.encoder_threshold and self.x_n_not_worse)

    @property
    def passes(self) -> bool:
        """Beats its threshold on x_n or on the encoders with parameters distinguishable from
        absent."""
        return self.status == Status.OK and (self.passes_x_n or self.passes_encoders)

    @property
    def verdict(self) -> str:
        """The ranking's word on it: which test it passes, else why not."""
        if self.passes:
            return "passes" if self.passes_x_n else "passes on the encoders"
        return self.note or "below threshold"

    def summarized(self) -> CandidateSummary:
        """The candidate in the shared form of both workflows."""
        return CandidateSummary(
            self.name,
            self.status,
            self.passes,
            self.verdict,
            self.gap,
            self.score,
            self.improvement,
        )

    def summary(self) -> dict[str, object]:
        """JSON-ready summary (no arrays)."""
        return {
            "name": self.name,
            "status": self.status.value,
            "note": self.note,
            "gap": self.gap,
            "score": self.score,
            "improvement": self.improvement,
            "threshold": self.threshold,
            "encoder_gaps": list(self.encoder_gaps),
            "encoder_improvement": self.encoder_improvement,
            "encoder_threshold": self.encoder_threshold,
            "passes": self.passes,
            "n_added_parameters": self.n_added,
            "effect_parameters": self.own_params()[0],
            "std_errors": self.own_params()[1],
            "nominal_shift_relative": self.nominal_shift,
            "family": FIT[self.name].family if self.name in FIT else "",
        }


@dataclass
class Step:
    """One round of the forward selection: the model it started from and its ranking."""

    effects: tuple[str, ...]
    gap: float
    ranking: list[CandidateResult]
    added: str | None


def additions(steps: list[Step], final: CandidateResult) -> list[tuple[str, float, float]]:
    """Each named effect in the order added, with the held-out gap before and after: the
    model with the addition as refit fairly in the next round (or the final model)."""
    out = []
    for k, st in enumerate(steps):
        if st.added is not None:
            after = steps[k + 1].gap if k + 1 < len(steps) else final.gap
            out.append((st.added, st.gap, after))
    return out


@dataclass
class Diagnosis(DiagnosisResult):
    """The result of the open-loop workflow."""

    workflow: ClassVar[Workflow] = Workflow.OPEN_LOOP

    missing_effects: list[str]
    gap_before: float
    gap_after: float
    parameters: Params
    baseline: CandidateResult
    final: CandidateResult
    steps: list[Step]
    data: record.Data
    start: Params
    location: Location
    noise: NoiseFloor
    channel_gaps: dict[str, dict[str, float]] = field(default_factory=dict)
    rest: UnexplainedRest | None = None  # None when the named effects explain the record
    discovered: list[DiscoveredTerm] = field(default_factory=list)
    # named effects withdrawn once the discovered terms were in the model (their test again)
    withdrawn: list[Withdrawal] = field(default_factory=list)
    unexplained_gap: float = float("nan")  # the named effects' gap, before discovered terms
    source: str = ""

    @property
    def ranking(self) -> list[CandidateResult]:
        """The first round's ranking (every candidate against the paper model)."""
        return self.steps[0].ranking if self.steps else []

    @property
    def chosen(self) -> CandidateResult:
        """The final model (the baseline when no effect is named)."""
        return self.final

    def gap_sequence(self) -> list[dict[str, str | float]]:
        """Gap before, after each addition, and of the final model."""
        out: list[dict[str, str | float]] = [{"model": "paper model", "gap": self.gap_before}]
        effects: list[str] = []
        for added, _, gap in additions(self.steps, self.final):
            effects.append(added)
            out.append({"model": "+ " + " + ".join(effects), "added": added, "gap": gap})
        for w in self.withdrawn:
            effects.remove(w.effect)
            out.append(
                {
                    "model": "with the discovered terms, - " + w.effect,
                    "withdrawn": w.effect,
                    "gap": w.gap_without,
                }
            )
        out.append({"model": "final", "gap": self.gap_after})
        return out

    def nominal_shift(self) -> dict[str, float]:
        """Relative shift of the nominal parameters from the baseline to the final model."""
        return _shift(self.baseline, self.final)

    def rounds_summary(self) -> list[RoundSummary]:
        """The rounds of the forward selection, in the shared form."""
        return [
            RoundSummary(
                st.effects, st.gap, st.gap, st.added, tuple(c.summarized() for c in st.ranking)
            )
            for st in self.steps
        ]

    def evidence(self) -> dict[str, Any]:
        """The open-loop evidence: gaps, parameters and errors, rankings, noise floor, the
        rest, discovered terms, location, the record's split."""
        final = self.final
        return {
            "gaps": self.gap_sequence(),
            "effect_parameters": final.effect_params,
            "effect_std_errors": {k: v for k, v in final.std.items() if k in final.effect_params},
            "nominal_parameters_before": {k: self.baseline.params[k] for k in refit.NOMINAL_FREE},
            "nominal_std_errors_before": {
                k: v for k, v in self.baseline.std.items() if k in refit.NOMINAL_FREE
            },
            "nominal_shift_relative": self.nominal_shift(),
            "ranking": [c.summary() for c in self.ranking],
            "selection": [
                {
                    "model_effects": list(st.effects),
                    "model_gap": st.gap,
                    "added": st.added,
                    "ranking": [c.summary() for c in st.ranking],
                }
                for st in self.steps
            ],
            "noise_floor": dataclasses.asdict(self.noise),
            "unexplained_rest": dataclasses.asdict(self.rest) if self.rest is not None else {},
            "discovered_terms": [t.to_json() for t in self.discovered],
            "withdrawn_effects": [dataclasses.asdict(w) for w in self.withdrawn],
            "channel_gaps": self.channel_gaps,
            "location": dataclasses.asdict(self.location),
            "split": {
                "blocks": [
                    {
                        "start_s": float(self.data.t[a]),
                        "stop_s": float(self.data.t[b - 1]),
                        "use": k,
                    }
                    for a, b, k in self.data.blocks
                ],
                "drift_cutoff_hz": record.DRIFT_CUTOFF_HZ,
            },
        }


def _shift(base: CandidateResult, other: CandidateResult) -> dict[str, float]:
    return {
        k: (other.params[k] - base.params[k]) / base.params[k]
        for k in refit.NOMINAL_FREE
        if base.params[k] != 0
    }
