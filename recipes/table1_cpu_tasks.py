"""Table 1 (cpu profile) on franka_cube_stack / franka_jenga / franka_towel in one command each.

1. ``softmimicgen record-source --task=TASK --num_demos=1 --seed=0 --cameras=false`` (the one scripted source demo,
   in the task's default grasp mode: pinch for the cube and Jenga, attach for the towel),
2. ``softmimicgen generate --task=TASK --num_demos=N --workers=1 --cameras=false --seed=0`` (N generated demos,
   ``soft`` mode on D', the same grasp mode as the source),
3. ``recipes/table1.py``: BC-RNN-GMM tiny (LSTM 2x64, batch 32, cosine learning rate) on the source demo vs on
   the generated demos, 3 training seeds, every checkpoint on the same D' seeds 100000 + i.

Steps 1-2 are skipped when their outputs exist; each writes the git commit (and which code files differed from it)
into ``<out>/<task>/provenance.json``. Then ``<out>/<task>/results.json`` (per row: every checkpoint's successes,
its 95% Wilson interval, failure reasons, max over seeds and mean ± std) and ``results.md``, and the bar chart
``docs/images/table1_<task>.png``. Usage::

    MENAGERIE_ROOT=... OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python recipes/table1_cpu_tasks.py \
        --task franka_cube_stack [--out outputs/table1] [--demos 100] [--steps 10000] [--eval-freq 10000] \
        [--n-episodes 50] [--source-episodes 50] [--source-steps 2000] [--seeds 0 1 2] [--schedule cosine] \
        [--set KEY=JSON ...]

``--set KEY=JSON`` (repeatable) is a policy config override for both rows, passed to train_eval's ``--set`` after the
recipe's own (``optimizer_lr_schedule``, ``rnn_hidden_dim``), so it wins: e.g. ``--set seq_length=20 --set
rnn_horizon=20``.

``--variant NAME --generated-only`` trains/evaluates only the generated-data row again (e.g. more steps) under
``<out>/<task>/NAME/`` and writes ``results_NAME.json`` / ``.md`` (a fix attempt beside the main row).
``--source-task-kwargs JSON`` records the source demo with these task constructor kwargs (e.g. ``'{"settle":
"creep"}'`` for Jenga; use a new ``--out``: existing data are reused); ``--generate-task-kwargs JSON`` passes
kwargs to ``generate`` (e.g. ``'{"grasp_end": "lift"}'`` for the cube: generated demos lift A before the transit
to B instead of dragging it along the table). ``--data-only`` stops after the data (size
the evaluation after timing it); ``--dry-run`` prints the commands without running anything.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

TASKS = ("franka_cube_stack", "franka_jenga", "franka_towel")
CODE_PATHS = ("sim", "softmimicgen", "recipes", "configs")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--out", default="outputs/table1")
    p.add_argument("--demos", type=int, default=100)
    p.add_argument("--steps", type=int, default=10_000)
    p.add_argument("--eval-freq", type=int, default=None, help="checkpoint every N steps (default: --steps)")
    p.add_argument("--n-episodes", type=int, default=50, help="D' rollouts per generated-data checkpoint")
    p.add_argument("--source-episodes", type=int, default=50, help="D' rollouts per source-only checkpoint")
    p.add_argument("--source-steps", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--schedule", choices=["constant", "cosine"], default="cosine")
    p.add_argument("--hidden", type=int, default=64, help="LSTM width (rnn_hidden_dim; the tiny preset's 64)")
    p.add_argument("--set", dest="policy_set", action="append", default=[], metavar="KEY=JSON",
                   help="policy config override passed to train_eval's --set (repeatable, after the recipe's own, "
                   "so it wins), e.g. --set seq_length=20 --set rnn_horizon=20")
    p.add_argument("--source-task-kwargs", type=json.loads, default=None, metavar="JSON",
                   help='task constructor kwargs for recording the source demo (record-source --task_kwargs), e.g. '
                   '\'{"settle": "creep"}\' for franka_jenga\'s demonstrator without the motionless pause')
    p.add_argument("--generate-task-kwargs", type=json.loads, default=None, metavar="JSON",
                   help='task constructor kwargs for generation (generate --task_kwargs), e.g. '
                   '\'{"grasp_end": "lift"}\' for franka_cube_stack demos that lift A before the transit to B')
    p.add_argument("--variant", default=None, help="name of a second generated-data run (with --generated-only)")
    p.add_argument("--generated-only", action="store_true", help="skip the source-only row")
    p.add_argument("--data-only", action="store_true", help="record the source and generate, then stop")
    p.add_argument("--dry-run", action="store_true")
    args = p.parse_args(argv)
    for name in ("demos", "steps", "n_episodes", "source_episodes", "source_steps", "hidden"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.eval_freq is not None and not 1 <= args.eval_freq <= args.steps:
        p.error(f"--eval-freq must be in [1, --steps={args.steps}], got {args.eval_freq}")
    import train_eval  # the recipes' one KEY=JSON parser: a bad --set fails here, before any data is made

    try:
        train_eval.parse_overrides(args.policy_set)
    except SystemExit as e:
        p.error(str(e))
    for flag in ("source_task_kwargs", "generate_task_kwargs"):
        value = getattr(args, flag)
        if value is not None and not isinstance(value, dict):
            p.error(f"--{flag.replace('_', '-')} must be a JSON object, got {value!r}")
    if args.variant is not None and not args.generated_only:
        p.error("--variant needs --generated-only (the source-only row is the main run's)")
    return args


def paths(args: argparse.Namespace) -> dict[str, Path]:
    task_dir = Path(args.out) / args.task
    return {"task": task_dir, "source": task_dir / "source", "generated": task_dir / f"gen{args.demos}",
            "runs": task_dir / (args.variant or "runs"), "provenance": task_dir / "provenance.json",
            "plot": Path("docs/images") / f"table1_{args.task}{'_' + args.variant if args.variant else ''}.png"}


def cli_exe() -> str:
    return str(Path(sys.executable).parent / "softmimicgen")


def data_commands(args: argparse.Namespace) -> dict[str, list[str]]:
    """The record-source and generate command lines (the task's default grasp mode: no --grasp_mode)."""
    p = paths(args)
    return {
        "source": [cli_exe(), "record-source", f"--task={args.task}", f"--output={p['source']}", "--num_demos=1",
                   "--seed=0", "--cameras=false",
                   *([f"--task_kwargs={json.dumps(args.source_task_kwargs)}"] if args.source_task_kwargs else [])],
        "generated": [cli_exe(), "generate", f"--task={args.task}", f"--source={p['source']}",
                      f"--output={p['generated']}", f"--num_demos={args.demos}", f"--max_attempts={3 * args.demos}",
                      "--workers=1", "--cameras=false", "--seed=0",
                      *([f"--task_kwargs={json.dumps(args.generate_task_kwargs)}"]
                        if args.generate_task_kwargs else [])],
    }


def common_args(args: argparse.Namespace) -> list[str]:
    """recipes/table1.py / train_eval.py flags shared by both rows."""
    return ["--profile", "cpu", "--steps", str(args.steps), "--eval-freq", str(args.eval_freq or args.steps),
            "--n-episodes", str(args.n_episodes), "--task-kwargs", json.dumps({"cameras": []}),
            "--seeds", *map(str, args.seeds), "--set", f"optimizer_lr_schedule={args.schedule}",
            *(["--set", f"rnn_hidden_dim={args.hidden}"] if args.hidden != 64 else []),
            *[a for item in args.policy_set for a in ("--set", item)]]


def table1_argv(args: argparse.Namespace) -> list[str]:
    p = paths(args)
    return ["--task", args.task, "--source", str(p["source"]), "--generated", str(p["generated"]),
            "--policies", "bc_rnn_gmm", "--source-episodes", str(args.source_episodes),
            "--source-steps", str(args.source_steps), "--output", str(p["runs"]), "--plot", str(p["plot"]),
            *common_args(args)]


def variant_argv(args: argparse.Namespace) -> list[str]:
    p = paths(args)
    return ["--dataset", str(p["generated"]), "--task", args.task, "--policy", "bc_rnn_gmm",
            "--output", str(p["runs"] / "generated" / "bc_rnn_gmm"),
            "--name", f"{args.task} / generated / bc_rnn_gmm ({args.variant})", *common_args(args)]


def code_state() -> dict:
    """HEAD commit and the code files that differ from it (uncommitted edits by anyone in the shared tree)."""
    def git(*a: str) -> str:
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True, check=False).stdout

    dirty = git("status", "--porcelain", "--", *CODE_PATHS).splitlines()
    return {"commit": git("rev-parse", "HEAD").strip(), "subject": git("log", "-1", "--format=%s").strip(),
            "dirty": [line[3:] for line in dirty if line[:2] != "??"], "time_utc": time.strftime("%H:%M:%S",
                                                                                              time.gmtime())}


def child_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def own_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def run_data_step(name: str, cmd: list[str], target: Path, prov: dict, prov_path: Path) -> None:
    if target.exists():
        return
    state, wall0, cpu0 = code_state(), time.time(), child_cpu_s()
    subprocess.run(cmd, check=True, cwd=ROOT)
    prov[name] = {**state, "command": shlex.join(cmd), "wall_s": round(time.time() - wall0, 1),
                  "cpu_s": round(child_cpu_s() - cpu0, 1)}
    meta = target / "meta" / "softmimicgen.json"
    if meta.exists():
        prov[name]["grasp_mode"] = json.loads(meta.read_text()).get("scene", {}).get("grasp_mode")
    stats = target / "stats.json"
    if stats.exists():
        s = json.loads(stats.read_text())
        prov[name]["stats"] = {k: s[k] for k in ("num_attempts", "num_success", "success_rate",
                                                 "failures_by_reason", "task_failure_details",
                                                 "successes_per_core_hour") if k in s}
    prov_path.parent.mkdir(parents=True, exist_ok=True)
    prov_path.write_text(json.dumps(prov, indent=2))


def checkpoint_rows(results: dict) -> list[dict]:
    """Per (row, seed, checkpoint): wins / trials, success, 95% Wilson interval, failure reasons."""
    from softmimicgen.card import wilson_interval

    rows = []
    for name, res in results.items():
        for e in res["episodes"]:
            wins, trials = int(sum(bool(x) for x in e["successes"])), len(e["successes"])
            lo, hi = wilson_interval(wins, trials)
            rows.append({"run": name, "seed": e["seed"], "step": e["step"], "wins": wins, "trials": trials,
                         "success": wins / trials if trials else 0.0, "ci95": [lo, hi],
                         "reason_counts": e.get("reason_counts"),
                         "mean_steps": (sum(e["steps"]) / len(e["steps"])) if e.get("steps") else None})
    return rows


def results_markdown(task: str, rows: list[dict], results: dict, prov: dict, cost: dict) -> str:
    lines = [f"### Table 1, {task}, cpu profile, BC-RNN-GMM tiny", "",
             "| run | seed | step | success [95% Wilson CI] | outcomes | mean steps |", "|---|---|---|---|---|---|"]
    for r in rows:
        outcomes = ", ".join(f"{k} {v}" for k, v in (r["reason_counts"] or {}).items()) or "-"
        steps = f"{r['mean_steps']:.0f}" if r["mean_steps"] is not None else "-"
        lines.append(f"| {r['run']} | {r['seed']} | {r['step']} | {r['wins']}/{r['trials']} = "
                     f"{100 * r['success']:.0f}% [{100 * r['ci95'][0]:.0f}, {100 * r['ci95'][1]:.0f}] | "
                     f"{outcomes} | {steps} |")
    lines += ["", "| run | max over seeds (paper) | mean ± std over seeds (ddof 0) |", "|---|---|---|"]
    for name, res in results.items():
        s = res["summary"]
        lines.append(f"| {name} | {100 * s['max']:.1f} | {100 * s['mean']:.1f} ± {100 * s['std']:.1f} |")
    lines.append("")
    for key, p in prov.items():
        lines.append(f"- {key}: `{p['command']}` at {p['commit'][:7]} ({p['subject']}), {p['time_utc']} UTC, "
                     f"grasp mode {p.get('grasp_mode')}, {p['cpu_s']} CPU s; uncommitted code then: "
                     f"{', '.join(p['dirty']) or 'none'}")
    lines.append(f"- training + evaluation: {cost['cpu_s']} CPU s, {cost['wall_s']} s wall, code "
                 f"{cost['code']['commit'][:7]} (uncommitted: {', '.join(cost['code']['dirty']) or 'none'})")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    args = parse_args(argv)
    p = paths(args)
    cmds = data_commands(args)
    if args.dry_run:
        for name in ("source", "generated"):
            print(shlex.join(cmds[name]))
        script = "train_eval.py " + shlex.join(variant_argv(args)) if args.variant else \
            "table1.py " + shlex.join(table1_argv(args))
        print(f"{sys.executable} {HERE / script}")
        return {}
    prov = json.loads(p["provenance"].read_text()) if p["provenance"].exists() else {}
    run_data_step("source", cmds["source"], p["source"], prov, p["provenance"])
    run_data_step("generated", cmds["generated"], p["generated"], prov, p["provenance"])
    if args.data_only:
        return {"provenance": prov}
    code, wall0, cpu0 = code_state(), time.time(), own_cpu_s() + child_cpu_s()
    if args.variant:
        import train_eval

        res = train_eval.main(variant_argv(args))
        results = {res["name"]: res}
        from softmimicgen.training import plot_seed_bars

        plot_seed_bars(results, p["plot"], title=f"Table 1 ({args.task}, {args.variant})")
    else:
        import table1

        table1.main(table1_argv(args))
        results = json.loads((p["runs"] / "table1.json").read_text())["results"]
    cost = {"cpu_s": round(own_cpu_s() + child_cpu_s() - cpu0, 1), "wall_s": round(time.time() - wall0, 1),
            "code": code}
    rows = checkpoint_rows(results)
    suffix = f"_{args.variant}" if args.variant else ""
    out = {"task": args.task, "args": vars(args), "provenance": prov, "train_eval_cost": cost, "checkpoints": rows,
           "summary": {name: res["summary"] for name, res in results.items()}, "plot": str(p["plot"])}
    (p["task"] / f"results{suffix}.json").write_text(json.dumps(out, indent=2))
    md = results_markdown(args.task, rows, results, prov, cost)
    (p["task"] / f"results{suffix}.md").write_text(md)
    print(md)
    return out


if __name__ == "__main__":
    main()
