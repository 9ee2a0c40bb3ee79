"""Compiled kernels loaded from numba's disk cache without numba's compiler start-up.

Loading a cached version through numba (``Dispatcher.compile``) first calls
``target_context.refresh()``, which imports and registers every implementation numba
can compile (numba.np.linalg, which imports scipy.linalg; arraymath; the typed
containers; ...): 0.25-0.7 s of a new process, against 0.01-0.03 s for the load itself
(``benchmarks/results/first_call.md``). A version read from the cache is machine code:
it needs numba's runtime (NRT: memory info, array adaptors) and the process's symbols,
not the registries, which only compilation uses (numba's compiler refreshes them itself).
:func:`load` therefore initialises the runtime and lets ``Dispatcher.compile`` read the
cache with that first refresh skipped; on a miss numba's compiler refreshes the context
itself (it always does) and compiles and saves as usual.

The versions are the same bytes either way: numba's cache stores object code, and
``tests/test_startup.py`` compares a new process's results with numba's own loading
bit for bit.
"""

from __future__ import annotations

import numba
from numba.core import sigutils
from numba.core.compiler_lock import global_compiler_lock
from numba.core.runtime import nrt


def load(dispatcher, signature) -> None:
    """Make ``dispatcher``'s version for ``signature`` callable: from numba's disk cache
    when it holds it (without numba's implementation registries), else compiled and
    saved by numba (``dispatcher`` must have been made with ``cache=True`` and be able
    to compile).

    ``Dispatcher.compile`` does the work (its cache counters, ``dispatcher.stats``, count
    as usual); only the context's refresh before the cache is read is skipped. After a
    miss numba's compiler refreshes the context itself, for real."""
    args, _ = sigutils.normalize_signature(signature)
    if tuple(args) in dispatcher.overloads:
        return
    context = dispatcher.targetctx
    with global_compiler_lock:  # as numba's compile: one thread at a time, and nothing compiles beside
        nrt.rtsys.initialize(context)  # the runtime's symbols, which cached code calls

        def skip_once():  # the refresh before the cache is read; later ones reach the method again
            vars(context).pop("refresh", None)

        context.refresh = skip_once
        try:
            dispatcher.compile(signature)
        finally:
            vars(context).pop("refresh", None)


def njit(signatures, **options):
    """``numba.njit(signatures, cache=True, **options)``, its versions made ready by
    :func:`load` (from the cache without the registries where they are there)."""
    def decorate(function):
        dispatcher = numba.njit(cache=True, **options)(function)
        for signature in signatures:
            load(dispatcher, signature)
        dispatcher.disable_compile()  # as numba.njit with signatures: other types are converted or refused
        return dispatcher

    return decorate


def lazy(**options):
    """``numba.njit(cache=True, **options)``, compiled lazily for the argument types it
    is called with, as numba does, except that a version in the disk cache is read by
    :func:`load` (without numba's registries).

    The result is numba's dispatcher itself (jitted callers, ``py_func``, ``stats`` and
    pickling as usual): only its ``_compile_for_args``, which numba calls where no
    compiled version matches the arguments, loads first; a call that finds its version
    costs nothing more."""
    def decorate(function):
        dispatcher = numba.njit(cache=True, **options)(function)
        compile_for_args = dispatcher._compile_for_args

        def load_first(*arguments, **keywords):
            if not keywords:
                try:
                    load(dispatcher, tuple(dispatcher.typeof_pyval(a) for a in arguments))
                except Exception:  # (numba's own path below raises it with its messages)
                    pass
            return compile_for_args(*arguments, **keywords)

        dispatcher._compile_for_args = load_first
        return dispatcher

    return decorate
