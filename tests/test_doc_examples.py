"""Every shell and Python example of the README and of the documentation site runs (see
tests/doc_examples.py for the conventions), so that a changed option breaks a test, not a
reader; and every option of the command has an example."""

from __future__ import annotations

import click
import pytest

from doc_examples import RUN, SHOWN, blocks, commands, pages

RUNNABLE = [p for p in pages() if any(b.lang in RUN and not b.skip for b in blocks(p))]


def test_every_block_says_its_language():
    """A fence without a language (or with one the runner does not know) would be an example no
    test runs."""
    bad = [
        f"{b.page}:{b.line} ({b.lang or 'no language'})"
        for p in pages()
        for b in blocks(p)
        if b.lang not in RUN | SHOWN
    ]
    assert bad == []


def test_examples_not_run_here_are_few_and_say_why():
    skipped = [(b.page, b.line, b.skip) for p in pages() for b in blocks(p) if b.skip]
    assert all(why.strip() for _, _, why in skipped)
    # the quick start installs (CI runs it), QGIS's own Python (test_qgis_provider runs it)
    assert len(skipped) <= 8, skipped


@pytest.mark.parametrize("page", RUNNABLE)
def test_page_examples_run(page, doc_runs):
    """Every example of the page, in order, in a folder of its own."""
    run = doc_runs(page)
    assert run.folder.exists()


def test_every_option_has_an_example():
    """The guide shows every option of the command in at least one example command."""
    from tinbuild.cli.main import cli

    words = set()
    for p in pages():
        for b in blocks(p):
            if b.lang == "sh" and not b.skip:
                for command, _ in commands(b.code):
                    if "tinbuild " in command:
                        words.update(command.split())
    missing = [
        param.opts[-1]
        for param in cli.params
        if isinstance(param, click.Option)
        and param.name != "help"
        and not any(o in words for o in param.opts)
    ]
    assert missing == [], f"options without an example in the docs: {missing}"


# --- what the Python examples print, checked against what the pages say ----------------------


def _printed(doc_runs, page: str) -> list[list[str]]:
    return [out.splitlines() for _, out in doc_runs(page).printed]


def test_python_guide_prints_what_it_says(doc_runs):
    import os

    runs = _printed(doc_runs, "docs/guide/python.md")
    folder = doc_runs("docs/guide/python.md").folder
    first, second, third = runs[0], runs[1], runs[2]
    assert first[0] == "['meuse.tif', 'meuse.gpkg']"
    built, kept = (int(v) for v in first[1].split())
    assert built == 296 and 0 < kept < built  # concavity auto peels some
    assert first[2].endswith("(50.0, 50.0)")
    assert int(first[3]) == kept
    assert second == ["dem_slope.tif"]
    assert os.path.exists(folder / "dem_hillshade.tif")
    assert third == ["100"]
    assert (folder / "five.gpkg").exists() and (folder / "five.tif").exists()
    # the raster and the simplified TINs
    points_in, kept, within = runs[3][0].split()
    assert int(points_in) == 1088 and 3 < int(kept) < 1088 // 2 and within == "True"
    assert 0 < float(runs[3][1]) < 0.25
    n, worst, triangles = runs[3][2].split()
    assert int(n) == 100 and float(worst) > 0.25 and int(triangles) > 100
    assert (folder / "gully_simplified.gpkg").exists()


def test_dask_guide_python_example_prints_the_batch_line(doc_runs):
    import rasterio

    (printed,) = _printed(doc_runs, "docs/guide/dask.md")
    assert printed[0].startswith("tiles: 14 of 15 written, 1 empty (nothing written), 0 failed")
    folder = doc_runs("docs/guide/dask.md").folder
    with rasterio.open(folder / "dem.vrt") as f:
        assert f.driver == "VRT" and len(f.files) == 1 + 14
    assert len(list(folder.glob("dem_*.tif"))) == 14


def test_readme_python_example_prints_its_dem(doc_runs):
    (printed,) = _printed(doc_runs, "README.md")
    assert printed[0].startswith("['meuse_py.tif'] ")


def test_site_builds_strict(tmp_path):
    """``mkdocs build --strict``: every page in the nav, no broken link or anchor, the CLI and
    API references generated (CI builds it too, in .ci/run)."""
    import os
    import subprocess
    import sys

    from doc_examples import REPO

    mkdocs = os.path.join(os.path.dirname(sys.executable), "mkdocs")
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    done = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(site)], cwd=REPO,
                          capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    cli_page = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    from tinbuild.cli.main import cli

    for param in cli.params:
        if isinstance(param, click.Option):
            assert param.opts[-1] in cli_page, param.opts[-1]
    api_page = (site / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    import tinbuild
    from tinbuild import outputs

    # every public function and class, under the module that defines it, and every writer class
    wanted = [f"{module}.{name}" for name, module in tinbuild._LAZY.items()]
    classes, todo = [], [outputs.Output]
    while todo:
        c = todo.pop()
        classes.append(c)
        todo.extend(c.__subclasses__())
    wanted += [f"{c.__module__}.{c.__name__}" for c in classes if not c.__name__.startswith("_")]
    missing = [name for name in wanted if f'id="{name}"' not in api_page]
    assert missing == []
