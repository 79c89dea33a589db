"""What the package metadata tells a user (issue 13, item 18: the torch pin)."""

from __future__ import annotations

import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_the_torch_pin_is_explained_for_users():
    text = (ROOT / "pyproject.toml").read_text()
    rl = tomllib.loads(text)["project"]["optional-dependencies"]["rl"]
    (torch,) = [r for r in rl if r.startswith("torch")]
    comment = text[text.index("[project.optional-dependencies]"):text.index("rl = [")]
    assert "disk" not in comment and "reproduc" in comment and "download.pytorch.org/whl/cpu" in comment
    readme = (ROOT / "README.md").read_text()
    assert f"pip install {torch} --index-url https://download.pytorch.org/whl/cpu" in readme
