"""A compiled function's entry point for one fixed set of argument types.

Calling a numba function through its dispatcher types every argument at every call to pick the
compiled version (its cost: docs/performance.md). Where a caller's argument types are fixed by
construction, it may call the compiled version's own entry point instead (numba's wrapper that
converts the arguments and calls the machine code), which skips that search.

The entry point trusts its caller: it converts every argument to the type it was compiled for
without asking (a float handed to an ``int64`` argument is truncated; of an array it checks
only the item size, and an array of other dimensions is memory corruption). So a caller takes
it only for arguments whose types it makes itself, and guards the others (see
:class:`fsw.executive.compiled_tick.CompiledTick`); the dispatcher stays the way for anything else.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence


def entry_for(dispatcher: Any, args: Sequence[Any]) -> Callable[..., Any]:
    """The entry point of ``dispatcher``'s compiled version for exactly the types of ``args``
    (numba's types of the values, as its dispatcher finds them), or ``dispatcher`` itself when
    no version for them has been compiled or loaded yet (call it once with such arguments
    first), or when it is not a numba dispatcher at all (a Python function is its own entry)."""
    if not hasattr(dispatcher, "typeof_pyval"):
        return dispatcher
    types = tuple(dispatcher.typeof_pyval(a) for a in args)
    compiled = dispatcher.overloads.get(types)
    return dispatcher if compiled is None else compiled.entry_point
