"""The typed records that cross the run system's seams: a round's learning, an evaluation's summary."""

import pytest

from takead.learner.round_losses import RoundLosses


def test_round_losses_keep_the_stage_order_and_store_how_the_learner_ran_with_each_rate():
    losses = RoundLosses(simpo={"loss": 0.5, "samples": 10.0, "samples_per_s": 90.0},
                         dagger={"loss": 1.0, "samples": 20.0, "samples_per_s": 100.0}, blend={"step": 0.1}).ran(2, 1)
    assert [s for s, _ in losses.stages()] == ["dagger", "simpo", "blend"]
    doc = losses.to_json()
    assert list(doc) == ["dagger", "simpo", "blend"]
    assert doc["dagger"] == {"loss": 1.0, "samples": 20.0, "samples_per_s": 100.0, "threads": 2, "processes": 1}
    assert doc["blend"] == {"step": 0.1}  # no rate, so no threads
    assert RoundLosses.from_json(doc).to_json() == doc
    old = {"dagger": {"loss": 1.0, "samples_per_s": 9.0, "threads": 2}, "simpo": {"samples_per_s": 5.0}}
    assert RoundLosses.from_json(old).to_json() == old  # an older checkpoint's, without processes: as stored


def test_a_stage_that_did_not_run_is_absent_and_an_unknown_stage_is_refused_by_name():
    assert RoundLosses(dagger={"loss": 1.0}).to_json() == {"dagger": {"loss": 1.0}}
    with pytest.raises(ValueError, match=r"unknown stage\(s\) \['pretrain'\]"):
        RoundLosses.from_json({"pretrain": {"loss": 1.0}})


def test_an_evaluation_summary_reads_and_writes_the_report_fields_in_their_order():
    from takead.evaluate import report
    from takead.metrics import EvaluationSummary, RouteLog, summarize

    logs = [RouteLog("merge", 1, "val", ("merging",), 100.0, [], 0.1, completion=100.0, ended="completed", distance=50.0)]
    doc = report("p", logs, {"split": "val"})
    summary = EvaluationSummary.from_report(doc)
    assert summary.to_json() == {k: v for k, v in doc.items() if k != "routes"}
    assert list(summary.to_json()) == ["policy", *summarize(logs), "split"]
    assert summary.infraction_score == doc["is"]
    with pytest.raises(ValueError, match=r"evaluation report of p: no field\(s\) \['ds'\]"):
        EvaluationSummary.from_report({k: v for k, v in doc.items() if k != "ds"})
