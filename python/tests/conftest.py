"""Shared set-ups: short targets so each environment builds and runs in well under a second."""

import pytest

# The absolute task on a 3 cm line, 5 cm up: the paper's action and observation.
LINE_ABSOLUTE = {
    "target": {"preset": "line", "length_m": 0.03},
    "nozzle": {"height_m": 0.05},
    "training": {"action": "absolute"},
}
# The residual task on a short sine, on the follow-tangent base (no refine phase).
SINE_RESIDUAL = {
    "target": {"preset": "sine", "length_m": 0.03},
    "nozzle": {"height_m": 0.05},
    "training": {"action": "residual", "base": "follow-tangent"},
}


@pytest.fixture
def line_spec():
    return dict(LINE_ABSOLUTE)


@pytest.fixture
def sine_spec():
    return dict(SINE_RESIDUAL)
