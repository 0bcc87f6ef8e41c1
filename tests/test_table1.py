"""Table 1 writer (pipelines/table1.py), verdicts and the run parameters read back from the
simulations (pipelines/simparams.py), on fixture metrics."""
import json
from pathlib import Path

import pytest

from pipelines import simparams, table1
from pipelines.readme import check
from pipelines.report import count_verdicts, verdict
from pipelines.run import result_dir

README = """# title

text before

<!-- table1:start -->
| old | table |
<!-- table1:end -->

text after
"""


def _metrics(d, m, commit="0123456789abcdef", sim="2026-12-16T10:00:00", ana="2026-12-16T11:00:00",
             dirty=False):
    d.mkdir(parents=True, exist_ok=True)
    (d / "metrics.json").write_text(json.dumps({
        "metrics": m, "run": {"n_particles": 24764, "code": {"commit": commit, "dirty": dirty},
                              "simulation": {"finished": sim}, "analysed": ana}}))


def test_verdict_counts_within_spread():
    # the case of the issue: 3.7 % ± 2.0 against 3.6 % ± 2.6 is not "worse"
    assert verdict(0.037, 0.036, 0.020, 0.026) == "within spread"
    assert verdict(0.215, 0.062, 0.151, 0.074) == "worse"          # 15.3 points apart > 15.1
    assert verdict(0.012, 0.085, 0.011, 0.025) == "better"
    assert verdict(0.05, 0.06, None, None) == "better"             # single values: plain order
    assert verdict(0.06, 0.06, None, None) == "within spread"
    assert verdict(0.094, 0.059, None, None) == "worse"
    assert verdict(None, 0.06) == "—" and verdict(0.06, None) == "—"
    assert verdict(0.10, 0.06, 0.05, None) == "within spread"      # our spread alone
    rows = [{"verdict": v} for v in ("better", "worse", "within spread", "better", "—")]
    assert count_verdicts(rows) == {"better": 2, "within spread": 1, "worse": 1}


def test_table1_rows_engines_verdicts_and_stamp(tmp_path):
    _metrics(result_dir(tmp_path, "iso", "full", "liggghts"),
             {"rho": {"mean_abs": 0.025, "std_abs": 0.001}, "P": {"mean_abs": 0.012, "std_abs": 0.011},
              "tr_eps": {"mean_abs": 0.037, "std_abs": 0.020},
              "boundary_distance_r": {"value": 25.16}})
    _metrics(result_dir(tmp_path, "iso", "full", "yade"),
             {"rho": {"mean_abs": 0.024, "std_abs": 0.001}, "P": {"mean_abs": 0.02, "std_abs": 0.01}},
             commit="fedcba9876543210", sim="2026-12-14T09:00:00", dirty=True)
    path = table1.write(tmp_path, "full")
    text = path.read_text()
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| Iso")}
    assert "2.5 % ± 0.1 %" in rows["`rho`"] and "2.4 % ± 0.1 %" in rows["`rho`"] and "better" in rows["`rho`"]
    assert "within spread" in rows["`tr_eps`"]
    assert "25.16 r̄" in rows["`boundary_distance_r`"] and "worse" in rows["`boundary_distance_r`"]
    assert "8.5 %" in rows["`P`"] and "1.2 %" in rows["`P`"] and "2.0 %" in rows["`P`"]
    assert "2 better, 1 within spread, 1 worse; 1 of 4 at or below half the thesis' error" in text
    data = json.loads((tmp_path / "table1.json").read_text())
    assert data["halved"] == [1, 4]          # P (1.2 % of 8.5 %); ρ's 2.5 % is above 4.9 %/2
    assert "gravity" in data["missing"] and "iso" not in data["missing"]
    assert data["verdicts"] == {"better": 2, "within spread": 1, "worse": 1}
    # stamped with both runs' commits and dates
    assert "`0123456789ab`" in text and "`fedcba987654` (modified)" in text
    assert "simulations 2026-12-14 to 2026-12-16" in text and "analyses 2026-12-16" in text
    assert {r["engine"] for r in data["runs"]} == {"liggghts", "yade"}


def test_table1_writes_the_readme_block(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(README)
    res = tmp_path / "results"
    _metrics(result_dir(res, "shear", "full"), {"eps_xz": {"mean_abs": 0.159, "std_abs": 0.05},
                                                "u_x_z": {"mean_abs": 0.053, "std_abs": 0.027}})
    assert table1.main(["--results", str(res), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith("# title\n\ntext before\n\n<!-- table1:start -->\n")
    assert text.endswith("<!-- table1:end -->\n\ntext after\n")
    block = text.split("<!-- table1:start -->")[1].split("<!-- table1:end -->")[0]
    assert "| old | table |" not in block
    assert "15.9 % ± 5.0 %" in block and "27.0 % ± 10.0 %" in block and "better" in block
    assert "`u_x_z`" in block and "Written by `make table1`" in block
    assert "# Table 1 regenerated" not in block
    assert (res / "table1.md").read_text().startswith("# Table 1 regenerated (full size)")
    # idempotent: a second run leaves the README as it is
    before = readme.read_text()
    table1.main(["--results", str(res), "--readme", str(readme)])
    assert readme.read_text() == before
    # small size never touches the README
    _metrics(result_dir(res, "shear", "small"), {"eps_xz": {"mean_abs": 0.5, "std_abs": 0.1}})
    table1.main(["--results", str(res), "--size", "small", "--readme", str(readme)])
    assert readme.read_text() == before and (res / "table1-small.md").is_file()


def test_table1_refuses_a_readme_without_markers_and_bad_json(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# no markers\n")
    res = tmp_path / "results"
    assert table1.main(["--results", str(res), "--readme", str(readme)]) == 2
    assert "table1:start" in capsys.readouterr().err
    assert readme.read_text() == "# no markers\n"
    d = result_dir(res, "iso", "full")
    d.mkdir(parents=True)
    (d / "metrics.json").write_text("{not json")
    assert table1.main(["--results", str(res), "--no-readme"]) == 2
    assert "metrics.json: not valid JSON" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
def test_simparams_read_back(tmp_path):
    post = tmp_path / "post"
    post.mkdir()
    (post / "sim_params.txt").write_text("engine liggghts\ndt 5e-05\ngravity 9.81\nrestitution 0.5\n"
                                         "poisson_ratio 0.3\nfriction 0.0\n# a comment\n\n")
    p = simparams.read(tmp_path)
    assert p == {"engine": "liggghts", "dt": 5e-5, "gravity": 9.81, "restitution": 0.5,
                 "poisson_ratio": 0.3, "friction": 0.0}
    assert simparams.describe(p) == "restitution 0.5, Poisson 0.3, friction 0, dt = 5e-05 s, g = 9.81 m/s²"
    w = {**p, "restitution_wall": 1.0, "velocity_window_steps": 400.0}
    assert simparams.describe(w) == ("restitution 0.5, 1 at the walls, Poisson 0.3, friction 0, "
                                     "dt = 5e-05 s, g = 9.81 m/s², window-averaged velocities "
                                     "over 400 steps")
    assert simparams.describe({**p, "restitution_wall": 0.5}) == simparams.describe(p)
    with pytest.raises(simparams.SimParamsError, match="sim_params.txt: no numeric load_target"):
        simparams.read(tmp_path, required=("dt", "load_target"))


@pytest.mark.parametrize("text, msg", [
    ("dt\n", "expected 'name value'"),
    ("dt nan\ngravity 0\n", "dt is nan"),
    ("dt 0\ngravity 0\n", "dt must be positive"),
    ("gravity 0\n", "no numeric dt"),
    ("dt fast\ngravity 0\n", "no numeric dt"),
])
def test_simparams_bad_files(tmp_path, text, msg):
    (tmp_path / "post").mkdir()
    (tmp_path / "post" / "sim_params.txt").write_text(text)
    with pytest.raises(simparams.SimParamsError, match=msg):
        simparams.read(tmp_path)


def test_simparams_missing_file_names_it(tmp_path):
    with pytest.raises(simparams.SimParamsError, match=r"post/sim_params.txt: cannot read.*--force-sim"):
        simparams.read(tmp_path)
    from pipelines.run import PipelineError, run_params
    with pytest.raises(PipelineError, match="sim_params.txt"):
        run_params(tmp_path)


def test_variant_rows_stand_beside_the_thesis_number_uncounted(tmp_path):
    """u_x in averaged coordinates and det F − 1 (Lagrangian) are shown against the thesis'
    u_x and tr ε, with a verdict, but the totals count each thesis quantity once."""
    _metrics(result_dir(tmp_path, "iso", "full", "liggghts"),
             {"tr_eps": {"mean_abs": 0.20, "std_abs": 0.01},
              "tr_eps_lagrangian": {"mean_abs": 0.005, "std_abs": 0.001},
              "u_x": {"mean_abs": 0.50, "std_abs": 0.01},
              "u_x_averaged": {"mean_abs": 0.001, "std_abs": 0.0001}})
    text = table1.write(tmp_path, "full").read_text()
    rows = {line.split("|")[2].strip(): line for line in text.splitlines() if line.startswith("| Iso")}
    assert "better" in rows["`tr_eps_lagrangian`"] and "worse" in rows["`tr_eps`"]
    assert "3.6 %" in rows["`tr_eps_lagrangian`"]                 # the thesis' tr ε beside it
    assert "within spread" in rows["`u_x_averaged`"]             # thesis 2.5 % ± 3.0 %
    assert "0 better, 0 within spread, 2 worse; 0 of 2 at or below half" in text
    assert "not counted" in text


def test_a_cell_measured_another_way_is_marked(tmp_path):
    """The YADE run promoted v_x from displacement velocities, LIGGGHTS' from window ones:
    the row's label is LIGGGHTS', so the YADE cell is marked and the footnote says how."""
    _metrics(result_dir(tmp_path, "iso", "full", "liggghts"),
             {"v_x": {"mean_abs": 0.05, "std_abs": 0.03, "promoted_from": "v_x_window",
                      "label": "v_x from window-averaged velocities"}})
    _metrics(result_dir(tmp_path, "iso", "full", "yade"),
             {"v_x": {"mean_abs": 0.06, "std_abs": 0.05, "promoted_from": "v_x_displacement"}})
    text = table1.write(tmp_path, "full").read_text()
    row = next(l for l in text.splitlines() if "`v_x`" in l)
    assert "6.0 % ± 5.0 % ¹" in row and "5.0 % ± 3.0 % |" in row
    assert "Iso, R yade `v_x` from `v_x_displacement`" in text


def test_region_rows_carry_what_says_why():
    """A like-with-like-in-region row (exact bulk densities) brings its signed error, the wall
    layer's share and the slab region's error into Table 1's text; other rows bring nothing."""
    from pipelines.table1 import _region_extras, region_lines

    e = {"mean_abs": 0.001, "bias": -0.0007, "bulk_over_box": 0.0254,
         "slab": {"mean_abs": 0.0031, "bias": 0.0031}}
    x = _region_extras(e)
    assert x == {"bias": -0.0007, "bulk_over_box": 0.0254, "slab_mean": 0.0031, "slab_bias": 0.0031}
    assert _region_extras({"mean_abs": 0.02}) is None and _region_extras(None) is None
    rows = [{"column": "Iso, R", "quantity": "rho", "region": {"yade": x, "liggghts": x}},
            {"column": "Iso, R", "quantity": "P", "region": {}}]
    lines = region_lines(rows)
    assert lines[0] == ("Iso, R `rho`, liggghts: signed -0.07 %; the exact bulk density is +2.54 % "
                        "above M/V; against the slab's central region 0.31 % (signed +0.31 %)")
    assert len(lines) == 2 and lines[1].startswith("Iso, R `rho`, yade")


def _packing(res, seed, m, test="iso"):
    _metrics(result_dir(res / "packings" / str(seed), test, "full"),
             {**m, "sample": {"insertion_seed": seed}})


def test_table1_over_packings_mean_spread_and_counts(tmp_path):
    """make packings: the same test on other packings; Table 1 gives each packing's error, their
    mean and spread, and the verdicts and the halved count on the means."""
    _metrics(result_dir(tmp_path, "iso", "full"),
             {"P": {"mean_abs": 0.050, "std_abs": 0.01}, "v_x": {"mean_abs": 0.105, "std_abs": 0.05},
              "rho": {"mean_abs": 0.0, "std_abs": 0.0}, "v_x_window": {"mean_abs": 0.2, "std_abs": 0.1},
              "sample": {"insertion_seed": 86028121}})
    _packing(tmp_path, 67867967, {"P": {"mean_abs": 0.006, "std_abs": 0.01},
                                  "v_x": {"mean_abs": 0.020, "std_abs": 0.03},
                                  "v_x_window": {"mean_abs": 0.1, "std_abs": 0.1}})
    _packing(tmp_path, 67867979, {"P": {"mean_abs": 0.020, "std_abs": 0.02},
                                  "v_x": {"mean_abs": 0.035, "std_abs": 0.04}})
    _packing(tmp_path, 49979693, {"P": {"mean_abs": 0.3}}, test="triax")   # a test with no main run
    text = table1.write(tmp_path, "full").read_text()
    data = json.loads((tmp_path / "table1.json").read_text())
    rows = {r["quantity"]: r for r in data["rows"] if r["test"] == "iso"}
    pk = rows["P"]["packings"]
    assert [v["seed"] for v in pk["values"]] == ["86028121", "67867967", "67867979"]
    assert pk["values"][0]["table"] and pk["n"] == 3
    assert pk["mean"] == pytest.approx((0.05 + 0.006 + 0.02) / 3, rel=1e-12)
    assert pk["spread"] == pytest.approx(float(__import__("numpy").std([0.05, 0.006, 0.02], ddof=1)), rel=1e-12)
    assert pk["std"] == pytest.approx((0.01 + 0.01 + 0.02) / 3, rel=1e-12)
    assert (pk["min"], pk["max"]) == (0.006, 0.05)
    assert rows["v_x_window"]["packings"]["n"] == 2                 # where the packing has it
    # the table's own column stays the table's run; the means have their own verdicts and count
    assert rows["P"]["liggghts_mean"] == 0.05 and rows["P"]["verdict"] == "better"
    assert rows["v_x"]["verdict"] == "within spread"
    assert rows["v_x"]["packings"]["mean"] == pytest.approx(0.16 / 3, rel=1e-12)
    assert rows["v_x"]["packings"]["verdict"] == "within spread"     # 5.3 % vs 12 % ± 8 %
    assert data["halved"] == [1, 3]                      # ρ only: P 5.0 % > 4.25 %, v_x 10.5 % > 6 %
    assert data["over_packings"]["halved"] == [3, 3]     # P 2.5 %, v_x 5.3 %; ρ its one run
    assert data["over_packings"]["verdicts"] == {"better": 2, "within spread": 1, "worse": 0}
    line = next(ln for ln in text.splitlines() if ln.startswith("| Iso, R | `P` |") and "seed" not in ln
                and ln.count("|") == 9)
    assert "5.0 % | 0.6 % | 2.0 % | 2.5 % ± 2.2 % | 8.5 % ± 2.5 % | better |" in line
    assert "the table's own packing, seed 86028121, first" in text
    assert "`v_x_window`" not in text.split("Over packings")[1].split("On the mean")[0]  # variants: JSON
    assert "3 of 3 at or below half the thesis' error" in text.split("On the mean over packings")[1]
    assert sum(r.get("packing") is not None for r in data["runs"]) == 2   # triax: no main run, not read


def test_table1_packings_refuse_a_misfiled_or_repeated_packing(tmp_path):
    _metrics(result_dir(tmp_path, "iso", "full"), {"P": {"mean_abs": 0.05, "std_abs": 0.01},
                                                   "sample": {"insertion_seed": 86028121}})
    d = result_dir(tmp_path / "packings" / "67867967", "iso", "full")
    _metrics(d, {"P": {"mean_abs": 0.01}, "sample": {"insertion_seed": 67867979}})
    with pytest.raises(table1.Table1Error, match=r"67867967/iso/metrics.json: its packing was "
                                                  r"inserted with seed 67867979"):
        table1.write(tmp_path, "full")
    _metrics(d, {"P": {"mean_abs": 0.01}, "sample": {"insertion_seed": 67867967}})
    _packing(tmp_path, 86028121, {"P": {"mean_abs": 0.05}})
    with pytest.raises(table1.Table1Error, match=r"86028121/iso/metrics.json: the packing of the "
                                                  r"table's own run .* again"):
        table1.write(tmp_path, "full")
    assert not (tmp_path / "table1.md").exists()


def test_report_says_why_a_variant_row_loses_from_the_run_itself():
    from pipelines.report import _why_worse

    m = {"v_x": {"mean_abs": 0.044, "label": "v_x, averaged"}, "v_x_averaged": {"mean_abs": 0.091},
         "tr_eps_rate": {"mean_abs": 0.087}}
    worse = [{"quantity": "v_x_slab", "ours_mean": 0.525},
             {"quantity": "tr_eps_rate_instantaneous", "ours_mean": 0.254},
             {"quantity": "P", "ours_mean": 0.3}]                      # not a variant: no line
    L = _why_worse(worse, m)
    assert len(L) == 3 and L[0] == ""
    assert "`v_x_slab` measures `v_x` another way" in L[1] and "is 4.4 %" in L[1]
    assert "(`v_x_averaged`) give 9.1 %, so the slab's thin central band" in L[1]
    assert "`tr_eps_rate` itself" in L[2] and "8.7 %" in L[2] and "averaged coordinates" not in L[2]
    m["v_x_averaged"]["mean_abs"] = 0.4                                # the velocities lose it
    assert "the dumped velocities, more than the slab, make the loss" in _why_worse(worse[:1], m)[1]
    assert _why_worse([{"quantity": "v_x_slab", "ours_mean": 0.5}], {}) == []


def test_table1_names_each_engines_missing_tests_and_the_runs_cost(tmp_path):
    """Beside the rows: which engine has not run which test at this size, and what each
    simulation behind the table cost (particle-steps per second per rank from its own run)."""
    def run(d, np_, wall, t_end, created=False, source=None):
        _metrics(d, {"P": {"mean_abs": 0.02, "std_abs": 0.01}})
        data = json.loads((d / "metrics.json").read_text())
        settings = {"np": np_} if source is None else {"np": np_, "sample_source": source}
        data["run"]["simulation"].update({"wall_clock_s": wall, "settings": settings,
                                          "load_average": [2.0, 3.5], "sample_created": created})
        data["run"].update({"sim_params": {"dt": 5e-5}, "t_end_s": t_end})
        (d / "metrics.json").write_text(json.dumps(data))

    run(result_dir(tmp_path, "iso", "full", "liggghts"), 2, 185.0, 1.2, created=True)
    run(result_dir(tmp_path, "triax", "full", "yade"), 1, 7160.0, 2.3115)
    # YADE from the LIGGGHTS packing: its "new" sample is that packing converted, not made
    run(result_dir(tmp_path, "shear", "full", "yade"), 1, 3134.0, 1.0, created=True,
        source="/runs/samples/random_full")
    text = table1.write(tmp_path, "full").read_text()
    lines = {ln.split("|")[1].strip() + "/" + ln.split("|")[2].strip(): ln
             for ln in text.splitlines() if ln.startswith("| ") and ln.count("|") == 9}
    iso, tri = lines["Iso, R/liggghts"], lines["Triax, R/yade"]
    assert "| 24764 | 24000 | 2 | 185 s (and its sample) | 1.61e+06 | 2.0, 3.5 |" in iso
    shear = [ln for k, ln in lines.items() if k.endswith("/yade") and "3134 s" in ln]
    assert len(shear) == 1 and "3134 s (and converting the LIGGGHTS sample) |" in shear[0]
    assert "| 24764 | 46230 | 1 | 7160 s | 1.6e+05 |" in tri
    # iso ran with LIGGGHTS only, triax with YADE only; the tests no engine ran stay "not run yet"
    assert "LIGGGHTS-PUBLIC 3.8.0: not run at this size: `triax`, `shear`." in text
    assert "YADE 2023.02a: not run at this size: `iso`." in text
    assert "Not run yet: `iso-cubic`, `gravity`" in text


def test_cost_readme_block_is_written_from_the_runs_and_refused_without_markers(tmp_path, capsys):
    """--cost-readme rewrites that file's sim-cost-<size> block with the runs' cost table
    (sims/yade/README.md's run times, written by make sim-times), stamped; a file without the
    markers, or no run with a wall clock, is one clear error and the file is left as it was."""
    res = tmp_path / "results"
    doc = tmp_path / "YADE.md"
    doc.write_text("# runs\n\n<!-- sim-cost-small:start -->\nold\n<!-- sim-cost-small:end -->\n\nend\n")
    for eng, wall in (("liggghts", 4.0), ("yade", 16.0)):
        d = result_dir(res, "iso", "small", eng)
        _metrics(d, {"P": {"mean_abs": 0.02, "std_abs": 0.01}})
        data = json.loads((d / "metrics.json").read_text())
        data["run"]["n_particles"] = 300
        data["run"]["simulation"].update({"wall_clock_s": wall, "settings": {"np": 1},
                                          "load_average": [1.0, 2.0]})
        data["run"].update({"sim_params": {"dt": 5e-5}, "t_end_s": 0.8})
        (d / "metrics.json").write_text(json.dumps(data))
    assert table1.main(["--results", str(res), "--size", "small", "--cost-readme", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith("# runs\n\n<!-- sim-cost-small:start -->\n") and text.endswith("end\n")
    block = text.split("start -->")[1].split("<!--")[0]
    assert "old" not in block and "make sim-times" in block
    # 300 particles x 16000 steps in 4 s and 16 s
    assert "| Iso, R | liggghts | 300 | 16000 | 1 | 4 s | 1.2e+06 | 1.0, 2.0 |" in block
    assert "| Iso, R | yade | 300 | 16000 | 1 | 16 s | 3e+05 | 1.0, 2.0 |" in block
    assert "Written by `make table1` from 2 metrics.json files" in block
    before = text
    table1.main(["--results", str(res), "--size", "small", "--cost-readme", str(doc)])
    assert doc.read_text() == before                       # idempotent
    bare = tmp_path / "bare.md"
    bare.write_text("# no markers\n")
    assert table1.main(["--results", str(res), "--size", "small", "--cost-readme", str(bare)]) == 2
    assert "sim-cost-small:start" in capsys.readouterr().err and bare.read_text() == "# no markers\n"
    empty = tmp_path / "empty"
    assert table1.main(["--results", str(empty), "--size", "small", "--cost-readme", str(doc)]) == 2
    assert "no small-size test run has a recorded wall clock" in capsys.readouterr().err
    assert doc.read_text() == before and not empty.exists()
    # make sim-times writes into sims/yade/README.md, which holds the block
    readme = Path(table1.ROOT) / "sims" / "yade" / "README.md"
    assert "sim-cost-small" in readme.read_text()
    check(readme, "sim-cost-small")


def test_table1_with_no_runs_is_refused_and_leaves_the_readme(tmp_path, capsys):
    """No finished run in --results (a fresh clone's `make table1` without ALSO): one line naming
    the folder and where the committed runs are; README's block and results/ are left alone."""
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n<!-- table1:start -->\nthe table\n<!-- table1:end -->\n")
    before = readme.read_text()
    rc = table1.main(["--results", str(tmp_path / "results"), "--readme", str(readme)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert f"{tmp_path / 'results'}: no finished full-size run of any test" in err
    assert "make table1 ALSO=records/full" in err
    assert readme.read_text() == before and not (tmp_path / "results" / "table1.md").exists()
    # runs in --also count: a tmp records folder with one run is tabulated
    rec = tmp_path / "rec"
    _metrics(result_dir(rec, "iso", "full", "liggghts"), {"P": {"mean_abs": 0.02, "std_abs": 0.01}})
    assert table1.main(["--results", str(tmp_path / "results"), "--also", str(rec),
                        "--readme", str(readme)]) == 0
    assert readme.read_text() != before
