"""Parameter studies (grainbreak.study): local pool, Dask, resuming after a killed driver, failures,
bad input; the Weibull fit (grainbreak.weibull) against independent computations."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from grainbreak import size_effect, study, weibull
from grainbreak.cli import main as cli_main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def small_study(output, reports=(), **fixed):
    """3 sizes x 4 seeds of the synthetic strength experiment (milliseconds per run); no
    report figure unless asked (matplotlib takes seconds)."""
    return {"name": "small", "experiment": "weibull_strength", "output": str(output), "seeds": {"count": 4},
            "fixed": {"modulus": 4.0, **fixed}, "grid": {"size": [0.02, 0.04, 0.08]}, "reports": list(reports)}


def table_bytes(folder):
    return (Path(folder) / "table.csv").read_bytes()


def test_local_pool_runs_every_point_and_retries_failures(tmp_path):
    flag = tmp_path / "failing"
    flag.touch()
    spec = small_study(tmp_path / "a", fail_seeds=[2], fail_while=str(flag))
    out = study.run(spec, workers=2, progress=False, echo=None)
    assert out["ran"] == 12 and out["counts"] == {"done": 9, "failed": 3, "missing": 0}
    rows = out["table"]
    assert [(r["size"], r["seed"]) for r in rows] == [(d, s) for d in (0.02, 0.04, 0.08) for s in range(4)]
    assert [r["status"] for r in rows if r["seed"] == 2] == ["failed"] * 3
    # Each run's own file, named by its parameters' hash; the failures with their tracebacks.
    files = sorted(p.name for p in (tmp_path / "a" / "runs").iterdir())
    assert files == sorted(f"{r['run']}.h5" for r in rows)
    failures = (tmp_path / "a" / "failures.txt").read_text()
    assert failures.count("## run ") == 3 and "RuntimeError: weibull_strength: seed 2 is in fail_seeds" in failures
    # The table's results are the experiment's, exactly (CSV floats round-trip).
    done = [r for r in rows if r["status"] == "done"]
    for r in done:
        expect = study.EXPERIMENTS["weibull_strength"].function({"modulus": 4.0, "size": r["size"], "seed": r["seed"]})
        assert r["force"] == expect["force"]
    lines = (tmp_path / "a" / "table.csv").read_text().splitlines()
    header, first = lines[0].split(","), lines[1].split(",")
    assert float(first[header.index("force")]) == done[0]["force"]
    # Again: nothing done is re-run; the failed runs are retried (and now pass).
    flag.unlink()
    again = study.run(spec, workers=2, progress=False, echo=None)
    assert again["ran"] == 3 and again["counts"] == {"done": 12, "failed": 0, "missing": 0}
    assert study.run(spec, workers=2, progress=False, echo=None)["ran"] == 0


def test_dask_cluster_gives_the_same_table_bit_for_bit(tmp_path):
    distributed = pytest.importorskip("distributed")
    study.run(small_study(tmp_path / "local"), workers=2, progress=False, echo=None)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        out = study.run(small_study(tmp_path / "dask", ["size_effect"]), scheduler=cluster.scheduler_address, progress=False,
                        echo=None)
    assert out["ran"] == 12 and out["counts"]["done"] == 12
    assert table_bytes(tmp_path / "dask") == table_bytes(tmp_path / "local")
    assert (tmp_path / "dask" / "size_effect.png").stat().st_size > 0


def alive(pid):
    """A running (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


DRIVER = """
import sys
from grainbreak import study
study.run(sys.argv[1], workers=2, progress=False, echo=None)
"""


def test_killed_driver_resumes_to_the_same_table(tmp_path):
    text = 'experiment = "weibull_strength"\nseeds = { count = 8 }\n[fixed]\nsleep = 0.1\n[grid]\nsize = [0.02, 0.04]\n'
    path = tmp_path / "killed.toml"
    path.write_text(f'output = "{tmp_path / "out_killed"}"\n' + text)
    study.run(path, output=tmp_path / "out_straight", workers=2, progress=False, echo=None)
    # The driver in its own process, SIGKILLed once about half of the 16 runs are written.
    runs = tmp_path / "out_killed" / "runs"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, str(path)], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and not (runs.exists() and len(list(runs.glob("*.h5"))) >= 6):
        assert driver.poll() is None, driver.stderr.read().decode()
        time.sleep(0.02)
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    driver.stderr.close()
    done_before = {p.name for p in runs.glob("*.h5")}
    assert 6 <= len(done_before) < 16
    # The driver's workers do not outlive it.
    workers = {study.read_run(p)["pid"] for p in runs.glob("*.h5")}
    assert len(workers) == 2
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(alive(pid) for pid in workers):
        time.sleep(0.05)
    assert not any(alive(pid) for pid in workers)
    out = study.run(path, workers=2, progress=False, echo=None)
    assert out["ran"] == 16 - len(done_before)  # only what was missing
    assert table_bytes(tmp_path / "out_killed") == table_bytes(tmp_path / "out_straight")


KILLING_DRIVER = """
import json, sys
from grainbreak import study
out = study.run(json.loads(sys.argv[1]), workers=2, progress=False, echo=None)
print(json.dumps([[r["size"], r["seed"], r["status"]] for r in out["table"]]))
"""


def run_driver(code, *args, timeout=120):
    """Runs a study driver in its own process with a timeout, so that a hang fails the test instead
    of hanging the suite (on timeout the driver is SIGKILLed and its workers end themselves)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    try:
        return subprocess.run([sys.executable, *code, *args], env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"the study driver hung (no end within {timeout} s):\n{(exc.stderr or b'')[-3000:]!r}")


@pytest.mark.parametrize("sizes, seeds, kill_seeds", [
    ([0.02, 0.04, 0.08], 4, [1]),           # the case: one killer per size
    ([0.02, 0.04], 30, list(range(1, 30, 5))),  # 12 deaths among 60 runs: breaks while the other worker starts runs
])
def test_a_killed_worker_loses_only_its_own_run(tmp_path, sizes, seeds, kill_seeds):
    # Each death breaks the ProcessPoolExecutor and fails every pending run; the driver's recovery
    # (fresh pools, the runs under way retried alone) must fail the killers only, in bounded time.
    spec = {**small_study(tmp_path / "k", kill_seeds=kill_seeds), "seeds": {"count": seeds}, "grid": {"size": sizes}}
    done = run_driver(["-c", KILLING_DRIVER], json.dumps(spec))
    assert done.returncode == 0, done.stderr[-3000:]
    rows = json.loads(done.stdout)
    assert [(d, s) for d, s, status in rows if status != "done"] == [(d, s) for d in sizes for s in kill_seeds]
    failures = (tmp_path / "k" / "failures.txt").read_text()
    assert failures.count("## run ") == len(sizes) * len(kill_seeds)
    assert failures.count("died (killed by SIGKILL), and again when the run was retried") == len(sizes) * len(kill_seeds)
    # The others' files hold the results of an undisturbed run.
    for row in study.read_table(spec):
        if row["status"] == "done":
            assert row["force"] == study.EXPERIMENTS["weibull_strength"].function(
                {"modulus": 4.0, "size": row["size"], "seed": row["seed"]})["force"]


def test_a_killed_dask_worker_loses_only_its_own_run(tmp_path):
    # Worker processes (nannies restart them), one thread each, and allowed-failures 0: Dask gives
    # up on a run at the first death of a worker that held it, the killer's and those of the runs
    # queued with it (2 per worker at the default saturation), so the study's second pass, one run
    # at a time, is what keeps the others (each death costs a worker restart: about a second).
    distributed = pytest.importorskip("distributed")
    import dask

    flag = tmp_path / "killing"
    flag.touch()
    spec = {**small_study(tmp_path / "dk", kill_seeds=[1], fail_while=str(flag), sleep=0.1), "seeds": {"count": 8},
            "grid": {"size": [0.04]}}
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        out = study.run(spec, scheduler=cluster.scheduler_address, progress=False, echo=None)
        assert out["ran"] == 8 and out["counts"] == {"done": 7, "failed": 1, "missing": 0}
        assert [row["seed"] for row in out["table"] if row["status"] == "failed"] == [1]
        failures = (tmp_path / "dk" / "failures.txt").read_text()
        assert failures.count("## run ") == 1 and failures.count("dask: KilledWorker: ") == 1
        assert "run alone after Dask gave it up a first time: KilledWorker" in failures
        # The others hold the results of an undisturbed run; running again (the killer mended) runs
        # the failed run only.
        for row in out["table"]:
            if row["status"] == "done":
                assert row["force"] == study.EXPERIMENTS["weibull_strength"].function(
                    {"modulus": 4.0, "size": row["size"], "seed": row["seed"]})["force"]
        flag.unlink()
        again = study.run(spec, scheduler=cluster.scheduler_address, progress=False, echo=None)
    assert again["ran"] == 1 and again["counts"] == {"done": 8, "failed": 0, "missing": 0}


UNGUARDED_SCRIPT = """
import json, sys
from grainbreak import study
study.run(json.loads(sys.argv[1]), workers=2, progress=False, echo=None)
"""


def test_workers_that_die_before_any_run_stop_the_study_with_an_error(tmp_path):
    # A script without the __main__ guard: each forkserver worker imports it, calls study.run and
    # dies at start-up. The driver gives up after IDLE_POOLS broken pools (it used to loop for ever).
    script = tmp_path / "unguarded.py"
    script.write_text(UNGUARDED_SCRIPT)
    done = run_driver([str(script)], json.dumps(small_study(tmp_path / "u")), timeout=180)
    assert done.returncode == 1
    assert "RuntimeError: the local pool's worker processes died 3 times in a row" in done.stderr
    assert 'if __name__ == "__main__":' in done.stderr
    assert list((tmp_path / "u" / "runs").iterdir()) == []


def test_report_rebuilds_without_running(tmp_path, capsys):
    spec = small_study(tmp_path / "r", ["size_effect"])
    study.run(spec, workers=1, progress=False, echo=None)
    before = table_bytes(tmp_path / "r")
    (tmp_path / "r" / "table.csv").unlink()
    (tmp_path / "r" / "size_effect.png").unlink()
    out = study.report(spec, echo=None)
    assert table_bytes(tmp_path / "r") == before and (tmp_path / "r" / "size_effect.png").exists()
    assert out["counts"]["done"] == 12


def test_parquet_table_equals_the_csv_table(tmp_path):
    parquet = pytest.importorskip("pyarrow.parquet")
    # Failed runs (empty results), censored ones (NaN force), bools, strings, ints and floats.
    spec = small_study(tmp_path / "p", fail_seeds=[2], censor_above=2e3)
    out = study.run(spec, workers=1, progress=False, echo=None)
    assert out["counts"]["failed"] == 3 and any(row.get("censored") for row in out["table"])
    lines = (tmp_path / "p" / "table.csv").read_text().splitlines()
    header = lines[0].split(",")
    table = parquet.read_table(tmp_path / "p" / "table.parquet")
    assert table.column_names == header
    got = table.to_pylist()
    assert len(got) == len(lines) - 1
    for line, row, expected in zip(lines[1:], got, out["table"]):
        assert line.split(",") == [study._format(row[c]) for c in header]  # the CSV's text, value by value
        for c in header:
            same = row[c] == expected.get(c) or (isinstance(row[c], float) and math.isnan(row[c])
                                                 and math.isnan(expected[c]))
            assert same, (c, row[c], expected.get(c))
    assert table.schema.field("force").type == "double" and table.schema.field("censored").type == "bool"
    # A column of numbers and strings is written as the CSV's strings.
    mixed = study._write_parquet([{"a": 1.5, "b": 1}, {"a": "x"}], tmp_path / "mixed.parquet")
    assert parquet.read_table(mixed).to_pydict() == {"a": ["1.5", "x"], "b": [1, None]}


def test_without_pyarrow_there_is_no_parquet_table(tmp_path, monkeypatch):
    spec = small_study(tmp_path / "n")
    study.run(spec, workers=1, progress=False, echo=None)
    (tmp_path / "n" / "table.parquet").write_text("stale")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    out = study.report(spec, echo=None)
    assert not (tmp_path / "n" / "table.parquet").exists()
    assert [p.name for p in out["files"]][:2] == ["table.csv", "timings.csv"]


def test_size_effect_report_recovers_the_synthetic_law(tmp_path):
    # Paired quantiles: each size's sample is the same up to the size law, so the slope of the
    # Weibull scales is the law's exponent -3/m to round-off, whatever the sample.
    spec = small_study(tmp_path / "s", ["size_effect"])
    spec["seeds"] = {"count": 20}
    study.run(spec, workers=1, progress=False, echo=None)
    per_size, slope = size_effect.analyse(study.read_table(spec))
    assert slope["slope"] == pytest.approx(-0.75, abs=1e-9)
    assert slope["slope_lo"] <= -0.75 <= slope["slope_hi"]
    moduli = [row["weibull_modulus"] for row in per_size]
    assert moduli[0] == pytest.approx(moduli[2], rel=1e-9) and 2.0 < moduli[0] < 8.0
    lines = (tmp_path / "s" / "size_effect.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("size_m,n,n_split,n_censored")


def test_size_effect_report_of_a_size_with_one_grain(tmp_path):
    # A study stopped early: one grain at the second size (no fit there), the figure still drawn.
    rows = [{"size": 0.02, "held": f, "censored": False} for f in (10.0, 20.0, 30.0)]
    rows.append({"size": 0.04, "held": 25.0, "censored": False})
    files = size_effect.size_effect_report(rows, tmp_path)
    assert (tmp_path / "size_effect.png").stat().st_size > 0 and len(files) == 3
    lines = (tmp_path / "size_effect.csv").read_text().splitlines()
    assert lines[2].startswith("0.04,1,1,0,15625.0,nan")


def test_cli_runs_and_reports(tmp_path, capsys):
    path = tmp_path / "cli.toml"
    path.write_text(f'experiment = "weibull_strength"\noutput = "{tmp_path / "c"}"\nseeds = [0, 1, 2]\n'
                    f'reports = []\n[grid]\nsize = [0.02, 0.04]\n')
    assert cli_main(["study", str(path), "--workers", "1", "--no-progress"]) == 0
    assert "6 runs, 6 done, 0 failed" in capsys.readouterr().out
    assert cli_main(["study", str(path), "--report"]) == 0
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["study", "--help"])
    assert exit_info.value.code == 0
    help_text = capsys.readouterr().out
    for key in study.TOP_LEVEL_KEYS:
        assert key in help_text
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["study", str(tmp_path / "nothing.toml")])
    assert exit_info.value.code == 2 and "cannot read the study file" in capsys.readouterr().err


def test_example_study_files_load():
    for path in sorted(EXAMPLES.glob("*.toml")):
        s = study.load(path)
        assert s.runs()


@pytest.mark.parametrize("change, message", [
    ({"colour": "red"}, "unknown key(s) 'colour'"),
    ({"grid": {}}, "the grid is empty"),
    ({"grid": {"size": []}}, "grid.size is empty"),
    ({"experiment": "nope"}, "unknown experiment 'nope'"),
    ({"fixed": {"modulus": 4.0, "colour": 1}}, "has no parameter(s) 'colour'"),
    ({"seeds": []}, "seeds is empty"),
    ({"seeds": {"count": 0}}, "seeds.count an int >= 1"),
    ({"fixed": {"modulus": float("nan")}}, "not a finite number"),
    ({"grid": {"size": [0.02, 0.02]}}, "repeated values"),
    ({"reports": ["pie"]}, "unknown report(s) 'pie'"),
])
def test_bad_study_input_is_refused_before_any_run(tmp_path, change, message):
    spec = {**small_study(tmp_path / "bad"), **change}
    with pytest.raises(ValueError) as info:
        study.run(spec, progress=False, echo=None)
    assert message in str(info.value)
    assert not (tmp_path / "bad").exists()


def test_unknown_key_in_a_toml_file_names_the_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text('experiment = "weibull_strength"\nseed = [1]\n[grid]\nsize = [0.02]\n')
    with pytest.raises(ValueError, match=r"typo\.toml: unknown key\(s\) 'seed'"):
        study.load(path)
    path.write_text('experiment = "weibull_strength"\n[grid\n')
    with pytest.raises(ValueError, match="not a valid TOML file"):
        study.load(path)


def test_a_scheduler_that_does_not_answer_is_an_error_before_any_run(tmp_path):
    pytest.importorskip("distributed")
    with pytest.raises(ValueError, match="does not answer"):
        study.run(small_study(tmp_path / "nowhere"), scheduler="tcp://127.0.0.1:9", scheduler_timeout=1.0,
                  progress=False, echo=None)
    assert not (tmp_path / "nowhere").exists()


# ---------------------------------------------------------------------------------------------
# Weibull statistics


def direct_log_likelihood(m, s, x, censored):
    """log of prod f(x_i) over failures x prod S(x_i) over survivors, written out."""
    pdf = (m / s) * (x / s) ** (m - 1) * np.exp(-(x / s) ** m)
    survival = np.exp(-(x / s) ** m)
    return float(np.log(pdf[~censored]).sum() + np.log(survival[censored]).sum())


@pytest.mark.parametrize("censor", [False, True])
def test_weibull_fit_is_the_likelihood_maximum(censor):
    rng = np.random.default_rng(7)
    x = 2.0e5 * rng.weibull(6.0, size=30)
    censored = x > 2.1e5 if censor else np.zeros(x.size, bool)
    x = np.where(censored, 2.1e5, x)
    f = weibull.fit(x, censored)
    assert f.failures == int((~censored).sum()) and (censor is False) == (f.failures == 30)
    assert f.log_likelihood == pytest.approx(direct_log_likelihood(f.modulus, f.scale, x, censored), rel=1e-12)
    # A brute-force grid around the estimate finds nothing higher.
    ms = f.modulus * np.linspace(0.8, 1.2, 81)
    ss = f.scale * np.linspace(0.9, 1.1, 81)
    best = max(direct_log_likelihood(m, s, x, censored) for m in ms for s in ss)
    assert best <= f.log_likelihood + 1e-9
    # Profile intervals: at each end the likelihood, maximised over the other parameter on a
    # fine grid, is 1.92 (chi2(1) 95 % / 2) below the maximum.
    for end in f.modulus_interval:
        others = f.scale * np.linspace(0.8, 1.25, 3001)
        top = max(direct_log_likelihood(end, s, x, censored) for s in others)
        assert top == pytest.approx(f.log_likelihood - 1.920729, abs=2e-3)
    for end in f.scale_interval:
        others = f.modulus * np.linspace(0.5, 1.6, 3001)
        top = max(direct_log_likelihood(m, end, x, censored) for m in others)
        assert top == pytest.approx(f.log_likelihood - 1.920729, abs=2e-3)
    assert f.modulus_interval[0] < f.modulus < f.modulus_interval[1]


def test_weibull_fit_converges_to_the_truth_on_a_large_sample():
    x = 3.0 * np.random.default_rng(1).weibull(5.0, size=20000)
    f = weibull.fit(x)
    assert f.modulus == pytest.approx(5.0, rel=0.02) and f.scale == pytest.approx(3.0, rel=0.005)
    assert f.modulus_interval[0] < 5.0 < f.modulus_interval[1]


def test_median_ranks_by_hand():
    x, F = weibull.median_ranks([3.0, 1.0, 2.0])
    assert list(x) == [1.0, 2.0, 3.0]
    assert F == pytest.approx([(i - 0.3) / 3.4 for i in (1, 2, 3)])
    # Johnson's adjusted ranks: 1 (fail), 2 (held), 3 (fail), 4 (fail) of n = 4:
    # ranks 1, then 1 + (5 - 1) / (1 + 2) = 7/3, then 7/3 + (5 - 7/3) / 2 = 11/3.
    x, F = weibull.median_ranks([1.0, 2.0, 3.0, 4.0], [False, True, False, False])
    assert list(x) == [1.0, 3.0, 4.0]
    assert F == pytest.approx([(r - 0.3) / 4.4 for r in (1.0, 7 / 3, 11 / 3)])


def test_weibull_bad_input():
    with pytest.raises(ValueError, match="at least 2 distinct failures"):
        weibull.fit([1.0, 2.0], [False, True])
    with pytest.raises(ValueError, match="finite and > 0"):
        weibull.fit([1.0, -2.0, 3.0])
    assert math.isfinite(weibull.fit([1.0, 2.0, 3.0]).modulus)


def test_crushing_grains_scale_with_size_and_mesh_the_same_whatever_ran_before(churn_cgal_allocations):
    from grainbreak.experiments import grain_mesh
    from grainbreak.grains import oedometer_grains
    from grainbreak.meshing import mesh_polyhedra

    small = grain_mesh({"size": 0.02, "subgrain_volume": 2e-7, "seed": 4})
    mesh_polyhedra(oedometer_grains(3, seed=1), 20)  # gmsh history in this process
    kept = churn_cgal_allocations()  # and CGAL's (docs/design.md, Determinism)
    large = grain_mesh({"size": 0.04, "subgrain_volume": 2e-7, "seed": 4})
    # The hull vertices come first, in the generator's order: the same shape, scaled by 2.
    n_hull = len(oedometer_grains(1, 0.02, seed=4)[0])
    np.testing.assert_allclose(large.points[:n_hull], 2 * small.points[:n_hull], rtol=1e-12, atol=1e-15)
    assert large.volume == pytest.approx(8 * small.volume, rel=1e-12)
    # Subgrains of about the same mean volume: the target count is volume / subgrain_volume.
    assert large.n_tets == pytest.approx(large.volume / 2e-7, rel=0.3) and large.n_tets > 4 * small.n_tets
    again = grain_mesh({"size": 0.04, "subgrain_volume": 2e-7, "seed": 4})
    assert np.array_equal(again.points, large.points) and np.array_equal(again.tets, large.tets)


def test_crushing_run_passes_row_order_seed_and_rigid_fragments_to_crush():
    from grainbreak import crushing
    from grainbreak.experiments import crushing_run, grain_mesh

    params = {"size": 0.02, "n_subgrains": 12, "seed": 1, "max_steps": 30}
    mesh = crushing.rest_on_stable_face(grain_mesh(params))
    default = crushing_run(params)
    for options in ({"row_order_seed": 3}, {"rigid_fragments": True}):
        run = crushing_run({**params, **options})
        direct = crushing.crush(mesh, 1e5, max_steps=30, **options)
        # The run is crush() with the option (the same sweeps, step by step), and not the default.
        assert run["sweeps"] == direct.sweeps and np.array_equal(run["trace_sweeps"], direct.trace["sweeps"])
        assert run["sweeps"] != default["sweeps"]
