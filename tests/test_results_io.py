"""The results' files: the CSV written in C is byte for byte the CSV Python writes, every format
reads back to the same doubles (fmpy's read_csv, pandas, pyarrow, scipy.io.loadmat), and
``mwip-fmi run --format`` writes the file it names."""
from __future__ import annotations

import json

import numpy as np
import pytest

from mwip_fmi.cli import main
from mwip_fmi.cosim import exits, results
from mwip_fmi.cosim.results import as_matrix, write_results

from helpers import ensure_built


def _table(n: int = 20_000, seed: int = 0) -> np.ndarray:
    """Doubles of every magnitude and sign, every bit pattern, ties, the special values, a Boolean
    column, and a header a spreadsheet would take for a formula."""
    rng = np.random.default_rng(seed)
    cols = ["time", "plant.th_b", "controller.tau", "=plant.x", "bits"]
    data = np.empty(n, dtype=[(c, np.float64) for c in cols] + [("flag", np.bool_)])
    data["time"] = np.arange(n) * 1e-3
    data["plant.th_b"] = rng.standard_normal(n) * 10.0 ** rng.integers(-60, 40, n)
    data["controller.tau"] = np.concatenate([np.arange(n // 2) * 0.5 + 0.25, -np.ldexp(1.0, np.arange(n - n // 2) % 200 - 150)])
    data["=plant.x"] = 10.0 ** rng.integers(-330, 309, n).astype(np.float64)
    data["bits"] = rng.integers(0, 2**64 - 1, n, dtype=np.uint64).view(np.float64)
    data["flag"] = rng.integers(0, 2, n).astype(bool)
    data["plant.th_b"][:9] = [np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, 1e17, 9.999999999999999e16]
    return data


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b)) and np.array_equal(a[~nan].view(np.uint64), b[~nan].view(np.uint64)))


@pytest.mark.skipif(results._load_csv_lib() is None, reason="mwip_fmi.cosim._csvout was not compiled at install "
                    "(no C compiler then)")
def test_the_c_writer_writes_the_bytes_of_the_python_writer(tmp_path, monkeypatch):
    data = _table()
    fast = results.write_csv(data, tmp_path / "c.csv").read_bytes()
    monkeypatch.setenv("MWIP_FMI_CSV", "python")
    assert results._csv_lib() is None
    slow = results.write_csv(data, tmp_path / "p.csv").read_bytes()
    assert fast == slow
    assert fast.count(b"\r\n") == len(data) + 1  # the csv module's line ends, in both


def test_a_table_that_is_not_all_doubles_is_written_as_doubles():
    data = _table(10)
    assert as_matrix(data).dtype == np.float64 and as_matrix(data).shape == (10, 6)
    plain = np.zeros(3, dtype=[("a", np.float64), ("b", np.float64)])
    assert np.shares_memory(as_matrix(plain), plain)  # no copy when the columns already are a matrix


@pytest.mark.parametrize("reader", ["fmpy", "pandas"])
def test_csv_reads_back_bit_for_bit(tmp_path, reader):
    data = _table()
    path = results.write_csv(data, tmp_path / "r.csv")
    if reader == "fmpy":
        from fmpy.util import read_csv

        back = read_csv(str(path))
        names = back.dtype.names
    else:
        pd = pytest.importorskip("pandas")
        back = pd.read_csv(path)
        names = tuple(back.columns)
    assert names == ("time", "plant.th_b", "controller.tau", "'=plant.x", "bits", "flag")
    for ours, theirs in zip(data.dtype.names[:5], names[:5]):
        assert _same_bits(data[ours], np.asarray(back[theirs], dtype=np.float64)), ours
    assert np.array_equal(np.asarray(back["flag"], dtype=np.float64), data["flag"].astype(np.float64))


def test_parquet_and_mat_read_back_bit_for_bit(tmp_path):
    data = _table()
    pq = pytest.importorskip("pyarrow.parquet")
    from scipy.io import loadmat

    table = pq.read_table(write_results(data, tmp_path / "r.parquet", "parquet"))
    assert table.column_names == list(data.dtype.names)
    mat = loadmat(str(write_results(data, tmp_path / "r.mat", "mat")))
    assert [str(n[0]) for n in mat["names"][0]] == list(data.dtype.names)
    assert mat["data"].shape == (len(data), len(data.dtype.names))
    for i, name in enumerate(data.dtype.names):
        assert _same_bits(data[name], table.column(name).to_numpy()), name
        assert _same_bits(data[name], mat["data"][:, i]), name
    with pytest.raises(ValueError, match="not one of csv, parquet, mat"):
        write_results(data, tmp_path / "r.h5", "hdf5")


@pytest.mark.parametrize("fmt", results.FORMATS)
def test_run_writes_the_format_it_is_given(tmp_path, fmt):
    ensure_built()
    from mwip_fmi.fmu.build import DEFAULT_OUT
    from mwip_fmi.fmu.standalone import ssp_path

    argv = ["run", str(ssp_path("plant_lqr", DEFAULT_OUT)), "--stop", "0.5", "--no-progress", "--out", str(tmp_path)]
    assert main([*argv, "--format", fmt]) == exits.OK
    summary = json.loads((tmp_path / "plant_lqr_standalone.json").read_text())
    assert summary["format"] == fmt and summary["points"] == 501
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".json")] == [f"plant_lqr_standalone.{fmt}"]


def test_parquet_without_pyarrow_is_refused_before_the_run(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(results, "format_problem",
                        lambda fmt: 'Parquet results need pyarrow: pip install "mwip-fmi[parquet]" (or --format csv)'
                        if fmt == "parquet" else None)
    import mwip_fmi.cosim as cosim

    monkeypatch.setattr(cosim, "run", lambda *a, **k: pytest.fail("the run started"))
    assert main(["run", "x.ssp", "--format", "parquet", "--out", str(tmp_path)]) == exits.BAD_INPUT
    assert "need pyarrow" in capsys.readouterr().err
