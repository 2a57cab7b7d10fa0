"""A module of this checkout as it was at an earlier commit, loaded beside today's.

The baseline side of the same-process benchmarks (``agent_throughput.py --baseline-commit``,
``acting_basis_cpu_time.py``): ``git show REF:PATH`` written into a scratch folder and imported
under a name of its own, so that both versions run interleaved in one process.

Example:
    ``module_as_of("a5d380e", "jose_gym/agents/josepi.py", folder, "_baseline_agent")``
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from types import ModuleType

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def module_as_of(ref: str, path: str, folder: str, name: str) -> ModuleType:
    """The module at ``path`` (relative to the checkout) as of commit ``ref``, as ``name``.

    Args:
        ref: A commit (anything ``git show`` takes).
        path: The module's file in the repository, e.g. ``"jose_gym/dynamics/snapshot.py"``.
        folder: A scratch folder for the source (``name + ".py"`` is written there).
        name: The module's name in ``sys.modules``; it must differ from today's.

    Returns:
        The executed module, registered in ``sys.modules`` (dataclasses and pickling look
        their module up by name).
    """
    source = subprocess.run(
        ["git", "-C", ROOT, "show", f"{ref}:{path}"], check=True, capture_output=True, text=True
    ).stdout
    file = os.path.join(folder, f"{name}.py")
    with open(file, "w") as handle:
        handle.write(source)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
