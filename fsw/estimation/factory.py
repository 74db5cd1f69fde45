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
}

ESTIMATOR_NAMES = tuple(ESTIMATORS)


def make_estimator(name: str, plant, settings):
    """The estimator named ``name`` for ``plant``, or None for ``none``.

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
    return getattr(importlib.import_module(module), cls)(plant, settings)
