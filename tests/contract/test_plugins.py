import types

import numpy as np
import pytest

import ssph_core
from ssph_core.contract import registry as plugins
from ssph_core.errors import PluginError
from ssph_core import Field, hookimpl, Operator, Param


class Decay(Operator):
    """u_t = -k u: no derivative at all; exact u0 exp(-k t)."""
    name = "decay"
    fields = ("u",)
    parameters = {"k": None}
    description = "u_t = -k u"

    def rhs(self):
        return {"u": -Param("k") * Field("u")}

    def exact(self, x, t, values, initial):
        return {"u": initial["u"](x=x[:, :1]) * np.exp(-values["k"] * t)}


def third_party(**hooks):
    mod = types.ModuleType("ssph_third_party")
    for name, fn in hooks.items():
        setattr(mod, name, hookimpl(fn))
    return mod


def test_third_party_operator_registers_and_runs(tmp_path):
    mod = third_party(ssph_operators=lambda: [Decay])
    with plugins.activate(mod) as reg:
        assert reg.entries["operators"]["decay"].obj is Decay
        run_decay(tmp_path)
    with pytest.raises(ssph_core.SceneError, match="unknown operator"):
        run_decay(tmp_path)


def run_decay(tmp_path):
    scene = tmp_path / "decay.toml"
    scene.write_text('name = "decay"\noperator = "decay"\n[domain]\nlower = [0.0]\nupper = [1.0]\n'
                     'periodic = [true]\n[particles]\nn = [16]\n[time]\ndt = 0.01\nt_end = 1.0\n'
                     '[stochastic]\norder = 4\n[stochastic.inputs.k]\ndist = "Uniform"\nlower = 0.5\nupper = 1.5\n'
                     '[initial]\nu = "1 + x"\n')
    s = ssph_core.load_scene(str(scene))
    sol = ssph_core.solve(s)
    ref = ssph_core.exact(s)
    e = ssph_core.errors(sol, ref)
    assert e["mean"] < 1e-4 and e["std"] < 1e-3     # Heun at dt = 0.01: O(dt²) in time
    p = ssph_core.engine.problem.Problem(s)
    assert p.germs[0].family == "Legendre"


def test_misspelt_hook_fails_loudly():
    mod = third_party(ssph_operater=lambda: [Decay])
    with pytest.raises(PluginError, match="ssph_operater"):
        plugins.make_plugin_manager([mod], load_entry_points=False)


def test_duplicate_operator_names_are_an_error_naming_both():
    class Fake(Decay):
        name = "advection"
    mod = third_party(ssph_operators=lambda: [Fake])
    with pytest.raises(PluginError, match="advection.*twice"):
        plugins.Registry(plugins.make_plugin_manager([mod], load_entry_points=False))


def test_a_third_party_basis_is_used_by_name():
    from ssph_core.stochastic.basis import Germ
    import chaospy
    calls = []

    def legendre_everything(name, dist, params):   # an isoprobabilistic map to a uniform germ
        calls.append(name)
        return Germ(name, chaospy.Uniform(-1, 1), lambda xi: np.asarray(dist.inv((xi + 1) / 2)).ravel(),
                    "Legendre (isoprobabilistic)")
    mod = third_party(ssph_bases=lambda: {"uniform-map": legendre_everything})
    with plugins.activate(mod):
        s = ssph_core.load_scene("advection-gaussian", {"stochastic.basis": "uniform-map", "particles.n": [64],
                                                       "stochastic.order": 6, "time.dt": 4e-3})
        sol = ssph_core.solve(s)
    assert calls == ["c"]
    e = ssph_core.errors(sol, ssph_core.exact(ssph_core.load_scene("advection-gaussian", {"particles.n": [64],
                                                                                       "time.dt": 4e-3})))
    assert e["mean"] < 5e-3


def test_list_shows_origins(capsys):
    from ssph_core.cli.commands import main
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "advection" in out and "built-in ssph_plugins.advection" in out and "advection-random-field" in out


def test_third_party_kernel_integrator_and_scene_hooks(tmp_path):
    from ssph_core.engine.integrate import heun
    from ssph_core.particles.kernels import Kernel, WENDLAND_C2
    calls = []

    def counting_heun(rhs, t, u, dt):
        calls.append(t)
        return heun(rhs, t, u, dt)
    wide = Kernel("my_kernel", WENDLAND_C2.support, WENDLAND_C2.shape, WENDLAND_C2.dshape, WENDLAND_C2.sigma)
    scene = tmp_path / "mine.toml"
    scene.write_text(open(ssph_core.contract.registry.registry().entries["scenes"]["advection-gaussian"].obj).read()
                     .replace('name = "advection-gaussian"', 'name = "mine"'))
    mod = third_party(ssph_kernels=lambda: [wide], ssph_integrators=lambda: {"counting": counting_heun},
                      ssph_scenes=lambda: {"mine": str(scene)})
    with plugins.activate(mod) as reg:
        assert reg.entries["scenes"]["mine"].origin.startswith("inline plugin")
        s = ssph_core.load_scene("mine", {"particles.kernel": "my_kernel", "time.integrator": "counting",
                                          "particles.n": [64], "time.dt": 0.05, "stochastic.order": 1})
        sol = ssph_core.solve(s)
    assert len(calls) == 10 and np.all(np.isfinite(sol.mean))


def test_a_third_party_extreme_case_is_run_by_ssph_extreme(capsys):
    from ssph_core.cli.commands import main
    case = ssph_core.ExtremeCase("my tiny case", "advection-gaussian",
                                 {"particles.n": [32], "stochastic.order": 1, "time.t_end": 0.01}, "mine")
    mod = third_party(ssph_extreme_cases=lambda: [case])
    with plugins.activate(mod) as reg:
        assert reg.entries["extreme_cases"]["my tiny case"].origin.startswith("inline plugin")
        builtin = [name for name, e in reg.entries["extreme_cases"].items() if e.origin.startswith("built-in")]
        assert len(builtin) >= 10
        from ssph_core.cli.extreme import run_case
        row = run_case(reg.entries["extreme_cases"]["my tiny case"].obj, bisect=False)
    assert row["outcome"].startswith("stable") and row["error_mean"] < 1e-2


def test_two_extreme_cases_of_one_name_are_an_error():
    case = ssph_core.ExtremeCase("high order q = 10", "advection-gaussian")
    with pytest.raises(PluginError, match="registered twice"):
        with plugins.activate(third_party(ssph_extreme_cases=lambda: [case])):
            pass


def fake_entry_points(monkeypatch, *eps):
    import importlib.metadata as md
    monkeypatch.setattr(md, "entry_points", lambda group=None: [md.EntryPoint(n, v, "ssph") for n, v in eps])


def test_a_plugin_that_fails_to_import_is_reported_and_skipped(monkeypatch):
    fake_entry_points(monkeypatch, ("broken", "ssph_no_such_module_xyz"), ("again", "ssph_plugins.advection"),
                      ("plain", "colorsys"))
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    with pytest.warns(UserWarning, match="skipping plugin 'broken'.*ssph_no_such_module_xyz"):
        pm = plugins.make_plugin_manager()
    assert pm.get_plugin("broken") is None and pm.get_plugin("plain") is not None   # the others still load
    assert "advection" in plugins.Registry(pm).entries["operators"]


def test_strict_plugins_make_an_import_failure_fatal(monkeypatch):
    fake_entry_points(monkeypatch, ("broken", "ssph_no_such_module_xyz"))
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="broken.*failed to import"):
        plugins.make_plugin_manager()


def test_disabled_plugins_are_not_loaded(monkeypatch):
    fake_entry_points(monkeypatch, ("broken", "ssph_no_such_module_xyz"))
    monkeypatch.setenv("SSPH_DISABLE_PLUGINS", "broken, other")
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    pm = plugins.make_plugin_manager()          # strict, yet no error: the broken plugin is blocked
    assert pm.is_blocked("broken")


def test_hook_with_wrong_arguments_names_the_plugin():
    def ssph_operators(extra):
        return []
    mod = third_party(ssph_operators=ssph_operators)
    with pytest.raises(PluginError, match="(?s)plugin 'ssph_third_party'.*extra"):
        plugins.make_plugin_manager([mod], load_entry_points=False)


def test_an_entry_point_with_a_misspelt_hook_is_skipped_with_a_message(monkeypatch, tmp_path):
    (tmp_path / "ssph_typo_plugin.py").write_text(
        "from ssph_core import hookimpl\n\n@hookimpl\ndef ssph_operater():\n    return []\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    fake_entry_points(monkeypatch, ("typo", "ssph_typo_plugin"))
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    with pytest.warns(UserWarning, match="skipping plugin 'typo'.*ssph_operater"):
        pm = plugins.make_plugin_manager()
    assert pm.get_plugin("typo") is None and "advection" in plugins.Registry(pm).entries["operators"]
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="typo.*ssph_operater"):
        plugins.make_plugin_manager()
