"""Conventions of the ecosystem (issue 13): resumable reruns, progress without a terminal."""

import os
import re

from tinbuild import Job, run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def test_skip_existing_does_nothing_when_every_output_is_there(tmp_path, cli):
    outs = ["-o", tmp_path / "t.gpkg", "-o", tmp_path / "d.tif", "--res", "50"]
    cli.run(MEUSE, *outs, "--also", "slope", "--skip-existing")
    stamps = {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path)}
    r = cli.run(MEUSE, *outs, "--also", "slope", "--skip-existing", "-v")
    assert "every output exists (--skip-existing): nothing to do" in r.output
    assert {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path)} == stamps
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg", tmp_path / "d.tif"], res=50,
                     also="slope", skip_existing=True))  # fmt: skip
    assert result.skipped and result.written == [] and result.tin is None


def test_skip_existing_with_only_some_outputs_names_them(tmp_path, cli):
    outs = ["-o", tmp_path / "t.gpkg", "-o", tmp_path / "d.tif", "--res", "50", "--also", "slope"]
    cli.run(MEUSE, *outs)
    os.unlink(tmp_path / "d_slope.tif")  # a crash after some outputs of an older version
    before = sorted(os.listdir(tmp_path))
    r = cli.run(MEUSE, *outs, "--skip-existing", code=1)
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("Error: ") and "d_slope.tif not" in last and "--overwrite" in last
    assert sorted(os.listdir(tmp_path)) == before
    r = cli.run(MEUSE, *outs, "--skip-existing", "--overwrite", code=2)
    assert "--skip-existing and --overwrite exclude each other" in r.output


def test_progress_prints_gdal_style_without_a_terminal(tmp_path, cli):
    r = cli.run(MEUSE, "-o", tmp_path / "d.tif", "-o", tmp_path / "t.gpkg", "--res", "5",
                "--progress", stdout="")  # fmt: skip
    lines = [line for line in r.output.splitlines() if "done." in line]
    dots = "0...10...20...30...40...50...60...70...80...90...100 - done."
    assert lines == [
        f"writing {tmp_path / 'd.tif'}: {dots}",
        f"writing {tmp_path / 't.gpkg'}: {dots}",
    ]
    quiet = cli.run(MEUSE, "-o", tmp_path / "q.tif", "--res", "5", "--progress", "-q")
    assert not re.search(r"\d\.\.\.", quiet.output)
