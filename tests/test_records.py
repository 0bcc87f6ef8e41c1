"""Committed records of finished runs (pipelines/records.py) and Table 1 completed from them
(pipelines.table1 --also)."""
import json

import pytest

from pipelines import records, table1
from pipelines.run import result_dir


def _run(root, test, engine, m, size="full", commit="0123456789abcdef", finished="2026-12-25T07:00:00",
         seed=None):
    d = (result_dir(root / "packings" / str(seed), test, size, engine) if seed is not None
         else result_dir(root, test, size, engine))
    d.mkdir(parents=True, exist_ok=True)
    if seed is not None:
        m = {**m, "sample": {"insertion_seed": seed}}
    (d / "metrics.json").write_text(json.dumps({
        "metrics": m, "run": {"test": test, "engine": engine, "size": size, "n_particles": 24764,
                              "code": {"commit": commit, "dirty": False},
                              "simulation": {"finished": finished}, "analysed": finished}}))
    return d / "metrics.json"


def test_records_copy_each_finished_run_where_table1_finds_it(tmp_path):
    res, rec = tmp_path / "results", tmp_path / "records"
    a = _run(res, "iso", "liggghts", {"P": {"mean_abs": 0.01, "std_abs": 0.01}})
    b = _run(res, "triax", "yade", {"eps_zz": {"mean_abs": 0.02, "std_abs": 0.01}})
    c = _run(res, "iso", "liggghts", {"P": {"mean_abs": 0.03}}, seed=67867967)
    _run(res, "shear", "yade", {"P": {"mean_abs": 0.5}}, size="small")       # another size
    done = records.copy(res, "full", rec)
    assert sorted(p.relative_to(rec).as_posix() for p in done) == [
        "iso/metrics.json", "packings/67867967/iso/metrics.json", "triax-yade/metrics.json"]
    for src in (a, b, c):
        assert (rec / src.relative_to(res)).read_bytes() == src.read_bytes()
    assert records.copy(res, "full", tmp_path / "only", only=["triax:yade"]) == [
        tmp_path / "only" / "triax-yade" / "metrics.json"]


@pytest.mark.parametrize("edit, msg", [
    (lambda d: d.update(run={**d["run"], "engine": "yade"}), "its run is engine 'yade', but it lies in "
                                                            "the folder of engine 'liggghts'"),
    (lambda d: d["run"]["simulation"].pop("finished"), "no finish time"),
    (lambda d: d.pop("metrics"), "not a run's metrics.json"),
])
def test_records_refuse_a_file_that_is_not_its_folders_finished_run(tmp_path, edit, msg, capsys):
    res, rec = tmp_path / "results", tmp_path / "records"
    _run(res, "gravity", "yade", {"P_z": {"mean_abs": 0.05}})
    p = _run(res, "iso", "liggghts", {"P": {"mean_abs": 0.01}})
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))
    assert records.main(["--results", str(res), "--to", str(rec)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and msg in err and len(err.strip().splitlines()) == 1
    assert not rec.exists()                       # refused before anything was written
    p.write_text("{not json")
    with pytest.raises(records.RecordsError, match="iso/metrics.json: not valid JSON"):
        records.copy(res, "full", rec)
    with pytest.raises(records.RecordsError, match="no test 'isotropic'"):
        records.copy(res, "full", rec, only=["isotropic"])
    with pytest.raises(records.RecordsError, match="no full-size run has a metrics.json"):
        records.copy(tmp_path / "empty", "full", rec)


def test_table1_takes_the_tests_not_run_from_the_records_and_names_them(tmp_path):
    res, rec = tmp_path / "results", tmp_path / "records"
    _run(res, "iso", "liggghts", {"P": {"mean_abs": 0.010, "std_abs": 0.005}}, commit="aaaaaaaaaaaa1")
    _run(rec, "iso", "liggghts", {"P": {"mean_abs": 0.900, "std_abs": 0.005}})   # shadowed by results
    _run(rec, "iso", "yade", {"P": {"mean_abs": 0.026, "std_abs": 0.01}}, commit="bbbbbbbbbbbb2")
    _run(rec, "triax", "yade", {"P": {"mean_abs": 0.031, "std_abs": 0.01}})
    _run(rec, "iso", "liggghts", {"P": {"mean_abs": 0.002}}, seed=67867967)
    text = table1.write(res, "full", also=[rec]).read_text()
    data = json.loads((res / "table1.json").read_text())
    p = next(r for r in data["rows"] if r["test"] == "iso" and r["quantity"] == "P")
    assert (p["liggghts_mean"], p["yade_mean"]) == (0.010, 0.026)        # results first, then records
    assert [(v["seed"], v["mean"]) for v in p["packings"]["values"] if not v["table"]] == [
        ("67867967", 0.002)]                                       # a packing from the records
    assert p["packings"]["mean"] == pytest.approx(0.006, rel=1e-12)
    paths = {(r["test"], r["engine"], r.get("packing")): r["path"] for r in data["runs"]}
    assert paths[("iso", "liggghts", None)].startswith(str(res))
    assert paths[("iso", "yade", None)].startswith(str(rec))
    assert ("Triax, R yade" in text and f"From `{rec}` (runs not in the results folder): "
            "Iso, R yade, Iso, R liggghts (packing 67867967), Triax, R yade." in text)
    assert "aaaaaaaaaaaa" in text and "bbbbbbbbbbbb" in text           # both codes in the stamp
    # without --also the records are not read; a missing --also folder is one clear error
    alone = table1.write(res, "full").read_text()
    assert "From `" not in alone and "YADE 2023.02a: not run at this size" in alone
    assert table1.main(["--results", str(res), "--no-readme", "--also", str(tmp_path / "nope")]) == 2


def test_table1_says_whether_the_engines_started_from_the_same_packing(tmp_path):
    """Runs kept from different days must be like with like: Table 1 compares the two engines'
    first-frame fingerprints per test and names the tests on different packings."""
    import numpy as np

    from pipelines.sample import fingerprint

    rng = np.random.default_rng(5)
    x, r = rng.uniform(0, 0.6, (500, 3)), rng.uniform(0.012, 0.02, 500)
    fp = fingerprint(x, r)
    other = fingerprint(rng.uniform(0, 0.6, (500, 3)), r)
    res = tmp_path / "results"
    for test, yfp in (("iso", fp), ("triax", other), ("shear", None)):
        _run(res, test, "liggghts", {"P": {"mean_abs": 0.01}, "sample": {"fingerprint": fp}})
        _run(res, test, "yade", {"P": {"mean_abs": 0.01}, "sample": {"fingerprint": yfp}})
    _run(res, "gravity", "liggghts", {"P": {"mean_abs": 0.01}, "sample": {"fingerprint": fp}})
    text = table1.write(res, "full").read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("The two engines' runs started"))
    assert ("the same packing: Iso, R; **different packings**: Triax, R; not known (a run "
            "without the fingerprint): Shear, R.") in line
    data = json.loads((res / "table1.json").read_text())
    same = {r["test"]: r.get("same_packing", "absent") for r in data["rows"]}
    assert same == {"iso": True, "triax": False, "shear": None, "gravity": "absent"}


def _table1_block(text):
    from pipelines.readme import markers

    start, end = markers("table1")
    block = text[text.index(start) + len(start):text.index(end)]
    # which runs came from the records depends on what results/ held when the block was made
    return [ln for ln in block.splitlines() if ln and "(runs not in the results folder)" not in ln]


def test_readme_table1_is_what_the_committed_records_give(tmp_path):
    """README's Table 1 block is code's output from records/full: regenerated from the
    committed records alone it is the same, line for line (only the line naming which runs
    came from the records may differ). A hand edit of the block, or a record changed without
    regenerating the table, fails here."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    committed = (root / "README.md").read_text()
    readme = tmp_path / "README.md"
    readme.write_text(committed)
    table1.write(tmp_path / "results", "full", readme=readme, also=[root / "records" / "full"])
    assert _table1_block(readme.read_text()) == _table1_block(committed)
