"""Publish and fetch SoftMimicGen datasets on the Hugging Face Hub.

``push_dataset`` uploads a complete dataset in **one commit** (files, the regenerated dataset card ``README.md``,
and deletions of remote files the new version no longer has), then moves the codebase-version tag (``v3.0``, what
``LeRobotDataset(repo_id)`` reads) to that commit. A stale tag would make lerobot read an older snapshot without a
warning, so the tag is deleted and re-created on every push.

Before anything is created on the Hub it checks, with one-line :class:`HubError` messages: the dataset is complete,
the machine is not in offline mode (``HF_HUB_OFFLINE``), a token exists (``HF_TOKEN`` or ``hf auth login``), and the
token works (``whoami``). A failure after that (network) leaves at most an empty repository: a Hub commit is atomic,
so a push never leaves half a dataset behind. The token is never printed, logged or put into an error message.

``pull_dataset`` downloads the tagged snapshot into ``<output>.partial`` and renames it when it is a complete
dataset, so a generated dataset from the Hub can serve as a source again (its ``datagen.*`` columns and provenance
come along).

Every Hub call goes through one ``api`` object (``huggingface_hub.HfApi`` by default); tests pass a fake one that
records the calls, so everything up to the client boundary runs for real without a network.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from softmimicgen.card import DEFAULT_LICENSE, dataset_card
from softmimicgen.datasets import (
    DatasetError,
    _check_files,
    check_dataset,
    check_output_location,
    partial_path,
)

#: local files that never go to the Hub (locks, temporary files, a local card we replace)
_SKIP_NAMES = {".lock", "README.md"}
_SKIP_SUFFIXES = (".tmp", ".partial")


class HubError(RuntimeError):
    """A push or pull that cannot happen or failed (one line, never containing the token)."""


@dataclass
class PushResult:
    """What a push did: the repo, the commit the tag points at, the files uploaded and deleted, the tag."""

    repo_id: str
    commit: str | None
    tag: str
    uploaded: list[str] = field(default_factory=list)
    deleted: list[str] = field(default_factory=list)
    card: str = ""


def _offline() -> bool:
    from huggingface_hub import constants

    return bool(constants.is_offline_mode())


def resolve_token(token: str | None = None) -> str | None:
    """The token to use: the argument, else ``HF_TOKEN`` / the stored login (``huggingface_hub.get_token``)."""
    if token:
        return token
    from huggingface_hub import get_token

    return get_token()


def _scrub(text: str, token: str | None) -> str:
    """One line, with the token (if it appears at all) replaced by ``***``."""
    line = " ".join(str(text).split())
    return line.replace(token, "***") if token else line


def upload_files(root: Path) -> list[str]:
    """Relative paths (POSIX) of the files of ``root`` that a push uploads, sorted."""
    out = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if not path.is_file() or path.is_symlink():
            continue
        if rel.parts[0].startswith(".") or path.name in _SKIP_NAMES or path.name.endswith(_SKIP_SUFFIXES):
            continue
        out.append(rel.as_posix())
    return out


def _default_api():
    from huggingface_hub import HfApi

    return HfApi()


def _preflight(api: Any, token: str | None, what: str, need_token: bool) -> None:
    if _offline():
        raise HubError(f"cannot {what}: offline mode (HF_HUB_OFFLINE is set); unset it (HF_HUB_OFFLINE=0) to reach "
                       "the Hub")
    if need_token and not token:
        raise HubError(f"cannot {what}: no Hugging Face token (set HF_TOKEN or run `hf auth login`)")
    if need_token:
        try:
            api.whoami(token=token)
        except Exception as e:  # noqa: BLE001 - any client/network failure means the same to the user
            raise HubError(f"cannot {what}: the Hub did not accept the token or is unreachable "
                           f"({type(e).__name__}: {_scrub(e, token)[:200]})") from None


def push_dataset(root: str | Path, repo_id: str, *, private: bool = False, license: str = DEFAULT_LICENSE,
                 token: str | None = None, api: Any = None, dry_run: bool = False,
                 commit_message: str | None = None) -> PushResult:
    """Upload the dataset at ``root`` to ``repo_id`` (a dataset repo) with a regenerated card and the codebase tag.

    Args:
        root: a complete LeRobotDataset on disk (checked first).
        repo_id: ``user/name``.
        private: create the repository private (an existing repository keeps its visibility).
        license: the card's licence (SPDX-like id as the Hub uses, e.g. ``apache-2.0``, ``cc-by-4.0``).
        token: a Hub token; default: ``HF_TOKEN`` or the stored login. Never printed.
        api: the Hub client (``huggingface_hub.HfApi()`` by default; any object with the same methods).
        dry_run: build the card and the file list only; no Hub call.
    Returns:
        :class:`PushResult`. Raises :class:`HubError` / :class:`DatasetError` (one line) on failure.
    """
    root = Path(root)
    info = check_dataset(root)
    if "/" not in repo_id or repo_id.count("/") != 1 or not all(repo_id.split("/")):
        raise HubError(f"--repo_id {repo_id!r} must be 'user/name'")
    tag = str(info.get("codebase_version") or "v3.0")
    card = dataset_card(root, repo_id, license=license)
    files = upload_files(root)
    result = PushResult(repo_id=repo_id, commit=None, tag=tag, uploaded=files + ["README.md"], card=card)
    if dry_run:
        return result
    api = api if api is not None else _default_api()
    token = resolve_token(token)
    _preflight(api, token, f"push to {repo_id}", need_token=True)
    from huggingface_hub import CommitOperationAdd, CommitOperationDelete

    try:
        api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True, token=token)
        remote = set(api.list_repo_files(repo_id, repo_type="dataset", token=token))
        stale = sorted(remote - set(result.uploaded) - {".gitattributes"})
        ops: list[Any] = [CommitOperationAdd(path_in_repo=f, path_or_fileobj=str(root / f)) for f in files]
        ops.append(CommitOperationAdd(path_in_repo="README.md", path_or_fileobj=card.encode()))
        ops += [CommitOperationDelete(path_in_repo=f) for f in stale]
        commit = api.create_commit(repo_id, operations=ops, repo_type="dataset", token=token,
                                   commit_message=commit_message or f"softmimicgen push ({len(files)} files)")
        oid = getattr(commit, "oid", None)
        refs = api.list_repo_refs(repo_id, repo_type="dataset", token=token)
        if any(getattr(t, "name", None) == tag for t in getattr(refs, "tags", []) or []):
            api.delete_tag(repo_id, tag=tag, repo_type="dataset", token=token)
        api.create_tag(repo_id, tag=tag, revision=oid, repo_type="dataset", token=token)
    except HubError:
        raise
    except Exception as e:  # noqa: BLE001 - network/client failures become one line without the token
        raise HubError(f"push to {repo_id} failed ({type(e).__name__}: {_scrub(e, token)[:300]}); nothing was "
                       "committed unless the tag step failed (then rerun the push)") from None
    result.commit, result.deleted = oid, stale
    return result


def pull_dataset(repo_id: str, output: str | Path, *, revision: str | None = None, token: str | None = None,
                 api: Any = None, overwrite: bool = False) -> Path:
    """Download ``repo_id`` (default revision: the codebase tag ``v3.0`` that lerobot reads) into ``output``.

    The files land in ``<output>.partial`` and appear at ``output`` only once they form a complete dataset.
    """
    output = Path(output)
    check_output_location(output)
    if output.exists() and not overwrite:
        raise DatasetError(f"output {output} already exists (pass --overwrite to replace it)")
    api = api if api is not None else _default_api()
    token = resolve_token(token)
    _preflight(api, token, f"pull {repo_id}", need_token=False)
    from lerobot.datasets.dataset_metadata import CODEBASE_VERSION

    revision = revision or CODEBASE_VERSION
    partial = partial_path(output)
    if partial.exists():
        shutil.rmtree(partial)
    try:
        api.snapshot_download(repo_id, repo_type="dataset", revision=revision, local_dir=str(partial),
                              token=token or None)
        shutil.rmtree(partial / ".cache", ignore_errors=True)  # huggingface_hub's local_dir bookkeeping
        _check_files(partial)
    except DatasetError as e:
        shutil.rmtree(partial, ignore_errors=True)
        raise DatasetError(f"{repo_id}@{revision} is not a complete LeRobotDataset: {e}") from None
    except BaseException as e:
        shutil.rmtree(partial, ignore_errors=True)
        if isinstance(e, Exception):
            raise HubError(f"pull {repo_id}@{revision} failed ({type(e).__name__}: {_scrub(e, token)[:300]})") \
                from None
        raise
    if output.exists():
        shutil.rmtree(output)
    os.replace(partial, output)
    return output


def load_dataset(repo_id: str, root: str | Path | None = None, **kwargs: Any):
    """``LeRobotDataset(repo_id, root=root)``: from disk when ``root`` holds it, else from the Hub (tag v3.0)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from softmimicgen.datasets import VIDEO_BACKEND

    return LeRobotDataset(repo_id, root=root, video_backend=kwargs.pop("video_backend", VIDEO_BACKEND), **kwargs)


def describe_push(result: PushResult) -> str:
    """A short summary line for the CLI (no token, no local paths)."""
    extra = f", removed {len(result.deleted)} stale file(s)" if result.deleted else ""
    return (f"pushed {len(result.uploaded)} files to https://huggingface.co/datasets/{result.repo_id} "
            f"(tag {result.tag} -> {str(result.commit)[:12]}{extra})")

