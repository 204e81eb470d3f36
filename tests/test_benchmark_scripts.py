"""The diagnostics under benchmarks/scripts run on eval records and compute what they print."""

import json
import subprocess
import sys
from pathlib import Path

from adaptgrasp.sim.physics import NOMINAL, PARAM_NAMES

SCRIPTS = Path(__file__).resolve().parents[1] / "benchmarks" / "scripts"


def test_failure_breakdown_rates_by_family_and_physics_quartile(tmp_path):
    records = []
    for i in range(40):  # slips only on prisms, and only in the top mass quartile
        family = "tri_prism" if i % 2 else "box"
        mass = 0.6 + i / 40
        physics = {name: getattr(NOMINAL, name) for name in PARAM_NAMES} | {"mass_scale": mass}
        slip = family == "tri_prism" and i >= 30
        records.append({"object_id": f"{family}/{i}", "physics": physics, "success": not slip,
                        "failure": "slip" if slip else "none"})
    folder = tmp_path / "eval"
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    out = subprocess.run([sys.executable, str(SCRIPTS / "failure_breakdown.py"), str(folder)], check=True,
                         capture_output=True, text=True).stdout
    result = json.loads(out)
    assert result["episodes"] == 40 and result["rate"] == 5 / 40
    assert result["by_family"]["box"]["rate"] == 0.0 and result["by_family"]["tri_prism"]["rate"] == 0.25
    assert result["by_physics_quartile"]["mass_scale"]["rate"] == [0.0, 0.0, 0.0, 0.5]
    bad = subprocess.run([sys.executable, str(SCRIPTS / "failure_breakdown.py"), str(tmp_path)],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "not an `adaptgrasp eval` folder" in bad.stderr
