"""Every user error is one line on stderr naming the flag or file, exit status 2 (1 after the start), no traceback,
and leaves the file system as it was. Runs on the MuJoCo-free ``toy_reach`` task; the table fails before any worker
starts, so it is fast."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from softmimicgen.cli import main
from softmimicgen.datasets import check_dataset, partial_path
from softmimicgen.recording import record_source
from softmimicgen.run import work_dir


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    """A folder holding a toy source dataset, a copy whose datagen nodes hold NaN, and a few odd files."""
    root = tmp_path_factory.mktemp("cli")
    record_source("toy_reach", root / "src", num_demos=2, seed=0, cameras=False, show_progress=False)
    nan = record_source("toy_reach", root / "nan_src", num_demos=1, seed=0, cameras=False,
                        show_progress=False).output
    for f in (nan / "data").glob("*/*.parquet"):
        table = pq.read_table(f)
        col = table.column("datagen.nodes.goal").combine_chunks()
        values = col.flatten().to_numpy(zero_copy_only=False).copy()
        values[4] = np.nan
        fixed = pa.FixedSizeListArray.from_arrays(pa.array(values, pa.float32()), col.type.list_size)
        pq.write_table(table.set_column(table.schema.get_field_index("datagen.nodes.goal"),
                                        "datagen.nodes.goal", fixed), f)
    (root / "afile").write_text("not a directory")
    (root / "bad.yaml").write_text("task: [toy_reach\nmode: soft\n")
    (root / "types.yaml").write_text("num_demos: lots\n")
    (root / "keys.yaml").write_text("numdemos: 3\n")
    (root / "list.yaml").write_text("- 1\n- 2\n")
    garbage = root / "garbage"
    garbage.mkdir()
    (garbage / "meta").mkdir()
    (garbage / "meta" / "softmimicgen.json").write_text("{not json")
    return root


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Every path under ``root`` with its size and mtime (ns)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            out[str(p.relative_to(root))] = (st.st_size if p.is_file() else 0, st.st_mtime_ns)
    return out


GEN = ["generate", "--task=toy_reach", "--mode=mimicgen", "--cameras=false", "--workers=0"]

#: (id, argv with {r} = the fixture folder, exit status, text the one line must contain)
BAD_INPUTS = [
    ("unknown task_kwargs key", GEN + ["--source={r}/src", "--output={r}/o", '--task_kwargs={{"colour": "red"}}'],
     "--task_kwargs: task 'toy_reach' has no parameter 'colour'"),
    ("task_kwargs sets cameras", GEN + ["--source={r}/src", "--output={r}/o", '--task_kwargs={{"cameras": []}}'],
     "'cameras' is set by --cameras"),
    ("task_kwargs not an object", GEN + ["--source={r}/src", "--output={r}/o", "--task_kwargs=[1, 2]"],
     "task_kwargs"),
    ("image_size 0", GEN + ["--source={r}/src", "--output={r}/o", "--image_size=0"], "--image_size must be >= 1"),
    ("record image_size 0", ["record-source", "--task=toy_reach", "--output={r}/o", "--image_size=0"],
     "--image_size must be an integer >= 1"),
    ("config does not parse", GEN + ["--config={r}/bad.yaml", "--source={r}/src", "--output={r}/o"],
     "bad.yaml: not valid YAML"),
    ("config wrong type", GEN + ["--config={r}/types.yaml", "--source={r}/src", "--output={r}/o"],
     "num_demos"),
    ("config unknown key", GEN + ["--config={r}/keys.yaml", "--source={r}/src", "--output={r}/o"], "numdemos"),
    ("config not a mapping", GEN + ["--config={r}/list.yaml", "--source={r}/src", "--output={r}/o"],
     "expected a mapping"),
    ("config missing", GEN + ["--config={r}/nope.yaml", "--source={r}/src", "--output={r}/o"],
     "no such file and no preset"),
    ("flag wrong type", GEN + ["--source={r}/src", "--output={r}/o", "--num_demos=many"], "num_demos"),
    ("unknown flag", GEN + ["--source={r}/src", "--output={r}/o", "--num_demo=3"], "unrecognized arguments"),
    ("output is a file", GEN + ["--source={r}/src", "--output={r}/afile"], "is a file, not a directory"),
    ("output under a file", GEN + ["--source={r}/src", "--output={r}/afile/sub/o"], "which is a file"),
    ("record output is a file", ["record-source", "--task=toy_reach", "--output={r}/afile"], "is a file"),
    ("selection strategy", GEN + ["--source={r}/src", "--output={r}/o", "--selection_strategy=best"],
     "--selection_strategy: unknown strategy 'best'"),
    ("noise NaN", GEN + ["--source={r}/src", "--output={r}/o", "--action_noise=nan"],
     "--action_noise must be a finite number"),
    ("noise negative", GEN + ["--source={r}/src", "--output={r}/o", "--action_noise=-0.1"],
     "--action_noise must be >="),
    ("seed negative", GEN + ["--source={r}/src", "--output={r}/o", "--seed=-3"], "--seed must be >= 0"),
    ("seed not an integer", GEN + ["--source={r}/src", "--output={r}/o", "--seed=1.5"], "seed"),
    ("selection_k 0", GEN + ["--source={r}/src", "--output={r}/o", "--selection_k=0"], "--selection_k must be >= 1"),
    ("bad mode", GEN + ["--source={r}/src", "--output={r}/o", "--mode=rigid"], "--mode: unknown mode 'rigid'"),
    ("bad registration setting", GEN + ["--source={r}/src", "--output={r}/o", "--registration.tps.bend_coef=-1"],
     "--registration.tps"),
    ("bad rpm setting", GEN + ["--source={r}/src", "--output={r}/o", "--registration.rpm.n_iter=0"],
     "--registration.rpm"),
    ("NaN in the source", GEN + ["--source={r}/nan_src", "--output={r}/o"],
     "column datagen.nodes.goal of episode 0 holds NaN or inf"),
    ("unknown task", GEN[:1] + ["--task=toy_reachh", "--source={r}/src", "--output={r}/o"],
     "unknown task 'toy_reachh'"),
    ("missing source", GEN + ["--source={r}/nope", "--output={r}/o"], "no dataset at"),
    ("missing output flag", GEN + ["--source={r}/src"], "--output is required"),
    ("num_demos 0", GEN + ["--source={r}/src", "--output={r}/o", "--num_demos=0"], "--num_demos must be >= 1"),
    ("workers negative", GEN[:-1] + ["--source={r}/src", "--output={r}/o", "--workers=-1"], "--workers must be >="),
    ("time limit 0", GEN + ["--source={r}/src", "--output={r}/o", "--time_limit_s=0"], "--time_limit_s must be >"),
    ("output is the source", GEN + ["--source={r}/src", "--output={r}/src", "--overwrite"], "own input"),
    ("strip onto itself", ["strip-datagen", "--dataset={r}/src", "--output={r}/src", "--overwrite"], "own input"),
    ("annotate missing", ["annotate", "--source={r}/nope", "--boundaries=0:3"], "no dataset at"),
    ("info missing", ["info", "--dataset={r}/nope"], "no dataset at"),
    ("annotate garbage sidecar", ["annotate", "--source={r}/garbage", "--boundaries=0:3"],
     "garbage/meta/softmimicgen.json is corrupt"),
    ("record bad int", ["record-source", "--task=toy_reach", "--output={r}/o", "--num_demos=x"], "--num_demos"),
    ("render unknown task", ["render", "--task=nope", "--output={r}/o.png"], "unknown task 'nope'"),
    ("grasp mode unknown", GEN + ["--source={r}/src", "--output={r}/o", "--grasp_mode=weld"],
     "--grasp_mode must be one of attach, pinch, got 'weld'"),
    ("grasp mode not the source's", GEN + ["--source={r}/src", "--output={r}/o", "--grasp_mode=pinch"],
     "/src was recorded with grasp_mode=attach; generate with --grasp_mode=attach"),
    ("grasp mode in task_kwargs",
     GEN + ["--source={r}/src", "--output={r}/o", '--task_kwargs={{"grasp_mode": "pinch"}}'],
     "'grasp_mode' is set by --grasp_mode"),
    ("source of another task", ["generate", "--task=toy_bimanual", "--mode=mimicgen", "--cameras=false",
                                "--workers=0", "--source={r}/src", "--output={r}/o", "--grasp_mode=attach"],
     "was recorded for task 'toy_reach', not 'toy_bimanual'"),
    ("record grasp mode unknown", ["record-source", "--task=toy_reach", "--output={r}/o", "--grasp_mode=weld"],
     "--grasp_mode: invalid choice: 'weld'"),
    ("record task_kwargs unknown key",
     ["record-source", "--task=toy_reach", "--output={r}/o", '--task_kwargs={{"colour": "red"}}'],
     "--task_kwargs: task 'toy_reach' has no parameter 'colour'"),
    ("record task_kwargs sets cameras",
     ["record-source", "--task=toy_reach", "--output={r}/o", '--task_kwargs={{"cameras": []}}'],
     "'cameras' is set by --cameras"),
    ("record task_kwargs not an object", ["record-source", "--task=toy_reach", "--output={r}/o", "--task_kwargs=[1]"],
     "--task_kwargs: expected a JSON object"),
    ("record grasp mode the task lacks", ["record-source", "--task=toy_reach", "--output={r}/o", "--grasp_mode=pinch"],
     "--grasp_mode=pinch: task 'toy_reach' has no such grasp mode"),
]


@pytest.mark.parametrize(("argv", "expected"), [(a, e) for _, a, e in BAD_INPUTS], ids=[i for i, _, _ in BAD_INPUTS])
def test_bad_input_is_one_line_exit_2_and_touches_nothing(toy_root, capsys, argv, expected):
    before = _snapshot(toy_root)
    status = main([a.format(r=toy_root) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and expected in lines[0], lines[0]
    assert "Traceback" not in err
    assert _snapshot(toy_root) == before, "a refused command changed the file system"
    check_dataset(toy_root / "src")


def test_the_installed_entry_point_gives_the_same_one_line(toy_root):
    """The real process: status 2 and one line on stderr (nothing from Python's default exception hook)."""
    cmd = [sys.executable, "-m", "softmimicgen.cli", "generate", "--task=toy_reach", f"--source={toy_root}/src",
           f"--output={toy_root}/src/inside", f"--config={toy_root}/bad.yaml"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert [line for line in res.stderr.splitlines() if line.strip()] == [res.stderr.strip()]
    assert "not valid YAML" in res.stderr


# ----------------------------------------------------------------------------------------------------------------
# a full disk: while writing shards and while merging (status 1, nothing that looks complete, resume works)
# ----------------------------------------------------------------------------------------------------------------
def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def _run(toy_root: Path, out: Path, capsys) -> tuple[int, str]:
    status = main(GEN + [f"--source={toy_root}/src", f"--output={out}", "--num_demos=2", "--max_attempts=4",
                         "--shard_size=2"])
    return status, capsys.readouterr().err


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_full_disk_while_writing_shards_then_resume(toy_root, tmp_path, monkeypatch, capsys):
    from softmimicgen.datasets import DatasetWriter

    out = tmp_path / "gen"
    with monkeypatch.context() as m:
        m.setattr(DatasetWriter, "write_episode", _enospc)
        status, err = _run(toy_root, out, capsys)
    assert status == 1
    assert "no space left on device" in _one_error_line(err) and "shard 0" in err
    assert not out.exists() and not partial_path(out).exists()
    assert not list((work_dir(out) / "shards").glob("shard-*")), "a failed shard must not look complete"
    status, err = _run(toy_root, out, capsys)  # space freed: the same command finishes the run
    assert status == 0, err
    assert check_dataset(out)["total_episodes"] == 2


def test_full_disk_while_merging_then_resume(toy_root, tmp_path, monkeypatch, capsys):
    import lerobot.datasets.aggregate as aggregate

    real = aggregate.aggregate_datasets

    def half_then_full(*args, **kwargs):
        real(*args, **kwargs)  # files written into <output>.partial, then the disk fills up
        _enospc()

    out = tmp_path / "gen"
    with monkeypatch.context() as m:
        m.setattr(aggregate, "aggregate_datasets", half_then_full)
        status, err = _run(toy_root, out, capsys)
    assert status == 1
    assert "merging the shards" in _one_error_line(err) and "no space left on device" in err
    assert not out.exists() and not partial_path(out).exists()
    assert len(list((work_dir(out) / "shards").glob("shard-*.json"))) >= 1  # the shards are kept
    status, err = _run(toy_root, out, capsys)
    assert status == 0, err
    assert check_dataset(out)["total_episodes"] == 2


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 64 KiB tmpfs (root only; skipped where mounting is not allowed)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_real_full_disk_then_more_space(toy_root, small_tmpfs, capsys):
    out = small_tmpfs / "gen"
    status, err = _run(toy_root, out, capsys)
    assert status == 1
    assert "no space left on device" in _one_error_line(err)
    assert not out.exists() and not partial_path(out).exists()
    subprocess.run(["mount", "-o", "remount,size=16m", str(small_tmpfs)], check=True)
    status, err = _run(toy_root, out, capsys)
    assert status == 0, err
    assert check_dataset(out)["total_episodes"] == 2


@pytest.fixture
def read_only_dir(tmp_path):
    mnt = tmp_path / "ro"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs", str(mnt)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {res.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_output_that_cannot_be_written(toy_root, read_only_dir, capsys):
    for argv in (GEN + [f"--source={toy_root}/src", f"--output={read_only_dir}/o"],
                 ["record-source", "--task=toy_reach", f"--output={read_only_dir}/o"],
                 ["strip-datagen", f"--dataset={toy_root}/src", f"--output={read_only_dir}/o"]):
        assert main(argv) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert f"cannot write in {read_only_dir}" in line and "Read-only file system" in line
    assert list(read_only_dir.iterdir()) == []


def test_garbage_sidecar_in_info_names_the_file(toy_root, tmp_path, capsys):
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(toy_root / "src", ds)
    (ds / "meta" / "softmimicgen.json").write_text(json.dumps([1, 2]))
    assert main(["info", f"--dataset={ds}"]) == 2
    assert "meta/softmimicgen.json is corrupt: expected a JSON object" in _one_error_line(capsys.readouterr().err)


def test_record_source_task_kwargs_reach_the_task_and_the_sidecar(tmp_path):
    from softmimicgen.datasets import read_sidecar

    record_source("toy_reach", tmp_path / "s", num_demos=1, seed=0, cameras=False, show_progress=False,
                  task_kwargs={"success_radius": 0.05})
    assert read_sidecar(tmp_path / "s")["task_kwargs"] == {"success_radius": 0.05}
