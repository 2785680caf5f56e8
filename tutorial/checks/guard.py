"""Make sure an answer is the student's own code, not a call into the library.

A check that only compared outputs with the library would accept the library's function itself,
so every grader declares, beside it, what it grades against: an ``Against`` of the library
functions its exercise asks the student to write (with the helpers they are built from, in their
own module) and the routines the exercise forbids (``"scipy.integrate.*"``: every function of
that module). The labs of notebooks 00 and 01, which write an objective from scratch, grade
against every library objective (``library_objectives``). ``call_without(answer, against, ...)``
refuses an answer that reaches one of them *by identity*, whatever name it is bound to:

* the answer is one of them, or its code (with nested functions and the notebook's own helpers
  it calls, two levels) names a global, closure cell or default that is one of them or one of
  their modules, or a module attribute that is one (``projection.residual_ratio`` *is*
  ``_common.residual_ratio``);
* its code imports one of their modules, or one of them from anywhere (``IMPORT_NAME`` and its
  from-list in the bytecode);
* it calls one at run time (a ``sys.setprofile`` hook compares the code object of every Python
  function called, and every C function called, with the refused ones).

The reference values a check compares with must be computed *outside* ``call_without``.
"""

import dis
import functools
import importlib
import sys
import types
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from typing import Any
from unittest import mock


class Delegated(RuntimeError):
    """Raised by a blocked library value read from a student's answer."""


def _names(code: types.CodeType) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


PROJECT = ("toyexp", "theory", "minipusht", "tutorial")


def _resolve(path: str) -> Any:
    """The object at a dotted ``path``: the longest importable module prefix, then attributes."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(path)


def _helpers(fn: Callable, depth: int = 2) -> list[types.FunctionType]:
    """The functions of ``fn``'s own module that ``fn`` calls by global name, ``depth`` levels."""
    found: list[types.FunctionType] = []
    frontier = [fn]
    for _ in range(depth):
        nxt = []
        for f in frontier:
            for name in sorted(_names(f.__code__)):
                value = f.__globals__.get(name)
                if (
                    isinstance(value, types.FunctionType)
                    and value.__module__ == fn.__module__
                    and value is not fn
                    and value not in found
                ):
                    found.append(value)
                    nxt.append(value)
        frontier = nxt
    return found


class Against:
    """What a grader grades against: ``functions``, dotted paths of the library functions (or
    values) the exercise asks for, and ``forbid``, routines the exercise forbids (``"m.*"``:
    every public function of module ``m``); ``label`` names them all in a hint when listing
    them would be too long. Resolved once, on first use."""

    def __init__(self, *functions: str, forbid: tuple[str, ...] = (), label: str | None = None):
        self.functions, self.forbid, self.label = functions, forbid, label
        self._banned: dict[int, tuple[Any, str]] | None = None

    def names(self) -> str:
        return self.label or ", ".join(self.functions + self.forbid)

    def banned(self) -> dict[int, tuple[Any, str]]:
        """id -> (object, label) of every refused object: the functions, the helpers they call
        in their own module, the forbidden routines, and the modules they are reached through
        (for refusing a module reference or an import)."""
        if self._banned is None:
            out: dict[int, tuple[Any, str]] = {}

            def add(obj, label):
                out.setdefault(id(obj), (obj, label))

            for path in self.functions:
                obj = _resolve(path)
                add(obj, path)
                add(importlib.import_module(path.rsplit(".", 1)[0]), path.rsplit(".", 1)[0])
                if isinstance(obj, types.FunctionType):
                    add(sys.modules[obj.__module__], obj.__module__)
                    for helper in _helpers(obj):
                        add(helper, f"{helper.__module__}.{helper.__name__}, which {path} uses")
            for path in self.forbid:
                if path.endswith(".*"):
                    module = importlib.import_module(path[:-2])
                    add(module, module.__name__)
                    top = module.__name__.split(".")[0]
                    for attr, value in vars(module).items():
                        defined = getattr(value, "__module__", None) or ""
                        if not attr.startswith("_") and callable(value) and defined.startswith(top):
                            add(value, f"{module.__name__}.{attr}")
                else:
                    add(_resolve(path), path)
            self._banned = out
        return self._banned

    def code_ids(self) -> dict[int, str]:
        """id of the code object -> label, for every refused Python function (unwrapped: a
        decorator's wrapper code, e.g. torch.no_grad's, is shared by every function it wraps)."""
        out = {}
        for obj, label in self.banned().values():
            inner = _unwrap(obj)
            if isinstance(inner, types.FunctionType):
                out[id(inner.__code__)] = label
        return out

    def module_names(self) -> set[str]:
        return {o.__name__ for o, _ in self.banned().values() if isinstance(o, types.ModuleType)}


#: the objectives' shared modules: allowed to the capstone, refused to the from-scratch labs
SHARED = ("toyexp.gcp.objectives._common", "toyexp.gcp.objectives._flowmap")


def library_objectives(shared: bool = True) -> Against:
    """Every library objective's ``loss``, ``sample`` and ``integrate``, with the helpers of
    their own modules. ``shared=False`` also refuses every function of the objectives' shared
    modules (``SHARED``): a lab written "with the network call only" may not use them."""
    from toyexp.gcp import objectives

    return Against(
        *(
            f"{module.__name__}.{attr}"
            for module in objectives.OBJECTIVES.values()
            for attr in ("loss", "sample", "integrate")
            if hasattr(module, attr)
        ),
        forbid=() if shared else tuple(f"{name}.*" for name in SHARED),
        label="the library's objectives (toyexp.gcp.objectives)",
    )


def _imports(code: types.CodeType) -> Iterator[tuple[str, tuple[str, ...]]]:
    """(module, names imported from it) for every import statement in ``code`` and nested code."""
    consts = []
    for ins in dis.get_instructions(code):
        if ins.opname == "LOAD_CONST":
            consts.append(ins.argval)
        elif ins.opname == "IMPORT_NAME":
            fromlist = consts[-1] if consts and isinstance(consts[-1], tuple) else ()
            yield ins.argval, fromlist
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _imports(const)


def _unwrap(fn: Any) -> Any:
    while True:
        if isinstance(fn, functools.partial):
            fn = fn.func
        elif isinstance(fn, types.MethodType):
            fn = fn.__func__
        elif hasattr(fn, "__wrapped__"):
            fn = fn.__wrapped__
        else:
            return fn


def reaches(fn: Callable, against: Against, depth: int = 2) -> list[str]:
    """How ``fn`` reaches what ``against`` refuses, statically (empty if it does not)."""
    banned, modules = against.banned(), against.module_names()
    found: list[str] = []
    seen: set[int] = set()

    def visit(f: Any, level: int) -> None:
        f = _unwrap(f)
        if id(f) in banned:
            found.append(f"{getattr(f, '__name__', 'it')} is {banned[id(f)][1]}")
            return
        code = getattr(f, "__code__", None)
        if code is None or id(f) in seen:
            return
        seen.add(id(f))
        names = _names(code)
        bound = [(n, f.__globals__[n]) for n in sorted(names) if n in f.__globals__]
        cells = zip(code.co_freevars, f.__closure__ or (), strict=False)
        bound += [(n, c.cell_contents) for n, c in cells if c.cell_contents is not None]
        defaults = list(f.__defaults__ or ()) + list((f.__kwdefaults__ or {}).values())
        bound += [("a default argument", d) for d in defaults]
        for name, value in bound:
            if id(value) in banned:
                found.append(f"{name} is {banned[id(value)][1]}")
            elif isinstance(value, types.ModuleType):
                for attr in sorted(names):
                    inner = getattr(value, attr, None)
                    if inner is not None and id(inner) in banned:
                        found.append(f"{name}.{attr} is {banned[id(inner)][1]}")
            elif isinstance(value, types.FunctionType) and level < depth:
                if (value.__module__ or "").split(".")[0] not in PROJECT:  # the notebook's own
                    visit(value, level + 1)
        for module, fromlist in _imports(code):
            if module in modules:
                found.append(f"it imports {module}")
            for attr in fromlist:
                inner = getattr(sys.modules.get(module), attr, None)
                if f"{module}.{attr}" in modules or (inner is not None and id(inner) in banned):
                    found.append(f"it imports {attr} from {module}")

    visit(fn, 0)
    return list(dict.fromkeys(found))


@contextmanager
def watching(against: Against) -> Iterator[list[str]]:
    """Within the block, every call of a refused function is recorded in the yielded list."""
    codes = against.code_ids()
    builtins = {i: label for i, (obj, label) in against.banned().items() if callable(obj)}
    hits: list[str] = []

    def profile(frame, event, arg):
        if event == "call":
            label = codes.get(id(frame.f_code))
            if label is not None:
                hits.append(label)
        elif event == "c_call" and id(arg) in builtins:
            hits.append(builtins[id(arg)])

    previous = sys.getprofile()
    sys.setprofile(profile)
    try:
        yield hits
    finally:
        sys.setprofile(previous)


class _Blocked(dict):
    """A stand-in for a library value (not a function): reading it raises ``Delegated``."""

    def _read(self, *_args, **_kwargs):
        raise Delegated("a library value was read")

    __getitem__ = __iter__ = __len__ = __contains__ = keys = items = values = get = _read


def call_without(fn: Callable, against: Against, *args: Any, what: str) -> Any:
    """``fn(*args)``; ``AssertionError`` if ``fn`` reaches what ``against`` refuses (statically,
    see ``reaches``) or calls one of them at run time. A library *value* that ``against``
    names (e.g. a ``COMPONENTS`` dict) is replaced, where it is declared, by one that raises
    when read."""
    refs = reaches(fn, against)
    assert not refs, (
        f"{what} uses the library ({'; '.join(refs)}): write it yourself, without {against.names()}"
    )
    with ExitStack() as stack:
        for path in against.functions:
            module, attr = path.rsplit(".", 1)
            if not callable(_resolve(path)):
                stand_in = _Blocked()
                stack.enter_context(mock.patch.object(sys.modules[module], attr, stand_in))
        hits = stack.enter_context(watching(against))
        try:
            result = fn(*args)
        except Delegated:
            hits.append("a library value")
        finally:
            called = list(dict.fromkeys(hits))
    assert not called, (
        f"{what} calls the library ({', '.join(called)}) at run time: write it yourself, "
        f"without {against.names()}"
    )
    return result
