"""pluggy hook specifications: the plugin contract of ssph.

Every hook returns a mapping (or list) of named things it adds; the plugin
manager merges them and refuses two plugins that register the same name.
Built-in PDEs, bases, kernels, integrators and scenes are registered through
these very hooks, exactly as a third-party package does through the ``ssph``
entry-point group.
"""
import pluggy

hookspec = pluggy.HookspecMarker("ssph")
hookimpl = pluggy.HookimplMarker("ssph")


@hookspec
def ssph_operators():
    """Return a list of :class:`ssph_core.contract.terms.Operator` subclasses (PDE plugins).

    Returns
    -------
    list of type
        Operator subclasses, registered under their ``name``.
    """


@hookspec
def ssph_bases():
    """Return ``{name: builder}``; ``builder(name, dist, params) -> Germ`` maps a
    chaospy distribution (and its scene parameters) to a standardised germ with
    its orthonormal family (see :func:`ssph_core.stochastic.basis.askey_germ` and
    :func:`~ssph_core.stochastic.basis.uniform_germ`).  It makes the germs of the
    scene's inputs and of each KL variable of a random field (a standard normal:
    :func:`~ssph_core.stochastic.basis.kl_germ`); ``Germ.affine`` says whether the
    germ's value is affine in it.

    Returns
    -------
    dict
        Basis name (the scene's ``stochastic.basis``) to its germ builder.
    """


@hookspec
def ssph_kernels():
    """Return a list of :class:`ssph_core.particles.kernels.Kernel` instances.

    Returns
    -------
    list of Kernel
        Each is chosen by ``particles.kernel = "<its name>"``.
    """


@hookspec
def ssph_integrators():
    """Return ``{name: step}``; ``step(rhs, t, u, dt) -> u_new`` advances one step.

    Returns
    -------
    dict
        Integrator name (``time.integrator``) to its step function.
    """


@hookspec
def ssph_scenes():
    """Return ``{name: path}`` of TOML scene files addressable by name.

    Returns
    -------
    dict of str to str or Path
    """


@hookspec
def ssph_extreme_cases():
    """Return a list of :class:`ssph_core.ExtremeCase` for ``ssph extreme`` (stiff, long, wide
    or high-order variants of registered scenes; see docs/stability.md).

    Returns
    -------
    list of ExtremeCase
        Cases with distinct names.
    """
