"""`foamt1 demo`: the link page to everything generated (the Table I step itself is tested in
test_table1_cli.py and measured in benchmarks/bench_pipeline.py)."""

from __future__ import annotations

import argparse

import pytest

from pipeline.commands import demo
from pipeline.errors import InputError


def _page(path, text="x"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_collect_pages_finds_every_page(tmp_path):
    _page(tmp_path / "table1" / "index.html")
    _page(tmp_path / "table1" / "SDS" / "report.html")
    _page(tmp_path / "table1" / "BLG" / "report.html")
    _page(tmp_path / "identifiability" / "index.html")
    _page(tmp_path / "figures" / "index.md")           # only Markdown: still linked
    _page(tmp_path / "empty" / "notes.txt")             # no page: not linked
    _page(tmp_path / ".table1.tmp-123" / "index.html")  # an atomic-write leftover: skipped
    _page(tmp_path / "index.html")                      # the link page itself: not listed
    pages = demo.collect_pages(tmp_path)
    links = [p for p, _ in pages]
    assert links == ["figures/index.md", "identifiability/index.html", "table1/index.html",
                     "table1/BLG/report.html", "table1/SDS/report.html"]
    titles = dict(pages)
    assert titles["table1/index.html"].startswith("Table I replication")
    assert titles["table1/SDS/report.html"].endswith(": SDS")


def test_demo_writes_link_page_after_table1(tmp_path, monkeypatch):
    calls = []

    def fake_table1_run(ns):
        calls.append(ns)
        _page(tmp_path / "out" / "table1" / "index.html")
        _page(tmp_path / "out" / "table1" / "SDS" / "report.html")
        return 0

    monkeypatch.setattr("pipeline.commands.table1.run", fake_table1_run)
    _page(tmp_path / "out" / "identifiability" / "index.html")
    (tmp_path / "out" / ".foamt1-output").write_text("")  # (a previous demo's folder)
    ns = argparse.Namespace(outdir=str(tmp_path / "out"), data=None, cache_dir="none",
                            no_conf=False)
    assert demo.run(ns) == 0
    assert len(calls) == 1
    assert calls[0].outdir == str(tmp_path / "out" / "table1")
    assert calls[0].input_kind == "video" and calls[0].solutions == "SDS,BLG"
    # every other option at table1's own default: the closure test runs in the demo
    from pipeline.commands.table1 import CLOSURE_DEFAULT

    assert calls[0].closure == CLOSURE_DEFAULT
    assert calls[0].method == "joint" and calls[0].region_n == 7
    md = (tmp_path / "out" / "index.md").read_text()
    assert "SYNTHETIC" in md
    assert "(table1/index.html)" in md and "(identifiability/index.html)" in md
    assert "(table1/SDS/report.html)" in md
    # a folder of the user's is not written into
    user = tmp_path / "mine"
    user.mkdir()
    (user / "index.md").write_text("my notes")
    with pytest.raises(InputError, match="not written by foamt1"):
        demo.run(argparse.Namespace(outdir=str(user), data=None, cache_dir="none",
                                    no_conf=False))
    assert (user / "index.md").read_text() == "my notes"
    assert "total:" in md
    html = (tmp_path / "out" / "index.html").read_text()
    assert '<a href="table1/SDS/report.html">' in html
    assert html.count("<a href=") == 3


def test_demo_failure_in_table1_leaves_previous_index(tmp_path, monkeypatch):
    from pipeline.errors import InputError

    _page(tmp_path / "out" / "index.md", "previous")

    def boom(ns):
        raise InputError("example data not found", "data/", "run make_examples.py")

    monkeypatch.setattr("pipeline.commands.table1.run", boom)
    ns = argparse.Namespace(outdir=str(tmp_path / "out"), data=None, cache_dir="none",
                            no_conf=False)
    with pytest.raises(InputError):
        demo.run(ns)
    assert (tmp_path / "out" / "index.md").read_text() == "previous"
