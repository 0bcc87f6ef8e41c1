"""Table 1 of the thesis regenerated: every test's headline errors beside the thesis' numbers.

    python -m pipelines.table1 [--results results] [--size full|small]

Reads ``<results>/<test>[-yade][-small]/metrics.json`` of the tests that have been run and
writes ``<results>/table1.md`` and ``<results>/table1.json`` (tests not run are listed as such).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cg.vtk import atomic_path

from .config import QUANTITY_LABELS, TESTS
from .report import ROWS, _pm, headline, verdict
from .run import ENGINES, result_dir


def collect(results: Path, size="full"):
    rows, missing = [], []
    for name, spec in TESTS.items():
        data = {}
        for eng in ENGINES:
            try:
                data[eng] = json.loads((result_dir(results, name, size, eng) / "metrics.json").read_text())
            except (OSError, ValueError):
                pass
        if not data:
            missing.append(name)
            continue
        for key in ROWS[spec.kind]:
            th = spec.thesis.get(key)
            vals = {e: headline(d["metrics"].get(key)) for e, d in data.items()}
            if all(v[0] is None for v in vals.values()) and th is None:
                continue
            if th is None and key not in ("P_mean_stress", "sigma_zz_z", "u_x_z"):
                continue            # keep the table to the thesis' quantities (and a few extras)
            lig = vals.get("liggghts", (None, None))
            rows.append({"test": name, "column": spec.thesis_column, "quantity": key,
                         "label": QUANTITY_LABELS.get(key, key),
                         **{f"{e}_mean": v[0] for e, v in vals.items()},
                         **{f"{e}_std": v[1] for e, v in vals.items()},
                         "thesis_mean": th["mean_abs"] if th else None,
                         "thesis_std": th["std_abs"] if th else None,
                         "verdict": verdict(lig[0], th["mean_abs"] if th else None),
                         "n_particles": {e: d["run"]["n_particles"] for e, d in data.items()}})
    return rows, missing


def render(rows, missing, size):
    L = [f"# Table 1 regenerated ({size} size)", "",
         "Mean |relative error| ± std of each CG field against the engine reference over the "
         "thesis' window (details, windows and figures in each test's `report.md`). Verdict: "
         "LIGGGHTS against the thesis (AGX Dynamics).", "",
         "| test | quantity | compared | LIGGGHTS | YADE | thesis | LIGGGHTS vs thesis |",
         "|---|---|---|---|---|---|---|"]
    for r in rows:
        pct = r["quantity"] != "boundary_distance_r"

        def cell(m, s):
            if pct:
                return _pm(m, s)
            return f"{m:.2f} r̄" if m is not None else "—"
        L.append(f"| {r['column']} | `{r['quantity']}` | {r['label']} | "
                 f"{cell(r.get('liggghts_mean'), r.get('liggghts_std'))} | "
                 f"{cell(r.get('yade_mean'), r.get('yade_std'))} | "
                 f"{cell(r['thesis_mean'], r['thesis_std'])} | {r['verdict']} |")
    if missing:
        L += ["", "Not run yet: " + ", ".join(f"`{m}`" for m in missing) + "."]
    return "\n".join(L) + "\n"


def write(results="results", size="full"):
    results = Path(results)
    rows, missing = collect(results, size)
    stem = "table1" if size == "full" else "table1-small"
    results.mkdir(parents=True, exist_ok=True)
    with atomic_path(results / f"{stem}.json") as tmp:
        Path(tmp).write_text(json.dumps({"size": size, "rows": rows, "missing": missing}, indent=2) + "\n")
    with atomic_path(results / f"{stem}.md") as tmp:
        Path(tmp).write_text(render(rows, missing, size))
    return results / f"{stem}.md"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pipelines.table1", description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--size", default="full", choices=["full", "small"])
    a = ap.parse_args(argv)
    print(write(a.results, a.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
