"""``generate --executor=ray`` on a local Ray instance: the same dataset as the local executor for the same seed,
and a worker killed mid-shard is retried with nothing duplicated or lost. Skipped when Ray is not installed
(``pip install 'softmimicgen[ray]'``)."""

from __future__ import annotations

import json
import os
import sys
import textwrap

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from _toy_data import toy_source  # noqa: E402

from softmimicgen.config import GenerationConfig  # noqa: E402
from softmimicgen.datasets import read_frames, read_provenance  # noqa: E402
from softmimicgen.executors import WORKER_ENV, RayExecutor  # noqa: E402
from softmimicgen.run import RunConfig, ShardJob, generate, run_shard  # noqa: E402

HELPER = textwrap.dedent('''
    """Fault injection for the Ray test: the first run of a shard kills its worker after one attempt."""
    import os

    from softmimicgen.run import run_shard


    class _Die:
        def put(self, item):
            os._exit(9)  # the worker process dies mid-shard: its .partial shard stays half-written


    def run_shard_dying_once(job, progress, stop, marker):
        if not os.path.exists(marker):
            open(marker, "w").close()
            run_shard(job, _Die(), stop)
        return run_shard(job, progress, stop)
''')


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """One private Ray instance for the module (its workers can import the fault-injection helper)."""
    helpers = tmp_path_factory.mktemp("ray_helpers")
    (helpers / "ray_fault_helper.py").write_text(HELPER)
    path = os.pathsep.join([str(helpers), os.environ.get("PYTHONPATH", "")]).strip(os.pathsep)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False,
             runtime_env={"env_vars": {**WORKER_ENV, "PYTHONPATH": path}})
    sys.path.insert(0, str(helpers))  # this process imports it too (functions travel to workers by reference)
    yield
    sys.path.remove(str(helpers))
    ray.shutdown()


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return toy_source(tmp_path_factory.mktemp("ray_src") / "src")


def _run(source, output, executor: str, workers: int) -> RunConfig:
    return RunConfig(source=str(source), output=str(output), num_demos=3, max_attempts=4, shard_size=2,
                     generation=GenerationConfig(task="toy_reach", seed=11, cameras=False), workers=workers,
                     show_progress=False, executor=executor)


def test_ray_executor_gives_the_local_dataset(local_ray, source, tmp_path):
    local = generate(_run(source, tmp_path / "local", "local", 0))
    remote = generate(_run(source, tmp_path / "ray", "ray", 1))
    assert local["num_success"] == remote["num_success"] == 3
    cols = ["action", "observation.state", "datagen.scene_seed", "episode_index"]
    a, b = read_frames(tmp_path / "local", cols), read_frames(tmp_path / "ray", cols)
    for key in cols:
        np.testing.assert_array_equal(a[key], b[key])
    assert read_provenance(tmp_path / "local") == read_provenance(tmp_path / "ray")


def test_a_killed_worker_is_retried_and_nothing_is_duplicated_or_lost(local_ray, source, tmp_path):
    from ray_fault_helper import run_shard_dying_once

    cfg = GenerationConfig(task="toy_reach", seed=5, cameras=False)
    jobs = {name: ShardJob(0, 0, 3, cfg, str(source), str(tmp_path / name), False) for name in ("ray", "inline")}
    marker = tmp_path / "killed_once"
    ex = RayExecutor(1)
    ch_queue, ch_stop, channels = ex.channels()
    try:
        rec = ex.submit(run_shard_dying_once, jobs["ray"], ch_queue, ch_stop, str(marker)).result(timeout=600)
    finally:
        ex.shutdown()
        channels.shutdown()
    assert marker.exists()  # the first try did die
    want = run_shard(jobs["inline"])
    assert [a["attempt"] for a in rec["attempts"]] == [0, 1, 2] == [a["attempt"] for a in want["attempts"]]
    assert rec["num_success"] == want["num_success"]
    shard = tmp_path / "ray" / "shards" / "shard-000000"
    assert not (tmp_path / "ray" / "shards" / "shard-000000.partial").exists()
    got = read_frames(shard, ["action", "episode_index"])
    ref = read_frames(tmp_path / "inline" / "shards" / "shard-000000", ["action", "episode_index"])
    np.testing.assert_array_equal(got["action"], ref["action"])
    np.testing.assert_array_equal(got["episode_index"], ref["episode_index"])
    assert [r["seed"] for r in read_provenance(shard)] == [a["seed"] for a in want["attempts"] if a["success"]]
    assert json.loads((tmp_path / "ray" / "shards" / "shard-000000.json").read_text())["num_success"] == \
        want["num_success"]
