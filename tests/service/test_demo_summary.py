"""``roadahead demo`` ends with how its batches ended, and exits non-zero when any failed."""

from __future__ import annotations

from typer.testing import CliRunner

from app.cli import app
from app.cli.service_commands import summarize_batches
from tests.factories.processes import free_port


def test_the_summary_counts_and_gives_the_reasons():
    s = summarize_batches([{"status": "done"}, {"status": "done"},
                           {"status": "failed", "error": "transient failure (observer synthesis timed out), gave up"},
                           {"status": "failed", "error": "transient failure (observer synthesis timed out), gave up"},
                           {"status": "failed", "error": "ValueError: bad"},
                           {"status": "queued", "last_error": "SynthesisError: did not finish within 30 s"}])
    assert not s.ok and s.total == 6 and s.by_status == {"done": 2, "failed": 3, "unfinished": 1}
    assert s.reasons[0] == ("failed: transient failure (observer synthesis timed out), gave up", 2)
    text = s.text()
    assert "6 (2 done, 3 failed, 1 unfinished)" in text and "ValueError: bad" in text
    assert "unfinished: SynthesisError" in text
    assert summarize_batches([{"status": "done"}]).ok


def test_a_demo_whose_batches_fail_says_why_and_exits_non_zero(tmp_path, monkeypatch):
    from estimator.trip import TripProcessor
    from roadahead_sim import fleet

    real_fleet = fleet.simulate_fleet
    monkeypatch.setattr(fleet, "simulate_fleet", lambda **kw: real_fleet(sections=(("C", 250.0),), **kw))

    def poisoned(self, *_args, **_kwargs):  # before the observer synthesis: the test spends no CPU on it
        raise ValueError("a poisoned demo batch")

    monkeypatch.setattr(TripProcessor, "__init__", poisoned)
    monkeypatch.delenv("ROADAHEAD_ADMIN_TOKEN", raising=False)
    r = CliRunner().invoke(app, ["demo", "--exit", "--passes", "1", "--port", str(free_port()),
                                 "--database", str(tmp_path / "demo.db")])
    assert r.exit_code == 1, r.output
    assert "0 segments" in r.output
    assert "failed: ValueError: a poisoned demo batch" in r.output and " failed)" in r.output
