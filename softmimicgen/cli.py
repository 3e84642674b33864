"""``softmimicgen`` command line: demo, record-source, annotate, generate, render, info, push, pull,
registration-demo.

Every command accepts ``--flag=value``. ``generate`` is parsed with draccus from
:class:`softmimicgen.config.GenerateConfig`: every field is a flag (nested ones dotted:
``--registration.tps.bend_coef=1e-4``), ``--config=NAME_OR_FILE.yaml`` reads the same keys from a shipped preset or a
YAML file, and flags on the command line win.

Grasp modes: ``record-source --grasp_mode=attach|pinch`` (default: the task's own) stores the mode with the source;
``generate`` uses the source's mode, and ``generate --grasp_mode=M`` on a source recorded with another mode is refused
(exit status 2, nothing written).

Exit status: 0 done (``generate``: all ``--num_demos`` made, or already complete); 2 bad input, one line on stderr,
nothing written; 1 a failure after the start (disk full, nothing succeeded), one line on stderr; 3 ``generate``
stopped by its budget (``--max_attempts`` or ``--time_limit_s``) with fewer demos than asked, the dataset holds those
made; 130 interrupted (rerun the same command to resume).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

if sys.argv[1:2] not in (["push"], ["pull"]):  # the Hub commands need the network; everything else is offline
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("SVT_LOG", "1")


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false, got {text!r}")


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r} ({e.msg})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_BUDGET, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


class UsageError(ValueError):
    """Bad command-line input (one line, exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): ``softmimicgen <command>: error: ...``, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="softmimicgen", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="the main job: record a rope demo, generate a small dataset, show the result")
    d.add_argument("--output", default="outputs/demo")
    d.add_argument("--task", default="franka_rope")
    d.add_argument("--num_demos", type=int, default=20)
    d.add_argument("--max_attempts", type=int, default=40)
    d.add_argument("--workers", type=int, default=2)
    d.add_argument("--cameras", type=_bool, default=True)
    d.add_argument("--seed", type=int, default=0)

    r = sub.add_parser("record-source", help="record scripted source demos (distribution D) as a LeRobotDataset")
    r.add_argument("--task", required=True)
    r.add_argument("--output", required=True)
    r.add_argument("--num_demos", type=int, default=3)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--cameras", type=_bool, default=True)
    r.add_argument("--image_size", type=int, default=84)
    r.add_argument("--action_space", choices=("eef", "joint"), default="eef",
                   help="eef: absolute end-effector poses (default); joint: the IK's joint-position targets")
    r.add_argument("--grasp_mode", choices=("attach", "pinch"), default=None,
                   help="attach: attach-on-close; pinch: physical friction grasp (default: the task's own); stored "
                        "with the dataset, and `generate` uses the same")
    r.add_argument("--task_kwargs", type=_json_object, default=None,
                   help='JSON task constructor kwargs, e.g. \'{"settle": "creep"}\' (franka_jenga\'s demonstrator); '
                        "stored with the dataset")
    r.add_argument("--overwrite", action="store_true")

    a = sub.add_parser("annotate", help="store hand-given subtask boundaries with a source dataset")
    a.add_argument("--source", required=True)
    a.add_argument("--boundaries", required=True, help="EPISODE:B1,B2;... e.g. 0:40,90;1:35,80")
    a.add_argument("--arm", default=None, help="arm name (default: the task's only arm)")

    sub.add_parser("generate", add_help=False,
                   help="generate demos from a source dataset (flags: `softmimicgen generate --help`)")

    v = sub.add_parser("render", help="render a task's scene to PNG (and its scripted demo to MP4)")
    v.add_argument("--task", required=True)
    v.add_argument("--output", required=True, help="PNG path; with --video also writes the .mp4 next to it")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument("--video", action="store_true")

    i = sub.add_parser("info", help="summarise a dataset: episodes, provenance, stats")
    i.add_argument("--dataset", required=True)

    e = sub.add_parser("strip-datagen", help="copy a dataset without its datagen.* columns (faster training)")
    e.add_argument("--dataset", required=True)
    e.add_argument("--output", required=True)
    e.add_argument("--overwrite", action="store_true")

    h = sub.add_parser("push", help="publish a dataset to the Hugging Face Hub")
    h.add_argument("--dataset", required=True)
    h.add_argument("--repo_id", required=True)
    h.add_argument("--private", action="store_true")
    h.add_argument("--license", default="apache-2.0", help="licence id for the dataset card (e.g. cc-by-4.0)")
    h.add_argument("--dry_run", action="store_true", help="print the dataset card and the file list; no upload")

    pl = sub.add_parser("pull", help="download a dataset from the Hugging Face Hub (the v3.0 tag by default)")
    pl.add_argument("--repo_id", required=True)
    pl.add_argument("--output", required=True)
    pl.add_argument("--revision", default=None, help="branch, tag or commit (default: the codebase tag v3.0)")
    pl.add_argument("--overwrite", action="store_true")

    gl = sub.add_parser("gallery", help="video: the source demo beside a grid of generated episodes (seed, cost)")
    gl.add_argument("--dataset", required=True)
    gl.add_argument("--episodes", default=None, help="comma-separated episode indices (default: 6 spread out)")
    gl.add_argument("--output", default=None, help="mp4 path (default: <dataset>_gallery.mp4 next to the dataset)")
    gl.add_argument("--source", default=None, help="source dataset (default: the one the run read)")

    x = sub.add_parser("registration-demo", help="warp a trajectory onto a deformed towel; writes a picture")
    x.add_argument("--output", default="outputs/registration_demo")

    t = sub.add_parser("train", help="train a policy (lerobot's, in-memory data: fast on CPU); lerobot checkpoints")
    from softmimicgen.train_cli import add_train_arguments

    add_train_arguments(t)
    return p


def _bool_fields(cls: type) -> set[str]:
    import dataclasses

    return {f.name for f in dataclasses.fields(cls) if f.type in (bool, "bool")}


def parse_generate(argv: list[str]):
    """``generate`` flags -> :class:`GenerateConfig` with draccus (defaults <- ``--config`` YAML <- flags).

    A bare boolean flag (``--overwrite``) means ``--overwrite=true``. Any parse or validation failure is one
    :class:`UsageError` line that names the flag or the file.
    """
    import draccus
    from draccus.utils import DraccusException

    from softmimicgen.config import ConfigError, GenerateConfig, resolve_config_path

    args: list[str] = []
    config_path: Path | None = None
    bools = _bool_fields(GenerateConfig)
    for arg in argv:
        key, eq, value = arg.partition("=")
        if key == "--config":
            if not eq or not value:
                raise UsageError("generate: --config needs a value: --config=PRESET or --config=FILE.yaml")
            config_path = resolve_config_path(value)
        elif key == "--config_path":
            raise UsageError("generate: use --config=PRESET_OR_FILE")
        elif not eq and key.startswith("--") and key[2:] in bools:
            args.append(f"{key}=true")
        else:
            args.append(arg)
    if config_path is not None:
        _check_yaml(config_path)
    try:
        cfg = draccus.parse(GenerateConfig, config_path=config_path, args=args, exit_on_error=False,
                            prog="softmimicgen generate")
    except (DraccusException, argparse.ArgumentError, TypeError, ValueError) as e:
        cause = _root_cause(e)
        if isinstance(cause, ConfigError):
            raise cause from None
        where = f" (in {config_path})" if config_path is not None else ""
        text = _one_line(e)
        if cause is not e and _one_line(cause) not in text:
            text += f": {_one_line(cause)}"
        raise UsageError(f"generate: {text}{where}") from None
    return cfg, config_path


def _check_yaml(path: Path) -> None:
    """The ``--config`` file is a YAML mapping (one-line error naming the file otherwise)."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"--config {path}: cannot read it ({e})") from None
    except yaml.YAMLError as e:
        raise UsageError(f"--config {path}: not valid YAML ({_one_line(e)})") from None
    if data is not None and not isinstance(data, dict):
        raise UsageError(f"--config {path}: expected a mapping of flag names to values, got {type(data).__name__}")


def _root_cause(e: BaseException) -> BaseException:
    """The innermost exception (draccus wraps the dataclass's own ConfigError)."""
    from softmimicgen.config import ConfigError

    while True:
        if isinstance(e, ConfigError):
            return e
        nxt = e.__cause__ or e.__context__
        if nxt is None:
            return e
        e = nxt


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def cmd_generate(argv: list[str]) -> int:
    from softmimicgen.run import AlreadyComplete, RunConfig, generate
    from softmimicgen.stats import format_summary

    cfg, config_path = parse_generate(argv)
    run = RunConfig(source=cfg.source, output=cfg.output, generation=cfg.generation(), num_demos=cfg.num_demos,
                    max_attempts=cfg.max_attempts, workers=cfg.resolved_workers(), shard_size=cfg.shard_size,
                    time_limit_s=cfg.time_limit_s, save_failures=cfg.save_failures, overwrite=cfg.overwrite,
                    keep_work=cfg.keep_work, inputs=(str(config_path),) if config_path else (),
                    executor=cfg.executor, ray_address=cfg.ray_address)
    try:
        stats = generate(run)
    except AlreadyComplete as done:
        stats = done.stats
        print(f"{run.output} is already complete for this command: {stats['num_success']} demos; nothing to do")
        return EXIT_OK if stats.get("complete") else EXIT_BUDGET
    print(format_summary(stats))
    print(f"dataset: {run.output}  (stats: {run.output}/stats.json, picture: {run.output}/stats.png)")
    if stats.get("complete"):
        return EXIT_OK
    why = {"time_limit": f"--time_limit_s={run.time_limit_s} reached"}.get(
        stats.get("stop_reason", ""), f"--max_attempts={run.max_attempts} used up")
    print(f"budget exhausted: made {stats['num_success']} of {run.num_demos} demos ({why}); {run.output} holds "
          "those", file=sys.stderr)
    return EXIT_BUDGET


def cmd_record(args: argparse.Namespace) -> int:
    from softmimicgen.recording import record_source

    res = record_source(args.task, args.output, num_demos=args.num_demos, seed=args.seed, cameras=args.cameras,
                        image_size=args.image_size, overwrite=args.overwrite, action_space=args.action_space,
                        grasp_mode=args.grasp_mode, task_kwargs=args.task_kwargs)
    skipped = f" (skipped failed seeds {res.failed_seeds})" if res.failed_seeds else ""
    print(f"recorded {res.num_demos} source demos of {args.task} in {res.wall_s:.1f} s -> {res.output}{skipped}")
    return 0


def cmd_annotate(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import read_sidecar
    from softmimicgen.sim.registry import make_task
    from softmimicgen.source import annotate, parse_boundaries

    task = read_sidecar(args.source)["task"]
    env = make_task(task, cameras=())
    arm = args.arm or env.arms[0]
    sidecar = annotate(args.source, env.task_spec, arm, parse_boundaries(args.boundaries))
    print(f"stored boundaries for arm {arm!r}: {sidecar['annotations'][arm]}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import check_output_location
    from softmimicgen.sim.registry import task_class
    from softmimicgen.sim.render_tools import render_demo_video, render_task_image

    out = Path(args.output)
    task_class(args.task)  # unknown task: one line before anything is written
    check_output_location(out, kind="file")
    if args.video:
        check_output_location(out.with_suffix(".mp4"), kind="file")
    out.parent.mkdir(parents=True, exist_ok=True)
    render_task_image(args.task, out, seed=args.seed)
    print(f"wrote {out}")
    if args.video:
        mp4 = out.with_suffix(".mp4")
        render_demo_video(args.task, mp4, seed=args.seed)
        print(f"wrote {mp4}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import check_dataset, read_provenance, read_sidecar

    info = check_dataset(args.dataset)
    side = read_sidecar(args.dataset)
    print(f"{args.dataset}: task {side.get('task')}, {info['total_episodes']} episodes, {info['total_frames']} frames,"
          f" {info['fps']} fps, kind {side.get('kind')}")
    try:
        prov = read_provenance(args.dataset)
    except ValueError:
        prov = []
    for row in prov[:10]:
        print("  ", json.dumps({k: row.get(k) for k in ("episode_index", "seed", "source_episodes",
                                                         "registration_costs")}))
    if len(prov) > 10:
        print(f"   ... {len(prov) - 10} more")
    stats = Path(args.dataset) / "stats.json"
    if stats.is_file():
        from softmimicgen.stats import format_summary

        try:
            print(format_summary(json.loads(stats.read_text())))
        except (ValueError, KeyError, TypeError) as e:
            raise UsageError(f"{stats} is corrupt ({_one_line(e)})") from None
    return 0


def cmd_strip(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import strip_datagen

    print(f"wrote {strip_datagen(args.dataset, args.output, overwrite=args.overwrite)}")
    return 0


def cmd_push(args: argparse.Namespace) -> int:
    from softmimicgen.hub import describe_push, push_dataset

    result = push_dataset(args.dataset, args.repo_id, private=args.private, license=args.license,
                          dry_run=args.dry_run)
    if args.dry_run:
        print(result.card)
        print(f"dry run: would upload {len(result.uploaded)} files to {args.repo_id} and tag {result.tag}")
        return 0
    print(describe_push(result))
    return 0


def cmd_pull(args: argparse.Namespace) -> int:
    from softmimicgen.hub import pull_dataset

    out = pull_dataset(args.repo_id, args.output, revision=args.revision, overwrite=args.overwrite)
    print(f"pulled {args.repo_id} -> {out}")
    return 0


def cmd_gallery(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import check_no_overlap
    from softmimicgen.gallery import write_gallery

    try:
        episodes = [int(e) for e in args.episodes.split(",") if e.strip()] if args.episodes else None
    except ValueError:
        raise UsageError(f"--episodes must be comma-separated integers, got {args.episodes!r}") from None
    if args.output:
        check_no_overlap({"--dataset": args.dataset, "--source": args.source}, {"--output": args.output})
    print(f"wrote {write_gallery(args.dataset, args.output, episodes=episodes, source=args.source)}")
    return 0


def cmd_registration_demo(args: argparse.Namespace) -> int:
    from softmimicgen.registration_demo import run_registration_demo

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    result = run_registration_demo(out)
    print(json.dumps({k: v for k, v in result.items() if isinstance(v, (int, float, str))}, indent=1))
    return 0


def cmd_train(args: argparse.Namespace) -> int:
    """``softmimicgen train``: see :mod:`softmimicgen.train_cli`."""
    from softmimicgen.train_cli import cmd_train as run

    return run(args)


def cmd_demo(args: argparse.Namespace) -> int:
    """Record one source demo, generate a small dataset with the workers, print the summary, write pictures."""
    import shutil

    from softmimicgen.config import GenerationConfig
    from softmimicgen.datasets import check_output_location
    from softmimicgen.recording import record_source
    from softmimicgen.run import RunConfig, generate
    from softmimicgen.stats import format_summary

    out = Path(args.output)
    check_output_location(out)
    out.mkdir(parents=True, exist_ok=True)
    source = out / "source"
    if not source.exists():
        res = record_source(args.task, source, num_demos=1, seed=args.seed, cameras=args.cameras)
        print(f"[1/3] recorded {res.num_demos} source demo of {args.task} in {res.wall_s:.1f} s -> {source}")
    else:
        print(f"[1/3] using the source demo in {source}")
    generated = out / "generated"
    if generated.exists():
        shutil.rmtree(generated)  # the demo is idempotent: regenerate every time
    run = RunConfig(source=str(source), output=str(generated),
                    generation=GenerationConfig(task=args.task, mode="soft", seed=args.seed, cameras=args.cameras),
                    num_demos=args.num_demos, max_attempts=args.max_attempts, workers=args.workers, overwrite=True)
    print(f"[2/3] generating {args.num_demos} demos (at most {args.max_attempts} attempts, {args.workers} workers)")
    stats = generate(run)
    print(format_summary(stats))
    print("[3/3] pictures")
    try:
        from softmimicgen.sim.render_tools import render_task_image

        render_task_image(args.task, out / f"{args.task}.png", seed=args.seed)
        print(f"  scene: {out / f'{args.task}.png'}")
    except ImportError:
        pass
    print(f"  generation statistics: {generated / 'stats.png'}")
    if (generated / "gallery.mp4").is_file():
        print(f"  gallery (source demo beside generated episodes, seed and registration cost): "
              f"{generated / 'gallery.mp4'}")
    from softmimicgen.registration_demo import run_registration_demo

    run_registration_demo(out)
    print(f"  registration (source vs deformed towel, warped gripper frames): {out / 'registration_demo.png'}")
    print(f"dataset: {generated} ({stats['num_success']} episodes) - load it with "
          f"LeRobotDataset('local/generated', root='{generated}')")
    return 0


COMMANDS = {
    "demo": cmd_demo,
    "record-source": cmd_record,
    "annotate": cmd_annotate,
    "generate": cmd_generate,
    "render": cmd_render,
    "info": cmd_info,
    "strip-datagen": cmd_strip,
    "push": cmd_push,
    "pull": cmd_pull,
    "gallery": cmd_gallery,
    "registration-demo": cmd_registration_demo,
    "train": cmd_train,
}


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns the exit status (see the module docstring). Errors are one line on stderr."""
    import signal

    from softmimicgen.datasets import DatasetError
    from softmimicgen.run import GenerationError

    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C works even if started with SIGINT ignored
    argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    _quiet_libraries()
    try:
        if argv[:1] == ["generate"]:
            return cmd_generate(argv[1:])
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print("\ninterrupted: finished shards are kept; rerun the same command to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    except GenerationError as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return EXIT_FAILED
    except (UsageError, DatasetError, ValueError, FileNotFoundError) as e:
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return EXIT_USAGE
    except (RuntimeError, OSError) as e:
        from softmimicgen.run import _os_error

        print(f"error: {_os_error(e) if isinstance(e, OSError) else _one_line(e)}", file=sys.stderr)
        return EXIT_FAILED


def _quiet_libraries() -> None:
    """A successful run prints a progress bar and a summary: silence libraries' informational noise."""
    import warnings

    warnings.filterwarnings("ignore", message=".*torchcodec.*")
    # lerobot logs "torchcodec is installed but cannot be loaded" with the whole traceback from import_utils
    for name in ("torchcodec", "lerobot.utils.import_utils"):
        logging.getLogger(name).setLevel(logging.ERROR)


if __name__ == "__main__":
    sys.exit(main())
