"""Atomic output: refuse, check the folder, rename at the end, clean up on any error."""

import errno
import os
import re
import signal
import stat
import subprocess
import sys
import threading
import time

import pytest

from tinbuild.errors import OutputError
from tinbuild.io.write import atomic
from tinbuild.io.write.atomic import (
    STALE_SIDECARS,
    atomic_output,
    check_replaceable,
    commit_group,
    deferred_signals,
    remove_stale_temporaries,
)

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
    with pytest.raises(OutputError, match=r"cannot write .*tin\.gpkg: Input/output error"):
        with atomic_output(out) as target:
            target.tmp.write_bytes(b"x")
            raise OSError(5, "Input/output error")
    assert _listing(tmp_path) == []


def test_enospc_in_writer_is_the_no_space_line(tmp_path):
    out = tmp_path / "tin.gpkg"
    with pytest.raises(OutputError) as info:
        with atomic_output(out) as target:
            target.tmp.write_bytes(b"x")
            raise OSError(28, "No space left on device")
    assert str(info.value) == f"no space left on device writing {out}"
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


# --------------------------------------------------------------------------------------------
# no clobbering at the moment of the rename


def _race_in_threads(out, n=2, overwrite=False):
    """n threads write ``out``; all pass the check before any renames. Returns the results."""
    barrier = threading.Barrier(n)
    results = [None] * n

    def run(i):
        try:
            with atomic_output(out, overwrite=overwrite) as target:
                target.tmp.write_bytes(f"writer {i}".encode())
                barrier.wait(timeout=30)  # everyone is past the existence check
            results[i] = "ok"
        except OutputError as exc:
            results[i] = str(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    return results


@pytest.mark.parametrize("rename", ["renameat2", "link"])
def test_two_runs_writing_the_same_output_do_not_clobber(tmp_path, monkeypatch, rename):
    if rename == "link":  # the fallback of kernels / libcs without renameat2
        monkeypatch.setattr(atomic, "_renameat2", lambda: None)
    elif atomic._renameat2() is None:
        pytest.skip("no renameat2 here")
    out = tmp_path / "tin.gpkg"
    results = _race_in_threads(out, n=4)
    assert results.count("ok") == 1, results
    winner = results.index("ok")
    for i, r in enumerate(results):
        if i != winner:
            assert r == f"{out} exists; use --overwrite to replace it"
    assert out.read_bytes() == f"writer {winner}".encode()
    assert _listing(tmp_path) == ["tin.gpkg"]


def test_racing_runs_with_overwrite_all_succeed_and_leave_one_whole_file(tmp_path):
    out = tmp_path / "tin.gpkg"
    out.write_bytes(b"old")
    results = _race_in_threads(out, n=3, overwrite=True)
    assert results == ["ok"] * 3
    assert out.read_bytes() in {f"writer {i}".encode() for i in range(3)}
    assert _listing(tmp_path) == ["tin.gpkg"]


_RACER = """
import os, sys, time
from tinbuild.io.write.atomic import atomic_output
from tinbuild.errors import OutputError
out, me, folder = sys.argv[1], sys.argv[2], sys.argv[3]
try:
    with atomic_output(out) as target:
        target.tmp.write_bytes(b"process " + me.encode())
        open(os.path.join(folder, "ready-" + me), "w").close()
        deadline = time.time() + 30
        while len([n for n in os.listdir(folder) if n.startswith("ready-")]) < 2:
            assert time.time() < deadline
            time.sleep(0.001)
    print("ok")
except OutputError as exc:
    print(exc)
"""


def test_two_processes_writing_the_same_output_do_not_clobber(tmp_path):
    """Two real processes, both past the existence check before either renames."""
    folder = tmp_path / "sync"
    folder.mkdir()
    out = tmp_path / "dem.tif"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _RACER, str(out), str(i), str(folder)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outputs = [p.communicate(timeout=60) for p in procs]
    assert all(p.returncode == 0 for p in procs), outputs
    lines = [o.strip() for o, _ in outputs]
    assert sorted(lines) == sorted(["ok", f"{out} exists; use --overwrite to replace it"]), lines
    winner = lines.index("ok")
    assert out.read_bytes() == f"process {winner}".encode()
    assert _listing(tmp_path) == ["dem.tif", "sync"]


def test_output_appearing_while_writing_is_refused_at_rename(tmp_path):
    out = tmp_path / "tin.shp"
    with pytest.raises(OutputError, match=r"tin\.dbf exists; use --overwrite to replace it"):
        with atomic_output(out, sidecars=SHP_SIDECARS) as target:
            for ext in (".shx", ".dbf"):
                target.sidecar(ext).write_bytes(b"new")
            target.tmp.write_bytes(b"new")
            (tmp_path / "tin.dbf").write_bytes(b"someone else's")
    # nothing of ours was renamed in (the .shx neither): all or none
    assert _listing(tmp_path) == ["tin.dbf"]
    assert (tmp_path / "tin.dbf").read_bytes() == b"someone else's"


# --------------------------------------------------------------------------------------------
# only regular files are replaced


def _fifo(path):
    os.mkfifo(path)
    return path


def _socket(path):
    import socket

    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    s.close()
    return path


def _char_device(path):
    if os.geteuid() != 0:
        pytest.skip("making a device node needs root")
    try:  # the same device as /dev/null (1, 3), but our own node under tmp_path
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("device nodes cannot be made here (no CAP_MKNOD)")
    return path


SPECIAL = {
    "FIFO (named pipe)": (_fifo, stat.S_ISFIFO),
    "socket": (_socket, stat.S_ISSOCK),
    "character device": (_char_device, stat.S_ISCHR),
}


@pytest.mark.parametrize("kind", list(SPECIAL))
@pytest.mark.parametrize("overwrite", [False, True])
def test_device_fifo_or_socket_output_is_never_replaced(tmp_path, kind, overwrite):
    make, is_kind = SPECIAL[kind]
    node = make(tmp_path / "out.gpkg")
    with pytest.raises(OutputError) as info:
        with atomic_output(node, overwrite=overwrite) as target:
            target.tmp.write_bytes(b"would replace the node")
    assert str(info.value) == (
        f"cannot write {node}: it is a {kind}, not a regular file (tinbuild replaces only "
        "regular files, --overwrite or not)"
    )
    assert is_kind(os.lstat(node).st_mode)
    assert _listing(tmp_path) == ["out.gpkg"]


@pytest.mark.parametrize("kind", list(SPECIAL))
def test_symlink_to_a_device_is_refused_too(tmp_path, kind):
    make, is_kind = SPECIAL[kind]
    node = make(tmp_path / "node")
    (tmp_path / "out.tif").symlink_to(node)
    with pytest.raises(OutputError, match=f"it is a {re.escape(kind)}"):
        check_replaceable(tmp_path / "out.tif")
    with pytest.raises(OutputError, match="not a regular file"):
        with atomic_output(tmp_path / "out.tif", overwrite=True) as target:
            target.tmp.write_bytes(b"x")
    assert is_kind(os.lstat(node).st_mode) and os.path.islink(tmp_path / "out.tif")


def test_sidecar_that_is_a_fifo_is_refused(tmp_path):
    _fifo(tmp_path / "tin.dbf")
    with pytest.raises(OutputError, match=r"tin\.dbf: it is a FIFO"):
        with atomic_output(tmp_path / "tin.shp", overwrite=True, sidecars=SHP_SIDECARS):
            pass
    assert stat.S_ISFIFO(os.lstat(tmp_path / "tin.dbf").st_mode)


def test_fifo_appearing_while_writing_is_refused_at_rename(tmp_path):
    out = tmp_path / "tin.gpkg"
    with pytest.raises(OutputError, match="it is a FIFO"):
        with atomic_output(out, overwrite=True) as target:
            target.tmp.write_bytes(b"new")
            _fifo(out)
    assert stat.S_ISFIFO(os.lstat(out).st_mode)
    assert _listing(tmp_path) == ["tin.gpkg"]


def test_regular_file_and_symlink_to_one_are_replaceable(tmp_path):
    (tmp_path / "real.tif").write_bytes(b"old")
    (tmp_path / "link.tif").symlink_to(tmp_path / "real.tif")
    (tmp_path / "dangling.tif").symlink_to(tmp_path / "nowhere.tif")
    for name in ("real.tif", "link.tif", "dangling.tif", "absent.tif"):
        check_replaceable(tmp_path / name)
    with atomic_output(tmp_path / "link.tif", overwrite=True) as target:
        target.tmp.write_bytes(b"new")
    # the link itself is replaced by the new file; what it pointed to is untouched
    assert not os.path.islink(tmp_path / "link.tif")
    assert (tmp_path / "link.tif").read_bytes() == b"new"
    assert (tmp_path / "real.tif").read_bytes() == b"old"


# --------------------------------------------------------------------------------------------
# commit groups: the outputs of one run, all or none


def _write(path, data, **kw):
    with atomic_output(path, **kw) as target:
        target.tmp.write_bytes(data)


def _write_shp(folder, stem, tag, **kw):
    with atomic_output(folder / f"{stem}.shp", sidecars=SHP_SIDECARS, **kw) as target:
        for ext in (".shx", ".dbf"):
            target.sidecar(ext).write_bytes(tag + ext.encode())
        target.tmp.write_bytes(tag + b".shp")


def test_commit_group_renames_everything_at_its_end(tmp_path):
    with commit_group() as group:
        _write(tmp_path / "a.gpkg", b"A")
        _write_shp(tmp_path, "b", b"B")
        # written, not yet visible
        assert not (tmp_path / "a.gpkg").exists() and not (tmp_path / "b.shp").exists()
        assert group.pending == [tmp_path / "a.gpkg", tmp_path / "b.shp"]
    assert group.committed == [tmp_path / "a.gpkg", tmp_path / "b.shp"]
    assert _listing(tmp_path) == ["a.gpkg", "b.dbf", "b.shp", "b.shx"]
    assert (tmp_path / "b.dbf").read_bytes() == b"B.dbf"


def test_exception_in_commit_group_renames_nothing(tmp_path):
    (tmp_path / "a.gpkg").write_bytes(b"old A")
    with pytest.raises(KeyboardInterrupt):
        with commit_group() as group:
            _write(tmp_path / "a.gpkg", b"A", overwrite=True)
            _write(tmp_path / "b.tif", b"B")
            raise KeyboardInterrupt
    assert group.committed == []
    assert _listing(tmp_path) == ["a.gpkg"]
    assert (tmp_path / "a.gpkg").read_bytes() == b"old A"


def test_failing_writer_in_commit_group_leaves_nothing_of_the_others(tmp_path):
    with pytest.raises(OutputError, match="no space left"):
        with commit_group():
            _write(tmp_path / "a.gpkg", b"A")
            with atomic_output(tmp_path / "b.tif") as target:
                target.tmp.write_bytes(b"half")
                raise OSError(28, "No space left on device")
    assert _listing(tmp_path) == []


def test_clobber_found_at_commit_renames_none_of_the_group(tmp_path):
    with pytest.raises(OutputError, match=r"c\.tif exists; use --overwrite"):
        with commit_group() as group:
            _write(tmp_path / "a.gpkg", b"A")
            _write_shp(tmp_path, "b", b"B")
            _write(tmp_path / "c.tif", b"C")
            (tmp_path / "c.tif").write_bytes(b"another run's")
    assert group.committed == []
    assert _listing(tmp_path) == ["c.tif"]
    assert (tmp_path / "c.tif").read_bytes() == b"another run's"


def test_rename_failing_midway_restores_every_old_file(tmp_path, monkeypatch):
    """The 4th rename of the commit fails (an I/O error): the three done are undone."""
    old = {"a.gpkg": b"old A", "b.shp": b"old B.shp", "b.dbf": b"old B.dbf", "b.prj": b"old"}
    for name, data in old.items():
        (tmp_path / name).write_bytes(data)
    with commit_group() as group:
        _write(tmp_path / "a.gpkg", b"A", overwrite=True)
        _write_shp(tmp_path, "b", b"B", overwrite=True)
        _write(tmp_path / "c.tif", b"C")
        calls = []
        real_replace = os.replace

        def failing_replace(src, dst):
            if os.path.basename(os.fspath(src)).startswith(".b.") and dst == tmp_path / "b.shp":
                calls.append(dst)
                raise OSError(5, "Input/output error")
            return real_replace(src, dst)

        monkeypatch.setattr(os, "replace", failing_replace)
        with pytest.raises(OutputError, match=r"cannot write .*b\.shp: Input/output error"):
            group.commit()
        monkeypatch.setattr(os, "replace", real_replace)
    assert calls and group.committed == []
    assert _listing(tmp_path) == sorted(old)
    for name, data in old.items():
        assert (tmp_path / name).read_bytes() == data


def test_commit_group_is_per_thread(tmp_path):
    seen = {}

    def other():
        _write(tmp_path / "other.tif", b"O")  # not in the main thread's group
        seen["visible"] = (tmp_path / "other.tif").exists()

    with commit_group() as group:
        t = threading.Thread(target=other)
        t.start()
        t.join()
        _write(tmp_path / "mine.tif", b"M")
        assert not (tmp_path / "mine.tif").exists()
    assert seen == {"visible": True}
    assert group.committed == [tmp_path / "mine.tif"]


def test_commit_inside_the_group_then_more_outputs(tmp_path):
    with commit_group() as group:
        _write(tmp_path / "a.tif", b"A")
        assert group.commit() == [tmp_path / "a.tif"]
        assert (tmp_path / "a.tif").exists()
        _write(tmp_path / "b.tif", b"B")
        assert not (tmp_path / "b.tif").exists()
    assert group.committed == [tmp_path / "a.tif", tmp_path / "b.tif"]


def test_sigterm_during_commit_is_held_until_every_output_is_in_place(tmp_path, monkeypatch):
    """A SIGTERM arriving at the first rename: the commit completes, then the signal acts."""
    got = []

    def on_term(signum, frame):
        got.append([n for n in ("a.tif", "b.tif", "c.tif") if (tmp_path / n).exists()])
        raise KeyboardInterrupt

    old_handler = signal.signal(signal.SIGTERM, on_term)
    real_link = os.link
    sent = []

    def link_and_signal(*args, **kwargs):
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler would run here, between two renames
        return real_link(*args, **kwargs)

    monkeypatch.setattr(atomic, "_renameat2", lambda: None)  # renames through os.link
    monkeypatch.setattr(os, "link", link_and_signal)
    try:
        with pytest.raises(KeyboardInterrupt):
            with commit_group() as group:
                for name in ("a.tif", "b.tif", "c.tif"):
                    _write(tmp_path / name, name.encode())
    finally:
        signal.signal(signal.SIGTERM, old_handler)
    assert sent
    assert got == [["a.tif", "b.tif", "c.tif"]]  # the handler ran after the whole commit
    assert len(group.committed) == 3
    assert _listing(tmp_path) == ["a.tif", "b.tif", "c.tif"]


def test_deferred_signals_raise_the_signal_again_at_the_end():
    # Python's own Ctrl-C handler, whatever an earlier test of this process left (the console
    # command keeps its guard's handlers until the process exits); the signal is raised in
    # this thread, so no other thread's signal mask decides who receives it
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with deferred_signals() as received:
                signal.raise_signal(signal.SIGINT)
                t0 = time.monotonic()
                while not received and time.monotonic() - t0 < 2.0:  # Python runs the handler
                    time.sleep(0.001)
                assert received == [signal.SIGINT]  # recorded, no KeyboardInterrupt yet
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)


# --------------------------------------------------------------------------------------------
# temporaries: names and stale ones


def _age(path, seconds):
    t = time.time() - seconds
    os.utime(path, (t, t), follow_symlinks=False)


def test_remove_stale_temporaries_removes_only_ours_and_only_old(tmp_path):
    day = 86400
    ours_old = [
        ".tin.tinbuild-tmp-0123456789ab.gpkg",
        ".tin.tinbuild-tmp-0123456789ab.gpkg-journal",
        ".dem.tinbuild-tmp-aaaaaaaaaaaa.tif.aux.xml",
        ".x.tinbuild-tmp-bbbbbbbbbbbb",
    ]
    ours_fresh = [".run.tinbuild-tmp-cccccccccccc.shp"]
    # one file of a token is fresh: the run may still be at work, all of its files stay
    mixed = [".m.tinbuild-tmp-dddddddddddd.shp", ".m.tinbuild-tmp-dddddddddddd.dbf"]
    others = ["tin.tinbuild-tmp-0123456789ab.gpkg", ".tin.tinbuild-tmp-0123456789.gpkg",
              ".tin.tinbuild-tmp-0123456789abc.gpkg", ".tin.tinbuild-tmp-0123456789ab.gpkg~",
              ".tin.tinbuild-tmp-XYZ456789abc.gpkg", "tin.gpkg", ".tin.gpkg.tmp"]  # fmt: skip
    for name in ours_old + ours_fresh + mixed + others:
        (tmp_path / name).write_bytes(b"x")
    for name in ours_old + others + mixed[:1]:
        _age(tmp_path / name, 2 * day)
    folder = tmp_path / ".d.tinbuild-tmp-eeeeeeeeeeee.gpkg"  # a folder: never ours
    folder.mkdir()
    link = tmp_path / ".l.tinbuild-tmp-ffffffffffff.gpkg"
    link.symlink_to(tmp_path / "tin.gpkg")
    _age(link, 2 * day)
    _age(folder, 2 * day)
    removed = remove_stale_temporaries(tmp_path)
    assert sorted(p.name for p in removed) == sorted(ours_old)
    assert _listing(tmp_path) == sorted(ours_fresh + mixed + others + [folder.name, link.name])
    assert (tmp_path / "tin.gpkg").read_bytes() == b"x"


def test_atomic_output_removes_stale_temporaries_of_its_folder(tmp_path):
    stale = tmp_path / ".old.tinbuild-tmp-0123456789ab.gpkg"
    stale.write_bytes(b"left by a killed run")
    _age(stale, 3 * 86400)
    fresh = tmp_path / ".busy.tinbuild-tmp-123456789abc.gpkg"
    fresh.write_bytes(b"another run at work")
    _write(tmp_path / "new.tif", b"N")
    assert _listing(tmp_path) == [fresh.name, "new.tif"]


def test_temporary_names_carry_the_token_and_only_plain_characters(tmp_path):
    with atomic_output(tmp_path / "a\nb c\té.gpkg") as target:
        assert "\n" not in target.tmp.name and " " not in target.tmp.name
        assert atomic._TMP_NAME.fullmatch(target.tmp.name)
        assert atomic._TMP_NAME.fullmatch(target.tmp.name + "-journal")
        assert atomic._TMP_NAME.fullmatch(target.sidecar(".tif.aux.xml").name)
        target.tmp.write_bytes(b"x")
    assert _listing(tmp_path) == ["a\nb c\té.gpkg"]


def test_long_output_name_gives_a_temporary_name_within_name_max(tmp_path):
    name = "x" * 240 + ".gpkg"
    with atomic_output(tmp_path / name) as target:
        assert len(os.fsencode(target.tmp.name)) < 255
        target.tmp.write_bytes(b"x")
    assert _listing(tmp_path) == [name]


@pytest.mark.parametrize("rename", ["renameat2", "link", "neither"])
def test_the_rename_itself_refuses_an_existing_target(tmp_path, monkeypatch, rename):
    """The no-clobber rename primitive, with each of its ways (no check before it)."""
    if rename != "renameat2":
        monkeypatch.setattr(atomic, "_renameat2", lambda: None)
    elif atomic._renameat2() is None:
        pytest.skip("no renameat2 here")
    if rename == "neither":  # a file system without hard links

        def no_links(*args, **kwargs):
            raise OSError(errno.EPERM, "Operation not permitted")

        monkeypatch.setattr(os, "link", no_links)
    src, dst = tmp_path / "src", tmp_path / "dst"
    src.write_bytes(b"new")
    dst.write_bytes(b"theirs")
    with pytest.raises(FileExistsError):
        atomic._rename_noreplace(src, dst)
    assert src.read_bytes() == b"new" and dst.read_bytes() == b"theirs"
    dst.unlink()
    atomic._rename_noreplace(src, dst)
    assert dst.read_bytes() == b"new" and not src.exists()


def test_commit_refuses_at_the_rename_even_past_its_check(tmp_path, monkeypatch):
    """The target appears after the commit's own check, right before the rename."""
    real_check = atomic._Pending.check

    def check_then_someone_writes(self):
        real_check(self)
        self.target.final.write_bytes(b"another run's")

    monkeypatch.setattr(atomic._Pending, "check", check_then_someone_writes)
    with pytest.raises(OutputError, match=r"tin\.gpkg exists; use --overwrite to replace it"):
        _write(tmp_path / "tin.gpkg", b"mine")
    assert (tmp_path / "tin.gpkg").read_bytes() == b"another run's"
    assert _listing(tmp_path) == ["tin.gpkg"]


def test_overwrite_retries_when_another_run_replaces_the_old_file_during_set_aside(
    tmp_path, monkeypatch
):
    """Racing --overwrite runs: one failed with 'No such file or directory' when another run
    replaced the old file (and removed its own backup of it) between our look and our link --
    Linux refuses to link an inode whose last name just went. The link's failure is injected
    here at that moment, after the other run's replacement really happened."""
    out = tmp_path / "tin.gpkg"
    out.write_bytes(b"old")
    real_link = os.link
    raced = []

    def link(src, dst, *args, **kwargs):
        if not raced and os.fspath(src) == os.fspath(out):
            raced.append(True)
            other = tmp_path / "other.tmp"
            other.write_bytes(b"the other run")
            os.replace(other, out)  # the other run's commit, between our look and our link
            raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), os.fspath(src))
        return real_link(src, dst, *args, **kwargs)

    monkeypatch.setattr(atomic.os, "link", link)
    monkeypatch.setattr(atomic, "_renameat2", lambda: None)  # the link path of the rename too
    with atomic_output(out, overwrite=True) as target:
        target.tmp.write_bytes(b"ours")
    assert raced == [True]
    assert out.read_bytes() == b"ours"
    assert _listing(tmp_path) == ["tin.gpkg"]


# --------------------------------------------------------------------------------------------
# killed runs (issue 25): temporaries named after their process, commits undone from journals


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_of_a_gone_process_go_at_once_those_of_a_live_one_stay(tmp_path):
    host = atomic.host_tag()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        dead = _dead_pid()
        names = {
            "dead": [f".t.tinbuild-tmp-{host}-{dead}-0123456789ab.gpkg",
                     f".t.tinbuild-tmp-{host}-{dead}-0123456789ab.gpkg-journal"],
            "live": [f".t.tinbuild-tmp-{host}-{live.pid}-aaaaaaaaaaaa.gpkg"],
            "mine": [f".t.tinbuild-tmp-{host}-{os.getpid()}-bbbbbbbbbbbb.tif"],
            # another host's: we cannot know, a day after they were written
            "elsewhere": [".t.tinbuild-tmp-otherbox-1-cccccccccccc.shp"],
            "elsewhere_old": [".t.tinbuild-tmp-otherbox-2-dddddddddddd.shp"],
        }  # fmt: skip
        for group in names.values():
            for name in group:
                (tmp_path / name).write_bytes(b"x")
        _age(tmp_path / names["elsewhere_old"][0], 2 * 86400)
        removed = remove_stale_temporaries(tmp_path)
        assert sorted(p.name for p in removed) == sorted(names["dead"] + names["elsewhere_old"])
        assert _listing(tmp_path) == sorted(names["live"] + names["mine"] + names["elsewhere"])
    finally:
        live.kill()
        live.wait()
    assert [p.name for p in remove_stale_temporaries(tmp_path)] == names["live"]


def test_a_pid_taken_by_a_newer_process_does_not_keep_old_temporaries(tmp_path):
    """This process's pid on a file written before it started: another process's file."""
    name = f".t.tinbuild-tmp-{atomic.host_tag()}-{os.getppid()}-0123456789ab.gpkg"
    (tmp_path / name).write_bytes(b"x")
    started = atomic._start_time(os.getppid())
    if started is None:
        pytest.skip("no /proc")
    _age(tmp_path / name, time.time() - started + 60)  # a minute before the parent started
    assert [p.name for p in remove_stale_temporaries(tmp_path)] == [name]


def test_temporary_names_carry_host_and_process(tmp_path):
    with atomic_output(tmp_path / "dem.tif") as target:
        m = atomic._TMP_NAME.fullmatch(target.tmp.name)
        assert (m["host"], m["pid"]) == (atomic.host_tag(), str(os.getpid()))
        target.tmp.write_bytes(b"x")


#: Writes an old dataset with --overwrite (a shapefile set with a stale index, a DEM with its
#: .qml in another folder, a contours file) as one commit group, and SIGKILLs itself at the
#: K-th rename of the commit (or never, K = 0).
_KILLED_COMMIT = r"""
import os, signal, sys
from pathlib import Path
from tinbuild.io.write import atomic
a, b, k, overwrite = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1"
calls = [0]
def killing(real):
    def at_rename(*args, **kwargs):
        calls[0] += 1
        if calls[0] == k:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(*args, **kwargs)
    return at_rename
atomic.os.replace = killing(os.replace)
atomic._rename_noreplace = killing(atomic._rename_noreplace)
atomic.os.link = killing(os.link)
with atomic.commit_group():
    with atomic.atomic_output(a / "tin.shp", overwrite=overwrite, sidecars=(".shx", ".dbf", ".prj"),
                              stale_sidecars=(".qix",)) as t:
        for ext in (".shx", ".dbf"):
            t.sidecar(ext).write_bytes(b"new" + ext.encode())
        t.tmp.write_bytes(b"new.shp")
    with atomic.atomic_output(a / "tin_contours.shp", overwrite=overwrite, sidecars=(".dbf",)) as t:
        t.sidecar(".dbf").write_bytes(b"new contours.dbf")
        t.tmp.write_bytes(b"new contours.shp")
    with atomic.atomic_output(b / "dem.tif", overwrite=overwrite, sidecars=(".qml",)) as t:
        t.sidecar(".qml").write_bytes(b"new.qml")
        t.tmp.write_bytes(b"new.tif")
print("renames", calls[0])
"""


def _state(*folders):
    return {os.path.join(os.path.basename(f), n): (f / n).read_bytes()
            for f in folders for n in sorted(os.listdir(f))}  # fmt: skip


def _killed_commit(a, b, k, overwrite):
    return subprocess.run([sys.executable, "-c", _KILLED_COMMIT, a, b, str(k), str(int(overwrite))],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_commit_killed_at_any_rename_is_undone_by_the_next_run(tmp_path, overwrite):
    """SIGKILL at each rename of a commit (the shapefile set half there, the DEM without its
    .qml, ...): the next run in either folder puts both folders back as they were."""
    a, b = tmp_path / "tin", tmp_path / "dem"
    old = {"tin.shp": b"old.shp", "tin.shx": b"old.shx", "tin.dbf": b"old.dbf",
           "tin.prj": b"old.prj", "tin.qix": b"old index", "dem.tif": b"old.tif",
           "notes.txt": b"the user's"}  # fmt: skip
    a.mkdir()
    b.mkdir()
    ref = tmp_path / "ref"
    ref.mkdir()
    r = _killed_commit(ref, ref, 0, False)
    assert r.returncode == 0, r.stderr
    renames = int(r.stdout.split()[-1])
    assert renames >= 7
    for k in range(1, renames + 1):
        for folder in (a, b):
            for name in os.listdir(folder):
                os.unlink(folder / name)
        if overwrite:
            for name, data in old.items():
                (b if name.startswith("dem") else a).joinpath(name).write_bytes(data)
        else:
            (a / "notes.txt").write_bytes(old["notes.txt"])
        before = _state(a, b)
        r = _killed_commit(a, b, k, overwrite)
        assert r.returncode == -signal.SIGKILL, (k, r.stderr)
        killed = _state(a, b)
        assert any(atomic._JOURNAL_NAME.fullmatch(os.path.basename(n)) for n in killed), k
        atomic.recover_folder(b if k % 2 else a, again=True)
        assert _state(a, b) == before, f"killed at rename {k} of {renames}: {sorted(killed)}"
        # and the commit runs whole the next time
        r = _killed_commit(a, b, 0, overwrite)
        assert r.returncode == 0, r.stderr
        after = _state(a, b)
        assert after["tin/tin.shp"] == b"new.shp" and after["dem/dem.qml"] == b"new.qml"
        assert not [n for n in after if "tinbuild-" in n], sorted(after)
        assert after.get("tin/notes.txt") == b"the user's"


def test_recovery_never_removes_a_file_the_killed_commit_did_not_place(tmp_path):
    """Killed after its renames, before it finished: someone then replaced one of its new
    files with their own, which stays."""
    a = tmp_path / "a"
    a.mkdir()
    r = _killed_commit(a, a, 0, False)
    renames = int(r.stdout.split()[-1])
    for name in os.listdir(a):
        os.unlink(a / name)
    r = _killed_commit(a, a, renames, False)  # killed at the last rename
    assert r.returncode == -signal.SIGKILL
    (a / "tin.shx").unlink()
    (a / "tin.shx").write_bytes(b"someone else's")
    atomic.recover_folder(a, again=True)
    assert _state(a) == {"a/tin.shx": b"someone else's"}


def test_a_journal_cut_short_is_removed_and_nothing_else(tmp_path):
    name = f".tinbuild-commit-{atomic.host_tag()}-{_dead_pid()}-0123456789ab.json"
    (tmp_path / name).write_text('{"version": 1, "moves": [{"tmp"')
    (tmp_path / "tin.shx").write_bytes(b"whose?")
    atomic.recover_folder(tmp_path, again=True)
    assert _listing(tmp_path) == ["tin.shx"]


def test_a_live_runs_journal_is_left_alone(tmp_path):
    name = f".tinbuild-commit-{atomic.host_tag()}-{os.getppid()}-0123456789ab.json"
    (tmp_path / name).write_text('{"version": 1, "moves": []}')
    atomic.recover_folder(tmp_path, again=True)
    assert _listing(tmp_path) == [name]


SEALED = r"""
import sys
import numpy as np
from tinbuild.errors import Cancelled
from tinbuild.io.write.atomic import create_file, seal_process
from tinbuild.io.write.shapefile import write_triangle_shapefile

folder = sys.argv[1]
with create_file(folder + "/before.bin") as f:  # (before the seal: as open)
    f.write(b"x")
seal_process()
for attempt in ("create", "shapefile"):
    try:
        if attempt == "create":
            create_file(folder + "/after.bin")
        else:
            pts = np.array([[0.0, 0, 1], [1, 0, 2], [0, 1, 3]])
            tri = np.array([[0, 1, 2]], np.int32)
            paths = {e: folder + "/t" + e for e in (".shp", ".shx", ".dbf", ".prj", ".cpg")}
            write_triangle_shapefile(paths, pts, tri, {"id": np.arange(1)})
    except Cancelled:
        print(attempt, "refused")
"""


def test_an_abandoned_runs_writer_made_its_dbf_after_the_last_clean_up(tmp_path):
    """Once the process is sealed (an abandoned run's command is about to exit, its writer
    threads still running), a writer creates no file: a SIGTERM at the start of a shapefile
    write left ``.big.tinbuild-tmp-….dbf``, opened by the writer thread between the clean-up
    and the exit. In a process of its own: the seal lasts until the process ends."""
    done = subprocess.run([sys.executable, "-c", SEALED, str(tmp_path)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["create refused", "shapefile refused"], done.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["before.bin"]
