"""Sec. 3-5: placed poles, controllability and eigenstructure, and the -20 dB claim."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from cabledamp.control import design as cd
from cabledamp.control import frequency as fr
from cabledamp.core.params import Params
from cabledamp.reports.claims import Claim


@dataclass(frozen=True)
class AtMostClaim(Claim):
    """A stated bound: match when the reproduced value is at or below the paper's."""

    @property
    def status(self) -> str:
        """'match' when reproduced <= paper."""
        return "match" if self.reproduced <= self.paper else "mismatch"


def _ctrb_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of the controllability matrix in balanced coordinates (SVD, relative 1e-9)."""
    scale = np.diag(sla.matrix_balance(A, permute=False, separate=True)[1][0])
    Ab = np.linalg.solve(scale, A @ scale)
    Bb = np.linalg.solve(scale, B)
    blocks = [Bb]
    for _ in range(A.shape[0] - 1):
        blocks.append(Ab @ blocks[-1])
    Cm = np.hstack(blocks)
    Cm = Cm / np.linalg.norm(Cm, axis=0, keepdims=True)
    sv = np.linalg.svd(Cm, compute_uv=False)
    return int(np.sum(sv > 1e-9 * sv[0]))


def _pole_claims(d: cd.Design) -> list[Claim]:
    out: list[Claim] = []
    achieved = cd.modal(d.placement.achieved)
    for f_req, mode in zip(sorted(d.f_hz), achieved, strict=True):
        out.append(
            Claim(
                d.where,
                f"{d.name}: placed pole {f_req:g} Hz, frequency",
                f_req,
                mode["f_hz"],
                "Hz",
                rel_tol=cd.POLE_TOL,
                note="eig(A - B K) of the gain placed on the model value's Jacobians",
            )
        )
        out.append(
            Claim(
                d.where,
                f"{d.name}: placed pole {f_req:g} Hz, damping",
                d.zeta,
                mode["zeta"],
                "",
                rel_tol=cd.POLE_TOL,
                note="; ".join(t.split(":")[0] + " trap handled" for t in d.placement.traps),
            )
        )
    return out


def claims(params: Params) -> list[Claim]:
    """The control claims of the paper for a parameter set."""
    designs = cd.all_designs(params)
    out: list[Claim] = []
    for d in designs.values():
        out += _pole_claims(d)
    pos, tor = designs["K_place1"], designs["K_place2"]
    out.append(
        Claim(
            "Sec. 3.1",
            "(A_1, B_phi) controllable: rank of [B, AB]",
            2.0,
            float(_ctrb_rank(pos.model.A, pos.model.B)),
            "",
            rel_tol=0.0,
            note=f"B_phi itself has rank {pos.placement.rank_B} (both cables act along x_n)",
        )
    )
    out.append(
        Claim(
            "Sec. 3.2",
            "(A_2, B_i) controllable: rank of [B, AB, ..., A^5 B]",
            6.0,
            float(_ctrb_rank(tor.model.A, tor.model.B)),
            "",
            rel_tol=0.0,
            note="balanced coordinates",
        )
    )
    figs = {"K_place1": "Fig. 13", "K_place2": "Fig. 14", "experiment": "Fig. 16"}
    for name, d in designs.items():
        r = fr.reduction(params, lambda f, d=d: fr.design_frf(d, f))
        out.append(
            AtMostClaim(
                f"Sec. 5, {figs[name]}",
                f"{name}: x_n/w vs beam, worst over 0.5-15 Hz",
                fr.CLAIM_DB,
                r["worst_db"],
                "dB",
                note=f"least reduction at {r['f_worst_hz']:.3g} Hz (linear model); "
                "match = reduced by at least 20 dB",
            )
        )
        out.append(
            AtMostClaim(
                f"Sec. 4, {figs[name]}",
                f"{name}: x_n/w vs beam at its resonance",
                fr.CLAIM_DB,
                r["at_resonance_db"],
                "dB",
                note=f"f = {r['f_resonance_hz']:.4g} Hz (linear model)",
            )
        )
    return out
