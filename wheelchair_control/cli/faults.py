"""
``wheelchair-faults``: the fault campaign over the whole simulated chain (issue 9).

::

    wheelchair-faults [--classes A,B,...] [--injections 10] [--seed 0] [--json OUT]
                      [--report RELIABILITY.md] [--out DIR] [--list]

For each fault class (all by default; ``--list`` prints them) one ``sim-can`` chain is built
(controller, CAN bridge, simulated drives on python-can's virtual bus, simulated chair, a bag
recorder), the fault is injected ``--injections`` times at seeded random instants and speeds
up to the configured maximum, and each injection is measured from the chair's ground truth
(:mod:`wheelchair_control.core.fault_metrics`).  ``--json OUT`` writes
``{"classes": {"<class>": {"injections", "runaways", "unrequested_resumes",
"max_stop_distance_m", "d_max_m", "max_time_to_standstill_s", "passed", ...}}}``;
``--report FILE`` puts the table between the markers of FILE and writes the speed plot
beside it (``reliability_speed.png``).  Bags go to ``--out`` (default ``out/faults``).

``--search N [--seed S] [--jobs J] [--json OUT] [--cases DIR] [--shrink]`` runs instead the
deterministic search over N random fault schedules of the whole chain on one fake clock
(:mod:`wheelchair_control.chain`, no ROS): it prints each invariant's tally (schedules that
broke it) and worst margin, and each violating schedule as JSON; ``--json OUT`` writes
``{"search": {"schedules": N, "violations": {"<invariant>": count, ...}, "simulated_s": ...,
"cpu_s": ...}}``; ``--cases DIR`` writes each violating schedule there as a regression case
(shrunk first with ``--shrink``).

``--deployment processes [--ways three_processes,one_process]`` runs instead the classes of
the deployment that ships (:mod:`wheelchair_control.faults.deployment`): the chair's nodes
in their own processes as ``chair.launch.py`` starts them, both ways, with the chair's params
files, the simulated drives and chair in this process on a localhost bus server; one class at
a time (clock steps and CPU starvation take the whole machine); ``--report`` fills its own part
of the file, ``--json`` keys the classes ``<way>/<class>``.

Exit status: 0 when every class passed (no invariant broke), 1 when one failed, 2 on a usage
error.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import sys
import time
from typing import Any, Sequence

EXIT_FAILED = 1
EXIT_USAGE = 2
#: File name of the plot, beside the report.
PLOT_NAME = 'reliability_speed.png'
#: File name of the process deployment's plot.
DEPLOYMENT_PLOT_NAME = 'reliability_deployment_speed.png'


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line (module docstring)."""
    parser = argparse.ArgumentParser(prog='wheelchair-faults',
                                     description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--classes', default='', help='comma-separated fault classes '
                        '(default: all)')
    parser.add_argument('--injections', type=int, default=10, help='injections per class')
    parser.add_argument('--seed', type=int, default=0, help='seed of instants and speeds')
    parser.add_argument('--json', type=Path, metavar='OUT', help='results JSON to write')
    parser.add_argument('--report', type=Path, metavar='RELIABILITY.md',
                        help='Markdown file to put the table in (and the plot beside it)')
    parser.add_argument('--out', type=Path, default=Path('out/faults'),
                        help='directory of the bags')
    parser.add_argument('--no-bags', action='store_true', help='do not record bags')
    parser.add_argument('--jobs', type=int, default=1,
                        help='classes run at once, each chain in its own process and ROS domain')
    parser.add_argument('--deployment', choices=('chain', 'processes'), default='chain',
                        help="chain: the in-process sim-can chain; processes: the chair's "
                        'nodes in their own processes (module docstring)')
    parser.add_argument('--ways', default='three_processes,one_process',
                        help='with --deployment processes: which ways of chair.launch.py')
    parser.add_argument('--availability', type=float, metavar='MINUTES',
                        help="with --deployment processes: drive the chair's trajectories "
                        'for MINUTES under a competing load, count the stops nobody asked for')
    parser.add_argument('--no-load', action='store_true',
                        help='with --availability: without the competing load')
    parser.add_argument('--realtime-priority', type=int, metavar='N',
                        help="with --availability: the bridge's realtime.priority, the "
                        "controller's N - 10 (0: both off; default: the chair files')")
    parser.add_argument('--windows', type=Path, help=argparse.SUPPRESS)  # a job's plot data
    parser.add_argument('--list', action='store_true', help='list the classes and exit')
    parser.add_argument('--search', type=int, metavar='N',
                        help='run the deterministic search over N random fault schedules '
                        'instead of the campaign')
    parser.add_argument('--cases', type=Path, metavar='DIR',
                        help='with --search: write each violating schedule to DIR')
    parser.add_argument('--shrink', action='store_true',
                        help='with --search --cases: shrink each violating schedule first')
    return parser.parse_args(argv)


def search_main(args: argparse.Namespace) -> int:
    """Run ``--search`` (module docstring); return the exit status."""
    import json

    from wheelchair_control.chain.search import save_case, search, summary_lines
    from wheelchair_control.chain.shrink import shrink

    if args.search < 1 or args.jobs < 1:
        print('wheelchair-faults: --search and --jobs must be >= 1', file=sys.stderr)
        return EXIT_USAGE
    result = search(args.search, seed=args.seed, jobs=args.jobs)
    for case in result.cases:
        print(f'schedule {case.index} broke ' + ', '.join(
            f'{name} at {v["t_s"]} s: {v["detail"]}' for name, v in case.violations.items()))
        print(case.schedule.to_json())
        if args.cases is not None:
            if args.shrink:
                first = min(case.violations, key=lambda n: case.violations[n]['t_s'])
                case.schedule = shrink(case.schedule, first)
            print(f'  saved as {save_case(args.cases, case, args.seed)}')
    print('\n'.join(summary_lines(result)), flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result.as_json(), indent=1) + '\n', encoding='utf-8')
    return EXIT_FAILED if result.cases else 0


def report_text(classes: dict[str, Any], meta: dict[str, Any], plot_name: str,
                descriptions: dict[str, str]) -> str:
    """Return the generated part of RELIABILITY.md."""
    from wheelchair_control.offline.fault_report import failure_notes, markdown_table

    failed = [n for n, c in classes.items() if not c['passed']]
    text = (f"Last run: `wheelchair-faults --injections {meta['injections']} --seed "
            f"{meta['seed']}`, {len(classes)} classes, {meta['wall_s']:.0f} s wall time; "
            f'{len(classes) - len(failed)} passed, {len(failed)} failed.\n\n')
    text += markdown_table(classes, descriptions)
    if failed:
        text += '\nWhy the failed classes failed (notes of their failed injections):\n\n'
        text += failure_notes(classes)
    text += f'\n![speed around the injections]({plot_name})\n'
    return text


def save_windows(path: Path, windows: dict[str, Any]) -> None:
    """Save the plot windows (class -> [(t, speed)]) to an ``.npz``."""
    import numpy as np
    arrays = {}
    for name, items in windows.items():
        for i, (t, s) in enumerate(items):
            arrays[f'{name}|{i}|t'] = t
            arrays[f'{name}|{i}|s'] = s
    np.savez_compressed(path, **arrays)


def load_windows(path: Path) -> dict[str, Any]:
    """Load what :func:`save_windows` saved."""
    import numpy as np
    out: dict[str, dict[int, list[Any]]] = {}
    with np.load(path) as data:
        for key in data.files:
            name, i, kind = key.split('|')
            pair = out.setdefault(name, {}).setdefault(int(i), [None, None])
            pair[0 if kind == 't' else 1] = data[key]
    return {name: [tuple(p) for _, p in sorted(items.items())] for name, items in out.items()}


def run_jobs(names: list[str], args: argparse.Namespace, out_dir: Path | None
             ) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    Run the classes in ``args.jobs`` processes at once, one class per process.

    Each process gets its own ROS domain (the parent's ``ROS_DOMAIN_ID`` + 1 + slot, modulo
    101), so that two chains never see each other's topics; its output is printed when it ends.
    """
    import json
    import subprocess
    import tempfile

    base = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    work = Path(tempfile.mkdtemp(prefix='wheelchair-faults-'))
    pending = list(names)
    running: dict[int, tuple[str, subprocess.Popen[bytes], Path]] = {}
    summaries: dict[str, Any] = {}
    windows: dict[str, Any] = {}
    while pending or running:
        for slot in range(args.jobs):
            if slot in running or not pending:
                continue
            name = pending.pop(0)
            env = dict(os.environ, ROS_DOMAIN_ID=str((base + 1 + slot) % 101))
            cmd = [sys.executable, '-m', 'wheelchair_control.cli.faults', '--classes', name,
                   '--injections', str(args.injections), '--seed', str(args.seed),
                   '--json', str(work / f'{name}.json'), '--windows', str(work / f'{name}.npz')]
            cmd += ['--no-bags'] if out_dir is None else ['--out', str(out_dir)]
            log = work / f'{name}.log'
            with open(log, 'wb') as fh:
                running[slot] = (name, subprocess.Popen(cmd, env=env, stdout=fh,
                                                        stderr=subprocess.STDOUT), log)
        time.sleep(0.2)
        for slot, (name, proc, log) in list(running.items()):
            if proc.poll() is None:
                continue
            del running[slot]
            text = log.read_text(encoding='utf-8', errors='replace')
            print('\n'.join(line for line in text.splitlines()
                            if not line.startswith(('[INFO]', '[WARN]'))), flush=True)
            result = work / f'{name}.json'
            if result.exists():
                summaries.update(json.loads(result.read_text(encoding='utf-8'))['classes'])
                windows.update(load_windows(work / f'{name}.npz'))
            else:
                print(f'wheelchair-faults: {name}: the job ended with status {proc.returncode} '
                      'and no result', file=sys.stderr)
    return summaries, windows


def harness_error(name: str, err: Exception, description: str) -> dict[str, Any]:
    """Say a class's harness error and return its summary: failed, nothing measured."""
    print(f'{name}: harness error: {type(err).__name__}: {err}', flush=True)
    return {'injections': 0, 'runaways': None, 'unrequested_resumes': None,
            'max_stop_distance_m': None, 'd_max_m': None, 'max_time_to_standstill_s': None,
            'passed': False, 'error': f'{type(err).__name__}: {err}', 'description': description}


def print_class(name: str, c: dict[str, Any], wall_s: float) -> None:
    """Print a class's one-line result."""
    print(f'{name}: {"passed" if c["passed"] else "FAILED"}, runaways {c["runaways"]}, '
          f'unrequested resumes {c["unrequested_resumes"]}, max stop '
          f'{c["max_stop_distance_m"]} m, d_max {c["d_max_m"]} m, {wall_s:.0f} s', flush=True)


def availability_main(args: argparse.Namespace, ways: list[str]) -> int:
    """Run ``--availability`` (:mod:`~wheelchair_control.faults.availability`)."""
    import json

    import rclpy
    from rclpy.context import Context

    from wheelchair_control.faults.availability import run_availability
    from wheelchair_control.faults.bus import enter_world_priority

    if args.availability <= 0.0:
        print('wheelchair-faults: --availability must be > 0 minutes', file=sys.stderr)
        return EXIT_USAGE
    enter_world_priority()
    context = Context()
    rclpy.init(context=context)
    results = []
    try:
        for way in ways:
            log_dir = None if args.no_bags else args.out / f'availability_{way}'
            if log_dir is not None:
                log_dir.mkdir(parents=True, exist_ok=True)
            r = run_availability(args.availability * 60.0, way, context, args.seed,
                                 load=not args.no_load,
                                 realtime_priority=args.realtime_priority, log_dir=log_dir,
                                 log=lambda line: print(line, flush=True))
            results.append(r)
            print(f"{way}: {r['duration_s']:.0f} s, {r['drives']} drives, "
                  f"{r['unrequested_stops']} stops nobody asked for, requested stops up to "
                  f"{r['max_requested_stop_m']} m; SYNC period deviation "
                  f"{r.get('sync_period_deviation_ms')} ms, SYNC-to-RPDO "
                  f"{r.get('sync_to_rpdo_ms')} ms, gaps of more than two periods "
                  f"{r.get('sync_gaps_over_2_periods')}; the bridge's own SYNC loop "
                  f"{r.get('bridge_sync_loop')}", flush=True)
    finally:
        rclpy.try_shutdown(context=context)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({'availability': results}, indent=1) + '\n',
                             encoding='utf-8')
    return EXIT_FAILED if any(r['unrequested_stops'] for r in results) else 0


def deployment_main(args: argparse.Namespace) -> int:
    """Run ``--deployment processes`` (module docstring); return the exit status."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from rclpy.context import Context

    from wheelchair_control.faults import deployment
    from wheelchair_control.faults.bus import enter_world_priority
    from wheelchair_control.offline.fault_report import (DEPLOYMENT_MARKS, plot_speed,
                                                         update_reliability, write_json)

    ways = [w.strip() for w in args.ways.split(',') if w.strip()]
    wanted = [n.strip() for n in args.classes.split(',') if n.strip()]
    unknown = ([w for w in ways if w not in deployment.WAYS]
               + [n for n in wanted if n not in deployment.CLASSES])
    if unknown or not ways or args.injections < 1:
        print(f'wheelchair-faults: unknown ways or classes {unknown} (see --list)' if unknown
              else 'wheelchair-faults: --ways must name one and --injections be >= 1',
              file=sys.stderr)
        return EXIT_USAGE
    if args.availability is not None:
        return availability_main(args, ways)
    plan = [(way, name) for way in ways for name in deployment.class_names(way)
            if not wanted or name in wanted]
    if args.list:
        for way, name in plan:
            cls = deployment.CLASSES[name].fault
            print(f'{way}/{name:30s} {cls.expect.value:7s} {cls.description}')
        return 0
    out_dir = None if args.no_bags else args.out
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    if not enter_world_priority():
        print('wheelchair-faults: the simulated drives and chair run at normal priority (no '
              'right to SCHED_FIFO): under CPU starvation they starve with the stack',
              flush=True)
    start = time.monotonic()
    context = Context()
    rclpy.init(context=context)
    summaries: dict[str, Any] = {}
    windows: dict[str, Any] = {}
    try:
        for way, name in plan:
            key = f'{way}/{name}'
            print(f'{key}: {args.injections} injections', flush=True)
            try:
                run = deployment.run_deployment_class(deployment.CLASSES[name], way,
                                                      args.injections, args.seed, out_dir,
                                                      context,
                                                      log=lambda line: print(line, flush=True))
            except Exception as err:  # noqa: B902 - one class's harness error fails that class
                summaries[key] = harness_error(key, err,
                                               deployment.CLASSES[name].fault.description)
                continue
            summaries[key] = dict(run.summary, wall_s=round(run.wall_s, 1))
            windows[key] = run.windows
            print_class(key, run.summary, run.wall_s)
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown(context=context)
    wall = time.monotonic() - start
    meta = {'injections': args.injections, 'seed': args.seed, 'wall_s': round(wall, 1),
            'deployment': 'processes', 'classes_run': [f'{w}/{n}' for w, n in plan]}
    if args.json is not None:
        write_json(args.json, summaries, meta)
    if args.report is not None:
        from wheelchair_control.offline.fault_report import failure_notes, markdown_table
        failed = [n for n, c in summaries.items() if not c['passed']]
        plot = args.report.parent / DEPLOYMENT_PLOT_NAME
        plot_speed(plot, windows)
        text = (f"Last run: `wheelchair-faults --deployment processes --ways {','.join(ways)} "
                f'--injections {args.injections} --seed {args.seed}`, {len(summaries)} '
                f'classes, {wall:.0f} s wall time; {len(summaries) - len(failed)} passed, '
                f'{len(failed)} failed.\n\n')
        text += markdown_table(summaries, {k: c.get('description', '')
                                           for k, c in summaries.items()})
        if failed:
            text += '\nWhy the failed classes failed (notes of their failed injections):\n\n'
            text += failure_notes(summaries)
        text += f'\n![speed around the injections]({DEPLOYMENT_PLOT_NAME})\n'
        update_reliability(args.report, text, DEPLOYMENT_MARKS)
    failed = [n for n, c in summaries.items() if not c['passed']]
    print(f'wheelchair-faults: {len(summaries) - len(failed)}/{len(summaries)} classes passed '
          f'in {wall:.0f} s' + (f'; failed: {", ".join(failed)}' if failed else ''))
    return EXIT_FAILED if failed else 0


def _exit_on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM as ``SystemExit``: the chains' ``finally`` stops the processes they started."""
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``wheelchair-faults``; return the exit status."""
    args = parse_args(argv)
    # a default SIGTERM ended the campaign without its finally blocks and left the stack,
    # the bus server and a bridge under SCHED_FIFO running, orphaned
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    from wheelchair_control.faults.children import stop_descendants

    try:
        return run(args)
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut this short
        left = stop_descendants()
        if left:
            print(f'wheelchair-faults: stopped {len(left)} process(es) the campaign had left '
                  f'running: {left}', file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the campaign ``args`` ask for; return the exit status."""
    if args.search is not None:
        return search_main(args)
    if args.deployment == 'processes':
        return deployment_main(args)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy

    from wheelchair_control.faults.catalogue import CLASSES
    from wheelchair_control.faults.runner import run_class
    from wheelchair_control.offline.fault_report import (plot_speed, update_reliability,
                                                         write_json)

    if args.list:
        for name, cls in CLASSES.items():
            print(f'{name:26s} {cls.expect.value:7s} {cls.description}')
        return 0
    names = [n.strip() for n in args.classes.split(',') if n.strip()] or list(CLASSES)
    unknown = [n for n in names if n not in CLASSES]
    if unknown or args.injections < 1:
        print(f'wheelchair-faults: unknown classes {unknown} (see --list)' if unknown else
              'wheelchair-faults: --injections must be >= 1', file=sys.stderr)
        return EXIT_USAGE
    out_dir = None if args.no_bags else args.out
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    start = time.monotonic()
    summaries: dict[str, Any] = {}
    windows: dict[str, Any] = {}
    if args.jobs > 1:
        summaries, windows = run_jobs(names, args, out_dir)
        names = [n for n in names if n in summaries]
    else:
        rclpy.init()
    try:
        for name in names if args.jobs <= 1 else []:
            print(f'{name}: {args.injections} injections', flush=True)
            try:
                run = run_class(CLASSES[name], args.injections, args.seed, out_dir,
                                log=lambda line: print(line, flush=True))
            except Exception as err:  # noqa: B902 - one class's harness error fails that class
                summaries[name] = harness_error(name, err, CLASSES[name].description)
                continue
            summaries[name] = dict(run.summary, wall_s=round(run.wall_s, 1))
            windows[name] = run.windows
            print_class(name, run.summary, run.wall_s)
    except KeyboardInterrupt:
        return 130
    finally:
        if args.jobs <= 1:
            rclpy.try_shutdown()
    wall = time.monotonic() - start
    if args.windows is not None:
        save_windows(args.windows, windows)
    meta = {'injections': args.injections, 'seed': args.seed, 'wall_s': round(wall, 1),
            'classes_run': names}
    if args.json is not None:
        write_json(args.json, summaries, meta)
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        plot = args.report.parent / PLOT_NAME
        plot_speed(plot, windows)
        update_reliability(args.report, report_text(
            summaries, meta, PLOT_NAME, {n: CLASSES[n].description for n in names}))
    failed = [n for n, c in summaries.items() if not c['passed']]
    print(f'wheelchair-faults: {len(names) - len(failed)}/{len(names)} classes passed in '
          f'{wall:.0f} s' + (f'; failed: {", ".join(failed)}' if failed else ''))
    return EXIT_FAILED if failed else 0


if __name__ == '__main__':
    raise SystemExit(main())
