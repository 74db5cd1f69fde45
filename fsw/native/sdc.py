"""A plant's SDC matrices A(x), B(x) as compiled functions a compiled law step calls itself.

A plant that has them returns a :class:`NativeSdc` from :meth:`fsw.plant.CompiledModel.native_sdc`: two
C-callable functions (numba ``cfunc``) of one signature,

    void a(const double* x, const double* ctx, double* out)     out: A(x), n × n, row-major
    void b(const double* x, const double* ctx, double* out)     out: B(x), n × m, row-major

and ``ctx``, a contiguous float64 array the plant owns and updates *in place* (what A and B
depend on besides x: the J2 chief's frames; an empty array when nothing). Because the functions
are passed by address under one signature, one compiled step serves every plant and is cached on
disk (a numba function passed as an ordinary argument would be compiled again for each plant, in
every process). A law whose kernel finds them evaluates A and B inside its compiled call: the
discrete θ-D predicts its linearization point, evaluates A(x̄), B(x̄) and the reference's, and
runs its series in one call (:func:`fsw.laws.thetad_discrete_kernel.discrete_step_native`).

A plant module writes each as a module-level cfunc that views the pointers as arrays (module
level, so that numba caches it; :mod:`fsw.plants.benchmark2d_native`)::

    @cfunc(SIGNATURE, cache=True)
    def a_native(xp, cp, op):
        x, out = carray(xp, (2,)), carray(op, (2, 2))
        ...
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.errors import TypingError
from numba.extending import intrinsic

#: the C signature of A(x) and B(x): void(const double* x, const double* ctx, double* out)
SIGNATURE = types.void(types.CPointer(types.float64), types.CPointer(types.float64),
                       types.CPointer(types.float64))


class NativeSdc(NamedTuple):
    """A plant's compiled A(x) and B(x) (cfuncs of :data:`SIGNATURE`) for ``n`` states and
    ``m`` controls, and their context array."""

    a: object
    b: object
    ctx: np.ndarray
    n: int
    m: int

    def check(self, plant) -> "NativeSdc":
        """This, after checking its functions are cfuncs of :data:`SIGNATURE`, it is sized for
        ``plant`` and its context is C-contiguous
        float64 (a mis-sized entry would write out of bounds; ConfigError otherwise), with its
        context as one flat view of the plant's array (the same memory, which the plant
        updates in place): the entries read it by its pointer alone, and an array's dimensions
        are part of its numba type, so a compiled step that takes the context is then one
        version for every plant's (the J2 model's is 3-D, which would otherwise cost the discrete
        one-call step a compile of its own)."""
        from fsw.errors import ConfigError

        for which, function in (("A", self.a), ("B", self.b)):
            sig = getattr(function, "_sig", None)
            if sig != SIGNATURE:                # called by address: a wrong one is a crash
                raise ConfigError(f"plant '{plant.name}': its compiled {which}'s signature is "
                                  f"{sig}, expected {SIGNATURE}")
        if (self.n, self.m) != (plant.n, plant.m):
            raise ConfigError(f"plant '{plant.name}': its compiled A, B are for n = {self.n}, "
                              f"m = {self.m}, the plant has n = {plant.n}, m = {plant.m}")
        if self.ctx.dtype != np.float64 or not self.ctx.flags.c_contiguous:
            raise ConfigError(f"plant '{plant.name}': the compiled A, B context must be a "
                              f"C-contiguous float64 array, got {self.ctx.dtype}")
        return self._replace(ctx=self.ctx.reshape(-1))

    @property
    def addresses(self) -> np.ndarray:
        """[address of a, address of b] (int64), what a compiled step takes."""
        return np.array([self.a.address, self.b.address], dtype=np.int64)


@intrinsic
def call_sdc(typingctx, address, x, ctx, out):
    """In compiled code: call the :data:`SIGNATURE` function at ``address`` (int64, a cfunc's
    ``.address``) on the data of the C-contiguous float64 arrays ``x``, ``ctx``, ``out``.
    An address, not the cfunc object, crosses into the compiled step: the dispatcher types a
    cfunc argument anew at every call, and an integer at no cost. Arrays that are not
    C-contiguous float64 are refused when the caller is compiled (raw pointers would read them
    wrongly)."""
    for name, arg in (("x", x), ("ctx", ctx), ("out", out)):
        if not (isinstance(arg, types.Array) and arg.dtype == types.float64
                and arg.layout == "C"):
            raise TypingError(f"call_sdc: {name} must be a C-contiguous float64 array, got {arg}")
    sig = types.void(address, x, ctx, out)

    def codegen(context, builder, signature, args):
        double_ptr = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [double_ptr] * 3)
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        data = [builder.bitcast(context.make_array(t)(context, builder, v).data, double_ptr)
                for t, v in zip(signature.args[1:], args[1:])]
        builder.call(fn, data)
        return context.get_dummy_value()

    return sig, codegen


#: the C signature of a plant's compiled preparation of a frame (:class:`NativePrepare`):
#: void(const double* measured, double t_s, const double* params, double* ctx, double* out)
PREPARE_SIGNATURE = types.void(types.CPointer(types.float64), types.float64,
                               types.CPointer(types.float64), types.CPointer(types.float64),
                               types.CPointer(types.float64))


class NativePrepare(NamedTuple):
    """A plant's compiled :meth:`~fsw.plant.FrameModel.prepare` and feed-forward, for a compiled
    tick (:mod:`fsw.executive.compiled_tick`): a cfunc of :data:`PREPARE_SIGNATURE` that reads the frame's
    measured values at time t_s (s) with the plant's constant ``params``, updates the context
    of its compiled A, B (``ctx``, the :class:`NativeSdc`'s) and writes into ``out``: the model
    state (n values), the feed-forward (m values), then what the plant keeps of the cycle
    (:meth:`~fsw.plant.FrameModel.adopt_prepared` reads it back). ``out_size`` values in all."""

    function: object
    params: np.ndarray
    out_size: int
    #: how many measured values a frame carries (the function reads that many)
    measured: int

    @property
    def address(self) -> int:
        return int(self.function.address)

    def check(self, plant) -> "NativePrepare":
        """This, after checking it fits ``plant`` (a function of another signature would be
        called with the wrong arguments; a short output would be read out of bounds);
        ConfigError otherwise."""
        from fsw.errors import ConfigError

        sig = getattr(self.function, "_sig", None)
        problems = []
        if sig != PREPARE_SIGNATURE:
            problems.append(f"its function's signature is {sig}, expected {PREPARE_SIGNATURE}")
        if self.out_size < plant.n + plant.m:
            problems.append(f"out_size {self.out_size} < n + m = {plant.n + plant.m}")
        if self.measured != (plant.measurement_size or plant.n):
            problems.append(f"it reads {self.measured} measured values, the plant's frames "
                            f"carry {plant.measurement_size or plant.n}")
        params = np.asarray(self.params)
        if params.dtype != np.float64 or params.ndim != 1 or not params.flags.c_contiguous:
            problems.append(f"params must be a C-contiguous float64 vector, got {params.dtype} "
                            f"of shape {params.shape}")
        if problems:
            raise ConfigError(f"plant '{plant.name}': its compiled prepare does not fit: "
                              + "; ".join(problems))
        return self


@intrinsic
def call_prepare(typingctx, address, measured, t_s, params, ctx, out):
    """In compiled code: call the :data:`PREPARE_SIGNATURE` function at ``address`` on the
    C-contiguous float64 arrays ``measured``, ``params``, ``ctx``, ``out`` and the time ``t_s``
    (as :func:`call_sdc`, which says why an address)."""
    for name, arg in (("measured", measured), ("params", params), ("ctx", ctx), ("out", out)):
        if not (isinstance(arg, types.Array) and arg.dtype == types.float64
                and arg.layout == "C"):
            raise TypingError(f"call_prepare: {name} must be a C-contiguous float64 array, "
                              f"got {arg}")
    sig = types.void(address, measured, types.float64, params, ctx, out)

    def codegen(context, builder, signature, args):
        double_ptr = ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [double_ptr, ir.DoubleType(), double_ptr,
                                               double_ptr, double_ptr])
        fn = builder.inttoptr(args[0], fnty.as_pointer())

        def data(i):
            t = signature.args[i]
            return builder.bitcast(context.make_array(t)(context, builder, args[i]).data,
                                   double_ptr)

        builder.call(fn, [data(1), args[2], data(3), data(4), data(5)])
        return context.get_dummy_value()

    return sig, codegen
