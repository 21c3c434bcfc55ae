# docs/python.md's examples, run as written from the repository's root (their figure goes to a
# temporary folder: the working folder is one whose graphs/ is the repository's).
import os
import re

import blockflow
from conftest import ROOT


def blocks_of(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_examples_run(tmp_path, monkeypatch, capsys):
    code = blocks_of((ROOT / "docs" / "python.md").read_text())
    assert len(code) == 2
    (tmp_path / "graphs").symlink_to(ROOT / "graphs")
    monkeypatch.chdir(tmp_path)
    for c in code:
        exec(compile(c, "docs/python.md", "exec"), {})
    out = capsys.readouterr().out
    assert "<blockflow.Run completed" in out
    assert re.search(r"diff\.stage2\[1\] +rmse \d\.\d{3}e-\d\d", out)
    assert re.search(r"R =   6: rmse of v' \d\.\d{3}e[-+]\d\d \[", out)
    png = tmp_path / "fig5_dv.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_documented_calls_exist():
    text = (ROOT / "docs" / "python.md").read_text()
    for name in re.findall(r"`blockflow\.(\w+)\(", text):
        assert callable(getattr(blockflow, name)), name
