"""``softmimicgen push`` / ``pull`` up to the Hub client boundary, without a network: a fake ``HfApi`` records the
calls and keeps the committed files; everything else (card, file list, tags, token handling) is the real path."""

from __future__ import annotations

import shutil
from pathlib import Path
from types import SimpleNamespace

import huggingface_hub.constants as hub_constants
import pytest
from _toy_data import toy_generated, toy_source

from softmimicgen import cli, hub
from softmimicgen.card import wilson_interval
from softmimicgen.datasets import check_dataset, read_provenance

SECRET = "hf_ThisIsNotARealTokenButMustNeverBePrinted"


class FakeHfApi:
    """Records every call; ``create_commit`` applies add/delete operations to an in-memory repo."""

    def __init__(self, fail_on: str | None = None) -> None:
        self.calls: list[tuple[str, dict]] = []
        self.files: dict[str, bytes] = {}
        self.tags: dict[str, str] = {}
        self.commits = 0
        self.fail_on = fail_on

    def _call(self, name: str, **kw) -> None:
        self.calls.append((name, kw))
        if name == self.fail_on:
            raise ConnectionError(f"connection reset while sending Authorization: Bearer {kw.get('token')}")

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def whoami(self, token=None):
        self._call("whoami", token=token)
        return {"name": "tester"}

    def create_repo(self, repo_id, **kw):
        self._call("create_repo", repo_id=repo_id, **kw)

    def list_repo_files(self, repo_id, **kw):
        self._call("list_repo_files", repo_id=repo_id, **kw)
        return sorted(self.files) + ([".gitattributes"] if self.files else [])

    def create_commit(self, repo_id, operations, **kw):
        ops = list(operations)
        self._call("create_commit", repo_id=repo_id, operations=ops, **kw)
        for op in ops:
            if type(op).__name__ == "CommitOperationDelete":
                self.files.pop(op.path_in_repo)
            else:
                src = op.path_or_fileobj
                self.files[op.path_in_repo] = src if isinstance(src, bytes) else Path(src).read_bytes()
        self.commits += 1
        return SimpleNamespace(oid=f"commit{self.commits:04d}")

    def list_repo_refs(self, repo_id, **kw):
        self._call("list_repo_refs", repo_id=repo_id, **kw)
        return SimpleNamespace(tags=[SimpleNamespace(name=t) for t in self.tags])

    def delete_tag(self, repo_id, *, tag, **kw):
        self._call("delete_tag", repo_id=repo_id, tag=tag, **kw)
        del self.tags[tag]

    def create_tag(self, repo_id, *, tag, revision=None, **kw):
        self._call("create_tag", repo_id=repo_id, tag=tag, revision=revision, **kw)
        assert tag not in self.tags, "create_tag on an existing tag fails on the Hub"
        self.tags[tag] = revision

    def snapshot_download(self, repo_id, *, revision=None, local_dir=None, **kw):
        self._call("snapshot_download", repo_id=repo_id, revision=revision, local_dir=local_dir, **kw)
        assert revision in self.tags
        for rel, data in self.files.items():
            path = Path(local_dir) / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        (Path(local_dir) / ".cache" / "huggingface").mkdir(parents=True, exist_ok=True)
        return local_dir


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hub")
    return toy_generated(toy_source(tmp / "src"), tmp / "gen", num_demos=3)


@pytest.fixture
def online(monkeypatch):
    """The Hub reachable (the fake) with a token in the environment; no stored login is read."""
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_TOKEN", SECRET)
    api = FakeHfApi()
    monkeypatch.setattr(hub, "_default_api", lambda: api)
    return api


def test_push_uploads_files_card_and_tag_in_one_commit(dataset, online):
    res = hub.push_dataset(dataset, "tester/toy")
    assert online.names() == ["whoami", "create_repo", "list_repo_files", "create_commit", "list_repo_refs",
                              "create_tag"]
    assert dict(online.calls)["create_repo"]["repo_type"] == "dataset"
    assert all(kw.get("token") == SECRET for _, kw in online.calls)
    files = set(online.files)
    assert {"README.md", "meta/info.json", "meta/softmimicgen.json", "stats.json", "stats.png"} <= files
    assert any(f.startswith("data/") for f in files) and not any(".partial" in f or f.endswith(".lock") for f in files)
    assert online.tags == {"v3.0": res.commit}
    card = online.files["README.md"].decode()
    stats_line = "3/3 = 100.0%"
    for needle in ("license: apache-2.0", "- robotics", "- LeRobot", "`toy_reach`", "`soft`", "source demos",
                   "attempts", stats_line, "Wilson", "No failed attempt", "Registration cost", "`arm/reach`",
                   "generator version", "config hash", "![generation statistics](stats.png)",
                   'LeRobotDataset("tester/toy")', "## Licence", "D'"):
        assert needle in card, needle


def test_repush_regenerates_the_card_moves_the_tag_and_drops_stale_files(dataset, online, tmp_path):
    hub.push_dataset(dataset, "tester/toy")
    online.files["data/chunk-009/file-009.parquet"] = b"stale"  # a file the new version no longer has
    copy = tmp_path / "gen"
    shutil.copytree(dataset, copy)
    import json

    stats = json.loads((copy / "stats.json").read_text())
    stats.update(num_attempts=5, failures_by_reason={"grasp_missed": 2})
    (copy / "stats.json").write_text(json.dumps(stats))
    res = hub.push_dataset(copy, "tester/toy", license="cc-by-4.0")
    assert online.names().count("delete_tag") == 1 and online.tags == {"v3.0": res.commit} == {"v3.0": "commit0002"}
    assert "data/chunk-009/file-009.parquet" in res.deleted and "data/chunk-009/file-009.parquet" not in online.files
    card = online.files["README.md"].decode()
    assert "3/5 = 60.0%" in card and "`grasp_missed` | 2" in card and "license: cc-by-4.0" in card


def test_pull_gives_a_complete_dataset_that_serves_as_a_source(dataset, online, tmp_path):
    hub.push_dataset(dataset, "tester/toy")
    out = hub.pull_dataset("tester/toy", tmp_path / "pulled")
    assert dict(online.calls)["snapshot_download"]["revision"] == "v3.0"
    assert check_dataset(out)["total_episodes"] == 3 and not (out / ".cache").exists()
    assert read_provenance(out) == read_provenance(dataset)
    from softmimicgen.sim.registry import make_task

    from softmimicgen.source import load_source

    assert len(load_source(out, "toy_reach", make_task("toy_reach").task_spec).episodes) == 3
    ds = hub.load_dataset("tester/toy", root=out)
    assert ds.meta.total_episodes == 3


def test_cli_push_never_prints_the_token_and_a_failure_is_one_line(dataset, online, monkeypatch, capsys):
    assert cli.main(["push", f"--dataset={dataset}", "--repo_id=tester/toy"]) == 0
    out = capsys.readouterr()
    assert SECRET not in out.out + out.err and "tester/toy" in out.out
    failing = FakeHfApi(fail_on="create_commit")
    monkeypatch.setattr(hub, "_default_api", lambda: failing)
    assert cli.main(["push", f"--dataset={dataset}", "--repo_id=tester/toy"]) == 1
    out = capsys.readouterr()
    assert SECRET not in out.out + out.err and "***" in out.err
    assert len(out.err.strip().splitlines()) == 1 and failing.files == {} and failing.tags == {}


def test_missing_token_or_offline_is_one_line_and_uploads_nothing(dataset, online, monkeypatch, capsys, tmp_path):
    monkeypatch.delenv("HF_TOKEN")
    monkeypatch.setattr(hub_constants, "HF_TOKEN_PATH", str(tmp_path / "no_token"))
    assert cli.main(["push", f"--dataset={dataset}", "--repo_id=tester/toy"]) == 1
    err = capsys.readouterr().err.strip()
    assert "no Hugging Face token" in err and len(err.splitlines()) == 1
    monkeypatch.setenv("HF_TOKEN", SECRET)
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", True)
    assert cli.main(["push", f"--dataset={dataset}", "--repo_id=tester/toy"]) == 1
    err = capsys.readouterr().err.strip()
    assert "offline" in err and len(err.splitlines()) == 1
    assert cli.main(["pull", "--repo_id=tester/toy", f"--output={tmp_path / 'p'}"]) == 1
    assert online.calls == [] and not (tmp_path / "p").exists()


def test_dry_run_prints_the_card_without_any_hub_call(dataset, online, capsys):
    assert cli.main(["push", f"--dataset={dataset}", "--repo_id=tester/toy", "--dry_run"]) == 0
    assert "# tester/toy" in capsys.readouterr().out and online.calls == []


def test_wilson_interval():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and 0.25 < hi < 0.35
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)
