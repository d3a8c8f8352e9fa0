"""Stands to test cabledamp on: record generators that the tests and benchmarks share.

Not part of the installed package: `independent_stand` (a hand-written simulator of the stand of
Sec. 2, its effects in their own forms), `independent_loop` (the shaker test of Sec. 4 with a
generated folder's C in the loop) and `cases` (the records the diagnosis' thresholds are
calibrated on).
"""
