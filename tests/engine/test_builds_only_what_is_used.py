import ssph_core
from ssph_core.engine.algebra import GalerkinAlgebra
from ssph_core.engine.rhs import build_rhs
from ssph_core.engine.problem import Problem


def built(scene):
    p = Problem(scene)
    build_rhs(p, GalerkinAlgebra(p, p.basis()))
    return p


def test_advection_builds_gradient_and_speed_coupling_only(small):
    p = built(small("advection-gaussian"))
    assert "gradient" in p.built and "coupling:c" in p.built
    assert "laplacian" not in p.built and "triple_tensor" not in p.built
    assert not any(b.startswith("kl:") for b in p.built)


def test_random_field_scene_solves_kl_only_for_its_field(small):
    p = built(small("advection-random-field"))
    assert "kl:u0" in p.built and "triple_tensor" not in p.built and "laplacian" not in p.built


def test_unused_inputs_are_left_out(small):
    scene = small("advection-gaussian", **{"stochastic__inputs__unused": {"dist": "Uniform", "lower": 0.0,
                                                                        "upper": 1.0}})
    p = Problem(scene)
    assert [g.name for g in p.germs] == ["c"] and p.unused_inputs == ["unused"]


def test_deterministic_speed_has_no_coupling(small):
    p = built(small("advection-gaussian", parameters__c=0.5))
    assert p.germs == [] and "coupling:c" not in p.built
    sol = ssph_core.solve(p.scene)
    assert sol.std.max() < 1e-14


def test_solution_metadata_lists_what_was_built(small):
    sol = ssph_core.solve(small("advection-gaussian"))
    built = sol.meta["problem"]["built"]
    assert "gradient" in built and "coupling:c" in built and not any(b.startswith("laplacian") for b in built)
