"""PNG plots (ssph plot, ssph run --plot) and the ParaView / VTK export (ssph export)."""
import json
import subprocess
import sys

import numpy as np
import pytest

import ssph_core
from ssph_core.cli.commands import main
from ssph_core.output.solution import Solution
from ssph_core.output.vtk import export_vtk

PNG = b"\x89PNG\r\n\x1a\n"
TINY = {"particles.n": [64], "time.t_end": 0.05, "stochastic.order": 2}


def assert_png(path, min_kb=10):
    data = path.read_bytes()
    assert data[:8] == PNG, path
    assert len(data) > min_kb * 1024, (path, len(data))


@pytest.fixture(scope="module")
def run1d():
    scene = ssph_core.load_scene("advection-gaussian", overrides=TINY)
    return ssph_core.solve(scene, progress=False), ssph_core.exact(scene)


def lattice2d(nx=16, ny=16, shuffle=False, t=(0.0, 0.25, 0.5)):
    """A synthetic 2-D solution on a cell-centred nx × ny lattice of [0, 1] × [0, 2].

    Field ``u`` varies along x and y; field ``v = x + 10 y`` tells the axes apart.
    """
    ax = (np.arange(nx) + 0.5) / nx
    ay = 2 * (np.arange(ny) + 0.5) / ny
    X, Y = np.meshgrid(ax, ay, indexing="ij")
    x = np.stack([X.ravel(), Y.ravel()], axis=1)
    if shuffle:
        x = x[np.random.default_rng(0).permutation(len(x))]
    t = np.asarray(t, float)
    u = np.sin(2 * np.pi * x[:, 0]) * np.cos(np.pi * x[:, 1])
    v = x[:, 0] + 10 * x[:, 1]
    mean = np.stack([np.stack([u * (1 + s), v + s], axis=1) for s in t])
    std = np.stack([np.stack([s * np.abs(u), s * (1 + x[:, 0])], axis=1) for s in t])
    return Solution(x=x, t=t, mean=mean, std=std, fields=("u", "v"),
                    meta={"method": "synthetic", "scene": {"name": "synthetic-2d", "particles": {"n": [nx, ny]}}})


def read_vtk(path):
    """Parse an ASCII legacy VTK file written by export_vtk: header dict and point-data arrays."""
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# vtk DataFile") and lines[2] == "ASCII"
    head, arrays, i = {"dataset": lines[3].split()[1]}, {}, 4
    while i < len(lines):
        words = lines[i].split()
        if words[0] in ("DIMENSIONS", "ORIGIN", "SPACING"):
            head[words[0]] = np.array(words[1:], float)
            i += 1
        elif words[0] == "POINTS":
            n = int(words[1])
            head["POINTS"] = np.loadtxt(lines[i + 1:i + 1 + n]).reshape(n, 3)
            i += 1 + n
        elif words[0] in ("CELLS", "CELL_TYPES"):
            n = int(words[1])
            head[words[0]] = np.loadtxt(lines[i + 1:i + 1 + n], dtype=int).reshape(n, -1)
            i += 1 + n
        elif words[0] == "POINT_DATA":
            head["n"] = int(words[1])
            i += 1
        elif words[0] == "SCALARS":
            assert lines[i + 1] == "LOOKUP_TABLE default"
            n = head["n"]
            arrays[words[1]] = np.array(lines[i + 2:i + 2 + n], float)
            i += 2 + n
        else:
            raise AssertionError(f"unexpected line {lines[i]!r}")
    return head, arrays


def test_1d_profiles_with_reference(run1d, tmp_path):
    from ssph_core.output.plotting import plot_solution
    sol, ref = run1d
    paths = plot_solution(sol, tmp_path, reference=ref)
    assert paths == [tmp_path / "u_profiles.png"]
    assert_png(paths[0])
    assert not list(tmp_path.glob(".*tmp"))


def test_2d_contours_default_and_requested_times(tmp_path):
    from ssph_core.output.plotting import plot_solution
    sol = lattice2d()
    paths = plot_solution(sol, tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"{f}_t{t:.3f}.png" for f in ("u", "v") for t in (0, .25, .5))
    for p in paths:
        assert_png(p)
    # requested times go to the nearest snapshot; a reference adds a second row
    paths = plot_solution(sol, tmp_path / "ref", times=[0.3, 0.26], fields=["u"], reference=lattice2d(8, 8))
    assert [p.name for p in paths] == ["u_t0.250.png"]
    assert_png(paths[0])


def test_2d_shuffled_and_scattered_points(tmp_path):
    from ssph_core.output.plotting import plot_solution
    shuffled = plot_solution(lattice2d(shuffle=True), tmp_path / "a", times=[0.5], fields=["u"])
    assert_png(shuffled[0])
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, size=(300, 2))
    u = np.sin(2 * np.pi * x[:, 0]) * x[:, 1]
    sol = Solution(x=x, t=np.array([0.0, 1.0]), mean=np.stack([u, 2 * u])[..., None],
                   std=np.stack([0 * u, np.abs(u)])[..., None])
    paths = plot_solution(sol, tmp_path / "b")
    assert [p.name for p in paths] == ["u_t0.000.png", "u_t1.000.png"]
    for p in paths:
        assert_png(p)


def test_plot_errors(tmp_path, monkeypatch):
    from ssph_core.output.plotting import plot_solution
    sol = lattice2d()
    with pytest.raises(ssph_core.SSPHError, match="no field 'w'.*u, v"):
        plot_solution(sol, tmp_path, fields=["w"])
    with pytest.raises(ssph_core.SSPHError, match="outside the stored snapshots"):
        plot_solution(sol, tmp_path, times=[3.0])
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    monkeypatch.setitem(sys.modules, "matplotlib.backends.backend_agg", None)
    with pytest.raises(ssph_core.SSPHError, match=r'pip install "ssph\[plot\]"'):
        plot_solution(sol, tmp_path)


@pytest.mark.parametrize("shuffle", [False, True])
def test_vtk_structured_points_round_trip(tmp_path, shuffle):
    nx, ny = 16, 12                                # not square: a swapped axis would show
    sol = lattice2d(nx, ny, shuffle=shuffle)
    paths = export_vtk(sol, tmp_path)
    assert [p.name for p in paths] == ["solution_0000.vtk", "solution_0001.vtk", "solution_0002.vtk",
                                       "solution.vtk.series"]
    series = json.loads((tmp_path / "solution.vtk.series").read_text())
    assert series["file-series-version"] == "1.0"
    assert series["files"] == [{"name": f"solution_{k:04d}.vtk", "time": t} for k, t in enumerate(sol.t)]
    head, arrays = read_vtk(tmp_path / "solution_0002.vtk")
    assert head["dataset"] == "STRUCTURED_POINTS"
    assert list(head["DIMENSIONS"]) == [nx, ny, 1]
    assert head["ORIGIN"][:2] == pytest.approx([0.5 / nx, 1.0 / ny])
    assert head["SPACING"][:2] == pytest.approx([1.0 / nx, 2.0 / ny])
    assert set(arrays) == {"u_mean", "u_std", "v_mean", "v_std"}
    # VTK order: x fastest.  Rebuild each point's coordinates and look the value up at that position.
    p = np.arange(nx * ny)
    px = head["ORIGIN"][0] + (p % nx) * head["SPACING"][0]
    py = head["ORIGIN"][1] + (p // nx) * head["SPACING"][1]
    assert np.allclose(arrays["v_mean"], px + 10 * py + 0.5)
    key = {(round(a, 9), round(b, 9)): i for i, (a, b) in enumerate(sol.x)}
    at = np.array([key[(round(a, 9), round(b, 9))] for a, b in zip(px, py)])
    for f, name in enumerate(sol.fields):
        assert np.allclose(arrays[f"{name}_mean"], sol.mean[2, at, f], rtol=0, atol=1e-14)
        assert np.allclose(arrays[f"{name}_std"], sol.std[2, at, f], rtol=0, atol=1e-14)


def test_vtk_scattered_points_are_vertex_cells(tmp_path):
    rng = np.random.default_rng(2)
    x = rng.uniform(0, 1, size=(50, 2))
    sol = Solution(x=x, t=np.array([0.0]), mean=x[None, :, :1].copy(), std=np.zeros((1, 50, 1)))
    export_vtk(sol, tmp_path)
    head, arrays = read_vtk(tmp_path / "solution_0000.vtk")
    assert head["dataset"] == "UNSTRUCTURED_GRID"
    assert np.allclose(head["POINTS"][:, :2], x) and np.all(head["POINTS"][:, 2] == 0)
    assert np.array_equal(head["CELLS"], np.stack([np.ones(50, int), np.arange(50)], axis=1))
    assert np.array_equal(head["CELL_TYPES"].ravel(), np.ones(50, int))
    assert np.allclose(arrays["u_mean"], x[:, 0])


def test_vtk_1d_lattice(run1d, tmp_path):
    sol, _ = run1d
    export_vtk(sol, tmp_path)
    head, arrays = read_vtk(tmp_path / "solution_0010.vtk")
    assert head["dataset"] == "STRUCTURED_POINTS" and list(head["DIMENSIONS"]) == [64, 1, 1]
    order = np.argsort(sol.x[:, 0])
    assert np.allclose(arrays["u_mean"], sol.mean[10, order, 0], rtol=0, atol=1e-14)


def test_cli_plot_and_export(run1d, tmp_path, capsys):
    sol, ref = run1d
    sol.save(tmp_path / "run")
    ref.save(tmp_path / "exact")
    assert main(["plot", str(tmp_path / "run"), "--times", "0.02", "0.05", "--reference", str(tmp_path / "exact")]) == 0
    assert_png(tmp_path / "run" / "plots" / "u_profiles.png")
    assert "wrote" in capsys.readouterr().out
    assert main(["export", str(tmp_path / "run"), "--format", "vtk"]) == 0
    assert len(list((tmp_path / "run" / "vtk").glob("solution_*.vtk"))) == len(sol.t)
    assert (tmp_path / "run" / "vtk" / "solution.vtk.series").exists()
    lattice2d().save(tmp_path / "two")
    assert main(["plot", str(tmp_path / "two"), "--field", "v", "--times", "0.5", "--out", str(tmp_path / "p")]) == 0
    assert [p.name for p in (tmp_path / "p").iterdir()] == ["v_t0.500.png"]
    assert main(["export", str(tmp_path / "two"), "--out", str(tmp_path / "vtk2")]) == 0
    head, _ = read_vtk(tmp_path / "vtk2" / "solution_0000.vtk")
    assert list(head["DIMENSIONS"]) == [16, 16, 1]


def test_cli_missing_run_dir_and_bad_field(tmp_path, capsys):
    for argv in (["plot", str(tmp_path / "nope")], ["export", str(tmp_path / "nope")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("ssph: error:") and "no solution.npz" in err and "Traceback" not in err
    lattice2d().save(tmp_path / "two")
    assert main(["plot", str(tmp_path / "two"), "--field", "w"]) == 2
    assert "no field 'w'" in capsys.readouterr().err
    proc = subprocess.run([sys.executable, "-m", "ssph_core.cli.commands", "plot", str(tmp_path / "nope")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "no solution.npz" in proc.stderr


def test_run_plot_flag(tmp_path, capsys):
    sets = [arg for k, v in TINY.items() for arg in ("--set", f"{k}={v}")]
    assert main(["run", "advection-gaussian", "--quiet", "--plot", *sets]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["run", "advection-gaussian", "--quiet", "--plot", "--out", str(tmp_path / "o"), *sets]) == 0
    assert_png(tmp_path / "o" / "plots" / "u_profiles.png")
    assert (tmp_path / "o" / "solution.npz").exists()
