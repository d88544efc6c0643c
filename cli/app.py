"""The ``ackermann`` command line. A thin Typer layer: each command hands its raw Hydra
overrides to :mod:`ackermann.cli.runner`, which validates them and runs Hydra for real.

Only Typer is imported at start-up; Hydra, numpy, numba, pandas and matplotlib load inside
the commands, so ``ackermann --help`` answers at once.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import warnings
from pathlib import Path
from typing import Any, Optional

import typer

OVERRIDES_HELP = (
    "Hydra overrides: KEY=VALUE to change a value, GROUP=OPTION to pick a config file, "
    "+KEY=VALUE to add, ~KEY to delete; Hydra flags such as --cfg job pass through."
)
HELP = ["-h", "--help"]
PASS_THROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": HELP}

app = typer.Typer(
    name="ackermann",
    help=(
        "Experiment runner for Ackermann-steered mobile robots: symmetric and asymmetric "
        "dynamics, path tracking, friction sweeps and residual learning (reproducing "
        "Knights et al., Symmetry 2025, 17, 1488).\n\n"
        "Every command takes Hydra overrides, e.g.\n\n"
        "  ackermann simulate obstacles=dense plant=dynamic asymmetry=asymmetric\n\n"
        "Results go to results/<command>/<timestamp>/ and results/sweeps/<timestamp>/ (set "
        "ACKERMANN_RESULTS to move the root, or hydra.run.dir=DIR for one run)."
    ),
    add_completion=True,  # --install-completion / --show-completion (Typer's, per shell)
    no_args_is_help=True,
    rich_markup_mode=None,
    context_settings={"help_option_names": HELP},
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version  # noqa: PLC0415 (start-up: only for --version)

        from . import DISTRIBUTION  # noqa: PLC0415 (start-up: only for --version)

        typer.echo(f"ackermann {version(DISTRIBUTION)}")
        raise typer.Exit(0)


@app.callback()
def _main(
    ctx: typer.Context,
    show_version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="print the version and exit"
    ),
) -> None:
    """The commands below; ``--version`` answers before any of them. A warning reaches the
    terminal as one line for each kind (:mod:`ackermann.cli.notices`)."""
    from .notices import OneLineWarnings  # noqa: PLC0415 (start-up: only when a command runs)

    warnings.showwarning = OneLineWarnings(f"ackermann {ctx.invoked_subcommand}")


@app.command(
    context_settings=PASS_THROUGH,
    help=(
        "Simulate the robot and write timeseries.csv, metrics.csv and figures. By default the "
        "closed loop: out to the goal around the obstacles and home (paper Figs 10-11).\n\n"
        "Config groups: scenario=closed_loop|turn_test|step_steer|sine_with_dwell|"
        "constant_radius|double_lane_change|identification, obstacles=shapes|dense|none, "
        "plant=kinematic|dynamic, asymmetry=symmetric|asymmetric|paper, "
        "robot=derived|paper_literal, surface=flat|table5, sim=table4, "
        "planner=potential_field, controller=feedback_linearization, residual=off|on, "
        "compensation=none|integral|observer|observer_integral|oracle, sensors=ideal|typical. "
        "Keys: friction (mu, 0 < mu <= 1.5), seed, robot.mass, sim.dt, sim.duration, "
        "controller.kp, asymmetry.steer_dead_time, ... (see all with --cfg job).\n\n"
        "Examples:\n\n\b\n"
        "  ackermann simulate\n"
        "  ackermann simulate obstacles=dense asymmetry=asymmetric plant=dynamic\n"
        "  ackermann simulate plant=dynamic surface=table5 friction=0.9\n"
        "  ackermann simulate asymmetry=asymmetric residual=on     (after train-residual)\n"
        "  ackermann simulate scenario=turn_test robot.mass=1.6 hydra.run.dir=out/run1\n"
        "  ackermann simulate --cfg job     (print the composed config, run nothing)"
    ),
)
def simulate(
    overrides: Optional[list[str]] = typer.Argument(  # noqa: UP045 (Typer needs Optional)
        None, help=OVERRIDES_HELP, metavar="[OVERRIDES]..."
    ),
) -> None:
    from .runner import run  # noqa: PLC0415 (start-up: --help loads Typer only)

    raise typer.Exit(run("simulate", list(overrides or [])))


@app.command(
    name="train-residual",
    context_settings=PASS_THROUGH,
    help=(
        "Train the residual network of the paper's section 2.3.2 on closed-loop data of the "
        "chosen plant: dataset.npz, history.csv, residual.pt, residual.onnx, Fig. 8 and "
        "metrics.csv (test R^2, MSE) in results/train-residual/<timestamp>/, and a copy of "
        "the network at results/residual/<plant>-<asymmetry>.pt for "
        "`simulate residual=on`.\n\n"
        "Config groups: plant=kinematic|dynamic, asymmetry=asymmetric (default here)|symmetric|"
        "paper, "
        "robot=derived|paper_literal, sensors=ideal|typical. Keys: features "
        "(paper|extended|adaptive|[names]), data.trajectories, data.samples, data.frictions, "
        "data.asymmetry_ranges (a population of robots), data.target_horizon, data.path, "
        "network.hidden, "
        "network.activation, train.epochs, train.batch_size, train.lr, train.seed, output "
        "(see all with --cfg job).\n\n"
        "Examples:\n\n\b\n"
        "  ackermann train-residual\n"
        "  ackermann train-residual features=paper\n"
        "  ackermann train-residual plant=dynamic asymmetry=symmetric\n"
        "  ackermann sweep --task train-residual train.lr=0.001,0.003     (grid search)"
    ),
)
def train_residual(
    overrides: Optional[list[str]] = typer.Argument(  # noqa: UP045
        None, help=OVERRIDES_HELP, metavar="[OVERRIDES]..."
    ),
) -> None:
    from .runner import run  # noqa: PLC0415 (start-up: --help loads Typer only)

    raise typer.Exit(run("train-residual", list(overrides or [])))


@app.command(
    context_settings=PASS_THROUGH,
    help=(
        "Sweep configuration keys as a Hydra multirun: one job (its own directory and files, "
        "as simulate writes them) per combination, every point validated before any job "
        "starts; then summary.csv and figures at the sweep root "
        "(results/sweeps/<timestamp>/).\n\n"
        "Examples:\n\n\b\n"
        "  ackermann sweep friction=0.1,0.2,0.4,0.6,0.8,0.9 plant=dynamic surface=table5\n"
        "  ackermann sweep asymmetry=symmetric,asymmetric obstacles=shapes,dense "
        "'seed=range(0,5)'\n"
        "  ackermann sweep friction=0.1,0.9 hydra/launcher=joblib     (jobs in parallel)\n"
        "  ackermann sweep --task train-residual train.lr=0.001,0.003  (grid search)\n"
        "  ackermann sweep --batch friction=0.2,0.5,0.8 'seed=range(0,100)' plant=dynamic\n"
        "  ackermann sweep --batch --samples 1000 --method lhs friction='interval(0.1,0.9)'\n"
        "  ackermann sweep --batch --samples 256 --method sobol ...     (sensitivity.csv)\n"
        "  ackermann sweep --resume results/sweeps/DIR     (re-run unfinished jobs)\n"
        "  ackermann sweep --aggregate results/sweeps/DIR  (rebuild summary and figures)"
    ),
)
def sweep(
    overrides: Optional[list[str]] = typer.Argument(  # noqa: UP045
        None, help=OVERRIDES_HELP, metavar="[OVERRIDES]..."
    ),
    task: str = typer.Option(
        "simulate", help="the command to sweep: simulate or train-residual (grid search)"
    ),
    aggregate: Optional[Path] = typer.Option(  # noqa: UP045
        None, help="rebuild summary.csv and figures of an existing sweep directory; run nothing"
    ),
    resume: Optional[Path] = typer.Option(  # noqa: UP045
        None,
        help="re-run a sweep (its recorded overrides and command) into its directory, "
        "skipping the jobs that finished; Hydra settings may be added, e.g. "
        "hydra/launcher=joblib",
    ),
    batch: bool = typer.Option(
        False,
        "--batch",
        help="run points that differ only in per-robot values (friction, "
        "seed, robot.*, asymmetry.*, surface.*, controller.*, scenario start offsets and "
        "tolerances) together as compiled populations, in shards that are Hydra jobs",
    ),
    shard_size: int = typer.Option(1024, help="--batch: at most this many points a shard (job)"),
    samples: Optional[int] = typer.Option(  # noqa: UP045
        None,
        help="--batch: draw N points from the interval(a,b) and choice(...) values "
        "instead of the grid (sobol: N base samples, N*(keys+2) points)",
    ),
    method: str = typer.Option("random", help="--samples: random, lhs or sobol (+ sensitivity)"),
    sample_seed: int = typer.Option(0, help="--samples: the seed of the draw"),
    record: Optional[int] = typer.Option(  # noqa: UP045
        None,
        help="--batch: write timeseries and figures for the first K points of each group "
        "(default 1, or 0 with --samples)",
    ),
) -> None:
    if task not in ("simulate", "train-residual"):
        typer.echo(
            f"ackermann sweep: --task must be simulate or train-residual (got {task!r})", err=True
        )
        raise typer.Exit(2)
    from . import sweep as sweeping  # noqa: PLC0415 (start-up: --help loads Typer only)
    from .errors import UsageError  # noqa: PLC0415 (start-up: --help loads Typer only)

    batch_only = {
        "--shard-size": shard_size != 1024,
        "--samples": samples is not None,
        "--method": method != "random",
        "--sample-seed": sample_seed != 0,
        "--record": record is not None,
    }
    given = [name for name, set_ in batch_only.items() if set_]
    is_batch = (
        batch
        or (resume is not None and (resume / "batch.json").is_file())
        or (aggregate is not None and (aggregate / "batch.json").is_file())
    )
    if given and (resume is not None or aggregate is not None):
        which = "--resume" if resume is not None else "--aggregate"
        typer.echo(
            f"ackermann sweep: {given[0]} is not taken with {which} (the sweep's "
            "recorded plan is used as it is)",
            err=True,
        )
        raise typer.Exit(2)
    if given and not batch:
        typer.echo(f"ackermann sweep: {given[0]} goes with --batch (add it)", err=True)
        raise typer.Exit(2)
    if is_batch and task != "simulate":
        typer.echo(
            "ackermann sweep: --batch runs simulate points (train-residual sweeps run "
            "one job a point)",
            err=True,
        )
        raise typer.Exit(2)
    from . import batch as batching  # noqa: PLC0415 (start-up: --help loads Typer only)

    kind: Any = batching if is_batch else sweeping  # a batch sweep's or a multirun's module
    if aggregate is not None:
        try:
            summary = kind.aggregate(aggregate)
        except UsageError as exc:
            typer.echo(f"ackermann sweep: {exc}", err=True)
            raise typer.Exit(2) from None
        raise typer.Exit(kind.report(summary, aggregate))
    if is_batch:
        options = batching.Options(
            shard_size=shard_size,
            samples=samples,
            method=method,
            sample_seed=sample_seed,
            record=record,
        )
        raise typer.Exit(batching.run(list(overrides or []), options, resume=resume))
    raise typer.Exit(sweeping.run(task, list(overrides or []), resume=resume))


@app.command(
    context_settings=PASS_THROUGH,
    help=(
        "Tune numeric config keys (e.g. the tracking law's gains) on a population of "
        "robots with Optuna's TPE sampler. Each trial runs the --robots training robots as "
        "compiled populations (each course planned once) and scores the --statistic of "
        "the --metric over them; a robot that diverged, collided or could not be built "
        "counts as --penalty (never dropped). The best trial and the defaults then run on "
        "--holdout robots drawn with --holdout-seed (default --seed + 1).\n\n"
        "SEARCHED keys: --search GROUP.KEY=SPEC, repeated, SPEC one of interval(a,b) "
        "(uniform), tag(log,interval(a,b)) (log-uniform), int(interval(a,b)) (whole "
        "numbers), choice(a,b,...) (numbers). The ROBOT POPULATION: the overrides with "
        "interval(...) or choice(...) values, drawn per robot as `sweep --batch --samples` "
        "draws its points (each robot draws its own seed unless seed is given); plain "
        "overrides hold for every robot.\n\n"
        "Writes results/tune/<timestamp>/: .hydra/config.yaml, tune.json, study.db (Optuna, "
        "sqlite: --resume RUN_DIR continues it; Ctrl-C keeps the finished trials), "
        "trials.csv, holdout.csv, summary.csv, tune.png|svg and <group>/tuned.yaml (the "
        "whole group with the tuned keys: ackermann simulate controller=tuned "
        "hydra.searchpath=[file://RUN_DIR]). Needs the tune extra: pip install "
        "'ackermann-runner[tune]'.\n\n"
        "Examples:\n\n\b\n"
        "  ackermann tune --search controller.kp='interval(0.5,4)' "
        "--search controller.kd='tag(log,interval(1,20))' "
        "asymmetry.steer_gain_right='interval(0.8,1)'\n"
        "  ackermann tune --search controller.k_steer='interval(4,20)' "
        "'obstacles=choice(shapes,dense)' --statistic q90 --trials 100\n"
        "  ackermann tune --resume results/tune/DIR --trials 80     (go on to 80 trials)"
    ),
)
def tune(
    overrides: Optional[list[str]] = typer.Argument(  # noqa: UP045
        None, help="the robot population (ranges) and fixed overrides", metavar="[OVERRIDES]..."
    ),
    search: Optional[list[str]] = typer.Option(  # noqa: UP045
        None, "--search", help="a searched key, GROUP.KEY=SPEC (repeat for several)"
    ),
    trials: Optional[int] = typer.Option(  # noqa: UP045
        None, help="finished trials the study should hold [default: 50]"
    ),
    robots: Optional[int] = typer.Option(  # noqa: UP045
        None, help="training robots, drawn with --seed [default: 64]"
    ),
    holdout: Optional[int] = typer.Option(  # noqa: UP045
        None, help="held-out robots, drawn with --holdout-seed [default: 200]"
    ),
    seed: Optional[int] = typer.Option(  # noqa: UP045
        None, help="seed of the training robots and of the sampler [default: 0]"
    ),
    holdout_seed: Optional[int] = typer.Option(  # noqa: UP045
        None, help="seed of the held-out robots [default: --seed + 1]"
    ),
    metric: Optional[str] = typer.Option(  # noqa: UP045
        None, help="a metrics.csv column [default: rms_error_steady]"
    ),
    statistic: Optional[str] = typer.Option(  # noqa: UP045
        None, help="mean, median, max, min or qNN (a percentile, e.g. q90) [default: mean]"
    ),
    direction: Optional[str] = typer.Option(  # noqa: UP045
        None, help="minimize or maximize the objective [default: minimize]"
    ),
    penalty: Optional[float] = typer.Option(  # noqa: UP045
        None,
        help="the metric value of a robot that diverged, collided or could not be "
        "built, in the metric's units [default: 1.0; -1.0 with --direction maximize]",
    ),
    resume: Optional[Path] = typer.Option(  # noqa: UP045
        None, help="continue the study of a tune run directory (same search space)"
    ),
) -> None:
    from . import tune as tuning  # noqa: PLC0415 (start-up: --help loads Typer only)

    options = tuning.Options(
        search=tuple(search or ()),
        trials=trials,
        robots=robots,
        holdout=holdout,
        seed=seed,
        holdout_seed=holdout_seed,
        metric=metric,
        statistic=statistic,
        direction=direction,
        penalty=penalty,
    )
    raise typer.Exit(tuning.run(list(overrides or []), options, resume=resume))


@app.command(
    context_settings=PASS_THROUGH,
    help=(
        "Identify a robot's asymmetries from its log: the steering lag and gain per direction, "
        "the dead time, the misalignment, the drive's torque split and, on the slip plant, "
        "the rear stiffness per side, fitted by multiple-shooting least squares, each with a "
        "95% interval and whether the log pins it down. LOG: a CSV file with t [s], u1 "
        "[rad/s], u2 [V] and some of x, y, psi, v_x, delta, omega_delta, v_y, yaw_rate (a "
        "simulate run's timeseries.csv works as it is; docs/identify.md). Writes "
        "results/identify/<timestamp>/: asymmetry/identified.yaml, identify.csv, fit.csv, "
        "identify.png|svg, metrics.csv.\n\n"
        "Keys: plant=kinematic|dynamic, identify.fit=[names], identify.name, "
        "identify.segment, identify.max_dead_time, robot.*, asymmetry.* (the start), "
        "friction (see all with --cfg job).\n\n"
        "Examples:\n\n\b\n"
        "  ackermann simulate scenario=identification sensors=typical asymmetry=asymmetric\n"
        "  ackermann identify results/simulate/DIR/timeseries.csv\n"
        "  ackermann identify my_robot.csv plant=dynamic identify.name=my_robot\n"
        "  ackermann simulate hydra.searchpath=[file://RUN_DIR] asymmetry=identified"
    ),
)
def identify(
    log: Path = typer.Argument(..., help="the log (CSV)", metavar="LOG"),
    overrides: Optional[list[str]] = typer.Argument(  # noqa: UP045
        None, help=OVERRIDES_HELP, metavar="[OVERRIDES]..."
    ),
) -> None:
    from .errors import UsageError  # noqa: PLC0415 (start-up: --help loads Typer only)
    from .runner import override_key, quote, run  # noqa: PLC0415

    given = list(overrides or [])
    if "=" in str(log) and not log.exists():
        typer.echo(
            f"ackermann identify: LOG {log}: no such log file (the log comes first: "
            "ackermann identify LOG [OVERRIDES])",
            err=True,
        )
        raise typer.Exit(2)
    if any(override_key(o) == "identify.log" for o in given):
        typer.echo("ackermann identify: give the log as LOG, not identify.log=", err=True)
        raise typer.Exit(2)
    try:
        value = quote(str(log.resolve()))
    except UsageError as exc:
        typer.echo(f"ackermann identify: LOG {exc}", err=True)
        raise typer.Exit(2) from None
    raise typer.Exit(run("identify", [f"identify.log={value}", *given]))


@app.command(
    help=(
        "Animate a finished run as a GIF: the robot's footprint with its steered front wheels, "
        "its path, the reference, the obstacles and the 16 bumper rays (from the run's "
        "timeseries.csv and .hydra/config.yaml). Writes RUN_DIR/animation.gif.\n\n"
        "Examples:\n\n\b\n"
        "  ackermann animate results/simulate/2026-12-15_05-00-00-000000\n"
        "  ackermann animate RUN_DIR --fps 20 --speed 2 --output docs/run.gif"
    ),
)
def animate(
    run_dir: Path = typer.Argument(..., help="a run directory of `ackermann simulate`"),
    fps: float = typer.Option(10.0, help="frames per second of the GIF"),
    speed: float = typer.Option(1.0, help="simulated seconds per second of the GIF"),
    output: Optional[Path] = typer.Option(  # noqa: UP045
        None, help="where to write the GIF (default RUN_DIR/animation.gif)"
    ),
) -> None:
    import time  # noqa: PLC0415 (start-up: --help loads Typer only)

    from .animate import animate as write_gif  # noqa: PLC0415 (start-up: matplotlib)
    from .errors import UsageError  # noqa: PLC0415 (start-up: --help loads Typer only)

    t0 = time.perf_counter()
    try:
        path, frames = write_gif(run_dir, output, fps=fps, speed=speed)
    except UsageError as exc:
        typer.echo(f"ackermann animate: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(
        f"animation: {path} ({frames} frames at {fps:g} fps, {time.perf_counter() - t0:.1f} s)"
    )


def main() -> None:
    """Console-script entry point.

    The process ends as usual (other threads joined, every exit handler run: logging's flush,
    joblib's worker shutdown, ...) but without the interpreter's teardown of its objects:
    after a simulation that teardown, mostly numba's and LLVM's, takes 0.3-0.7 s and writes
    nothing. The handler that ends it is registered first, so it runs last. (Handlers
    registered before this function, e.g. by a coverage tool's start-up hook, are skipped.)
    Used as a library or under tests, ``app`` exits normally.
    """
    status = {"code": 1}  # an exception that escapes: Python's exit status for it

    def end() -> None:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe, as in `ackermann ... | head`
                pass
        os._exit(status["code"])

    atexit.register(end)

    def terminate(signum: int, frame: object) -> None:  # a scheduler's SIGTERM, as Ctrl-C
        from .errors import SIGNALS, Terminated  # noqa: PLC0415 (start-up: only when it comes)

        SIGNALS["terminated"] = True
        raise Terminated

    signal.signal(signal.SIGTERM, terminate)
    try:
        app()
    except SystemExit as exc:
        code = exc.code
        status["code"] = code if isinstance(code, int) else (0 if code is None else 1)
        errors = sys.modules.get("ackermann.cli.errors")
        if errors is not None and errors.SIGNALS["terminated"] and status["code"] in (0, 130):
            status["code"] = 143  # SIGTERM, whatever caught it on the way (Typer: 130)
        raise
    except KeyboardInterrupt as exc:
        # as the shell reports Ctrl-C (130) or SIGTERM (143)
        status["code"] = 143 if type(exc).__name__ == "Terminated" else 130
        raise


if __name__ == "__main__":  # pragma: no cover
    main()
