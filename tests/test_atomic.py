"""Atomic output: refuse, check the folder, rename at the end, clean up on any error."""

import os
import stat
import sys

import pytest

from tinbuild.errors import OutputError
from tinbuild.io.atomic import STALE_SIDECARS, atomic_output

SHP_SIDECARS = (".shx", ".dbf", ".prj", ".cpg")


def _listing(folder):
    return sorted(os.listdir(folder))


def test_success_renames_into_place_and_leaves_no_temp(tmp_path):
    out = tmp_path / "tin.gpkg"
    with atomic_output(out) as target:
        assert target.tmp.parent == tmp_path  # same folder: the rename is atomic
        assert target.tmp.suffix == ".gpkg"  # GDAL can still pick the driver from it
        assert not out.exists()
        target.tmp.write_bytes(b"new")
        assert not out.exists()  # nothing visible before the end
    assert out.read_bytes() == b"new"
    assert _listing(tmp_path) == ["tin.gpkg"]


def test_existing_output_is_refused(tmp_path):
    out = tmp_path / "tin.shp"
    out.write_bytes(b"old")
    with pytest.raises(OutputError, match=r"tin\.shp exists; use --overwrite to replace it"):
        with atomic_output(out, sidecars=SHP_SIDECARS):
            pytest.fail("the body must not run")
    assert out.read_bytes() == b"old"


def test_existing_sidecar_is_refused(tmp_path):
    (tmp_path / "tin.dbf").write_bytes(b"someone's table")
    with pytest.raises(OutputError, match=r"tin\.dbf exists"):
        with atomic_output(tmp_path / "tin.shp", sidecars=SHP_SIDECARS):
            pass
    assert (tmp_path / "tin.dbf").read_bytes() == b"someone's table"


def test_missing_folder(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        with atomic_output(tmp_path / "nowhere" / "tin.shp"):
            pass


def test_output_is_a_folder(tmp_path):
    (tmp_path / "tin.gpkg").mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        with atomic_output(tmp_path / "tin.gpkg", overwrite=True):
            pass


@pytest.mark.skipif(sys.platform == "win32" or os.geteuid() == 0, reason="root ignores modes")
def test_unwritable_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(OutputError, match="not writable"):
            with atomic_output(folder / "tin.shp"):
                pass
    finally:
        folder.chmod(stat.S_IRWXU)


def test_unwritable_folder_by_access(tmp_path, monkeypatch):
    # Root ignores file modes, so the access check itself is exercised with a patched os.access.
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    with pytest.raises(OutputError, match="not writable"):
        with atomic_output(tmp_path / "tin.shp"):
            pass
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("exc_type", [RuntimeError, KeyboardInterrupt])
def test_exception_midway_removes_temps_and_keeps_old_output(tmp_path, exc_type):
    out = tmp_path / "tin.shp"
    old = {ext: os.urandom(64) for ext in (".shp", ".shx", ".dbf", ".prj")}
    for ext, data in old.items():
        (tmp_path / f"tin{ext}").write_bytes(data)
    before = _listing(tmp_path)
    with pytest.raises(exc_type):
        with atomic_output(out, overwrite=True, sidecars=SHP_SIDECARS) as target:
            target.tmp.write_bytes(b"half a shapefile")
            target.sidecar(".dbf").write_bytes(b"half a table")
            # a file the writer's library made on its own (e.g. a journal)
            target.tmp.with_name(target.tmp.name + "-journal").write_bytes(b"j")
            raise exc_type("injected")
    assert _listing(tmp_path) == before
    for ext, data in old.items():
        assert (tmp_path / f"tin{ext}").read_bytes() == data


def test_oserror_in_writer_becomes_output_error(tmp_path):
    out = tmp_path / "tin.gpkg"
    with pytest.raises(OutputError, match="No space left"):
        with atomic_output(out) as target:
            target.tmp.write_bytes(b"x")
            raise OSError(28, "No space left on device")
    assert _listing(tmp_path) == []


def test_writer_that_produces_nothing_is_an_error(tmp_path):
    with pytest.raises(OutputError, match="produced no"):
        with atomic_output(tmp_path / "tin.gpkg"):
            pass
    assert _listing(tmp_path) == []


def test_overwrite_replaces_dataset_and_removes_stale_sidecars(tmp_path):
    out = tmp_path / "tin.shp"
    for ext in (".shp", ".shx", ".dbf", ".prj", ".cpg", ".qix"):
        (tmp_path / f"tin{ext}").write_bytes(b"old" + ext.encode())
    (tmp_path / "other.shp").write_bytes(b"unrelated")
    with atomic_output(
        out, overwrite=True, sidecars=SHP_SIDECARS, stale_sidecars=STALE_SIDECARS
    ) as target:
        for ext in (".shx", ".dbf", ".cpg"):  # the new dataset has no CRS: no .prj
            target.sidecar(ext).write_bytes(b"new" + ext.encode())
        target.tmp.write_bytes(b"new.shp")
        # the old dataset is still complete while the new one is being written
        assert (tmp_path / "tin.prj").read_bytes() == b"old.prj"
        assert (tmp_path / "tin.qix").exists()
    assert _listing(tmp_path) == ["other.shp", "tin.cpg", "tin.dbf", "tin.shp", "tin.shx"]
    for ext in (".shp", ".shx", ".dbf", ".cpg"):
        assert (tmp_path / f"tin{ext}").read_bytes() == b"new" + ext.encode()
    assert (tmp_path / "other.shp").read_bytes() == b"unrelated"


def test_failed_overwrite_keeps_stale_sidecars(tmp_path):
    for ext in (".shp", ".prj", ".qix"):
        (tmp_path / f"tin{ext}").write_bytes(b"old")
    with pytest.raises(ValueError):
        with atomic_output(
            tmp_path / "tin.shp",
            overwrite=True,
            sidecars=SHP_SIDECARS,
            stale_sidecars=STALE_SIDECARS,
        ) as target:
            target.tmp.write_bytes(b"new")
            raise ValueError("boom")
    assert _listing(tmp_path) == ["tin.prj", "tin.qix", "tin.shp"]
    assert (tmp_path / "tin.shp").read_bytes() == b"old"
