"""The thresholds of `cabledamp diagnose`, calibrated on the workflow's own simulator.

Evidence: ``benchmarks/results/diagnose-calibration.md``, written by
``benchmarks/bench_diagnose.py --calibrate 8`` (8 effect-free records and 8 per named effect).
Against a model lacking nothing, no wrong candidate whose parameters are distinguishable from
absent improved x_n's held-out gap by more than `WRONG_IMPROVEMENT` (a second mode; no wrong
friction, lag or slack that could be named improved it at all), and no wrong candidate that
could pass on the encoders improved their gaps at all (-0.029 at best).

A candidate is named only when its penalized held-out gap is below (1 - threshold) times the
current model's; the threshold of its family is in its effect record (`FitSpec.threshold`).
"""

from __future__ import annotations

# the largest improvement of x_n's gap by a wrong candidate that could be named
WRONG_IMPROVEMENT = 0.040
# friction, slack and the current-loop lag (no wrong one improved the gap): 1.5 times it
FIXED_STRUCTURE_THRESHOLD = 0.06
# a scan over a continuum (a delay, a mode frequency) fits noise more readily: twice it
SCANNED_FAMILY_THRESHOLD = 0.08
# the encoders' held-out gaps (mean of the two ratios, penalized): a margin of 0.13 above the
# best wrong candidate's -0.029, every right effect improves them by 0.56 or more
ENCODER_THRESHOLD = 0.10
