"""Sec. 3: the stated eigenfrequencies and damping ratios beside the reproduced ones.

The modes come from the derived state matrices (28), (31), (35) at the parameter set; a stated
number matches when the reproduced one rounds to it at the printed digits.
"""

from __future__ import annotations

from cabledamp.core.params import Params
from cabledamp.derivation.modes import modal_table
from cabledamp.reports.claims import Claim

# (configuration, mode index, stated f [Hz], digits, stated zeta, digits)
STATED: tuple[tuple[str, int, float, int, float, int], ...] = (
    ("beam", 0, 10.81, 4, 4.6e-3, 2),
    ("position_mode", 0, 21.27, 4, 0.4, 1),
    ("torque_mode", 0, 6.87, 3, 0.2, 1),
    ("torque_mode", 1, 15.78, 4, 0.5, 1),
    ("torque_mode", 2, 24.95, 4, 0.6, 1),
)
WHERE = {"beam": "Sec. 3 (28)", "position_mode": "Sec. 3.1 (31)", "torque_mode": "Sec. 3.2 (35)"}


def claims(params: Params) -> list[Claim]:
    """One claim per stated frequency and damping ratio."""
    table = modal_table(params)
    out: list[Claim] = []
    for conf, i, f, fd, z, zd in STATED:
        modes = table[conf]
        got = modes[i] if i < len(modes) else {"f_hz": float("nan"), "zeta": float("nan")}
        note = "" if i < len(modes) else "mode not oscillatory at these parameters"
        out.append(
            Claim(WHERE[conf], f"{conf} mode {i + 1} f", f, got["f_hz"], "Hz", fd, note=note)
        )
        out.append(
            Claim(WHERE[conf], f"{conf} mode {i + 1} zeta", z, got["zeta"], "", zd, note=note)
        )
    return out
