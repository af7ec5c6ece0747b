"""``hil run``, ``hil sweep`` and ``hil report``."""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from aeb_hil.bus.errors import HilError
from aeb_hil.bus.recorder import TRACE_SUFFIXES
from aeb_hil.bus.rt import MODES as RT_MODES
from aeb_hil.hil_runner import ncap
from aeb_hil.hil_runner.scenario import (
    FIELDS,
    GNSS_MODES,
    MODES,
    RADARS,
    SYSTEMS,
    VARIANTS,
    Scenario,
)
from aeb_hil.hil_runner.sweep import (
    EXECUTORS,
    GRIDS,
    SCENARIO_GRID_PREFIX,
    SPECIAL_GRIDS,
    grid_scenarios,
    scored,
    summarise,
    sweep,
    world_name,
)
from aeb_hil.plant.world import DEFAULT_LEAD_TIME_S

SERIES_STEP_S = 0.01  # time series in the result JSON are decimated to the ECU period


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from aeb_hil.bus.config import add_bus_arguments

    p = sub.add_parser("run", help="one closed-loop run", description="One closed-loop run.")
    p.add_argument(
        "--system", choices=SYSTEMS, default="type-a", help="AEB logic of the built-in ECU"
    )
    p.add_argument(
        "--field",
        choices=FIELDS,
        default=None,
        help="the paper's intersection: open, or a building at the corner (default: obstructed)",
    )
    p.add_argument(
        "--ncap",
        choices=ncap.SIDES,
        default=None,
        metavar="SIDE",
        help="Euro NCAP CCCscp as the protocol draws it, farside or nearside: its vehicles, "
        "synchronisation and parked cars (instead of the paper's intersection)",
    )
    p.add_argument("--mu", type=float, default=0.85, metavar="MU", help="true road friction")
    p.add_argument(
        "--mu-map",
        type=float,
        default=None,
        metavar="MU",
        help="friction the active map reports (default: --mu)",
    )
    p.add_argument(
        "--ego-kph", type=float, default=None, metavar="KPH", help="ego speed, km/h (default: 60.0)"
    )
    p.add_argument(
        "--target-kph",
        type=float,
        default=None,
        metavar="KPH",
        help="target speed, km/h (default: 60.0)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="FILE.xosc",
        help="run an OpenSCENARIO 1.x crossing scenario (docs/openscenario.md) instead of the "
        "paper's intersection; its speeds and start come from the file",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="--scenario: set one of the file's ParameterDeclarations (repeatable; default: none)",
    )
    p.add_argument(
        "--latency-ms", type=float, default=10.0, metavar="MS", help="5G link latency, ms"
    )
    p.add_argument(
        "--loss", type=float, default=0.0, metavar="P", help="5G message loss probability, 0-1"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of every random source of the run")
    p.add_argument(
        "--gnss",
        choices=GNSS_MODES,
        default="rtk",
        help="GNSS error model: RTK (0.1 m), standalone (metres, correlated over minutes and "
        "common to both cars), standalone-paper (the paper's terms as printed: ~2 m jitter)",
    )
    p.add_argument(
        "--variant",
        choices=VARIANTS,
        default="collision",
        help="target motion: on a collision course, crossing ahead/behind, parallel, ...",
    )
    p.add_argument(
        "--gnss-outage-s",
        type=float,
        default=None,
        metavar="S",
        help="GNSS (ego and V2V) silent from this simulated time on, s",
    )
    p.add_argument("--radar-dropout", choices=RADARS, default=None, help="this radar sends nothing")
    p.add_argument(
        "--lead-s",
        type=float,
        default=None,
        metavar="S",
        help="time to the nominal impact at the start, at constant speeds (Euro NCAP's initial "
        "TTC); a brake request in the first second makes the run INVALID "
        f"(default: {DEFAULT_LEAD_TIME_S:g})",
    )
    p.add_argument(
        "--kill",
        default=None,
        metavar="NODE@S",
        help="fault injection: kill the DUT (ecu or dut) or the plant S simulated seconds "
        "after the scenario start, e.g. ecu@2.5",
    )
    p.add_argument(
        "--mode",
        choices=MODES,
        default="lockstep",
        help="inprocess (one process, fastest), lockstep (processes on a bus, stepped by "
        "HIL_Tick) or realtime (wall clock)",
    )
    p.add_argument(
        "--dut",
        choices=("builtin", "external"),
        default="builtin",
        help="our ECU emulator, or yours on the bus (docs/dut-contract.md)",
    )
    p.add_argument(
        "--dut-cmd",
        default=None,
        metavar="CMD",
        help="command that starts the external ECU (it gets the bus in CAN_INTERFACE/"
        "CAN_CHANNEL); without it, start your ECU yourself",
    )
    p.add_argument(
        "--start-timeout",
        type=_positive_seconds,
        default=3.0,
        metavar="S",
        help="seconds the plant waits for the DUT's first answer (HIL_TickDone in lockstep, "
        "AEB_BrakeRequest in realtime); a DUT silent longer FAILs (default %(default)g)",
    )
    p.add_argument(
        "--actuation",
        choices=("pedal", "decel"),
        default="pedal",
        help="how the built-in ECU brakes: the PI controller's pedal command (the paper) or a "
        "deceleration request the ESC tracks (default %(default)s)",
    )
    p.add_argument(
        "--rt",
        choices=RT_MODES,
        default="auto",
        help="realtime: the plant and the built-in ECU keep the garbage collector out of their "
        "loops (auto), also take SCHED_FIFO when permitted (fifo), or neither (off); the result "
        "says which were in force (default %(default)s)",
    )
    p.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="FILE",
        help="record the bus (.log/.asc/.blf/.mf4)",
    )
    p.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="write the result JSON here"
    )
    p.add_argument(
        "--plot", type=Path, default=None, metavar="FILE", help="write a PNG of the run here"
    )
    add_bus_arguments(p)
    p.set_defaults(func=cmd_run)

    s = sub.add_parser("sweep", help="many runs over a grid", description="Sweep a grid.")
    s.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="FILE.xosc",
        help="sweep an OpenSCENARIO ParameterValueDistribution (or run one scenario file) "
        "instead of a --grid (docs/openscenario.md)",
    )
    s.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="--scenario: set a parameter of every run (repeatable; default: none)",
    )
    s.add_argument(
        "--grid",
        choices=sorted((*GRIDS, *SPECIAL_GRIDS)),
        default=None,
        help="paper (the default): 12 x 12 ego/target speeds 5-60 km/h; ncap-cccscp: Euro NCAP "
        "crossing; nuisance: targets that must not make the AEB brake; faults: fault injection",
    )
    s.add_argument("--system", nargs="+", choices=SYSTEMS, default=["radar"], help="AEB logics")
    s.add_argument(
        "--field",
        nargs="+",
        choices=FIELDS,
        default=None,
        help="the paper's fields (default: obstructed; not for ncap-cccscp)",
    )
    s.add_argument(
        "--side",
        nargs="+",
        choices=ncap.SIDES,
        default=list(ncap.SIDES),
        help="ncap-cccscp: impact sides (default both)",
    )
    s.add_argument(
        "--mu", nargs="+", type=float, default=[0.85], metavar="MU", help="road frictions"
    )
    s.add_argument(
        "--mu-map",
        nargs="+",
        type=float,
        default=None,
        metavar="MU",
        help="active-map frictions (default: each --mu)",
    )
    s.add_argument("--mode", choices=MODES, default="inprocess", help="as for hil run")
    s.add_argument("--seed", type=int, default=0, help="seed of every run")
    s.add_argument(
        "-j",
        "--jobs",
        type=_positive_int,
        default=1,
        help="runs at once: inprocess worker processes, or lockstep lanes (each its own "
        "private broker, plant and ECU); realtime: 1",
    )
    s.add_argument("--executor", choices=EXECUTORS, default="local", help="where the runs execute")
    s.add_argument(
        "--json", type=Path, required=True, metavar="FILE", help="write all results here"
    )
    s.add_argument("--plot", type=Path, default=None, metavar="FILE", help="PNG of the grid map(s)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument(
        "--process-per-run",
        action="store_true",
        help="lockstep: start the broker, plant and ECU for every run, as hil run does (default: "
        "nodes that serve run after run, reset by HIL_RunControl between runs)",
    )
    s.set_defaults(func=cmd_sweep)

    r = sub.add_parser(
        "report",
        help="HTML report from result JSON files",
        description="A self-contained HTML report of hil run --json / hil sweep --json files.",
    )
    r.add_argument("results", nargs="+", type=Path, help="result JSON files")
    r.add_argument(
        "-o", "--output", type=Path, required=True, metavar="FILE", help="the HTML file to write"
    )
    r.set_defaults(func=cmd_report)


def series(truth: dict[str, Any], step_s: float = SERIES_STEP_S) -> dict[str, list[float]]:
    """Decimated time series for plots and reports."""
    import numpy as np

    t = np.asarray(truth["t_s"])
    stride = max(1, round(step_s / float(np.median(np.diff(t))))) if t.size > 1 else 1
    keys = (
        "t_s",
        "ego_speed_mps",
        "ego_front_to_conflict_m",
        "decel_request_mps2",
        "brake_pedal_cmd",
    )
    out = {k: np.asarray(truth[k])[::stride].round(5).tolist() for k in keys}
    out["ego_decel_mps2"] = (-np.asarray(truth["ego_accel_mps2"])[::stride]).round(5).tolist()
    for key in ("ecu_state", "ecu_stage", "ecu_ttc_s"):  # what the DUT said (plots)
        if key in truth:
            values = np.asarray(truth[key])[::stride].round(5)
            out[key] = [None if math.isnan(v) else float(v) for v in values]
    if "target_y_m" in truth and "target_heading_rad" in truth:
        # the target centre's distance to the ego's path (the x axis), along its own heading
        y = np.asarray(truth["target_y_m"])[::stride]
        heading = np.asarray(truth["target_heading_rad"])[::stride]
        out["target_to_path_m"] = (-y * np.sin(heading)).round(5).tolist()
    for key in ("ego_x_m", "target_x_m", "target_y_m", "target_heading_rad"):  # the plan view
        if key in truth:
            out[key] = np.asarray(truth[key])[::stride].round(4).tolist()
    return out


def _check_suffix(path: Path | None) -> None:
    if path is not None and path.suffix.lower() not in TRACE_SUFFIXES:
        raise HilError(f"{path}: unknown trace format (use {', '.join(TRACE_SUFFIXES)})")


#: Scenario field -> the hil run option that sets it (error messages speak the CLI's names)
OPTION_OF_FIELD = {
    "system": "--system",
    "field": "--field",
    "mu": "--mu",
    "mu_map": "--mu-map",
    "ego_kph": "--ego-kph",
    "target_kph": "--target-kph",
    "latency_ms": "--latency-ms",
    "loss": "--loss",
    "seed": "--seed",
    "mode": "--mode",
    "gnss_mode": "--gnss",
    "variant": "--variant",
    "gnss_outage_s": "--gnss-outage-s",
    "radar_dropout": "--radar-dropout",
    "lead_s": "--lead-s",
}


def cli_message(text: str) -> str:
    """A Scenario error in the command line's terms: ``--ego-kph: -5.0 is out of range (0-200
    km/h)`` rather than ``ego_kph: ... (ego_speed_mps must be in (0, 55.556] m/s ...)``."""
    name, sep, rest = text.partition(": ")
    option = OPTION_OF_FIELD.get(name)
    if not sep or option is None:
        return text
    match = re.fullmatch(r"(.*) is out of range \((.*)\)", rest)
    if match:
        value, inner = match.groups()
        human = re.search(r"\(([^()]*km/h[^()]*)\)", inner)  # the range in the user's units
        if human:
            limits = human.group(1)
        else:  # "mu: 3.0 outside (0, 1.5]", "lead_time_s must be >= 4.0 s": drop the SI name
            limits = re.sub(r", got .*$", "", inner)
            limits = re.sub(r"^\w+: \S+ ", "", limits)
            limits = re.sub(r"^[a-z_]+ (must be )?", "", limits)
        if limits[:1] in "([":
            return f"{option}: {value} is outside {limits}"
        return f"{option}: {value} is out of range ({limits})"
    return f"{option}: {rest}"


def check_outputs(*paths: Path | None, inputs: tuple[Path, ...] = ()) -> None:
    """Before any work: every output's directory exists and is writable, no output is an
    existing directory, and none is one of the inputs (``hil report a.json -o a.json`` used to
    overwrite its input with HTML)."""
    seen: set[Path] = set()
    sources = {p.resolve() for p in inputs}
    for path in paths:
        if path is None:
            continue
        target = path.resolve()
        if target in sources:
            raise HilError(f"{path}: is also an input; choose another output file")
        if target in seen:
            raise HilError(f"{path}: given for two outputs")
        seen.add(target)
        if target.is_dir():
            raise HilError(f"{path}: is a directory; give a file name")
        parent = target.parent
        if not parent.is_dir():
            raise HilError(f"{path}: directory {parent} does not exist")
        if not os.access(parent, os.W_OK) or (target.exists() and not os.access(target, os.W_OK)):
            raise HilError(f"{path}: not writable")


def _scenario(args: argparse.Namespace) -> Scenario:
    if args.ncap is not None and args.field is not None:
        raise HilError(
            "--field: the --ncap world has its own obstructions (the parked cars); "
            "the paper's building is not part of it"
        )
    layout = {"layout": "ncap-cccscp", "impact_side": args.ncap} if args.ncap else {}
    try:
        return Scenario(
            system=args.system,
            field=args.field or ("open" if args.ncap else "obstructed"),
            **layout,  # type: ignore[arg-type]
            mu=args.mu,
            mu_map=args.mu_map,
            ego_kph=60.0 if args.ego_kph is None else args.ego_kph,
            target_kph=60.0 if args.target_kph is None else args.target_kph,
            latency_ms=args.latency_ms,
            loss=args.loss,
            seed=args.seed,
            mode=args.mode,
            gnss_mode=args.gnss,
            variant=args.variant,
            gnss_outage_s=args.gnss_outage_s,
            radar_dropout=args.radar_dropout,
            lead_s=DEFAULT_LEAD_TIME_S if args.lead_s is None else args.lead_s,
        )
    except ValueError as exc:
        raise HilError(cli_message(str(exc))) from None


def parse_params(items: Sequence[str]) -> dict[str, str]:
    """``--param NAME=VALUE`` options as a dict (the last of a repeated name wins)."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise HilError(f"--param: {item!r} is not NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def _openscenario_run(args: argparse.Namespace) -> tuple[Scenario, dict[str, Any]]:
    """The run of ``--scenario FILE`` (one file, not a distribution) and its record entry."""
    from aeb_hil.hil_runner.openscenario import load

    given = [
        opt
        for opt, value in (
            ("--ego-kph", args.ego_kph),
            ("--target-kph", args.target_kph),
            ("--lead-s", args.lead_s),
            ("--field", args.field),
            ("--ncap", args.ncap),
        )
        if value is not None
    ]
    if given:
        raise HilError(
            f"{given[0]}: --scenario takes the world, speeds and start from the file; "
            "set its parameters with --param NAME=VALUE"
        )
    base = _scenario(args)
    runs = load(args.scenario, parse_params(args.param), replace(base, field="open"))
    if len(runs) != 1:
        raise HilError(
            f"{args.scenario}: a ParameterValueDistribution of {len(runs)} runs: use hil sweep "
            "--scenario"
        )
    return runs[0].scenario, runs[0].record()


def cmd_run(args: argparse.Namespace) -> int:
    from aeb_hil.bus.config import bus_config_from_args
    from aeb_hil.hil_runner.sim import run

    _check_suffix(args.trace)
    check_outputs(args.json, args.plot, args.trace)
    openscenario: dict[str, Any] | None = None
    if args.scenario is not None:
        scenario, openscenario = _openscenario_run(args)
    elif args.param:
        raise HilError("--param: only with --scenario FILE.xosc")
    else:
        scenario = _scenario(args)
    external = args.dut == "external"
    if args.dut_cmd and not external:
        raise HilError("--dut-cmd needs --dut external")
    bus_config = None
    if scenario.mode != "inprocess":
        bus_config = bus_config_from_args(args)
    started = time.monotonic()
    result = run(
        scenario,
        bus_config=bus_config,
        trace=args.trace,
        dut_cmd=args.dut_cmd,
        dut_external=external,
        start_timeout_s=args.start_timeout,
        kill=args.kill,
        actuation=args.actuation,
        rt=args.rt,
    )
    wall_s = time.monotonic() - started
    record = dict(result.record)
    record["wall_s"] = round(wall_s, 3)
    record["dut"] = args.dut_cmd or ("external (started by hand)" if external else "builtin")
    if openscenario is not None:
        record["openscenario"] = openscenario
    record.update(provenance())
    print(format_verdict(record))
    if openscenario is not None and openscenario["ignored"]:
        print(f"  ignored from {args.scenario.name}: {'; '.join(openscenario['ignored'])}")
    if args.trace is not None:
        print(f"trace: {args.trace} ({result.trace_frames} frames)")
    if args.json is not None:
        out = {**record, "series": series(result.truth)}
        args.json.write_text(json.dumps(out, indent=1))
        print(f"json: {args.json}")
    if args.plot is not None:
        from aeb_hil.hil_runner.plots import plot_run

        plot_run({**record, "series": series(result.truth)}, args.plot)
        print(f"plot: {args.plot}")
    return exit_status(record)


EXIT_INVALID = 3  # the bench could not run the scenario as specified (docs/dut-contract.md)


def provenance() -> dict[str, Any]:
    """Who made a result, for the report: tool version, git commit (None outside a checkout),
    UTC date."""
    import datetime
    import subprocess
    from importlib import metadata

    try:
        version: str | None = metadata.version("aeb-hil")
    except metadata.PackageNotFoundError:
        version = None
    commit = None
    try:
        proc = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if proc.returncode == 0 and proc.stdout.strip():
            commit = proc.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = None
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    return {"tool_version": version, "git_commit": commit, "date_utc": now.isoformat()}


def exit_status(record: dict[str, Any]) -> int:
    """0 for a valid run whatever its verdict, 3 for an INVALID one."""
    return EXIT_INVALID if record.get("verdict") == "INVALID" else 0


def _braking_text(r: dict[str, Any]) -> str:
    """Where the brakes acted and where the ego ended, in the distances the JSON gives: to the
    conflict point (where the paths cross) and to the near edge of the target's path."""
    start = r.get("brake_start_distance_m")
    head = (
        f"braking started {start:.1f} m before the conflict point"
        if start is not None
        else "the brakes never acted for the DUT"
    )
    stop, entry = r.get("stop_distance_m"), r.get("path_entry_speed_kph")
    if stop is not None:
        tail = f"stopped {stop:.2f} m before the target's path"
    elif entry is not None:
        tail = f"entered the target's path at {entry:.1f} km/h" + (
            "" if r.get("collision") else " (no contact: the target had gone)"
        )
    elif r.get("end_speed_kph") is not None and r.get("end_distance_to_path_m") is not None:
        speed, gap = r["end_speed_kph"], r["end_distance_to_path_m"]
        tail = (
            f"still at {speed:.1f} km/h {gap:.2f} m before the target's path when the run "
            f"ended ({r.get('end_reason') or 'end'})"
        )
    else:
        tail = "did not stop before the run ended"
    return f"{head}, {tail}"


def format_verdict(r: dict[str, Any]) -> str:
    def num(value: Any, fmt: str) -> str:
        return "-" if value is None else format(value, fmt)

    verdict = r.get("verdict") or ("FAIL" if r["collision"] else "PASS")
    reason = r.get("verdict_reason") or ""
    lines = [
        f"{verdict}: {reason}",
        f"  system={r['system']} {_world_text(r)} mu={r['mu']:g} mu_map={r['mu_map']:g} "
        f"ego={r['ego_kph']:g} km/h target={r['target_kph']:g} km/h mode={r['mode']}"
        + (f" bus={r['bus']}" if r.get("bus") else ""),
        f"  {'collision' if r['collision'] else 'no collision'}, impact speed "
        f"{r['impact_speed_kph']:.1f} km/h, min gap {r['min_gap_m']:.2f} m, "
        f"AEB {'activated' if r['aeb_activated'] else 'not activated'}",
        f"  {_braking_text(r)}",
        f"  peak decel {r['peak_decel_mps2']:.2f} m/s^2, peak jerk {r['peak_jerk_mps3']:.0f} "
        f"m/s^3, {r['duration_s']:.2f} s simulated ({r.get('end_reason', '')})",
    ]
    for fault in r.get("dut_faults") or ():
        lines.append(f"  DUT fault {fault['kind']} at {fault['t_s']:.3f} s: {fault['detail']}")
    for text in r.get("invalid_reasons") or ():
        lines.append(f"  invalid: {text}")
    return "\n".join(lines)


def _world_text(r: dict[str, Any]) -> str:
    """``field=obstructed``, ``ncap=farside`` or ``scenario=CCCscp.xosc``."""
    source = r.get("openscenario")
    if isinstance(source, dict) and source.get("file"):
        return f"scenario={Path(str(source['file'])).name}"
    if r.get("impact_side"):
        return f"ncap={r['impact_side']}"
    return f"field={r['field']}"


def cmd_sweep(args: argparse.Namespace) -> int:
    check_outputs(args.json, args.plot)
    mu_maps = args.mu_map if args.mu_map else [None]
    if args.scenario is not None:
        grid, scenarios = _scenario_sweep(args, mu_maps)
    else:
        if args.param:
            raise HilError("--param: only with --scenario FILE.xosc")
        grid = args.grid or "paper"
        if grid == "ncap-cccscp" and args.field is not None:
            raise HilError(
                "--field: the ncap-cccscp grid runs the protocol's own world (its parked cars); "
                "choose its impact sides with --side"
            )
        scenarios = grid_scenarios(
            grid,
            systems=args.system,
            fields=args.field or ["obstructed"],
            mus=args.mu,
            mu_maps=mu_maps,
            base=Scenario(mode=args.mode, seed=args.seed),
            sides=args.side,
        )
    started = time.monotonic()
    runs = sweep(
        scenarios,
        jobs=args.jobs,
        executor=args.executor,
        progress=not args.no_progress,
        reuse_nodes=not args.process_per_run,
    )
    wall_s = time.monotonic() - started
    summary = summarise(runs, grid)
    simulated_s = sum(float(r.get("duration_s", 0.0)) for r in runs if "error" not in r)
    summary.update(
        {
            "wall_s": round(wall_s, 2),
            "runs_per_s": round(len(runs) / wall_s, 2),
            "simulated_s": round(simulated_s, 3),
            "sim_per_wall": round(simulated_s / wall_s, 2),
        }
    )
    summary.update({"mode": args.mode, "seed": args.seed, **provenance()})
    if args.mode == "lockstep":
        summary["lockstep_nodes"] = "per-run" if args.process_per_run else "persistent"
    args.json.write_text(json.dumps({"grid": grid, "runs": runs, "summary": summary}, indent=1))
    for g in summary["groups"]:
        score = f", score {100 * g['score']:.1f} %" if "score" in g else ""
        print(
            f"{g['system']:>7} {g['field']:>10} mu={g['mu']:g} map={g['mu_map'] or g['mu']:g}: "
            f"{g['avoided']}/{g['cells']} avoided, {g['collisions']} collisions, "
            f"{g['passed']} PASS / {g['failed']} FAIL / {g['invalid']} INVALID"
            f"{', ' + str(g['errors']) + ' errors' if g['errors'] else ''}{score}"
        )
    if scored(grid):
        print(cell_tables(runs))
    print(
        f"{len(runs)} runs in {wall_s:.1f} s ({len(runs) / wall_s:.2f} runs/s), "
        f"{simulated_s:.1f} s simulated: {simulated_s / wall_s:.2f}x real time ({args.mode}"
        f"{', nodes started per run' if args.process_per_run and args.mode == 'lockstep' else ''}"
        f"); json: {args.json}"
    )
    if args.plot is not None:
        from aeb_hil.hil_runner.plots import plot_sweep

        plot_sweep({"grid": grid, "runs": runs}, args.plot)
        print(f"plot: {args.plot}")
    errors = sum(g["errors"] for g in summary["groups"])
    if errors:
        first = next(r["error"] for r in runs if "error" in r)
        raise HilError(f"{errors} runs failed; first: {first}")
    return 0


def cell_tables(runs: Sequence[dict[str, Any]]) -> str:
    """Per group, the NCAP cells: a row per ego speed, a column per target speed; ``pass``
    (impact speed 0), the impact speed in km/h, or ``err`` for a run that failed."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in runs:
        groups.setdefault((r.get("system"), world_name(r), r.get("mu")), []).append(r)
    lines = []
    for (system, world, mu), rs in groups.items():
        egos = sorted({float(r["ego_kph"]) for r in rs})
        targets = sorted({float(r["target_kph"]) for r in rs})
        cells: dict[tuple[float, float], str] = {}
        for r in rs:
            key = (float(r["ego_kph"]), float(r["target_kph"]))
            if "error" in r:
                text = "err"
            elif r.get("collision"):
                text = f"{float(r['impact_speed_kph']):.0f}"
            else:
                text = "pass"
            cells[key] = text if key not in cells else f"{cells[key]}/{text}"
        lines.append(
            f"{system}, {world}, mu={mu:g}: impact speed [km/h] per cell (pass: no impact)"
        )
        lines.append("  ego\\target " + " ".join(f"{t:>5g}" for t in targets))
        for e in egos:
            row = " ".join(f"{cells.get((e, t), '-'):>5}" for t in targets)
            lines.append(f"  {e:>11g} {row}")
    return "\n".join(lines)


def _scenario_sweep(
    args: argparse.Namespace, mu_maps: Sequence[float | None]
) -> tuple[str, list[Scenario]]:
    """``hil sweep --scenario FILE``: every run of the file for every system, mu and map mu;
    each run's label names the parameters that vary between its runs."""
    from aeb_hil.hil_runner.openscenario import load

    if args.grid is not None or args.field is not None:
        option = "--grid" if args.grid is not None else "--field"
        raise HilError(f"{option}: --scenario takes its runs and world from the file")
    cells = load(args.scenario, parse_params(args.param))
    varying = sorted(
        {k for cell in cells for k, v in cell.parameters.items() if v != cells[0].parameters.get(k)}
    )
    scenarios = []
    for system, mu, mu_map in itertools.product(args.system, args.mu, mu_maps):
        for cell in cells:
            label = " ".join(f"{k}={cell.parameters[k]}" for k in varying if k in cell.parameters)
            try:
                scenarios.append(
                    replace(
                        cell.scenario,
                        system=system,
                        mu=mu,
                        mu_map=mu_map,
                        mode=args.mode,
                        seed=args.seed,
                        label=label,
                    )
                )
            except ValueError as exc:
                raise HilError(f"{args.scenario}: {cli_message(str(exc))}") from None
    return f"{SCENARIO_GRID_PREFIX}{args.scenario.name}", scenarios


def cmd_report(args: argparse.Namespace) -> int:
    from aeb_hil.hil_runner.report import write_report

    check_outputs(args.output, inputs=tuple(args.results))
    write_report(args.results, args.output)
    print(f"report: {args.output}")
    return 0
