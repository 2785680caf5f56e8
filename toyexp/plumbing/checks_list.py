"""The reproduction check of every claim (``toyexp.plumbing.claims_check``), one ``Check`` per
claim ID in the order of the claims registry (``toyexp.plumbing.claims_list``;
``tests/test_claims_check.py`` keeps the two in step and every predicate true on the committed
results).

A check reruns what is cheap: a toy task's rows at its defaults (a toy network's numbers are
the same whether it trains alone or beside other seeds and jobs, so a check may rerun only the
objectives its claim rests on), a Push-T study re-evaluating the shipped checkpoints, the
theory checks. Its predicates are the verdict: a Push-T comparison is the ``verdict`` column of
a paired table (``better`` / ``worse``: the 95% interval over seeds excludes zero; ``level``:
it includes it); a toy statement is a bound that separates the outcomes the claim
distinguishes, its reason beside it.
"""

from toyexp.plumbing.checks import Cell, Check, Count, Level, Lowest, Rerun, where

TOY = "toyexp/results"
PUSHT = "minipusht/results"
POPULATION = f"{TOY}/population.csv"
SIN = f"{TOY}/default/sin_inverse-paper"
CHECKS_CSV = "theory/results/checks.csv"
# "Collapses to the mean" on the bimodal toy: within 0.2 of E[a|o] on the grid; at o = 0.6 the
# mean is 0.58 from the nearest mode, so 0.2 separates mean-seeking from mode-seeking with
# margin (the bound of tests/test_population.py).
MEAN = 0.2
# "Reproduces the mixture": mode weights within 0.1 of p(o) (2000 samples: binomial sd near
# 0.01; a mean-seeking or deterministic sampler is off by 0.5 or more).
MIXTURE = 0.1
FIRST_PASS_IS_THE_MEAN = ("regression", "straight_flow", "residual_regression",
                          "residual_regression[appendix]", "tsd", "tsd[appendix]", "mip",
                          "mip_dagger", "mip_obs", "mip_dagger_obs")  # fmt: skip
DETERMINISTIC = ("mip", "mip_dagger", "mip_nosup", "mip_obs", "mip_dagger_obs",
                 "residual_regression")  # fmt: skip


def theory(part: str) -> Rerun:
    """One part of ``python -m theory`` (each part draws from its own stream, so its rows are
    those of the whole run): its CSVs and its rows of checks.csv."""
    return Rerun(f"python -m theory --part {part} --quiet --out {{out}}",
                 (f"theory/results/{part}_*.csv", CHECKS_CSV), "theory/results/run.txt",
                 partial=True)  # fmt: skip


def population(*rows: str) -> Rerun:
    """``python -m toyexp.population``, only ``rows`` when given."""
    only = f" --rows {' '.join(rows)}" if rows else ""
    return Rerun(f"python -m toyexp.population{only} --out {{out}}", (POPULATION,),
                 f"{TOY}/population_run.txt", partial=bool(rows))  # fmt: skip


def study(name: str, given: tuple[str, ...] = ()) -> Rerun:
    """The Push-T study ``name`` at its committed seeds, one job: it re-evaluates the shipped
    checkpoints (``claims_check`` first makes sure none would train)."""
    return Rerun(f"python -m minipusht {name} --seeds 0 1 2 --jobs 1 --out {{out}}",
                 (f"{PUSHT}/{name}.csv", f"{PUSHT}/{name}_*.csv"), f"{PUSHT}/{name}_run.txt",
                 given)  # fmt: skip


def paired(name: str, verdict: str, **rows) -> Cell:
    """Study ``name``'s paired rows ``rows`` (every one) have ``verdict``."""
    return Cell(f"{PUSHT}/{name}_paired.csv", where(**rows), "verdict", "==", verdict)


def pop(label, column: str, op: str, bound: float) -> Cell:
    return Cell(POPULATION, where(objective=label), column, op, bound)


VS_MIP = dict(baseline="mip", value="score")
SPREADS = ("chunk length spread minus objective spread",
           "chunk length spread minus objective spread, chunks of 8 or more")  # fmt: skip
CHECKS = {
    "T1": Check((population("regression"),), (
        pop("regression", "first_pass_err", "<", MEAN),
        pop("regression", "frac_plus_err", ">", 0.5),  # all its mass between the modes
        pop("regression", "unimodal_err", "<", 0.1),  # unimodal data noise sd 0.05
    ), "minutes"),
    "T2": Check((population("straight_flow", "flow"),), (
        pop("straight_flow", "first_pass_err", "<", MEAN),
        pop("straight_flow", "z_std", "<", 0.1),  # SF ignores its noise; flow's sd is ~1
        pop("flow", "z_std", ">", 0.1),
    ), "minutes"),
    "T3": Check((population(),), (
        pop("flow", "frac_plus_err", "<", MIXTURE),
        pop("flow", "frac_between", "<", 0.1),
        pop(FIRST_PASS_IS_THE_MEAN, "first_pass_err", "<", MEAN),
        pop(("regression", "straight_flow"), "frac_plus_err", ">", 0.5),
        # MIP's second pass from t* E[a|o] snaps to the majority mode: past halfway to +1
        pop("mip", "full_at_0.6", ">", 0.7),
    ), "tens of minutes"),
    "T4": Check((population(),), (
        pop(DETERMINISTIC, "sample_std", "==", 0.0),
        pop("tsd", "sample_std", ">", 0.1),  # it samples with noise ...
        pop("tsd", "frac_plus_at_0.6", ">", 0.85),  # ... yet p(+1 | 0.6) is 0.71
    ), "tens of minutes"),
    "E1": Check((Rerun("python -m toyexp --task sin_inverse --jobs 1 --out {out}",
                       (f"{SIN}_*.csv",), f"{TOY}/default/run.txt"),), (
        # "does not fit the band": its band MSE above half of predicting 0 (a fit of the band
        # takes it far below; the longer runs of steps_sin*/ that start to fit get there)
        *(Cell(f"{SIN}_summary.csv", where(objective=o), "mse_high_mean", ">",
               than=where(objective="ref:zero"), factor=0.5)
          for o in ("regression", "flow@9:zero")),
        # flow(z = 0) ~ regression: no further from regression than 1.5 x the distance between
        # two regression seeds (0.9x at this budget; where the curves move apart with longer
        # training, the README has 1.4-1.7x with concatenation and 3x with FiLM at 1000 steps)
        Cell(f"{SIN}_pairs.csv", where(objective="flow@9:zero vs regression"), "rel_high_mean",
             "<", than=where(objective="regression vs regression (next seed)"), factor=1.5),
    ), "minutes"),
    "E2": Check((theory("lipschitz"),), (
        Count(CHECKS_CSV, where(claim="E2", status="fail"), "==", 0),
        Cell(CHECKS_CSV, where(name="lemma:avg velocity bound (printed)"), "status", "==",
             "false as printed"),
    ), "minutes"),
    "E3": Check((study("lipschitz"),), (
        paired("lipschitz", "worse", method="flow", value=("lipschitz_obs", "lipschitz_printed")),
    ), "minutes"),
    "M1": Check((study("mean_action"),), (
        paired("mean_action", "level", noise=("zero", "mean"), value="score"),
    ), "tens of minutes"),
    "M2": Check((study("deterministic"),), (
        paired("deterministic", "better", method="flow", value="score", data="original"),
        paired("deterministic", "level", method=("flow", "mip"), value="score",
               data="relabelled"),
    ), "tens of minutes", note="once its relabelled-data policies are cached: they do not ship, "
       "and until the study has trained them (~1.5 h) the check reports them missing"),
    "M3": Check((study("clusters"),), (
        paired("clusters", "better", measure="separation"),
        paired("clusters", "level", measure="q_gap_in_std"),
    ), "minutes"),
    "C1": Check((study("variants"), study("precision")), (
        paired("variants", "level", label=("flow", "mip_nosup[printed]", "mip_dagger"), **VS_MIP),
        paired("variants", "worse", label=("regression", "tsd", "mip_nosup[end_to_end]"),
               **VS_MIP),
        paired("variants", "worse", label="mip_dagger", baseline="mip", value="success"),
        paired("variants", "level", baseline="regression", value="score",
               label=("straight_flow NFE 1", "residual_regression")),
        paired("variants", "better", baseline="regression", value="score",
               label=("straight_flow NFE 3", "straight_flow NFE 9")),
        paired("precision", "level", method="flow", value="success", threshold=0.98),
        # no gap widens at the stricter threshold: regression's success gap to MIP shrinks
        Cell(f"{PUSHT}/precision_paired.csv",
             where(method="regression", value="success", threshold=0.98), "diff", ">",
             than=where(method="regression", value="success", threshold=0.95)),
    ), "tens of minutes"),
    "C2": Check((study("nfe"),), (
        paired("nfe", "better", method="mip", nfe=2, value="success"),
        paired("nfe", "better", method="flow", nfe=9, baseline=1, value="success"),
        paired("nfe", "level", method="residual_regression", nfe=2, value=("score", "success")),
        paired("nfe", "level", method="straight_flow", value=("score", "success")),
        paired("nfe", "level", method="mip", value="score"),
        paired("nfe", "level", method="flow", nfe=20, baseline=9, value="score"),
    ), "minutes"),
    "C3": Check((study("variants"),), (
        paired("variants", "worse", label="mip_obs", **VS_MIP),
        paired("variants", "worse", label="mip_dagger_obs", baseline="mip_dagger",
               value="success"),
        paired("variants", "level", label="mip_dagger_obs", baseline="mip_dagger", value="score"),
    ), "minutes"),
    "C4": Check((study("loss"),), (
        paired("loss", "better", label="regression L1", baseline="regression L2", value="score"),
        paired("loss", "level", label=("flow L1", "mip L1"), baseline="regression L1",
               value="score"),
        # L1 helps regression most
        *(Cell(f"{PUSHT}/loss_paired.csv", where(label="regression L1", value="score"), "diff",
               ">", than=where(label=f"{o} L1", baseline=f"{o} L2", value="score"))
          for o in ("flow", "mip")),
    ), "minutes"),
    "A1": Check((study("off_manifold"),), (
        paired("off_manifold", "worse", label=("straight_flow", "flow NFE 9"),
               value="off_manifold_k4"),
        paired("off_manifold", "level", label=("regression", "residual_regression"),
               value="off_manifold_k4"),
    ), "minutes"),
    "A2": Check((study("off_manifold"), study("nfe")), (
        paired("off_manifold", "worse", label="flow NFE 9", value="validation_mse"),
        paired("off_manifold", "level", label="flow NFE 9", value="score"),
        paired("off_manifold", "level", label="residual_regression", value="validation_mse"),
        paired("off_manifold", "worse", label="residual_regression", value="score"),
    ), "minutes"),
    "A3": Check((Rerun("python -m toyexp --full --task reconstruction:report --jobs 1 --out {out}",
                       (f"{TOY}/full/reconstruction-report_*.csv",), f"{TOY}/full/run.txt"),), (
        # level: regression within the seed spread of the lowest in every setting; the earlier
        # trainer's "regression lowest in 3 of 4" rested on one seed
        Level(f"{TOY}/full/reconstruction-report_summary.csv", "l2", "objective", "regression",
              ("regression", "flow@9", "flow@9:zero", "straight_flow[toy_code]@9", "mip", "mip@1"),
              ("cond", "loss")),
    ), "tens of minutes", note="the reconstruction half; the off-subspace half is the rest of "
       "--full, whose wall time is in toyexp/results/README.md"),
    "A4": Check((study("stabilise"),), (
        paired("stabilise", "better", method=("mip", "tsd"), baseline="residual_regression",
               value="score"),
    ), "minutes"),
    "R1": Check((theory("ridge"),), (
        Count(CHECKS_CSV, where(claim="R1", status="fail"), "==", 0),
        Count(CHECKS_CSV, where(claim="R1", status="pass"), ">", 0),
    ), "minutes"),
    "R2": Check((theory("ridge"),), (
        Count(CHECKS_CSV, where(claim="R2", status="fail"), "==", 0),
        Count(CHECKS_CSV, where(claim="R2", status="pass"), ">", 0),
    ), "minutes"),
    "P1": Check((study("p1"),), (
        paired("p1", "better", objective=("flow", "mip"), value="score"),
    ), "minutes", note="the 10k-step policies; the 20k-step rerun is `python -m minipusht p1 "
       "--steps 20000 --objectives regression flow`"),
    "P2": Check((study("nfe"),), (
        # the paper: more steps, fewer waypoints in the T ("worse" from NFE 1); not here
        Cell(f"{PUSHT}/nfe_paired.csv", where(method="flow", value="waypoints_in_t", baseline=1),
             "verdict", "!=", "worse"),
    ), "minutes"),
    "P3": Check((study("knn", given=(f"{PUSHT}/chunk_runs.csv",)),), (
        Cell(f"{PUSHT}/knn_versus_learned.csv", where(value="score", horizon=(8, 16, 32)),
             "verdict", "==", "better"),
        Cell(f"{PUSHT}/knn_versus_learned.csv", where(value="score", horizon=1), "verdict",
             "==", "worse"),
    ), "minutes", note="the lookup rerun; the learned policies' rows are P4's committed ones"),
    "P4": Check((study("chunk"),), (
        Cell(f"{PUSHT}/chunk_paired.csv", where(value=("success", "score"), comparison=SPREADS),
             "verdict", "==", "better"),
    ), "minutes"),
    "P5": Check((study("quality"),), (
        paired("quality", "better", objective=("flow", "mip"), baseline="regression",
               value="score", comparison="minus regression", style=("noisy", "delayed")),
        paired("quality", "better", objective="mip", baseline="regression", value="success",
               comparison="minus regression"),
        # "they lose less": flow's smaller loss holds on both kernel paths, MIP's only on AVX2
        # (level on AVX-512), so the verdict claims for MIP only that it does not lose more
        paired("quality", "better", objective="flow", value="cost", style="delayed", of="score"),
        Cell(f"{PUSHT}/quality_paired.csv",
             where(objective="mip", value="cost", style="delayed", of="score"), "verdict", "!=",
             "worse"),
    ), "minutes"),
    "D1": Check((study("diversity"),), (
        paired("diversity", "level", value="route_entropy_bits"),
    ), "minutes"),
    "S1": Check((Rerun("python -m toyexp --shortcuts --jobs 1 --out {out}",
                       (f"{TOY}/shortcuts/*.csv",), f"{TOY}/shortcuts/run.txt"),
                 study("shortcuts")), (
        Lowest(f"{TOY}/shortcuts/shortcuts.csv", "l2_mean", "objective", "mip",
               ("mip", "ctm", "lmd", "meanflow"), ("task",), 3),
        paired("shortcuts", "worse", label=("ctm", "lmd", "meanflow"), value="score"),
    ), "tens of minutes"),
}  # fmt: skip
