"""Claim P4's paired analysis (``minipusht.studies.chunk.paired``) on hand-built rows whose effects
are known: the chunk length moves the score by 0.3, the objective by 0.03 (or the reverse)."""

import pytest

from minipusht.studies import chunk

METHODS = ("regression", "flow", "mip")
HORIZONS = (1, 8, 16, 32)


def rows(horizon_effect: float, method_effect: float) -> list[dict]:
    """Score = 0.5 + horizon_effect * (index of the horizon) / 3 + method_effect * (index of the
    method) / 2 + a seed-dependent offset that pairing must cancel; success = score / 2."""
    out = []
    for seed, offset in ((0, 0.0), (1, 0.05), (2, -0.04)):
        for i, m in enumerate(METHODS):
            for j, h in enumerate(HORIZONS):
                # a small interaction, so the paired differences are not all identical
                score = 0.5 + horizon_effect * j / 3 + method_effect * i / 2 + offset
                score += 0.002 * seed * (i - j)
                out.append({"method": m, "horizon": h, "seed": seed, "score": score,
                            "success": score / 2})  # fmt: skip
    return out


def claim(paired: list[dict], value: str = "score", label: str = "") -> dict:
    comparison = "chunk length spread minus objective spread" + label
    (row,) = [d for d in paired if d["comparison"] == comparison and d["value"] == value]
    return row


def test_spreads_measure_each_factor_per_seed():
    spreads = chunk.spreads(rows(0.3, 0.03))
    seed0 = {s["measure"]: s["score"] for s in spreads if s["seed"] == 0}
    # seed 0 has no interaction term: the spreads are exactly the planted effects
    assert seed0 == pytest.approx({"spread over chunk length": 0.3, "spread over objective": 0.03})


def test_chunk_length_matters_more_when_it_moves_the_score_more():
    paired = chunk.paired(rows(0.3, 0.03))
    row = claim(paired)
    # 0.3 - 0.03 planted, less the interaction's mean over seeds: (0.006 + 0.004) * mean(seed)
    assert row["verdict"] == "better" and row["diff"] == pytest.approx(0.26, abs=1e-6)
    assert claim(paired, "success")["verdict"] == "better"
    assert claim(chunk.paired(rows(0.03, 0.3)))["verdict"] == "worse"


def test_each_horizon_is_paired_with_the_default_and_each_method_with_regression():
    paired = chunk.paired(rows(0.3, 0.03))
    (one,) = [d for d in paired if d["comparison"] == "minus chunk 16" and d["method"] == "mip"
              and d["horizon"] == "1" and d["value"] == "score"]  # fmt: skip
    # horizon index 0 against index 2: -0.2, the seed offsets cancel; interaction 2 * 0.002 * s
    assert one["diff"] == pytest.approx(-0.2 + 0.004, abs=1e-3) and one["pairs"] == 3
    (mip,) = [d for d in paired if d["comparison"] == "minus regression" and d["method"] == "mip"
              and d["horizon"] == "32" and d["value"] == "score"]  # fmt: skip
    assert mip["diff"] == pytest.approx(0.03 + 0.004, abs=1e-3) and mip["baseline"] == "regression"
    assert not [
        d for d in paired if d.get("method") == "regression" and d["baseline"] == "regression"
    ]


def test_mip_is_paired_with_flow_at_each_horizon():
    paired = chunk.paired(rows(0.3, 0.03))
    against_flow = [d for d in paired if d["comparison"] == "minus flow" and d["value"] == "score"]
    assert {d["method"] for d in against_flow} == {"mip"}
    assert sorted(d["horizon"] for d in against_flow) == ["1", "16", "32", "8"]
    (one,) = [d for d in against_flow if d["horizon"] == "8"]
    # method index 2 against 1: 0.03 / 2; interaction 0.002 * s * (2 - 1), mean over seeds 0.002
    assert one["diff"] == pytest.approx(0.015 + 0.002, abs=1e-6) and one["baseline"] == "flow"


def test_the_claim_is_also_measured_without_the_single_action():
    row = claim(chunk.paired(rows(0.3, 0.03)), label=", chunks of 8 or more")
    # horizons 8-32 span 2 of the 3 index steps: 0.2 - 0.03, less the interaction's mean over
    # seeds (0.004 + 0.004) * mean(seed) = 0.008
    assert row["verdict"] == "better" and row["diff"] == pytest.approx(0.17 - 0.008, abs=1e-6)
