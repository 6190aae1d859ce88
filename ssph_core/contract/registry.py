"""The plugin manager: hook specs first, then built-ins, then entry points.

Built-in plugins (``ssph_plugins.*`` and the core's own kernels, bases and
integrators) are registered exactly like third-party ones; third-party
packages register modules under the entry-point group ``ssph``.  A third-party
plugin that fails to import, has a misspelt ``ssph_*`` hook or a hook with
wrong arguments is reported (a warning naming it) and unregistered while the
rest load; ``SSPH_STRICT_PLUGINS=1`` makes that a PluginError.  After loading,
``check_pending()`` makes the same mistakes in built-in or inline plugins
fatal.  ``SSPH_DISABLE_PLUGINS=a,b`` blocks plugins by entry-point name.

An entry-point or inline plugin that loads but registers nothing (no
``@hookimpl`` function, or hooks that return nothing), or that defines
``ssph_*`` functions without the ``@hookimpl`` marker, is named in a warning
(a PluginError with ``SSPH_STRICT_PLUGINS=1``).  An operator is checked
against the plugin contract (:meth:`~.terms.Operator.validate`) the first time
it is looked up, so a mistake in its declaration is a PluginError naming the
plugin before any scene is built with it.
"""
from __future__ import annotations

import difflib
import importlib
import os
import warnings
from dataclasses import dataclass
from contextlib import contextmanager
from functools import lru_cache

import pluggy

from . import hookspecs
from .terms import Operator
from ..errors import PluginError

BUILTIN_MODULES = (
    "ssph_core.builtins",
    "ssph_plugins.advection",
    "ssph_plugins.burgers1d",
    "ssph_plugins.burgers2d",
    "ssph_plugins.diffusion",
    "ssph_plugins.extreme_cases",
)


ORIGINS: dict[str, str] = {}
"""Where each entry-point plugin came from, by plugin name."""

NOTES: dict[str, str] = {}
"""Plugins that registered nothing or have ``ssph_*`` functions without ``@hookimpl``, by plugin name: what
an unknown name's error adds (``plugin 'p' defines ssph_operators without @hookimpl``)."""


@dataclass(frozen=True)
class Entry:
    """A registered thing and the plugin that registered it.

    Parameters
    ----------
    name : str
        Its registry name.
    obj : object
        The operator class, kernel, builder, step function, scene path or extreme case.
    origin : str
        Which plugin registered it, as :meth:`Registry.origin` words it.
    plugin : str
        The name of that plugin in the plugin manager (the entry point's name, the inline module's
        ``__name__`` or the built-in module), as messages about it name it.
    """
    name: str
    obj: object
    origin: str
    plugin: str = ""


class Registry:
    """What all plugins registered, by kind, with each entry's origin.

    Calls every ``ssph_*`` hook implementation once; ``entries[kind][name]`` is an :class:`Entry`.
    An entry-point or inline plugin whose hooks all return nothing is named in a warning.

    Parameters
    ----------
    pm : pluggy.PluginManager
        A manager from :func:`make_plugin_manager`.
    strict : bool, optional
        Make a plugin whose hooks return nothing a PluginError; default from ``SSPH_STRICT_PLUGINS``.

    Raises
    ------
    PluginError
        If a hook raises, returns the wrong type, an object without a string ``name`` or (``ssph_operators``)
        something that is not an :class:`~.terms.Operator` subclass, two plugins register the same name, or
        (strict) a plugin registers nothing.
    """

    KINDS = ("operators", "bases", "kernels", "integrators", "scenes", "extreme_cases")

    def __init__(self, pm: pluggy.PluginManager, strict: bool | None = None):
        self.pm = pm
        self.entries: dict[str, dict[str, Entry]] = {k: {} for k in self.KINDS}
        self.validated: set[str] = set()
        """Operators already checked against the contract by :meth:`get`."""
        added: dict[str, list] = {}         # plugin name -> [hook, count] per hook implementation
        for kind in self.KINDS:
            hook = getattr(pm.hook, f"ssph_{kind}")
            for impl in hook.get_hookimpls():
                origin = self.origin(impl.plugin_name)
                try:
                    result = impl.function()
                except Exception as exc:
                    raise PluginError(f"plugin {origin}: hook ssph_{kind} raised {exc!r}") from exc
                named = self._named(kind, result, origin)
                added.setdefault(impl.plugin_name, []).append((f"ssph_{kind}", len(named)))
                for name, obj in named:
                    if name in self.entries[kind]:
                        other = self.entries[kind][name].origin
                        raise PluginError(f"{kind[:-1]} {name!r} is registered twice: by {other} and by {origin}; "
                                          f"disable one with SSPH_DISABLE_PLUGINS")
                    self.entries[kind][name] = Entry(name, obj, origin, impl.plugin_name)
        for plugin_name, counts in added.items():
            if plugin_name not in BUILTIN_MODULES and not any(n for _, n in counts):
                hooks = ", ".join(h for h, _ in counts)
                NOTES[plugin_name] = f"registered nothing ({hooks} returned nothing)"
                _report(f"plugin {plugin_name!r} ({self.origin(plugin_name)}) registered nothing: its hook"
                        f"{'s' * (len(counts) > 1)} {hooks} returned nothing", _strict(strict))

    def origin(self, plugin_name: str) -> str:
        """Where a plugin came from, for messages and ``ssph list``.

        Parameters
        ----------
        plugin_name : str
            The name it is registered under in the plugin manager.

        Returns
        -------
        str
            Its distribution and entry point, or ``built-in <name>``.
        """
        return ORIGINS.get(plugin_name, f"built-in {plugin_name}")

    @staticmethod
    def _named(kind, result, origin):
        """``(name, obj)`` pairs of one hook's result (a list of named objects or a dict)."""
        if result is None:
            return []
        if kind in ("operators", "kernels", "extreme_cases"):
            if isinstance(result, (str, bytes, dict)) or not hasattr(result, "__iter__"):
                raise PluginError(f"plugin {origin}: ssph_{kind} must return a list, got {type(result).__name__}")
            items = []
            for obj in result:
                if kind == "operators" and not (isinstance(obj, type) and issubclass(obj, Operator)):
                    hint = (f"; return the class {type(obj).__name__}, not an instance"
                            if isinstance(obj, Operator) else "; subclass ssph_core.Operator")
                    raise PluginError(f"plugin {origin}: ssph_operators returned {obj!r}, which is not an "
                                      f"Operator subclass{hint}")
                name = getattr(obj, "name", None)
                if not isinstance(name, str):
                    raise PluginError(f"plugin {origin}: ssph_{kind} returned {obj!r} without a string 'name'")
                items.append((name, obj))
            return items
        if not isinstance(result, dict):
            raise PluginError(f"plugin {origin}: ssph_{kind} must return a dict, got {type(result).__name__}")
        return list(result.items())

    def get(self, kind: str, name: str, key: str):
        """Look up ``name``; unknown names raise a SceneError naming ``key`` and the choices.

        An operator is checked against the plugin contract (:meth:`~.terms.Operator.validate`) on
        its first look-up.

        Parameters
        ----------
        kind : str
            One of :attr:`KINDS`.
        name : str
            The registry name.
        key : str
            The scene key that asked for it, e.g. ``particles.kernel``.

        Returns
        -------
        object
            The registered object.

        Raises
        ------
        SceneError
            If ``name`` is not registered for ``kind``.
        PluginError
            If an operator breaks the plugin contract (naming its plugin, the term and the allowed names).
        """
        from ..errors import SceneError
        entries = self.entries[kind]
        if name not in entries:
            near = difflib.get_close_matches(str(name), entries, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            notes = "".join(f"; note: plugin {p!r} {note}" for p, note in NOTES.items()
                            if self.pm.get_plugin(p) is not None)
            raise SceneError(f"{key} = {name!r}: unknown {kind[:-1]}{hint}; allowed: {', '.join(sorted(entries))}"
                             f"{notes}")
        entry = entries[name]
        if kind == "operators" and name not in self.validated:
            entry.obj.validate(entry.plugin)
            self.validated.add(name)
        return entry.obj


def make_plugin_manager(extra_plugins=(), load_entry_points: bool = True,
                        strict: bool | None = None) -> pluggy.PluginManager:
    """Create a PluginManager with the specs, the built-ins and the entry points.

    Parameters
    ----------
    extra_plugins : iterable of module or object
        Inline plugins registered after the built-ins.
    load_entry_points : bool
        Also load the ``ssph`` entry-point group (minus ``SSPH_DISABLE_PLUGINS``).
    strict : bool, optional
        Make a broken entry-point plugin an error, not a warning; default from ``SSPH_STRICT_PLUGINS``.

    Returns
    -------
    pluggy.PluginManager

    Raises
    ------
    PluginError
        If an inline or built-in plugin has an unknown hook or wrong hook arguments, or (strict) an
        entry-point plugin fails to import or validate, or an inline or entry-point plugin registers no
        hook or defines ``ssph_*`` functions without the ``@hookimpl`` marker (else a warning).
    """
    strict = _strict(strict)
    pm = pluggy.PluginManager("ssph")
    pm.add_hookspecs(hookspecs)
    for modname in BUILTIN_MODULES:
        pm.register(importlib.import_module(modname), name=modname)
    for plugin in extra_plugins:
        name = getattr(plugin, "__name__", None) or repr(plugin)
        try:
            pm.register(plugin, name=name)
        except pluggy.PluginValidationError as exc:
            raise PluginError(f"plugin {name!r}: {exc}") from exc
        ORIGINS.setdefault(name, f"inline plugin {name}")
        _check_marked(pm, plugin, name, f"plugin {name!r} (inline)", strict)
    if load_entry_points:
        for name in os.environ.get("SSPH_DISABLE_PLUGINS", "").split(","):
            if name.strip():
                pm.set_blocked(name.strip())
        _load_entry_points(pm, strict)
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        name = pm.get_name(exc.plugin) or repr(exc.plugin)
        raise PluginError(f"plugin {name!r}: {exc}; hooks must be named "
                          f"{', '.join(n for n in dir(hookspecs) if n.startswith('ssph_'))}") from exc
    return pm


def _load_entry_points(pm: pluggy.PluginManager, strict: bool) -> None:
    """Register the ``ssph`` entry points; a broken one is skipped with a warning, or a PluginError if strict."""
    from importlib.metadata import entry_points
    for ep in entry_points(group="ssph"):
        if pm.get_plugin(ep.name) is not None or pm.is_blocked(ep.name):
            continue
        try:
            plugin = ep.load()
        except Exception as exc:
            if strict:
                raise PluginError(f"plugin {ep.name!r} ({ep.value}) failed to import: {exc!r}") from exc
            warnings.warn(f"ssph: skipping plugin {ep.name!r} ({ep.value}): import failed: {exc!r}", stacklevel=2)
            continue
        if pm.is_registered(plugin):      # the same module under another entry-point name
            continue
        try:
            pm.register(plugin, name=ep.name)
            unknown = [h.name for h in pm.get_hookcallers(plugin) or [] if not h.has_spec()]
            if unknown:
                raise pluggy.PluginValidationError(plugin, f"unknown hook(s) {', '.join(unknown)}")
        except pluggy.PluginValidationError as exc:
            if pm.is_registered(plugin):
                pm.unregister(plugin)
            message = (f"plugin {ep.name!r} ({ep.value}): {exc}; hooks must be named "
                       f"{', '.join(n for n in dir(hookspecs) if n.startswith('ssph_'))}")
            if strict:
                raise PluginError(message) from exc
            warnings.warn(f"ssph: skipping {message}", stacklevel=2)
            continue
        dist = f"{ep.dist.name} {ep.dist.version}" if ep.dist is not None else "unknown distribution"
        ORIGINS[ep.name] = f"{dist} (entry point {ep.name} = {ep.value})"
        _check_marked(pm, plugin, ep.name, f"plugin {ep.name!r} ({ORIGINS[ep.name]})", strict)


def _strict(strict: bool | None) -> bool:
    """``strict``, or from ``SSPH_STRICT_PLUGINS`` when None."""
    return os.environ.get("SSPH_STRICT_PLUGINS", "") not in ("", "0") if strict is None else bool(strict)


def _report(message: str, strict: bool) -> None:
    """A PluginError if strict, else a warning ``ssph: <message>``."""
    if strict:
        raise PluginError(message)
    warnings.warn(f"ssph: {message}", stacklevel=3)


def _hook_names() -> list[str]:
    """The hook specifications' names."""
    return [n for n in dir(hookspecs) if n.startswith("ssph_")]


def _check_marked(pm: pluggy.PluginManager, plugin, name: str, label: str, strict: bool) -> None:
    """Report a registered plugin that hooks nothing, or defines ``ssph_*`` functions without ``@hookimpl``."""
    NOTES.pop(name, None)
    unmarked = []
    for attr in dir(plugin):
        if attr.startswith("ssph_"):
            try:
                value = getattr(plugin, attr)
            except Exception:
                continue
            if callable(value) and pm.parse_hookimpl_opts(plugin, attr) is None:
                unmarked.append(attr)
    hooked = pm.get_hookcallers(plugin) or []
    if hooked and not unmarked:
        return
    hooks = _hook_names()
    NOTES[name] = (f"defines {', '.join(unmarked)} without @hookimpl (did you forget it?)" if unmarked
                   else "registered nothing (no @hookimpl function)")
    if unmarked:
        misspelt = []
        for attr in unmarked:
            if attr not in hooks:
                near = difflib.get_close_matches(attr, hooks, n=1)
                misspelt.append(f"{attr} is not a hook either" + (f" (did you mean {near[0]}?)" if near else ""))
        what = (f"{', '.join(unmarked)} {'is' if len(unmarked) == 1 else 'are'} defined without the @hookimpl "
                f"marker, so {'it is' if len(unmarked) == 1 else 'they are'} never called; did you forget "
                f"@hookimpl? (from ssph_core import hookimpl, then @hookimpl above the def)"
                + "".join(f"; {m}" for m in misspelt))
    else:
        what = f"it has no @hookimpl function named after a hook ({', '.join(hooks)})"
    _report(f"{label}: {'loaded but registered nothing: ' if not hooked else ''}{what}", strict)


_ACTIVE: list[Registry] = []


@lru_cache(maxsize=1)
def _default_registry() -> Registry:
    """The process-wide registry, built once."""
    return Registry(make_plugin_manager())


def registry() -> Registry:
    """The registry in use: the innermost :func:`activate`d one, else the process-wide default.

    Returns
    -------
    Registry

    Raises
    ------
    PluginError
        If building the default registry fails (see :class:`Registry`).
    """
    return _ACTIVE[-1] if _ACTIVE else _default_registry()


@contextmanager
def activate(*extra_plugins, load_entry_points: bool = False):
    """Run with a registry that also holds ``extra_plugins`` (for plugin authors' tests)::

        with ssph_core.contract.registry.activate(my_plugin_module):
            sol = ssph_core.solve(ssph_core.load_scene("my-scene.toml"))

    Parameters
    ----------
    *extra_plugins : module or object
        Plugins registered after the built-ins.
    load_entry_points : bool
        Also load the installed entry-point plugins.

    Yields
    ------
    Registry
        The registry in use until the ``with`` block ends.

    Raises
    ------
    PluginError
        If a plugin is broken or registers a name twice.
    """
    reg = Registry(make_plugin_manager(extra_plugins, load_entry_points=load_entry_points))
    _ACTIVE.append(reg)
    try:
        yield reg
    finally:
        _ACTIVE.remove(reg)
