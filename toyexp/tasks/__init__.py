"""The paper's toy tasks, one module each, behind one interface (claims E1 and A3).

    from toyexp import tasks
    task = tasks.get("projection")
    data = task.make_data(0, task.CONFIGS["resolvable"])   # train and eval tensors
    metrics = task.evaluate(prediction, data)              # dict of floats

Each module defines ``NAME``, ``CONFIGS`` (named ``Config``s, the first the default),
``OBJECTIVES`` (its default objective specs for ``python -m toyexp``), ``TABLE_METRICS``,
``KEY_METRICS``, ``make_data(seed, config) -> Data``, ``evaluate(pred, data, std=None) -> dict``,
``describe(data) -> str`` and ``plot(preds, data, summary, path=None) -> Figure``; every metric
is defined in its module docstring, and ``compare(preds, data) -> rows`` (distances between the
curves of different objectives, ``sin_inverse``'s), ``compare = None`` where a task has none.
"""

from types import ModuleType

from . import lie, projection, reconstruction, sin_inverse
from ._common import Config, Data

TASKS: dict[str, ModuleType] = {
    module.NAME: module for module in (sin_inverse, reconstruction, projection, lie)
}


def get(name: str | ModuleType) -> ModuleType:
    """The task module called ``name`` (a module is returned as is)."""
    if isinstance(name, ModuleType):
        return name
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid: {', '.join(TASKS)}")
    return TASKS[name]


__all__ = ["TASKS", "Config", "Data", "get"]
