"""Report text for a scenario without a reference: the spread across engines instead of errors."""
from trhbench import report


def test_unreferenced_scenario_reports_the_spread_across_engines():
    records = [{"status": "ok", "metrics": {"tip_angle_deg": 110.0, "contact_force_n": 0.25}},
               {"status": "ok", "metrics": {"tip_angle_deg": 89.6, "contact_force_n": 0.20}},
               {"status": "failed", "metrics": {}}]
    text = report.spread(records)
    assert "89.6–110 deg" in text and "20.4 deg over 2 engines" in text
    assert "0.05 N over 2 engines" in text


def test_spread_needs_two_answers():
    assert "fewer than two engines" in report.spread([{"status": "ok", "metrics": {"tip_angle_deg": 1.0}}])
