"""Every grader in ``tutorial/checks``, called as a student would call it: the reference answer
passes, at least two plausible wrong answers (a sign, a time convention, a missing term or
scaling) fail with a hint that says what to fix, and at least one shortcut (a library call, a
re-export, an import inside the answer, the check's own reference, a forbidden routine) is
refused by the grader's guard.

One row per grader in ``GRADERS``; a grader whose reference run trains networks or rolls out
Push-T episodes is graded in full in the named test of its own file (``ELSEWHERE``), so that the
training is not repeated here. ``test_every_grader_has_a_row`` fails for a grader added to
``tutorial/checks`` without either. The Push-T lab has rows here on its tiny budget
(``TUTORIAL_QUICK=1``, set by ``conftest.py``), marked ``slow`` since each still trains.

The wrong answers and shortcuts, with their rows, are in ``tutorial_answers_labs.py`` (00, 01),
``tutorial_answers_toy.py`` (02, 03) and ``tutorial_answers_theory_pusht.py`` (04-07); the
reference answers are those of the per-notebook test files (one copy each).
"""

import importlib
import inspect

import pytest
import tutorial_answers_labs
import tutorial_answers_theory_pusht
import tutorial_answers_toy

from tutorial.checks import run

#: every grader's row, from the three answer modules of this folder
GRADERS = (
    tutorial_answers_labs.ROWS | tutorial_answers_toy.ROWS | tutorial_answers_theory_pusht.ROWS
)

#: graders whose reference run trains or rolls out: the test that grades each in full (reference,
#: wrong answers that only training or the rollout exposes, shortcuts)
ELSEWHERE = {
    "objectives.check_flow_lab": (
        "test_tutorial_checks_core",
        "test_flow_lab_trains_and_grades_the_modes",
    ),
    "objectives.check_mip_lab": (
        "test_tutorial_checks_core",
        "test_mip_lab_trains_and_matches_the_reference",
    ),
    "minipusht.check_rollout": (
        "test_tutorial_checks_minipusht",
        "test_rollout_check_accepts_the_reference_and_rejects_unclipped_or_delegated_rollouts",
    ),
    "capstone.check_capstone": (
        "test_tutorial_checks_capstone",
        "test_the_librarys_objectives_are_refused_by_name_path_and_identity",
    ),
    "capstone.check_interface": (
        "test_tutorial_checks_capstone",
        "test_interface_mistakes_are_rejected",
    ),
    "capstone.check_loss": (
        "test_tutorial_checks_capstone",
        "test_an_objective_that_learns_the_wrong_target_is_rejected",
    ),
    "capstone.check_sample": (
        "test_tutorial_checks_capstone",
        "test_interface_mistakes_are_rejected",
    ),
    "capstone.check_feeding": (
        "test_tutorial_checks_capstone",
        "test_a_sampler_that_feeds_a_instead_of_t_a_is_rejected",
    ),
    "capstone.check_cli": (
        "test_tutorial_checks_capstone",
        "test_a_capstone_objective_trains_on_push_t_by_name",
    ),
}
MODULES = ("taxonomy", "objectives", "expressivity", "manifold", "lipschitz", "ridge", "minipusht",
           "closed_loop", "capstone")  # fmt: skip
IDS = [f"{c.__module__.rsplit('.', 1)[1]}.{c.__name__}" for c in GRADERS]
#: graders whose rows train a network even at the tiny budget (the Push-T lab): ``slow``
SLOW = {"minipusht.check_pusht_lab"}
ROWS = [
    pytest.param(check, row, id=name, marks=[pytest.mark.slow] if name in SLOW else [])
    for name, (check, row) in zip(IDS, GRADERS.items(), strict=True)
]


def _args(answer) -> tuple:
    """A grader's arguments: the answer, or the tuple of them for a grader that takes several
    (``check_pusht_lab``: loss, sampler, rollout)."""
    return answer if isinstance(answer, tuple) else (answer,)


def test_every_grader_has_a_row():
    graders = {
        f"{name}.{attr}"
        for name in MODULES
        for attr, fn in vars(importlib.import_module(f"tutorial.checks.{name}")).items()
        if attr.startswith("check_") and inspect.isfunction(fn)
    }
    assert graders == set(IDS) | set(ELSEWHERE), "a grader without a row here or in ELSEWHERE"
    for module, test in ELSEWHERE.values():
        assert callable(getattr(importlib.import_module(module), test)), test


@pytest.mark.parametrize(("check", "row"), ROWS)
def test_the_reference_passes(check, row, capsys):
    assert run(check, *_args(row[0])) is True
    assert "passed" in capsys.readouterr().out


@pytest.mark.parametrize(("check", "row"), ROWS)
def test_plausible_wrong_answers_fail_with_a_hint(check, row):
    assert len(row[1]) >= 2, "at least two plausible wrong answers per grader"
    for wrong, hint in row[1]:
        with pytest.raises(AssertionError, match=hint):
            check(*_args(wrong))


@pytest.mark.parametrize(("check", "row"), ROWS)
def test_shortcuts_are_refused(check, row):
    assert row[2], "at least one shortcut per grader"
    for shortcut, refusal in row[2]:
        with pytest.raises(AssertionError, match=refusal):
            check(*_args(shortcut))


@pytest.mark.parametrize(("check", "row"), ROWS)
def test_an_untouched_stub_is_not_attempted(check, row, capsys):
    def stub(*_args):
        raise NotImplementedError

    assert run(check, *[stub] * len(_args(row[0]))) is False
    assert "not attempted yet" in capsys.readouterr().out
