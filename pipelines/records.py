"""Keep the metrics of finished runs in the repository, so that Table 1 can be regenerated
without rerunning them.

    python -m pipelines.records [--results results] [--size full] [--to records/<size>]
                                [--only TEST[:ENGINE] ...]

The full-size runs of the six thesis tests on both engines take longer on a small machine
than one working session has (Table 1's cost table gives each run's wall clock), and the
simulations and results are not kept (they are hundreds of megabytes).
Each run's ``metrics.json`` (a few kilobytes: the errors, the run's settings, its code,
sample, wall clock and dates) is what Table 1 is made from.  This copies them from
``<results>`` into ``records/<size>/``, laid out like ``<results>``
(``<test>[-yade][-small]/metrics.json``, ``packings/<seed>/<test>/metrics.json``), and
``python -m pipelines.table1 --also records/full`` (``make table1 ALSO=records/full``) takes
from there the tests the results folder has not run, naming them in the table.

A file is copied only when it is the metrics of a finished run of the test, engine and size
its folder says (one line naming the file otherwise, before anything is written); each copy
is written to a temporary name and renamed.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from cg.vtk import atomic_path

from .config import TESTS
from .run import ENGINES, ROOT, result_dir


class RecordsError(RuntimeError):
    pass


def _check(p: Path, test, engine, size):
    """The metrics.json at ``p``, checked to be a finished ``test``/``engine``/``size`` run."""
    try:
        data = json.loads(p.read_text())
    except ValueError as e:
        raise RecordsError(f"{p}: not valid JSON ({e})") from None
    run = data.get("run") if isinstance(data, dict) else None
    if not isinstance(run, dict) or not isinstance(data.get("metrics"), dict):
        raise RecordsError(f"{p}: not a run's metrics.json (no 'run' and 'metrics')")
    for key, want in (("test", test), ("engine", engine), ("size", size)):
        if run.get(key, "liggghts" if key == "engine" else None) != want:
            raise RecordsError(f"{p}: its run is {key} {run.get(key)!r}, but it lies in the "
                               f"folder of {key} {want!r}")
    if not (run.get("simulation") or {}).get("finished"):
        raise RecordsError(f"{p}: its simulation has no finish time (not a finished run)")
    return data


def _parse_only(only):
    want = set()
    for item in only or ():
        test, _, eng = item.partition(":")
        if test not in TESTS:
            raise RecordsError(f"--only {item}: no test {test!r} (one of {', '.join(TESTS)})")
        if eng and eng not in ENGINES:
            raise RecordsError(f"--only {item}: no engine {eng!r} (one of {', '.join(ENGINES)})")
        want |= {(test, e) for e in ([eng] if eng else ENGINES)}
    return want or None


def plan(results: Path, size="full", only=None):
    """[(source, relative destination)] of the runs ``results`` holds, each checked."""
    results = Path(results)
    want = _parse_only(only)
    out = []
    for test in TESTS:
        for eng in ENGINES:
            if want is not None and (test, eng) not in want:
                continue
            p = result_dir(results, test, size, eng) / "metrics.json"
            if p.is_file():
                _check(p, test, eng, size)
                out.append((p, p.relative_to(results)))
        if want is not None and (test, "liggghts") not in want:
            continue
        for d in sorted((results / "packings").glob("*")):
            p = result_dir(d, test, size, "liggghts") / "metrics.json"
            if p.is_file():
                _check(p, test, "liggghts", size)
                out.append((p, p.relative_to(results)))
    return out


def copy(results="results", size="full", to=None, only=None):
    """Copy the checked metrics of ``results``' runs into ``to`` (default records/<size>);
    returns the destinations.  Nothing is written when any file is refused."""
    to = Path(to) if to is not None else ROOT / "records" / size
    todo = plan(results, size, only)
    if not todo:
        raise RecordsError(f"{results}: no {size}-size run has a metrics.json"
                           + (" among --only" if only else "") + " (run the tests first)")
    done = []
    for src, rel in todo:
        dst = to / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        done.append(dst)
    return done


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pipelines.records",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--size", default="full", choices=["full", "small"])
    ap.add_argument("--to", default=None, help="records folder (default records/<size>)")
    ap.add_argument("--only", action="append", default=[], metavar="TEST[:ENGINE]",
                    help="copy only these runs (repeatable; a test alone: both engines and its "
                         "packings)")
    a = ap.parse_args(argv)
    try:
        done = copy(a.results, a.size, a.to, a.only)
    except RecordsError as e:
        print(f"pipelines.records: error: {e}", file=sys.stderr)
        return 2
    for d in done:
        print(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
