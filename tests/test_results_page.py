"""docs/results.md is made by benchmarks/make_page.py from benchmarks/results/*.json (issue 26):
the committed page is what the committed results make, and the tables say what the records
say (every record a row, its ratio to the reference tool of its case)."""

import importlib.util
import json
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")


def _load(name):
    sys.path.insert(0, BENCH)
    try:
        spec = importlib.util.spec_from_file_location(name, os.path.join(BENCH, f"{name}.py"))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    finally:
        sys.path.remove(BENCH)


make_page = _load("make_page")
results = _load("_results")


def test_the_committed_page_is_what_the_committed_results_make():
    assert make_page.main(["--check"]) == 0, "run python benchmarks/make_page.py"


@pytest.fixture
def two_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["benchmarks/bench_x.py", "--json"])
    rec = results.Recorder("dem")
    rec.add("command", "1M pts", "tinbuild", 3.3, ref="gdal_grid", read_s=0.512345678)
    rec.add("command", "1M pts", "gdal_grid", 16.5, ref="gdal_grid")
    rec.add("command", "4M pts", "tinbuild", 9.0, ref="gdal_grid")  # its reference failed
    rec.save(str(tmp_path / "dem.json"))
    rec = results.Recorder("newbench")
    rec.add("g", "c", "tinbuild", 2.0, ref="peer", memory_mb=120.04)
    rec.add("g", "c", "peer", 1.0, ref="peer", memory_mb=60.0)
    rec.save(str(tmp_path / "newbench.json"), note="a note")
    return make_page.load(str(tmp_path))


def test_every_record_is_a_row_with_its_ratio(two_runs):
    text, plots = make_page.render(two_runs)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "---" not in line]
    assert "| 1M pts | **tinbuild** | 3.300 | 0.20× | 0.512 |" in rows
    assert "| 1M pts | gdal_grid | 16.5 | 1.00× | – |" in rows
    assert "| 4M pts | **tinbuild** | 9.000 | – | – |" in rows  # no reference: no ratio
    assert "| c | **tinbuild** | 2.000 | 2.00× | 120.0 |" in rows
    # the known benchmark first, the unknown one after it under its own name, with its note
    assert (
        text.index("## DEMs against gdal_grid") < text.index("## newbench") < text.index("a note")
    )
    assert [name for name, _, _ in plots] == ["dem_command.png", "newbench_g.png"]
    assert (
        "![DEMs against gdal_grid and scipy, command: ratios](img/results/dem_command.png)" in text
    )


def test_the_plots_are_drawn(two_runs, tmp_path):
    _, plots = make_page.render(two_runs)
    for name, rows, title in plots:
        make_page.plot(rows, str(tmp_path / name), title)
        assert (tmp_path / name).stat().st_size > 1000


def test_a_record_keeps_the_machine_and_the_command(two_runs, tmp_path):
    data = json.loads((tmp_path / "dem.json").read_text())
    assert data["machine"]["cores"] == os.cpu_count()
    assert data["command"] == "python benchmarks/bench_x.py --json"
    assert data["records"][0]["read_s"] == 0.5123  # extras kept to 4 significant digits
