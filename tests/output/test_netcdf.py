"""Labelled arrays and files others read: xarray/netCDF round trips, and meshio reading the VTK export."""
import json

import numpy as np
import pytest

import ssph_core
from ssph_core import Solution
from ssph_core.cli import main

xr = pytest.importorskip("xarray")


@pytest.fixture(scope="module")
def run2d(tmp_path_factory):
    scene = ssph_core.load_scene("burgers2d-random-viscosity", {"particles.n": [8, 8], "stochastic.order": 1,
                                                               "time.t_end": 0.02, "time.snapshots": 3})
    sol = ssph_core.solve(scene)
    return sol, sol.save(tmp_path_factory.mktemp("runs") / "b2d")


def test_dataset_layout(run2d):
    sol, _ = run2d
    ds = sol.to_xarray()
    assert dict(ds.sizes) == {"time": 3, "particle": 64, "field": 2, "term": sol.coeffs.shape[-1], "germ": 5}
    assert ds["mean"].dims == ("time", "particle", "field") and ds["coeffs"].dims[-1] == "term"
    assert list(ds["field"].values) == ["u", "v"] and list(ds["germ"].values) == [f"nu[{k}]" for k in range(1, 6)]
    np.testing.assert_array_equal(ds["x"].values, sol.x[:, 0])
    np.testing.assert_array_equal(ds["y"].values, sol.x[:, 1])
    np.testing.assert_array_equal(ds["multi_index"].values, np.asarray(sol.meta["multi_indices"]))
    assert ds.attrs["method"] == "s-sph" and ds.attrs["scene"] == "burgers2d-random-viscosity"
    assert json.loads(ds.attrs["ssph_meta"])["order"] == 1
    # labelled selection works as an xarray user expects
    np.testing.assert_array_equal(ds["std"].sel(field="v").isel(time=-1).values, sol.std[-1, :, 1])


def test_netcdf_round_trip_through_xarray_open_dataset(run2d, tmp_path):
    sol, run_dir = run2d
    assert main(["export", str(run_dir), "--format", "netcdf", "--out", str(tmp_path)]) == 0
    with xr.open_dataset(tmp_path / "solution.nc") as ds:
        for name in ("mean", "std", "coeffs"):
            np.testing.assert_array_equal(ds[name].values, getattr(sol, name))
        np.testing.assert_array_equal(ds["time"].values, sol.t)
        assert set(ds.coords) >= {"time", "x", "y", "field", "particle", "germ", "multi_index"}
        back = Solution.from_xarray(ds.load())
    np.testing.assert_array_equal(back.x, sol.x)
    assert back.fields == sol.fields and back.meta["scene"] == json.loads(json.dumps(sol.meta["scene"]))
    inputs = {f"nu[{k}]": [0.3, -0.2] for k in range(1, 6)}
    np.testing.assert_array_equal(back.surrogate(inputs), sol.surrogate(inputs))


def test_monte_carlo_with_samples_round_trips(tmp_path, small):
    mc = ssph_core.monte_carlo(small("advection-gaussian", particles__n=[16]), samples=10, keep_samples=True)
    from ssph_core.output.netcdf import save_netcdf
    path = save_netcdf(mc, tmp_path)
    with xr.open_dataset(path) as ds:
        assert ds["samples"].dims == ("sample", "particle", "field")
        back = Solution.from_xarray(ds.load())
    for name in ("mean", "std", "mean_se", "std_se", "samples"):
        np.testing.assert_array_equal(getattr(back, name), getattr(mc, name))
    assert back.coeffs is None


def test_export_without_xarray_says_how_to_install(run2d, tmp_path, monkeypatch, capsys):
    import builtins
    real = builtins.__import__

    def no_xarray(name, *args, **kwargs):
        if name == "xarray":
            raise ImportError("no xarray")
        return real(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_xarray)
    assert main(["export", str(run2d[1]), "--format", "netcdf", "--out", str(tmp_path / "nc")]) == 2
    assert 'pip install "ssph[netcdf]"' in capsys.readouterr().err
    assert not (tmp_path / "nc").exists()


def test_meshio_reads_the_vtk_export(run2d, tmp_path):
    """An independent reader (meshio) gets the same points and values from the hand-written files."""
    meshio = pytest.importorskip("meshio")
    sol, run_dir = run2d
    assert main(["export", str(run_dir), "--out", str(tmp_path)]) == 0
    for k in range(len(sol.t)):
        mesh = meshio.read(tmp_path / f"solution_{k:04d}.vtk")
        # match each VTK point to its particle by position
        order = np.lexsort((mesh.points[:, 1], mesh.points[:, 0]))
        mine = np.lexsort((sol.x[:, 1], sol.x[:, 0]))
        np.testing.assert_allclose(mesh.points[order, :2], sol.x[mine], rtol=0, atol=1e-12)
        for f, name in enumerate(sol.fields):
            np.testing.assert_allclose(mesh.point_data[f"{name}_mean"].ravel()[order], sol.mean[k, mine, f],
                                       rtol=1e-15, atol=0)
            np.testing.assert_allclose(mesh.point_data[f"{name}_std"].ravel()[order], sol.std[k, mine, f],
                                       rtol=1e-15, atol=0)


def test_a_run_without_random_inputs_round_trips(tmp_path, small):
    scene = small("advection-random-ic", **{"initial.u": "sin(2*pi*x)", "parameters.c": 0.06, "time.t_end": 0.02})
    sol = ssph_core.solve(scene)
    from ssph_core.output.netcdf import save_netcdf
    with xr.open_dataset(save_netcdf(sol, tmp_path)) as ds:
        assert "germ" not in ds.dims
        np.testing.assert_array_equal(ds["coeffs"].values, sol.coeffs)
