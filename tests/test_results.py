"""Results files (results.py): rows appended as a run goes, readable after a SIGKILL."""
import dataclasses
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from grainbreak import results


@dataclasses.dataclass
class Params:
    cohesion: float = 1e5
    seed: int = 3


def test_append_and_read_back(tmp_path):
    path = tmp_path / "run.h5"
    with results.ResultsFile(path, "demo", Params()) as f:
        for k in range(5):
            f.append("series", step=k, stress=0.5 * k, gsd=np.full(3, k, dtype=float))
        f.write("sample", positions=np.eye(3), attrs={"note": "after deposition"})
    series = results.read_series(path, "series")
    assert list(series["step"]) == [0, 1, 2, 3, 4]
    assert series["stress"] == pytest.approx([0, 0.5, 1, 1.5, 2])
    assert series["gsd"].shape == (5, 3) and series["gsd"][4, 0] == 4
    assert results.read_parameters(path) == {"cohesion": 1e5, "seed": 3}
    with results.open_results(path, "demo") as h5:
        assert h5.attrs["grainbreak_version"]
        assert h5["sample"].attrs["note"] == "after deposition"
        assert h5["sample/positions"][()] == pytest.approx(np.eye(3))
    # Reopened to continue (a resumed run).
    with results.ResultsFile(path, "demo", mode="a") as f:
        f.append("series", step=5, stress=2.5, gsd=np.zeros(3))
    assert len(results.read_series(path, "series")["step"]) == 6


def test_bad_input_names_the_culprit(tmp_path):
    path = tmp_path / "run.h5"
    with results.ResultsFile(path, "demo", {}) as f:
        f.append("s", a=1.0)
        with pytest.raises(ValueError, match=r"columns \['b'\] differ"):
            f.append("s", b=1.0)
    with pytest.raises(ValueError, match="experiment 'demo', not 'oedometer'"):
        results.open_results(path, "oedometer")
    with pytest.raises(ValueError, match="no series 'x'"):
        results.read_series(path, "x")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5["x"] = 1
    with pytest.raises(ValueError, match="other.h5: not a grainbreak results file"):
        results.read_parameters(other)
    text = tmp_path / "text.h5"
    text.write_text("hello")
    with pytest.raises(ValueError, match="text.h5: not a readable grainbreak results file"):
        results.open_results(text)
    with pytest.raises(TypeError, match="cannot store object"):
        results.ResultsFile(tmp_path / "bad.h5", "demo", {"x": object()})


def test_an_output_folder_that_cannot_be_made_is_named(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="a_file/out: cannot create the output folder"):
        results.ResultsFile(blocker / "out" / "run.h5", "demo", {})


def test_a_killed_writer_leaves_every_flushed_row(tmp_path):
    """A process appending rows is killed with SIGKILL: the file opens and holds the rows it had
    reported as written (each append is flushed)."""
    path = tmp_path / "killed.h5"
    script = textwrap.dedent(f"""
        import sys
        from grainbreak.results import ResultsFile
        f = ResultsFile({str(path)!r}, "demo", {{}})
        k = 0
        while True:
            f.append("s", step=k, value=float(k) ** 2)
            print(k, flush=True)
            k += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    written = -1
    for line in proc.stdout:
        written = int(line)
        if written >= 200:
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    series = results.read_series(path, "s")
    n = len(series["step"])
    assert n >= written + 1
    assert np.array_equal(series["step"], np.arange(n))
    assert np.array_equal(series["value"], np.arange(n, dtype=float) ** 2)
