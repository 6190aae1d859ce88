"""Issue 15: the plugin author's contract refuses every mistake, before time stepping, with a PluginError
that names the plugin, the operator, the term and the allowed names; a plugin that registers nothing (a
forgotten @hookimpl) is named in a warning, or a PluginError with SSPH_STRICT_PLUGINS=1; ``ssph list``
prints the equation generated from the terms."""
import re
import types
import warnings

import pytest

import ssph_core
from ssph_core import Field, Operator, Param, dx, dy, hookimpl, laplacian
from ssph_core.contract import registry as plugins
from ssph_core.errors import PluginError

SCENE = ('name = "adr"\noperator = "adr"\n[domain]\nlower = [0.0]\nupper = [1.0]\nperiodic = [true]\n'
         '[particles]\nn = [16]\n[time]\ndt = 0.01\nt_end = 0.1\nsnapshots = 3\n[stochastic]\norder = 2\n'
         '[stochastic.inputs.a]\ndist = "Uniform"\nlower = 0.5\nupper = 1.5\n[initial]\nu = "sin(2*pi*x)"\n')


class ADR(Operator):
    """Advection, diffusion, reaction: u_t = a u_x + nu Δu - k u."""
    name = "adr"
    fields = ("u",)
    parameters = {"a": None, "nu": 0.01, "k": 1.0}
    dims = (1,)

    def rhs(self):
        u = Field("u")
        return {"u": Param("a") * dx(u) + Param("nu") * laplacian(u) - Param("k") * u}


def adr(rhs, **attrs):
    """An ADR operator whose rhs() returns ``rhs()``."""
    return type("Broken", (ADR,), {"rhs": lambda self: rhs(), **attrs})


def module(name="my_pkg", **hooks):
    mod = types.ModuleType(name)
    for hook, fn in hooks.items():
        setattr(mod, hook, hookimpl(fn))
    return mod


def solve_adr(tmp_path):
    path = tmp_path / "adr.toml"
    path.write_text(SCENE)
    return ssph_core.solve(ssph_core.load_scene(str(path)))


def refusal(op, tmp_path, monkeypatch=None) -> str:
    """The PluginError that solving the ADR scene with ``op`` registered by plugin 'my_pkg' raises."""
    if monkeypatch is not None:         # the integrator must never be reached
        import ssph_core.engine.run as run
        monkeypatch.setattr(run, "march", lambda *a, **k: pytest.fail("time stepping was reached"))
    with plugins.activate(module(ssph_operators=lambda: [op])):
        with pytest.raises(PluginError) as info:
            solve_adr(tmp_path)
    return str(info.value)


def test_the_correct_operator_runs(tmp_path):
    with plugins.activate(module(ssph_operators=lambda: [ADR])):
        sol = solve_adr(tmp_path)
    assert sol.mean.shape[0] == 3
    assert ADR.equation() == "u_t = a * dx(u) + nu * laplacian(u) - k * u"


def test_an_rhs_key_that_is_not_a_declared_field(tmp_path, monkeypatch):
    u = Field("u")
    message = refusal(adr(lambda: {"u": Param("a") * dx(u), "w": u}), tmp_path, monkeypatch)
    assert message == ("plugin 'my_pkg' operator 'adr': rhs() has a key 'w' that is not a declared field; "
                       "fields = ('u',)")


def test_an_undeclared_parameter(tmp_path, monkeypatch):
    u = Field("u")
    message = refusal(adr(lambda: {"u": Param("a") * dx(u) + Param("kk") * u}), tmp_path, monkeypatch)
    assert message == ("plugin 'my_pkg' operator 'adr': term 'kk * u' of field 'u' uses parameter 'kk', which is "
                       "not declared (did you mean 'k'?); parameters = {'a', 'nu', 'k'}: add it to "
                       "Operator.parameters")
    with pytest.raises(PluginError, match=r"^operator 'adr': term '-kk \* u' of field 'u' uses parameter 'kk'"):
        adr(lambda: {"u": -Param("kk") * u}).validate()          # without a registry: no plugin to name


def test_an_undeclared_field_in_a_term(tmp_path):
    message = refusal(adr(lambda: {"u": Param("a") * dx(Field("w"))}), tmp_path)
    assert message == ("plugin 'my_pkg' operator 'adr': term 'a * dx(w)' of field 'u' uses field 'w', which is "
                       "not declared; fields = ('u',): add it to Operator.fields")


def test_a_derivative_beyond_the_operators_dims(tmp_path):
    message = refusal(adr(lambda: {"u": Param("a") * dy(Field("u"))}), tmp_path)
    assert message == ("plugin 'my_pkg' operator 'adr': term 'a * dy(u)' of field 'u' differentiates along y "
                       "(axis 1), but dims = (1,): an operator defined in at most 1-D has no y axis")
    with pytest.raises(TypeError, match="axis must be 0"):
        dx(Field("u"), 3)


@pytest.mark.parametrize("rhs, pattern", [
    (lambda: Param("a") * dx(Field("u")), r"rhs\(\) must return a dict \{field: expression\}, got a Sum; "
                                          r"did you mean \{'u': \.\.\.\}\?"),
    (lambda: [Field("u")], r"rhs\(\) must return a dict \{field: expression\}, got a list$"),
    (lambda: {"u": "a * dx(u)"}, r"rhs\(\)\['u'\] is a str \('a \* dx\(u\)'\), not a term expression; write it "
                                 r"with Field, Param, dx, dy, dz, laplacian and numbers"),
    (lambda: {"u": None}, r"rhs\(\)\['u'\] is a NoneType \(None\), not a term expression"),
    (lambda: {Field("u"): Field("u")}, r"rhs\(\) has a key Field\('u'\) \(a Field\) that is not a field name "
                                       r"\(a str\); fields = \('u',\); write its name, \{'u': \.\.\.\}"),
    (lambda: {0: Field("u")}, r"rhs\(\) has a key 0 \(an int\) that is not a field name"),
    (lambda: {"u": Field(3)},
     r"rhs\(\) raised TypeError: Field\(3\): the name must be a non-empty str, not an int"),
    (lambda: {"u": Field("u") * "x"}, r"rhs\(\) raised TypeError: cannot use 'x' \(a str\) in a term"),
    (lambda: {"u": dx(Param("a"))}, r"rhs\(\) raised TypeError: can only differentiate a field"),
    (lambda: {"u": float("nan") * Field("u")},
     r"rhs\(\)\['u'\] has a term with the constant nan, which is not a finite real number"),
])
def test_what_rhs_returns_is_checked(rhs, pattern):
    with pytest.raises(PluginError, match=r"^plugin 'my_pkg' operator 'adr': " + pattern):
        adr(rhs).validate("my_pkg")


def test_a_plain_number_and_a_missing_field_are_fine():
    two = type("Two", (ADR,), {"fields": ("u", "v"), "rhs": lambda self: {"u": 2, "v": 0.0}})
    assert {f: [str(t) for t in ts] for f, ts in two.validate().items()} == {"u": ["2"], "v": []}
    assert two.equation() == "u_t = 2; v_t = 0"


@pytest.mark.parametrize("attrs, pattern", [
    ({"fields": "u"}, r"fields = 'u' is a str; write a tuple, fields = \('u',\)"),
    ({"fields": ("u", 1)}, r"fields = \('u', 1\): the field name 1 is not a str"),
    ({"fields": ("u", "u")}, r"fields = \('u', 'u'\) names a field twice"),
    ({"parameters": ("a", "nu", "k")}, r"parameters = .* must be a dict"),
    ({"dims": 1}, r"dims = 1 must be a non-empty tuple of 1, 2 and 3 .*; write dims = \(1,\)"),
    ({"positive": ("kappa",)}, r"positive names 'kappa', which is not declared"),
])
def test_the_declaration_is_checked(attrs, pattern):
    with pytest.raises(PluginError, match=r"^plugin 'my_pkg' operator 'adr': " + pattern):
        type("Broken", (ADR,), attrs).validate("my_pkg")


def test_an_operator_without_rhs_or_an_instance_is_refused():
    class NoRhs(Operator):
        name = "norhs"
    with pytest.raises(PluginError, match=r"^operator 'norhs': NoRhs\(\) failed .*; define rhs\(\)"):
        NoRhs.validate()
    with pytest.raises(PluginError, match=r"ssph_operators returned .*ADR.*not an Operator subclass; return the "
                                          r"class ADR, not an instance"):
        with plugins.activate(module(ssph_operators=lambda: [ADR()])):
            pass


def test_the_refusal_comes_at_scene_load_and_from_problem(tmp_path):
    bad = adr(lambda: {"u": Param("kk") * Field("u")})
    path = tmp_path / "adr.toml"
    path.write_text(SCENE)
    with plugins.activate(module(ssph_operators=lambda: [bad])) as reg:
        with pytest.raises(PluginError, match="^plugin 'my_pkg' operator 'adr'.*'kk'"):
            ssph_core.load_scene(str(path))
        assert reg.entries["operators"]["adr"].plugin == "my_pkg"
    with plugins.activate(module(ssph_operators=lambda: [ADR])) as reg:
        scene = ssph_core.load_scene(str(path))
        reg.entries["operators"]["adr"] = plugins.Entry("adr", bad, "inline plugin my_pkg", "my_pkg")
        from ssph_core.engine.problem import Problem
        with pytest.raises(PluginError, match="^plugin 'my_pkg' operator 'adr'.*'kk'"):
            Problem(scene)          # not the bare KeyError: 'kk' of the parameter binding


# --------------------------------------------------------------- plugins that register nothing
def test_a_module_without_hookimpl_is_named(monkeypatch, tmp_path):
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    mod = types.ModuleType("my_pkg")
    mod.ssph_operators = lambda: [ADR]                  # the decorator forgotten
    with pytest.warns(UserWarning, match=r"^ssph: plugin 'my_pkg' \(inline\): loaded but registered nothing: "
                                         r"ssph_operators is defined without the @hookimpl marker, so it is never "
                                         r"called; did you forget @hookimpl\?"):
        with plugins.activate(mod) as reg:
            assert "adr" not in reg.entries["operators"]
            with pytest.raises(ssph_core.SceneError, match=r"operator = 'adr': unknown operator; allowed: .*; "
                                                           r"note: plugin 'my_pkg' defines ssph_operators without "
                                                           r"@hookimpl \(did you forget it\?\)$"):
                solve_adr(tmp_path)
    with plugins.activate(module(ssph_operators=lambda: [ADR])):    # fixed: no note any more
        with pytest.raises(ssph_core.SceneError, match=r"unknown operator \(did you mean .adr.\?\); "
                                                       r"allowed: [^;]*$"):
            ssph_core.load_scene("advection-gaussian", {"operator": "adx"})
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="plugin 'my_pkg'.*did you forget @hookimpl"):
        with plugins.activate(mod):
            pass


def test_a_module_with_some_hooks_unmarked_is_named(monkeypatch):
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    mod = module(ssph_operators=lambda: [ADR])
    mod.ssph_scenes = lambda: {}
    mod.ssph_kernal = lambda: []
    with pytest.warns(UserWarning) as record:
        with plugins.activate(mod) as reg:
            assert "adr" in reg.entries["operators"]
    (message,) = [str(w.message) for w in record]
    assert message.startswith("ssph: plugin 'my_pkg' (inline): ssph_kernal, ssph_scenes are defined without the "
                              "@hookimpl marker, so they are never called; did you forget @hookimpl?")
    assert "ssph_kernal is not a hook either (did you mean ssph_kernels?)" in message


def test_a_module_with_nothing_at_all_and_hooks_that_return_nothing(monkeypatch):
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    with pytest.warns(UserWarning, match=r"plugin 'empty' \(inline\): loaded but registered nothing: it has no "
                                         r"@hookimpl function named after a hook \(ssph_bases, "):
        with plugins.activate(types.ModuleType("empty")):
            pass
    with pytest.warns(UserWarning, match=r"plugin 'my_pkg' \(inline plugin my_pkg\) registered nothing: its hooks "
                                         r"ssph_operators, ssph_scenes returned nothing"):
        with plugins.activate(module(ssph_operators=lambda: [], ssph_scenes=lambda: {})):
            pass
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="registered nothing"):
        with plugins.activate(module(ssph_scenes=lambda: {})):
            pass


def fake_entry_points(monkeypatch, *eps):
    import importlib.metadata as md
    monkeypatch.setattr(md, "entry_points", lambda group=None: [md.EntryPoint(n, v, "ssph") for n, v in eps])


def test_an_entry_point_without_hookimpl_is_named(monkeypatch, tmp_path):
    (tmp_path / "ssph_forgot_plugin.py").write_text(
        "from ssph_core import Field, Operator, Param, dx\n\n"
        "class Adv(Operator):\n    name = 'adv-forgot'\n    parameters = {'c': None}\n\n"
        "    def rhs(self):\n        return {'u': Param('c') * dx(Field('u'))}\n\n"
        "def ssph_operators():\n    return [Adv]\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    fake_entry_points(monkeypatch, ("forgot", "ssph_forgot_plugin"))
    monkeypatch.delenv("SSPH_STRICT_PLUGINS", raising=False)
    with pytest.warns(UserWarning, match=r"^ssph: plugin 'forgot' \(unknown distribution \(entry point forgot = "
                                         r"ssph_forgot_plugin\)\): loaded but registered nothing: ssph_operators "
                                         r"is defined without the @hookimpl marker.*did you forget @hookimpl\?"):
        reg = plugins.Registry(plugins.make_plugin_manager())
    assert "adv-forgot" not in reg.entries["operators"] and "advection" in reg.entries["operators"]
    monkeypatch.setenv("SSPH_STRICT_PLUGINS", "1")
    with pytest.raises(PluginError, match="plugin 'forgot'.*did you forget @hookimpl"):
        plugins.make_plugin_manager()


def test_builtins_and_the_example_plugin_warn_nothing(monkeypatch):
    fake_entry_points(monkeypatch, ("heat", "ssph_heat"))      # not whatever else this environment has installed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reg = plugins.Registry(plugins.make_plugin_manager())
        for name, entry in reg.entries["operators"].items():
            entry.obj.validate(entry.plugin)
    assert "heat" in reg.entries["operators"]


# ------------------------------------------------------------------------------ ssph list
def test_list_prints_the_generated_equation_then_the_description(capsys):
    from ssph_core.cli.commands import main
    described = type("Described", (ADR,), {"description": "hand-written words"})
    broken = type("Broken", (ADR,), {"name": "adr-broken", "rhs": lambda self: {"w": Field("u")}})
    with plugins.activate(module(ssph_operators=lambda: [described, broken])):
        assert main(["list"]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  ")}
    assert re.search(r"built-in ssph_plugins\.advection  — u_t = c \* dx\(u\)  \(u_t = c u_x \(Eq\. 31\)",
                     lines["advection"])
    assert lines["adr"].endswith("inline plugin my_pkg  — u_t = a * dx(u) + nu * laplacian(u) - k * u  "
                                 "(hand-written words)")
    assert "BROKEN: plugin 'my_pkg' operator 'adr-broken': rhs() has a key 'w'" in lines["adr-broken"]
    assert ("u_t = -u * dx(u) - v * dy(u) + nu * laplacian(u); v_t = -u * dx(v) - v * dy(v) + nu * laplacian(v)"
            in lines["burgers2d"])
