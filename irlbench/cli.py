"""The ``irlbench`` command: argument parsing and calls into the stages, no logic of its own."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

DEFAULT_OUT = Path(os.environ.get("IRLBENCH_OUT", "results"))


def _overrides(pairs: list[str]) -> dict:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--set expects key=value, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _at_least(flag: str, value: int, low: int) -> None:
    """A numeric flag below its bound is an error naming the flag, before any work."""
    from irlbench.tasks.errors import ConfigError

    if value < low:
        raise ConfigError(f"{flag} must be at least {low}, got {value}; pass {flag} {low} or more")


def _output_folder(path: Path, what: str = "results", flag: str = "--out") -> Path:
    """``path`` checked writable (created if missing) before a command does any work."""
    from irlbench.protocols.records import check_output_folder

    return check_output_folder(path, what, flag)


def _demo_flags(args) -> None:
    _at_least("--n", args.n, 1)
    _at_least("--seed", args.seed, 0)
    _at_least("--image-size", args.image_size, 1)


def cmd_list(args) -> int:
    status = 0
    if args.what == "tasks":
        from irlbench.tasks import get_task, registry

        for name in registry.names():
            t = get_task(name)
            print(f"{name:28s} embodiments={','.join(t.embodiments)} variants={','.join(t.variants)} "
                  f"demonstrators={','.join(t.demonstrators)} demos={t.full_demo_count}")
    elif args.what == "methods":
        import warnings

        from irlbench.methods.registry import PluginError, PluginWarning, get_learner, names

        with warnings.catch_warnings(record=True) as ignored:  # plugins shadowed by a name taken before them
            warnings.simplefilter("always", PluginWarning)
            known = names()
        for w in ignored:
            if issubclass(w.category, PluginWarning):
                print(f"irlbench: warning: {w.message}", file=sys.stderr)
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        for name in known:
            try:
                learner = get_learner(name)
            except PluginError as e:  # one broken plugin must not hide the other methods
                print(f"irlbench: error: {e}", file=sys.stderr)
                status = 1
                continue
            print(f"{name:12s} consumes={','.join(sorted(learner.consumes)) or '-'}")
    else:
        from irlbench.protocols.protocol import available, load_protocol

        for name in available():
            p = load_protocol(name)
            print(f"{name:20s} profiles={','.join(p.profiles)}  {p.description}")
    return status


def demo_progress(stream, lines: int = 10):
    """A ``progress(i, n)`` callback: one rewritten line on a terminal; on a log, about ``lines`` lines in all.

    Each shows demos done / total, the elapsed time and the ETA.
    """
    import time

    from irlbench.protocols.runner import format_duration

    t0 = time.perf_counter()
    tty = stream.isatty()

    def report(i: int, n: int) -> None:
        if not tty and i != n and i % max(1, n // lines):
            return
        elapsed = time.perf_counter() - t0
        text = f"  {i}/{n} demos; elapsed {format_duration(elapsed)}, ETA {format_duration(elapsed / i * (n - i))}"
        print(("\r" if tty else "") + text, end="" if tty and i != n else "\n", file=stream, flush=True)

    return report


def cmd_demos(args) -> int:
    from irlbench.tasks.demos import DemoRequest, load_or_collect

    _demo_flags(args)
    _output_folder(args.out)
    req = DemoRequest(spec=args.task, n=args.n, seed=args.seed, demonstrator=args.demonstrator or "",
                      views=tuple(args.views or ()), image_size=args.image_size)
    demos = load_or_collect(req, args.out / "cache" / "demos", progress=demo_progress(sys.stderr))
    lengths = [len(t) for t in demos]
    mean_len = sum(lengths) / len(lengths)
    print(f"key {demos.key}  recipe {req.recipe()}  n={len(demos)}  success rate {demos.success_rate:.3f} "
          f"({len(demos)}/{demos.attempts} attempts)  length min/mean/max {min(lengths)}/{mean_len:.1f}/{max(lengths)}"
          f"  at {args.out / 'cache' / 'demos' / req.recipe()}")
    return 0


def cmd_fit(args) -> int:
    from irlbench.methods.fitting import FitSpec, fit_or_load, is_fitted, model_folder
    from irlbench.methods.registry import get_learner
    from irlbench.protocols.measure import kendall_tau_on_demos
    from irlbench.protocols.speed import reference_speed
    from irlbench.tasks import get_task
    from irlbench.tasks.demos import DemoSelection

    _demo_flags(args)
    _at_least("--fit-seed", args.fit_seed, 0)
    _output_folder(args.out)
    learner = get_learner(args.method)
    values = {**learner.preset(args.preset).values, **_overrides(args.set or [])}
    learner.make_config(values)  # a bad override fails here, before any demo is made
    task = get_task(args.task)
    demonstrator = task.check_demonstrator(args.demonstrator or "")
    demos = DemoSelection(specs=(str(task.resolve(args.task)),), demonstrator=demonstrator, n=args.n, seed=args.seed,
                          views=tuple(args.views or ()), image_size=args.image_size) if learner.consumes else None
    fit = FitSpec(method=args.method, config=tuple(sorted(values.items())), demos=demos, fit_seed=args.fit_seed,
                  code_version=learner.code_version, preset=args.preset)
    cache = args.out / "cache"
    print(f"{'loading' if is_fitted(fit, cache) else 'fitting'} {fit.label()} -> {model_folder(fit, cache)}",
          file=sys.stderr)
    model = fit_or_load(fit, cache, speed=reference_speed)
    if demos is None:
        print(f"saved {model_folder(fit, cache)} ({args.method} learns nothing from demos)")
        return 0
    tau = kendall_tau_on_demos(model, demos.specs[0], demonstrator, views=demos.views, image_size=demos.image_size)
    spread = f"; embedding spread {tau['spread']:.3f}" if "spread" in tau else ""
    print(f"saved {model_folder(fit, cache)} (key {fit.key}); Kendall tau on 16 held-out demos: mean "
          f"{tau['tau_mean']:.3f}, min {tau['tau_min']:.3f}" + spread)
    return 0


def _ray_executor(args):
    """The Ray executor the flags ask for (``--address``, ``--workers``, ``--retries``, ``--nice``,
    ``--setup-hook``)."""
    from irlbench.protocols.runner import RayExecutor

    return RayExecutor(address=args.address, num_cpus=args.workers, setup_hook=args.setup_hook,
                       retries=args.retries, nice=args.nice, gpus_per_fit=args.gpus_per_fit,
                       gpus_per_run=args.gpus_per_run)


def ray_arguments(sp) -> None:
    """The flags of the commands that run a protocol on Ray."""
    sp.add_argument("--address", help="Ray cluster address: host:port (the head's GCS port) or ray://host:10001 "
                                      "(Ray Client); default: $RAY_ADDRESS, else a local Ray")
    sp.add_argument("--workers", type=int, help="local Ray CPUs (default: all cores)")
    sp.add_argument("--serial", action="store_true", help="run in this process, without Ray")
    sp.add_argument("--retries", type=int,
                    help="times a run is tried again when its Ray worker or node dies (default 3); its own errors "
                         "are never retried")
    sp.add_argument("--nice", type=int, metavar="N",
                    help="niceness of a local Ray's workers, 0-19 (default 0, as this command; give e.g. 15 to "
                         "yield the cores to other work on a shared machine). A cluster keeps its own setting")
    sp.add_argument("--gpus-per-fit", type=float, metavar="G",
                    help="the share of a GPU each reward fit asks Ray for (default: 1 on a cluster with GPUs, 0 "
                         "without); a task given a share trains on CUDA")
    sp.add_argument("--gpus-per-run", type=float, metavar="G",
                    help="the share of a GPU each RL run asks Ray for (default: 0.25 on a cluster with GPUs, so four "
                         "share one; 0 without)")
    sp.add_argument("--setup-hook", metavar="MODULE.FUNCTION",
                    help="a function every Ray worker calls first (e.g. to register a task of your own that is not "
                         "an installed plugin)")


def _executor_factory(args):
    """Starts the executor the flags ask for when the runner first has work (a finished protocol starts no Ray);
    ``started`` holds it, for the caller to close."""
    from irlbench.protocols.runner import SerialExecutor

    started: list = []

    def start():
        if not started:
            started.append(SerialExecutor() if args.serial else _ray_executor(args))
            print(f"{started[0].parallelism} worker(s)", file=sys.stderr)
        return started[0]

    return start, started


def _resume_command(args, *, how: bool = True) -> str:
    """The command line that resumes this ``run``/``reproduce``: its protocol as given (name or path), profile,
    ``--out`` when not the default and selection; with ``how``, also its executor flags."""
    import shlex

    parts = ["irlbench", args.command, shlex.quote(str(args.protocol)), "--profile", args.profile]
    if args.out != DEFAULT_OUT:
        parts += ["--out", shlex.quote(str(args.out))]
    parts += [f"--task {shlex.quote(t)}" for t in args.task or ()]
    parts += [f"--method {shlex.quote(m)}" for m in args.method or ()]
    parts += [f"--seed {s}" for s in args.seed or ()]
    parts += [flag for flag, on in (("--allow-mixed", args.allow_mixed), ("--no-reuse", args.no_reuse)) if on]
    if how:
        parts += [f"--address {shlex.quote(args.address)}"] if args.address else []
        parts += [f"--workers {args.workers}"] if args.workers else []
        parts += [f"--retries {args.retries}"] if args.retries is not None else []
        parts += [f"--nice {args.nice}"] if args.nice is not None else []
        parts += [f"--setup-hook {shlex.quote(args.setup_hook)}"] if args.setup_hook else []
        parts += [f"--gpus-per-{k} {g:g}" for k, g in (("fit", args.gpus_per_fit), ("run", args.gpus_per_run))
                  if g is not None]
        parts += [flag for flag, on in (("--serial", args.serial), ("--refit-missing", args.refit_missing)) if on]
    return " ".join(parts)


def run_progress(stream=None):
    """The progress display of ``run``, ``reproduce`` and ``regress``: each finished item's line and, while RL
    runs train, their env steps, speed and the ETA (a status line rewritten in place on a terminal; on a log, a
    line every ``protocols.progress.LOG_EVERY_S`` seconds). Pass it with ``live=True``; ``close()`` it after."""
    from irlbench.protocols.progress import ProgressPrinter

    return ProgressPrinter(sys.stderr if stream is None else stream)


def cmd_run(args) -> int:
    from irlbench.protocols.protocol import load_protocol
    from irlbench.protocols.runner import run_protocol, select_runs

    args.resume_command = _resume_command(args)  # main prints it if this is interrupted
    proto = load_protocol(args.protocol)
    runs = select_runs(proto.expand(args.profile), args.task or (), args.method or (), args.seed or ())
    print(f"{proto.name} at profile {args.profile}: {len(runs)} runs, then their measurements; results in {args.out}",
          file=sys.stderr)
    start, started = _executor_factory(args)
    progress = run_progress()
    try:
        summary = run_protocol(proto, args.profile, args.out, start, progress=progress, live=True,
                               allow_mixed=args.allow_mixed, tasks=args.task or (), methods=args.method or (),
                               seeds=args.seed or (), reuse=not args.no_reuse, refit_missing=args.refit_missing)
    finally:
        progress.close()  # a status line left on the terminal: cleared before anything else is printed
        for executor in started:
            executor.close()
    reused = f", {summary.reused} reused from other protocols" if summary.reused else ""
    print(f"{summary.finished} runs finished, {summary.skipped} already done{reused}; {summary.measured} "
          f"measurements made; {len(summary.failures)} failed ({summary.seconds:.0f} s); results in {summary.folder}")
    note = summary.missing_note(_resume_command(args, how=False))
    if note:
        print(note, file=sys.stderr)
    for what, err in summary.failures:
        print(f"FAILED {what}:\n  " + err.replace("\n", "\n  "), file=sys.stderr)
    from irlbench.protocols.runner import lost_nodes

    for node, held in lost_nodes(summary.failures).items():
        print(f"Ray node {node} was lost with {len(held)} item(s) on it: " + "; ".join(held), file=sys.stderr)
    if summary.failures:
        print(f"{len(summary.failures)} failed; finished runs are kept. To retry the failed ones, rerun: "
              f"{args.resume_command}", file=sys.stderr)
    return 1 if summary.failures else 0


def cmd_report(args) -> int:
    from irlbench.reports.report import make_report  # reads records only: no env, torch or method code

    if args.out.exists():  # a missing folder is named by make_report (with the command that fills it)
        _output_folder(args.out)
    path = make_report(args.protocol, args.profile, args.out)
    print(f"report written to {path}")
    return 0


def cmd_archive(args) -> int:
    from irlbench.protocols.archive import archive_results
    from irlbench.protocols.protocol import load_protocol

    proto = load_protocol(args.protocol)
    where = args.archive or Path(args.out).parent / "archive"
    done = archive_results(proto, args.profile, args.out, where, args.why, stale_only=args.stale)
    kept = f"; {done.kept} current run(s) stay in place" if args.stale else ""
    print(f"archived {done.runs} run record(s) of {proto.name} at {args.profile} into {done.folder}{kept}")
    return 0


def cmd_summary(args) -> int:
    from irlbench.reports.summary import summary_markdown, write_summary
    from irlbench.tasks.errors import ConfigError

    if not args.out.is_dir():
        raise ConfigError(f"no results folder at {args.out}: give --out the folder `irlbench run` wrote into")
    if args.write:
        print(f"summary written to {write_summary(args.out, args.write)}")
    else:
        print(summary_markdown(args.out))
    return 0


def cmd_reward_check(args) -> int:
    from irlbench.reports.reward_check import parse_overrides, reward_check

    _at_least("--fit-seed", args.fit_seed, 0)
    _output_folder(args.out)
    methods = [m for item in args.methods for m in item.split(",") if m]
    models = {}
    for pair in args.model or []:
        method, sep, folder = pair.partition("=")
        if not sep:
            raise SystemExit(f"--model expects METHOD=FOLDER, got {pair!r}")
        models[method] = Path(folder)
    overrides = parse_overrides(_overrides(args.set or []))
    result = reward_check(methods, args.task, args.profile, out=args.out, demonstrator=args.demonstrator or "",
                          views=args.views, fit_seed=args.fit_seed, overrides=overrides, model_dirs=models,
                          progress=lambda line: print(line, file=sys.stderr), boxes=args.boxes)
    print(result.table())
    print(f"summary, figure and JSON in {result.folder}")
    return 0


def cmd_reproduce(args) -> int:
    rc = cmd_run(args)
    if rc:
        print("some runs failed; the report covers the finished ones", file=sys.stderr)
    return cmd_report(args) or rc


def cmd_regress(args) -> int:
    import tempfile

    from irlbench.protocols.protocol import load_protocol
    from irlbench.protocols.records import engine_label, iter_results, read_protocol_record
    from irlbench.protocols.runner import SerialExecutor, run_protocol
    from irlbench.reports.regression import (
        baseline_path,
        check_baseline_version,
        compare,
        read_baseline,
        write_baseline,
    )
    from irlbench.reports.tables import curves_frame

    proto = load_protocol(args.protocol)
    path = args.baseline or baseline_path(proto.name)
    if args.update_baseline:
        _output_folder(path.parent, "the baseline", "--baseline")
    else:  # a missing, corrupt or outdated baseline fails now, not after the runs
        check_baseline_version(read_baseline(path), proto.name, proto.version, proto.fingerprint(), path)
    _output_folder(args.out)
    # Always a fresh folder: cached demos, models or results would hide the change under test.
    out = Path(tempfile.mkdtemp(prefix="regress-", dir=args.out))
    executor = SerialExecutor() if args.serial else _ray_executor(args)
    print(f"regression gate: {len(proto.expand(args.profile))} runs of {proto.name} at {args.profile} into {out}",
          file=sys.stderr)
    # The gate compares success rates only: no measurement stage.
    progress = run_progress()
    try:
        summary = run_protocol(proto, args.profile, out, executor, progress=progress, live=True, measure=())
    finally:
        progress.close()
    executor.close()
    for what, err in summary.failures:
        print(f"FAILED {what}:\n  {err}", file=sys.stderr)
    curves = curves_frame(out, proto.name, args.profile)  # the gate's metric reads each run's whole curve
    engines = {r.run_id: engine_label(r.spec) for r in iter_results(out, proto.name, args.profile)}
    curves["engine"] = curves.run_id.map(engines)
    if args.update_baseline:
        if summary.failures:
            print("not updating the baseline: some runs failed", file=sys.stderr)
            return 1
        versions = next(iter(iter_results(out, proto.name, args.profile))).versions
        record = read_protocol_record(summary.folder)
        print(f"baseline written to {write_baseline(record, args.profile, curves, versions, path)}")
        return 0
    result = compare(read_baseline(path), curves)
    print(result.render())
    return 0 if result.passed and not summary.failures else 1


def committed_speed_calibration() -> Path:
    """The committed speed calibration, ``reports/baselines/speed_calibration.json`` (package data of reports)."""
    from importlib.resources import files

    from irlbench.protocols.speed import CALIBRATION_NAME

    return Path(str(files("irlbench.reports") / "baselines" / CALIBRATION_NAME))


def cmd_speed(args) -> int:
    from irlbench.protocols.speed import calibrate, write_calibration

    _at_least("--rounds", args.rounds, 1)
    _at_least("--sac-steps", args.sac_steps, 1)
    out = args.out or committed_speed_calibration().parent
    if args.write:
        _output_folder(out, "the speed calibration")
    cal = calibrate(rounds=args.rounds, sac_steps=args.sac_steps, progress=lambda line: print(line, file=sys.stderr))
    print(f"this machine: {cal['reference_speed']:.0f} reference updates/s, {cal['ratio']:.2f} per SB3 SAC env "
          f"step/s; so the environment notes' machine ({cal['notes_sac_steps_per_s']:.0f} SAC steps/s) measures "
          f"about {cal['notes_reference_speed']:.0f}")
    if args.write:
        print(f"written to {write_calibration(cal, out)}")
    return 0


def cmd_plan(args) -> int:
    from irlbench.protocols.plan import format_estimate, plan_protocol, progress_printer
    from irlbench.protocols.protocol import load_protocol

    estimate = plan_protocol(load_protocol(args.protocol), args.profile, args.out, workers=args.workers,
                             remeasure=args.remeasure, calibration=committed_speed_calibration(),
                             progress=progress_printer(sys.stderr))
    print(format_estimate(estimate))
    if args.json:
        _output_folder(args.json.parent, "the plan", "--json")
        args.json.write_text(json.dumps(estimate.to_json(), indent=1, default=str) + "\n")
        print(f"plan written to {args.json}")
    return 0


def cmd_agreement(args) -> int:
    from irlbench.tools.xmagical_agreement import run_agreement

    path, ok = run_agreement(args.out, args.venv, args.quick, args.resets, args.speed_steps)
    print(f"wrote {path}: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


def cmd_train_experts(args) -> int:
    from irlbench.protocols.experts import train_sac_expert
    from irlbench.protocols.spec import RLConfig

    _at_least("--experts", args.experts, 1)
    _at_least("--steps", args.steps, 1)
    _at_least("--eval-episodes", args.eval_episodes, 1)
    _output_folder(args.root, "SAC experts", "--root")
    rl = RLConfig(total_steps=args.steps, eval_every=max(args.steps // 10, 1), eval_episodes=args.eval_episodes,
                  learning_starts=min(5000, args.steps // 2))
    for k in range(args.experts):
        def on_eval(row, k=k):
            print(f"  expert {k} step {row['step']}: score {row['score']:.3f}", file=sys.stderr)

        pt = train_sac_expert(args.task, k, rl, args.root, on_eval=on_eval)
        print(f"saved {pt}")
    print(f"use them with IRLBENCH_XMAGICAL_EXPERTS={args.root} and --demonstrator sac")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="irlbench", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    def out_arg(sp):
        sp.add_argument("--out", type=Path, default=DEFAULT_OUT, help="results folder (default: ./results)")

    sp = sub.add_parser("list", help="list tasks, methods or protocols")
    sp.add_argument("what", choices=["tasks", "methods", "protocols"])
    sp.set_defaults(fn=cmd_list)

    def demo_args(sp):
        sp.add_argument("task", help="task spec, e.g. xarm/reach")
        sp.add_argument("--n", type=int, default=16)
        sp.add_argument("--seed", type=int, default=0)
        sp.add_argument("--demonstrator", default="")
        sp.add_argument("--views", nargs="*", help="camera views to render (none: boxes and states only)")
        sp.add_argument("--image-size", type=int, default=84)
        out_arg(sp)

    sp = sub.add_parser("demos", help="generate (or load) a demo set and print its key and success rate")
    demo_args(sp)
    sp.set_defaults(fn=cmd_demos)

    sp = sub.add_parser("fit", help="fit a reward model on demos and check it on held-out demos")
    sp.add_argument("method")
    demo_args(sp)
    sp.add_argument("--fit-seed", type=int, default=0)
    sp.add_argument("--preset", default="paper", help="the method's named setting (methods' presets; default paper)")
    sp.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="method config overrides, over the preset's")
    sp.set_defaults(fn=cmd_fit)

    for name, fn, help_ in (("run", cmd_run, "run a protocol (resumes: finished runs are skipped)"),
                            ("reproduce", cmd_reproduce, "run a protocol, then write its report")):
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("protocol", help="protocol name or path to a .toml file")
        sp.add_argument("--profile", default="smoke", choices=["smoke", "small", "paper"])
        ray_arguments(sp)
        sp.add_argument("--allow-mixed", action="store_true", help="add to results of another protocol version")
        sp.add_argument("--no-reuse", action="store_true",
                        help="train every run here, even one another protocol under --out has already computed")
        sp.add_argument("--task", action="append", help="only runs on this task spec prefix (repeatable)")
        sp.add_argument("--method", action="append", help="only runs of this method (repeatable)")
        sp.add_argument("--seed", action="append", type=int,
                        help="only runs of this RL seed (repeatable): a long protocol seed by seed, each landing "
                             "whole runs")
        sp.add_argument("--refit-missing", action="store_true",
                        help="fit again the reward models a measurement needs that are no longer in the cache "
                             "(as long as the original fits took); without it such measurements are skipped")
        out_arg(sp)
        sp.set_defaults(fn=fn)

    sp = sub.add_parser("plan", help="what a protocol costs before it runs: runs, fits, env steps, updates and "
                                     "core-hours from speeds measured on this machine (cached under --out)")
    sp.add_argument("protocol", help="protocol name or path to a .toml file")
    sp.add_argument("--profile", default="smoke", choices=["smoke", "small", "paper"])
    sp.add_argument("--workers", type=int, help="cores the wall hours assume (default: this machine's)")
    sp.add_argument("--remeasure", action="store_true", help="time every rate again (default: reuse the cached ones)")
    sp.add_argument("--json", type=Path, metavar="FILE", help="also write the plan, its rates and totals as JSON")
    out_arg(sp)
    sp.set_defaults(fn=cmd_plan)

    sp = sub.add_parser("train-experts", help="train SAC experts on the env reward (demonstrator 'sac')")
    sp.add_argument("task", help="task spec, e.g. xmagical/sweep-to-top:longstick:diverse")
    sp.add_argument("--experts", type=int, default=5, help="how many seeds (the paper: 5)")
    sp.add_argument("--steps", type=int, default=2_000_000, help="env steps each (the paper: 2M)")
    sp.add_argument("--eval-episodes", type=int, default=20)
    sp.add_argument("--root", type=Path, default=Path("experts"), help="where to write them")
    sp.set_defaults(fn=cmd_train_experts)

    sp = sub.add_parser("speed", help="measure this machine's speed and its ratio to the environment notes' "
                                      "machine (reports scale hours by it)")
    sp.add_argument("--rounds", type=int, default=5, help="interleaved measurements; the median ratio is kept")
    sp.add_argument("--sac-steps", type=int, default=300, help="SAC env steps timed per round")
    sp.add_argument("--write", action="store_true", help="store it as the calibration reports use")
    sp.add_argument("--out", type=Path, help="with --write: folder to write speed_calibration.json into (default: "
                                             "the committed reports/baselines/, which reports read)")
    sp.set_defaults(fn=cmd_speed)

    sp = sub.add_parser("agreement", help="compare a port with its original, written as a report")
    suites = sp.add_subparsers(dest="suite", required=True)
    sp = suites.add_parser("xmagical", help="our SweepToTop against the original x-magical 0.0.4, in its own venv "
                                            "(made if missing; minutes)")
    from irlbench.tools.xmagical_agreement import add_arguments as agreement_arguments

    agreement_arguments(sp, default_out=Path("reports/agreement"))
    sp.set_defaults(fn=cmd_agreement)

    sp = sub.add_parser("regress", help="run the regression protocol and compare with the committed baseline")
    sp.add_argument("--protocol", default="regression")
    sp.add_argument("--profile", default="smoke", choices=["smoke", "small", "paper"])
    sp.add_argument("--baseline", type=Path, help="baseline JSON (default: reports/baselines/<protocol>.json)")
    sp.add_argument("--update-baseline", action="store_true", help="rewrite the baseline from this run")
    ray_arguments(sp)
    out_arg(sp)
    sp.set_defaults(fn=cmd_regress)

    sp = sub.add_parser("reward-check", help="fit (or load) reward models and check them offline: Kendall tau on "
                                             "held-out demos, success/failure reward gap, reward-curve figure")
    sp.add_argument("methods", nargs="+", metavar="METHOD", help="one or more methods (or a comma list)")
    sp.add_argument("task", help="task spec, e.g. xarm/reach")
    sp.add_argument("--profile", default="smoke", choices=["smoke", "small", "paper"])
    sp.add_argument("--demonstrator", default="")
    sp.add_argument("--views", nargs="*", help="camera views for methods that read frames (default: the first)")
    sp.add_argument("--fit-seed", type=int, default=0)
    sp.add_argument("--boxes", default="oracle", choices=["oracle", "detector"],
                    help="the demos' boxes: as recorded (oracle) or as a detector gives them (hand demos only)")
    sp.add_argument("--set", nargs="*", metavar="METHOD.KEY=VALUE", help="method config overrides")
    sp.add_argument("--model", nargs="*", metavar="METHOD=FOLDER", help="check a saved model instead of fitting")
    out_arg(sp)
    sp.set_defaults(fn=cmd_reward_check)

    sp = sub.add_parser("report", help="tables and figures of a protocol's results, from its records")
    sp.add_argument("protocol")
    sp.add_argument("--profile", default="smoke", choices=["smoke", "small", "paper"])
    sp.add_argument("--no-offline-check", action="store_true",
                    help="no effect, kept for old scripts: the report measures nothing (`irlbench run` does)")
    out_arg(sp)
    sp.set_defaults(fn=cmd_report)

    sp = sub.add_parser("archive", help="move a protocol's results of an older version (or, with --stale, only the "
                                        "runs its current grid no longer holds) to a labelled archive folder")
    sp.add_argument("protocol", help="protocol name or path to a .toml file")
    sp.add_argument("--profile", default="small", choices=["smoke", "small", "paper"])
    sp.add_argument("--why", required=True, help="why they are archived: written into the archive's README")
    sp.add_argument("--stale", action="store_true",
                    help="move only the run records whose ids the protocol's current grid no longer holds")
    sp.add_argument("--archive", type=Path, help="where archive folders go (default: 'archive' beside --out)")
    out_arg(sp)
    sp.set_defaults(fn=cmd_archive)

    sp = sub.add_parser("summary", help="one row per paper claim tested, from the verdicts of every report under "
                                        "--out, with links to the reports")
    sp.add_argument("--write", type=Path, metavar="FILE", help="write the page there (e.g. reports/README.md) "
                                                               "instead of printing it")
    out_arg(sp)
    sp.set_defaults(fn=cmd_summary)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that it unwinds like Ctrl-C (executors closed, Ray shut down)."""

    received = False
    """Set by the handler: Ray's wait re-raises a signal handler's exception as a plain KeyboardInterrupt."""


def _on_sigterm(signum: int, frame: object) -> None:
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    Terminated.received = True
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    import faulthandler
    import signal
    import threading

    from irlbench.tasks.errors import IrlbenchError

    os.environ.setdefault("MUJOCO_GL", "egl")
    args = build_parser().parse_args(argv)
    on_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if on_main_thread else None
    dumps_were_on = faulthandler.is_enabled()
    Terminated.received = False
    try:
        return args.fn(args)
    except IrlbenchError as e:
        print(f"irlbench: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        if not dumps_were_on:  # Ray turned them on; a stop we asked for must not end in stack dumps
            faulthandler.disable()
        resume = getattr(args, "resume_command", None)
        how = f"to resume, rerun: {resume}" if resume else "rerun the same command to resume"
        terminated = isinstance(e, Terminated) or Terminated.received
        print(f"irlbench: {'terminated (SIGTERM)' if terminated else 'interrupted'}; finished runs are kept, {how}",
              file=sys.stderr)
        return 128 + signal.SIGTERM if terminated else 130
    finally:
        if previous is not None:  # None: not ours to restore (off the main thread, or set outside Python)
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
