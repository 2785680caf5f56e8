"""Make sure a lab answer is the student's own code, not a call into the library.

The labs ask for an objective's loss or sampler written from scratch. A check that only compared
outputs with ``toyexp.objectives`` would accept ``objectives.get("mip").loss`` itself, so every
lab check calls the answer through ``call_own``, which

* rejects a function whose globals or closure reach into ``toyexp.objectives`` (the package, one
  of its modules or one of their functions), and
* runs the function with every objective's ``loss``, ``sample`` and ``integrate`` replaced by a
  stub that raises, so that a delegation the first test missed still fails.

The reference values a check compares with must be computed *outside* ``call_own``.
``call_without`` does the same for any named library functions (the Push-T labs: the sample
maker, the off-manifold norm, the finite-difference constant).
"""

import types
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from typing import Any
from unittest import mock

MASKED = ("loss", "sample", "integrate")
LIBRARY = "toyexp.objectives"


class Delegated(RuntimeError):
    """Raised by a masked library function called from a student's answer."""


def _from_library(obj: Any) -> bool:
    if isinstance(obj, types.ModuleType):
        return obj.__name__ == LIBRARY or obj.__name__.startswith(LIBRARY + ".")
    module = getattr(obj, "__module__", None) or ""
    return callable(obj) and (module == LIBRARY or module.startswith(LIBRARY + "."))


def _names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


def references(fn: Callable, matches: Callable[[Any], bool]) -> list[str]:
    """The names through which ``fn`` (globals used by its code, or its closure) reaches an
    object for which ``matches`` is true."""
    code = getattr(fn, "__code__", None)
    if code is None:
        return []
    found = [
        name
        for name in sorted(_names(code))
        if name in getattr(fn, "__globals__", {}) and matches(fn.__globals__[name])
    ]
    for name, cell in zip(code.co_freevars, fn.__closure__ or (), strict=False):
        try:
            if matches(cell.cell_contents):
                found.append(name)
        except ValueError:  # an empty cell
            continue
    return found


def library_references(fn: Callable) -> list[str]:
    """The names through which ``fn`` reaches ``toyexp.objectives``."""
    return references(fn, _from_library)


@contextmanager
def library_masked() -> Iterator[None]:
    """Within the block, every objective's ``loss``, ``sample`` and ``integrate`` raise."""
    from toyexp import objectives

    def blocked(*_args, **_kwargs):
        raise Delegated("a library objective was called")

    with ExitStack() as stack:
        for module in objectives.OBJECTIVES.values():
            for attr in MASKED:
                if hasattr(module, attr):
                    stack.enter_context(mock.patch.object(module, attr, blocked))
        yield


def call_own(fn: Callable, *args: Any, what: str = "this") -> Any:
    """``fn(*args)`` with the library's objectives masked; ``AssertionError`` if ``fn`` uses
    them."""
    refs = library_references(fn)
    assert not refs, (
        f"{what} uses the library ({', '.join(refs)} comes from toyexp.objectives): the lab is to "
        "write it from scratch with the network call net(obs, x, t) only"
    )
    try:
        with library_masked():
            return fn(*args)
    except Delegated:
        raise AssertionError(
            f"{what} calls a library objective (toyexp.objectives ... loss/sample/integrate): "
            "write it from scratch with the network call net(obs, x, t) only"
        ) from None


class _Blocked(dict):
    """A stand-in for a library value (not a function): reading it raises ``Delegated``."""

    def _read(self, *_args, **_kwargs):
        raise Delegated("a library value was read")

    __getitem__ = __iter__ = __len__ = __contains__ = keys = items = values = get = _read


def call_without(fn: Callable, targets: list[tuple[str, str]], *args: Any, what: str) -> Any:
    """``fn(*args)`` with each library function (or value) ``targets`` names, ``(module path,
    attribute)``, replaced by a stand-in that raises when called (or read); ``AssertionError``
    if ``fn`` references one of them (or its module) through its globals or closure, or calls
    one at run time."""
    import importlib

    modules = {path: importlib.import_module(path) for path, _ in targets}
    banned = {id(getattr(modules[path], attr)) for path, attr in targets} | {
        id(m) for m in modules.values()
    }
    refs = [getattr(fn, "__name__", "it")] if id(fn) in banned else []  # the library's own
    refs += references(fn, lambda obj: id(obj) in banned)
    names = ", ".join(f"{path}.{attr}" for path, attr in targets)
    assert not refs, f"{what} uses the library ({', '.join(refs)}): write it yourself, not {names}"

    def blocked(*_args, **_kwargs):
        raise Delegated("a library function was called")

    try:
        with ExitStack() as stack:
            for path, attr in targets:
                value = getattr(modules[path], attr)
                stand_in = blocked if callable(value) else _Blocked()  # e.g. a COMPONENTS dict
                stack.enter_context(mock.patch.object(modules[path], attr, stand_in))
            return fn(*args)
    except Delegated:
        raise AssertionError(f"{what} calls the library ({names}): write it yourself") from None
