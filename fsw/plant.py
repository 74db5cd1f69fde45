"""The plant API: a nonlinear system in state-dependent-coefficient (SDC) form.

A plant is written once, in one Python file, as a subclass of :class:`Plant`:

* ``f(x)``: the plant's own drift dynamics, ẋ = f(x) + B(x) u (used by the truth simulator of
  plants that have no separate truth model, and by the factorization check);
* ``A(x)``, ``B(x)``: the SDC factorization, f(x) = A(x) x;
* names and units of states and controls, and ``defaults``: the scenario values (x0, weights
  Q, R, S_f, horizon tf, cycle dt) that a run uses unless the scenario overrides them.

That is the core. Each optional part is a protocol a plant declares by inheriting it
(:data:`PROTOCOLS`): :class:`DeclaredSplit` (A0, g0: a constant split A(x) = A0 + ΔA(x),
B(x) = g0 + Δg(x); without one, the seed's Algorithm 1 takes A(x_initial), B(x_initial)),
:class:`FrameModel`, :class:`ReferenceModel`, :class:`CompiledModel`, :class:`BatchedModel`,
:class:`ScheduleRate`.
The code that needs a part asks for its protocol (:func:`declared_split`,
:func:`prepared_state`, :func:`compiled_sdc_of`, :func:`f_batch` ...), never whether a method
was overridden.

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
    #: The flight-model states such a vehicle's sensors realistically measure, when not every
    #: state (the RLV: a radar altimeter and air data, h and v): what ``navigation.measured =
    #: "declared"`` gives its estimator (None: the plant declares none).
    measured_states: ClassVar[tuple[str, ...] | None] = None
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

    def measured_names(self) -> tuple[str, ...]:
        """Names of the values a sensor frame carries: ``measurement_names``, else the state's."""
        return tuple(self.measurement_names or self.state_names)

    def model_state(self, measured: np.ndarray, t_s: float) -> np.ndarray:
        """The flight-model state of a measurement at time ``t_s``, without touching the plant's
        context (for displays and replays; :meth:`FrameModel.prepare` is what flies). Default:
        the measured vector's first n values."""
        return np.asarray(measured, dtype=float)[: self.n]


# --- opt-in protocols: a plant declares each by inheriting it (class P(Plant, DeclaredSplit)) --

class DeclaredSplit:
    """A declared constant split A(x) = A0 + ΔA(x), B(x) = g0 + Δg(x). A plant without one
    (or whose A0 or g0 is None) is split at its initial state, as the seed's Algorithm 1 does:
    A0 = A(x_initial), g0 = B(x_initial)."""

    def A0(self) -> np.ndarray | None:
        """The constant part of A(x), (n, n), or None (A(x_initial))."""
        return None

    def g0(self) -> np.ndarray | None:
        """The constant part of B(x), (n, m), or None (B(x_initial))."""
        return None


class FrameModel:
    """A flight model whose state is made from the sensor frame with context of its own (a
    reference trajectory, the chief's orbit): :meth:`prepare` updates the context and returns
    the state the law flies on; the model may add a known input to the command
    (:meth:`feedforward`)."""

    def prepare(self, frame: SensorFrame) -> np.ndarray:
        """The flight-model state for ``frame`` (its context updated from it)."""
        return frame.x

    def adopt_prepared(self, prepared: np.ndarray, t_s: float) -> None:
        """Keep what the compiled preparation of a frame at ``t_s`` (s) wrote (``prepared``,
        :meth:`CompiledModel.native_prepare`'s ``out``), as :meth:`prepare` keeps it."""

    def feedforward(self) -> np.ndarray | None:
        """A known input added to the law's command, control units (None: none)."""
        return None


class ReferenceModel:
    """A flight model with a time-varying context the design can predict ahead (the discrete
    law's sampled design along the reference, the certificate's rows): the J2 chief's orbit."""

    def reference_context(self) -> np.ndarray | None:
        """The model's context now, as a vector :meth:`reference_dynamics` predicts ahead."""
        raise NotImplementedError

    def reference_dynamics(self, t_s: float, z: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A(0), B(0), u_ff, ż) at time ``t_s`` (schedule units) in context ``z``: the flight
        model linearized on its reference (state 0), the feed-forward there, and the context's
        rate."""
        raise NotImplementedError

    def held_context(self, t_s: float, z: np.ndarray | None):
        """A context manager under which A(x), B(x), f(x) are the model's at time ``t_s`` in
        context ``z``; the plant's own context is restored on exit."""
        raise NotImplementedError


class CompiledModel:
    """A(x), B(x) (and, with a :class:`FrameModel`, the frame's preparation) as compiled
    functions a compiled law step and the compiled tick call themselves
    (:mod:`fsw.native.sdc`; the contract: docs/native.md)."""

    def native_sdc(self) -> NativeSdc | None:
        """The compiled A(x), B(x), or None: the law then calls :meth:`Plant.A` and
        :meth:`Plant.B`. Only when ``model_kernel`` is "numba"; the compiled entries equal A
        and B to rounding."""
        return None

    def native_prepare(self):
        """The compiled :meth:`FrameModel.prepare` and feed-forward
        (:class:`fsw.native.sdc.NativePrepare`), for the executive's compiled tick, or None:
        a frame model without one keeps the readable tick. Only with :meth:`native_sdc` (its
        context is the one it updates)."""
        return None

    def _sdc_methods_of(self, owner: type) -> bool:
        """Whether A and B are ``owner``'s own (not overridden by a subclass, whose compiled
        entries would then be another model's): :meth:`native_sdc` offers its compiled entries
        only then, and only on the compiled model."""
        return (self.model_kernel == "numba"
                and Mirrors(owner, ("A", "B"), "the compiled A(x), B(x)").why_not(self) is None)


class BatchedModel:
    """f, A and B evaluated at K states at once by vectorized code (the batched campaign path,
    the certificate, the automatic D terms); a plant without it is evaluated state by state."""

    def f_batch(self, xs: np.ndarray) -> np.ndarray:
        """f at each row of ``xs`` (K, n): (K, n)."""
        raise NotImplementedError

    def A_batch(self, xs: np.ndarray) -> np.ndarray:
        """A at each row of ``xs`` (K, n): (K, n, n)."""
        raise NotImplementedError

    def B_batch(self, xs: np.ndarray) -> np.ndarray:
        """B at each row of ``xs`` (K, n): (K, n, m)."""
        raise NotImplementedError


class ScheduleRate:
    """A plant scheduled on a variable other than time declares how fast that variable runs:
    ds/dt at a state (the RLV: dX/dt = v cos γ), so that the flight software can size what it
    designs per flight cycle (the θ-D filter's nominal interval, docs/estimation.md)."""

    def schedule_rate(self, x: np.ndarray) -> float:
        """ds/dt at ``x``: schedule units per second."""
        raise NotImplementedError


#: every opt-in protocol and the hooks it declares (a plant defining a hook declares its
#: protocol: :func:`validate_plant_class`)
PROTOCOLS: dict[type, tuple[str, ...]] = {
    DeclaredSplit: ("A0", "g0"),
    FrameModel: ("prepare", "adopt_prepared", "feedforward"),
    ReferenceModel: ("reference_context", "reference_dynamics", "held_context"),
    CompiledModel: ("native_sdc", "native_prepare"),
    BatchedModel: ("f_batch", "A_batch", "B_batch"),
    ScheduleRate: ("schedule_rate",),
}


# --- what the flight software and the design ask of any plant, protocol or not -------------

def declared_split(plant: Plant) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(A0, g0) as the plant declares them (None for either it does not)."""
    if isinstance(plant, DeclaredSplit):
        return plant.A0(), plant.g0()
    return None, None


def prepared_state(plant: Plant, frame: SensorFrame) -> np.ndarray:
    """The flight-model state of ``frame``: a :class:`FrameModel`'s preparation (its context
    updated), else the frame's measured vector."""
    return plant.prepare(frame) if isinstance(plant, FrameModel) else frame.x


def reference_context_of(plant: Plant) -> np.ndarray | None:
    """A :class:`ReferenceModel`'s context now, else None (no time-varying context)."""
    return plant.reference_context() if isinstance(plant, ReferenceModel) else None


def held_context_of(plant: Plant, t_s: float, z: np.ndarray | None):
    """A :class:`ReferenceModel` held at ``t_s`` in context ``z``; nothing to hold for any
    other plant."""
    return plant.held_context(t_s, z) if isinstance(plant, ReferenceModel) else nullcontext()


def compiled_sdc_of(plant: Plant) -> NativeSdc | None:
    """A :class:`CompiledModel`'s compiled A(x), B(x), else None."""
    return plant.native_sdc() if isinstance(plant, CompiledModel) else None


def compiled_prepare_of(plant: Plant):
    """A :class:`CompiledModel`'s compiled prepare, else None."""
    return plant.native_prepare() if isinstance(plant, CompiledModel) else None


def f_batch(plant: Plant, xs: np.ndarray) -> np.ndarray:
    """f at each row of ``xs`` (K, n): a :class:`BatchedModel`'s vectorized one, else row by
    row."""
    return plant.f_batch(xs) if isinstance(plant, BatchedModel) else np.stack(
        [plant.f(x) for x in xs])


def A_batch(plant: Plant, xs: np.ndarray) -> np.ndarray:
    """A at each row of ``xs`` (K, n): (K, n, n), as :func:`f_batch`."""
    return plant.A_batch(xs) if isinstance(plant, BatchedModel) else np.stack(
        [plant.A(x) for x in xs])


def B_batch(plant: Plant, xs: np.ndarray) -> np.ndarray:
    """B at each row of ``xs`` (K, n): (K, n, m), as :func:`f_batch`."""
    return plant.B_batch(xs) if isinstance(plant, BatchedModel) else np.stack(
        [plant.B(x) for x in xs])


def undeclared_hooks(cls: type) -> list[tuple[str, type]]:
    """The hooks ``cls`` defines of protocols it does not declare, with their protocol: such
    a hook would never be called."""
    out = []
    for protocol, hooks in PROTOCOLS.items():
        if issubclass(cls, protocol):
            continue
        for hook in hooks:
            if any(hook in vars(k) for k in cls.__mro__ if k is not object):
                out.append((hook, protocol))
    return out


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
    undeclared = undeclared_hooks(type(plant))
    if undeclared:
        hooks = ", ".join(sorted({h for h, _ in undeclared}))
        protocols = ", ".join(sorted({p.__name__ for _, p in undeclared}))
        raise ConfigError(f"plant '{plant.name}': it defines {hooks} but does not declare "
                          f"{protocols} (fsw.plant), so they would never be called; declare "
                          f"it: class {type(plant).__name__}(Plant, {protocols.split(', ')[0]})")
    a0, g0 = declared_split(plant)
    if a0 is not None:
        _as_matrix(a0, (plant.n, plant.n), f"plant '{plant.name}': A0()")
    if g0 is not None:
        _as_matrix(g0, (plant.n, plant.m), f"plant '{plant.name}': g0()")


def constant_split(plant: Plant, x_initial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The constant pair (A0, g0): the plant's declared split, else A(x_initial), B(x_initial)."""
    _, a_init, b_init = evaluate_checked(plant, x_initial)
    a0, g0 = declared_split(plant)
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
