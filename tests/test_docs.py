"""The docs a newcomer reads first: README short and free of run history, docs/ablation.md opening on the
study's summary, generated from the committed metrics (so it cannot go stale)."""

from __future__ import annotations

import json
import re

from conftest import ROOT
from pepperlift.reporting.ablation import SUMMARY_END, SUMMARY_START, summary

README = (ROOT / "README.md").read_text()


def test_readme_is_short():
    assert len(README.splitlines()) <= 120


def test_readme_has_no_commit_hashes_or_dates():
    """Run histories, commit hashes and VM dates belong in docs/history.md."""
    assert re.findall(r"\b[0-9a-f]{7,40}\b", README) == []
    assert re.findall(r"\b20\d\d-\d\d(?:-\d\d)?\b", README) == []


def test_readme_links_point_at_files_that_exist():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_the_ablation_guide_opens_on_the_generated_summary():
    text = (ROOT / "docs" / "ablation.md").read_text()
    assert SUMMARY_START in "\n".join(text.splitlines()[:15]), "the summary must be on the first screen"
    block = text[text.index(SUMMARY_START):text.index(SUMMARY_END) + len(SUMMARY_END)]
    expected = summary(json.loads((ROOT / "metrics" / "ablation.json").read_text()))
    assert block == expected, "docs/ablation.md's summary differs from metrics/ablation.json; paste:\n" + expected
