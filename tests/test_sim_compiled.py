"""The kernel compiled ahead of time (hopstudy.sim.compiled) and the pandas-free sweep of a grid file
(hopstudy.sim.gridfile): the same bits as numba's JIT kernel and the same bytes as the pandas path, a
`hopstudy sweep` process that imports neither pandas nor numba, and the fallbacks when the compiled
module is missing, broken or failed to build."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import sim_oracle

from hopstudy.sim import compiled, gridfile, kernel, layout
from hopstudy.sim.sweep import read_grid, run_sweep
from hopstudy.store.db import Warehouse
from tests.conftest import ROOT

HEADER = "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,kg_scale,bg_scale,v0_m_per_s,dt_s\n"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A compiled kernel built into a cache folder of this module's own (once: about 15 s)."""
    folder = tmp_path_factory.mktemp("kernel-cache")
    before = os.environ.get("HOPSTUDY_KERNEL_CACHE")
    os.environ["HOPSTUDY_KERNEL_CACHE"] = str(folder)
    try:
        path = compiled.build_module()
        assert path is not None and path.is_file(), list(folder.iterdir())
        compiled._loaded.clear()
        batch = compiled.jump_batch(build=False)
        assert batch is not None
        yield folder, batch
    finally:
        compiled._loaded.clear()
        if before is None:
            os.environ.pop("HOPSTUDY_KERNEL_CACHE", None)
        else:
            os.environ["HOPSTUDY_KERNEL_CACHE"] = before


def points() -> np.ndarray:
    """The paper's 24 conditions at dt = 1e-5 s, random ones, failing ones (singular leg, invalid)."""
    rows = [[foot, k, ad, 1.0, 1.0, -1.0, 1e-5, 0.9] for foot in (0.038, 0.051) for k in (835.36, 1091.36)
            for ad in (0.0, 185.67, 351.67, 517.67, 683.67, 849.67)]
    rng = np.random.default_rng(12)
    for _ in range(12):
        rows.append([rng.uniform(0.02, 0.06), rng.uniform(500, 1500), rng.uniform(0, 1000), rng.uniform(0.3, 2.5),
                     rng.uniform(0.3, 2.5), rng.uniform(-2, -0.3), rng.choice([1e-5, 2e-5]), 0.9])
    rows += [[0.038, 835.36, 0.0, 1.0, 1.0, -1.5, 1e-5, 0.9], [-1.0, 835.36, 0.0, 1.0, 1.0, -1.0, 1e-5, 0.9]]
    return np.ascontiguousarray(rows, dtype=np.float64)


def test_layout_hash_is_recorded_in_the_kernel():
    """numba's cache sees kernel.py only: an edit of layout.py must come with one of kernel.py."""
    digest = hashlib.sha256((ROOT / "hopstudy" / "sim" / "layout.py").read_bytes()).hexdigest()
    assert kernel.LAYOUT_SHA256 == digest


@pytest.mark.parametrize("published", [False, True])
def test_compiled_kernel_gives_the_jit_kernels_bits(built, published):
    _, batch = built
    params = points()
    got = batch(params, published)
    want = kernel.jump_batch_serial(params, published)
    assert set(got[:, 0]) == {layout.OK, layout.SINGULAR_LEG, layout.INVALID_POINT}
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_compiled_kernel_at_the_paper_time_step_equals_the_plain_python_loop(built):
    _, batch = built
    got = batch(np.array([[0.038, 1091.36, 517.67, 1.0, 1.0, -1.0, 1e-6, 0.9]]), False)[0]
    want = sim_oracle.simulate(0.038, 1091.36, 517.67, published=False)
    assert got[0] == layout.OK
    for name in ("joules", "heat_j", "mechanical_j", "ground_spring_j", "ground_dissipation_j", "apex_m",
                 "max_depth_m", "stance_s"):
        assert got[layout.OUT_FIELDS.index(name)] == pytest.approx(want[name], rel=1e-12), name


def test_module_name_follows_the_kernel_source(monkeypatch, tmp_path):
    name = compiled.module_name()
    copies = []
    for source in compiled.SOURCES:
        copy = tmp_path / source.name
        copy.write_bytes(source.read_bytes())
        copies.append(copy)
    monkeypatch.setattr(compiled, "SOURCES", tuple(copies))
    assert compiled.module_name() == name
    copies[0].write_text(copies[0].read_text() + "\n# edited\n")
    assert compiled.module_name() != name


def test_missing_broken_or_failed_module_falls_back_to_the_jit_kernel(monkeypatch, tmp_path, caplog):
    monkeypatch.setenv("HOPSTUDY_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_loaded", {})
    name = compiled.module_name()
    (tmp_path / f"{name}.failed").write_text("no C compiler\n")
    with caplog.at_level(logging.INFO, logger="hopstudy.sim.compiled"):
        assert compiled.jump_batch() is None
    assert "failed to build before" in caplog.text and not compiled.module_path(name).exists()

    monkeypatch.setattr(compiled, "_loaded", {})
    compiled.module_path(name).write_bytes(b"not an extension module")
    with caplog.at_level(logging.INFO, logger="hopstudy.sim.compiled"):
        assert compiled.jump_batch() is None
    assert "does not load" in caplog.text

    grid = pd.DataFrame({"foot_radius_m": [0.038], "extension_stiffness_n_per_m": [835.36],
                         "ad_coefficient_kg_per_s": [517.67], "dt_s": [1e-5]})
    out = run_sweep(grid, progress=False)
    want = kernel.jump_batch_serial(np.array([[0.038, 835.36, 517.67, 1.0, 1.0, -1.0, 1e-5, 0.9]]), False)
    assert out.loc[0, "joules"] == want[0, 1] and out.loc[0, "status"] == "ok"


def test_a_failed_build_leaves_its_reason_and_is_not_tried_again(monkeypatch, tmp_path, caplog):
    """The build subprocess refuses a name that is not the kernel's (its sources changed meanwhile)."""
    monkeypatch.setenv("HOPSTUDY_KERNEL_CACHE", str(tmp_path))
    name = "hopstudy_kernel_" + "0" * 20
    with caplog.at_level(logging.WARNING, logger="hopstudy.sim.compiled"):
        assert compiled.build_module(name) is None
    failed = tmp_path / f"{name}.failed"
    assert "kernel sources changed while building" in failed.read_text()
    assert "could not build the compiled kernel" in caplog.text
    assert sorted(p.name for p in tmp_path.iterdir()) == [failed.name]  # no lock, no temporary folder left
    failed.write_text("kept\n")
    assert compiled.build_module(name) is None and failed.read_text() == "kept\n"


def test_jit_can_be_chosen_and_a_fresh_lock_means_someone_else_builds(monkeypatch, tmp_path):
    monkeypatch.setenv("HOPSTUDY_KERNEL_CACHE", str(tmp_path))
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setenv("HOPSTUDY_KERNEL", "jit")
    assert compiled.jump_batch() is None
    monkeypatch.delenv("HOPSTUDY_KERNEL")
    name = compiled.module_name()
    (tmp_path / f"{name}.lock").touch()
    assert compiled.build_module(name) is None  # another process holds the lock: no second build
    assert (tmp_path / f"{name}.lock").exists() and not compiled.module_path(name).exists()


PLAIN = [
    HEADER + "0.038,835.36,0,1,1,-1,1e-05\n0.051,1091.36,517.67,2,0.5,-0.8,2e-5\n",
    ("label,ad_coefficient_kg_per_s,extension_stiffness_n_per_m,foot_radius_m,dt_s\n"
    "ce,,835.36,0.038,1e-5\nzero,0,835.360,.038,0.00001\nad,5.1767E2,+1091.36,0.051 ,1e-5\n"),
    ("condition_id,foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,joules,t_max_s,note\r\n"
    "c1,0.038,835.36,0,3,0.5,x \r\n,3.8e-2,835.36,100,,,\r\n"),
]
NOT_PLAIN = [
    "foot_radius_m, extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,0\n",  # leading blank
    'foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s,label\n0.038,835.36,0,"a,b"\n',  # quotes
    "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,0\n\n0.051,835.36,0\n",
    "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,1_0\n",  # refused by read_grid
    "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,\u0661\u0668\u0666\n",  # not ASCII
    "foot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,0,9\n",  # ragged
    "\ufefffoot_radius_m,extension_stiffness_n_per_m,ad_coefficient_kg_per_s\n0.038,835.36,0\n",  # BOM
    "foot_radius_m,foot_radius_m,extension_stiffness_n_per_m\n0.038,0.05,835.36\n",  # same name twice
]


@pytest.mark.parametrize("text", PLAIN)
def test_a_plain_grid_reads_as_pandas_reads_it(tmp_path, text):
    path = tmp_path / "grid.csv"
    path.write_bytes(text.encode())
    plain = gridfile.read_plain_grid(path)
    frame = read_grid(path)
    assert plain is not None and list(plain.columns) == list(frame.columns)
    for name in plain.columns:
        got, want = plain.column(name), frame[name].to_numpy()
        if got.dtype.kind == "f":
            np.testing.assert_array_equal(got.view(np.int64), want.astype(float).view(np.int64))
        else:
            assert got.tolist() == want.tolist()


@pytest.mark.parametrize("text", NOT_PLAIN)
def test_any_other_grid_goes_to_pandas(tmp_path, text):
    path = tmp_path / "grid.csv"
    path.write_bytes(text.encode())
    assert gridfile.read_plain_grid(path) is None


def test_results_csv_is_written_as_pandas_writes_it(tmp_path):
    rng = np.random.default_rng(3)
    floats = np.concatenate([[0.038, 1e-05, 1e-6, 1e16, 1e15, 123456789012345678.0, -0.0, 0.0, np.nan, 5e-324,
                              1.7976931348623157e308, 0.1 + 0.2, 1 / 3],
                             rng.normal(size=200) * 10.0 ** rng.integers(-20, 20, 200)])
    text = np.array(["ok", "", "a,b", 'say "hi"', "line\nbreak", " x "] * 36, dtype=object)[:len(floats)]
    columns = {"value": floats, "label": text, "n": np.arange(len(floats), dtype=np.int64)}
    ours = tmp_path / "ours.csv"
    gridfile.write_results_csv(ours, columns)
    theirs = tmp_path / "theirs.csv"
    pd.DataFrame({"value": floats, "label": list(text), "n": columns["n"]}).to_csv(theirs, index=False)
    assert ours.read_bytes() == theirs.read_bytes()
    assert ours.read_text().splitlines()[1:3] == ["0.038,ok,0", "1e-05,,1"]


def _sweep_process(args: list[str], cwd: Path, env: dict) -> tuple[subprocess.CompletedProcess, list[str]]:
    """`hopstudy ARGS` in a fresh process; also returns the heavy modules it had imported at exit."""
    code = ("import atexit, json, runpy, sys\n"
            "atexit.register(lambda: print('MODULES ' + json.dumps(sorted(m for m in ('pandas', 'numba', 'scipy', "
            "'pyarrow') if m in sys.modules)), file=sys.stderr))\n"
            f"sys.argv = ['hopstudy', *{args!r}]\n"
            "runpy.run_module('hopstudy', run_name='__main__')\n")
    run = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=300, check=False)
    line = [x for x in run.stderr.splitlines() if x.startswith("MODULES ")][-1]
    return run, json.loads(line[len("MODULES "):])


def test_a_sweep_process_needs_neither_pandas_nor_numba_and_gives_the_same_results(built, tmp_path):
    folder, _ = built
    grid = tmp_path / "grid.csv"
    grid.write_text(PLAIN[1])
    wh = tmp_path / "w.duckdb"
    Warehouse.open(wh).close()
    env = {**os.environ, "HOPSTUDY_KERNEL_CACHE": str(folder), "PYTHONPATH": str(ROOT)}
    run, heavy = _sweep_process(["sweep", str(grid), "--out", str(tmp_path / "aot.csv"), "--warehouse", str(wh)],
                                tmp_path, env)
    assert run.returncode == 0, run.stderr
    assert heavy == []
    run, heavy = _sweep_process(["sweep", str(grid), "--out", str(tmp_path / "jit.csv"), "--no-store"], tmp_path,
                                {**env, "HOPSTUDY_KERNEL": "jit"})
    assert run.returncode == 0, run.stderr
    assert "numba" in heavy and "pandas" not in heavy
    assert (tmp_path / "aot.csv").read_bytes() == (tmp_path / "jit.csv").read_bytes()
    frame = run_sweep(read_grid(grid), progress=False)
    frame.to_csv(tmp_path / "frame.csv", index=False)
    assert (tmp_path / "aot.csv").read_bytes() == (tmp_path / "frame.csv").read_bytes()
    with Warehouse.open(wh, read_only=True) as store:
        stored = store.con.execute("SELECT joules, status, controller FROM predictions ORDER BY point_index").fetchall()
    assert [s[1] for s in stored] == frame["status"].tolist() and [s[2] for s in stored] == ["CE", "CE", "AD"]
    assert [s[0] for s in stored] == frame["joules"].tolist()
