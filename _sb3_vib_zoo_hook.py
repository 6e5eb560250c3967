"""Startup hook of sb3-vib: makes ``--algo vibmeta`` known to the rl-zoo (rl_zoo3) in every interpreter.

``pip install sb3-vib`` (regular or editable) puts ``sb3_vib_zoo.pth`` in site-packages; Python's ``site``
runs its one line at interpreter start, which calls :func:`install`. That imports nothing but ``os`` and ``sys``:
it puts :class:`ZooImportHook` at the front of ``sys.meta_path``, which waits for the rl-zoo modules in
:data:`WATCHED` and, right after each one has been executed, hands it to ``sb3_vib.zoo.patch_module`` (adding
``"vibmeta"`` to ``rl_zoo3.utils.ALGOS``, the Optuna sampler, ...). So sb3-vib, torch and the zoo are imported
only by a program that imports the zoo itself, and then only once ``rl_zoo3.utils`` is loaded.

Set ``SB3_VIB_NO_ZOO_HOOK=1`` to switch it off; ``python -m sb3_vib.zoo train|enjoy ...`` registers explicitly.
"""

from __future__ import annotations

import os
import sys

ENV_VAR = "SB3_VIB_NO_ZOO_HOOK"
WATCHED = frozenset(("rl_zoo3.utils", "rl_zoo3.hyperparams_opt", "rl_zoo3.exp_manager", "rl_zoo3.enjoy"))


def disabled() -> bool:
    """Whether ``SB3_VIB_NO_ZOO_HOOK`` switches the hook off (any value but "", "0", "false", "no")."""
    return os.environ.get(ENV_VAR, "").strip().lower() not in ("", "0", "false", "no")


class _PatchAfterExec:
    """A loader that runs the real loader, then patches the module it has executed."""

    def __init__(self, loader: object, name: str):
        self._loader = loader
        self._name = name

    def create_module(self, spec: object) -> object:
        return self._loader.create_module(spec)

    def exec_module(self, module: object) -> None:
        self._loader.exec_module(module)
        _patch(self._name, module)

    def __getattr__(self, attr: str) -> object:  # get_source, get_filename, is_package, ...: the real loader's
        return getattr(self._loader, attr)


class ZooImportHook:
    """``sys.meta_path`` finder for the :data:`WATCHED` modules: finds them with the other finders and wraps
    their loader so that the module is patched right after it is executed; every other import costs a set
    lookup."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> object:
        if fullname not in WATCHED:
            return None
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            if isinstance(finder, ZooImportHook) or find is None:
                continue
            spec = find(fullname, path, target)
            if spec is not None:
                break
        else:
            return None
        if spec.loader is not None and hasattr(spec.loader, "exec_module"):
            spec.loader = _PatchAfterExec(spec.loader, fullname)
        return spec


def _patch(name: str, module: object) -> None:
    try:
        from sb3_vib.zoo import patch_module

        patch_module(name, module)
    except Exception as exc:  # never break the zoo for other algorithms
        import warnings

        warnings.warn(
            f"sb3-vib could not register 'vibmeta' with rl_zoo3 ({exc!r}); set {ENV_VAR}=1 to switch the startup "
            "hook off, or run `python -m sb3_vib.zoo` to see the full error.",
            RuntimeWarning,
            stacklevel=2,
        )


def install() -> None:
    """Install the finder (once), unless switched off; patch the watched modules already imported, if any."""
    if disabled():
        return
    if not any(isinstance(finder, ZooImportHook) for finder in sys.meta_path):
        sys.meta_path.insert(0, ZooImportHook())
    for name in sorted(WATCHED):
        if name in sys.modules:
            _patch(name, sys.modules[name])
