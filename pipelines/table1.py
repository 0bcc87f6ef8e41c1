"""Table 1 of the thesis regenerated: every test's headline errors beside the thesis' numbers.

    python -m pipelines.table1 [--results results] [--also records/full ...] [--size full|small]
                               [--readme README.md | --no-readme] [--cost-readme sims/yade/README.md]

Reads ``<results>/<test>[-yade][-small]/metrics.json`` of the tests that have been run and
writes ``<results>/table1.md`` and ``<results>/table1.json`` (tests not run are listed as such).
A test ``<results>`` has not run is taken from the first ``--also`` folder that has it (the
committed records of earlier full-size runs, ``records/full``, written by
``python -m pipelines.records``): the table names which runs came from where.
At full size it also writes the table into README.md between the ``<!-- table1:start -->`` and
``<!-- table1:end -->`` markers, stamped with the commits and dates of the runs it came from,
so that the README's numbers are always the ones the code produced.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

from cg.vtk import atomic_path

from .config import QUANTITY_LABELS, TESTS, VARIANT_OF
from .jsonio import commit_label
from .readme import ReadmeError, check, replace_block
from .report import ROWS, VERDICTS, _pm, count_verdicts, headline, thesis_entry, verdict
from .run import ENGINES, ROOT, result_dir
from .sample import same_packing

# rows without a thesis number that Table 1 keeps beside the thesis' quantities
EXTRA_ROWS = ("P", "sigma_zz_z", "u_x_z")


class Table1Error(RuntimeError):
    pass


def _provenance(test, engine, path, data):
    """Which code and which run a metrics.json came from (the table's stamp)."""
    r = data.get("run", {})
    sim = r.get("simulation") or {}
    dt = (r.get("sim_params") or {}).get("dt")
    steps = (int(round(r["t_end_s"] / dt)) if dt and r.get("t_end_s") is not None else None)
    return {"test": test, "engine": engine, "path": str(path),
            "commit": (r.get("code") or {}).get("commit"), "dirty": (r.get("code") or {}).get("dirty"),
            "simulated": sim.get("finished"), "analysed": r.get("analysed"),
            "n_particles": r.get("n_particles"), "steps": steps,
            "np": (sim.get("settings") or {}).get("np"), "wall_clock_s": sim.get("wall_clock_s"),
            "sample_created": sim.get("sample_created"),
            "sample_source": (sim.get("settings") or {}).get("sample_source"),
            "load_average": sim.get("load_average")}


def _sample_note(r):
    """What the wall clock includes beside the test: a sample the engine made, or (YADE started
    from the LIGGGHTS packing) only that packing's conversion, which takes seconds."""
    if not r.get("sample_created"):
        return ""
    return " (and converting the LIGGGHTS sample)" if r.get("sample_source") else " (and its sample)"


def cost_lines(runs):
    """What each simulation behind the table cost (the tests' own runs, not the packings):
    particles, steps, ranks, wall clock and particle-steps per second per rank, with the load
    average at its start and end (the machine's other work)."""
    rows = [r for r in runs if "packing" not in r and r.get("wall_clock_s")]
    if not rows:
        return []
    L = ["", "The simulations behind the table (wall clock of the engine's test run; a run "
         "that made its sample includes it):", "",
         "| test | engine | particles | steps | ranks | wall clock | particle-steps/s per rank "
         "| load average (start, end) |", "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (list(TESTS).index(r["test"]) if r["test"] in TESTS
                                         else len(TESTS), r["engine"])):
        n, st, np_ = r.get("n_particles"), r.get("steps"), r.get("np") or 1
        rate = (f"{n * st / r['wall_clock_s'] / np_:.3g}" if n and st else "—")
        la = r.get("load_average") or []
        L.append(f"| {TESTS[r['test']].thesis_column if r['test'] in TESTS else r['test']} | "
                 f"{r['engine']} | {n if n is not None else '—'} | {st if st is not None else '—'} | "
                 f"{np_} | {r['wall_clock_s']:.0f} s{_sample_note(r)} | "
                 f"{rate} | {', '.join(f'{x:.1f}' for x in la) if la else '—'} |")
    return L


def not_run_lines(runs, missing):
    """The engines' tests that have not run at this size (beside tests no engine ran)."""
    ran = {(r["test"], r["engine"]) for r in runs if "packing" not in r}
    L = []
    for eng in ENGINES:
        absent = [t for t in TESTS if t not in missing and (t, eng) not in ran]
        if absent:
            L.append(f"{ENGINES[eng].label}: not run at this size: "
                     + ", ".join(f"`{t}`" for t in absent) + ".")
    return ["", " ".join(L)] if L else []


def _seed(d):
    return ((d or {}).get("metrics", {}).get("sample") or {}).get("insertion_seed")


def packing_runs(results: Path, name, size="full", also=()):
    """{seed folder: metrics} of test ``name`` (LIGGGHTS) on the other packings,
    ``<results>/packings/<seed>/<test>/metrics.json`` (``make packings``); a packing not in
    ``results`` is taken from the first folder of ``also`` that has it."""
    out = {}
    for root in (results, *also):
        for d in sorted((Path(root) / "packings").glob("*")):
            p = result_dir(d, name, size, "liggghts") / "metrics.json"
            if d.name in out or not p.is_file():
                continue
            out[d.name] = _read_packing(p, d)
    return dict(sorted(out.items()))


def _read_packing(p, d):
    try:
        m = json.loads(p.read_text())
    except ValueError as e:
        raise Table1Error(f"{p}: not valid JSON ({e})") from None
    seed = _seed(m)
    if seed is not None and str(seed) != d.name:
        raise Table1Error(f"{p}: its packing was inserted with seed {seed}, but it lies in "
                          f"the folder of packing {d.name}")
    return p, m


def _fingerprint(d):
    return ((d or {}).get("metrics", {}).get("sample") or {}).get("fingerprint")


def _same_packing(data):
    """Whether the two engines' runs of a test started from the same packing (their first
    frames' fingerprints, pipelines/sample.py); None where a run has no fingerprint."""
    return same_packing(*(_fingerprint(data.get(e)) for e in ENGINES))


def packing_match_lines(rows):
    """Which tests' two engine runs started from the same packing, which did not."""
    by = {}
    for r in rows:
        if "same_packing" in r:
            by.setdefault(r["same_packing"], []).append(r["column"])
    if not by:
        return []
    parts = []
    names = lambda v: ", ".join(dict.fromkeys(by[v]))     # noqa: E731
    if True in by:
        parts.append(f"the same packing: {names(True)}")
    if False in by:
        parts.append(f"**different packings**: {names(False)}")
    if None in by:
        parts.append(f"not known (a run without the fingerprint): {names(None)}")
    return ["", "The two engines' runs started from (first frames' packing fingerprints, "
            "`pipelines/sample.py`) " + "; ".join(parts) + "."]


def find_metrics(results: Path, name, size, engine, also=()):
    """The metrics.json of one test and engine: ``results``' own, else the first of ``also``
    (other results folders, e.g. the committed records of earlier runs) that has one."""
    for root in (results, *also):
        p = result_dir(root, name, size, engine) / "metrics.json"
        if p.is_file():
            return p
    return None


def collect(results: Path, size="full", also=()):
    """(rows, missing, runs): one row per reported quantity, the tests with no metrics, and
    the provenance of every metrics.json used.  A test and engine not run in ``results`` is
    taken from the first folder of ``also`` that has it (its provenance names the file)."""
    rows, missing, runs = [], [], []
    for name, spec in TESTS.items():
        data = {}
        for eng in ENGINES:
            p = find_metrics(results, name, size, eng, also)
            if p is None:
                continue
            try:
                data[eng] = json.loads(p.read_text())
            except OSError as e:
                raise Table1Error(f"{p}: cannot be read ({e.strerror})") from None
            except ValueError as e:
                raise Table1Error(f"{p}: not valid JSON ({e})") from None
            if not isinstance(data[eng], dict):
                raise Table1Error(f"{p}: not a metrics.json (its top level is not an object)")
            runs.append(_provenance(name, eng, p, data[eng]))
        if not data:
            missing.append(name)
            continue
        same = _same_packing(data)
        others = packing_runs(results, name, size, also) if "liggghts" in data else {}
        main_seed = _seed(data.get("liggghts"))
        if others and main_seed is not None and str(main_seed) in others:
            raise Table1Error(f"{others[str(main_seed)][0]}: the packing of the table's own run "
                              f"({result_dir(results, name, size, 'liggghts')}), seed {main_seed}, "
                              "again: the spread over packings would count it twice")
        runs += [{**_provenance(name, "liggghts", p, m), "packing": seed}
                 for seed, (p, m) in others.items()]
        for key in ROWS[spec.kind]:
            th = thesis_entry(spec, key)
            vals = {e: headline(d.get("metrics", {}).get(key)) for e, d in data.items()}
            if all(v[0] is None for v in vals.values()) and th is None:
                continue
            if th is None and key not in EXTRA_ROWS:
                continue            # keep the table to the thesis' quantities (and a few extras)
            if key in VARIANT_OF and all(v[0] is None for v in vals.values()):
                continue            # a variant this run does not have (or was promoted)
            th_mean, th_sd = (th["mean_abs"], th["std_abs"]) if th else (None, None)
            lig = vals.get("liggghts", (None, None))
            lab = next((d.get("metrics", {}).get(key, {}).get("label") for d in data.values()
                        if isinstance(d.get("metrics", {}).get(key), dict)
                        and d["metrics"][key].get("label")), None)
            src = {e: (d.get("metrics", {}).get(key) or {}).get("promoted_from")
                   for e, d in data.items() if isinstance(d.get("metrics", {}).get(key), dict)}
            ref_src = src.get("liggghts", next(iter(src.values()), None))
            other = {e: v for e, v in src.items() if v != ref_src}
            region = {e: _region_extras(d.get("metrics", {}).get(key)) for e, d in data.items()}
            rows.append({"test": name, "column": spec.thesis_column, "quantity": key,
                         "measured_as": other,
                         "region": {e: v for e, v in region.items() if v},
                         "label": lab or QUANTITY_LABELS.get(key, key),
                         **{f"{e}_mean": v[0] for e, v in vals.items()},
                         **{f"{e}_std": v[1] for e, v in vals.items()},
                         "thesis_mean": th_mean, "thesis_std": th_sd,
                         **{f"{e}_verdict": verdict(v[0], th_mean, v[1], th_sd) for e, v in vals.items()},
                         "verdict": verdict(lig[0], th_mean, lig[1], th_sd),
                         "n_particles": {e: d.get("run", {}).get("n_particles") for e, d in data.items()},
                         **({"same_packing": same} if len(data) > 1 else {})})
            if others and lig[0] is not None:
                rows[-1]["packings"] = _over_packings(key, lig, main_seed, others, th_mean, th_sd)
    return rows, missing, runs


def _over_packings(key, lig, main_seed, others, th_mean, th_sd):
    """The row over the table's packing and the others: each packing's (mean, std), their
    mean, the spread (sample standard deviation of the packings' means) and the verdict of the
    mean (with the mean of the runs' own standard deviations, as the table's verdict)."""
    vals = [{"seed": None if main_seed is None else str(main_seed), "table": True,
             "mean": lig[0], "std": lig[1]}]
    for seed, (_, m) in others.items():
        mean, sd = headline(m.get("metrics", {}).get(key))
        if mean is not None:
            vals.append({"seed": seed, "table": False, "mean": mean, "std": sd})
    means = [v["mean"] for v in vals]
    sds = [v["std"] for v in vals if v["std"] is not None]
    mu = statistics.fmean(means)
    spread = statistics.stdev(means) if len(means) > 1 else None
    sd = statistics.fmean(sds) if sds else None
    return {"values": vals, "n": len(vals), "mean": mu, "spread": spread,
            "min": min(means), "max": max(means), "std": sd,
            "verdict": verdict(mu, th_mean, sd, th_sd)}


def _region_extras(e):
    """What a like-with-like-in-region row (exact bulk densities) carries besides its error:
    its signed error, the wall layer's share (bulk over M/V) and the slab region's error."""
    if not isinstance(e, dict) or not isinstance(e.get("slab"), dict):
        return None
    return {"bias": e.get("bias"), "bulk_over_box": e.get("bulk_over_box"),
            "slab_mean": e["slab"].get("mean_abs"), "slab_bias": e["slab"].get("bias")}


def region_lines(rows):
    """The rows compared like with like in region, with what says why: per engine, the
    signed error, the exact bulk density over M/V and the error against the slab region."""
    L = []
    for r in rows:
        for eng, x in sorted((r.get("region") or {}).items()):
            txt = (f"{r['column']} `{r['quantity']}`, {eng}: signed {100 * x['bias']:+.2f} %"
                   if x.get("bias") is not None else f"{r['column']} `{r['quantity']}`, {eng}:")
            if x.get("bulk_over_box") is not None:
                txt += f"; the exact bulk density is {100 * x['bulk_over_box']:+.2f} % above M/V"
            if x.get("slab_mean") is not None:
                txt += (f"; against the slab's central region {100 * x['slab_mean']:.2f} % "
                        f"(signed {100 * x['slab_bias']:+.2f} %)")
            L.append(txt)
    return L


def _cell(r, prefix):
    m, s = r.get(f"{prefix}_mean"), r.get(f"{prefix}_std")
    mark = " ¹" if prefix in (r.get("measured_as") or {}) and m is not None else ""
    if r["quantity"] == "boundary_distance_r":
        return (f"{m:.2f} r̄" if m is not None else "—") + mark
    return _pm(m, s) + mark


def stamp(runs) -> str:
    """Which code and which runs the numbers came from."""
    if not runs:
        return "No test has been run."
    commits = sorted({commit_label(r) for r in runs})
    sims = sorted(r["simulated"] for r in runs if r.get("simulated"))
    ana = sorted(r["analysed"] for r in runs if r.get("analysed"))
    span = (lambda v: "—" if not v else v[0][:10] if v[0][:10] == v[-1][:10] else f"{v[0][:10]} to {v[-1][:10]}")
    return (f"Written by `make table1` from {len(runs)} metrics.json files; code "
            f"{', '.join(commits)}; simulations {span(sims)}, analyses {span(ana)}.")


def count_halved(rows, prefix="liggghts"):
    """(k, n): of the n rows with both numbers (variants not counted), k have our mean error at
    or below half the thesis' (issue 11's second goal)."""
    k = n = 0
    for r in rows:
        ours, th = r.get(f"{prefix}_mean"), r.get("thesis_mean")
        if r.get("quantity") in VARIANT_OF or ours is None or th is None:
            continue
        n += 1
        k += ours <= 0.5 * th
    return k, n


def over_packings(rows):
    """The rows on the mean over packings: each row's packing mean and its verdict where it
    has other packings, its one run's where not.  None when no row has other packings."""
    if not any(r.get("packings") for r in rows):
        return None
    out = []
    for r in rows:
        pk = r.get("packings")
        if pk:
            out.append({**r, "liggghts_mean": pk["mean"], "liggghts_std": pk["std"],
                        "verdict": pk["verdict"]})
        else:
            out.append(r)
    return out


def packing_lines(rows):
    """The spread over packings: one table of the rows that have other packings."""
    # the counted rows (a row's variants are in table1.json)
    pr = [r for r in rows if r.get("packings") and r["quantity"] not in VARIANT_OF]
    if not pr:
        return []
    seeds = sorted({v["seed"] for r in pr for v in r["packings"]["values"] if not v["table"]})
    table_seeds = sorted({str(v["seed"]) for r in pr for v in r["packings"]["values"] if v["table"]})
    fmt = lambda r, x: (f"{x:.2f} r̄" if r["quantity"] == "boundary_distance_r"   # noqa: E731
                        else f"{100 * x:.1f} %")
    L = ["", f"Over packings (LIGGGHTS, `make packings`: the same test on packings inserted with "
         f"other seeds; the table's own packing, seed {', '.join(table_seeds)}, first). Spread: "
         "the standard deviation of the packings' means; the rows' variants are in "
         "`table1.json`.", "",
         "| test | quantity | the table's | " + " | ".join(f"seed {s}" for s in seeds)
         + " | mean ± spread | thesis | mean vs thesis |",
         "|---|---|---|" + "---|" * len(seeds) + "---|---|---|"]
    for r in pr:
        pk = r["packings"]
        by = {v["seed"]: v for v in pk["values"] if not v["table"]}
        tab = next(v for v in pk["values"] if v["table"])
        cells = [fmt(r, by[s]["mean"]) if s in by else "—" for s in seeds]
        spread = f" ± {fmt(r, pk['spread'])}" if pk["spread"] is not None else ""
        L.append(f"| {r['column']} | `{r['quantity']}` | {fmt(r, tab['mean'])} | "
                 + " | ".join(cells) + f" | {fmt(r, pk['mean'])}{spread} | "
                 f"{_cell(r, 'thesis')} | {pk['verdict']} |")
    op = over_packings(rows)
    n, half = count_verdicts(op), count_halved(op)
    L += ["", "On the mean over packings (rows without other packings: their one run): "
          + ", ".join(f"{n[v]} {v}" for v in VERDICTS)
          + f"; {half[0]} of {half[1]} at or below half the thesis' error."]
    return L


def also_lines(runs, also):
    """Which runs came from the other folders (``--also``), named per folder."""
    L = []
    for root in also:
        root = Path(root)
        got = [r for r in runs if Path(r["path"]).is_relative_to(root)]
        if got:
            names = [f"{TESTS[r['test']].thesis_column if r['test'] in TESTS else r['test']} "
                     f"{r['engine']}" + (f" (packing {r['packing']})" if "packing" in r else "")
                     for r in got]
            L.append(f"From `{root}` (runs not in the results folder): " + ", ".join(names) + ".")
    return ["", " ".join(L)] if L else []


def render(rows, missing, size, runs=(), heading=True, also=()):
    n = count_verdicts(rows)
    half = count_halved(rows)
    L = [f"# Table 1 regenerated ({size} size)", ""] if heading else []
    L += ["Mean |relative error| ± std of each CG field against the engine reference over the "
          "thesis' window (details, windows and figures in each test's `report.md`). Verdict: "
          "LIGGGHTS against the thesis (AGX Dynamics); \"within spread\": the two means differ by "
          "less than the larger standard deviation.", "",
          "| test | quantity | compared | LIGGGHTS | YADE | thesis | LIGGGHTS vs thesis |",
          "|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['column']} | `{r['quantity']}` | {r['label']} | {_cell(r, 'liggghts')} | "
                 f"{_cell(r, 'yade')} | {_cell(r, 'thesis')} | {r['verdict']} |")
    L += ["", "LIGGGHTS against the thesis: " + ", ".join(f"{n[v]} {v}" for v in VERDICTS)
          + f"; {half[0]} of {half[1]} at or below half the thesis' error."
          + (" Rows that measure a quantity another way (near-wall corrected, averaged "
             "coordinates, Lagrangian description) stand beside the thesis' number of that "
             "quantity and are not counted." if any(r["quantity"] in VARIANT_OF for r in rows) else "")]
    other = sorted({f"{r['column']} {e} `{r['quantity']}` from `{v or r['quantity']}`" for r in rows
                    for e, v in (r.get("measured_as") or {}).items()})
    if other:
        L += ["", "¹ That engine's run measured the row another way than the label says (older "
              "dumps without what the label's variant needs): " + ", ".join(other) + "."]
    L += packing_match_lines(rows)
    L += packing_lines(rows)
    reg = region_lines(rows)
    if reg:
        L += ["", "Like with like in region (exact densities of the middle of the box): "
              + "; ".join(reg) + "."]
    if missing:
        L += ["", "Not run yet: " + ", ".join(f"`{m}`" for m in missing) + "."]
    L += not_run_lines(runs, missing)
    L += cost_lines(runs)
    L += also_lines(runs, also)
    L += ["", stamp(list(runs))]
    return "\n".join(L) + "\n"


def write_readme(readme: Path, block: str):
    """Replace the text between the table1 markers of ``readme`` by ``block`` (atomically)."""
    try:
        return replace_block(readme, "table1", block)
    except ReadmeError as e:
        raise Table1Error(str(e)) from None


def cost_block(runs, size):
    """The ``sim-cost-<size>`` block: the cost table of the tests' runs at this size, both
    engines, stamped (what sims/yade/README.md shows instead of hand-typed run times)."""
    L = cost_lines(runs)
    if not L:
        raise Table1Error(f"no {size}-size test run has a recorded wall clock: run the tests "
                          f"first (make all-tests SIZE={size} ENGINE=liggghts|yade)")
    return "\n".join([f"What each {size}-size test run cost (`make sim-times`; wall clock "
                      "of the engine's test run; a run that made its sample "
                      "includes it):", *L[2:], "", stamp(list(runs))]) + "\n"


def write(results="results", size="full", readme=None, cost_readme=None, also=()):
    """table1.md/.json in ``results``; the README block too when ``readme`` is given, and the
    ``sim-cost-<size>`` block of ``cost_readme`` when that is given.  ``also``: folders laid
    out like ``results`` whose runs stand in for the tests ``results`` has not run."""
    results = Path(results)
    for a in also:
        if not Path(a).is_dir():
            raise Table1Error(f"--also {a}: no such folder")
    rows, missing, runs = collect(results, size, also)
    # the refusals come before anything is written
    for path, name in ((readme, "table1"), (cost_readme, f"sim-cost-{size}")):
        if path is not None:
            try:
                check(path, name)
            except ReadmeError as e:
                raise Table1Error(str(e)) from None
    if cost_readme is not None:
        cost = cost_block(runs, size)
    if not runs:
        # an empty table would wipe README's block and read as a result: refuse, and say where
        # the committed runs are
        rec = ROOT / "records" / size
        hint = (f" (the committed runs: make table1 ALSO={rec.relative_to(ROOT)})"
                if rec.is_dir() and not also else "")
        raise Table1Error(f"{results}{''.join(f', {a}' for a in also)}: no finished {size}-size "
                          f"run of any test, nothing to tabulate{hint}")
    stem = "table1" if size == "full" else "table1-small"
    results.mkdir(parents=True, exist_ok=True)
    with atomic_path(results / f"{stem}.json") as tmp:
        Path(tmp).write_text(json.dumps({"size": size, "rows": rows, "missing": missing, "runs": runs,
                                         "verdicts": count_verdicts(rows),
                                         "halved": list(count_halved(rows)),
                                         **({"over_packings": {
                                             "verdicts": count_verdicts(op),
                                             "halved": list(count_halved(op))}}
                                            if (op := over_packings(rows)) else {})},
                                        indent=2) + "\n")
    with atomic_path(results / f"{stem}.md") as tmp:
        Path(tmp).write_text(render(rows, missing, size, runs, also=also))
    if readme is not None:
        write_readme(readme, render(rows, missing, size, runs, heading=False, also=also))
    if cost_readme is not None:
        replace_block(cost_readme, f"sim-cost-{size}", cost)
    return results / f"{stem}.md"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pipelines.table1", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--size", default="full", choices=["full", "small"])
    ap.add_argument("--also", action="append", default=[], metavar="DIR",
                    help="take the tests --results has not run from this folder (laid out like "
                         "it, e.g. records/full: python -m pipelines.records); repeatable, the "
                         "first that has a test wins")
    ap.add_argument("--readme", default=str(ROOT / "README.md"),
                    help="README whose table1 block is rewritten (full size only)")
    ap.add_argument("--no-readme", action="store_true", help="write results/table1.* only")
    ap.add_argument("--cost-readme", default=None,
                    help="also rewrite this file's sim-cost-<size> block: the runs' cost table "
                         "(make sim-times writes sims/yade/README.md's)")
    a = ap.parse_args(argv)
    readme = None if (a.no_readme or a.size != "full") else a.readme
    try:
        print(write(a.results, a.size, readme, a.cost_readme, a.also))
    except Table1Error as e:
        print(f"pipelines.table1: error: {e}", file=sys.stderr)
        return 2
    if readme is not None:
        print(f"{readme}: Table 1 block rewritten")
    if a.cost_readme is not None:
        print(f"{a.cost_readme}: sim-cost-{a.size} block rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
