"""The registry's rows (``toyexp.plumbing.claims``): one ``Claim`` per claim ID, in the order of the
claims list. Numbers here are copied from the committed results they link (each decimal is
checked against those files by ``tests/test_claims.py``); when a result is regenerated, its row
is rewritten and the README table with ``python -m toyexp.plumbing.claims --write``."""

from toyexp.plumbing.claims import Claim

TOY = "toyexp/results/README.md"
PUSHT = "minipusht/results/README.md"
POP = "python -m toyexp.population --out toyexp/results"

CLAIMS = [
    Claim(
        "T1", "regression = single-step denoising; its optimum is E[a|o]",
        "Bimodal toy (a = ±1, E[a|o] = 0.7 o): regression within 0.065 of E[a|o] on the grid, "
        "every output between the modes; unimodal toy error 0.018.",
        (POP,), "**reproduced**", ("toyexp/results/population.csv",), TOY,
        "tutorial/00_taxonomy.ipynb",
    ),
    Claim(
        "T2", "SF feeds z ~ N(0, I) at t = 0; its optimum is still E[a|o]",
        "SF within 0.047 of E[a|o]; its output sd over z is 0.005 (flow: 0.96).",
        (POP,), "**reproduced**", ("toyexp/results/population.csv",), TOY,
    ),
    Claim(
        "T3", "flow reproduces a bimodal a|o; regression, SF and first passes collapse to the "
        "mean; MIP's two-pass output sits off its training data",
        "Flow's mode fraction within 0.028 of p(o); every first pass within 0.04-0.09 of "
        "E[a|o]. MIP's second pass, handed t*·E[a|o] between the modes, snaps to the majority "
        "mode (0.91 at o = 0.6, E[a|o] = 0.42).",
        (POP,), "**reproduced**", ("toyexp/results/population.csv",), TOY,
    ),
    Claim(
        "T4", "MIP, RR and the MIP variants are deterministic; TSD uses noise yet fits no "
        "distribution",
        "Output sd across noise draws exactly 0 for all six; TSD samples with sd 0.47 but puts "
        "95% of its samples in the mode that holds 71% of the data.",
        (POP,), "**reproduced**", ("toyexp/results/population.csv",), TOY,
    ),
    Claim(
        "E1", "sin(1/x), N = 1024, 4-layer MLP: neither regression nor flow fits the high "
        "frequencies; flow(z = 0) ≈ regression",
        "1000 steps, 3 seeds, MSE on |x| < 0.1: regression 0.498 ± 0.045, flow z = 0 "
        "0.503 ± 0.011, predicting 0: 0.520. With 10x training or FiLM regression starts to "
        "fit the band and flow does not.",
        ("python -m toyexp --task sin_inverse",),
        "**reproduced** at the default budget; with longer training regression, not flow, fits "
        "more", ("toyexp/results/default/sin_inverse-paper_summary.csv",), TOY,
        "tutorial/02_expressivity.ipynb",
    ),
    Claim(
        "E2", "Theorem: for kappa-log-concave a|o, flow's Lipschitz constant is at most "
        "sqrt(1 + 1/k) times the drift's; rests on a contractivity bound and lemmas",
        "All three forms hold on 10 Gaussian families and log-concave mixtures (an equality for "
        "constant isotropic Sigma). One lemma is false as printed (violated at 45,708 of 74,250 "
        "grid points); corrected with the logarithmic norm it holds and the theorem survives.",
        ("python -m theory",),
        "**partly**: theorem reproduced; one supporting lemma false as printed (corrected)",
        ("theory/results/README.md",), "theory/results/README.md",
        "tutorial/04_lipschitz_bound.ipynb",
    ),
    Claim(
        "E3", "policy Lipschitz (zeroth order, action perturbation), Push-T state: regression "
        "0.90, flow 0.45",
        "100 ambiguous states (near neighbours, distant chunks) x 64 perturbations, 3 seeds, P1 "
        "policies, eps 0.1. As printed: regression 9.05, MIP 8.99, flow 10.34; by finite "
        "difference: regression 1.28, MIP 1.36, flow 1.89 (flow - regression +0.61 "
        "[+0.17, +1.06]).",
        ("python -m minipusht lipschitz --seeds 0 1 2 --out minipusht/results",),
        "**not reproduced**: flow is steeper than regression by both estimates, paired by seed",
        ("minipusht/results/lipschitz.csv",),
        f"{PUSHT}#e3-policy-lipschitz-constants-lipschitz",
    ),
    Claim(
        "M1", "flow with z = 0 / z ~ N / mean z, Push-T: 0.97 / 0.97 / 0.95",
        "P1 flow, 3 seeds x 100 test episodes, score 0.940 / 0.955 / 0.862; paired against z "
        "~ N: z = 0 -0.015 [-0.050, +0.021], mean z -0.093 [-0.192, +0.006] (z = 0's success "
        "+0.05 [+0.00, +0.11], better).",
        ("python -m minipusht mean_action --seeds 0 1 2 --out minipusht/results",),
        "**reproduced**: the deterministic read-outs are level with sampling in score (the mean "
        "over z lower by an interval that only just reaches 0)",
        ("minipusht/results/mean_action.csv", "minipusht/results/mean_action_paired.csv"),
        f"{PUSHT}#m1-flows-sampling-noise-mean_action", "tutorial/06_minipusht.ipynb",
    ),
    Claim(
        "M2", "the flow-over-regression gap persists on a z = 0 relabelling (0.78 vs 0.58 -> "
        "0.72 vs 0.64)",
        "z = 0 flows relabel 200 demos (59-81% of rollouts succeed), 3 seeds, 100 test states, "
        "score: flow - regression +0.079 [+0.012, +0.146] on the expert's data, +0.051 "
        "[-0.070, +0.171] on the relabelled (MIP - regression +0.018 [-0.002, +0.039]); every "
        "policy loses on the relabelled data.",
        ("python -m minipusht deterministic --seeds 0 1 2 --jobs 1 --out minipusht/results",),
        "**partly**: the gap shrinks as in the paper and is no longer distinguishable from 0",
        ("minipusht/results/deterministic.csv",),
        f"{PUSHT}#m2-a-deterministic-relabelling-deterministic",
    ),
    Claim(
        "M3", "one cluster of sampled actions at symmetric states; Q does not separate clusters",
        "4 ambiguous states x 3 seeds, 256 flow samples: 2-means separation 4.54 "
        "(deterministic data) / 4.37 (multimodal) vs 2.48 / 2.63 for a same-covariance "
        "Gaussian (+2.06 [+0.80, +3.31] paired); Q gap 0.13 / 0.27 std vs 0.12 / 0.12 for "
        "shuffled labels (level).",
        ("python -m minipusht clusters --seeds 0 1 2 --out minipusht/results",),
        "**partly**: two clusters, not one; Q does not separate them",
        ("minipusht/results/clusters.csv",),
        f"{PUSHT}#m3-flows-samples-and-q-at-ambiguous-states-clusters",
    ),
    Claim(
        "C1", "MIP ≈ TSD ≈ flow > regression ≈ SF ≥ RR; MIP-NoSup, MIP-Dagger worse than MIP "
        "(Tool-Hang: TSD 0.80, MIP 0.80, MIP-NoSup 0.42, MIP-Dagger 0.64, RR 0.54, SF 0.54)",
        "3 seeds, 100 test states, score: MIP 0.976 ≈ flow 0.955 > regression 0.850 ≈ RR 0.849; "
        "TSD 0.938 and MIP-NoSup [end to end] 0.874 below MIP; SF 0.878 / 0.886 / 0.889 (NFE 1 / "
        "3 / 9) above regression at 3 and 9; MIP-NoSup [printed] 0.912 and MIP-Dagger 0.908 "
        "level with MIP (paired). At coverage > 0.98 no gap widens (regression - MIP, success: "
        "-0.31 at 0.95, -0.13 at 0.98).",
        ("python -m minipusht variants --seeds 0 1 2 --out minipusht/results",
         "python -m minipusht precision --seeds 0 1 2 --out minipusht/results"),
        "**partly** on Push-T's score (the paper: Tool-Hang success): MIP ≈ flow > regression ≈ "
        "RR holds; TSD below MIP, SF above regression, MIP-NoSup [printed] and MIP-Dagger level "
        "with MIP (on the validation states: reproduced)",
        ("minipusht/results/variants.csv", "minipusht/results/precision.csv"),
        f"{PUSHT}#c1-c3-the-ablation-ladder-variants-and-a-high-precision-push-t-precision",
    ),
    Claim(
        "C2", "only MIP and flow improve with NFE (Tool-Hang)",
        "P1 policies, 3 seeds, 100 test states, paired, success: MIP's second pass +0.17 "
        "[+0.02, +0.32], flow 9 steps vs 1 +0.47 [+0.23, +0.71]; RR's second pass -0.05 [-0.17, "
        "+0.06] and SF at 3 or 9 steps level. Score: MIP +0.071 [-0.007, +0.149] (higher in "
        "every seed), flow level beyond 9 steps.",
        ("python -m minipusht nfe --seeds 0 1 2 --out minipusht/results",),
        "**reproduced** in success (the paper's metric): MIP and flow gain, SF and RR do not; "
        "MIP's score gain is level at 3 seeds (on the validation states: partly, RR lost and SF "
        "edged up)",
        ("minipusht/results/nfe.csv",), f"{PUSHT}#c2-a2-p2-function-evaluations-nfe",
    ),
    Claim(
        "C3", "noise in the observation (MIP-Obs, MIP-Dagger-Obs) degrades",
        "3 seeds, 100 test states: MIP-Obs 0.694 vs MIP 0.976 in score (-0.282 [-0.352, "
        "-0.213]); MIP-Dagger-Obs vs MIP-Dagger in success 0.36 vs 0.64 (-0.28 [-0.45, -0.12]), "
        "in score level (-0.138 [-0.310, +0.035]); Tool-Hang 0.00 for both.",
        ("python -m minipusht variants --seeds 0 1 2 --out minipusht/results",),
        "**reproduced** in success: both degrade (in score MIP-Dagger-Obs's loss is level at 3 "
        "seeds, worse on the validation states; neither collapses to 0)",
        ("minipusht/results/variants.csv",),
        f"{PUSHT}#c1-c3-the-ablation-ladder-variants-and-a-high-precision-push-t-precision",
    ),
    Claim(
        "C4", "L1 helps regression; the ordering holds under L1 and L2",
        "3 seeds, 100 test states, score L1 vs L2: regression 0.989 vs 0.850 (+0.138 [+0.060, "
        "+0.217]), flow 0.974 vs 0.955, MIP 0.998 vs 0.976 (both level); under L1 flow and MIP "
        "are level with regression.",
        ("python -m minipusht loss --seeds 0 1 2 --out minipusht/results",),
        "**partly**: L1 helps regression most; under L1 the ordering is gone",
        ("minipusht/results/loss.csv",),
        f"{PUSHT}#c4-l1-against-l2-loss",
    ),
    Claim(
        "A1", "off-manifold norm: flow 0.032 < MIP 0.043 < regression 0.058",
        "100 demo states x 8 perturbations, k = 4 nearest training chunks, 3 seeds, P1 "
        "policies: MIP 0.283, regression 0.286, RR 0.296 (both level with MIP, paired), SF 0.302 "
        "(+0.019 [+0.002, +0.036] vs MIP), flow 0.451 (+0.168 [+0.102, +0.235]).",
        ("python -m minipusht off_manifold --seeds 0 1 2 --out minipusht/results",),
        "**partly**: MIP closer than SF (Tool-Hang ordering), level with regression and RR; "
        "flow furthest, not closest, yet ahead of regression in closed loop",
        ("minipusht/results/off_manifold.csv",),
        f"{PUSHT}#a1-a2-off-manifold-norm-and-validation-error-off_manifold",
    ),
    Claim(
        "A2", "validation loss does not predict success",
        "Flow has twice everyone's validation MSE and the second-best score; RR has MIP's MSE and "
        "a score far below it (0.849 vs 0.976, 100 test states); flow's MSE is lowest at 3 steps "
        "while its score rises to 9.",
        ("python -m minipusht off_manifold --seeds 0 1 2 --out minipusht/results",
         "python -m minipusht nfe --seeds 0 1 2 --out minipusht/results"),
        "**reproduced**", ("minipusht/results/off_manifold.csv", "minipusht/results/nfe.csv"),
        f"{PUSHT}#a1-a2-off-manifold-norm-and-validation-error-off_manifold",
    ),
    Claim(
        "A3", "toys (authors' report): regression lowest reconstruction error; flow family lower "
        "off-subspace error",
        "`--full`, 3 seeds: in every setting regression's reconstruction L2 is within the seed "
        "spread of the lowest (FiLM L2: 0.0192 ± 0.0255, its seeds 0.0029 / 0.0060 / 0.0486; "
        "toy-code SF 0.0180 ± 0.0034); MIP lowest off the subspace in 3 of 4 settings, "
        "regression on the boundary in 2; flow matching never lowest.",
        ("python -m toyexp --full --jobs 1",),
        "**level** (reconstruction: three seeds cannot rank; the earlier run's regression lead "
        "rested on one seed); **partly** (off-subspace: MIP, not flow)",
        ("toyexp/results/README.md", "toyexp/results/full/reconstruction-report_runs.csv"), TOY,
        "tutorial/03_manifold_adherence.ipynb",
    ),
    Claim(
        "A4", "noise stabilises iteration: RR brittle, MIP corrects",
        "First pass perturbed by delta xi, P1's RR and MIP and a recipe TSD, 3 seeds: at "
        "delta 0.1 RR's second pass halves the error it is handed, MIP's removes 90% of it; "
        "closed-loop score on 100 test states 0.716 vs 0.978 (paired +0.261 [+0.223, +0.300]).",
        ("python -m minipusht stabilise --seeds 0 1 2 --out minipusht/results",),
        "**reproduced**: MIP and TSD better than RR at every delta",
        ("minipusht/results/stabilise.csv", "minipusht/results/stabilise_paired.csv"),
        f"{PUSHT}#a4-noise-makes-the-second-pass-robust-stabilise",
        "tutorial/07_closed_loop_analyses.ipynb",
    ),
    Claim(
        "R1", "ridge surrogate closed forms (B, C, rho_i, Phi) and their special cases",
        "All 20 formulas exact in sympy; block formulas to 0.0033 x (1e3 eps cond) on random SPD "
        "covariances; Monte Carlo converges at slope -0.5. Caveat: c_2 = 0 => B = 0 needs "
        "eta > 0 or lambda > 0.",
        ("python -m theory",), "**reproduced**", ("theory/results/README.md",),
        "theory/results/README.md", "tutorial/05_ridge_surrogate.ipynb",
    ),
    Claim(
        "R2", "the composed map is a smooth spectral shrinker, not a projection",
        "Factor in (0, 1] and decreasing in s_i, exactly. With action noise along a subspace the "
        "second pass's error response is a projection (to 3e-16), and with MIP's real first "
        "pass the factor is constant in s_i.",
        ("python -m theory",),
        "**partly**: shrinkage reproduced; the surrogate is less faithful to MIP than presented",
        ("theory/results/README.md",), "theory/results/README.md",
    ),
    Claim(
        "P1", "Push-T state: regression ≈ flow ≈ MIP (appendix table, score, best checkpoint / "
        "average of the last 5: 0.92-0.95 / 0.83-0.89, 0.91-0.98 / 0.89-0.95, 0.94-0.97 / "
        "0.92-0.95)",
        "U-Net recipe, 10k steps, 3 seeds x 200 episodes on held-out test states, score: MIP "
        "0.964, flow 0.953, SF 0.868, regression 0.842, RR 0.825; flow +0.110 [+0.056, +0.165] "
        "and MIP +0.121 [+0.075, +0.167] better than regression, paired (on the validation "
        "states the recipe was chosen on regression scored 0.899: it loses most off them). At "
        "20k steps: regression 0.943, flow 0.989, flow +0.046 [+0.004, +0.088].",
        ("python -m minipusht p1 --jobs 2 --ship --out minipusht/results",
         "python -m minipusht p1 --steps 20000 --objectives regression flow --jobs 2 --ship "
         "--out minipusht/results/p1_20k"),
        "**partly**: flow and MIP at the paper's scores, regression at its average range (at its "
        "best range with 2x training); flow and MIP above regression, where the paper has them "
        "level (the gap shrinks to +0.046 with 2x training, and stays)",
        ("minipusht/results/p1_summary.csv", "minipusht/results/p1_paired.csv",
         "minipusht/results/p1_20k/p1_paired.csv", "minipusht/results/validation/p1_summary.csv"),
        f"{PUSHT}#p1-five-objectives-in-closed-loop", "tutorial/06_minipusht.ipynb",
    ),
    Claim(
        "P2", "more flow steps go around the T",
        "Planned waypoints inside the T on held-out expert states, P1 flow, 3 seeds: 0.211 / "
        "0.248 / 0.233 / 0.224 at NFE 1 / 3 / 9 / 20; the expert's own chunks 0.260.",
        ("python -m minipusht nfe --seeds 0 1 2 --out minipusht/results",),
        "**not reproduced**: no trend with the number of steps",
        ("minipusht/results/nfe_runs.csv", "minipusht/results/nfe_chunks.png"),
        f"{PUSHT}#c2-a2-p2-function-evaluations-nfe",
    ),
    Claim(
        "P3", "a nearest-neighbour policy is far worse (Tool-Hang: 0 / 4 / 12 / 2 % at chunk 1 / "
        "8 / 16 / 32)",
        "VINN-style lookup in the 1000 demos, 100 test states, score 0.35 / 0.43 / 0.52 / 0.45 "
        "at chunk 1 / 8 / 16 / 32; in disjoint thirds of them 0.21-0.31. On the same states P4's "
        "learned policies at chunks 8-32 scored 0.16-0.55 above the lookup (paired); "
        "single-action ones 0.11-0.24 below it.",
        ("python -m minipusht chunk --seeds 0 1 2 --out minipusht/results",
         "python -m minipusht knn --seeds 0 1 2 --out minipusht/results"),
        "**reproduced** at chunks 8-32, reversed at chunk 1 (where learned policies fail); far "
        "from the paper's ~0 on this easier task",
        ("minipusht/results/knn.csv", "minipusht/results/knn_versus_learned.csv"),
        f"{PUSHT}#p3-a-nearest-neighbour-policy-knn",
    ),
    Claim(
        "P4", "chunk length matters more than the objective",
        "Chunks 1 / 8 / 16 / 32, 3 seeds, 100 test states, success: regression 0.00 / 0.71 / "
        "0.54 / 0.11, flow 0.00 / 0.74 / 0.57 / 0.16, MIP 0.00 / 0.79 / 0.84 / 0.24. Spread over "
        "chunk lengths minus spread over objectives: +0.636 [+0.518, +0.753] in success, +0.681 "
        "[+0.588, +0.774] in score; over chunks 8-32 only, +0.421 [+0.315, +0.528] in success, "
        "+0.149 [+0.099, +0.200] in score.",
        ("python -m minipusht chunk --seeds 0 1 2 --out minipusht/results",),
        "**reproduced** in success and score, with or without the single action; MIP is level "
        "with flow at 8-32 but below it at 1",
        ("minipusht/results/chunk.csv", "minipusht/results/chunk_paired.csv"),
        f"{PUSHT}#p4-chunk-length-chunk",
    ),
    Claim(
        "P5", "dataset quality: GCPs stay above regression, though they lose more",
        "200 demos per expert style, 3 seeds, 100 test states, score: flow and MIP above "
        "regression on the noisy and delayed data (delayed: regression 0.609, MIP 0.787, flow "
        "0.846), flow also on the deterministic (MIP +0.080 [-0.003, +0.162], level). The delayed "
        "data cost regression most (-0.265), MIP -0.167, flow -0.107 (both smaller, paired). In "
        "success (the paper's metric) MIP is above regression on every style.",
        ("python -m minipusht quality --seeds 0 1 2 --out minipusht/results",),
        "**partly**: GCPs above regression on the worse data (on the good data flow in score, MIP "
        "in success; on the validation states both on every style); they lose less (flow) or no "
        "more (MIP: less here, level on AVX-512 kernels), not more (not reproduced)",
        ("minipusht/results/quality.csv",), f"{PUSHT}#p5-dataset-quality-quality",
    ),
    Claim(
        "D1", "deterministic policies are as diverse as stochastic flow",
        "Route around the T from 100 shared test states, multimodal data, 3 seeds: entropy "
        "expert 1.49 bits, regression 1.51, MIP 1.48, flow z = 0 1.48, flow z ~ N 1.48 (all "
        "level with sampled flow, paired).",
        ("python -m minipusht diversity --seeds 0 1 2 --out minipusht/results",),
        "**reproduced**",
        ("minipusht/results/diversity.csv",), f"{PUSHT}#d1-behaviour-diversity-diversity",
    ),
    Claim(
        "S1", "at 2 steps MIP matches or beats shortcut policies distilled from a flow (CTM, LMD; "
        "Tool-Hang average MIP 0.64-0.88, CTM 0.26-0.37, LMD 0.52) in about half CTM's time",
        "Toy tasks, 3 seeds, 2 NFE, L2: MIP 0.042 / 0.146 / 0.020 against CTM 0.138 / 0.443 / "
        "0.207, LMD and MeanFlow higher still. Push-T, recipe's network, 3 seeds, test states, "
        "score at 2 calls: MIP 0.976, LMD 0.861 (-0.116 [-0.142, -0.090]), MeanFlow 0.719, CTM "
        "0.711, flow 0.738; flow at 9 steps 0.955 (level). CTM end to end 2.25x MIP's training "
        "time (bench).",
        ("python -m toyexp --shortcuts --jobs 1",
         "python -m toyexp.population --shortcuts --out toyexp/results",
         "python -m minipusht shortcuts --seeds 0 1 2 --out minipusht/results"),
        "**reproduced** on the toy tasks and on Push-T (every shortcut policy below MIP, paired)",
        ("toyexp/results/shortcuts/shortcuts.csv", "minipusht/results/shortcuts.csv", PUSHT),
        f"{PUSHT}#s1-mip-against-few-step-shortcut-policies-shortcuts",
    ),
]  # fmt: skip
