"""Whole solves with the first-form product and field-coupling kernels against the present ones, in one process.

    python docs/validation/kernel_pair.py [SCENE ...] [--repeat 2] [--set KEY=VALUE ...]

The first form (blocks of 64 particles, one load-add-store of an output row per tensor non-zero) is
the module ``ssph_core/stochastic/products.py`` at commit 1b988d4, read with ``git show`` and loaded
beside the package (so it needs this checkout's git history).  Each repeat solves the scene with the
first form, then with :mod:`ssph_core.stochastic.lanes`; the best solve time of each is printed.
Used in docs/results.md ("Galerkin product kernel").
"""
import argparse
import atexit
import importlib.util
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import ssph_core
import ssph_core.stochastic.products as products

FIRST_FORM_COMMIT = "1b988d4"


def first_form():
    """The products module of :data:`FIRST_FORM_COMMIT`, as ``ssph_core.stochastic._first_form``."""
    root = Path(__file__).resolve().parents[2]
    source = subprocess.run(["git", "-C", str(root), "show", f"{FIRST_FORM_COMMIT}:ssph_core/stochastic/products.py"],
                            capture_output=True, text=True, check=True).stdout
    folder = tempfile.mkdtemp()
    atexit.register(shutil.rmtree, folder, ignore_errors=True)    # (with numba's cache of it)
    path = Path(folder) / "_first_form.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("ssph_core.stochastic._first_form", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def kernels(old):
    """(galerkin_product, FieldCoupling.__call__) of the first form, with the present signatures."""
    def galerkin_product(xs, ys, scales, tensor, outs, parallel):
        kernel = old._galerkin_product_parallel if parallel else old._galerkin_product
        return kernel(xs, ys, scales, tensor.i, tensor.j, tensor.k, tensor.v, outs)

    def coupling(self, x, out=None):              # the first form takes the non-zeros in any order
        x = np.ascontiguousarray(x, np.float64)
        out = np.empty_like(x) if out is None else out
        return old._field_coupling(x, self.mean, self.modes, self.ci, self.cj, self.cv, self.cm, out)
    return galerkin_product, coupling


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", default=["burgers2d-fourier-ic", "burgers2d-random-viscosity"])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="a scene override KEY=VALUE (TOML value)")
    args = ap.parse_args()
    import tomllib
    overrides = {k: tomllib.loads(f"v = {v}")["v"] for k, v in (s.split("=", 1) for s in args.set)}
    present = (products.galerkin_product, products.FieldCoupling.__call__)
    forms = {"first form": kernels(first_form()), "lanes": present}
    try:
        for name in args.scenes:
            best = {}
            for _ in range(args.repeat):
                for label, (product, coupling) in forms.items():
                    products.galerkin_product, products.FieldCoupling.__call__ = product, coupling
                    sol = ssph_core.solve(ssph_core.load_scene(name, overrides))
                    best[label] = min(best.get(label, np.inf), sol.timings["solve_s"])
            print(f"{name} ({sol.mean.shape[1]} particles): first-form kernels solve {best['first form']:.1f} s, lanes kernels "
                  f"{best['lanes']:.1f} s (best of {args.repeat} each, alternated): "
                  f"{best['first form'] / best['lanes']:.2f}x", flush=True)
    finally:
        products.galerkin_product, products.FieldCoupling.__call__ = present


if __name__ == "__main__":
    main()
