"""What is protected: no command deletes or writes into its own inputs; ``--overwrite`` never touches a live run; a
finished command reruns as "already complete"; exit status tells complete from budget exhausted; runs are quiet.
All on the MuJoCo-free ``toy_reach`` task (mode ``mimicgen``: it has one node)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from softmimicgen.cli import main
from softmimicgen.datasets import DatasetError, check_dataset, check_no_overlap
from softmimicgen.recording import record_source
from softmimicgen.run import effective_workers, work_dir

GEN = ["generate", "--task=toy_reach", "--mode=mimicgen", "--cameras=false"]
CLI = [sys.executable, "-m", "softmimicgen.cli"]


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("prot") / "data" / "src"
    return record_source("toy_reach", root, num_demos=2, seed=0, cameras=False, show_progress=False).output


def _tree(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.lstat().st_mtime_ns for p in sorted(root.rglob("*"))}


def _err_line(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    return lines[0]


# ----------------------------------------------------------------------------------------------------------------
# inputs are never written or deleted
# ----------------------------------------------------------------------------------------------------------------
def test_overlap_shapes_are_refused_and_the_source_survives(source, tmp_path, capsys):
    data = source.parent
    link_to_source = tmp_path / "link_to_src"
    link_to_source.symlink_to(source, target_is_directory=True)
    link_to_data = tmp_path / "link_to_data"
    link_to_data.symlink_to(data, target_is_directory=True)
    before = _tree(data)
    shapes = {
        "same directory": source,
        "output inside the source": source / "generated",
        "output deep inside the source": source / "meta" / "x",
        "source inside the output": data,
        "a symlink to the source": link_to_source,
        "inside a symlink to the source": link_to_source / "out",
        "a symlink to the source's parent": link_to_data,
    }
    for how, out in shapes.items():
        for extra in ([], ["--overwrite"]):
            status = main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", *extra])
            assert status == 2, how
            assert "own input" in _err_line(capsys), how
    # the source named through a symlink, the output its real parent
    status = main(GEN + ["--workers=0", f"--source={link_to_source}", f"--output={data}", "--overwrite"])
    assert status == 2 and "own input" in _err_line(capsys)
    # strip-datagen: same shapes
    for out in (source, source / "slim", data, link_to_source):
        assert main(["strip-datagen", f"--dataset={source}", f"--output={out}", "--overwrite"]) == 2
        assert "own input" in _err_line(capsys)
    assert _tree(data) == before
    check_dataset(source)


def test_the_config_file_is_an_input_too(source, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    cfg = out / "run.yaml"
    cfg.write_text("num_demos: 1\n")
    status = main(GEN + ["--workers=0", f"--config={cfg}", f"--source={source}", f"--output={out}", "--overwrite"])
    assert status == 2 and "own input" in _err_line(capsys)
    assert cfg.read_text() == "num_demos: 1\n"


def test_check_no_overlap_resolves_links(tmp_path):
    (tmp_path / "a" / "b").mkdir(parents=True)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "to_b").symlink_to(tmp_path / "a" / "b")
    with pytest.raises(DatasetError, match="contains"):
        check_no_overlap({"--source": tmp_path / "c" / "to_b"}, {"--output": tmp_path / "a"})
    with pytest.raises(DatasetError, match="lies inside"):
        check_no_overlap({"--source": tmp_path / "a"}, {"--output": tmp_path / "c" / "to_b" / "new"})
    check_no_overlap({"--source": tmp_path / "a" / "b"}, {"--output": tmp_path / "a" / "bb"})  # a sibling is fine
    check_no_overlap({"--source": tmp_path / "a"}, {"--output": tmp_path / "c"})


# ----------------------------------------------------------------------------------------------------------------
# the lock: --overwrite never deletes a live run's files
# ----------------------------------------------------------------------------------------------------------------
def test_overwrite_refuses_while_a_run_is_live(source, tmp_path, capsys):
    out = tmp_path / "live"
    work = work_dir(out)
    cmd = CLI + GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=2000",
                       "--max_attempts=2000", "--shard_size=1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and not list((work / "shards").glob("shard-*.json")):
            assert proc.poll() is None, "the live run ended early"
            time.sleep(0.2)
        assert (work / ".lock").read_text().strip() == str(proc.pid)
        before = {p.name for p in (work / "shards").glob("shard-*.json")}
        for extra in (["--overwrite"], [], ["--overwrite", "--seed=9"], ["--seed=9"]):
            status = main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=2000",
                                 "--max_attempts=2000", "--shard_size=1", *extra])
            assert status == 2
            line = _err_line(capsys)
            assert f"(pid {proc.pid}) is live on {work}" in line, line
            assert "different settings" not in line
        assert proc.poll() is None, "the live run must survive"
        after = {p.name for p in (work / "shards").glob("shard-*.json")}
        assert before <= after, "a refused --overwrite deleted the live run's shards"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    # the run is dead now: a changed config is refused without claiming a live run, --overwrite starts over
    assert main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--seed=9"]) == 2
    line = _err_line(capsys)
    assert "different settings (no run is live on it)" in line
    assert main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--seed=9", "--num_demos=1",
                       "--max_attempts=2", "--overwrite"]) == 0
    assert check_dataset(out)["total_episodes"] == 1 and not work.exists()


# ----------------------------------------------------------------------------------------------------------------
# reruns, exit status, whole-run time
# ----------------------------------------------------------------------------------------------------------------
def test_rerun_of_a_complete_command_says_so_and_cleans_up(source, tmp_path, capsys):
    out = tmp_path / "done"
    args = GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=2", "--max_attempts=4",
                  "--shard_size=2"]
    assert main(args + ["--keep_work"]) == 0  # as if killed after the final rename, before the clean-up
    assert work_dir(out).exists()
    capsys.readouterr()
    before = _tree(out)
    assert main(args) == 0
    assert "already complete" in capsys.readouterr().out
    assert not work_dir(out).exists() and _tree(out) == before
    assert main(args[:-1] + ["--shard_size=1"]) == 2  # another command: the output is not its dataset
    assert "already exists" in _err_line(capsys)


def test_budget_exhausted_exits_3_and_says_how_many(source, tmp_path, capsys):
    out = tmp_path / "short"
    status = main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=50",
                         "--max_attempts=3"])
    assert status == 3
    captured = capsys.readouterr()
    made = json.loads((out / "stats.json").read_text())["num_success"]
    assert f"budget exhausted: made {made} of 50 demos (--max_attempts=3 used up)" in captured.err
    assert check_dataset(out)["total_episodes"] == made


def test_whole_run_time_after_a_resume(source, tmp_path, capsys):
    out = tmp_path / "resumed"
    args = GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=3", "--max_attempts=6",
                  "--shard_size=2"]
    assert main(args + ["--keep_work"]) == 0
    earlier = json.loads((work_dir(out) / "clock.json").read_text())["earlier_s"]
    assert earlier > 0
    shutil.rmtree(out)  # interrupted before the merge: every shard is done, the rerun only merges
    assert main(args) == 0
    stats = json.loads((out / "stats.json").read_text())
    assert stats["invocations"] == 2 and stats["num_attempts"] >= 3
    assert stats["wall_time_s"] == pytest.approx(earlier + stats["this_invocation_s"])
    assert stats["attempts_per_minute"] == pytest.approx(60 * stats["num_attempts"] / stats["wall_time_s"])


def test_workers_are_capped_at_cores_and_shards(monkeypatch):
    from softmimicgen import run as run_module
    from softmimicgen.run import RunConfig

    monkeypatch.setattr(run_module, "usable_cores", lambda: 2)
    assert effective_workers(RunConfig("s", "o", workers=1000), shards_left=10)[0] == 2
    n, note = effective_workers(RunConfig("s", "o", workers=8), shards_left=1)
    assert n == 1 and "--workers=8 capped at 1" in note
    assert effective_workers(RunConfig("s", "o", workers=2), shards_left=5) == (2, None)
    assert effective_workers(RunConfig("s", "o", workers=0), shards_left=5) == (0, None)


def test_a_successful_multi_worker_run_is_quiet(source, tmp_path):
    """Progress bar and summary only: no tracebacks, warnings or leaked-semaphore notes (the last shards are
    stopped early and one is trimmed)."""
    out = tmp_path / "quiet"
    res = subprocess.run(CLI + GEN + ["--workers=1000", f"--source={source}", f"--output={out}", "--num_demos=3",
                                      "--max_attempts=12", "--shard_size=2"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    text = res.stdout + res.stderr
    for noise in ("Traceback", "Warning", "WARNING", "leaked", "torchcodec", "Processing"):
        assert noise not in text, text[-3000:]
    assert "--workers=1000 capped at" in res.stderr
    assert "3/" in res.stdout and check_dataset(out)["total_episodes"] == 3
    # the bar counts demos towards --num_demos (not attempts towards --max_attempts), attempts in its postfix
    assert "3/3 [" in res.stderr and "/12, success rate=" in res.stderr, res.stderr[-3000:]
    assert "merging " in res.stderr and "(3 demos)" in res.stderr


def test_a_work_directory_killed_before_its_run_json_is_started_afresh(source, tmp_path, capsys):
    out = tmp_path / "early"
    work = work_dir(out)
    (work / "shards").mkdir(parents=True)
    (work / ".lock").write_text("12345\n")  # a dead run's lock file: no process holds the lock
    (work / "shards" / "shard-000000.partial").mkdir()
    status = main(GEN + ["--workers=0", f"--source={source}", f"--output={out}", "--num_demos=1",
                         "--max_attempts=2"])
    assert status == 0, capsys.readouterr().err
    assert check_dataset(out)["total_episodes"] == 1 and not work.exists()
