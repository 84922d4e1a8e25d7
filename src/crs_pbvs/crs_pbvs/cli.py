"""``crs-pbvs``: run a servo experiment, plot, compare estimators, sweep, and inspect, repair or replay bags.

Every error a user can cause (a bad scenario field, an unknown estimator, an unreadable bag) is printed as
one line ``crs-pbvs: error: ...`` with exit code 2, without a traceback. ``run`` exits 0 when the run
converged and 1 when it did not, so scripts can use it.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any, TextIO

from crs_common.validation import CrsValueError

EXIT_NOT_CONVERGED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class CliError(CrsValueError):
    """A user error the command line reports as one line."""


# -- helpers ---------------------------------------------------------------------------------------------


def _ros_environment() -> None:
    """ament_index (message definitions for bags) needs the environment's prefix; DDS stays on this host."""
    from crs_common.environment import ensure_environment_prefix

    ensure_environment_prefix()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _table(rows: Sequence[tuple[str, str]], out: TextIO) -> None:
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"  {key:<{width}}  {value}", file=out)


def _fmt_mm(m: float) -> str:
    if not math.isfinite(m):
        return "n/a"
    return f"{m * 1000:.3f} mm" if abs(m) >= 1e-6 else f"{m * 1000:.2g} mm"


def _fmt_deg(rad: float) -> str:
    if not math.isfinite(rad):
        return "n/a"
    deg = math.degrees(rad)
    return f"{deg:.3f} deg" if abs(deg) >= 1e-3 else f"{deg:.2g} deg"


def _estimators(text: str) -> list[str]:
    from crs_pose_estimation import ESTIMATOR_NAMES

    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in ESTIMATOR_NAMES]
    if unknown or not names:
        raise CliError(f"--estimators: expected names from {', '.join(ESTIMATOR_NAMES)}, got {text!r}")
    return names


class RunInterrupted(Exception):
    """Ctrl-C or SIGTERM during a run, raised between two ticks so that the bag is closed cleanly."""


class Progress:
    """One status line, rewritten in place on a terminal and printed every ``period`` s of sim time otherwise.

    It is also where a run stops on Ctrl-C / SIGTERM: the signal handlers only set ``stop_requested``, and the
    next progress call (between two ticks, never inside a callback or a bag write) raises
    :class:`RunInterrupted`, so the graph and its recorder close as at the end of a run.
    """

    def __init__(self, out: TextIO, period: float = 1.0) -> None:
        self.out = out
        self.tty = out.isatty()
        self.period = period
        self.next_t = 0.0
        self.stop_requested = False
        self.t = 0.0

    def request_stop(self, signum: int, frame: object) -> None:
        self.stop_requested = True

    def __call__(self, t: float, translation_m: float, rotation_rad: float, status: str) -> None:
        self.t = t
        if self.stop_requested:
            raise RunInterrupted(f"interrupted at t = {t:.2f} s")
        line = f"t = {t:6.2f} s   |t| = {_fmt_mm(translation_m):>12}   theta = {_fmt_deg(rotation_rad):>11}   {status}"
        if self.tty:
            print("\r" + line, end="", file=self.out, flush=True)
        elif t + 1e-9 >= self.next_t:
            self.next_t += self.period
            print(line, file=self.out, flush=True)

    def done(self) -> None:
        if self.tty:
            print(file=self.out)


# -- run ---------------------------------------------------------------------------------------------------


def cmd_run(args: argparse.Namespace) -> int:
    from .experiment.graph import run_in_process
    from .experiment.parameters import scenario_with_overrides
    from .experiment.plots import make_figures
    from .experiment.rundata import load_run_data
    from .experiment.scenario import load_scenario

    scenario = scenario_with_overrides(
        load_scenario(args.scenario), estimator=args.estimator, pixel_noise=args.pixel_noise, seed=args.seed
    )
    stem = Path(args.scenario).stem if args.scenario else "default"
    name = args.name or f"{stem}_{scenario.estimator}_{datetime.now():%Y%m%d_%H%M%S}"
    out_root = Path(args.out)
    bag_dir = out_root / name
    figures_dir = out_root / f"{name}_figures"
    if bag_dir.exists():
        raise CliError(f"{bag_dir}: already exists; choose another --name or --out")
    out_root.mkdir(parents=True, exist_ok=True)
    mode = "separate processes, wall-clock time" if args.realtime else "in-process, simulated time"
    print(
        f"running {stem} with {scenario.estimator}, pixel noise {scenario.pixel_noise:g} px, seed {scenario.seed} "
        f"({mode}, {scenario.duration:g} s); recording to {bag_dir}",
        flush=True,
    )
    progress = Progress(sys.stdout)
    previous = {sig: signal.signal(sig, progress.request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        if args.realtime and args.live:
            result = _run_multiprocess_live(scenario, bag_dir, progress, args)
        elif args.realtime:
            from .experiment.multiprocess import run_multiprocess

            result = run_multiprocess(scenario, bag_dir=bag_dir, progress=progress)
        elif args.live:
            result = _run_in_process_live(scenario, bag_dir, progress, args)
        else:
            result = run_in_process(scenario, bag_dir=bag_dir, progress=progress)
    except RunInterrupted as exc:
        progress.done()
        print(f"crs-pbvs: {exc}; the bag is closed and complete up to there: {bag_dir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    progress.done()
    figures: list[Path] = []
    if not args.no_plots:
        figures = make_figures(load_run_data(bag_dir), figures_dir)
    print("summary:")
    _table(
        [
            ("converged", "yes" if result.converged else "NO"),
            ("time to converge", "n/a" if result.time_to_converge is None else f"{result.time_to_converge:.2f} s"),
            ("final translation error", _fmt_mm(result.final_translation_error_m)),
            ("final rotation error", _fmt_deg(result.final_rotation_error_rad)),
            (
                "estimator accuracy (RMS vs truth)",
                f"{_fmt_mm(result.estimate_rms_translation_m)}, {_fmt_deg(result.estimate_rms_rotation_rad)}"
                f" ({result.estimator}, {result.frames} frames, {result.estimate_failures} failed)",
            ),
            ("time per controller status", ", ".join(f"{k} {v:.2f} s" for k, v in result.status_time.items())),
            ("real-time factor", f"{result.real_time_factor:.2f}x ({result.wall_time:.1f} s wall)"),
            ("bag", str(bag_dir)),
            ("figures", f"{figures_dir} ({len(figures)} PNG, overview.png)" if figures else "not made"),
        ],
        sys.stdout,
    )
    return 0 if result.converged else EXIT_NOT_CONVERGED


def _live_banner(url: str) -> None:
    print(f"live view: open Foxglove, Open connection > Foxglove WebSocket > {url}", flush=True)
    print("  (layout: Layouts > Import from file > foxglove/crs_pbvs_layout.json)", flush=True)


def _run_in_process_live(scenario: Any, bag_dir: Path, progress: Progress, args: argparse.Namespace) -> Any:
    """The in-process graph paced at ``args.rate`` x wall-clock time, served live by a Foxglove bridge."""
    from .bag.recording import GRAPH_TOPIC_TYPES
    from .experiment.graph import InProcessGraph
    from .live.bridge import BridgeTap, FoxgloveBridge

    if not args.rate > 0:
        raise CliError(f"--rate: expected a speed-up factor > 0, got {args.rate}")
    with InProcessGraph(scenario, bag_dir=bag_dir, image_rate=args.image_rate) as graph, \
            FoxgloveBridge(args.host, args.port) as bridge:
        topics = {t: GRAPH_TOPIC_TYPES[t] for t in graph.topics}
        graph.add_tap(BridgeTap(bridge, topics, scenario.T_tool0_camera, scenario.T_base_object,
                                lambda: graph.now_ns))
        _live_banner(bridge.url)
        wall0 = time.monotonic()

        def paced(t: float, tr: float, rot: float, status: str) -> None:
            ahead = t / args.rate - (time.monotonic() - wall0)
            if ahead > 0:
                time.sleep(ahead)
            progress(t, tr, rot, status)

        return graph.run(progress=paced, progress_period=0.02)


def _run_multiprocess_live(scenario: Any, bag_dir: Path, progress: Progress, args: argparse.Namespace) -> Any:
    """The multi-process graph on wall-clock time, with ``foxglove_bridge_node`` as one more process."""
    from .experiment.multiprocess import MultiProcessGraph
    from .experiment.scenario import Scenario

    assert isinstance(scenario, Scenario)
    extra = {"vision_sim": ["-p", f"image_rate:={args.image_rate}"]}
    with MultiProcessGraph(scenario, bag_dir=bag_dir, extra_args=extra, bridge=(args.host, args.port)) as graph:
        _live_banner(f"ws://{args.host}:{args.port}")
        return graph.run(progress=progress)


# -- params -------------------------------------------------------------------------------------------------


def cmd_params(args: argparse.Namespace) -> int:
    from .experiment.parameters import params_file_text, scenario_parameters, scenario_with_overrides
    from .experiment.scenario import load_scenario

    scenario = scenario_with_overrides(load_scenario(args.scenario), estimator=args.estimator)
    text = params_file_text(scenario_parameters(scenario))
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        print(text, end="")
    return 0


# -- plot ---------------------------------------------------------------------------------------------------


def cmd_plot(args: argparse.Namespace) -> int:
    from .experiment.plots import make_figures
    from .experiment.rundata import load_run_data

    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.parent / f"{bag.name.removesuffix('.mcap')}_figures"
    written = make_figures(load_run_data(bag), out)
    if args.animate:
        from .scene.figure import scene_animation, scene_figure

        written.append(scene_figure(bag, out / "scene.png"))
        written.append(scene_animation(bag, out / "scene.gif", frames=args.frames))
    for path in written:
        print(path)
    return 0


# -- compare ----------------------------------------------------------------------------------------------


def cmd_compare(args: argparse.Namespace) -> int:
    from .experiment.plots import plot_estimator_comparison
    from .experiment.reestimate import estimator_errors, reestimate_bag

    names = _estimators(args.estimators)
    bag = Path(args.bag)
    stem = bag.name.removesuffix(".mcap")
    out_bag = Path(args.out) if args.out else bag.parent / f"{stem}_compare"
    if out_bag.exists():
        raise CliError(f"{out_bag}: already exists; choose another --out")
    summary = reestimate_bag(bag, out_bag, names)
    print(f"{summary.frames} recorded images of {bag} re-estimated; estimates written to {out_bag}")
    print(summary.table())
    series = estimator_errors(summary)
    if not series:
        print("no /ground_truth/object_pose in the bag: no error figure")
        return 0
    figure = plot_estimator_comparison(
        series, out_bag.parent / f"{out_bag.name}_errors.png", f"estimators on the same images: {stem}"
    )
    print(f"figure: {figure}")
    return 0


# -- bag tools ---------------------------------------------------------------------------------------------

#: Subcommands handled by the bag tool (``crs_pbvs.bag.cli``), with the name they have there.
BAG_COMMANDS = {"info": "info", "repair": "repair", "replay": "replay", "reestimate": "reestimate"}


# -- sweep -------------------------------------------------------------------------------------------------


def cmd_sweep(args: argparse.Namespace) -> int:
    from .experiment.scenario import load_scenario
    from .experiment.sweep import SweepCaseError, SweepInterrupted, load_sweep, run_sweep, shorthand_spec
    from .experiment.sweep_progress import ProgressPrinter

    if args.sweep is not None:
        spec = load_sweep(args.sweep)
        given = [f for f, v in (("--scenario", args.scenario), ("--runs", args.runs), ("--estimators", args.estimators),
                                ("--seed", args.seed)) if v is not None]
        if given:
            raise CliError(f"{', '.join(given)}: the sweep file {args.sweep} defines the grid; drop the option(s)")
        stem = Path(args.sweep).stem
    else:
        base = load_scenario(args.scenario)
        names = _estimators(args.estimators) if args.estimators else None
        spec = shorthand_spec(base, 20 if args.runs is None else args.runs, estimators=names, seed=args.seed or 0)
        stem = Path(args.scenario).stem if args.scenario else "sweep"
    out = Path(args.out) if args.out else Path("out") / "sweeps" / f"{stem}_{datetime.now():%Y%m%d_%H%M%S}"
    local = f"a local cluster of {args.jobs or os.cpu_count()} worker(s)"
    where = args.scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or local
    print(f"sweep {stem}: results in {out}/results.parquet; running on {where}", flush=True)
    printer = ProgressPrinter(sys.stdout)
    t0 = time.perf_counter()
    try:
        report = run_sweep(spec, out, scheduler=args.scheduler, workers=args.jobs, bags=args.bags,
                           connect_timeout=args.connect_timeout, progress=printer, title=stem)
    except SweepInterrupted as exc:
        printer.done()
        print(f"crs-pbvs: {exc}; run the same command again to finish it", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SweepCaseError as exc:
        printer.done()
        print(f"crs-pbvs: sweep stopped: {exc}; the finished cases are in {out}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    printer.done()
    print(f"{report.ran} case(s) run, {report.already_done} found in {out}, in {time.perf_counter() - t0:.1f} s"
          + (f" on {report.workers} worker(s), efficiency {report.efficiency:.2f}" if report.ran else ""))
    print(report.summary)
    for path in report.figures:
        print(f"figure: {path}")
    if report.lost:
        print(f"crs-pbvs: {len(report.lost)} case(s) lost (their workers kept dying): {report.lost[:20]}; "
              "run the same command again to retry them", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    return 0


# -- parser ------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crs-pbvs", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario on the ROS 2 graph, record it, plot it, summarise it")
    run.add_argument("scenario", nargs="?", help="scenario YAML file (default: the paper's experiment)")
    run.add_argument("--estimator", help="override the scenario's estimator (posit, posit_refined, epnp, ekf, "
                     "posit_ransac)")
    run.add_argument("--pixel-noise", type=float, help="override the pixel noise (standard deviation, px)")
    run.add_argument("--seed", type=int, help="override the noise seed")
    run.add_argument("--realtime", action="store_true", help="separate processes on wall-clock time")
    run.add_argument("--out", default="bags", help="folder for the bag and its figures (default: bags)")
    run.add_argument("--name", help="bag name (default: <scenario>_<estimator>_<date>_<time>)")
    run.add_argument("--no-plots", action="store_true", help="do not write the figures")
    run.add_argument("--live", action="store_true",
                     help="serve the run live to Foxglove (foxglove_bridge; in-process: paced by --rate)")
    run.add_argument("--rate", type=float, default=1.0,
                     help="--live in-process: simulated seconds per wall-clock second (default 1)")
    run.add_argument("--host", default="127.0.0.1", help="--live: address to listen on (default 127.0.0.1)")
    run.add_argument("--port", type=int, default=8765, help="--live: WebSocket port (default 8765; 0: any free)")
    run.add_argument("--image-rate", type=float, default=10.0,
                     help="--live: rate of the rendered /camera/image/compressed, Hz (default 10; 0: none)")
    run.set_defaults(func=cmd_run)

    params = sub.add_parser("params", help="a scenario's node parameters as a ROS 2 --params-file (YAML)")
    params.add_argument("scenario", nargs="?", help="scenario YAML file (default: the paper's experiment)")
    params.add_argument("--estimator", help="override the scenario's estimator")
    params.add_argument("-o", "--output", help="write to this file (default: standard output)")
    params.set_defaults(func=cmd_params)

    plot = sub.add_parser("plot", help="write the figures of a bag as PNG files")
    plot.add_argument("bag", help="bag folder or .mcap file")
    plot.add_argument("--out", help="output folder (default: <bag>_figures beside the bag)")
    plot.add_argument("--animate", action="store_true",
                      help="also the 3D scene and rendered camera view: scene.png and the animation scene.gif")
    plot.add_argument("--frames", type=int, default=60, help="--animate: frames of the GIF (default 60, 10 per s)")
    plot.set_defaults(func=cmd_plot)

    compare = sub.add_parser("compare", help="re-run estimators on the recorded images of a bag; table and figure")
    compare.add_argument("bag", help="bag folder or .mcap file with /camera/features")
    compare.add_argument("--estimators", default="posit,posit_refined,epnp,ekf", help="comma-separated names")
    compare.add_argument("--out", help="output bag (default: <bag>_compare beside the bag)")
    compare.set_defaults(func=cmd_compare)

    sweep = sub.add_parser("sweep", help="a grid of servo cases on Dask (local or --scheduler); Parquet results")
    sweep.add_argument("sweep", nargs="?", help="sweep YAML file (axes, start poses, base scenario); "
                       "without it, --runs/--estimators/--seed make the grid")
    sweep.add_argument("--out", help="results folder; a rerun with the same folder runs only the missing cases "
                       "(default: out/sweeps/<name>_<date>_<time>)")
    sweep.add_argument("--scheduler", help="address of an existing Dask scheduler, tcp://HOST:PORT "
                       "(default: $DASK_SCHEDULER_ADDRESS, else a local cluster)")
    sweep.add_argument("--jobs", type=int, help="local cluster: worker processes (default: one per core)")
    sweep.add_argument("--bags", action="store_true", help="a bag per case in <out>/bags (on the worker's disk)")
    sweep.add_argument("--connect-timeout", type=float, default=10.0, help="seconds to reach a scheduler (default 10)")
    sweep.add_argument("--scenario", help="shorthand grid: base scenario YAML (default: the paper's experiment)")
    sweep.add_argument("--runs", type=int, help="shorthand grid: random start poses per estimator (default 20)")
    sweep.add_argument("--estimators", help="shorthand grid: comma-separated estimators (default: the scenario's)")
    sweep.add_argument("--seed", type=int, help="shorthand grid: seed of the start poses (default 0)")
    sweep.set_defaults(func=cmd_sweep)

    for name, help_text in (
        ("info", "what `ros2 bag info` prints, for a bag folder or .mcap file"),
        ("repair", "recover every complete chunk of a damaged bag; rebuild metadata.yaml"),
        ("replay", "publish a bag's messages again with their timing (--rate, --start-offset, --topics, "
                   "--remap FROM:=TO, --loop, --clock [HZ])"),
        ("reestimate", "run estimators over a bag's recorded features and write a new bag"),
    ):
        sub.add_parser(name, help=help_text, add_help=False)  # parsed by crs_pbvs.bag.cli
    return p


def main(argv: Sequence[str] | None = None, *, handler: Callable[[argparse.Namespace], int] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    if words and words[0] in BAG_COMMANDS:
        from .bag.cli import main as bag_main

        _ros_environment()
        return bag_main([BAG_COMMANDS[words[0]], *words[1:]], prog="crs-pbvs")
    parser = build_parser()
    args = parser.parse_args(words)
    _ros_environment()
    func = handler or args.func
    try:
        return int(func(args))
    except (CrsValueError, OSError) as exc:
        text = str(exc).replace("\n", " ")
        print(f"crs-pbvs: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("crs-pbvs: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
