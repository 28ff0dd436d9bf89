"""The run lock and the run-directory files, without torch."""

import json
import os
import socket
import subprocess
import sys
import time
import zipfile

import pytest

from snake_trl.errors import LockHeld
from snake_trl.infra.files import write_json_atomic
from snake_trl.infra.lock import LOCK, TOKEN_ENV, RunLock
from snake_trl.infra.rundir import finished_run, read_eval, run_files


def write_lock(directory, **holder):
    record = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time(), **holder}
    (directory / LOCK).write_text(json.dumps({"token": "t0", **record}))


def test_a_held_lock_is_refused_with_its_owner(tmp_path):
    with RunLock(tmp_path) as lock:
        holder = json.loads((tmp_path / LOCK).read_text())
        assert holder["pid"] == os.getpid() and holder["token"] == lock.token
        with pytest.raises(LockHeld, match=rf"in use by pid {os.getpid()} on host "):
            RunLock(tmp_path).acquire()
    assert not (tmp_path / LOCK).exists(), "release removes the lock"
    RunLock(tmp_path).acquire().release()


def test_a_lock_deleted_or_taken_by_another_is_no_longer_held(tmp_path):
    lock = RunLock(tmp_path).acquire()
    assert lock.held()
    (tmp_path / LOCK).unlink()
    assert not lock.held(), "deleted"
    other = RunLock(tmp_path).acquire()  # another process takes the free directory
    assert other.held() and not lock.held(), "taken: the token is another's"
    lock.release()
    assert (tmp_path / LOCK).exists(), "the first owner's release leaves the new owner's lock"
    other.release()


@pytest.mark.parametrize("text", ["garbage{", "[1, 2]", '{"pid": '])
def test_a_corrupt_lock_is_broken_at_once_not_held(tmp_path, text):
    (tmp_path / LOCK).write_text(text)  # a lock is written whole, so this one is corrupt
    lock = RunLock(tmp_path).acquire()
    assert json.loads((tmp_path / LOCK).read_text())["token"] == lock.token
    lock.release()


def age(directory, seconds):
    old = time.time() - seconds
    os.utime(directory / LOCK, (old, old))


def test_a_dead_owner_on_this_host_leaves_a_stale_lock_that_is_taken_over(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    write_lock(tmp_path, pid=int(dead.stdout))
    # the owner is gone but the heartbeat is fresh: a child it started may still be working
    with pytest.raises(LockHeld):
        RunLock(tmp_path).acquire()
    age(tmp_path, 3 * RunLock.HEARTBEAT_S + 5)
    lock = RunLock(tmp_path).acquire()
    assert json.loads((tmp_path / LOCK).read_text())["token"] == lock.token
    lock.release()
    assert not list(tmp_path.glob(f".{LOCK}.stale.*")), "the stale lock is removed"


def test_another_hosts_lock_is_stale_only_when_its_heartbeat_stops(tmp_path):
    write_lock(tmp_path, host="another-node", pid=1)
    with pytest.raises(LockHeld, match="pid 1 on host another-node"):
        RunLock(tmp_path).acquire()
    age(tmp_path, RunLock.STALE_S + 10)
    RunLock(tmp_path).acquire().release()


def test_a_reused_pid_does_not_hold_a_lock_whose_heartbeat_stopped(tmp_path):
    write_lock(tmp_path, pid=1)  # alive, but not the owner any more
    with pytest.raises(LockHeld):
        RunLock(tmp_path).acquire()
    age(tmp_path, RunLock.STALE_S + 10)
    RunLock(tmp_path).acquire().release()


def test_breaking_a_stale_lock_never_removes_a_fresh_one(tmp_path):
    """Two processes judge one stale lock; the second must not break the first's new lock."""
    (tmp_path / LOCK).write_text("")  # an old, unreadable lock
    age(tmp_path, RunLock.STALE_S + 10)
    judged = (tmp_path / LOCK).read_text()
    first = RunLock(tmp_path).acquire()  # breaks it and takes the directory
    RunLock(tmp_path)._break(judged)  # the slower one acts on what it judged
    assert json.loads((tmp_path / LOCK).read_text())["token"] == first.token
    assert not list(tmp_path.glob(f".{LOCK}.*")), "nothing is left aside"
    first.release()


def test_the_heartbeat_keeps_a_lock_fresh(tmp_path, monkeypatch):
    monkeypatch.setattr(RunLock, "HEARTBEAT_S", 0.05)
    lock = RunLock(tmp_path)
    for _ in range(2):  # a lock taken again beats again
        with lock:
            age(tmp_path, 1000)
            time.sleep(0.3)
            assert time.time() - (tmp_path / LOCK).stat().st_mtime < 5


def test_a_child_inherits_the_lock_through_its_environment(tmp_path, monkeypatch):
    owner = RunLock(tmp_path).acquire()
    monkeypatch.setenv(TOKEN_ENV, owner.child_env()[TOKEN_ENV])
    child = RunLock(tmp_path).acquire()
    assert child.inherited
    child.release()
    assert (tmp_path / LOCK).exists(), "the child leaves the owner's lock in place"
    monkeypatch.setenv(TOKEN_ENV, "someone-else")
    with pytest.raises(LockHeld):
        RunLock(tmp_path).acquire()
    owner.release()


def test_a_finished_run_is_told_by_its_files(tmp_path):
    assert run_files(tmp_path) == [] and not finished_run(tmp_path)
    zipfile.ZipFile((tmp_path / "last.pt"), "w").close()  # an intact archive
    assert run_files(tmp_path) == ["last.pt"] and not finished_run(tmp_path)
    (tmp_path / "eval.json").write_text("{")
    assert read_eval(tmp_path) is None and not finished_run(tmp_path), "corrupt eval.json"
    write_json_atomic({"frames": 5, "summary": {}}, tmp_path / "eval.json")
    assert finished_run(tmp_path)
    (tmp_path / "last.pt").write_bytes(b"")
    assert not finished_run(tmp_path), "an empty checkpoint is not a finished run"
    with zipfile.ZipFile(tmp_path / "last.pt", "w") as archive:
        archive.writestr("data.pkl", b"x" * 1000)
    assert finished_run(tmp_path)
    with (tmp_path / "last.pt").open("r+b") as f:
        f.truncate(500)
    assert not finished_run(tmp_path), "a truncated checkpoint is not a finished run"


def test_the_sweep_and_the_stats_import_without_torchrl():
    code = (
        "import sys, snake_trl.infra.sweep, snake_trl.infra.grid, snake_trl.infra.rundir, "
        "snake_trl.studies.stats; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'torchrl')))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]", proc.stdout[:300]


def test_a_run_copy_never_replaces_a_directory_that_is_no_copy(tmp_path):
    """``matched_speed --best-out <the sweep>`` deleted every seed's run directory."""
    from snake_trl.infra.rundir import copy_run, not_a_copy

    run, sweep = tmp_path / "run", tmp_path / "sweep"
    run.mkdir()
    (run / "last.pt").write_text("weights")
    (sweep / "seed0").mkdir(parents=True)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "summary.json").write_text("{}")
    for target in (sweep, tmp_path / "out"):
        assert "which no earlier run copy does" in not_a_copy(target)
        with pytest.raises(ValueError, match="accepted: a new directory, or an earlier run copy"):
            copy_run(run, target, {"run": "s0"})
    assert (sweep / "seed0").is_dir() and (tmp_path / "out" / "summary.json").is_file()
    copy_run(run, tmp_path / "best", {"run": "s0"})
    assert not_a_copy(tmp_path / "best") is None and not_a_copy(tmp_path / "new") is None


def test_a_run_copy_is_whole_the_old_one_or_the_new_one(tmp_path):
    from snake_trl.infra.rundir import copy_run

    first, second, out = tmp_path / "s0", tmp_path / "s1", tmp_path / "best"
    for run in (first, second):
        run.mkdir()
        (run / "last.pt").write_text(run.name)
    (first / "log.txt").write_text("only the first run has a log")
    copy_run(first, out, {"run": "s0"})
    (out / "ppo.gif").write_text("made later from the first run")
    copy_run(first, out, {"run": "s0 again"})
    assert (out / "ppo.gif").is_file(), "a copy of the same checkpoint keeps what was made from it"
    assert json.loads((out / "scores.json").read_text()) == {"run": "s0 again"}
    copy_run(second, out, {"run": "s1"})
    assert sorted(p.name for p in out.iterdir()) == ["last.pt", "scores.json"]
    assert (out / "last.pt").read_text() == "s1", "no file of the first run is left"

    with pytest.raises(TypeError):  # a failure while the new copy is written...
        copy_run(first, out, {"run": object()})
    assert (out / "last.pt").read_text() == "s1", "...leaves the old copy as it was"
    assert json.loads((out / "scores.json").read_text()) == {"run": "s1"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best", "s0", "s1"], "no temp dirs"


def test_a_journal_appended_after_a_torn_line_keeps_the_new_record_whole(tmp_path):
    from snake_trl.infra.files import append_journal, read_journal

    path = tmp_path / "search.jsonl"
    append_journal(path, {"generation": 0, "index": 0, "value": 1.0})
    whole = path.read_text()
    path.write_text(whole + whole[: len(whole) // 2])  # a kill mid-write
    append_journal(path, {"generation": 0, "index": 1, "value": 2.0})
    assert set(read_journal(path)) == {(0, 0), (0, 1)}, "the torn line alone is dropped"
    append_journal(path, {"generation": 1, "index": 0, "value": 3.0})
    assert len(path.read_text().splitlines()) == 4 and len(read_journal(path)) == 3


def test_json_files_keep_a_miss_and_a_backwards_gait_as_they_were(tmp_path):
    """A time never reached is NaN and a backwards gait's cost of transport Infinity, written as
    Python's json writes them and read back the same: null would read back as a missing value,
    and a mean over the starts would then flatter the gait that went backwards."""
    import math

    path = tmp_path / "eval.json"
    write_json_atomic({"time_to_target_s": math.nan, "cost_of_transport": math.inf}, path)
    assert "NaN" in path.read_text() and "Infinity" in path.read_text()
    back = json.loads(path.read_text())
    assert math.isnan(back["time_to_target_s"]) and back["cost_of_transport"] == math.inf
