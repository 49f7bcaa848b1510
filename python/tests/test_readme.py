"""README's "From Python" example runs as written."""

import runpy
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
SVG = (
    '<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="20mm" viewBox="0 0 40 20">'
    '<path d="M2 10 C 10 0, 20 20, 38 10" fill="none" stroke="black"/></svg>'
)


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    text = README.read_text()
    section = text[text.index("## From Python"):]
    code = section.split("```python", 1)[1].split("```", 1)[0]
    (tmp_path / "drawing.svg").write_text(SVG)
    (tmp_path / "example.py").write_text(code)
    monkeypatch.chdir(tmp_path)
    names = runpy.run_path(str(tmp_path / "example.py"))
    assert names["image"].shape == (400, 400, 3)
    assert names["scores"]["mean_deviation_m"] >= 0.0
    assert names["result"]["deposited"]
