"""Packaging: the wheel ships the experiment and layout files, and CITATION.cff cites the paper.

The install check (a scratch venv, then ``drrql experiment quick`` from another folder) is too
slow for the suite; it is described in the README's Development section."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from drrql.experiment_file import shipped_experiments
from drrql.layouts import layout_names

ROOT = Path(__file__).resolve().parents[1]


def test_citation_cites_the_paper_and_the_software():
    text = (ROOT / "CITATION.cff").read_text(encoding="utf-8")
    assert text.startswith("cff-version: 1.2.0")
    assert "type: software" in text and "preferred-citation:" in text
    assert "doi: 10.1371/journal.pone.0127129" in text and 'journal: "PLoS ONE"' in text
    for name in ("Fernandez-Gauna", "Etxeberria-Agiriano", "Graña"):
        assert f"family-names: {name}" in text


@pytest.mark.slow  # builds the wheel (about 10 s, and setuptools from the index)
def test_the_wheel_ships_the_experiments_and_layouts(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(tmp_path)],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("drrql-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in shipped_experiments():
        assert f"drrql/experiments/{name}.toml" in names
    for name in layout_names():
        assert f"drrql/experiments/layouts/{name}.toml" in names
    assert "drrql/py.typed" in names and "drrql/cli/export_cmd.py" in names
    metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(wheel).read(metadata).decode()
    assert "Requires-Dist: pandas" in text
    assert "Provides-Extra: parquet" in text and "Provides-Extra: tensorboard" in text
