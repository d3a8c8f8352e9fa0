"""What both discrepancy workflows share: the progress callback, the worker processes of the
refits, the named effects a round tries, and the parameter set they start from."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

from cabledamp.core.params import Params
from cabledamp.derivation import effects as named_effects

Progress = Callable[[str], None]

MAX_WORKERS = 4


def quiet(_: str) -> None:
    """A progress callback that prints nothing."""
    return None


def untried(in_model: tuple[str, ...]) -> tuple[str, ...]:
    """The named effects not yet in a model, in the records' order (`EFFECTS`): the
    candidates of a round in either workflow."""
    return tuple(e for e in named_effects.EFFECT_NAMES if e not in in_model)


def in_record_order(names: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Named effects in the order of their records, the order the model applies them."""
    return tuple(e for e in named_effects.EFFECT_NAMES if e in names)


def without_effects(start: Params) -> Params:
    """A parameter set without any effect's keys: the paper model the workflows start from."""
    keys = {k for ks in named_effects.EFFECT_KEYS.values() for k in ks}
    return {k: v for k, v in start.items() if k not in keys}


def fitted_only_keys() -> set[str]:
    """Keys an effect is fitted in that the parameter file does not hold (a second mode's
    frequency and damping ratio; the file holds its physical mass, stiffness and damping)."""
    effects = named_effects.EFFECTS
    return {k for e in effects for k in e.fit.fitted if k not in e.key_names}


@contextmanager
def worker_pool(n_workers: int | None = None) -> Iterator[ProcessPoolExecutor | None]:
    """Forked worker processes for the refits (`workers` of them by default), None for one;
    shut down, pending work cancelled, on leaving."""
    n = workers() if n_workers is None else n_workers
    pool = ProcessPoolExecutor(max_workers=n, mp_context=get_context("fork")) if n > 1 else None
    try:
        yield pool
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def workers() -> int:
    """Worker processes for the refits: ``CABLEDAMP_WORKERS``, else one a core up to
    `MAX_WORKERS` (a round has at most that many candidates worth a process)."""
    env = os.environ.get("CABLEDAMP_WORKERS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    return min(MAX_WORKERS, os.cpu_count() or 1)
