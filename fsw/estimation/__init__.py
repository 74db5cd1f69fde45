"""Navigation: the estimator stage between the sensor frame and the law (docs/estimation.md).

One interface (:class:`fsw.estimation.base.Estimator`) and a registry
(:mod:`fsw.estimation.factory`), as the laws have; with an estimator on, the law flies on its
estimate, never on the raw frame.
"""
