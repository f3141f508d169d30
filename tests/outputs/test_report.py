"""Report text for a scenario without a reference: the spread across engines instead of errors."""
from trhbench.outputs import report


def test_unreferenced_scenario_reports_the_spread_across_engines():
    records = [{"status": "ok", "metrics": {"tip_angle_deg": 110.0, "contact_force_n": 0.25}},
               {"status": "ok", "metrics": {"tip_angle_deg": 89.6, "contact_force_n": 0.20}},
               {"status": "failed", "metrics": {}}]
    text = report.spread(records)
    assert "89.6–110 deg" in text and "20.4 deg over 2 engines" in text
    assert "0.05 N over 2 engines" in text


def test_spread_needs_two_answers():
    assert "fewer than two engines" in report.spread([{"status": "ok", "metrics": {"tip_angle_deg": 1.0}}])


def test_a_force_the_engine_could_not_measure_reads_not_reported():
    # the reference has a force, the engine none (its note says why): not an empty "n/a" cell
    from trhbench.metrics.registry import cell, fmt
    record = {"status": "ok", "metrics": {"contact_force_n": None, "contact_force_ref_n": 0.1,
                                          "contact_force_error_pct": None, "tip_angle_error_pct": 1.0}}
    assert cell(record, "contact_force_error_pct") == "not reported"
    assert cell(record, "tip_angle_error_pct") == fmt("tip_angle_error_pct", 1.0)
    free = {"status": "ok", "metrics": {"contact_force_n": None, "contact_force_ref_n": None, "contact_force_error_pct": None}}
    assert cell(free, "contact_force_error_pct") == "—"  # no contact in the scenario: nothing to report


def test_the_report_says_when_its_timings_include_other_cases_contention():
    assert report.concurrency_note({"workers": 1, "cpu_count": 2}) == ""
    assert report.concurrency_note({"workers": None}) == ""  # a Dask run: no local worker count
    note = report.concurrency_note({"workers": 2, "cpu_count": 2})
    assert "2 cases ran at a time on 2 cores" in note and "--workers 1" in note
