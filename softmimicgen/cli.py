"""``softmimicgen`` command line: demo, record-source, annotate, generate, render, info, push, registration-demo.

Every command accepts ``--flag=value``. ``generate`` also reads ``--config=FILE.yaml`` (keys = flag names without the
dashes); flags on the command line win. Errors on bad input are one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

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


def _task_kwargs(text: str | None) -> dict[str, Any]:
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"--task_kwargs must be a JSON object, got {text!r}") from e
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"--task_kwargs must be a JSON object, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="softmimicgen", description=__doc__.splitlines()[0])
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
    r.add_argument("--overwrite", action="store_true")

    a = sub.add_parser("annotate", help="store hand-given subtask boundaries with a source dataset")
    a.add_argument("--source", required=True)
    a.add_argument("--boundaries", required=True, help="EPISODE:B1,B2;... e.g. 0:40,90;1:35,80")
    a.add_argument("--arm", default=None, help="arm name (default: the task's only arm)")

    g = sub.add_parser("generate", help="generate demos from a source dataset")
    g.add_argument("--config", default=None, help="YAML file with any of these flags as keys")
    g.add_argument("--task", default=None)
    g.add_argument("--source", default=None)
    g.add_argument("--output", default=None)
    g.add_argument("--num_demos", type=int, default=None)
    g.add_argument("--max_attempts", type=int, default=None)
    g.add_argument("--workers", type=int, default=None, help="worker processes (default: cores; 0 = inline)")
    g.add_argument("--mode", default=None, help="soft | soft-rpm | mimicgen")
    g.add_argument("--seed", type=int, default=None)
    g.add_argument("--distribution", default=None, help="target (D', default) or source (D)")
    g.add_argument("--time_limit_s", type=float, default=None)
    g.add_argument("--shard_size", type=int, default=None)
    g.add_argument("--cameras", type=_bool, default=None)
    g.add_argument("--image_size", type=int, default=None)
    g.add_argument("--selection_strategy", default=None, help="registration_cost | nearest_object | random")
    g.add_argument("--selection_k", type=int, default=None)
    g.add_argument("--action_noise", type=float, default=None)
    g.add_argument("--num_interpolation_steps", type=int, default=None)
    g.add_argument("--num_fixed_steps", type=int, default=None)
    g.add_argument("--settle_steps", type=int, default=None)
    g.add_argument("--grasp_point_warp", type=_bool, default=None)
    g.add_argument("--task_kwargs", type=_task_kwargs, default=None, help='JSON, e.g. \'{"variant": "half"}\'')
    g.add_argument("--save_failures", action="store_true", default=None)
    g.add_argument("--overwrite", action="store_true", default=None)
    g.add_argument("--keep_work", action="store_true", default=None)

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

    x = sub.add_parser("registration-demo", help="warp a trajectory onto a deformed towel; writes a picture")
    x.add_argument("--output", default="outputs/registration_demo")
    return p


GENERATE_DEFAULTS: dict[str, Any] = {
    "task": "franka_rope", "num_demos": 10, "max_attempts": 30, "workers": os.cpu_count() or 1, "mode": "soft",
    "seed": 0, "distribution": "target", "shard_size": 4, "cameras": True, "image_size": 84, "settle_steps": 10,
    "save_failures": False, "overwrite": False, "keep_work": False,
}
_GEN_FIELDS = ("task", "mode", "seed", "distribution", "cameras", "image_size", "selection_strategy", "selection_k",
               "action_noise", "num_interpolation_steps", "num_fixed_steps", "settle_steps", "grasp_point_warp",
               "task_kwargs")


def generate_settings(args: argparse.Namespace) -> dict[str, Any]:
    """Defaults <- YAML config <- command line."""
    settings = dict(GENERATE_DEFAULTS)
    if args.config:
        import yaml

        path = Path(args.config)
        if not path.is_file():
            raise ValueError(f"config file {path} not found")
        loaded = yaml.safe_load(path.read_text()) or {}
        unknown = set(loaded) - set(vars(args))
        if unknown:
            raise ValueError(f"unknown keys in {path}: {sorted(unknown)}")
        settings.update(loaded)
    settings.update({k: v for k, v in vars(args).items() if v is not None and k not in ("command", "config")})
    for key in ("source", "output"):
        if not settings.get(key):
            raise ValueError(f"--{key} is required")
    return settings


def cmd_generate(args: argparse.Namespace) -> int:
    from softmimicgen.generator import GenerationConfig
    from softmimicgen.run import RunConfig, generate
    from softmimicgen.stats import format_summary

    s = generate_settings(args)
    gen = GenerationConfig(**{k: s[k] for k in _GEN_FIELDS if k in s and s[k] is not None})
    run = RunConfig(source=s["source"], output=s["output"], generation=gen, num_demos=s["num_demos"],
                    max_attempts=s["max_attempts"], workers=s["workers"], shard_size=s["shard_size"],
                    time_limit_s=s.get("time_limit_s"), save_failures=s["save_failures"], overwrite=s["overwrite"],
                    keep_work=s["keep_work"])
    stats = generate(run)
    print(format_summary(stats))
    print(f"dataset: {run.output}  (stats: {run.output}/stats.json, picture: {run.output}/stats.png)")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from softmimicgen.recording import record_source

    res = record_source(args.task, args.output, num_demos=args.num_demos, seed=args.seed, cameras=args.cameras,
                        image_size=args.image_size, overwrite=args.overwrite)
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
    from softmimicgen.sim.render_tools import render_demo_video, render_task_image

    out = Path(args.output)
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

        print(format_summary(json.loads(stats.read_text())))
    return 0


def cmd_strip(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import strip_datagen

    print(f"wrote {strip_datagen(args.dataset, args.output, overwrite=args.overwrite)}")
    return 0


def cmd_push(args: argparse.Namespace) -> int:
    from softmimicgen.datasets import push_to_hub

    push_to_hub(args.dataset, args.repo_id, private=args.private or None)
    print(f"pushed {args.dataset} to https://huggingface.co/datasets/{args.repo_id}")
    return 0


def cmd_registration_demo(args: argparse.Namespace) -> int:
    from softmimicgen.registration_demo import run_registration_demo

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    result = run_registration_demo(out)
    print(json.dumps({k: v for k, v in result.items() if isinstance(v, (int, float, str))}, indent=1))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Record one source demo, generate a small dataset with the workers, print the summary, write pictures."""
    import shutil

    from softmimicgen.generator import GenerationConfig
    from softmimicgen.recording import record_source
    from softmimicgen.run import RunConfig, generate
    from softmimicgen.stats import format_summary

    out = Path(args.output)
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
    "registration-demo": cmd_registration_demo,
}


def main(argv: list[str] | None = None) -> int:
    import signal

    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C works even if started with SIGINT ignored
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print("\ninterrupted: finished shards are kept; rerun the same command to resume", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
