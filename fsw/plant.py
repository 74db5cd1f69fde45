"""The plant API: a nonlinear system in state-dependent-coefficient (SDC) form.

A plant is written once, in one Python file, as a subclass of :class:`Plant`:

* ``f(x)``: the plant's own drift dynamics, ẋ = f(x) + B(x) u (used by the truth simulator of
  plants that have no separate truth model, and by the factorization check);
* ``A(x)``, ``B(x)``: the SDC factorization, f(x) = A(x) x;
* optionally ``A0()``, ``g0()``: a declared constant split A(x) = A0 + ΔA(x), B(x) = g0 + Δg(x);
  without one, Algorithm 1 of the seed takes A0 = A(x_initial), g0 = B(x_initial);
* names and units of states and controls, and ``defaults``: the scenario values (x0, weights
  Q, R, S_f, horizon tf, cycle dt) that a run uses unless the scenario overrides them.

Removable singularities of A(x) (tan γ / γ at γ = 0, say) must be evaluated by their limits.
"""

from __future__ import annotations

import warnings

from contextlib import nullcontext
from typing import TYPE_CHECKING, Any, ClassVar, Mapping

import numpy as np

from fsw.capabilities import Mirrors
from fsw.errors import ConfigError
from fsw.interfaces import SensorFrame

if TYPE_CHECKING:                       # numba is imported only by a plant that has them
    from fsw.native.sdc import NativeSdc


class Plant:
    """Base class of a plant in SDC form ẋ = A(x) x + B(x) u.

    Subclasses set the class attributes and implement :meth:`f`, :meth:`A` and :meth:`B`.
    All arrays are float64; ``x`` has shape (n,), ``A(x)`` (n, n), ``B(x)`` (n, m).

    Attributes
    ----------
    name : str
        Short identifier, used in logs and summaries.
    state_names, state_units : tuple of str
        One entry per state (n).
    control_names, control_units : tuple of str
        One entry per control (m).
    params : Mapping
        Physical parameters with their default values; a scenario may override them.
    defaults : Mapping
        Scenario defaults: ``x0`` (list, state units), ``Q``, ``R``, ``S_f`` (matrices or
        diagonals), ``tf`` and ``dt`` (in the schedule unit: seconds for time-scheduled plants).
    schedule : (str, str)
        Independent variable of the flight model and its unit.
    """

    name: ClassVar[str] = "plant"
    state_names: ClassVar[tuple[str, ...]] = ()
    state_units: ClassVar[tuple[str, ...]] = ()
    control_names: ClassVar[tuple[str, ...]] = ()
    control_units: ClassVar[tuple[str, ...]] = ()
    params: ClassVar[Mapping[str, float]] = {}
    defaults: ClassVar[Mapping[str, Any]] = {}
    #: The independent variable of the flight model and its unit: the gain table's grid runs
    #: over it (``tf`` and ``dt`` are in this unit). ("t", "s") for time; the RLV uses ("X", "ft").
    schedule: ClassVar[tuple[str, str]] = ("t", "s")
    #: Length of the measured vector when it differs from the state (see :meth:`prepare`).
    measurement_size: ClassVar[int | None] = None
    #: Names of the measured values when they differ from the state's (see :meth:`measured_names`).
    measurement_names: ClassVar[tuple[str, ...] | None] = None
    #: Which path evaluates the flight model: "numpy" (the methods as written) or "numba"
    #: (compiled equivalents, for plants that have them; :meth:`select_model_kernel`).
    model_kernel: str = "numpy"
    #: Whether this plant has a compiled flight model (``model_kernel = "numba"`` takes it).
    has_native_model: ClassVar[bool] = False

    def __init__(self, **params: float) -> None:
        unknown = sorted(set(params) - set(self.params))
        if unknown:
            raise ConfigError(
                f"plant '{self.name}': unknown parameter(s) {unknown}; "
                f"known: {sorted(self.params)}"
            )
        merged = dict(self.params)
        for key, value in params.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(
                    f"plant '{self.name}': parameter '{key}' must be a number, got {value!r}"
                )
            merged[key] = float(value)
        self.p: dict[str, float] = merged

    def select_model_kernel(self, kernel: str) -> str:
        """Take the compiled flight model when ``kernel`` is "numba" and the plant has one;
        returns the path that will run ("numba" or "numpy")."""
        self.model_kernel = "numba" if kernel == "numba" and self.has_native_model else "numpy"
        return self.model_kernel

    @property
    def n(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def m(self) -> int:
        """Number of controls."""
        return len(self.control_names)

    # --- to be implemented by each plant -------------------------------------------------
    def f(self, x: np.ndarray) -> np.ndarray:
        """Drift dynamics f(x), shape (n,), in state units per second."""
        raise NotImplementedError

    def A(self, x: np.ndarray) -> np.ndarray:
        """SDC matrix A(x), shape (n, n), with A(x) x = f(x)."""
        raise NotImplementedError

    def B(self, x: np.ndarray) -> np.ndarray:
        """Input matrix B(x), shape (n, m)."""
        raise NotImplementedError

    def A0(self) -> np.ndarray | None:
        """Declared constant part of A(x), or None to use A(x_initial) (Algorithm 1)."""
        return None

    def native_sdc(self) -> NativeSdc | None:
        """A(x) and B(x) as compiled functions a compiled law step calls itself
        (:mod:`fsw.native.sdc`), or None (default): the law then calls :meth:`A` and :meth:`B`.
        Only when ``model_kernel`` is "numba"; the compiled entries equal A and B to rounding."""
        return None

    def native_prepare(self):
        """The compiled twin of :meth:`prepare` and :meth:`feedforward`
        (:class:`fsw.native.sdc.NativePrepare`), for the executive's compiled tick, or None
        (default): a plant with a ``prepare`` or a feed-forward and no compiled twin keeps the
        readable tick. Only with :meth:`native_sdc` (its context is the one it updates)."""
        return None

    def adopt_prepared(self, prepared: np.ndarray, t_s: float) -> None:
        """Keep what the compiled preparation of a frame at ``t_s`` (s) wrote (``prepared``,
        :meth:`native_prepare`'s ``out``), as :meth:`prepare` keeps it (default: nothing)."""

    def _sdc_methods_of(self, owner: type) -> bool:
        """Whether A and B are ``owner``'s own (not overridden by a subclass, whose compiled
        entries would then be another model's): a plant's :meth:`native_sdc` offers its
        compiled entries only then, and only on the compiled model."""
        return (self.model_kernel == "numba"
                and Mirrors(owner, ("A", "B"), "the compiled A(x), B(x)").why_not(self) is None)

    # --- batched evaluation (K states at once; override with vectorized code for speed) ----
    def f_batch(self, xs: np.ndarray) -> np.ndarray:
        """f at each row of ``xs`` (K, n): (K, n). Default: one call of :meth:`f` per row."""
        return np.stack([self.f(x) for x in xs])

    def A_batch(self, xs: np.ndarray) -> np.ndarray:
        """A at each row of ``xs`` (K, n): (K, n, n). Default: one call of :meth:`A` per row."""
        return np.stack([self.A(x) for x in xs])

    def B_batch(self, xs: np.ndarray) -> np.ndarray:
        """B at each row of ``xs`` (K, n): (K, n, m). Default: one call of :meth:`B` per row."""
        return np.stack([self.B(x) for x in xs])

    def prepare(self, frame: SensorFrame) -> np.ndarray:
        """The flight-model state for a sensor frame (default: the measured vector itself).

        Plants whose model has context (a reference trajectory, the chief's orbit) override this
        to update it from the frame and return the state the law uses."""
        return frame.x

    def measured_names(self) -> tuple[str, ...]:
        """Names of the values a sensor frame carries: ``measurement_names``, else the state's."""
        return tuple(self.measurement_names or self.state_names)

    def model_state(self, measured: np.ndarray, t_s: float) -> np.ndarray:
        """The flight-model state of a measurement at time ``t_s``, without touching the plant's
        context (for displays and replays; :meth:`prepare` is what flies). Default: the measured
        vector's first n values."""
        return np.asarray(measured, dtype=float)[: self.n]

    def feedforward(self) -> np.ndarray | None:
        """A known input added to the law's command (default: none), control units."""
        return None

    def g0(self) -> np.ndarray | None:
        """Declared constant part of B(x), or None to use B(x_initial) (Algorithm 1)."""
        return None

    # --- a time-varying reference model (optional; the discrete law's sampled design) -------
    def reference_context(self) -> np.ndarray | None:
        """The model's time-varying context now (e.g. the chief's orbit parameters), as a
        vector the design can predict ahead with :meth:`reference_dynamics`; None (default)
        when the flight model has none: the discrete design then samples the constant split."""
        return None

    def reference_dynamics(self, t_s: float, z: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A(0), B(0), u_ff, ż) at time ``t_s`` (schedule units) in context ``z``: the flight
        model linearized on its reference (state 0), the feed-forward there, and the context's
        rate. Only for plants whose :meth:`reference_context` is not None."""
        raise NotImplementedError

    def held_context(self, t_s: float, z: np.ndarray | None):
        """A context manager under which A(x), B(x), f(x) are the model's at time ``t_s`` in
        context ``z`` (a :meth:`reference_context` vector); the plant's own context is restored
        on exit. Default (no context): nothing to hold."""
        return nullcontext()


def _as_matrix(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: expected a numeric array of shape {shape}, got {value!r}") from exc
    if arr.shape != shape:
        raise ConfigError(f"{where}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: contains a non-finite entry: {arr.tolist()}")
    return arr


def evaluate_checked(plant: Plant, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate f(x), A(x), B(x) and check their shapes and finiteness.

    Raises
    ------
    ConfigError
        When a method raises, or returns an array of the wrong shape or with NaN/inf, naming
        the plant, the method and the state.
    """
    n, m = plant.n, plant.m
    out = []
    for method, shape in (("f", (n,)), ("A", (n, n)), ("B", (n, m))):
        where = f"plant '{plant.name}': {method}(x) at x={np.asarray(x).tolist()}"
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)  # the check below names it
                value = getattr(plant, method)(np.asarray(x, dtype=float))
        except ConfigError:
            raise
        except Exception as exc:  # a user's plant file may raise anything
            raise ConfigError(f"{where} raised {type(exc).__name__}: {exc}") from exc
        out.append(_as_matrix(value, shape, where))
    return out[0], out[1], out[2]


#: The package of thetad's own plants (every other plant is a user's: guarded, fingerprinted).
BUILTIN_PLANTS = "fsw.plants"


def is_builtin_plant(cls: type) -> bool:
    """Whether a plant class is one of thetad's own (a module of :data:`BUILTIN_PLANTS`)."""
    return cls.__module__.startswith(BUILTIN_PLANTS + ".")


def validate_plant_class(plant: Plant) -> None:
    """Check the declared names/units and the optional constant split of a plant.

    Raises
    ------
    ConfigError
        On empty or mismatched name/unit tuples, or a declared A0/g0 of the wrong shape.
    """
    if plant.n == 0 or plant.m == 0:
        raise ConfigError(f"plant '{plant.name}': state_names and control_names must be non-empty")
    for what, names in (("state_names", plant.state_names), ("control_names", plant.control_names)):
        repeated = sorted({n for n in names if list(names).count(n) > 1})
        if repeated:
            raise ConfigError(f"plant '{plant.name}': {what} repeats {repeated} (every value is "
                              f"logged and read back by its name)")
    if len(plant.state_units) != plant.n:
        raise ConfigError(
            f"plant '{plant.name}': {len(plant.state_units)} state_units for {plant.n} states"
        )
    if len(plant.control_units) != plant.m:
        raise ConfigError(
            f"plant '{plant.name}': {len(plant.control_units)} control_units for {plant.m} controls"
        )
    a0, g0 = plant.A0(), plant.g0()
    if a0 is not None:
        _as_matrix(a0, (plant.n, plant.n), f"plant '{plant.name}': A0()")
    if g0 is not None:
        _as_matrix(g0, (plant.n, plant.m), f"plant '{plant.name}': g0()")


def constant_split(plant: Plant, x_initial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The constant pair (A0, g0): the plant's declared split, else A(x_initial), B(x_initial)."""
    _, a_init, b_init = evaluate_checked(plant, x_initial)
    a0 = plant.A0()
    g0 = plant.g0()
    a0 = a_init if a0 is None else np.asarray(a0, dtype=float)
    g0 = b_init if g0 is None else np.asarray(g0, dtype=float)
    return a0.copy(), g0.copy()


def factorization_residual(plant: Plant, x: np.ndarray, u: np.ndarray) -> float:
    """Relative residual of the SDC factorization at (x, u).

    Returns ``|A(x) x + B(x) u − (f(x) + B(x) u)| / max(1, |f(x) + B(x) u|)`` (2-norms): zero
    for an exact factorization, up to rounding.
    """
    f, a, b = evaluate_checked(plant, x)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    truth = f + b @ u
    sdc = a @ x + b @ u
    return float(np.linalg.norm(sdc - truth) / max(1.0, float(np.linalg.norm(truth))))


def check_factorization(plant: Plant, x0: np.ndarray, tol: float, samples: int = 64,
                        seed: int = 0) -> float:
    """Check the SDC factorization A(x) x = f(x) on x0 and ``samples`` states around it (each
    entry spread by 10 % of its size, or of the largest one's for a zero entry; a seeded,
    deterministic draw); returns the worst relative residual (:func:`factorization_residual`).

    Raises
    ------
    ConfigError
        When the worst residual exceeds ``tol`` (``factorization_tol``), naming the state.
    """
    x0 = np.asarray(x0, dtype=float)
    scale = np.abs(x0)
    scale = np.where(scale > 0, scale, max(float(scale.max()), 1e-12))
    rng = np.random.default_rng(seed)
    states = [x0] + [x0 + 0.1 * scale * rng.standard_normal(x0.shape) for _ in range(samples)]
    u = np.zeros(plant.m)
    worst, at = 0.0, x0
    for x in states:
        residual = factorization_residual(plant, x, u)
        if residual != residual:            # NaN: the worst there is
            worst, at = residual, x
            break
        if residual > worst:
            worst, at = residual, x
    if not worst <= tol:
        raise ConfigError(
            f"plant '{plant.name}': A(x)·x differs from f(x) by {worst:.3g} (relative) at "
            f"x = {np.array2string(at, precision=4, separator=', ')}: the state-dependent "
            f"factorization is not exact (docs/plant_api.md); to accept a known residual set "
            f"factorization_tol = {float(f'{worst * 1.5:.2g}')}")
    return worst
