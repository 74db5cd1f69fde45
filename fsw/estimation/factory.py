"""The registry of estimators: the one place that maps an ``estimator`` name to its class.

Every estimator implements :class:`fsw.estimation.base.Estimator` and is built as
``Estimator(plant, settings)``; ``none`` is no estimator (the law flies on the frame, as every
log without the key was made).
"""

from __future__ import annotations

import importlib

from fsw.errors import ConfigError

#: estimator name -> "module:Class" ("none": no estimator)
ESTIMATORS: dict[str, str | None] = {
    "none": None,
    "ekf": "fsw.estimation.ekf:ExtendedKalman",     # the extended Kalman filter (baseline)
    "sdre": "fsw.estimation.sdre_filter:SdreFilter",   # the recursive SDRE filter
    "thetad": "fsw.estimation.thetad_filter:ThetaDFilter",   # the θ-D filter (needs the split)
    "fsdre": "fsw.estimation.fsdre_filter:FsdreFilter",      # the finite-horizon SDRE filter
}

#: estimators built about the gain table's split A0 (``Estimator(plant, settings, split)``)
NEEDS_SPLIT = ("thetad",)

ESTIMATOR_NAMES = tuple(ESTIMATORS)


def make_estimator(name: str, plant, settings, split=None, filter_table=None):
    """The estimator named ``name`` for ``plant``, or None for ``none`` (``split``: the gain
    table's A0, for the estimators of :data:`NEEDS_SPLIT`; ``filter_table``: the θ-D filter's
    stored table, None: it designs its own).

    Raises
    ------
    ConfigError
        For an unknown name.
    """
    if name not in ESTIMATORS:
        raise ConfigError(f"key 'estimator': {name!r}, expected one of {list(ESTIMATOR_NAMES)}")
    target = ESTIMATORS[name]
    if target is None:
        return None
    module, _, cls = target.partition(":")
    built = getattr(importlib.import_module(module), cls)
    if name in NEEDS_SPLIT:
        return built(plant, settings, split, filter_table)
    return built(plant, settings)
