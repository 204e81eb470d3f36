"""`adaptgrasp reproduce --preset smoke`: every stage end to end, then a rerun that finds everything done."""

import json

import pytest

from adaptgrasp.cli import main
from adaptgrasp.reproduce import plan


def test_plan_validates_its_inputs(tmp_path):
    with pytest.raises(ValueError, match="preset must be one of"):
        plan("huge", tmp_path)
    with pytest.raises(ValueError, match="variants"):
        plan("smoke", tmp_path, variants=("pixels",))
    runs = plan("default", tmp_path)["runs"]
    assert {(c.variant, c.seed) for _, c in runs} == {(v, s) for v in ("latent_env", "latent") for s in (0, 1, 2)}
    assert {c.variant for _, c in plan("default", tmp_path, variants=("visual",))["runs"]} == {"visual"}
    assert plan("paper", tmp_path)["runs"][0][1].total_steps == 10_000_000


def test_reproduce_smoke_end_to_end(tmp_path, capsys):
    out = tmp_path / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out)]) == 0
    report = out / "report"
    for name in ("summary.md", "summary.csv", "summary.json", "learning_curves.png", "learning_curves.pdf"):
        assert (report / name).stat().st_size > 0, name
    summary = json.loads((report / "summary.json").read_text())
    assert set(summary["variants"]) == {"latent_env", "latent", "visual", "state"}
    assert all(r["steps"] == 1200 for r in summary["runs"])
    assert "Latent+Env" in capsys.readouterr().out

    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("model.zip")}
    assert main(["reproduce", "--preset", "smoke", "--out", str(out)]) == 0  # finished runs are not retrained
    assert {p: p.stat().st_mtime_ns for p in out.rglob("model.zip")} == stamps
