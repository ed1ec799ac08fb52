"""Output folders (cosim.engine.outputs): exclusive, never a mix of two runs, nothing lost on a
write failure. The unit tests use OutputFolder directly; the end-to-end ones run
``python -m cosim`` as a user does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from conftest import message_lines
from cosim.engine.errors import ConfigurationError, OutputError
from cosim.engine.outputs import LOCK_NAME, MANIFEST_NAME, OutputFolder

PYTHON = sys.executable


def _visible(folder) -> list:
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


def test_publish_replaces_the_previous_runs_files_and_only_those(tmp_path):
    out = tmp_path / "res"
    with OutputFolder(out) as f:
        for name in ("result.csv", "metrics.json", "errors.png"):
            (f.staging / name).write_text("old")
        f.publish()
    (out / "notes.txt").write_text("the user's")          # not ours: kept
    with OutputFolder(out) as f:
        for name in ("result.csv", "metrics.json"):
            (f.staging / name).write_text("new")
        published = f.publish()
    assert _visible(out) == ["metrics.json", "notes.txt", "result.csv"]  # old plot gone
    assert (out / "result.csv").read_text() == "new"
    assert [p.name for p in published][-1] == "metrics.json"           # written last
    assert json.loads((out / MANIFEST_NAME).read_text()) == ["result.csv", "metrics.json"]
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == \
        [MANIFEST_NAME, LOCK_NAME]                                     # no staging left


def test_an_unpublished_run_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "res"
    with OutputFolder(out) as f:
        (f.staging / "result.csv").write_text("good")
        f.publish()
    with OutputFolder(out) as f:
        (f.staging / "result.csv").write_text("rejected")
    assert (out / "result.csv").read_text() == "good"
    assert not [p for p in out.iterdir() if p.name.startswith(".cosim-partial")]


def test_a_second_run_into_a_locked_folder_fails_at_once(tmp_path):
    with OutputFolder(tmp_path / "res"):
        with pytest.raises(ConfigurationError, match="is in use by another run"):
            OutputFolder(tmp_path / "res").open()
    with OutputFolder(tmp_path / "res"):      # released: usable again
        pass


def test_result_csv_that_is_a_folder_is_refused_before_the_run(tmp_path):
    (tmp_path / "res" / "result.csv").mkdir(parents=True)
    with pytest.raises(ConfigurationError, match="result.csv': it is a folder"):
        OutputFolder(tmp_path / "res").open()
    (tmp_path / "res" / "result.csv").rmdir()
    with OutputFolder(tmp_path / "res"):      # the refusal released the lock
        pass


def test_a_dangling_link_is_replaced(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "result.csv").symlink_to(tmp_path / "nowhere")
    with OutputFolder(out) as f:
        (f.staging / "result.csv").write_text("new")
        f.publish()
    assert not (out / "result.csv").is_symlink() and (out / "result.csv").read_text() == "new"


def test_a_failed_move_keeps_the_files_and_says_where(tmp_path, monkeypatch):
    out = tmp_path / "res"
    with OutputFolder(out) as f:
        (f.staging / "result.csv").write_text("new")
        staging = f.staging

        def refuse(src, dst):
            raise PermissionError(1, "Operation not permitted", str(dst))
        monkeypatch.setattr(os, "replace", refuse)
        with pytest.raises(OutputError, match="Operation not permitted.*kept in"):
            f.publish()
        monkeypatch.undo()
    assert (staging / "result.csv").read_text() == "new"    # kept after close


# --- end to end ----------------------------------------------------------------------------------
def _cosim(*args, cwd, prefix=""):
    command = " ".join([prefix, PYTHON, "-m", "cosim", *map(str, args)])
    return subprocess.run(["bash", "-c", command], cwd=cwd, capture_output=True, text=True,
                          timeout=180)


def test_two_runs_into_one_folder_the_second_exits_2_at_once(fmu_dir, tmp_path):
    first = subprocess.Popen([PYTHON, "-m", "cosim", "run", "--fmu-dir", str(fmu_dir),
                              "--stop-time", "30", "--no-plots", "--out", "res"],
                             cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        while not (tmp_path / "res" / LOCK_NAME).exists():
            time.sleep(0.05)
        time.sleep(0.5)
        second = _cosim("run", "--fmu-dir", fmu_dir, "--stop-time", "0.1", "--out", "res",
                        cwd=tmp_path)
    finally:
        first.terminate()
        first.communicate(timeout=60)
    assert second.returncode == 2, second.stderr
    assert second.stderr.strip() == ("python -m cosim: error: output folder 'res' is in use by "
                                     "another run (wait for it, or choose another --out)")
    metrics = json.loads((tmp_path / "res" / "metrics.json").read_text())
    assert metrics["status"].startswith("interrupted at t=")      # the first run's own


def test_a_rejected_run_leaves_a_good_runs_folder_untouched(fmu_dir, tmp_path):
    good = _cosim("run", "--fmu-dir", fmu_dir, "--stop-time", "0.2", "--out", "res",
                  cwd=tmp_path)
    assert good.returncode == 0, good.stderr
    before = {p.name: p.read_bytes() for p in (tmp_path / "res").iterdir() if p.is_file()}
    assert "errors.png" in before
    bad = _cosim("run", "--fmu-dir", fmu_dir, "--stop-time", "0.2", "--out", "res",
                 "--set", "plant.m[1]=-1", cwd=tmp_path)
    assert bad.returncode == 2, bad.stderr
    after = {p.name: p.read_bytes() for p in (tmp_path / "res").iterdir() if p.is_file()}
    assert after == before


def test_a_failed_run_replaces_every_file_of_the_previous_one(toy_dir, tmp_path):
    good = _cosim("run", "--fmu-dir", toy_dir, "--stop-time", "0.5", "--out", "res",
                  cwd=tmp_path)
    assert good.returncode == 0, good.stderr
    assert "errors.png" in _visible(tmp_path / "res")
    failed = _cosim("run", "--fmu-dir", toy_dir, "--stop-time", "1", "--out", "res",
                    "--no-plots", "--set", "controller.fail_time=0.25", cwd=tmp_path)
    assert failed.returncode == 1, failed.stderr
    assert _visible(tmp_path / "res") == ["metrics.json", "report.html", "result.csv"]
    assert json.loads((tmp_path / "res" / "metrics.json").read_text())["status"].startswith(
        "controller.doStep failed at t=0.25 s")


def test_a_write_failure_after_the_run_keeps_the_result_and_says_where(toy_dir, tmp_path):
    """A file-size limit (ulimit -f, 512 KiB: above the FMU binaries, ~350 kB, that are
    extracted first; below result.csv, ~1.5 MB for 2 s of the toy system)."""
    p = _cosim("run", "--fmu-dir", toy_dir, "--stop-time", "2", "--out", "res",
               cwd=tmp_path, prefix="ulimit -f 512;")
    assert p.returncode == 1, p.stderr
    lines = message_lines(p.stderr)
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "result.csv failed (File too large); the files written so far are kept in " in \
        lines[0], lines[0]
    assert lines[0].endswith(" (result.csv there is incomplete, metrics.json is whole)")
    kept = tmp_path / lines[0].rsplit("kept in ", 1)[1].split(" (")[0]
    assert json.loads((kept / "metrics.json").read_text())["status"] == "ok"
    assert not (tmp_path / "res" / "result.csv").exists()    # nothing half-published


# --- signals around the writing of the files (the API, in this process) -------------------------
@pytest.fixture
def signals_while_writing(monkeypatch):
    """Make the writing of report.html receive ``n`` SIGINTs (set ``.n``)."""
    import signal as _signal

    from cosim.robot import api

    class Plan:
        n = 1
    original = api.write_run_report

    def noisy(*args, **kwargs):
        for _ in range(Plan.n):
            os.kill(os.getpid(), _signal.SIGINT)
        return original(*args, **kwargs)
    monkeypatch.setattr(api, "write_run_report", noisy)
    return Plan


def test_a_signal_while_writing_finishes_the_files_then_stops(toy_dir, tmp_path,
                                                              signals_while_writing):
    import cosim
    from cosim.engine.errors import Interrupted
    with pytest.raises(Interrupted) as info:
        cosim.run(stop_time=0.2, fmu_dir=toy_dir, out=tmp_path / "res", plots=False)
    assert str(info.value) == "interrupted after the run, whose files are complete (SIGINT)"
    assert json.loads((tmp_path / "res" / "metrics.json").read_text())["status"] == "ok"
    assert (tmp_path / "res" / "report.html").is_file()


def test_a_second_signal_while_writing_drops_the_new_files(toy_dir, tmp_path,
                                                           signals_while_writing):
    import cosim
    from cosim.engine.errors import Interrupted
    signals_while_writing.n = 0
    cosim.run(stop_time=0.1, fmu_dir=toy_dir, out=tmp_path / "res", plots=False)
    before = {p.name: p.read_bytes() for p in (tmp_path / "res").iterdir() if p.is_file()}
    signals_while_writing.n = 2
    with pytest.raises(Interrupted) as info:
        cosim.run(stop_time=0.2, fmu_dir=toy_dir, out=tmp_path / "res", plots=False)
    assert info.value.hard
    assert "while the files were written; they were dropped" in str(info.value)
    after = {p.name: p.read_bytes() for p in (tmp_path / "res").iterdir() if p.is_file()}
    assert after == before
    assert not [p for p in (tmp_path / "res").iterdir() if p.name.startswith(".cosim-partial")]


def test_a_signal_before_the_run_starts_writes_nothing(toy_dir, tmp_path, monkeypatch):
    import signal as _signal

    import cosim
    from cosim.engine import master
    from cosim.engine.errors import Interrupted
    original = master.plan

    def plan_then_signal(*args, **kwargs):
        p = original(*args, **kwargs)
        os.kill(os.getpid(), _signal.SIGTERM)
        return p
    monkeypatch.setattr(master, "plan", plan_then_signal)
    with pytest.raises(Interrupted) as info:
        cosim.run(stop_time=0.2, fmu_dir=toy_dir, out=tmp_path / "res")
    assert str(info.value) == "interrupted before the first step (SIGTERM)"
    assert _visible(tmp_path / "res") == []
    results = {}
    with pytest.raises(Interrupted):      # compare: stops before its first run, writes nothing
        results = cosim.compare(stop_time=0.2, fmu_dir=toy_dir, out=tmp_path / "cmp")
    assert results == {} and _visible(tmp_path / "cmp") == []


def test_a_relative_unzipped_controller_folder_runs(toy_dir, tmp_path, monkeypatch):
    import zipfile

    import cosim
    with zipfile.ZipFile(toy_dir / "BsmcController.fmu") as z:
        z.extractall(tmp_path / "unz")
    monkeypatch.chdir(tmp_path)
    r = cosim.run(stop_time=0.1, fmu_dir=toy_dir, controller="unz")
    assert r.ok and r.metrics["controller"] == "unz"


def test_a_failed_publish_undoes_every_move(tmp_path, monkeypatch):
    out = tmp_path / "res"
    with OutputFolder(out) as f:
        for name in ("result.csv", "metrics.json", "errors.png"):
            (f.staging / name).write_text("old")
        f.publish()
    before = {p.name: p.read_text() for p in out.iterdir() if p.is_file()}
    real_replace, calls = os.replace, []

    def flaky(src, dst):
        calls.append(dst)
        if len(calls) == 5:          # 3 old files moved aside, 1 new one in, then a failure
            raise OSError(28, "No space left on device", str(dst))
        real_replace(src, dst)
    with OutputFolder(out) as f:
        for name in ("result.csv", "metrics.json", "report.html"):
            (f.staging / name).write_text("new")
        monkeypatch.setattr(os, "replace", flaky)
        with pytest.raises(OutputError, match="No space left on device.*kept in"):
            f.publish()
        monkeypatch.undo()
    after = {p.name: p.read_text() for p in out.iterdir() if p.is_file()}
    assert after == before                       # the previous run, whole; no new file


def test_compare_refuses_a_folder_of_the_users_with_a_controllers_name(toy_dir, tmp_path):
    (tmp_path / "res" / "bsmc").mkdir(parents=True)
    (tmp_path / "res" / "bsmc" / "NOTES.txt").write_text("mine")
    p = _cosim("compare", "--fmu-dir", toy_dir, "--stop-time", "0.1", "--out", "res",
               cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert "cannot write 'res/bsmc': it exists and no earlier run wrote it" in p.stderr
    assert (tmp_path / "res" / "bsmc" / "NOTES.txt").read_text() == "mine"
    # a folder an earlier compare wrote is replaced as usual
    (tmp_path / "res" / "bsmc" / "NOTES.txt").unlink()
    (tmp_path / "res" / "bsmc").rmdir()
    for _ in range(2):
        p = _cosim("compare", "--fmu-dir", toy_dir, "--stop-time", "0.1", "--out", "res",
                   "--quiet", cwd=tmp_path)
        assert p.returncode == 0, p.stderr
