"""simulate, load_target and metrics: the same documents the CLI writes."""

import json
import os
import subprocess
from pathlib import Path

import pytest

import ropetrick

ROOT = Path(__file__).resolve().parents[2]


def cli_binary():
    """The `ropetrick` binary of this checkout (ROPETRICK_BIN overrides); built if missing."""
    if "ROPETRICK_BIN" in os.environ:
        return os.environ["ROPETRICK_BIN"]
    subprocess.run(["cargo", "build", "--quiet", "-p", "ropetrick"], cwd=ROOT, check=True)
    meta = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    )
    return str(Path(json.loads(meta.stdout)["target_directory"]) / "debug" / "ropetrick")


CONFIG = {
    "nozzle": {"height_m": 0.03},
    "motion": {"constant_velocity": [0.01, 0.0, 0.0, 0.0, 0.0]},
    "duration_s": 0.6,
}


def without_timing(result):
    stats = dict(result["stats"])
    for key in ("wall_time_s", "real_time_factor"):
        stats.pop(key)
    return {**result, "stats": stats}


def test_simulate_equals_the_cli_result(tmp_path):
    config = tmp_path / "config.json"
    config.write_text(json.dumps(CONFIG))
    out = tmp_path / "result.json"
    subprocess.run(
        [cli_binary(), "simulate", "--config", str(config), "--out", str(out)],
        check=True, capture_output=True,
    )
    from_cli = json.loads(out.read_text())
    from_python = ropetrick.simulate(CONFIG)
    assert len(from_python["deposited"]) > 0
    assert without_timing(from_python) == without_timing(from_cli)


def test_simulate_refuses_a_bad_config_by_field():
    with pytest.raises(ValueError, match="^nozzle.height_m"):
        ropetrick.simulate({**CONFIG, "nozzle": {"height_m": "high"}})


def test_load_target_reads_svg_and_refuses_a_broken_one():
    svg = b'<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="20mm" viewBox="0 0 40 20"><path d="M2 10 C 10 0, 20 20, 38 10" fill="none" stroke="black"/></svg>'
    target = ropetrick.load_target(svg, "wave.svg")
    assert target["curve"]["points_m"][0] == [0.0, 0.0]
    assert abs(target["width_m"] - 0.036) < 1e-3
    with pytest.raises(ValueError, match="^target"):
        ropetrick.load_target(b"<svg", "broken.svg")


def test_metrics_of_a_known_offset():
    line = [[i * 1e-4, 0.0] for i in range(201)]
    shifted = [[x, y + 1e-3] for x, y in line]
    m = ropetrick.metrics(line, shifted)
    assert abs(m["mean_deviation_m"] - 1e-3) < 1e-9
    assert abs(m["hausdorff_m"] - 1e-3) < 1e-9
    with pytest.raises(ValueError, match="^printed"):
        ropetrick.metrics(line, [[0.0, 0.0]])
